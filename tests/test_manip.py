"""Bimanual manipulation: env API, goal predicates and snapshots, sequential goals, the expert, bad input.

Real robosuite/MuJoCo throughout; one lift-barrier env per module (building one takes ~10 s) and its goal
snapshots are cached per seed inside the env, so each expert rollout runs once.
"""

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np
import pytest

import mango_manip
from mango_manip.evaluate import run_expert_episode


@pytest.fixture(scope="module")
def env():
    e = mango_manip.make_env("lift-barrier")
    yield e
    e.close()


@pytest.fixture(scope="module")
def reset0(env):
    return env.reset(seed=0)


def test_spaces_dims_dtypes(env, reset0):
    obs, infos = reset0
    assert env.possible_agents == ["agent_0", "agent_1"]
    for a in env.possible_agents:
        assert obs[a].shape == (64, 64, 3) and obs[a].dtype == np.uint8
        assert env.observation_space(a).contains(obs[a])
        assert env.action_space(a).shape == (8,)
        assert infos[a]["goal"].shape == (64, 64, 3) and infos[a]["goal"].dtype == np.uint8
        assert infos[a]["stage"] == 0 and infos[a]["success"] == 0.0
    assert env.state().shape == (mango_manip.task_dims("lift-barrier")["state_dim"],)
    assert env.goal_images.shape == (5, 2, 64, 64, 3)
    frame = env.render()
    assert frame.shape == (256, 256, 3) and frame.dtype == np.uint8


def test_agents_see_different_images(env, reset0):
    obs, _ = reset0
    diff = np.abs(obs["agent_0"].astype(int) - obs["agent_1"].astype(int)).mean()
    assert diff > 5.0
    goals = env.expert_goal_images(0)
    assert not np.array_equal(goals[3, 0], goals[3, 1])


def test_predicates_false_at_reset_true_along_the_expert(env):
    env.reset(seed=2, options={"goals": False})
    assert env.task.goal_checks({}) == [False] * 5
    first, ever, extra = run_expert_episode(env.task, seed=2)
    assert all(f is not None for f in first), first
    assert first == sorted(first) and all(ever)
    assert min(extra["end_rise"]) > 0.1  # both ends really went up


def test_goal_images_deterministic_per_seed(env, reset0):
    cached = env.expert_goal_images(0).copy()
    env._goal_cache.clear()
    again = env.expert_goal_images(0)
    np.testing.assert_array_equal(cached, again)
    other = env.expert_goal_images(1)
    assert not np.array_equal(other, cached)
    # the goals differ from one another too: the arms move between snapshots
    assert all(not np.array_equal(cached[k], cached[k + 1]) for k in range(4))


def test_sequential_goal_switching(env):
    from mango_manip.expert import make_expert

    obs, infos = env.reset(seed=0)
    expert = make_expert(env, seed=0)
    seen = [infos["agent_0"]["goal_index"]]
    for _ in range(300):
        obs, rew, terms, truncs, infos = env.step(expert.act())
        k = infos["agent_0"]["goal_index"]
        if k != seen[-1]:
            seen.append(k)
            np.testing.assert_array_equal(infos["agent_1"]["goal"], env.goal_images[k, 1])
        if terms["agent_0"]:
            break
    assert seen == [0, 1, 2, 3, 4]
    assert infos["agent_0"]["success"] == 1.0 and infos["agent_0"]["stage"] == 5 and terms["agent_1"]
    assert env.agents == []
    with pytest.raises(ValueError, match="reset"):
        env.step(expert.act())


def test_start_at_a_later_goal(env):
    _, infos = env.reset(seed=0, options={"goal": 3})
    assert infos["agent_0"]["goal_index"] == 3 and infos["agent_0"]["goal_name"] == "lift"
    np.testing.assert_array_equal(infos["agent_0"]["goal"], env.goal_images[3, 0])


@pytest.mark.slow
def test_one_arm_alone_never_lifts(env):
    for seed, frozen in ((0, 1), (1, 0)):
        first, ever, extra = run_expert_episode(env.task, seed=seed, frozen=frozen)
        assert not ever[3] and not ever[4], (seed, frozen, ever)
        moving = 1 - frozen
        assert extra["end_rise"][moving] > 0.1  # the moving arm did lift its own end...
        assert extra["end_rise"][frozen] < 0.05  # ...and the bar tipped: the other end stayed low


def test_bad_input(env):
    with pytest.raises(ValueError, match="unknown manipulation task"):
        mango_manip.make_env("lift-barrel")
    with pytest.raises(ValueError, match="unknown manipulation task"):
        mango_manip.task_dims("nope")
    env.reset(seed=0)
    ok = np.zeros(8, np.float32)
    with pytest.raises(ValueError, match=r"shape \(8,\)"):
        env.step({"agent_0": np.zeros(7), "agent_1": ok})
    with pytest.raises(ValueError, match="NaN"):
        env.step({"agent_0": np.full(8, np.nan), "agent_1": ok})
    with pytest.raises(ValueError, match="keys"):
        env.step({"agent_0": ok})
    with pytest.raises(ValueError, match="goal must be"):
        env.reset(seed=0, options={"goal": 5})
    with pytest.raises(ValueError, match="shape"):
        env.set_state(np.zeros(3))


def test_passes_pettingzoo_parallel_api_test():
    """PettingZoo's own conformance test (reset takes options it does not use, spaces, dict keys...)."""
    from pettingzoo.test import parallel_api_test

    env = mango_manip.make_env("lift-barrier", max_episode_steps=20)
    parallel_api_test(env, num_cycles=20)
    env.close()


def test_state_restores_the_picture(env):
    env.reset(seed=1, options={"goals": False})
    for _ in range(5):
        env.step({a: np.r_[np.full(7, 0.5), -1.0] for a in env.possible_agents})
    state, images = env.state(), env.agent_images()
    env.reset(seed=3, options={"goals": False})
    env.set_state(state)
    np.testing.assert_array_equal(env.agent_images(), images)


@pytest.mark.slow
def test_place_food_expert_reaches_every_goal():
    from mango_manip.env import task_class

    task = task_class("place-food")()
    assert task.sim.model.nq + task.sim.model.nv == mango_manip.task_dims("place-food")["state_dim"]
    task.task_rng = np.random.default_rng(0)
    task.reset()
    assert task.goal_checks({}) == [False] * 5
    first, ever, _ = run_expert_episode(task, seed=0)
    assert all(f is not None for f in first), first
    task.close()
