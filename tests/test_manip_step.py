"""The fast control step (mango_manip/control.py) against robosuite's own step.

``tests/data/manip_step_reference.npz`` holds qpos along a noisy expert run per task (grasps and lifts
included), recorded with robosuite's ``TwoArmEnv.step`` before the fast step existed
(``tests/data/make_step_reference.py``).
"""

from pathlib import Path

import numpy as np
import pytest

import mango_manip

REFERENCE = np.load(Path(__file__).parent / "data" / "manip_step_reference.npz")


@pytest.mark.parametrize("name", mango_manip.TASKS)
def test_fast_step_reproduces_the_stored_robosuite_trajectory(name):
    key = name.replace("-", "_")
    env = mango_manip.make_env(name, goals=False)
    try:
        actions, want = REFERENCE[f"{key}/actions"], REFERENCE[f"{key}/qpos"]
        for episode in range(2):  # the second episode starts after a reset, which robosuite's controllers notice
            env.reset(seed=int(REFERENCE["seed"]), options={"goals": False})
            got = []
            for a in actions:
                env.task.control_step(a)
                got.append(env.data.qpos.copy())
            got = np.array(got)
            assert np.abs(got[99] - want[99]).max() <= 1e-9, f"qpos after 100 steps differs (episode {episode})"
            assert np.abs(got - want).max() <= 1e-9
    finally:
        env.close()


def test_fast_step_matches_robosuite_step_live_from_a_mid_episode_state():
    env = mango_manip.make_env("lift-barrier", goals=False)
    try:
        rng = np.random.default_rng(3)
        actions = rng.uniform(-1, 1, (60, 16))  # full-range joint deltas and gripper flips
        runs = []
        for step in (env.task.step, env.task.control_step):
            env.reset(seed=11, options={"goals": False})
            for a in REFERENCE["lift_barrier/actions"][:30]:  # reach a state with the gripper moving
                env.task.step(a)
            for a in actions:
                step(a)
            runs.append(np.concatenate([env.data.qpos, env.data.qvel, env.data.ctrl]))
        np.testing.assert_array_equal(runs[0], runs[1])
    finally:
        env.close()
