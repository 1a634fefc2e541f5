"""Bimanual manipulation on robosuite: two Panda arms, 64x64x3 agent cameras, five sequential goals."""

import logging as _logging


def _quiet_robosuite():
    # robosuite logs set-up advice (private macros file, optional robosuite_models / mink) on import and a
    # warning per unused controller part of every arm; none of it concerns a user of these tasks. Its
    # records still reach the console from ERROR up. A filter survives robosuite's own logger set-up.
    logger = _logging.getLogger("robosuite_logs")
    if not any(getattr(f, "_mango", False) for f in logger.filters):
        keep_errors = lambda record: record.levelno >= _logging.ERROR  # noqa: E731
        keep_errors._mango = True
        logger.addFilter(keep_errors)


_quiet_robosuite()

from .tasks import TASKS, task_dims  # noqa: E402,F401  (after the filter: the public names)


def make_env(name: str, **kwargs):
    """The two-agent PettingZoo ParallelEnv of a manipulation task, e.g. ``make_env("lift-barrier")``."""
    from .env import make_env as _make_env

    return _make_env(name, **kwargs)
