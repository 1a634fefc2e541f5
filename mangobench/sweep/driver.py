"""The sweep's driver: checks the spec against the sweep folder, starts Ray (or joins a cluster), runs the
cells that are not finished as Ray tasks, shows their progress and keeps ``sweep.json`` up to date.

The driver holds no state a rerun needs: every cell's folder says whether it is done, and an unfinished cell
resumes from its checkpoint. Killing the driver (even with SIGKILL) loses at most the steps since each
running cell's last checkpoint; on a local Ray the workers end with it.
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import logging
import os
import socket
import sys
import time
import uuid
from pathlib import Path

from mango_core.io import atomic_path, check_folder_path
from mangobench.commands import duration

from . import cell as cells_on_disk
from .cell import run_cell
from .progress import last_metrics, render, row
from .spec import Spec, difference, select

SWEEP_FILE = "sweep.json"
FORMAT = "mangobench-sweep-v1"
DRIVER_LOCK = ".sweep.lock"
INSTALL = "pip install -e '.[sweep]'"
MAX_RETRIES = 2  # Ray reruns a cell whose worker died (it resumes from its checkpoint); a Python error is final


def import_ray():
    """Ray, quietly: no usage-stats notice, no log deduplication messages (set unless the user set them); and a
    local Ray's workers at the driver's own priority (``RAY_worker_niceness`` 0, unless the user set it).

    Ray raises its workers' niceness by 15 so that its raylet stays responsive, but a sweep's workers are its
    training cells: at nice 15 any other process on the machine starves them (a 300-step smoke cell beside two
    trainings ran 15 steps/s against 460 for the same `mango train` at nice 0). `nice mango sweep ...` still
    lowers the cells' priority; a cluster's workers keep what its `ray start` gave them."""
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    os.environ.setdefault("RAY_DEDUP_LOGS", "0")
    os.environ.setdefault("RAY_worker_niceness", "0")
    try:
        import ray  # 2.4 s (loaded 2-core machine), after the variables above; only a sweep that runs needs it
    except ImportError:
        raise ValueError(f"mango sweep runs its cells on Ray, which is not installed; install it with {INSTALL}") from None
    return ray


def start_ray(ray, address: str | None, cores: int):
    """Join the cluster at ``address``, or start a local Ray with ``cores`` CPUs; returns whether this call
    started it (and so must shut it down). A Ray this process started already (tests) is used as it is."""
    if address:
        check_reachable(address)
    if ray.is_initialized():
        return False
    quiet = {"log_to_driver": False, "logging_level": logging.ERROR}  # workers' output stays in their logs
    try:
        if address:
            ray.init(address=address, **quiet)
        else:
            ray.init(num_cpus=cores, include_dashboard=False, **quiet)
    except ConnectionError as exc:
        raise ValueError(f"--address {address}: no Ray cluster answers there ({' '.join(str(exc).split())[:200]}); "
                         "start one with `ray start --head`, or leave --address out for a local Ray") from None
    return True


def check_reachable(address: str):
    """Ray retries an address where nothing listens for minutes, printing warnings: try it once first."""
    if address == "auto" or "://" in address:  # Ray finds these itself and says so at once
        return
    host, _, port = address.rpartition(":")
    try:
        socket.create_connection((host or "127.0.0.1", int(port)), timeout=5).close()
    except (OSError, ValueError) as exc:
        why = exc.strerror if isinstance(exc, OSError) and exc.strerror else type(exc).__name__
        raise ValueError(f"--address {address}: no Ray cluster answers there ({why}); start one with "
                         "`ray start --head` (it prints the address), or leave --address out for a local Ray") from None


def machine_cores() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:
        return os.cpu_count() or 1


def dataset_argument(dataset: str) -> str:
    """What a worker loads: a task name as it is, a file as an absolute path (workers need not share the
    driver's working folder, only its storage)."""
    path = Path(dataset)
    return str(path.resolve()) if (path.suffix or len(path.parts) > 1 or path.exists()) else dataset


def check_datasets(spec: Spec):
    made = {str(Path(d["out"]).resolve()) for d in spec.devdata}
    for dataset in dict.fromkeys(c.identity["dataset"] for c in spec.cells):
        path = dataset_argument(dataset)
        if path != dataset or Path(dataset).suffix:
            if not Path(path).exists() and path not in made:
                raise ValueError(f"{spec.path}: dataset file {dataset} does not exist; make it (`mango datagen`, "
                                 "`mango devdata` or a [[devdata]] table) or correct [grid] datasets")


def check_cells(spec: Spec, local: bool):
    """Every cell's settings through `mango train`'s checks (``cell.check_cell``), before Ray starts: a bad one
    is the spec's one-line error naming the cell, not a failed cell after Ray's start. ``local``: the cells
    run on this machine, whose devices they may name (a cluster's may have others)."""
    made = {str(Path(d["out"]).resolve()): (d["name"], d["agent_conf"]) for d in spec.devdata}
    for c in spec.cells:
        dataset = dataset_argument(c.identity["dataset"])
        known = made.get(dataset) if not Path(dataset).exists() else None  # [[devdata]] makes it before the cells
        try:
            cells_on_disk.check_cell(c.identity, dataset, known=known, device_here=local)
        except (ValueError, FileNotFoundError) as exc:
            raise ValueError(f"{spec.path}: cell {c.name}: {exc}") from None


def existing_cells(spec: Spec, out: Path) -> dict:
    """name -> the cell's status in ``out`` (None where it has none yet); refuses a folder that holds other
    runs or cells of another spec, naming the difference."""
    statuses, changed = {}, []
    for c in spec.cells:
        run = out / c.name
        status = cells_on_disk.read_status(run) if run.is_dir() else None
        if status is None and run.exists():
            leftovers = [p.name for p in run.iterdir() if p.name not in (cells_on_disk.LOCK, cells_on_disk.LOG)]
            if leftovers or not run.is_dir():
                raise ValueError(f"{run} exists but is not a cell of a sweep (no {cells_on_disk.STATUS}); move it away "
                                 "or give the sweep another folder (--out)")
        if status is not None:
            diff = difference(status.get("identity", {}), c.identity)
            if diff:
                changed.append((c.name, diff))
        statuses[c.name] = status
    if changed:
        name, diff = changed[0]
        more = f" (and {len(changed) - 1} more cell{'s' * (len(changed) > 2)})" if len(changed) > 1 else ""
        raise ValueError(f"{spec.path} changes cell {name} of {out}: {'; '.join(diff[:4])}{more}; a folder never mixes "
                         "two specs: restore the spec, or give the changed one its own folder (--out DIR or another name)")
    return statuses


def disk_state(run_dir: Path, status: dict | None) -> str:
    if status is None:
        return "new"
    if cells_on_disk.is_done(run_dir, status):
        return "done"
    return "failed" if status.get("state") == "failed" else "unfinished"


def make_devdata(spec: Spec, stream):
    # here: mango_loco brings gymnasium and pettingzoo (about 1 s, measured on a loaded 2-core machine), for
    # the specs that make development data only
    from mango_loco.devdata import generate, save_npz

    for d in spec.devdata:
        if Path(d["out"]).exists():
            continue
        print(f"making {d['out']}: {d['episodes']} {d['name']} episodes of the maze oracle, noise {d['noise']} "
              "(`mango devdata`)", file=stream, flush=True)
        o, a, t = generate(d["name"], d["agent_conf"], d["episodes"], d["noise"], d["seed"], progress=False)
        save_npz(d["out"], d["name"], d["agent_conf"], o, a, t)


@contextlib.contextmanager
def driver_lock(out: Path):
    """One driver per sweep folder. A folder this call made is removed again if the run stops before any cell
    (a refused --address, say) so that a refusal leaves nothing behind."""
    made = [p for p in (out, *out.parents) if not p.exists()]
    out.mkdir(parents=True, exist_ok=True)
    try:
        with open(out / DRIVER_LOCK, "a") as f:
            try:
                fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                raise ValueError(f"another `mango sweep` is running on {out}; let it finish (or stop it), then rerun") from None
            yield
    except BaseException:
        if made and [p.name for p in out.iterdir()] == [DRIVER_LOCK]:
            (out / DRIVER_LOCK).unlink()
            for folder in made:  # innermost first; a folder something else wrote in stays
                with contextlib.suppress(OSError):
                    folder.rmdir()
        raise


class Sweep:
    """The cells of one run of the driver and what it knows of each: state, result, error."""

    def __init__(self, spec: Spec, out: Path, selected, statuses: dict):
        self.spec, self.out, self.selected = spec, out, [c.name for c in selected]
        self.state, self.result, self.error, self.attempt, self.since = {}, {}, {}, {}, {}
        for c in spec.cells:
            status = statuses.get(c.name)
            state = disk_state(out / c.name, status)
            self.state[c.name] = {"done": "skipped", "failed": "queued", "unfinished": "queued", "new": "queued"}[state] \
                if c.name in self.selected else ("done" if state == "done" else "not run")
            if state == "done":
                self.result[c.name] = (status or {}).get("result")
            elif status and status.get("error"):
                self.error[c.name] = status["error"]
        self.started, self.ray_info = time.time(), {}

    def to_run(self):
        return [c for c in self.spec.cells if self.state[c.name] == "queued"]

    def refresh_running(self):
        """Queued cells whose worker has started this run's attempt are running (or evaluating)."""
        for name, attempt in self.attempt.items():
            if self.state[name] not in ("queued", "running", "evaluating"):
                continue
            try:
                status = cells_on_disk.read_status(self.out / name)
            except ValueError:
                continue
            if status and status.get("attempts") and status["attempts"][-1].get("id") == attempt:
                self.since[name] = status["attempts"][-1].get("started")
                if status.get("state") in ("running", "evaluating"):
                    self.state[name] = status["state"]

    def rows(self, names=None):
        names = self.selected if names is None else names
        return [row(n, self.state[n], self.out / n, self.result.get(n), self.error.get(n), self.since.get(n)) for n in names]

    def write(self):
        path = self.out / SWEEP_FILE
        try:
            before = json.loads(path.read_text())
        except (OSError, ValueError):
            before = {}
        before = before if isinstance(before, dict) else {}
        created = before.get("created", self.started)
        ray_info = self.ray_info or before.get("ray", {})  # a run with nothing to do starts no Ray
        cells = []
        for c in self.spec.cells:
            state = {"skipped": "done", "not run": None}.get(self.state[c.name], self.state[c.name])
            if state is None:  # outside --only: what its folder says
                state = disk_state(self.out / c.name, cells_on_disk.read_status(self.out / c.name))
            seen = last_metrics(self.out / c.name)
            cells.append({"name": c.name, "run": c.name, "coords": c.coords, "identity": c.identity, "state": state,
                          "step": seen[0] if seen else None, "result": self.result.get(c.name),
                          "error": self.error.get(c.name) if state == "failed" else None})
        counts = {}
        for item in cells:
            counts[item["state"]] = counts.get(item["state"], 0) + 1
        data = {"format": FORMAT, "name": self.spec.name, "spec": str(self.spec.path.resolve()),
                "spec_sha256": self.spec.sha256, "created": created, "updated": time.time(), "ray": ray_info,
                "counts": counts, "cells": cells}
        with atomic_path(path) as tmp:
            tmp.write_text(json.dumps(data, indent=2))


def _error_of(exc) -> str:
    cause = getattr(exc, "cause", None)
    if cause is not None:
        return cells_on_disk.one_line(cause)
    text = str(exc).strip().splitlines()
    return f"{type(exc).__name__}: {text[0] if text else ''}".strip(": ")


class Screen:
    """Prints the table: redrawn in place on a terminal; in a log, reprinted when a cell changes state (at most
    every ``COALESCE`` s, so changes close together print once) and every ``refresh`` s."""

    COALESCE = 2.0

    def __init__(self, stream, refresh: float):
        self.stream, self.refresh = stream, refresh
        self.tty = getattr(stream, "isatty", lambda: False)()
        self.lines, self.last, self.shown = 0, 0.0, None

    def show(self, sweep: Sweep, final=False):
        rows = sweep.rows()
        key = tuple((r["cell"], r["state"]) for r in rows)
        now = time.time()
        if final:
            if key == self.shown and not self.tty:
                return
        elif key == self.shown and now - self.last < self.refresh:
            return
        elif key != self.shown and self.shown is not None and now - self.last < min(self.COALESCE, self.refresh):
            return
        text = render(f"sweep {sweep.spec.name} ({int(now - sweep.started)} s)", rows)
        if self.tty and self.lines:
            self.stream.write(f"\x1b[{self.lines}F\x1b[J")
        self.stream.write(text + "\n")
        self.stream.flush()
        self.lines, self.last, self.shown = text.count("\n") + 1, now, key


def run_sweep(spec: Spec, address=None, max_parallel=None, only=(), dry_run=False, refresh=10.0, cpus=None,
              gpus=None, stream=None) -> int:
    """Run ``spec``'s unfinished cells (those ``only`` picks); 0 when all of them are done, 1 if any failed."""
    stream = stream or sys.stdout
    out = spec.out
    check_folder_path(out, "the sweep folder")
    selected = select(spec.cells, only)
    statuses = existing_cells(spec, out)
    check_datasets(spec)
    check_cells(spec, local=not address)
    cpus = cpus if cpus is not None else spec.resources["cpus"]
    gpus = gpus if gpus is not None else spec.resources["gpus"]
    cores = machine_cores()
    if not address and cpus > cores:  # a local Ray has this machine's cores (a cluster's: checked once joined)
        raise ValueError(f"cells ask for {cpus} CPUs each ([resources] cpus or --cpus-per-cell), and this machine has "
                         f"{cores}; give at most {cores}, or run on a cluster with --address")
    if gpus > 1 and gpus != int(gpus):
        raise ValueError(f"gpus per cell {gpus}: give a fraction below 1 (cells share a GPU) or a whole number")
    sweep = Sweep(spec, out, selected, statuses)
    if dry_run:
        return _dry_run(sweep, statuses, stream)
    if not sweep.to_run():  # every picked cell is finished: nothing for Ray to do
        with driver_lock(out):
            sweep.write()
        print(render(f"sweep {spec.name}", sweep.rows()), file=stream)
        return _summary(sweep, stream)
    ray = import_ray()
    if address:
        check_reachable(address)  # before anything is made
    with driver_lock(out):
        make_devdata(spec, stream)
        started_ray = start_ray(ray, address, cores)
        try:
            return _run(ray, sweep, max_parallel, refresh, cpus, gpus, stream)
        finally:
            sweep.write()
            if started_ray:
                ray.shutdown()


def _dry_run(sweep: Sweep, statuses: dict, stream) -> int:
    runs = 0
    lines = [f"dry run of {sweep.spec.path}: sweep folder {sweep.out}"]
    for c in sweep.spec.cells:
        state = sweep.state[c.name]
        status = statuses.get(c.name)
        if state == "queued":
            runs += 1
            seen = last_metrics(sweep.out / c.name)
            what = ("retry (failed: " + sweep.error.get(c.name, "?") + ")" if (status or {}).get("state") == "failed"
                    else f"resume (last logged step {seen[0]})" if seen else "resume" if status else "new")
        else:
            what = {"skipped": "done: skipped", "done": "done (not picked by --only)"}.get(state, "not picked by --only")
        lines.append(f"  {c.name}  {what}")
    lines.append(f"{runs} of {len(sweep.spec.cells)} cells would run; settings of the first: "
                 f"{json.dumps(sweep.spec.cells[0].identity)}")
    print("\n".join(lines), file=stream)
    return 0


def _run(ray, sweep: Sweep, max_parallel, refresh, cpus, gpus, stream) -> int:
    resources = ray.cluster_resources()
    widest = max((n.get("Resources", {}).get("CPU", 0) for n in ray.nodes() if n.get("Alive")), default=0)
    if cpus > widest:
        raise ValueError(f"cells ask for {cpus} CPUs each, and the largest Ray node has {int(widest)}; "
                         "lower [resources] cpus (or --cpus-per-cell)")
    gpus_per_cell = gpus if resources.get("GPU", 0) > 0 else 0  # a CPU-only cluster runs cells on CPUs
    most_gpus = max((n.get("Resources", {}).get("GPU", 0) for n in ray.nodes() if n.get("Alive")), default=0)
    if gpus_per_cell > most_gpus:
        raise ValueError(f"cells ask for {gpus_per_cell:g} GPUs each, and the largest Ray node has {most_gpus:g}; "
                         "lower [resources] gpus (or --gpus-per-cell)")
    sweep.ray_info = {"address": ray.get_runtime_context().gcs_address, "nodes": sum(n.get("Alive", False) for n in ray.nodes()),
                      "cpus": resources.get("CPU", 0), "gpus": resources.get("GPU", 0), "cpus_per_cell": cpus,
                      "gpus_per_cell": gpus_per_cell}
    task = ray.remote(run_cell)
    pending, refs = sweep.to_run(), {}
    screen = Screen(stream, refresh)
    sweep.write()
    screen.show(sweep)
    while pending or refs:
        while pending and (max_parallel is None or len(refs) < max_parallel):
            c = pending.pop(0)
            attempt = uuid.uuid4().hex[:12]
            sweep.attempt[c.name] = attempt
            ref = task.options(num_cpus=cpus, num_gpus=gpus_per_cell, max_retries=MAX_RETRIES, name=c.name).remote(
                c.name, c.identity, dataset_argument(c.identity["dataset"]), str((sweep.out / c.name).resolve()),
                attempt, cpus)
            refs[ref] = c.name
        ready, _ = ray.wait(list(refs), num_returns=1, timeout=1.0)
        changed = bool(ready)
        for ref in ready:
            name = refs.pop(ref)
            try:
                result = ray.get(ref)
            except Exception as exc:  # noqa: BLE001  (a worker that died, a task Ray gave up on)
                result = {"state": "failed", "error": _error_of(exc)}
            sweep.state[name] = result["state"]
            if result["state"] == "done":
                sweep.result[name] = result
                sweep.error.pop(name, None)
            else:
                sweep.error[name] = result.get("error", "?")
        before = [sweep.state[n] for n in sweep.selected]
        sweep.refresh_running()
        if changed or before != [sweep.state[n] for n in sweep.selected]:
            sweep.write()
        screen.show(sweep)
    screen.show(sweep, final=True)
    return _summary(sweep, stream)


def _summary(sweep: Sweep, stream) -> int:
    failed = [n for n in sweep.selected if sweep.state[n] == "failed"]
    ran = [n for n in sweep.selected if sweep.state[n] == "done"]
    skipped = [n for n in sweep.selected if sweep.state[n] == "skipped"]
    print(f"sweep {sweep.spec.name}: {len(ran)} cell{'s' * (len(ran) != 1)} run, {len(skipped)} finished before "
          f"(skipped), {len(failed)} failed, in {duration(time.time() - sweep.started)}; {sweep.out / SWEEP_FILE}",
          file=stream)
    for n in failed:
        print(f"  failed: {n}: {sweep.error.get(n, '?')} (log: {sweep.out / n / cells_on_disk.LOG})", file=stream)
    if failed:
        print("rerun the same command to retry the failed cells; the finished ones are kept", file=stream)
    else:
        print(f"report: mango report {sweep.out}", file=stream)
    return 1 if failed else 0
