"""The multi-agent locomotion envs against the supplement's Tables 1, 2 and 5 and against ogbench itself."""

import mujoco
import numpy as np
import pytest
from pettingzoo.test import parallel_api_test

from mango_loco import make_env

# Tables 2 and 5 of the supplement, written out independently of mango_loco.partitions.
ACTIONS = {
    "2x4": [["hip_1", "ankle_1", "hip_2", "ankle_2"], ["hip_4", "ankle_4", "hip_3", "ankle_3"]],
    "2x4d": [["hip_1", "ankle_1", "hip_4", "ankle_4"], ["hip_2", "ankle_2", "hip_3", "ankle_3"]],
    "4x2": [["hip_1", "ankle_1"], ["hip_2", "ankle_2"], ["hip_3", "ankle_3"], ["hip_4", "ankle_4"]],
}
OBSERVED = {
    "2x4": [["hip_1", "ankle_1", "hip_2", "ankle_2"], ["hip_3", "ankle_3", "hip_4", "ankle_4"]],
    "2x4d": ACTIONS["2x4d"],
    "4x2": ACTIONS["4x2"],
}
TABLE1 = {("antmaze", "2x4"): (21, 4), ("antmaze", "2x4d"): (21, 4), ("antmaze", "4x2"): (17, 2),
          ("antsoccer", "2x4"): (34, 4), ("antsoccer", "2x4d"): (34, 4), ("antsoccer", "4x2"): (30, 2)}
FAMILY_TASK = {"antmaze": "antmaze-medium-navigate-v0", "antsoccer": "antsoccer-arena-navigate-v0"}
ANT_CASES = [(fam, conf) for fam in FAMILY_TASK for conf in ACTIONS]


@pytest.fixture(scope="module")
def envs():
    cache = {}

    def get(fam, conf):
        if (fam, conf) not in cache:
            cache[(fam, conf)] = make_env(FAMILY_TASK[fam], conf)
        return cache[(fam, conf)]

    return get


def expected_local(env, agent_index):
    """The local observation built from MuJoCo's named joint access (no index arithmetic)."""
    data = env.maze.data
    parts = [data.joint("root").qpos, data.joint("root").qvel]
    if env.family == "antsoccer":
        parts += [data.joint("ball_root").qpos, data.joint("ball_root").qvel]
    joints = OBSERVED[env.agent_conf][agent_index]
    parts += [data.joint(j).qpos for j in joints] + [data.joint(j).qvel for j in joints]
    return np.concatenate(parts)


@pytest.mark.parametrize("fam,conf", ANT_CASES)
def test_dims_match_table1_and_spaces(envs, fam, conf):
    env = envs(fam, conf)
    obs, infos = env.reset(seed=0, options={"task_id": 1})
    obs_dim, act_dim = TABLE1[(fam, conf)]
    assert len(env.possible_agents) == len(ACTIONS[conf])
    for a in env.agents:
        assert env.observation_space(a).shape == (obs_dim,)
        assert env.action_space(a).shape == (act_dim,)
        assert obs[a].shape == (obs_dim,) and infos[a]["goal"].shape == (obs_dim,)
        assert env.observation_space(a).contains(obs[a])
    assert env.state().shape == ((29,) if fam == "antmaze" else (42,))


@pytest.mark.parametrize("fam,conf", ANT_CASES)
def test_action_reaches_exactly_its_actuator(envs, fam, conf):
    env = envs(fam, conf)
    model = env.maze.model
    for i, agent in enumerate(env.possible_agents):
        for k, joint in enumerate(ACTIONS[conf][i]):
            env.reset(seed=1)
            actions = {a: np.zeros(env.action_space(a).shape) for a in env.agents}
            actions[agent][k] = 0.7
            env.step(actions)
            ctrl = env.maze.data.ctrl
            for act_id in range(model.nu):
                act_joint = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, model.actuator_trnid[act_id, 0])
                assert ctrl[act_id] == pytest.approx(0.7 if act_joint == joint else 0.0), (agent, joint, act_joint)


@pytest.mark.parametrize("fam,conf", ANT_CASES)
def test_local_observations_are_the_named_joints(envs, fam, conf):
    env = envs(fam, conf)
    obs, _ = env.reset(seed=2, options={"task_id": 2})
    rng = np.random.default_rng(0)
    for _ in range(3):
        for i, a in enumerate(env.possible_agents):
            np.testing.assert_array_equal(obs[a], expected_local(env, i))
        obs, *_ = env.step({a: rng.uniform(-1, 1, env.action_space(a).shape) for a in env.agents})


@pytest.mark.parametrize("fam,conf", [("antmaze", "2x4"), ("antsoccer", "4x2")])
def test_local_goals_are_views_of_global_goal_and_success_is_ogbench(envs, fam, conf):
    env = envs(fam, conf)
    _, infos = env.reset(seed=3, options={"task_id": 3})
    goal = env.global_goal
    assert goal.shape == env.state().shape
    # Put the simulator at the goal state: the local observations there must equal the local goals.
    nq = env.maze.model.nq
    env.maze.set_state(goal[:nq], goal[nq:])
    env.global_obs = env.maze.get_ob()
    for i, a in enumerate(env.possible_agents):
        np.testing.assert_array_equal(infos[a]["goal"], expected_local(env, i))
    # Success flag equals ogbench's own test on the same state, both away from and at the goal.
    env.reset(seed=3, options={"task_id": 3})
    zero = {a: np.zeros(env.action_space(a).shape) for a in env.agents}
    _, rewards, _, _, infos = env.step(zero)
    assert infos["agent_0"]["success"] == float(env.maze.compute_success()) == 0.0
    assert rewards["agent_0"] == -1.0
    env.maze.set_state(goal[:nq], goal[nq:])  # at the goal state (antsoccer: the ball at its goal too)
    env.global_obs = env.maze.get_ob()
    _, rewards, terms, _, infos = env.step(zero)
    assert all(infos[a]["success"] == 1.0 for a in env.possible_agents) and env.maze.compute_success()
    assert rewards["agent_0"] == 0.0 and all(terms.values())


def test_pointmaze_oracle_reaches_goal_success_and_reward():
    from mango_loco.oracle import OraclePolicy

    env = make_env("pointmaze-medium-navigate-v0", "2x1")
    obs, infos = env.reset(seed=0, options={"task_id": 3})
    assert obs["agent_0"].shape == (2,) and np.array_equal(obs["agent_0"], obs["agent_1"])
    policy = OraclePolicy(env)
    successes = []
    while env.agents:
        _, rewards, terms, _, infos = env.step(policy.act())
        successes.append(infos["agent_0"]["success"])
    # ogbench terminates at the goal: only the last step succeeds, with reward 0 there and -1 before.
    assert successes[-1] == 1.0 and sum(successes) == 1.0 and rewards["agent_1"] == 0.0 and terms["agent_0"]
    assert np.linalg.norm(env.state() - env.maze.cur_goal_xy) <= 1.0


def test_point_agent_moves_only_its_axis():
    env = make_env("pointmaze-medium-navigate-v0", "2x1")
    env.reset(seed=0, options={"task_id": 1})
    before = env.state()
    obs, *_ = env.step({"agent_0": np.array([1.0]), "agent_1": np.array([0.0])})
    after = env.state()
    assert after[0] - before[0] == pytest.approx(0.2, abs=1e-6) and after[1] == pytest.approx(before[1], abs=1e-6)


@pytest.mark.parametrize("name,conf", [("antmaze-teleport-navigate-v0", "2x4d"), ("antsoccer-medium-stitch-v0", "2x4"),
                                       ("pointmaze-large-navigate-v0", "2x1"), ("antmaze-medium-stitch-v0", "4x2")])
def test_pettingzoo_parallel_api(name, conf):
    import warnings

    env = make_env(name, conf)
    with warnings.catch_warnings():
        # the API test reports some faults (a live agent given no observation, ...) only as warnings
        warnings.filterwarnings("error", message="Live agent was not given|Agent was given|No agents present")
        parallel_api_test(env, num_cycles=50)
    env.close()


def test_reset_is_reproducible_with_seed(envs):
    env = envs("antmaze", "2x4")
    a, _ = env.reset(seed=7, options={"task_id": 4})
    g1 = env.global_goal.copy()
    b, _ = env.reset(seed=7, options={"task_id": 4})
    assert all(np.array_equal(a[k], b[k]) for k in a) and np.array_equal(g1, env.global_goal)


def test_render_draws_the_simulator_s_current_state(envs):
    env = envs("antmaze", "4x2")
    env.reset(seed=0, options={"task_id": 1})
    frame = env.render()
    assert frame.shape == (200, 200, 3) and frame.dtype == np.uint8  # the env's render_width x render_height
    assert len(np.unique(frame.reshape(-1, 3), axis=0)) > 50  # a scene, not a blank or flat image
    np.testing.assert_array_equal(env.render(), frame)  # the same state draws the same picture
    qpos, qvel = env.maze.data.qpos.copy(), env.maze.data.qvel.copy()
    changed = lambda a, b: float((np.abs(a.astype(int) - b.astype(int)).max(-1) > 10).mean())  # noqa: E731
    moved = qpos.copy()
    moved[:2] += (4.0, 0.0)  # the ant one maze cell (4 m) along x: the camera follows it past other walls
    env.maze.set_state(moved, qvel)
    assert changed(env.render(), frame) > 0.02
    bent = qpos.copy()
    bent[7:] += 0.5  # every leg joint: the ant's own pose is drawn
    env.maze.set_state(bent, qvel)
    assert changed(env.render(), frame) > 0.001
    env.maze.set_state(qpos, qvel)
    np.testing.assert_array_equal(env.render(), frame)  # and comes back with it (nothing cached)


def test_video_frames_with_smaller_shadow_maps_look_like_ogbench_s(envs):
    """The env draws its frames with 1024 x 1024 shadow maps, not ogbench's 4096 (three times faster in
    Mesa's software renderer); the same state drawn by a renderer with ogbench's maps differs by a hundredth
    of a grey level on average, only along shadow edges."""
    import mujoco

    env = envs("antmaze", "2x4")
    env.reset(seed=0, options={"task_id": 2})
    model = env.maze.model
    frame = env.render()
    assert model.vis.quality.shadowsize == 1024
    model.vis.quality.shadowsize = 4096
    try:
        with mujoco.Renderer(model, 200, 200) as ogbench_maps:
            ogbench_maps.update_scene(env.maze.data, camera=env.maze.custom_camera)
            reference = ogbench_maps.render()
    finally:
        model.vis.quality.shadowsize = 1024
    diff = np.abs(frame.astype(int) - reference.astype(int))
    assert diff.mean() < 0.05 and (diff.max(-1) > 10).mean() < 0.002, (diff.mean(), (diff.max(-1) > 10).mean())


@pytest.mark.parametrize("name,conf,match", [
    ("antmaze-tiny-navigate-v0", "2x4", "unknown locomotion task"),
    ("antmaze-medium-navigate-v0", "3x3", "agent_conf '3x3' is not valid"),
    ("pointmaze-medium-navigate-v0", "2x4", "agent_conf '2x4' is not valid"),
])
def test_bad_names_and_confs(name, conf, match):
    with pytest.raises(ValueError, match=match):
        make_env(name, conf)


def test_bad_actions(envs):
    env = envs("antmaze", "2x4")
    env.reset(seed=0)
    good = {a: np.zeros(4) for a in env.agents}
    with pytest.raises(ValueError, match="shape"):
        env.step({**good, "agent_0": np.zeros(3)})
    with pytest.raises(ValueError, match="missing"):
        env.step({"agent_0": np.zeros(4)})
    with pytest.raises(ValueError, match="unexpected"):
        env.step({**good, "agent_9": np.zeros(4)})
    with pytest.raises(ValueError, match="NaN"):
        env.step({**good, "agent_1": np.array([0, np.nan, 0, 0])})
    with pytest.raises(ValueError, match="task_id"):
        env.reset(seed=0, options={"task_id": 6})


def test_building_envs_leaves_no_files_in_the_temp_dir(tmp_path, monkeypatch):
    """ogbench writes each maze's MJCF to a fresh temporary file; building, stepping and rendering our envs
    (maze and ball) must leave the temp dir as it was."""
    import tempfile

    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    for name, conf in (("pointmaze-medium-navigate-v0", "2x1"), ("antsoccer-arena-navigate-v0", "2x4")):
        env = make_env(name, conf)
        obs, _ = env.reset(seed=0)
        env.step({a: env.action_space(a).sample() for a in env.agents})
        assert env.render().ndim == 3
        env.close()
    assert list(tmp_path.iterdir()) == []
