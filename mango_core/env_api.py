"""What both families' PettingZoo envs share in their API: the checking of ``reset``'s options, of actions,
states and flags, and of use after ``close()``."""

from __future__ import annotations

import warnings
from collections.abc import Mapping

import numpy as np

_warned = set()  # (task, option) pairs already warned about: once each per process


def reset_options(options, known: tuple[str, ...], task_name: str, stacklevel: int = 3) -> dict:
    """``options`` as a dict, after checking it is one (or None). Options the env does not read are passed on,
    as PettingZoo's ParallelEnv contract expects, but a typo would otherwise change nothing without a word:
    each unknown one is warned about once, at the line that called ``reset`` (``stacklevel`` counts from here:
    3 for a plain ``reset``, one more per decorator around it)."""
    if options is not None and not isinstance(options, Mapping):
        raise TypeError(f"options must be a dict or None, got {type(options).__name__}: {options!r}")
    options = dict(options or {})
    unknown = sorted(str(k) for k in options if k not in known and (task_name, str(k)) not in _warned)
    if unknown:
        _warned.update((task_name, k) for k in unknown)
        warnings.warn(f"reset options {unknown} are not used by {task_name} and are ignored; "
                      f"it reads {', '.join(known)}", stacklevel=stacklevel)
    return options


def agent_action(value, agent: str, shape: tuple) -> np.ndarray:
    """One agent's action as float64 of ``shape``. numpy would take booleans as 0/1, drop complex parts with a
    warning and parse numeric strings: an action is real numbers (floats or ints), or it is refused."""
    act = np.asarray(value)
    if act.dtype.kind not in "fiu":
        raise ValueError(f"action for {agent} must be real numbers (floats or ints), got {act.dtype} values")
    act = act.astype(np.float64, copy=False)
    if act.shape != shape:
        raise ValueError(f"action for {agent} must have shape {shape}, got {act.shape}")
    return act


def check_finite_state(state, task_name: str) -> np.ndarray:
    """A simulator state (``qpos || qvel``) as float64, refusing non-numbers, NaN and inf before mujoco takes them."""
    arr = np.asarray(state)
    if arr.dtype.kind not in "fiu":
        raise ValueError(f"state for {task_name} must be real numbers, got {arr.dtype} values")
    arr = arr.astype(np.float64, copy=False)
    if not np.isfinite(arr).all():
        raise ValueError(f"state for {task_name} contains NaN or inf at {np.flatnonzero(~np.isfinite(arr)).tolist()[:8]}")
    return arr


def check_open(closed: bool, call: str, task_name: str, maker: str) -> None:
    if closed:
        raise RuntimeError(f"{call}() on a closed {task_name} env; make a new one with {maker}")


def check_flag(value, name: str) -> None:
    """A yes/no argument must be a bool: ``goals="no"`` or ``light=0`` would otherwise be taken by truthiness."""
    if not isinstance(value, (bool, np.bool_)):
        raise ValueError(f"{name} must be True or False, got {value!r}")
