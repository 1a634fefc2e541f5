"""The Python API's refusals, both families: what numpy would convert silently is not an action, yes/no
arguments are bools, a state is finite numbers, a closed env says so, reset options are type-checked, the
loader names what it was given, sizes are bounded; and the manipulation env is quiet without an entry point."""

import logging
import os
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest

from mango_core.process_setup import ROBOSUITE_LOGGER
from test_refusals_audit import POINT, arms, maze  # noqa: F401  (module-scoped env fixtures)

ROOT = Path(__file__).resolve().parents[1]
NOT_REAL = {
    "bool": lambda n: np.ones(n, bool),
    "complex": lambda n: np.full(n, 0.5 + 1j),
    "str": lambda n: np.array(["a"] * n),
    "numeric strings": lambda n: ["0.1"] * n,
    "objects": lambda n: np.array([0.1] * (n - 1) + [None], dtype=object),
}


@pytest.mark.parametrize("kind", NOT_REAL)
def test_actions_that_are_not_real_numbers_are_refused_naming_the_agent(kind, arms, maze):  # noqa: F811
    for env, n in ((arms, 8), (maze, 1)):
        env.reset(seed=0, options={"goals": False} if env is arms else None)
        state = env.state().copy()
        actions = {a: np.zeros(n) for a in env.possible_agents}
        actions["agent_1"] = NOT_REAL[kind](n)
        with pytest.raises(ValueError, match=r"action for agent_1 must be real numbers \(floats or ints\), got"):
            env.step(actions)
        np.testing.assert_array_equal(env.state(), state)  # refused before the simulator stepped
    maze.step({a: [0.25] for a in maze.possible_agents})  # a list of floats, and ints, are actions
    maze.step({a: np.array([1], np.int64) for a in maze.possible_agents})


@pytest.mark.parametrize("flag,value", [("proprio", 1), ("goals", "no"), ("light", None), ("effects", "yes"),
                                        ("goals", np.array([True]))])
def test_make_env_flags_must_be_bools(flag, value):
    import mango_manip

    with pytest.raises(ValueError, match=f"{flag} must be True or False, got"):
        mango_manip.make_env("lift-barrier", **{flag: value})


@pytest.mark.parametrize("kwargs,needle", [
    ({"image_size": 4096}, "image_size must be a positive integer (pixels per side) of at most 1024"),
    ({"render_size": (100_000, 256)}, "two positive integers of at most 4096"),
])
def test_manipulation_sizes_are_bounded(kwargs, needle):
    import mango_manip

    with pytest.raises(ValueError) as e:
        mango_manip.make_env("lift-barrier", **kwargs)
    assert needle in str(e.value)


def test_maze_render_sizes_are_bounded():
    import mango_loco

    with pytest.raises(ValueError, match="render_height must be at most 4096 pixels, got 100000"):
        mango_loco.make_env(POINT, "2x1", render_height=100_000)


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_set_state_refuses_nan_and_inf(bad, arms):  # noqa: F811
    arms.reset(seed=0, options={"goals": False})
    state = arms.state()
    broken = state.copy()
    broken[5] = bad
    with pytest.raises(ValueError, match=r"state for lift-barrier contains NaN or inf at \[5\]"):
        arms.set_state(broken)
    with pytest.raises(ValueError, match="must be real numbers"):
        arms.set_state(state.astype(str))
    np.testing.assert_array_equal(arms.state(), state)


def test_a_closed_env_says_it_is_closed():
    import mango_loco

    env = mango_loco.make_env(POINT, "2x1")
    env.reset(seed=0)
    env.close()
    env.close()  # twice is fine
    for call in (lambda: env.reset(seed=0), lambda: env.step({a: [0.0] for a in env.possible_agents})):
        with pytest.raises(RuntimeError, match=f"on a closed {POINT} env; make a new one with mango_loco.make_env"):
            call()


def test_a_closed_manipulation_env_says_it_is_closed():
    import mango_manip

    env = mango_manip.make_env("lift-barrier", goals=False)
    env.close()
    env.close()
    with pytest.raises(RuntimeError, match=r"reset\(\) on a closed lift-barrier env; make a new one with mango_manip"):
        env.reset(seed=0)
    with pytest.raises(RuntimeError, match=r"step\(\) on a closed lift-barrier env"):
        env.step({a: np.zeros(8) for a in env.possible_agents})


@pytest.mark.parametrize("options,needle", [
    ({"task_id": None}, "task_id must be an integer in 1..5 for pointmaze-medium-navigate-v0 (leave it out"),
    ({"task_id": "2"}, "task_id must be an integer in 1..5"),
    ({"task_info": "x"}, "options['task_info'] must be a dict with the cells init_ij, goal_ij"),
    ({"task_info": {"init_ij": (1, 1)}}, "options['task_info'] must be a dict with the cells init_ij, goal_ij"),
    ({"task_info": {"init_ij": (1, 1), "goal_ij": (0, 0)}}, "options['task_info']['goal_ij'] must be a free (i, j) cell"),
    ({"task_info": {"init_ij": (1, 1), "goal_ij": (99, 1)}}, "of the 8 x 8 maze map, got (99, 1)"),
    ({"task_info": {"init_ij": (1.0, 1), "goal_ij": (6, 6)}}, "options['task_info']['init_ij'] must be a free"),
    ({"render_goal": "yes"}, "options['render_goal'] must be True or False, got 'yes'"),
])
def test_maze_reset_options_are_type_checked(options, needle, maze):  # noqa: F811
    with pytest.raises(ValueError) as e:
        maze.reset(seed=0, options=options)
    assert needle in str(e.value)


def test_a_maze_task_of_ones_own_and_a_rendered_goal_are_taken(maze):  # noqa: F811
    _, infos = maze.reset(seed=0, options={"task_info": {"init_ij": (1, 1), "goal_ij": (6, 6)}})
    assert maze.maze.cur_task_info["goal_ij"] == (6, 6) and maze.maze.cur_task_id is None
    maze.reset(seed=0, options={"task_id": 2, "render_goal": np.bool_(False)})
    assert maze.maze.cur_task_id == 2


def test_load_dataset_names_what_it_was_given(tmp_path):
    import mango_loco

    for given in (123, None, ["pm.hdf5"]):
        with pytest.raises(ValueError, match=f"a task name or a file path \\(str or Path\\), got {type(given).__name__}"):
            mango_loco.load_dataset(given)
    manip = tmp_path / "lift-barrier.hdf5"
    with h5py.File(manip, "w") as f:  # a manipulation file's layout: per-agent groups
        f.attrs["format"], f.attrs["name"] = "mangobench-manip-v2", "lift-barrier"
        f["terminals"] = np.zeros(3)
        f["actions/agent_0"] = np.zeros((3, 8))
    with pytest.raises(ValueError, match=f"{manip}: is a manipulation dataset .*, not a locomotion one"):
        mango_loco.load_dataset(manip)


def test_the_manipulation_env_is_quiet_by_default_and_leaves_logging_as_it_was():
    # a fresh process: robosuite's import-time advice shows only there
    code = ("import logging, mango_manip\n"
            "env = mango_manip.make_env('lift-barrier', goals=False)\n"
            "env.reset(seed=0)\n"
            "env.reset(seed=1)\n"
            f"print(len(logging.getLogger({ROBOSUITE_LOGGER!r}).filters))\n"
            "env.close()\n")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=300,
                         env={**os.environ, "MUJOCO_GL": "egl", "PYTHONPATH": str(ROOT)})
    assert out.returncode == 0, out.stderr[-2000:]
    assert "robosuite" not in out.stderr + out.stdout, (out.stderr + out.stdout)[-2000:]
    assert out.stdout.strip() == "0"  # no filter left behind


def test_the_quiet_scope_lets_errors_through_and_keeps_an_entry_points_filter():
    from mango_core.process_setup import quiet_third_party_logs, robosuite_quiet

    logger = logging.getLogger(ROBOSUITE_LOGGER)
    before = list(logger.filters)
    record = lambda level: logging.LogRecord(ROBOSUITE_LOGGER, level, __file__, 1, "m", None, None)  # noqa: E731
    try:
        logger.filters[:] = []
        with robosuite_quiet():
            assert not logger.filter(record(logging.WARNING)) and logger.filter(record(logging.ERROR))
        assert logger.filters == [] and logger.filter(record(logging.WARNING))
        quiet_third_party_logs()  # an entry point's, for the whole process
        installed = list(logger.filters)
        with robosuite_quiet():
            pass
        assert logger.filters == installed
    finally:
        logger.filters[:] = before


def test_an_unknown_reset_option_is_warned_about_at_the_callers_line(arms, maze):  # noqa: F811
    import warnings

    for env in (arms, maze):
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            env.reset(seed=0, options={**({"goals": False} if env is arms else {}), f"typo_{id(env)}": 1})
        (warning,) = [w for w in caught if "reset options" in str(w.message)]
        assert warning.filename == __file__, warning.filename  # not contextlib's, nor the env's
