"""Where datasets live, for both task families: ``$MANGOBENCH_DATA`` or ``~/.mangobench/data``, one
``NAME.hdf5`` per task and its ``NAME-val.hdf5`` validation split beside it."""

from __future__ import annotations

import os
from pathlib import Path


def data_dir() -> Path:
    return Path(os.environ.get("MANGOBENCH_DATA") or "~/.mangobench/data").expanduser()


def split_path(path, split: str) -> Path:
    """``x.hdf5`` -> ``x-val.hdf5`` for ``split='val'``; the train path unchanged."""
    if split not in ("train", "val"):
        raise ValueError(f"split must be 'train' or 'val', got {split!r}")
    path = Path(path)
    return path if split == "train" else path.with_name(f"{path.stem}-val{path.suffix}")


def task_file(name: str, split: str = "train") -> Path:
    """The default file of task ``name``'s ``split``."""
    return split_path(data_dir() / f"{name}.hdf5", split)
