"""Format-neutral HDF5 storage: atomic writes, validated reads, and merging part files into one.

Nothing here knows about mazes or robots; ``mango_loco.dataset_files``/``mango_loco.datagen`` (state datasets) and
``mango_manip`` (image datasets) build on it. Every problem with a file is raised as a one-line ``ValueError``
(or ``FileNotFoundError``) that starts with the file's path, so the CLI can print it as is.
"""

from __future__ import annotations

import contextlib
import json
import sys
from importlib import metadata
from pathlib import Path

import numpy as np

from .io import atomic_path

# h5py (0.25-0.33 s to import, measured on a loaded 2-core machine) is imported inside the functions that
# open files: this module is read by every dataset module, so `import mango_loco` and `mango envs` would pay it.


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
    out = {"python": sys.version.split()[0]}
    for pkg in packages:
        try:
            out[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            pass
    return out
