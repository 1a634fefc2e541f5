"""Where datasets live, for both task families: ``$MANGOBENCH_DATA`` or ``~/.mangobench/data``, one
``NAME.hdf5`` per task and its ``NAME-val.hdf5`` validation split beside it; and where the goal-image cache
lives: ``$MANGOBENCH_CACHE`` or ``~/.mangobench/cache`` (``off``: no cache)."""

from __future__ import annotations

import os
from pathlib import Path

CACHE_OFF = "off"


def _folder_of(variable: str, default: str, unset_hint: str) -> Path:
    """The folder ``$variable`` names (``default`` when unset or empty); a file in its place, or above it, is
    a ValueError naming the variable, not a NotADirectoryError from the first write."""
    value = os.environ.get(variable) or ""
    path = Path(value or default).expanduser()
    found = next((p for p in (path, *path.parents) if p.exists()), None)
    if found is not None and not found.is_dir():
        named = f"{variable}={value}" if value else f"the default {variable} ({default})"
        raise ValueError(f"{named}: {found} is a file, not a folder; point {variable} at a folder{unset_hint}")
    return path


def data_dir() -> Path:
    return _folder_of("MANGOBENCH_DATA", "~/.mangobench/data", " (unset: ~/.mangobench/data)")


def cache_dir() -> Path | None:
    """The goal-image cache's folder, or None when ``MANGOBENCH_CACHE=off``."""
    if (os.environ.get("MANGOBENCH_CACHE") or "").strip().lower() == CACHE_OFF:
        return None
    return _folder_of("MANGOBENCH_CACHE", "~/.mangobench/cache", ", or set MANGOBENCH_CACHE=off")


def split_path(path, split: str) -> Path:
    """``x.hdf5`` -> ``x-val.hdf5`` for ``split='val'``; the train path unchanged."""
    if split not in ("train", "val"):
        raise ValueError(f"split must be 'train' or 'val', got {split!r}")
    path = Path(path)
    return path if split == "train" else path.with_name(f"{path.stem}-val{path.suffix}")


def task_file(name: str, split: str = "train") -> Path:
    """The default file of task ``name``'s ``split``."""
    return split_path(data_dir() / f"{name}.hdf5", split)
