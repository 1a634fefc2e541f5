"""What both families' PettingZoo envs share in their API: the checking of ``reset``'s options."""

from __future__ import annotations

import warnings
from collections.abc import Mapping

_warned = set()  # (task, option) pairs already warned about: once each per process


def reset_options(options, known: tuple[str, ...], task_name: str) -> dict:
    """``options`` as a dict, after checking it is one (or None). Options the env does not read are passed on,
    as PettingZoo's ParallelEnv contract expects, but a typo would otherwise change nothing without a word:
    each unknown one is warned about once."""
    if options is not None and not isinstance(options, Mapping):
        raise TypeError(f"options must be a dict or None, got {type(options).__name__}: {options!r}")
    options = dict(options or {})
    unknown = sorted(str(k) for k in options if k not in known and (task_name, str(k)) not in _warned)
    if unknown:
        _warned.update((task_name, k) for k in unknown)
        warnings.warn(f"reset options {unknown} are not used by {task_name} and are ignored; "
                      f"it reads {', '.join(known)}", stacklevel=3)
    return options
