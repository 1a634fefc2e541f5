"""How long each process of a local `mango sweep` outlives its driver killed with SIGKILL, and whether a rerun
started at once finishes beside what is left.

    python benchmarks/sweep_kill.py [--steps 600] [--rerun-after 4]

Runs sweeps/smoke.toml (its cells trained for --steps) in a scratch folder (removed at the end), kills the driver with SIGKILL once a
cell is running, then polls every process the driver had started (Ray's and the cells' workers) until each is
gone, at most 150 s, and prints the seconds each one outlived the driver. --rerun-after S: the same command again
S seconds after the kill (0: no rerun), with its exit code and wall time.
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from mangobench.cli import OneLineErrorParser  # noqa: E402
from mangobench.commands import nonnegative_int, positive_int  # noqa: E402

WAIT_S = 150
KINDS = ("gcs_server", "raylet", "log_monitor", "autoscaler", "dashboard.py", "DashboardAgent", "RuntimeEnvAgent")


def processes() -> dict:
    """pid -> (parent pid, command line) of every process."""
    out = {}
    for p in Path("/proc").iterdir():
        if p.name.isdigit():
            try:
                stat = (p / "stat").read_text()
                cmd = (p / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace").strip()
            except OSError:
                continue
            out[int(p.name)] = (int(stat.rsplit(")", 1)[1].split()[1]), cmd)
    return out


def descendants(root: int) -> dict:
    table, found, frontier = processes(), {}, {root}
    while frontier:
        frontier = {pid for pid, (ppid, _) in table.items() if ppid in frontier and pid not in found}
        found.update({pid: table[pid][1] for pid in frontier})
    return found


def alive(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


def kind(cmd: str) -> str:
    name = next((k for k in KINDS if k in cmd), None)
    return name or ("cell worker " + cmd.split()[0].removeprefix("ray::") if cmd.startswith("ray::") else cmd[:60])


def main():
    p = OneLineErrorParser(prog="sweep_kill.py", description=__doc__.split("\n\n")[0])
    p.add_argument("--steps", type=positive_int, default=600, help="training steps of each smoke cell (default 600)")
    p.add_argument("--rerun-after", type=nonnegative_int, default=4, help="seconds after the kill to rerun (0: none)")
    args = p.parse_args()
    version = ray_version()  # before the kill: it takes seconds, and the polling must start at once
    work = Path(tempfile.mkdtemp(prefix="sweep-kill-"))
    (work / "s.toml").write_text((ROOT / "sweeps" / "smoke.toml").read_text().replace("steps = 300", f"steps = {args.steps}"))
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    command = [sys.executable, "-m", "mangobench.cli", "sweep", "s.toml", "--out", "runs/sweeps/kill", "--refresh", "1"]
    driver = subprocess.Popen(command, cwd=work, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    start = time.time()
    for line in driver.stdout:  # the table, reprinted on each change: a cell with a step is training
        if " running " in line and "/" in line:
            break
    started = descendants(driver.pid)
    driver.kill()
    driver.wait()
    killed = time.time()
    gone, rerun = {}, None
    print(f"{work}: driver (Ray {version}) killed with SIGKILL {killed - start:.0f} s after its start, with "
          f"{len(started)} processes it had started", flush=True)
    while len(gone) < len(started) and time.time() - killed < WAIT_S:
        if rerun is None and args.rerun_after and time.time() - killed >= args.rerun_after:
            rerun, rerun_start = subprocess.Popen(command, cwd=work, env=env, stdout=subprocess.PIPE,
                                                  stderr=subprocess.STDOUT, text=True), time.time()
        gone.update({pid: time.time() - killed for pid in started if pid not in gone and not alive(pid)})
        time.sleep(0.1)
    for pid, cmd in sorted(started.items(), key=lambda item: gone.get(item[0], WAIT_S)):
        after = f"{gone[pid]:5.1f} s" if pid in gone else f"> {WAIT_S} s"
        print(f"  {kind(cmd):45s} gone {after} after the driver")
    if rerun is not None:
        out, _ = rerun.communicate()
        last = [line for line in out.splitlines() if line.startswith("sweep smoke:")]
        print(f"rerun started {args.rerun_after} s after the kill: exit code {rerun.returncode} in "
              f"{time.time() - rerun_start:.0f} s; {last[-1] if last else out.strip().splitlines()[-1]}")
    shutil.rmtree(work, ignore_errors=True)


def ray_version() -> str:
    done = subprocess.run([sys.executable, "-c", "import ray; print(ray.__version__)"], capture_output=True, text=True)
    return done.stdout.strip() or "?"


if __name__ == "__main__":
    main()
