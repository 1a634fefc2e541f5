"""Locomotion dataset files: the HDF5 format, where files live, validation, and the multi-agent loader.

A file holds one split of one task's dataset as flat global arrays in time order (OGBench's compact layout,
see ``mango_core.multiagent_dataset``): row ``t`` is the observation before step ``t``, the action taken at it, and
``terminals[t] == 1`` exactly at each episode's last row. Per-agent views are *not* stored; the loader cuts
them from the global arrays through ``mango_loco.partitions`` so every factorization reads the same file.

Official OGBench ``.npz`` files (``observations``, ``actions``, ``terminals``, optionally ``qpos``/``qvel``)
load through the same path and the same checks.
"""

from __future__ import annotations

import functools
import os
import warnings
import zipfile
from pathlib import Path

import numpy as np

from mango_core.hdf5 import check_episode_ends, check_finite, check_finite_unread, check_shape, fail, h5_shapes, read_h5, require_keys

from mango_core.multiagent_dataset import from_global_arrays
from mango_core.paths import split_path, task_file

from . import tasks
from .partitions import resolve

FORMAT = "mangobench-loco-v1"
REQUIRED_KEYS = ("observations", "actions", "terminals", "qpos", "qvel", "episode_ends")
NPZ_REQUIRED_KEYS = ("observations", "actions", "terminals")
NPZ_LABELS = ("name", "agent_conf")  # string entries of a `mango devdata` file
VIEW_KEYS = ("observations", "actions", "terminals", "episode_ends")  # what the multi-agent view needs
OGBENCH_DIR = Path("~/.ogbench/data")
MANIP_FORMAT_PREFIX = "mangobench-manip-"  # mango_manip.dataset_files' files (not imported: it needs robosuite)


def default_path(name: str, split: str = "train") -> Path:
    tasks.family(name)  # ValueError listing the valid tasks
    return task_file(name, split)


def find_file(name_or_path, split: str = "train") -> Path:
    """A task name resolves to our HDF5 file, else an official OGBench ``.npz``; anything else is a path
    (with ``split='val'``, a train file's path stands for its ``-val`` sibling)."""
    if not isinstance(name_or_path, (str, os.PathLike)):
        raise ValueError(f"a locomotion dataset is a task name or a file path (str or Path), got "
                         f"{type(name_or_path).__name__} {name_or_path!r}")
    if str(name_or_path) in tasks.LOCO_TASKS:
        name = str(name_or_path)
        ours = default_path(name, split)
        ogb = split_path(OGBENCH_DIR.expanduser() / f"{name}.npz", split)
        for candidate in (ours, ogb):
            if candidate.is_file():
                return candidate
        raise FileNotFoundError(
            f"no {split} dataset for {name} at {ours} or {ogb}; generate it with `mango datagen {name}`"
        )
    if split not in ("train", "val"):  # a path is read whatever the split; any other split would be ignored
        raise ValueError(f"split must be 'train' or 'val', got {split!r}")
    path = Path(name_or_path).expanduser()
    if split == "val" and not path.stem.endswith("-val"):  # the train file's path names its val sibling
        path = split_path(path, "val")
    if path.is_dir():
        raise ValueError(f"{path} is a folder, not a dataset file; give a file in it (.hdf5 or .npz) or a task name")
    if path.suffix in (".pt", ".pth") and path.is_file():
        raise ValueError(f"{path} is a checkpoint, not a dataset file; give a dataset (.hdf5 or .npz, "
                         "from `mango datagen`) or a task name")
    if not path.is_file():
        hint = "" if path.suffix in (".hdf5", ".h5", ".npz") else f" (task names: {', '.join(tasks.LOCO_TASKS)})"
        raise FileNotFoundError(f"{path}: no such dataset file{hint}")
    return path


@functools.lru_cache(maxsize=None)
def task_model(name: str):
    """The MuJoCo model of a task's ogbench env (joint layout, dims); built once per process."""
    env = tasks.make_ogbench(tasks.ogbench_env_id(name))
    model = env.unwrapped.model
    maze_map = np.array(env.unwrapped.maze_map)
    env.close()
    return model, maze_map


def expected_dims(name: str) -> dict:
    model, _ = task_model(name)
    fam = tasks.family(name)
    obs = model.nq if fam == "pointmaze" else model.nq + model.nv  # point obs = qpos; ant obs = qpos ‖ qvel
    return {"observations": obs, "actions": model.nu, "qpos": model.nq, "qvel": model.nv}


def _name_of(path: Path, attrs: dict) -> str:
    name = attrs.get("name")
    if not name:  # OGBench npz: the name is the file name
        stem = path.stem[:-4] if path.stem.endswith("-val") else path.stem
        name = stem
    if name not in tasks.LOCO_TASKS:
        fail(path, f"cannot tell which task it holds ({name!r} is not a locomotion task); name the file <task>.npz")
    return name


def _read_npz(path: Path) -> tuple[dict, dict]:
    try:
        with np.load(path, allow_pickle=False) as f:
            arrays = {k: f[k] for k in f.files}
    except (zipfile.BadZipFile, EOFError, OSError, ValueError) as exc:
        fail(path, f"not a readable .npz file, probably truncated or corrupt ({str(exc).splitlines()[0][:120]})")
    # `mango devdata` files say what they hold; official OGBench files are named by their task instead
    attrs = {k: str(arrays.pop(k)) for k in NPZ_LABELS if k in arrays}
    return arrays, attrs


def validate(path, arrays: dict, attrs: dict, name: str, shapes: dict | None = None) -> np.ndarray:
    """Every check a file must pass before anything trains on it; returns the episode ends.

    ``arrays`` may be a subset of the file (``shapes`` then gives every key's shape): the keys not read
    are checked for presence and shape only.
    """
    ours = path.suffix != ".npz"
    shapes = {k: a.shape for k, a in arrays.items()} if shapes is None else shapes
    require_keys(path, shapes, REQUIRED_KEYS if ours else NPZ_REQUIRED_KEYS)
    dims = expected_dims(name)
    n = shapes["terminals"][0] if len(shapes["terminals"]) else 0
    check_shape(path, "terminals", shapes["terminals"], (None,))
    for key in ("observations", "actions", "qpos", "qvel"):
        if key in shapes:
            check_shape(path, key, shapes[key], (n, dims[key]))
    check_finite(path, arrays)
    acts = arrays.get("actions")
    if acts is not None and acts.size and (acts.min() < -1.0 - 1e-6 or acts.max() > 1.0 + 1e-6):
        fail(path, f"'actions' leave [-1, 1] (min {acts.min():.3g}, max {acts.max():.3g})")
    ends = check_episode_ends(path, arrays["terminals"].astype(np.int64), arrays.get("episode_ends"))
    if ours:
        if attrs.get("format") != FORMAT:
            fail(path, f"format attribute is {attrs.get('format')!r}, expected {FORMAT!r}")
        for key, want in (("num_steps", n), ("num_episodes", len(ends))):
            if key in attrs and int(attrs[key]) != want:
                fail(path, f"attribute {key}={attrs[key]} but the arrays hold {want}; the file is inconsistent")
    return ends


def load_arrays(name_or_path, split: str = "train", keys=None) -> tuple[dict, dict]:
    """Validated global arrays and attributes of a dataset file: ``(arrays, attrs)``; attrs has 'path', 'name'.

    ``keys`` limits what is read (``terminals`` and ``episode_ends`` always are); every key is still checked
    for presence and shape, and every array read for NaN/inf.
    """
    path = find_file(name_or_path, split)
    if path.suffix == ".npz":
        arrays, attrs = _read_npz(path)
        shapes = None
    else:
        shapes = h5_shapes(path)
        fmt = str(read_h5(path, attrs_only=True)[1].get("format", ""))
        if fmt.startswith(MANIP_FORMAT_PREFIX):  # its arrays are per-agent groups: say what it is, not what is missing
            fail(path, f"is a manipulation dataset ({fmt}), not a locomotion one; load it with "
                       "mangobench.loading.load_dataset or mango_manip.dataset_files.load_multiagent")
        if keys is not None:
            keys = list(dict.fromkeys([*keys, "terminals", "episode_ends"]))
        arrays, attrs = read_h5(path, keys)
    name = _name_of(path, attrs)
    ends = validate(path, arrays, attrs, name, shapes)
    if shapes is not None:
        check_finite_unread(path, [k for k in shapes if k not in arrays])
    if "episode_ends" not in arrays:
        arrays["episode_ends"] = ends
    attrs = {**attrs, "path": str(path), "name": name}
    return arrays, attrs


def load_dataset(name_or_path, agent_conf: str | None = None, split: str = "train"):
    """The multi-agent view (``mango_core.multiagent_dataset.MultiAgentDataset``) of a locomotion dataset.

    ``agent_conf`` may be left out where the file or the task has only one (a `mango devdata` file, pointmaze).

    ``name_or_path``: a task name (looked up in ``$MANGOBENCH_DATA``/``~/.mangobench/data``, then in
    ``~/.ogbench/data``) or a path to an ``.hdf5``/``.npz`` file (``mango_loco.datagen.load_or_generate``
    makes the small quickstart dataset first when a task has none yet).
    """
    arrays, attrs = load_arrays(name_or_path, split, keys=VIEW_KEYS)
    name = attrs["name"]
    agent_conf = _agent_conf(attrs["path"], name, attrs.get("agent_conf"), agent_conf)
    if attrs.get("small_default"):
        warnings.warn(
            f"{attrs['path']} is the {attrs.get('num_episodes')}-episode quickstart dataset; "
            f"run `mango datagen {name}` for the full one", stacklevel=2,
        )
    model, _ = task_model(name)
    partition = resolve(tasks.family(name), agent_conf, model)
    meta = {**attrs, "split": attrs.get("split", split)}
    return from_global_arrays(name, agent_conf, partition, arrays["observations"], arrays["actions"],
                              arrays["terminals"], meta=meta)


def describe(name_or_path, agent_conf: str | None = None) -> tuple[str, str]:
    """(task, agent_conf) that ``load_dataset`` would give, from the task's name or the file's labels, without
    reading its arrays (a task name needs no file: loading it may make the quickstart one)."""
    if str(name_or_path) in tasks.LOCO_TASKS:
        return str(name_or_path), _agent_conf(name_or_path, str(name_or_path), None, agent_conf)
    path = find_file(name_or_path)
    if path.suffix == ".npz":
        try:
            with np.load(path, allow_pickle=False) as f:
                attrs = {k: str(f[k]) for k in NPZ_LABELS if k in f.files}
        except (zipfile.BadZipFile, EOFError, OSError, ValueError) as exc:
            fail(path, f"not a readable .npz file, probably truncated or corrupt ({str(exc).splitlines()[0][:120]})")
    else:
        attrs = read_h5(path, attrs_only=True)[1]
    name = _name_of(path, attrs)
    return name, _agent_conf(path, name, attrs.get("agent_conf"), agent_conf)


def _agent_conf(path, name: str, saved: str | None, agent_conf: str | None) -> str:
    """The factorization a dataset loads with: the file's own (``saved``, a `mango devdata` file's), the one
    asked for, or the task's only one."""
    if saved is not None and agent_conf not in (None, saved):
        fail(path, f"holds agent_conf {saved!r}, not {agent_conf!r}; pass --agent-conf {saved}")
    agent_conf = tasks.default_conf(name, agent_conf if saved is None else saved)
    tasks.check_conf(name, agent_conf)
    return agent_conf


# ------------------------------------------------------------------------------------------- statistics


def cells_of(maze_xy_to_ij, xy: np.ndarray) -> np.ndarray:
    """Maze cell (i, j) of every xy row, through ogbench's own ``xy_to_ij``.

    Cell borders lie on even integers, so all points of one unit square ``floor(xy)`` share a cell: convert
    each distinct square once (a few hundred calls) instead of every row.
    """
    squares, inverse = np.unique(np.floor(xy).astype(np.int64), axis=0, return_inverse=True)
    ij = np.array([maze_xy_to_ij(s + 0.5) for s in squares], dtype=np.int64).reshape(-1, 2)
    return ij[inverse.reshape(-1)]


def stats(name_or_path, split: str = "train") -> dict:
    """Figures a user checks a dataset by: sizes, share of free maze cells visited, goal success."""
    # actions are read too, only to be validated: a file `mango train` refuses must not pass here
    arrays, attrs = load_arrays(name_or_path, split, keys=("observations", "actions", "qpos", "infos/success"))
    name = attrs["name"]
    ends = arrays["episode_ends"]
    obs = arrays["observations"]
    env = tasks.make_ogbench(tasks.ogbench_env_id(name))
    maze = env.unwrapped
    free = {tuple(c) for c in np.argwhere(maze.maze_map == 0)}
    cells = {tuple(c) for c in cells_of(maze.xy_to_ij, obs[:, :2])} & free
    out = {
        "path": attrs["path"], "name": name, "recipe": attrs.get("recipe", tasks.parse(name)[2]),
        "episodes": int(len(ends)), "steps": int(len(obs)), "transitions": int(len(obs) - len(ends)),
        "cells_visited": len(cells), "free_cells": len(free), "cells_visited_share": len(cells) / len(free),
    }
    if tasks.family(name) == "antsoccer":
        ball_xy = arrays["qpos"][:, maze.model.joint("ball_root").qposadr[0]:][:, :2]
        ball = {tuple(c) for c in cells_of(maze.xy_to_ij, ball_xy)} & free
        out["ball_cells_visited_share"] = len(ball) / len(free)
    env.close()
    success = arrays.get("infos/success")
    if success is not None and out["recipe"] != "explore":
        starts = np.concatenate([[0], ends[:-1] + 1])
        success = success.astype(np.int64)
        per_episode = np.add.reduceat(success, starts)
        before = np.concatenate([[0], success[:-1]])
        before[starts] = 0  # an arrival is a rising edge of success within one episode
        arrivals = np.add.reduceat(success * (1 - before), starts)
        out["episode_success"] = float(np.mean(per_episode > 0))  # reached (at least) its first goal
        if out["recipe"] == "navigate":  # stitch has one goal: its "arrivals" would count wobbles in and out
            out["goals_reached_per_episode"] = float(np.mean(arrivals))
    for key in ("seed", "noise", "controller", "expert_sha256", "dribbler_sha256", "small_default"):
        if key in attrs:
            out[key] = attrs[key]
    return out
