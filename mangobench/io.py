"""Small I/O helpers shared by every writer: atomic writes and video files."""

from __future__ import annotations

import contextlib
import os
from pathlib import Path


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
    import imageio.v2 as imageio
    import numpy as np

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
