"""The manipulation task registry: one file per task in this folder, each registering its task class.

A task file (``lift_barrier.py`` for ``lift-barrier``) says what the task is and decorates its class with
``@register_task(...)``: its name, goals, horizon, state size, expert script and expert version
(``TaskSpec``). Everything else looks tasks up here with ``task_spec(name)``.

The names (``TASKS``) come from the file names, so that ``import mango_manip`` and the ``mango`` CLI's
argument choices stay free of robosuite, whose import takes ~2.5 s here; a task's file, and robosuite with
it, is imported the first time its spec is asked for.
"""

from __future__ import annotations

import ast
import importlib
import pkgutil
from dataclasses import dataclass
from pathlib import Path

def _module_of(name: str) -> str:
    return name.replace("-", "_")


TASKS = tuple(sorted(m.name.replace("_", "-") for m in pkgutil.iter_modules(__path__)))  # every module here is a task

_REGISTRY: dict[str, "TaskSpec"] = {}


@dataclass(frozen=True)
class TaskSpec:
    """What defines a manipulation task; ``register_task`` builds it from the task file's declaration."""

    name: str
    task_class: type  # the robosuite env (a ``TwoPandaTable``)
    goal_names: tuple  # in the order the goals are given; ``goal_checks()`` returns flags by these names
    horizon: int  # control steps per episode, at most
    state_dim: int  # qpos || qvel size of the model (tests check it against the compiled model)
    expert_script: type  # the scripted expert's stages (``mango_manip.expert.ScriptedExpert`` runs them)
    # Raise it whenever the expert's actions or the goals it reaches on a seed change (a script, a tolerance,
    # an object's placement, the shared IK or controller): datasets record it, and
    # tests/test_manip_registry.py fails until the bump and the stored fingerprint agree.
    expert_version: int

    def dims(self) -> dict:
        return {"state_dim": self.state_dim, "image_shape": (64, 64, 3), "action_dim": 8}


def register_task(*, name, goal_names, horizon, state_dim, expert_script, expert_version):
    """Class decorator of a task file: registers the task and gives the class its ``spec``."""

    def register(cls):
        module = cls.__module__.rpartition(".")[2]
        if module != _module_of(name):
            raise ValueError(f"task {name!r} is declared in {module}.py; move it to mango_manip/tasks/"
                             f"{_module_of(name)}.py, the file its name is found by")
        if name in _REGISTRY and _REGISTRY[name].task_class.__qualname__ != cls.__qualname__:
            raise ValueError(f"task {name!r} is registered twice ({_REGISTRY[name].task_class.__qualname__}, "
                             f"{cls.__qualname__}); give one of them another name")
        cls.spec = TaskSpec(name, cls, tuple(goal_names), int(horizon), int(state_dim), expert_script,
                            int(expert_version))
        _REGISTRY[name] = cls.spec
        return cls

    return register


def task_spec(name: str) -> TaskSpec:
    """The registered spec of a task; an unknown name is a one-line error listing the registered ones."""
    if name not in TASKS:
        raise ValueError(f"unknown manipulation task {name!r}; choose one of {', '.join(TASKS)}")
    if name not in _REGISTRY:
        importlib.import_module(f"{__name__}.{_module_of(name)}")  # the task file registers itself
    if name not in _REGISTRY:
        raise ValueError(f"mango_manip/tasks/{_module_of(name)}.py registers no task {name!r}; decorate its class "
                         f"with @register_task(name={name!r}, ...)")
    return _REGISTRY[name]


def task_dims(name: str) -> dict:
    """State, image and action sizes of a task."""
    return task_spec(name).dims()


def declared_expert_version(name: str) -> int:
    """The ``expert_version`` a task file declares, read from its source without importing it: dataset loading
    checks it, and must stay free of robosuite (the GPU machine trains without it). ``task_spec(name)`` gives
    the same number once the file is imported (tests/test_manip_registry.py checks the two agree)."""
    if name not in TASKS:
        raise ValueError(f"unknown manipulation task {name!r}; choose one of {', '.join(TASKS)}")
    path = Path(__file__).with_name(f"{_module_of(name)}.py")
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Call) and getattr(node.func, "id", None) == "register_task":
            for kw in node.keywords:
                if kw.arg == "expert_version" and isinstance(kw.value, ast.Constant):
                    return int(kw.value.value)
    raise ValueError(f"{path}: its @register_task(...) gives no literal expert_version=N")
