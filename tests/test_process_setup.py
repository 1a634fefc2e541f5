"""Process-wide state is set by entry points only: importing the packages changes no logging, MUJOCO_GL is
set by one function, and numpy's global RNG is seeded by one module (ogbench needs it)."""

import ast
import logging
import os
import subprocess
import sys
from pathlib import Path

from mango_core.process_setup import ROBOSUITE_LOGGER, quiet_third_party_logs

ROOT = Path(__file__).resolve().parents[1]
SOURCES = ("mangobench", "mango_core", "mango_loco", "mango_manip", "baselines", "eval", "benchmarks", "scripts")


def _python_files():
    return [f for d in SOURCES for f in sorted((ROOT / d).rglob("*.py"))]


def test_importing_mango_manip_and_robosuite_leaves_logging_alone():
    code = ("import logging, mango_manip, mango_manip.env, robosuite\n"
            f"print(len(logging.getLogger({ROBOSUITE_LOGGER!r}).filters))")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=300,
                         env={**os.environ, "MUJOCO_GL": "egl"})
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.strip() == "0"


def test_quiet_third_party_logs_keeps_errors_and_installs_once():
    logger = logging.getLogger(ROBOSUITE_LOGGER)
    before = list(logger.filters)
    try:
        quiet_third_party_logs()
        installed = list(logger.filters)
        quiet_third_party_logs()
        assert logger.filters == installed and len(installed) <= len(before) + 1
        record = lambda level: logging.LogRecord(ROBOSUITE_LOGGER, level, __file__, 1, "m", None, None)  # noqa: E731
        assert not logger.filter(record(logging.WARNING)) and logger.filter(record(logging.ERROR))
    finally:
        logger.filters[:] = before


def _calls(tree, attr_chain):
    for node in ast.walk(tree):
        if isinstance(node, ast.Call) and ast.unparse(node.func) == attr_chain:
            yield node


def test_mujoco_gl_is_set_in_one_place():
    setters = []
    for f in _python_files():
        tree = ast.parse(f.read_text(), str(f))
        for node in ast.walk(tree):
            writes = isinstance(node, ast.Call) and ast.unparse(node.func).endswith(("environ.setdefault", "putenv"))
            if writes and any(isinstance(a, ast.Constant) and a.value == "MUJOCO_GL" for a in node.args):
                setters.append(f.relative_to(ROOT).as_posix())
            if isinstance(node, ast.Subscript) and "environ" in ast.unparse(node.value) \
                    and isinstance(node.ctx, ast.Store) and ast.unparse(node.slice) == "'MUJOCO_GL'":
                setters.append(f.relative_to(ROOT).as_posix())
    assert setters == ["mango_core/process_setup.py"]


def test_numpy_global_rng_is_touched_by_one_module():
    users = set()
    for f in _python_files():
        tree = ast.parse(f.read_text(), str(f))
        for call in ("np.random.seed", "np.random.set_state", "np.random.get_state"):
            if any(_calls(tree, call)):
                users.add(f.relative_to(ROOT).as_posix())
    assert users == {"mango_loco/ogbench_seeding.py"}


def _stat(pid) -> list[str]:
    """/proc/PID/stat after the command name: state, parent pid, ...; [] for a process that is gone."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return []


def _children(pid: int) -> set[int]:
    return {int(p.name) for p in Path("/proc").glob("[0-9]*") if _stat(p.name)[1:2] == [str(pid)]}


def test_sigterm_stops_an_evaluation_as_ctrl_c_does_and_its_workers_with_it():
    """A scheduler's SIGTERM: one line and exit code 130 (the default would end it silently with -15), and the
    evaluation's worker processes are closed, not left running."""
    import signal
    import time

    proc = subprocess.Popen([sys.executable, "eval/run_goals.py", "--policy", "random", "--task",
                             "pointmaze-medium-navigate-v0", "--episodes", "100000", "--workers", "2"],
                            cwd=Path(__file__).resolve().parents[1], env={**os.environ, "MUJOCO_GL": "egl"},
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 120
    while len(_children(proc.pid)) < 2 and time.time() < deadline and proc.poll() is None:
        time.sleep(0.1)
    workers = _children(proc.pid)
    assert len(workers) >= 2, proc.communicate()
    time.sleep(2)  # the episodes are under way
    proc.send_signal(signal.SIGTERM)
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, (out, err)
    assert err.strip().splitlines()[-1] == "run_goals.py: interrupted"
    gone_by = time.time() + 10  # multiprocessing's resource tracker ends a moment after its parent
    while any(_running(w) for w in workers) and time.time() < gone_by:
        time.sleep(0.1)
    assert not any(_running(w) for w in workers)


def _running(pid: int) -> bool:
    return _stat(pid)[:1] not in ([], ["Z"])  # a zombie has ended
