"""The manipulation tasks by name (one file per task: ``lift_barrier.py``, ``place_food.py``) and their sizes."""

TASKS = ("lift-barrier", "place-food")

# qpos || qvel sizes of each task's model (two 9-dof Pandas + the objects' free joints); tests check them
_STATE_DIMS = {"lift-barrier": 25 + 24, "place-food": 39 + 36}


def task_dims(name: str) -> dict:
    if name not in TASKS:
        raise ValueError(f"unknown manipulation task {name!r}; choose one of {', '.join(TASKS)}")
    return {"state_dim": _STATE_DIMS[name], "image_shape": (64, 64, 3), "action_dim": 8}
