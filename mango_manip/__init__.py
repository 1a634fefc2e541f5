"""Bimanual manipulation on robosuite: two Panda arms, 64x64x3 agent cameras, five sequential goals.

Importing this package changes no process-wide state. robosuite's set-up advice and controller warnings are
quieted for the process by the entry points (``mango_core.process_setup.quiet_third_party_logs``), which a
script of one's own may call too, and during the env's own calls into robosuite (``make_env``, the env's
constructor and ``reset``) by ``robosuite_quiet``, which leaves the caller's logging as it was.
"""

from .tasks import TASKS, task_dims  # noqa: F401  (the public names)


def make_env(name: str, **kwargs):
    """The two-agent PettingZoo ParallelEnv of a manipulation task, e.g. ``make_env("lift-barrier")``."""
    # here, not at the top: .env imports robosuite (4.6-5.6 s, measured on a loaded 2-core machine), and
    # `import mango_manip` serves the task names to `mango --help`
    from mango_core.process_setup import robosuite_quiet

    with robosuite_quiet():  # robosuite's set-up advice on import
        from .env import make_env as _make_env

    return _make_env(name, **kwargs)
