"""The fast control step (mango_manip/control.py) against robosuite's own step.

``tests/data/manip_step_reference.npz`` holds qpos along a noisy expert run per task (grasps and lifts
included), recorded with robosuite's ``TwoArmEnv.step`` on an Intel Xeon before the fast step existed
(``tests/data/make_step_reference.py``); place-food's run was recorded again on the AMD EPYC when its
placement changed (expert_version 3, 2026-12-23). Robosuite's step itself does not repeat that run to the last bit on
another CPU: after the first contacts (place-food's old run: step 114) the BLAS's last bits grow to 5e-3 in
qpos (AMD EPYC; the same with OpenBLAS's Prescott kernels). In both stored runs the fingers touch nothing
before step 100. So the stored run is matched over its first 100 steps, and the
fast step is matched bit for bit with robosuite's step run here along the stored actions.
"""

from pathlib import Path

import numpy as np
import pytest

import mango_manip

REFERENCE = np.load(Path(__file__).parent / "data" / "manip_step_reference.npz")
MACHINE_FREE_STEPS = 100  # the EPYC and the Xeon agree to 1e-14 here, before any contact


def qpos_along(env, step, actions, episodes=2):
    """qpos after each stored action, per episode; the second episode starts after a reset, which
    robosuite's controllers notice."""
    runs = []
    for _ in range(episodes):
        env.reset(seed=int(REFERENCE["seed"]), options={"goals": False})
        got = []
        for a in actions:
            step(a)
            got.append(env.data.qpos.copy())
        runs.append(np.array(got))
    return runs


@pytest.mark.parametrize("name", mango_manip.TASKS)
def test_fast_step_reproduces_robosuite_step_and_its_stored_trajectory(name):
    key = name.replace("-", "_")
    env = mango_manip.make_env(name, goals=False)
    try:
        actions, want = REFERENCE[f"{key}/actions"], REFERENCE[f"{key}/qpos"]
        fast = qpos_along(env, env.task.control_step, actions)
        for episode, got in enumerate(fast):
            assert np.abs(got[:MACHINE_FREE_STEPS] - want[:MACHINE_FREE_STEPS]).max() <= 1e-9, (
                f"qpos over the first {MACHINE_FREE_STEPS} steps differs from the stored run (episode {episode})")
        for episode, (got, live) in enumerate(zip(fast, qpos_along(env, env.task.step, actions))):
            np.testing.assert_array_equal(got, live, err_msg=f"episode {episode}")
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
