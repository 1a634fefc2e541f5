"""`mango sweep`: sweeps/smoke.toml on a local Ray with 2 CPUs and its report; a driver (joined with --address)
killed with SIGKILL and rerun: only the unfinished cells run, and every cell ends bit-identical to the
uninterrupted sweep's; a cell whose data fails to load failing alone; a changed spec refused; the one-line message
without Ray, and for an address where no Ray answers.

The module shares one Ray session (2 CPUs) and one uninterrupted smoke sweep between its tests; every sweep runs
in one scratch folder, where the smoke spec's relative paths (its tiny dataset, made once) land."""

from __future__ import annotations

import contextlib
import csv
import fcntl
import io
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

from mangobench.cli import main

ROOT = Path(__file__).resolve().parents[1]
SMOKE = ROOT / "sweeps" / "smoke.toml"
CELLS = [f"smoke-pointmaze-medium-2x1-{algo}-s{seed}" for algo in ("gcmbc", "ihiql") for seed in (0, 1)]


def sweep_in(work: Path, *args) -> tuple[int, str, str]:
    """`mango sweep ARGS` in this process, run from ``work``: (exit code, stdout, stderr)."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.chdir(work), contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(["sweep", *map(str, args)])
    return code, out.getvalue(), err.getvalue()


def spec_variant(work: Path, name: str, *replacements) -> Path:
    """smoke.toml with ``(old, new)`` text replacements, written to ``work/name``."""
    text = SMOKE.read_text()
    for old, new in replacements:
        assert old in text, old
        text = text.replace(old, new)
    path = work / name
    path.write_text(text)
    return path


def ran(n: int) -> str:
    return f"{n} cell{'s' * (n != 1)} run"


def status(run: Path) -> dict:
    return json.loads((run / "sweep_cell.json").read_text())


def weights(run: Path) -> dict:
    return torch.load(run / "checkpoint.pt", weights_only=True)["agent"]


def held_locks(sweep: Path) -> list:
    """The cells whose lock a worker holds (a worker of a killed driver may outlive it for a moment)."""
    held = []
    for lock in sweep.glob("*/.sweep_cell.lock"):
        with open(lock, "a") as f:
            try:
                fcntl.lockf(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
                fcntl.lockf(f, fcntl.LOCK_UN)
            except OSError:
                held.append(lock.parent.name)
    return held


@pytest.fixture(scope="module")
def work(tmp_path_factory):
    return tmp_path_factory.mktemp("sweeps")


@pytest.fixture(scope="module")
def ray_address():
    """One local Ray with 2 CPUs for the module; the in-process sweeps use it, subprocesses join it."""
    from mangobench.sweep.driver import import_ray, start_ray

    ray = import_ray()
    started = start_ray(ray, None, cores=2)
    yield ray.get_runtime_context().gcs_address
    if started:
        ray.shutdown()


@pytest.fixture(scope="module")
def smoke(work, ray_address):
    """sweeps/smoke.toml run uninterrupted: (sweep folder, exit code, stdout, stderr, wall seconds)."""
    t0 = time.time()
    code, out, err = sweep_in(work, SMOKE, "--out", "runs/sweeps/smoke", "--refresh", "2")
    return work / "runs" / "sweeps" / "smoke", code, out, err, time.time() - t0


def test_smoke_sweep_runs_every_cell_and_its_report_has_them(smoke, work, capsys):
    folder, code, out, err, wall = smoke
    assert code == 0, out + err
    assert (work / "runs" / "data" / "smoke-pointmaze-medium-2x1.npz").is_file()  # its [[devdata]], made first
    assert "running" in out and "queued" in out  # the live table, read from the cells' folders
    assert "sweep smoke: 4 cells run, 0 finished before (skipped), 0 failed" in out
    assert err == ""  # Ray's own messages stay out of the console
    data = json.loads((folder / "sweep.json").read_text())
    assert [c["name"] for c in data["cells"]] == CELLS and {c["state"] for c in data["cells"]} == {"done"}
    assert data["ray"]["cpus"] == 2 and data["ray"]["cpus_per_cell"] == 1
    for name in CELLS:
        run = folder / name
        config = json.loads((run / "config.json").read_text())
        assert (config["steps"], config["threads"], config["agent"]["hidden"]) == (300, 1, 32)
        goals = json.loads((run / "goals.json").read_text())  # eval/run_goals.py's output, the spec's evaluation
        assert goals["episodes"] == 2 and goals["max_steps"] == 200 and goals["step"] == 300
        assert status(run)["state"] == "done" and len(status(run)["attempts"]) == 1
        assert status(run)["attempts"][0]["niceness"] == os.nice(0)  # not Ray's +15: other jobs would starve it
        assert torch.load(run / "checkpoint.pt", weights_only=True)["step"] == 300

    assert main(["report", str(folder)]) == 0  # default --out: the sweep's report/ folder
    said = capsys.readouterr()
    assert said.err == ""
    report = folder / "report"
    with open(report / "stats.csv") as f:
        stats = {r["method"]: r for r in csv.DictReader(f)}
    assert set(stats) == {"gcmbc", "ihiql"} and {r["runs"] for r in stats.values()} == {"2"}
    for algo, row in stats.items():  # the mean over seeds of each cell's own mean success over goals
        means = [json.loads((folder / f"smoke-pointmaze-medium-2x1-{algo}-s{s}" / "goals.json").read_text())["mean"]
                 for s in (0, 1)]
        assert float(row["mean"]) == pytest.approx(sum(means) / 2)
    text = (report / "report.md").read_text()
    for name in CELLS:  # the report names what it combined
        assert str(folder / name) in text
    assert "| pointmaze-medium-navigate-v0 | 2x1 |" in text and "## Seed statistics" in text
    assert {p.name for p in report.glob("*.png")} == {"goals_pointmaze-medium-navigate-v0.png",
                                                     "curves_pointmaze-medium-navigate-v0.png"}

    code, out, _ = sweep_in(work, SMOKE, "--out", "runs/sweeps/smoke")  # a rerun has nothing left to do
    assert code == 0 and "0 cells run, 4 finished before (skipped)" in out


def test_dry_run_and_only_pick_cells_without_running_them(smoke, work):
    folder = smoke[0]
    code, out, _ = sweep_in(work, SMOKE, "--out", "runs/sweeps/smoke", "--dry-run")
    assert code == 0 and out.count("done: skipped") == 4 and "0 of 4 cells would run" in out
    code, out, _ = sweep_in(work, SMOKE, "--out", "runs/sweeps/fresh", "--dry-run", "--only", "algo=ihiql,seed=1",
                            "--only", "*gcmbc-s0")
    assert code == 0 and "2 of 4 cells would run" in out and not (work / "runs" / "sweeps" / "fresh").exists()
    assert out.count("  new") == 2 and "ihiql-s1  new" in out and "gcmbc-s0  new" in out
    code, _, err = sweep_in(work, SMOKE, "--out", "runs/sweeps/fresh", "--only", "algo=bc")
    assert code == 2 and "--only algo=bc matches no cell" in err and len(err.strip().splitlines()) == 1
    assert folder.is_dir()


def test_killed_driver_rerun_runs_only_unfinished_cells_and_ends_bit_identical(smoke, work, ray_address):
    """The driver is a `mango sweep --address` process joined to the module's Ray (as on a cluster), killed with
    SIGKILL; the rerun is this process's. (A local Ray's workers end with a killed driver too: docs/results.md.)"""
    folder = work / "runs" / "sweeps" / "killed"
    driver = subprocess.Popen([sys.executable, "-m", "mangobench.cli", "sweep", str(SMOKE), "--out", str(folder),
                               "--address", ray_address, "--refresh", "1"], cwd=work, env={**os.environ, "MUJOCO_GL": "egl"},
                              stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    deadline = time.time() + 420  # the whole smoke sweep took 7 min 23 s beside two trainings
    try:
        while time.time() < deadline:  # mid-sweep: an IHIQL cell past its first checkpoint, not finished
            if any((folder / c / "checkpoint.pt").exists() and not (folder / c / "results.json").exists()
                   for c in CELLS if "ihiql" in c):
                break
            assert driver.poll() is None, driver.stdout.read()
            time.sleep(0.02)
        driver.send_signal(signal.SIGKILL)
    finally:
        driver.kill()
        before_kill = driver.communicate()[0]
    assert "4 cells, 4 queued" in before_kill  # the first table, flushed before the kill
    # Ray ends the tasks of a driver that is gone; this wait has its own deadline, because on a loaded
    # machine reaching the first checkpoint can take most of the one above
    released_by = time.time() + 120
    while held_locks(folder) and time.time() < released_by:
        time.sleep(0.05)
    assert not held_locks(folder)
    done = {c for c in CELLS if (folder / c / "goals.json").exists()}
    checkpoints = {c: torch.load(folder / c / "checkpoint.pt", weights_only=True)["step"] for c in CELLS
                   if c not in done and (folder / c / "checkpoint.pt").exists()}
    attempts = {c: len(status(folder / c)["attempts"]) if (folder / c / "sweep_cell.json").exists() else 0 for c in CELLS}
    assert len(done) < 4 and checkpoints, "the kill came too late: no cell was left mid-way"
    assert all(0 < step <= 300 for step in checkpoints.values())  # 300: trained, killed in its evaluation

    code, out, err = sweep_in(work, SMOKE, "--out", folder)
    assert code == 0, out + err
    assert f"{ran(4 - len(done))}, {len(done)} finished before (skipped), 0 failed" in out
    for c in CELLS:
        tries = status(folder / c)["attempts"]
        assert len(tries) == attempts[c] + (c not in done), c  # finished cells are not run again
        if c in checkpoints:
            assert tries[-1]["start_step"] == checkpoints[c]  # resumed from its checkpoint
        reference, resumed = weights(smoke[0] / c), weights(folder / c)
        assert all(torch.equal(reference[k], resumed[k]) for k in reference), c


def test_a_cell_whose_data_fails_to_load_fails_alone(smoke, work):
    """What the driver cannot check before Ray starts (a dataset file's arrays: only its labels are read up
    front) fails its cell alone; the sweep goes on, and a rerun retries that cell only."""
    import numpy as np

    good_data = work / "runs" / "data" / "smoke-pointmaze-medium-2x1.npz"
    with np.load(good_data) as f:
        arrays = dict(f)
    observations = arrays["observations"].copy()
    observations[5, 0] = np.nan  # found only when the arrays load, in the cell
    np.savez(work / "runs" / "data" / "cut.npz", **{**arrays, "observations": observations})
    spec = spec_variant(work, "bad.toml", ('name = "smoke"', 'name = "bad"'), ('algos = ["gcmbc", "ihiql"]', 'algos = ["gcmbc"]'),
                        ("seeds = [0, 1]", "seeds = [0]"),
                        ('datasets = ["runs/data/smoke-pointmaze-medium-2x1.npz"]',
                         'datasets = ["runs/data/smoke-pointmaze-medium-2x1.npz", "runs/data/cut.npz"]'))
    code, out, err = sweep_in(work, spec, "--out", "runs/sweeps/bad")
    assert code == 1, out + err
    folder = work / "runs" / "sweeps" / "bad"
    good, bad = folder / "smoke-pointmaze-medium-2x1-gcmbc-s0", folder / "cut-gcmbc-s0"
    assert "1 cell run, 0 finished before (skipped), 1 failed" in out
    assert f"failed: {bad.name}: ValueError: " in out and "'observations' contains 1 NaN/inf value(s)" in out
    assert status(good)["state"] == "done" and status(bad)["state"] == "failed"
    assert "Traceback" in (bad / "cell.log").read_text()  # the whole story is in the cell's log
    cells = {c["name"]: c for c in json.loads((folder / "sweep.json").read_text())["cells"]}
    assert cells[bad.name]["state"] == "failed" and "NaN/inf" in cells[bad.name]["error"]
    reference = weights(smoke[0] / good.name)  # the same cell as the smoke sweep's, trained alike
    assert all(torch.equal(reference[k], weights(good)[k]) for k in reference)

    code, out, _ = sweep_in(work, spec, "--out", "runs/sweeps/bad")  # a rerun retries the failed cell only
    assert code == 1 and "0 cells run, 1 finished before (skipped), 1 failed" in out
    assert len(status(good)["attempts"]) == 1 and len(status(bad)["attempts"]) == 2


def test_a_changed_spec_over_an_existing_sweep_is_refused_naming_the_difference(smoke, work):
    folder = smoke[0]
    before = (folder / "sweep.json").stat().st_mtime_ns
    spec = spec_variant(work, "changed.toml", ("steps = 300", "steps = 500"))
    code, out, err = sweep_in(work, spec, "--out", "runs/sweeps/smoke")
    assert code == 2 and out == ""
    assert err.startswith("mango sweep: error:") and len(err.strip().splitlines()) == 1
    assert "changes cell smoke-pointmaze-medium-2x1-gcmbc-s0" in err and "settings.steps: 300 -> 500" in err
    assert "(and 3 more cells)" in err and "--out" in err
    assert (folder / "sweep.json").stat().st_mtime_ns == before


def test_an_address_where_no_ray_answers_is_one_line(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert main(["sweep", str(SMOKE), "--out", "runs/sweeps/smoke", "--address", "127.0.0.1:1"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "--address 127.0.0.1:1: no Ray cluster answers there" in err
    assert not (tmp_path / "runs" / "sweeps").exists()  # the refusal leaves no sweep folder


def test_without_ray_the_command_says_how_to_install_it(tmp_path, monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "ray", None)  # `import ray` fails as if it were not installed
    monkeypatch.chdir(tmp_path)
    assert main(["sweep", str(SMOKE), "--out", "runs/sweeps/smoke"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "pip install -e '.[sweep]'" in err and "Ray" in err
    assert not (tmp_path / "runs").exists()  # refused before anything was made
    assert main(["sweep", str(SMOKE), "--out", "runs/sweeps/smoke", "--dry-run"]) == 0  # a dry run needs no Ray


@pytest.mark.parametrize("text,needle", [
    ('name = "x"\n[grid]\nalgos = ["gcmbc"]\nseeds = [0]\n', "[grid] needs datasets"),
    ('[grid]\ndatasets = ["a"]\nalgos = ["gcmbc"]\nseeds = [0]\nbogus = 1\n', "unknown key 'bogus'"),
    ('[grid]\ndatasets = ["a"]\nalgos = ["gcmbc"]\nseeds = [0, 0]\n', "lists a seed twice"),
    ('[grid]\ndatasets = ["a"]\nalgos = ["gcmbc"]\nseeds = [0]\n[settings]\nseed = 3\n', "[grid] seeds"),
    ('[grid]\ndatasets = ["a"]\nalgos = ["gcmbc"]\nseeds = [0]\n[eval]\nepisodes = 0\n', "episodes must be an integer >= 1"),
    ('[grid]\ndatasets = ["runs/none.npz"]\nalgos = ["gcmbc"]\nseeds = [0]\n', "dataset file runs/none.npz does not exist"),
    ('[grid]\ndatasets = ["a"]\nalgos = ["ihqil"]\nseeds = [0]\n', "unknown algo 'ihqil'"),
    ('[grid]\ndatasets = ["a"]\nalgos = ["gcmbc"]\nseeds = [0]\n[[override]]\nalgo = "dp"\nsettings = {hidden = 8}\n',
     "[[override]] number 1 ({'algo': ['dp']}) matches no cell"),
    ("[grid\n", "not valid TOML"),
])
def test_bad_specs_are_one_line_errors(tmp_path, monkeypatch, capsys, text, needle):
    spec = tmp_path / "s.toml"
    spec.write_text(text)
    monkeypatch.chdir(tmp_path)
    assert main(["sweep", str(spec), "--dry-run"]) == 2
    err = capsys.readouterr().err.strip()
    assert needle in err and len(err.splitlines()) == 1, err
