"""What an entry point sets for its whole process, before anything imports the simulators.

Entry points (the ``mango`` CLI, ``eval/run_goals.py``, a sweep cell, the scripts, and the first thing a
spawned worker runs) call ``prepare_entry_point()``; library modules never change process-wide state on import.
"""

from __future__ import annotations

import logging
import os

GL_BACKEND = "egl"  # offscreen; Mesa's software EGL works without a GPU
ROBOSUITE_LOGGER = "robosuite_logs"


def use_offscreen_gl() -> None:
    """Render offscreen unless the user chose a backend: ``MUJOCO_GL`` is read when mujoco is first imported,
    and spawned children copy it from the environment, so this must run before either."""
    os.environ.setdefault("MUJOCO_GL", GL_BACKEND)


def _errors_only(record: logging.LogRecord) -> bool:
    return record.levelno >= logging.ERROR


def quiet_third_party_logs() -> None:
    """Let only robosuite's errors reach the console. It logs set-up advice on import (private macros file,
    optional robosuite_models / mink) and a warning per unused controller part of every arm; none of it
    concerns a user of these tasks. A filter, unlike a level, survives robosuite's own logger set-up.
    Idempotent."""
    logger = logging.getLogger(ROBOSUITE_LOGGER)
    if _errors_only not in logger.filters:
        logger.addFilter(_errors_only)


def prepare_entry_point() -> None:
    """Everything an entry point sets for its process: offscreen GL and quiet third-party logs."""
    use_offscreen_gl()
    quiet_third_party_logs()
