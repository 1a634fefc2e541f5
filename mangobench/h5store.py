"""Format-neutral dataset storage: atomic HDF5 writes, validated reads, and a resumable pool of generator jobs.

Nothing here knows about mazes or robots; ``mango_loco.dataset_files``/``mango_loco.datagen`` (state datasets) and
``mango_manip`` (image datasets) build on it. Every problem with a file is raised as a one-line ``ValueError``
(or ``FileNotFoundError``) that starts with the file's path, so the CLI can print it as is.

Pool model: a generation run is a list of ``Job``s (e.g. a range of episodes). Each job runs in a worker
process and its result is written atomically to ``<parts_dir>/<job.id>.hdf5``; a rerun skips every job
whose part file already exists, so an interrupted run resumes from its finished jobs. ``merge_parts``
then streams the parts, in job order, into the final file (again atomically).
"""

from __future__ import annotations

import contextlib
import json
import os
import queue
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .io import atomic_path


# ----------------------------------------------------------------------------------------------- errors


def fail(path, problem: str, exc_type=ValueError):
    """Raise the one-line error every reader uses: ``<path>: <problem>``."""
    raise exc_type(f"{path}: {problem}")


# ------------------------------------------------------------------------------------------------ write


def encode_attr(value):
    """One attribute as HDF5 holds it: scalars, strings and flat arrays as they are; anything structured as
    JSON text (``decode_attr`` reads it back)."""
    if value is None:
        return ""
    if isinstance(value, (dict, list, tuple)):
        return json.dumps(value, sort_keys=True, default=str)
    if isinstance(value, Path):
        return str(value)
    return value


def decode_attr(value):
    """Inverse of the writer's encoding for one attribute (bytes -> str, JSON objects/lists -> Python)."""
    if isinstance(value, bytes):
        value = value.decode()
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, str) and value[:1] in ("{", "["):
        with contextlib.suppress(json.JSONDecodeError):
            return json.loads(value)
    return value


def create_dataset(h5, key, data=None, shape=None, dtype=None, compression="gzip", level=4, chunk_rows=None):
    """Create a row-chunked dataset (about 1 MiB chunks, or ``chunk_rows`` rows); ``compression=None`` for
    scratch files where CPU time matters more."""
    shape = data.shape if data is not None else shape
    dtype = data.dtype if data is not None else dtype
    kwargs = {}
    if compression and len(shape) and shape[0] > 0:
        row_bytes = int(np.prod(shape[1:], dtype=np.int64)) * np.dtype(dtype).itemsize
        rows = chunk_rows or max(1, min(shape[0], (1 << 20) // max(row_bytes, 1)))  # ~1 MiB chunks
        kwargs = dict(chunks=(rows,) + tuple(shape[1:]), compression=compression, shuffle=True)
        if compression == "gzip":
            kwargs["compression_opts"] = level
    if data is not None:
        return h5.create_dataset(key, data=data, **kwargs)
    return h5.create_dataset(key, shape=shape, dtype=dtype, **kwargs)


def write_h5(path, arrays: dict, attrs: dict | None = None, compression="gzip", level: int = 4, chunk_rows=None) -> Path:
    """Write ``arrays`` (keys may contain '/' for groups) and root ``attrs`` to ``path`` atomically.

    The file appears under its name only once it is complete, so a reader never sees a half-written file.
    """
    import h5py

    with atomic_path(path) as tmp:
        with h5py.File(tmp, "w") as h5:
            for key, value in arrays.items():
                create_dataset(h5, key, np.asarray(value), compression=compression, level=level, chunk_rows=chunk_rows)
            for key, value in (attrs or {}).items():
                h5.attrs[key] = encode_attr(value)
    return Path(path)


# ------------------------------------------------------------------------------------------------- read


@contextlib.contextmanager
def open_h5(path):
    """Open an HDF5 file for reading; missing, truncated or non-HDF5 files become one-line errors."""
    import h5py

    path = Path(path)
    if not path.is_file():
        fail(path, "no such file", FileNotFoundError)
    try:
        h5 = h5py.File(path, "r")
    except OSError as exc:
        fail(path, f"not a readable HDF5 file, probably truncated or corrupt ({_short(exc)}); regenerate it")
    try:
        yield h5
    finally:
        h5.close()


def _short(exc) -> str:
    return str(exc).splitlines()[0][:160] if str(exc) else type(exc).__name__


def list_keys(h5) -> list[str]:
    """All dataset paths in a file, e.g. ['actions', 'infos/success', ...]."""
    import h5py

    keys = []
    h5.visititems(lambda name, obj: keys.append(name) if isinstance(obj, h5py.Dataset) else None)
    return keys


def h5_shapes(path) -> dict:
    """{dataset path: shape} of every array in a file, without reading any data."""
    with open_h5(path) as h5:
        return {k: h5[k].shape for k in list_keys(h5)}


def check_finite_unread(path, keys, rows: int = 1 << 16) -> None:
    """NaN/inf check of arrays a reader does not keep, block by block so they never sit in memory whole."""
    with open_h5(path) as h5:
        for key in keys:
            ds = h5[key]
            if not np.issubdtype(ds.dtype, np.floating):
                continue
            for start in range(0, ds.shape[0], rows):
                try:
                    block = ds[start:start + rows]
                except (OSError, ValueError) as exc:
                    fail(path, f"cannot read {key!r}, the file is probably truncated ({_short(exc)}); regenerate it")
                check_finite(path, {key: block}, row_offset=start)


def read_h5(path, keys=None, attrs_only: bool = False) -> tuple[dict, dict]:
    """(arrays, attrs) of a file; reading errors (a truncated data block) name the file and the key."""
    with open_h5(path) as h5:
        attrs = {k: decode_attr(v) for k, v in h5.attrs.items()}
        arrays = {}
        if not attrs_only:
            for key in keys if keys is not None else list_keys(h5):
                if key not in h5:
                    continue
                try:
                    arrays[key] = h5[key][...]
                except (OSError, ValueError) as exc:
                    fail(path, f"cannot read {key!r}, the file is probably truncated ({_short(exc)}); regenerate it")
    return arrays, attrs


# ------------------------------------------------------------------------------------------- validation


def require_keys(path, present, required) -> None:
    missing = [k for k in required if k not in present]
    if missing:
        fail(path, f"missing key(s) {', '.join(missing)} (found: {', '.join(sorted(present)) or 'none'})")


def check_shape(path, key: str, array, shape: tuple) -> None:
    """``array``: an array or just its shape; ``shape`` may hold None for any size, e.g. (T, 29) or (None, 8)."""
    have = tuple(getattr(array, "shape", array))
    ok = len(have) == len(shape) and all(s is None or s == a for s, a in zip(shape, have))
    if not ok:
        want = "(" + ", ".join("N" if s is None else str(s) for s in shape) + ")"
        fail(path, f"{key!r} has shape {have}, expected {want}")


def check_finite(path, arrays: dict, keys=None, row_offset: int = 0) -> None:
    for key in keys if keys is not None else arrays:
        a = arrays.get(key)
        if a is not None and np.issubdtype(a.dtype, np.floating):
            bad = ~np.isfinite(a)
            if bad.any():
                row = row_offset + int(np.argwhere(bad)[0][0])
                fail(path, f"{key!r} contains {int(bad.sum())} NaN/inf value(s), the first at row {row}")


def check_episode_ends(path, terminals: np.ndarray, episode_ends: np.ndarray | None = None) -> np.ndarray:
    """Check that ``terminals`` (0/1 per step) and the explicit ``episode_ends`` agree; returns the ends."""
    t = np.asarray(terminals)
    if t.ndim != 1 or len(t) == 0:
        fail(path, f"'terminals' must be a non-empty 1-d array, got shape {t.shape}")
    if not np.isin(t, (0, 1)).all():
        fail(path, "'terminals' holds values other than 0 and 1")
    if t[-1] != 1:
        fail(path, "the last step is not terminal: the file ends inside an episode (truncated?)")
    ends = np.flatnonzero(t)
    if episode_ends is not None:
        e = np.asarray(episode_ends)
        if e.ndim != 1 or not np.array_equal(e, ends):
            where = _first_difference(e, ends)
            fail(path, f"'episode_ends' does not match 'terminals' ({where}); the file is inconsistent, regenerate it")
    return ends


def _first_difference(a: np.ndarray, b: np.ndarray) -> str:
    if a.ndim != 1:
        return f"episode_ends has shape {a.shape}"
    if len(a) != len(b):
        return f"{len(a)} episode ends vs {len(b)} terminal steps"
    i = int(np.flatnonzero(a != b)[0])
    return f"episode {i} ends at {int(a[i])} vs terminal step {int(b[i])}"


# ------------------------------------------------------------------------------------------- job pool


@dataclass
class Job:
    id: str  # file-name-safe and unique within a run, e.g. 'train-000000-000010'
    kwargs: dict = field(default_factory=dict)  # passed to the job function
    size: int = 1  # progress units this job will report (e.g. steps), for the bar's total


_PROGRESS_QUEUE = None


def _openblas_threads_api():
    """(get, set) of the OpenBLAS that numpy loaded in this process, or None (not Linux, other BLAS)."""
    import ctypes

    try:
        with open("/proc/self/maps") as f:
            libs = {line.split()[-1] for line in f if "openblas" in line.lower() and line.split()[-1].startswith("/")}
    except OSError:
        return None
    for path in sorted(libs):
        lib = ctypes.CDLL(path)  # already loaded: this only returns its handle
        for suffix in ("64_", ""):
            get, set_ = (getattr(lib, f"openblas_{n}_num_threads{suffix}", None) for n in ("get", "set"))
            if get is not None and set_ is not None:
                return get, set_
    return None


@contextlib.contextmanager
def single_threaded_blas():
    """Run with numpy's OpenBLAS on one thread: for the tiny per-step matmuls of a policy MLP, its threads only
    fight the simulator for the cores (measured: a 256-wide MLP forward 1.9 ms -> 0.13 ms on 2 busy cores)."""
    api = _openblas_threads_api()
    if api is None:
        yield
        return
    get, set_ = api
    before = get()
    set_(1)
    try:
        yield
    finally:
        set_(before)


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
    import h5py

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
    import glob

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
    from tqdm import tqdm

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
    import multiprocessing as mp
    from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait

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


# ------------------------------------------------------------------------------------------------ merge


def merge_parts(parts, out_path, attrs: dict | None = None, offset_keys: dict | None = None,
                compression="gzip", level: int = 4) -> Path:
    """Concatenate the parts' datasets along rows into ``out_path`` (atomic), streaming one part at a time.

    ``offset_keys`` maps a key holding row indices (e.g. ``{"episode_ends": "terminals"}``) to the key whose
    length counts rows: each part's indices are shifted by the rows of the parts before it.
    """
    import h5py

    parts = [Path(p) for p in parts]
    if not parts:
        raise ValueError(f"{out_path}: nothing to merge")
    offset_keys = offset_keys or {}
    lengths, layout = {}, None
    for p in parts:
        with open_h5(p) as h5:
            keys = list_keys(h5)
            these = {k: (h5[k].shape[1:], h5[k].dtype) for k in keys}
            if layout is None:
                layout = these
            elif these != layout:
                fail(p, f"its arrays {these} differ from the first part's {layout}; delete the parts and rerun")
            for k in keys:
                lengths[k] = lengths.get(k, 0) + h5[k].shape[0]
    with atomic_path(out_path) as tmp:
        with h5py.File(tmp, "w") as out:
            dsets = {k: create_dataset(out, k, shape=(lengths[k],) + tuple(s), dtype=d, compression=compression, level=level)
                     for k, (s, d) in layout.items()}
            cursor = dict.fromkeys(layout, 0)
            for p in parts:
                with open_h5(p) as h5:
                    for k in layout:
                        block = h5[k][...]
                        if k in offset_keys:
                            block = block + cursor[offset_keys[k]]
                        dsets[k][cursor[k]:cursor[k] + len(block)] = block
                    for k in layout:
                        cursor[k] += h5[k].shape[0]
            for key, value in (attrs or {}).items():
                out.attrs[key] = encode_attr(value)
    return Path(out_path)


def package_versions(*packages: str) -> dict:
    """Python's and the installed ``packages``' versions, for a dataset file's provenance attributes."""
    import sys
    from importlib import metadata

    out = {"python": sys.version.split()[0]}
    for pkg in packages:
        try:
            out[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            pass
    return out
