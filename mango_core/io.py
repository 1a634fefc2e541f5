"""Small I/O helpers shared by every writer: atomic writes, video files, and the checks that an output path
can be written, made before a command starts its work."""

from __future__ import annotations

import contextlib
import errno
import os
import tempfile
from pathlib import Path

import numpy as np


@contextlib.contextmanager
def atomic_path(path):
    """Yield a temporary sibling of ``path`` to write to; it replaces ``path`` only if the block succeeds.

    The temporary name keeps the suffix (``out.tmp-123.mp4``) so format detection by extension still works.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f"{path.stem}.tmp-{os.getpid()}{path.suffix}")
    try:
        yield tmp
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


def write_video(path, frames, fps: int = 20) -> Path:
    """Write RGB uint8 frames (T, H, W, 3) to an mp4 atomically; H and W are padded to even sizes for H.264."""
    import imageio.v2 as imageio  # 0.2 s (loaded 2-core machine): only the video writers need it

    frames = [np.asarray(f, dtype=np.uint8) for f in frames]
    if not frames:
        raise ValueError(f"no frames to write to {path}")
    h, w = frames[0].shape[:2]
    ph, pw = h % 2, w % 2
    if ph or pw:
        frames = [np.pad(f, ((0, ph), (0, pw), (0, 0))) for f in frames]
    with atomic_path(path) as tmp:
        with imageio.get_writer(tmp, fps=fps, codec="libx264", macro_block_size=1, quality=7) as writer:
            for f in frames:
                writer.append_data(f)
    return Path(path)


def check_writable_dir(path, flag: str = "--video-dir") -> Path:
    """Create folder ``path`` (with parents) and check that it is writable."""
    path = check_folder_path(path, flag)  # names a file in the way before mkdir says "Not a directory"
    try:
        path.mkdir(parents=True, exist_ok=True)
        probe = path / f".write-test-{os.getpid()}"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as exc:
        raise ValueError(f"{flag} {path} is not writable ({exc.strerror}); choose another folder") from None
    return path


def _check_can_create_in(folder: Path, flag: str, path: Path):
    # a real file, not os.access: root passes os.access everywhere, /proc included, and fails only on the write
    try:
        with tempfile.NamedTemporaryFile(dir=folder, prefix=".write-test-"):
            pass
    except OSError as exc:
        why = "it takes no new files" if exc.errno == errno.ENOENT else exc.strerror  # ENOENT: /proc, /sys
        raise ValueError(f"{flag} {path}: cannot write in {folder} ({why}); choose another path") from None


def _check_nearest_folder(path: Path, flag: str):
    """The nearest existing parent of ``path`` must be a folder that takes new files."""
    parent = next(p for p in path.parents if p.exists())  # "." or "/" at the latest
    if not parent.is_dir():
        raise ValueError(f"{flag} {path}: {parent} is a file, not a folder")
    _check_can_create_in(parent, flag, path)


def check_writable_file(path, flag: str) -> Path:
    """Check, without creating anything, that file ``path`` can be written: it is not a folder, no parent
    of it is a file, and its nearest existing folder takes new files (writers make the missing folders, so a
    refusal after this check leaves nothing behind)."""
    path = Path(path)
    if path.is_dir():
        raise ValueError(f"{flag} {path} is a folder; give a file name")
    _check_nearest_folder(path, flag)
    return path


def check_folder_path(path, flag: str) -> Path:
    """Check, without creating anything, that folder ``path`` could be made: it is not a file and no
    existing parent of it is a file (a run folder is only made once the work has started)."""
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise ValueError(f"{flag} {path} is a file, not a folder; choose a folder")
    if path.is_dir():
        _check_can_create_in(path, flag, path)
    else:
        _check_nearest_folder(path, flag)
    return path
