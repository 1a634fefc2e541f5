"""A resumable pool of generator jobs, each writing its result to an HDF5 part file.

A generation run is a list of ``Job``s (e.g. a range of episodes). Each job runs in a worker process and
its result is written atomically to ``<parts_dir>/<job.id>.hdf5``; a rerun skips every job whose part file
already exists, so an interrupted run resumes from its finished jobs. ``hdf5.merge_parts`` then streams the
parts, in job order, into the final file (again atomically).
"""

from __future__ import annotations

import glob
import multiprocessing as mp
import os
import queue
import time
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import dataclass, field
from pathlib import Path

import h5py
from tqdm import tqdm

from .blas import single_threaded_blas
from .hdf5 import write_h5

# ------------------------------------------------------------------------------------------- job pool


@dataclass
class Job:
    id: str  # file-name-safe and unique within a run, e.g. 'train-000000-000010'
    kwargs: dict = field(default_factory=dict)  # passed to the job function
    size: int = 1  # progress units this job will report (e.g. steps), for the bar's total


_PROGRESS_QUEUE = None


def _worker_init(q, env_vars):
    global _PROGRESS_QUEUE
    _PROGRESS_QUEUE = q
    os.environ.update(env_vars)  # for subprocesses a job may start; this process got them at spawn


def _report(n: int) -> None:
    if _PROGRESS_QUEUE is not None:
        _PROGRESS_QUEUE.put(n)


def _run_job(fn, job: Job, out_path: str, part_compression) -> str:
    with single_threaded_blas():
        arrays, attrs = fn(_report, **job.kwargs)
    write_h5(out_path, arrays, attrs, compression=part_compression)
    return out_path


def part_path(parts_dir, job: Job) -> Path:
    return Path(parts_dir) / f"{job.id}.hdf5"


def finished_jobs(parts_dir, jobs) -> list[Job]:
    """Jobs whose part file exists and opens (writes are atomic, so existing means complete)."""
    done = []
    for job in jobs:
        p = part_path(parts_dir, job)
        if p.is_file():
            try:
                with h5py.File(p, "r"):
                    done.append(job)
            except OSError:
                p.unlink()  # unreadable leftover (disk trouble): redo that job
    return done


def check_other_parts(out, parts_dir):
    """Refuse to start ``out`` beside the parts folder of an interrupted run with other settings (another
    digest): that run's parts would otherwise stay on disk unmentioned, never resumed nor removed."""
    out = Path(out)
    others = sorted(str(p) for p in out.parent.glob(f"{glob.escape(out.name)}.parts-*") if p.is_dir() and p != Path(parts_dir))
    if others:
        raise ValueError(f"{', '.join(others)}: the parts of an interrupted generation of {out} with other arguments; "
                         f"rerun that command to finish it, or delete {'them' if len(others) > 1 else 'it'} to start this one")


def run_jobs(fn, jobs: list[Job], parts_dir, workers: int = 1, desc: str = "generate", unit: str = "step",
             progress: bool = True, part_compression=None, env_vars: dict | None = None) -> dict:
    """Run ``fn(report, **job.kwargs) -> (arrays, attrs)`` for every unfinished job, each result to its part file.

    ``fn`` must be a module-level function (workers are spawned processes) and should call ``report(n)`` as it
    makes progress. ``workers == 1`` runs in this process. Returns ``{"parts": [paths in job order],
    "reused": number of jobs found finished, "reused_ids", "size_run": progress units run now, "wall_s"}``.
    On an exception or Ctrl-C the finished parts stay, and the next call with the same ``parts_dir`` picks up from them.
    """
    parts_dir = Path(parts_dir)
    parts_dir.mkdir(parents=True, exist_ok=True)
    for stale in parts_dir.glob("*.tmp-*"):  # left by a killed worker mid-write
        stale.unlink(missing_ok=True)
    ids = [j.id for j in jobs]
    if len(set(ids)) != len(ids):
        raise ValueError("job ids must be unique")
    done = {j.id for j in finished_jobs(parts_dir, jobs)}
    todo = [j for j in jobs if j.id not in done]
    total = sum(j.size for j in jobs)
    bar = tqdm(total=total, initial=sum(j.size for j in jobs if j.id in done), desc=desc, unit=unit,
               disable=not progress, dynamic_ncols=True, smoothing=0.05)
    if done and progress:
        bar.write(f"{desc}: resuming, {len(done)}/{len(jobs)} parts already in {parts_dir}")
    start = time.perf_counter()
    try:
        if workers <= 1 or len(todo) <= 1:
            global _PROGRESS_QUEUE
            previous = _PROGRESS_QUEUE
            _PROGRESS_QUEUE = None
            try:
                for job in todo:
                    with single_threaded_blas():
                        arrays, attrs = fn(bar.update, **job.kwargs)
                    write_h5(part_path(parts_dir, job), arrays, attrs, compression=part_compression)
            finally:
                _PROGRESS_QUEUE = previous
        else:
            _run_pool(fn, todo, parts_dir, workers, bar, part_compression, env_vars or {})
    finally:
        bar.close()
    return {"parts": [part_path(parts_dir, j) for j in jobs], "reused": len(done), "reused_ids": sorted(done),
            "size_run": sum(j.size for j in todo), "wall_s": time.perf_counter() - start}


def _run_pool(fn, todo, parts_dir, workers, bar, part_compression, env_vars):
    # spawn, not fork: the parent may hold MuJoCo/GL/torch state that must not be duplicated into children.
    ctx = mp.get_context("spawn")
    q = ctx.Queue()
    # One simulator per core: a worker's BLAS/torch must not start threads of their own.
    env = {"OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", **env_vars}
    saved = {k: os.environ.get(k) for k in env}
    os.environ.update(env)  # spawned children copy the environment at start, before they import numpy/torch
    try:
        pool = ProcessPoolExecutor(max_workers=min(workers, len(todo)), mp_context=ctx, initializer=_worker_init,
                                   initargs=(q, env))
        futures = {pool.submit(_run_job, fn, job, str(part_path(parts_dir, job)), part_compression) for job in todo}
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
    try:
        pending = futures
        while pending:
            finished, pending = wait(pending, timeout=0.2, return_when=FIRST_COMPLETED)
            _drain(q, bar)
            for fut in finished:
                fut.result()  # re-raise a worker's exception here
        _drain(q, bar)
    except BaseException:
        for fut in futures:
            fut.cancel()
        pool.shutdown(wait=True, cancel_futures=True)
        raise
    pool.shutdown(wait=True)


def _drain(q, bar) -> None:
    while True:
        try:
            bar.update(q.get_nowait())
        except queue.Empty:
            return
