"""What an entry point sets for its whole process, before anything imports the simulators.

Entry points (the ``mango`` CLI, ``eval/run_goals.py``, a sweep cell, the scripts, and the first thing a
spawned worker runs) call ``prepare_entry_point()``; library modules never change process-wide state on import.
"""

from __future__ import annotations

import contextlib
import logging
import os
import signal
import sys
import threading
from pathlib import Path

GL_BACKEND = "egl"  # offscreen; Mesa's software EGL works without a GPU
ROBOSUITE_LOGGER = "robosuite_logs"
# what mujoco's import accepts on Linux (mujoco/gl_context.py); anything else makes `import mujoco` raise
MUJOCO_GL_VALUES = ("egl", "osmesa", "glfw", "glx", "", "enable", "enabled", "on", "true", "1",
                    "disable", "disabled", "off", "false", "0")


def check_gl_backend() -> None:
    """``$MUJOCO_GL`` must be a value mujoco's import takes: checked here, it is one line naming the fix
    rather than a traceback from whichever import first reaches mujoco."""
    value = os.environ.get("MUJOCO_GL")
    if value is not None and value.lower().strip() not in MUJOCO_GL_VALUES:
        raise ValueError(f"MUJOCO_GL={value!r} is not a GL backend mujoco knows; set MUJOCO_GL=egl (offscreen, "
                         "the default) or MUJOCO_GL=osmesa (software), or unset it")


def use_offscreen_gl() -> None:
    """Render offscreen unless the user chose a backend: ``MUJOCO_GL`` is read when mujoco is first imported,
    and spawned children copy it from the environment, so this must run before either."""
    if not os.environ.get("MUJOCO_GL", "").strip():  # unset or empty: mujoco would take glfw, which needs a display
        os.environ["MUJOCO_GL"] = GL_BACKEND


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


@contextlib.contextmanager
def robosuite_quiet():
    """``quiet_third_party_logs`` for the block only (also a decorator): the manipulation env's own calls into
    robosuite are quiet from Python too, and the caller's logging is as it was afterwards."""
    logger = logging.getLogger(ROBOSUITE_LOGGER)
    added = _errors_only not in logger.filters
    if added:
        logger.addFilter(_errors_only)
    try:
        yield
    finally:
        if added:
            logger.removeFilter(_errors_only)


def prepare_entry_point(prog: str | None = None) -> None:
    """Everything an entry point sets for its process: offscreen GL and quiet third-party logs, after checking
    the environment variables it reads (``MUJOCO_GL``, ``MANGOBENCH_DATA``, ``MANGOBENCH_CACHE``). A bad one is
    one line on stderr, ``PROG: error: ...``, and exit code 2 (``SystemExit``), before any work."""
    from mango_core.paths import cache_dir, data_dir

    try:
        check_gl_backend()
        data_dir()
        cache_dir()
    except ValueError as exc:
        print(f"{prog or Path(sys.argv[0]).name}: error: {exc}", file=sys.stderr)
        raise SystemExit(2) from None
    use_offscreen_gl()
    quiet_third_party_logs()
    stop_on_sigterm()


def stop_on_sigterm() -> None:
    """SIGTERM (a batch scheduler's or a session's end, `kill PID`) stops the process as Ctrl-C does: the
    command's cleanup runs (a sweep driver writes sweep.json and stops the Ray it started, an evaluation closes its
    worker processes, `mango train` saves its step) and it says what was kept, where the default would end it
    silently mid-write. A handler someone else installed (Ray's in its workers) is left alone."""
    if threading.current_thread() is threading.main_thread() and signal.getsignal(signal.SIGTERM) is signal.SIG_DFL:
        signal.signal(signal.SIGTERM, _sigterm_as_ctrl_c)


def _sigterm_as_ctrl_c(signum, frame):
    raise KeyboardInterrupt
