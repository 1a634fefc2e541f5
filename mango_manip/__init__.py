"""Bimanual manipulation on robosuite: two Panda arms, 64x64x3 agent cameras, five sequential goals."""

TASKS = ("lift-barrier", "place-food")

# qpos || qvel sizes of each task's model (two 9-dof Pandas + the objects' free joints); tests check them
_STATE_DIMS = {"lift-barrier": 25 + 24, "place-food": 39 + 36}


def make_env(name: str, **kwargs):
    """The two-agent PettingZoo ParallelEnv of a manipulation task, e.g. ``make_env("lift-barrier")``."""
    from .env import make_env as _make_env

    return _make_env(name, **kwargs)


def task_dims(name: str) -> dict:
    if name not in TASKS:
        raise ValueError(f"unknown manipulation task {name!r}; choose one of {', '.join(TASKS)}")
    return {"state_dim": _STATE_DIMS[name], "image_shape": (64, 64, 3), "action_dim": 8}
