"""A disk cache of the expert's goal images, one file per task, camera setting and seed.

Every evaluation draws its episodes from the same evaluation seeds, and each episode's goal images come from
a run of the noise-free expert (``BimanualEnv.expert_goal_images``): about 100 control steps per lift-barrier
seed and more for place-food, some 13 % of a trained agent's 50-episode evaluation. The images are a function
of the seed and of everything that draws them, so they are kept under ``$MANGOBENCH_CACHE`` (default
``~/.mangobench/cache``) in a folder named by a fingerprint of that: this package's code and meshes, the
simulator, renderer and numpy versions, the GL backend, the image size and mesh set. A change to any of them
starts a new folder, so a stale image is never read. ``MANGOBENCH_CACHE=off`` turns the cache off.

The same run's states, ``qpos || qvel`` where each goal was first credited, and the agents' state vectors there
(``state_obs``) are kept beside them, one file per task and seed (``goal-states/``), for state observations and
per-stage resets (``BimanualEnv.expert_goal_states``); they do not depend on any camera setting.
"""

from __future__ import annotations

import functools
import hashlib
import os
import zipfile
from pathlib import Path

import numpy as np

from mango_core.io import atomic_path
from mango_core.paths import cache_dir

PACKAGE = Path(__file__).resolve().parent


def cache_root() -> Path | None:
    """The cache's folder, or None when ``MANGOBENCH_CACHE=off``."""
    return cache_dir()


@functools.lru_cache(maxsize=None)
def code_fingerprint() -> str:
    """sha256 over this package's files (code, task files, shipped light meshes) and the versions of what
    simulates and draws them."""
    import mujoco
    import robosuite

    h = hashlib.sha256()
    for path in sorted(p for p in PACKAGE.rglob("*") if p.is_file() and "__pycache__" not in p.parts):
        h.update(str(path.relative_to(PACKAGE)).encode())
        h.update(path.read_bytes())
    for part in (mujoco.__version__, robosuite.__version__, np.__version__, os.environ.get("MUJOCO_GL", "")):
        h.update(part.encode())
    return h.hexdigest()[:16]


def seed_file(task: str, seed: int, image_size: int, light: bool, effects: bool) -> Path | None:
    root = cache_root()
    if root is None:
        return None
    setting = f"{image_size}px-{'light' if light else 'full'}{'-effects' if effects else ''}"
    return root / "goal-images" / f"{task}-{setting}-{code_fingerprint()}" / f"seed-{seed}.npy"


def states_file(task: str, seed: int) -> Path | None:
    root = cache_root()
    return None if root is None else root / "goal-states" / f"{task}-{code_fingerprint()}" / f"seed-{seed}.npz"


def load(path: Path | None, shape: tuple) -> np.ndarray | None:
    """The cached images, or None when absent or unreadable (a truncated or foreign file is drawn again)."""
    if path is None or not path.is_file():
        return None
    try:
        images = np.load(path, allow_pickle=False)
    except (OSError, ValueError, EOFError):
        return None
    return images if images.shape == shape and images.dtype == np.uint8 else None


def load_states(path: Path | None, states_shape: tuple, vectors_shape: tuple):
    """(states, vectors) of a ``save_states`` file, or None when absent or unreadable (computed again)."""
    if path is None or not path.is_file():
        return None
    try:
        with np.load(path, allow_pickle=False) as f:
            states, vectors = f["states"], f["vectors"]
    except (OSError, ValueError, EOFError, KeyError, zipfile.BadZipFile):
        return None
    if (states.shape, states.dtype, vectors.shape, vectors.dtype) != (states_shape, np.float64, vectors_shape, np.float32):
        return None
    return states, vectors


def save_states(path: Path | None, states: np.ndarray, vectors: np.ndarray) -> None:
    if path is None:
        return
    try:
        with atomic_path(path) as tmp, open(tmp, "wb") as f:  # a file object: np.savez would append .npz to a name
            np.savez(f, states=states, vectors=vectors)
    except OSError:
        pass


def save(path: Path | None, images: np.ndarray) -> None:
    if path is None:
        return
    try:
        with atomic_path(path) as tmp:
            np.save(tmp, images, allow_pickle=False)
    except OSError:
        pass  # a read-only or full disk costs the next evaluation the expert run, nothing else
