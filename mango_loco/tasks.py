"""The locomotion tasks of the benchmark: dataset names (Table 8) and the factorizations each family admits."""

from __future__ import annotations

import os
import tempfile

import gymnasium

from mango_core.task_names import split_loco_name

from .partitions import FAMILY_CONFS

ANTMAZE_TASKS = tuple(
    [f"antmaze-{m}-{d}-v0" for m in ("medium", "large", "giant", "teleport") for d in ("navigate", "stitch")]
    + [f"antmaze-{m}-explore-v0" for m in ("medium", "large", "teleport")]
)
ANTSOCCER_TASKS = tuple(f"antsoccer-{m}-{d}-v0" for m in ("arena", "medium") for d in ("navigate", "stitch"))
POINTMAZE_TASKS = tuple(f"pointmaze-{m}-navigate-v0" for m in ("medium", "large", "giant", "teleport"))

LOCO_TASKS = ANTMAZE_TASKS + ANTSOCCER_TASKS + POINTMAZE_TASKS


def family(name: str) -> str:
    """'antmaze', 'antsoccer' or 'pointmaze' for a task name; ValueError naming the valid tasks otherwise."""
    if name not in LOCO_TASKS:
        raise ValueError(f"unknown locomotion task {name!r}; valid tasks: {', '.join(LOCO_TASKS)}")
    return name.split("-")[0]


def parse(name: str) -> tuple[str, str, str]:
    """(family, maze, dataset type) of a task name, e.g. ('antmaze', 'medium', 'navigate')."""
    family(name)  # ValueError naming the valid tasks
    return split_loco_name(name)


def agent_confs(name: str) -> tuple[str, ...]:
    return tuple(FAMILY_CONFS[family(name)])


def check_conf(name: str, agent_conf: str) -> None:
    confs = agent_confs(name)
    if agent_conf not in confs:
        raise ValueError(f"agent_conf {agent_conf!r} is not valid for {name}; choose one of {', '.join(confs)}")


def default_conf(name: str, agent_conf: str | None) -> str:
    """``agent_conf``, or the task's only factorization where it has one (pointmaze: 2x1)."""
    if agent_conf is not None:
        return agent_conf
    if name.startswith("pointmaze-"):
        return "2x1"
    raise ValueError(f"--agent-conf is required for {name}: one of 2x4, 2x4d, 4x2")


def ogbench_env_id(name: str) -> str:
    """The ogbench gymnasium id behind a dataset name: 'antmaze-medium-navigate-v0' -> 'antmaze-medium-v0'."""
    fam, maze, _ = parse(name)
    return f"{fam}-{maze}-v0"


def make_ogbench(env_id: str, **kwargs):
    """``gymnasium.make`` of an ogbench env id, without the file ogbench leaves behind.

    ogbench's maze and ball envs write their MJCF to a new ``tempfile.mkstemp`` file on every construction
    and never delete it: a few hundred files in /tmp after one test suite. MuJoCo compiles the model in the
    constructor and does not read the file again, so it is removed here."""
    # ogbench (with mujoco, 0.5-1.1 s measured on a loaded 2-core machine) loads only when an env is made:
    # `import mango_loco` stays free of the simulators, and mujoco reads MUJOCO_GL when first imported
    import ogbench.locomaze  # noqa: F401  (registers the ogbench gymnasium ids)
    import ogbench.online_locomotion  # noqa: F401

    env = gymnasium.make(env_id, **kwargs)
    path = getattr(env.unwrapped, "fullpath", "")
    if (path.endswith(".xml") and os.path.dirname(path) == tempfile.gettempdir()
            and os.path.basename(path).startswith("tmp") and os.path.exists(path)):
        os.remove(path)
    return env
