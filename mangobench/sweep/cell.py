"""One cell of a sweep, as a Ray task runs it: train (or resume from its checkpoint), then evaluate with
eval/run_goals.py into ``goals.json``; and the cell's state as its run folder records it.

The folder is a `mango train` run folder plus ``sweep_cell.json`` (the cell's identity, state, error and
attempts: where, from which step and with which code each run of it started) and ``cell.log`` (what training
and evaluation printed). Only the process holding the folder's lock writes in it, so a worker left over from
a killed driver and the worker of the rerun never train the same cell at once.
"""

from __future__ import annotations

import argparse
import contextlib
import fcntl
import json
import os
import socket
import time
import traceback
from functools import partial
from pathlib import Path

from mango_core.io import atomic_path
from mango_core.process_setup import prepare_entry_point
from mango_core.provenance import UNKNOWN, code_version
from mango_core.provenance import code_label as versions_label
from mangobench.commands import evaluate as run_goals

# The trainer, the evaluator and the datasets are imported inside the functions that train: baselines imports
# torch (10-13 s, measured on a loaded 2-core machine) and the families bring their simulators' packages, while
# the sweep driver and `mango report` import this module only for its file names and code_label

STATUS = "sweep_cell.json"
EVALUATION = "goals.json"
LOG = "cell.log"
LOCK = ".sweep_cell.lock"


def read_status(run_dir) -> dict | None:
    path = Path(run_dir) / STATUS
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError:
        return None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ValueError(f"{path} is not readable ({type(exc).__name__}); restore it, or move the folder away "
                         "to train that cell again") from None
    return data if isinstance(data, dict) else None


def write_status(run_dir, status: dict):
    status["updated"] = time.time()
    with atomic_path(Path(run_dir) / STATUS) as tmp:
        tmp.write_text(json.dumps(status, indent=2))


def is_done(run_dir, status: dict | None = None) -> bool:
    status = read_status(run_dir) if status is None else status
    return bool(status) and status.get("state") == "done" and (Path(run_dir) / EVALUATION).is_file()


def code_label(status: dict | None) -> str:
    """The code versions a cell's attempts ran, in order, joined: a cell resumed across a change is its own."""
    return versions_label(a.get("code", UNKNOWN) for a in (status or {}).get("attempts", []))


def one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


def _checkpoint_step(run_dir: Path):
    from baselines.checkpoints import CHECKPOINT, read_checkpoint

    path = run_dir / CHECKPOINT
    return int(read_checkpoint(path)["step"]) if path.is_file() else None


def check_cell(identity: dict, dataset: str, device: str | None = None, known=None, device_here: bool = True) -> dict:
    """A cell's `mango train` settings (its spec's, its seed, no final evaluation: its [eval] is run_goals.py's;
    ``device`` where the spec names none) through `mango train`'s checks (``commands.train.check_settings``),
    and its evaluation's episode length: the driver checks every cell so before Ray starts, the worker before it
    trains. Returns the overrides."""
    from mangobench.commands.train import check_for_dataset, check_settings

    overrides = {**({"device": device} if device else {}), **identity["settings"], "seed": identity["seed"],
                 "final_eval_episodes": 0}
    check_settings(dataset, identity["agent_conf"], identity["algo"], overrides, known, device_here)
    try:  # the evaluation's episode length, checked before hours of training rather than after
        check_for_dataset(dataset, {"eval_max_steps": identity["eval"].get("max_steps")})
    except ValueError as exc:
        raise ValueError(f"[eval] max_steps: {exc}") from None
    return overrides


def _train(identity: dict, dataset: str, run_dir: Path, resume: bool, eval_workers: int):
    import torch

    from baselines import train as training
    from eval.evaluator import evaluate_agent
    from mangobench.loading import dataset_of_config, load_dataset, task_of

    periodic = partial(evaluate_agent, workers=eval_workers)  # the cell's own CPUs, no process per core
    if resume:
        saved = training.read_checkpoint(run_dir)["config"]
        return training.train({}, run_dir, dataset_of_config(saved), resume=True, progress=False, evaluate=periodic)
    # a cell Ray gave a GPU trains on it
    overrides = check_cell(identity, dataset, device="cuda" if torch.cuda.is_available() else "cpu")
    ds = load_dataset(dataset, identity["agent_conf"], identity["settings"].get("obs"))
    config = training.resolve_config(dataset, ds.agent_conf, identity["algo"], task_of(ds), overrides)
    return training.train(config, run_dir, ds, progress=False, evaluate=periodic)


def _evaluate(identity: dict, run_dir: Path, eval_workers: int):
    """The cell's evaluation is the evaluator's command line: `run_goals.py --run RUN --out RUN/goals.json`."""
    config = json.loads((run_dir / "config.json").read_text())
    ev = identity["eval"]
    argv = ["--run", str(run_dir), "--out", str(run_dir / EVALUATION), "--episodes", str(ev["episodes"]),
            "--seed", str(ev["seed"]), "--workers", str(eval_workers), "--device", str(config.get("device", "cpu")),
            "--no-progress"]
    for key in ("max_steps", "envs"):
        if ev.get(key):
            argv += [f"--{key.replace('_', '-')}", str(ev[key])]
    parser = argparse.ArgumentParser(prog="run_goals.py")
    run_goals.add_arguments(parser)
    run_goals.run(parser.parse_args(argv))


def result_of(run_dir) -> dict:
    """What the progress table and sweep.json show of a finished cell."""
    run_dir = Path(run_dir)
    evaluation = json.loads((run_dir / EVALUATION).read_text())
    results = json.loads((run_dir / "results.json").read_text())
    success = evaluation.get("task_success", evaluation["mean"])
    return {"step": results["step"], "success": success, "mean": evaluation["mean"],
            "train_wall_s": results.get("train_wall_s"), "machine": results.get("machine")}


@contextlib.contextmanager
def _locked(run_dir: Path):
    with open(run_dir / LOCK, "a") as f:
        fcntl.lockf(f, fcntl.LOCK_EX)  # waits while a worker of an earlier driver still holds the cell
        try:
            yield
        finally:
            fcntl.lockf(f, fcntl.LOCK_UN)


def run_cell(name: str, identity: dict, dataset: str, run_dir: str, attempt: str, cpus: int = 1) -> dict:
    """Train and evaluate one cell in ``run_dir``, resuming whatever an earlier attempt left; returns
    ``{"state": "done", ...result}`` or ``{"state": "failed", "error": one line}`` (never raises for the cell's
    own errors: they are the cell's record, and the sweep goes on)."""
    prepare_entry_point()  # a Ray worker is a fresh process: before anything imports mujoco
    run_dir = Path(run_dir)
    sweep_dir = run_dir.parent
    if not sweep_dir.is_dir():  # a cluster node that does not share the driver's storage
        return {"state": "failed", "error": f"the sweep folder {sweep_dir} is not visible on {socket.gethostname()}; "
                                            "put it on storage every node mounts at the same path"}
    run_dir.mkdir(exist_ok=True)
    eval_workers = cpus if cpus > 1 else 0  # one CPU: the envs step in this process
    with _locked(run_dir):
        status = read_status(run_dir) or {"cell": name, "identity": identity, "attempts": []}
        if json.loads(json.dumps(status.get("identity"))) != json.loads(json.dumps(identity)):
            return {"state": "failed", "error": f"{run_dir} holds another cell ({STATUS} differs); the driver "
                                                "refuses such a spec: rerun `mango sweep`"}
        if is_done(run_dir, status):  # a retried or repeated task: nothing left to do
            return {"state": "done", **result_of(run_dir)}
        with open(run_dir / LOG, "a") as log, contextlib.redirect_stdout(log), contextlib.redirect_stderr(log):
            try:
                start = _checkpoint_step(run_dir)
                status["attempts"].append({"id": attempt, "host": socket.gethostname(), "pid": os.getpid(),
                                           "niceness": os.nice(0), "started": time.time(), "start_step": start or 0,
                                           "code": code_version()})
                status.update(state="running", error=None)
                write_status(run_dir, status)
                print(f"--- attempt {attempt} on {socket.gethostname()} (pid {os.getpid()}), "
                      f"{'resuming from step ' + str(start) if start is not None else 'from the start'}", flush=True)
                _train(identity, dataset, run_dir, resume=start is not None, eval_workers=eval_workers)
                status["state"] = "evaluating"
                write_status(run_dir, status)
                _evaluate(identity, run_dir, eval_workers)
                result = result_of(run_dir)
            except Exception as exc:  # noqa: BLE001  (any failure of the cell is recorded; the sweep goes on)
                traceback.print_exc()
                status.update(state="failed", error=one_line(exc))
                write_status(run_dir, status)
                return {"state": "failed", "error": status["error"]}
        status.update(state="done", result=result)
        write_status(run_dir, status)
        return {"state": "done", **result}
