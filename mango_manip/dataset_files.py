"""Manipulation dataset files (``format = "mangobench-manip-v2"``): layout, validated loading, merging.

v2 images come from the agent cameras' light meshes (``light_meshes.py``); v1 files, drawn with the full
meshes, are refused with the command that regenerates them, so the two are never mixed in training.

Flat arrays in time order, episodes back to back; row ``t`` holds what each agent saw before step ``t``
and the action it took there; ``terminals[t] == 1`` at each episode's last row. Keys (T rows, E episodes):

  images/agent_i   (T, 64, 64, 3) uint8   agent i's head-camera image (gzip, one chunk per 64 rows)
  proprio/agent_i  (T, 23) float32        agent i's joints, fingers and gripper pose (env.PROPRIO_DIM)
  actions/agent_i  (T, 8) float32         agent i's 7 joint deltas + gripper, in [-1, 1], noise included
  qpos, qvel       (T, nq), (T, nv) float64  simulator state before step t: restore it to re-render
  stages           (T,) int8              goals reached, in order, before step t (0..5)
  holds            (T, 5) uint8           which goal predicates hold before step t
  terminals        (T,) uint8             1 at each episode's last row
  episode_ends     (E,) int64             row of each episode's last step == flatnonzero(terminals)
  episode_seeds    (E,) int64             the env seed each episode was reset with (its goal images' seed)
  episode_attempts (E,) int64             attempt number within the split's random stream

Root attributes: format, name, split, num_episodes, num_steps, seed, noise, jitter, attempts, successes,
expert_success_rate (before filtering), keep_failed, max_episode_steps, generator, expert_version (the task's
``spec.expert_version``; files written before it existed carry ``expert_sha256``, a checksum of the expert's
source files, instead: see ``expert_version``), versions, created_utc, command.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from mango_core.hdf5 import (check_episode_ends, check_finite, check_shape, create_dataset, encode_attr, fail, open_h5,
                             read_h5, require_keys)
from mango_core.io import atomic_path
from mango_core.multiagent_dataset import MultiAgentDataset
from mango_core.paths import split_path, task_file

from .state_obs import PROPRIO_DIM, state_vectors
from .tasks import TASKS, declared_expert_version

FORMAT = "mangobench-manip-v2"
FORMAT_PREFIX = "mangobench-manip-"
AGENTS = ("agent_0", "agent_1")
IMAGE_CHUNK_ROWS = 64


def keys():
    per_agent = [f"{g}/{a}" for g in ("images", "proprio", "actions") for a in AGENTS]
    return per_agent + ["qpos", "qvel", "stages", "holds", "terminals", "episode_ends", "episode_seeds", "episode_attempts"]


STEP_KEYS = [k for k in keys() if not k.startswith("episode_")]
EPISODE_KEYS = ["episode_ends", "episode_seeds", "episode_attempts"]


# Until the tasks declared an expert version, files recorded ``expert_sha256``, the sha256 of the bytes of
# expert.py, arena.py and tasks/*.py. This is its value for the code that became version 1 of both tasks'
# experts (the same actions and goals on every seed); files with another checksum came from older code.
EXPERT_SHA256_OF_VERSION_1 = "ddaa7a37a93cc240ac13e33747761f0851c1703ad9aaadbb1c75034fe9a6aab1"


def expert_version(attrs) -> int | None:
    """The expert version a file's demonstrations came from (compare ``task_spec(name).expert_version``);
    None for a file from code older than version 1."""
    if "expert_version" in attrs:
        return int(attrs["expert_version"])
    return 1 if attrs.get("expert_sha256") == EXPERT_SHA256_OF_VERSION_1 else None


def check_expert_version(path, attrs):
    """Refuse a file whose demonstrations came from another version of its task's expert: a version changes
    what the expert does (place-food's 4 its timing) or the task itself (its 3 moved the food and changed the
    lid's stage), so results from such a file would be reported as this release's without being its."""
    if attrs.get("name") not in TASKS:
        return  # not a manipulation file, or another task's: load() names the problem
    made, current = expert_version(attrs), declared_expert_version(attrs["name"])
    if made != current:
        made_by = f"expert version {made}" if made is not None else "an expert older than version 1"
        fail(path, f"was made by {attrs['name']}'s {made_by}, this release's is {current} (the expert or the "
                   f"task changed: docs/manipulation.md); regenerate it with `mango datagen {attrs['name']}`")


def _create(h5, key, shape, dtype):
    rows = IMAGE_CHUNK_ROWS if len(shape) == 4 else 4096  # image chunks of a few frames: reads gather rows
    return create_dataset(h5, key, shape=shape, dtype=dtype, chunk_rows=min(rows, shape[0]) or None)


def write_episodes(path, episodes, attrs):
    """Write a list of episode dicts (step arrays + ``seed``/``attempt``) as one file, atomically."""
    import h5py  # inside, as in mango_core.hdf5: `mango envs` and the loaders import this module (h5py 0.25-0.33 s)

    lengths = [len(e["terminals"]) for e in episodes]
    total = sum(lengths)
    with atomic_path(path) as tmp:
        with h5py.File(tmp, "w") as h5:
            first = episodes[0] if episodes else None
            for k in STEP_KEYS:
                shape = (total,) + (first[k].shape[1:] if first is not None else ())
                dtype = first[k].dtype if first is not None else np.float32
                ds = _create(h5, k, shape, dtype)
                row = 0
                for e in episodes:
                    ds[row:row + len(e[k])] = e[k]
                    row += len(e[k])
            h5.create_dataset("episode_ends", data=np.cumsum(lengths, dtype=np.int64) - 1)
            h5.create_dataset("episode_seeds", data=np.array([e["seed"] for e in episodes], dtype=np.int64))
            h5.create_dataset("episode_attempts", data=np.array([e["attempt"] for e in episodes], dtype=np.int64))
            for k, v in attrs.items():
                h5.attrs[k] = encode_attr(v)
    return Path(path)


def read_episodes(path):
    """The episodes of a file (part or final) as a list of dicts, the inverse of ``write_episodes``."""
    arrays, attrs = read_h5(path)
    ends = arrays["episode_ends"]
    starts = np.concatenate([[0], ends[:-1] + 1]) if len(ends) else ends
    out = []
    for j, (s, e) in enumerate(zip(starts, ends)):
        ep = {k: arrays[k][s:e + 1] for k in STEP_KEYS}
        ep["seed"], ep["attempt"] = int(arrays["episode_seeds"][j]), int(arrays["episode_attempts"][j])
        out.append(ep)
    return out, attrs


def validate(path, arrays, attrs, name=None, nq=None, nv=None, image_size=64, images=True):
    """Every check a manipulation file must pass; returns the episode ends. Errors name the file and the problem.
    ``images=False``: the images were not read (state observations) and are not checked."""
    fmt = str(attrs.get("format"))
    if fmt.startswith(FORMAT_PREFIX) and fmt != FORMAT:
        fail(path, f"is a {fmt} file, whose images were drawn with the old full-mesh agent cameras; regenerate it "
                   f"with `mango datagen {attrs.get('name', 'TASK')}` (this release writes {FORMAT})")
    if fmt != FORMAT:
        fail(path, f"format attribute is {attrs.get('format')!r}, expected {FORMAT!r}; not a manipulation dataset")
    if name is not None and attrs.get("name") != name:
        fail(path, f"holds task {attrs.get('name')!r}, expected {name!r}")
    require_keys(path, arrays, keys() if images else [k for k in keys() if not k.startswith("images/")])
    n = len(arrays["terminals"])
    for a in AGENTS:
        check_shape(path, f"proprio/{a}", arrays[f"proprio/{a}"], (n, PROPRIO_DIM))
        check_shape(path, f"actions/{a}", arrays[f"actions/{a}"], (n, 8))
        if not images:
            continue
        check_shape(path, f"images/{a}", arrays[f"images/{a}"], (n, image_size, image_size, 3))
        if arrays[f"images/{a}"].dtype != np.uint8:
            fail(path, f"'images/{a}' has dtype {arrays[f'images/{a}'].dtype}, expected uint8")
    check_shape(path, "qpos", arrays["qpos"], (n, nq))
    check_shape(path, "qvel", arrays["qvel"], (n, nv))
    check_shape(path, "stages", arrays["stages"], (n,))
    check_shape(path, "holds", arrays["holds"], (n, None))
    check_finite(path, arrays)
    for a in AGENTS:
        act = arrays[f"actions/{a}"]
        if np.abs(act).max(initial=0.0) > 1.0 + 1e-6:
            fail(path, f"'actions/{a}' has values outside [-1, 1] (max |a| = {np.abs(act).max():.3g})")
    ends = check_episode_ends(path, arrays["terminals"], arrays["episode_ends"])
    for k in ("episode_seeds", "episode_attempts"):
        if len(arrays[k]) != len(ends):
            fail(path, f"{k!r} has {len(arrays[k])} entries for {len(ends)} episodes")
    if int(attrs.get("num_episodes", len(ends))) != len(ends):
        fail(path, f"num_episodes attribute says {attrs.get('num_episodes')}, the arrays hold {len(ends)} episodes")
    stages = arrays["stages"]
    if stages.min(initial=0) < 0 or stages.max(initial=0) > arrays["holds"].shape[1]:
        fail(path, f"'stages' values must be in 0..{arrays['holds'].shape[1]}")
    return ends


def load(path, name=None, images=True):
    """(arrays, attrs) of a validated manipulation dataset file; ``images=False`` leaves the images unread."""
    path = Path(path).expanduser()
    arrays, attrs = read_h5(path, keys=None if images else [k for k in keys() if not k.startswith("images/")])
    task = name or attrs.get("name")
    if task not in TASKS:
        fail(path, f"holds task {task!r}, not a manipulation task ({', '.join(TASKS)})")
    # the state's widths are the file's own: loading a dataset (training; the GPU machine has no robosuite) must
    # not import the task's model, which checks a state's width where it restores one
    nq, nv = (arrays[k].shape[1] if k in arrays and arrays[k].ndim == 2 else None for k in ("qpos", "qvel"))
    validate(path, arrays, attrs, name=task, nq=nq, nv=nv, images=images)
    return arrays, attrs


AGENT_CONF = "2x1arm"  # the one factorization: one Panda arm per agent


def find_file(name_or_path, split: str = "train") -> Path:
    """A task name resolves to its file in the data folder; anything else is a path. A missing file's error
    names the command that makes it."""
    if str(name_or_path) in TASKS:
        path = task_file(str(name_or_path), split)
        if not path.is_file():
            raise FileNotFoundError(f"no {split} dataset for {name_or_path} at {path}; generate it with "
                                    f"`mango datagen {name_or_path}` (150 episodes, about 15-50 min on 2 workers)")
        return path
    if split not in ("train", "val"):  # a path is read whatever the split; any other split would be ignored
        raise ValueError(f"split must be 'train' or 'val', got {split!r}")
    path = Path(name_or_path).expanduser()
    if split == "val" and not path.stem.endswith("-val"):
        path = split_path(path, "val")
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such dataset file (manipulation tasks: {', '.join(TASKS)})")
    return path


def is_manip_file(path) -> bool:
    """Whether ``path`` is an HDF5 file in this format (read from its attributes only)."""
    path = Path(path).expanduser()
    if path.suffix not in (".hdf5", ".h5") or not path.is_file():
        return False
    _, attrs = read_h5(path, attrs_only=True)
    return str(attrs.get("format")).startswith(FORMAT_PREFIX)  # older versions too: load() names the fix


OBS = ("pixels", "state")  # what the agents of a loaded dataset observe


def load_multiagent(name_or_path, split: str = "train", obs: str = "pixels"):
    """The ``mango_core.multiagent_dataset.MultiAgentDataset`` of a manipulation file. ``obs="pixels"``: each agent
    observes its own camera, (T, 64, 64, 3) uint8, and there is no separate global observation (the agents'
    images together are the global one). ``obs="state"``: each agent observes its state vector (T, D) float32
    (``state_obs.state_vectors`` of the stored ``qpos`` and its ``proprio``), the global observation is both
    agents' vectors side by side, and the images are not read."""
    if obs not in OBS:
        raise ValueError(f"obs must be {' or '.join(OBS)} for a manipulation dataset, got {obs!r}")
    path = find_file(name_or_path, split)
    check_expert_version(path, read_h5(path, attrs_only=True)[1])  # before the minutes of reading its images
    arrays, attrs = load(path, images=obs == "pixels")
    if obs == "state":
        local = list(state_vectors(arrays["qpos"], [arrays[f"proprio/{a}"] for a in AGENTS]))
        observations = np.concatenate(local, axis=-1)
    else:
        local, observations = [arrays[f"images/{a}"] for a in AGENTS], None
    return MultiAgentDataset(
        name=attrs["name"], agent_conf=AGENT_CONF, agents=list(AGENTS), observations=observations,
        local_observations=local,
        local_actions=[arrays[f"actions/{a}"] for a in AGENTS],
        terminals=arrays["terminals"].astype(np.float32),
        meta={**attrs, "path": str(path), "task": attrs["name"], "episode_seeds": arrays["episode_seeds"].tolist(),
              "obs": obs},
    )


def info(path) -> dict:
    with open_h5(path):
        pass
    arrays, attrs = load(path)
    ends = arrays["episode_ends"]
    lengths = np.diff(np.concatenate([[-1], ends]))
    return {"path": str(path), "name": attrs["name"], "split": attrs.get("split"), "episodes": len(ends),
            "steps": int(len(arrays["terminals"])), "mean_length": float(lengths.mean()),
            "expert_success_rate": attrs.get("expert_success_rate"), "noise": attrs.get("noise"),
            "expert_version": expert_version(attrs), "current_expert_version": declared_expert_version(attrs["name"])}
