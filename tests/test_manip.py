"""Bimanual manipulation: env API, goal predicates and snapshots, sequential goals, the expert, bad input.

Real robosuite/MuJoCo throughout; one lift-barrier env per module (building one takes ~10 s) and its goal
snapshots are cached per seed inside the env, so each expert rollout runs once.
"""

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np
import pytest

import mango_manip
from conftest import pose_object
from mango_core.blas import openblas_threads_api
from mango_manip import goal_cache
from mango_manip.expert import run_expert_episode
from mango_manip.tasks import task_spec


@pytest.fixture(scope="module")
def env():
    e = mango_manip.make_env("lift-barrier")
    yield e
    e.close()


@pytest.fixture(scope="module")
def reset0(env):
    return env.reset(seed=0)


def test_spaces_dims_dtypes(env):
    obs, infos = env.reset(seed=0)  # its own reset: what the module's other tests did to the env does not matter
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


def test_the_images_option_leaves_the_cameras_undrawn_for_one_episode(env, reset0):
    seen, _ = reset0
    blind, _ = env.reset(seed=0, options={"goals": False, "images": False})
    assert all(env.observation_space(a).contains(blind[a]) and not blind[a].any() for a in env.agents)
    act = {a: np.zeros(8, np.float32) for a in env.agents}
    assert not env.step(act)[0]["agent_0"].any()
    again, _ = env.reset(seed=0, options={"goals": False})  # the next episode draws them again
    assert all(np.array_equal(again[a], seen[a]) for a in env.agents)
    with pytest.raises(ValueError, match=r"options\['images'\] must be True or False"):
        env.reset(seed=0, options={"images": "no"})


def test_predicates_false_at_reset_true_along_the_expert(env):
    env.reset(seed=2, options={"goals": False})
    assert env.task.goal_checks() == dict.fromkeys(("descend", "dock", "grab", "lift", "hold"), False)
    first, _, extra = run_expert_episode(env.task, seed=2)
    assert all(f is not None for f in first), first
    assert min(extra["end_rise"]) > 0.1  # both ends really went up


def test_the_expert_solves_on_one_blas_thread_and_leaves_the_count_as_it_was(env):
    get, set_ = openblas_threads_api()
    before = get()
    set_(2)
    try:
        counts = []
        first, _, _ = run_expert_episode(env.task, seed=2, on_reached=lambda k: counts.append(get()))
        assert counts == [1] * 5 and all(f is not None for f in first)
        assert get() == 2
    finally:
        set_(before)


@pytest.fixture
def hand_set_arms(monkeypatch):
    """Grippers at hand-set positions, openings and grasps, read by the real predicates of a real task."""
    arms = {"grip": {}, "opening": {0: 0.08, 1: 0.08}, "held": {0: False, 1: False}}

    def patch(task):
        monkeypatch.setattr(task, "grip_pos", lambda i: np.asarray(arms["grip"][i], float))
        monkeypatch.setattr(task, "gripper_opening", lambda i: arms["opening"][i])
        monkeypatch.setattr(task, "grasping", lambda i, geoms: arms["held"][i])
        return arms

    return patch


def _region_between_fingers(task, i, below=0.01, along=0.0, across=0.0, turn=0.0, height=None):
    """Pose the bar so that arm i's grasp region sits at a chosen place relative to the arm's real fingers:
    its centre ``below`` the pads' midpoint (m), shifted ``along`` the bar and ``across`` the finger gap, the bar
    turned ``turn`` rad from square to the fingers (or at ``height`` for the region's centre)."""
    from mango_manip.tasks import lift_barrier as lb

    pads, _ = task.finger_pads(i)
    gap = pads[1] - pads[0]
    u = np.array([gap[0], gap[1], 0.0]) / np.hypot(gap[0], gap[1])
    bar_axis = np.array([-u[1], u[0], 0.0])
    yaw = np.arctan2(-bar_axis[0], bar_axis[1]) + turn
    rot = np.array([[np.cos(yaw), -np.sin(yaw), 0], [np.sin(yaw), np.cos(yaw), 0], [0, 0, 1]])
    centre = pads.mean(0) + along * rot[:, 1] + across * u - [0, 0, below]
    if height is not None:
        centre[2] = height
    local = np.array([0.0, (-1.0 if i == 0 else 1.0) * lb.GRASP_OFFSET, 0.0])
    pose_object(task, task.bar, centre - rot @ local, yaw)
    return centre


def _set_fingers(task, i, opening):
    q = task.robots[i]._ref_gripper_joint_pos_indexes["right"]
    task.sim.data.qpos[q] = [opening / 2, -opening / 2]
    task.sim.forward()


def test_lift_barrier_dock_is_the_grasp_region_between_the_fingers(env):
    from mango_manip.tasks import lift_barrier as lb

    env.reset(seed=0, options={"goals": False})
    task = env.task
    _set_fingers(task, 0, 0.08)
    tip = task.fingertip_z(0).max()

    def region_top_to_tip(**kw):  # how far the bar's top face is above the fingertips (m)
        return _region_between_fingers(task, 0, **kw)[2] + lb.BAR_HALF[2] - tip

    assert region_top_to_tip(below=0.02) > 0 and task.dock(0) and task.descend(0)  # open fingers around the bar
    # fingertips 2 mm above the bar's top face: over it, not around it (the old dock: within 2 cm in height)
    _region_between_fingers(task, 0, height=tip - lb.BAR_HALF[2] - 0.002)
    assert not task.dock(0)
    _region_between_fingers(task, 0, height=tip - lb.BAR_HALF[2] + 0.002)  # 2 mm down around it: docked
    assert task.dock(0)
    _region_between_fingers(task, 0, below=0.02, along=lb.GRASP_HALF_LEN - 0.005)
    assert task.dock(0)
    _region_between_fingers(task, 0, below=0.02, along=lb.GRASP_HALF_LEN + 0.005)  # the pads over the grey part
    assert not task.dock(0)
    _region_between_fingers(task, 0, below=0.02, across=0.015)  # the bar off-centre in the gap, still between
    assert task.dock(0)
    _region_between_fingers(task, 0, below=0.02, across=0.03)  # the bar under one finger, not between the two
    assert not task.dock(0)
    _region_between_fingers(task, 0, below=0.02, turn=0.4)
    assert task.dock(0)
    _region_between_fingers(task, 0, below=0.02, turn=1.2)  # the fingers along the bar, not across it
    assert not task.dock(0)
    _set_fingers(task, 0, 0.0)  # closed on nothing: the bar no longer fits between the pads
    _region_between_fingers(task, 0, below=0.02)
    assert not task.dock(0) and not task.descend(0)


def test_lift_barrier_grab_is_both_fingers_closed_on_the_grasp_region():
    from mango_manip.expert import make_expert

    task = task_spec("lift-barrier").task_class()
    task.reset(seed=0)
    expert = make_expert(task)
    grabbed = []
    for _ in range(70):  # the expert grabs at about step 54
        a = expert.act()
        task.control_step(np.concatenate([a["agent_0"], a["agent_1"]]))
        grabbed.append(task.grab(0) and task.grab(1))
    assert grabbed[-1] and not grabbed[0]
    assert all(task.fingers_touch(0, task.grasp_geoms())) and task.dock(0)  # closed on the bar: still docked
    # the same fingers on the grey middle, 10 cm inward: touching and closed, but not by the grasp region
    _region_between_fingers(task, 0, below=0.0, along=0.10, height=task.end_pos(0)[2])
    assert not task.grab(0)
    task.close()


def test_lift_barrier_lift_and_hold_need_both_ends_up_level_and_held(env, monkeypatch):
    from mango_manip.tasks import lift_barrier as lb

    env.reset(seed=0, options={"goals": False})
    task = env.task
    held = {0: True, 1: True}
    monkeypatch.setattr(task, "grab", lambda i: held[i])
    rest = lb.TABLE_TOP_Z + lb.BAR_HALF[2]
    pose_object(task, task.bar, [0.0, 0.0, rest + lb.LIFT_HEIGHT + 0.01])
    assert task.lifted() and task.level()
    pose_object(task, task.bar, [0.0, 0.0, rest + lb.LIFT_HEIGHT - 0.01])
    assert not task.lifted()
    pose_object(task, task.bar, [0.0, 0.0, rest + 0.2])
    held[1] = False
    assert not task.lifted()  # raised, but one gripper let go
    held[1] = True

    def tilt(theta):  # about x: the grasp regions' heights differ by 2 * GRASP_OFFSET * sin(theta)
        pose_object(task, task.bar, [0.0, 0.0, rest + 0.2], quat=(np.cos(theta / 2), np.sin(theta / 2), 0.0, 0.0))

    tilt(0.08)
    assert task.level() and abs(task.end_pos(0)[2] - task.end_pos(1)[2]) > 0.03
    assert task.hold_steps == 0  # the task's own counter, cleared by reset
    assert not any(task.goal_checks()["hold"] for _ in range(lb.HOLD_STEPS - 1))
    tilt(0.12)  # still lifted, no longer level: the hold counter starts again
    checks = task.goal_checks()
    assert checks["lift"] and not task.level() and not checks["hold"] and task.hold_steps == 0
    tilt(0.0)
    held_steps = [task.goal_checks()["hold"] for _ in range(lb.HOLD_STEPS)]
    assert held_steps == [False] * (lb.HOLD_STEPS - 1) + [True]
    task.reset(seed=0)
    assert task.hold_steps == 0


def test_lift_barrier_descend_is_over_the_region_open_or_already_docked(env, hand_set_arms):
    from mango_manip.tasks import lift_barrier as lb

    env.reset(seed=0, options={"goals": False})
    task = env.task
    arms = hand_set_arms(task)
    pose_object(task, task.bar, [0.0, 0.0, lb.TABLE_TOP_Z + lb.BAR_HALF[2]])  # the real fingers far from it: not docked

    def hover(dx, dz, agent=(0, 1)):
        for i in agent:
            arms["grip"][i] = task.end_pos(i) + np.array([dx, 0.0, dz])

    hover(lb.XY_TOL - 0.005, 0.08)
    assert task.descend(0) and task.descend(1)
    hover(lb.XY_TOL + 0.005, 0.08, agent=(1,))
    assert task.descend(0) and not task.descend(1)
    for dz in (lb.DESCEND_HEIGHT[0] - 0.01, lb.DESCEND_HEIGHT[1] + 0.01):
        hover(0.0, dz)
        assert not task.descend(0)
    hover(0.0, 0.08)
    arms["opening"][0] = lb.OPEN_MIN - 0.01  # closed above the bar is not *descend*
    assert not task.descend(0) and task.descend(1)


def test_goal_images_deterministic_per_seed(env, reset0):
    cached = env.expert_goal_images(0).copy()
    env._goal_cache.clear()
    again = env.expert_goal_images(0)
    np.testing.assert_array_equal(cached, again)
    other = env.expert_goal_images(1)
    assert not np.array_equal(other, cached)
    # the goals differ from one another too: the arms move between snapshots
    assert all(not np.array_equal(cached[k], cached[k + 1]) for k in range(4))


def test_a_stage_start_shows_its_goal_s_image_from_the_expert_s_state(env, reset0):
    """``options={"stage_start": k}`` in pixel mode (tests/test_manip_state.py tests it in state mode)."""
    obs, infos = env.reset(seed=0, options={"stage_start": 3})
    np.testing.assert_array_equal(env.state(), env.expert_goal_states(0)[0][2])  # where goal 2 was first reached
    assert infos["agent_0"]["goal_index"] == 3 and infos["agent_0"]["stage"] == 3
    views = env.agent_images()
    for i, a in enumerate(env.possible_agents):
        np.testing.assert_array_equal(infos[a]["goal"], env.goal_images[3, i])
        np.testing.assert_array_equal(obs[a], views[i])


def test_goal_images_come_back_from_the_disk_cache_and_a_bad_file_is_drawn_again(env, tmp_path, monkeypatch):
    import mango_manip.env as env_module

    monkeypatch.setenv("MANGOBENCH_CACHE", str(tmp_path))
    drawn = env.expert_goal_images(11).copy()  # computed: the expert's run, then written
    (cached,) = tmp_path.rglob("seed-11.npy")
    assert "lift-barrier-64px-light-" in cached.parent.name
    np.testing.assert_array_equal(np.load(cached), drawn)

    def no_expert(*args, **kwargs):
        raise AssertionError("the expert ran although the seed's goal images are cached")

    env._goal_cache.clear()  # a new process: only the disk has them
    monkeypatch.setattr(env_module, "run_expert_episode", no_expert)
    np.testing.assert_array_equal(env.expert_goal_images(11), drawn)

    cached.write_bytes(cached.read_bytes()[:1000])  # truncated: drawn again, and the file made whole
    env._goal_cache.clear()
    with pytest.raises(AssertionError, match="the expert ran"):
        env.expert_goal_images(11)
    monkeypatch.undo()
    monkeypatch.setenv("MANGOBENCH_CACHE", str(tmp_path))
    np.testing.assert_array_equal(env.expert_goal_images(11), drawn)
    np.testing.assert_array_equal(np.load(cached), drawn)

    # an episode after a cache hit (no expert run before its reset) steps as one after the expert's run
    actions = np.random.default_rng(0).uniform(-1, 1, (20, 2, 8))

    def episode():
        env._goal_cache.clear()
        obs, _ = env.reset(seed=11)
        states = [env.state()]
        for a in actions:
            obs, *_ = env.step({name: a[i] for i, name in enumerate(env.possible_agents)})
            states.append(env.state())
        return np.stack(states), obs

    hit_states, hit_obs = episode()
    monkeypatch.setenv("MANGOBENCH_CACHE", "off")
    drawn_states, drawn_obs = episode()
    np.testing.assert_array_equal(hit_states, drawn_states)
    assert all(np.array_equal(hit_obs[a], drawn_obs[a]) for a in env.possible_agents)
    assert [p.name for p in tmp_path.rglob("*.npy")] == ["seed-11.npy"]  # off: nothing else written
    monkeypatch.setenv("MANGOBENCH_CACHE", str(tmp_path))
    for other in ((32, True, False), (64, False, False), (64, True, True)):  # other cameras: their own folders
        assert goal_cache.seed_file("lift-barrier", 11, *other).parent != cached.parent
    env._goal_cache.clear()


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


@pytest.mark.parametrize("name,kwargs", [("lift-barrier", {}), ("place-food", {"goals": False})])
def test_passes_pettingzoo_parallel_api_test(name, kwargs):
    """PettingZoo's own conformance test (reset takes options it does not use, spaces, dict keys...), with the
    faults it only warns about made errors. (place-food without goal images: the test resets from random
    seeds, and the expert's goal-image run costs more there than the whole test; the API is the same.)"""
    import warnings

    from pettingzoo.test import parallel_api_test

    env = mango_manip.make_env(name, max_episode_steps=20, **kwargs)
    with warnings.catch_warnings():
        warnings.filterwarnings("error", message="Live agent was not given|Agent was given|No agents present")
        parallel_api_test(env, num_cycles=25)  # past the 20-step limit: the agents leave together
    assert env.agents == [] and env.steps == 20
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
    task = task_spec("place-food").task_class()
    assert task.sim.model.nq + task.sim.model.nv == mango_manip.task_dims("place-food")["state_dim"]
    task.reset(seed=0)
    assert task.goals_held() == [False] * 5
    experts = []
    first, ever, _ = run_expert_episode(task, seed=0, noise=0.1, jitter=3, on_expert=experts.append)
    assert all(f is not None for f in first), first
    task.close()
    # no still wait an agent cannot time (expert_version 4): the food-arm waited ~28 steps above the food for
    # the lid-arm, and each arm dwelt 4-7 steps open at its grasp pose
    dwelt, waited = experts[0].dwelt, experts[0].waited
    assert waited[0, 1] < 10 and dwelt[1].tolist() == [0, 0], (dwelt[:2], waited[:2])
    assert waited[4:, 0].sum() > 20  # the lid-arm holds the lid up while the food goes in: counted as waits
    assert dwelt.sum() + waited.sum() <= first[-1] * 2
