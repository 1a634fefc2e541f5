"""The learned ant expert: the committed checkpoint walks where it is told in the maze, checkpoints round-trip,
training resumes where it stopped, and bad checkpoint files fail with a clear message."""

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np
import pytest
import torch

from mango_loco.expert import DEFAULT_CHECKPOINT, ExpertController, load_expert
from mango_loco.expert.learned_dribbler import load_dribbler
from mango_loco.expert.policy import Actor, policy_payload
from mango_loco.expert.sac import SACConfig, load_training_checkpoint, train
from mango_loco.tasks import make_ogbench

needs_checkpoint = pytest.mark.skipif(not DEFAULT_CHECKPOINT.is_file(), reason="assets/ant_expert.pt not committed")


def _walk(env, controller, start_ij, direction, steps=100):
    env.reset(seed=0, options={"task_info": {"init_ij": start_ij, "goal_ij": (1, 1)}})
    maze = env.unwrapped
    start = maze.get_xy()
    for _ in range(steps):
        ob, *_ = env.step(controller(maze.get_ob(), np.asarray(direction, dtype=np.float64)))
    return maze.get_xy() - start


@needs_checkpoint
def test_committed_expert_walks_commanded_directions_in_antmaze_medium():
    env = make_ogbench("antmaze-medium-v0")
    controller = load_expert(model=env.unwrapped.model)
    # Row 6 of the medium maze is free from column 1 to 3: about 10 m of corridor along x.
    east = _walk(env, controller, (6, 1), (1.0, 0.0))
    west = _walk(env, controller, (6, 3), (-1.0, 0.0))
    env.close()
    assert east[0] > 2.0 and abs(east[1]) < east[0], f"commanded +x, moved {east}"
    assert west[0] < -2.0 and abs(west[1]) < -west[0], f"commanded -x, moved {west}"


@needs_checkpoint
def test_oracle_policy_uses_the_expert_by_default():
    from mango_loco import make_env
    from mango_loco.expert.soccer_controller import DribbleController
    from mango_loco.oracle import OraclePolicy

    env = make_env("antmaze-medium-navigate-v0", "2x4")
    assert isinstance(OraclePolicy(env).controller, ExpertController)
    env.close()
    env = make_env("antsoccer-arena-navigate-v0", "4x2")
    assert isinstance(OraclePolicy(env).controller, DribbleController)
    env.close()


def test_online_training_ant_is_the_maze_ant():
    from mango_loco.expert.directional import check_same_ant, make_direction_env

    online = make_direction_env()
    for env_id in ("antmaze-medium-v0", "antsoccer-arena-v0"):
        maze = make_ogbench(env_id)
        check_same_ant(online.unwrapped.model, maze.unwrapped.model)
        maze.close()
    bad = make_ogbench("antmaze-medium-v0")
    bad.unwrapped.model.actuator_gear[0, 0] = 15.0
    with pytest.raises(ValueError, match="maze ant differs"):
        check_same_ant(online.unwrapped.model, bad.unwrapped.model)
    online.close()


def test_policy_checkpoint_round_trip_gives_identical_actions(tmp_path):
    torch.manual_seed(3)
    actor = Actor(hidden=64, layers=2)
    path = tmp_path / "policy.pt"
    torch.save(policy_payload(actor, 64, 2, steps=7, config={}), path)
    controller = load_expert(path)
    obs = np.random.default_rng(0).normal(size=(5, 29))
    direction = np.array([[0.6, 0.8]] * 5)
    with torch.no_grad():
        x = torch.as_tensor(np.concatenate([obs[:, 2:], direction], 1), dtype=torch.float32)
        expected = actor.deterministic(x).numpy()
    got = np.stack([controller(o, d) for o, d in zip(obs, direction)])
    # Expert outputs are in joint order hip_4, ankle_4, hip_1, ...; the antmaze actuators use that same order.
    np.testing.assert_allclose(got, expected, atol=1e-5)
    np.testing.assert_array_equal(got, np.stack([load_expert(path)(o, d) for o, d in zip(obs, direction)]))
    assert controller.info["steps"] == 7


def test_training_resumes_step_count_and_optimizer_state(tmp_path):
    torch.set_num_threads(1)
    cfg = SACConfig(total_steps=150, learning_starts=50, batch_size=32, hidden=32, log_every=50,
                    eval_every=10_000, eval_episodes=1, checkpoint_every=50, buffer_size=1000)
    train(cfg, tmp_path, progress=False)
    first = load_training_checkpoint(tmp_path / "checkpoint.pt")
    assert first["step"] == 150
    assert first["sac"]["q_opt"]["state"][0]["step"].item() == 100  # one update per step after learning_starts

    cfg.total_steps = 250
    train(cfg, tmp_path, resume=True, progress=False)
    second = load_training_checkpoint(tmp_path / "checkpoint.pt")
    assert second["step"] == 250
    # 100 more steps, the first 50 refilling the rebuilt buffer: Adam continues from 100, not from 0.
    assert second["sac"]["q_opt"]["state"][0]["step"].item() == 150
    steps_logged = [int(line.split(",")[0]) for line in (tmp_path / "log.csv").read_text().splitlines()[1:]]
    assert steps_logged == [50, 100, 150, 200, 250]
    # The exported policy is the trainer's actor.
    controller = load_expert(tmp_path / "policy.pt")
    actor = Actor(hidden=32)
    actor.load_state_dict(second["sac"]["actor"])
    x = np.random.default_rng(1).normal(size=29)
    with torch.no_grad():
        expected = actor.deterministic(torch.as_tensor(np.r_[x[2:], 1.0, 0.0], dtype=torch.float32)).numpy()
    np.testing.assert_allclose(controller(x, np.array([1.0, 0.0])), expected, atol=1e-5)
    # `mango expert eval --checkpoint RUN/checkpoint.pt` reads the policy the training checkpoint embeds
    from_ckpt = load_expert(tmp_path / "checkpoint.pt")
    np.testing.assert_allclose(from_ckpt(x, np.array([1.0, 0.0])), expected, atol=1e-5)


def test_expert_training_evaluates_every_eval_every_steps_whatever_log_every(tmp_path):
    torch.set_num_threads(1)
    cfg = SACConfig(total_steps=70, learning_starts=20, batch_size=16, hidden=16, log_every=50, eval_every=30,
                    eval_episodes=1, checkpoint_every=1000, buffer_size=200)
    train(cfg, tmp_path, progress=False)
    rows = [line.split(",") for line in (tmp_path / "log.csv").read_text().splitlines()[1:]]
    assert [(int(r[0]), r[3] != "") for r in rows] == [(30, True), (50, False), (60, True), (70, True)]
    assert (tmp_path / "best_policy.pt").is_file()


def test_missing_and_corrupt_checkpoints_fail_clearly(tmp_path):
    with pytest.raises(FileNotFoundError, match="missing.pt.*mango expert train"):
        load_expert(tmp_path / "missing.pt")
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"not a checkpoint")
    with pytest.raises(ValueError, match="bad.pt is unreadable"):
        load_expert(bad)
    other = tmp_path / "other.pt"
    torch.save({"weights": torch.zeros(3)}, other)
    with pytest.raises(ValueError, match="other.pt is not a mango-ant-expert"):
        load_expert(other)
    walker, dribbler = tmp_path / "walker.pt", tmp_path / "dribbler.pt"
    torch.save(policy_payload(Actor(hidden=16), 16, 2, steps=1, config={}), walker)
    torch.save(policy_payload(Actor(obs_dim=35, hidden=16), 16, 2, steps=1, config={}), dribbler)
    with pytest.raises(ValueError, match="35-input policy, not the 29-input walking expert"):
        load_expert(dribbler)
    with pytest.raises(ValueError, match="29-input policy, not the 35-input dribbler"):
        load_dribbler(walker)
    state = np.zeros(42)
    state[3] = 1.0  # identity torso quaternion
    assert load_dribbler(dribbler)(state, np.zeros(2), np.zeros(2)).shape == (8,)
    with pytest.raises(FileNotFoundError, match="start a run without --resume"):
        train(SACConfig(total_steps=10), tmp_path / "fresh", resume=True, progress=False)


def test_cli_reports_missing_checkpoint_as_one_line(tmp_path, capsys):
    from mangobench.cli import main

    assert main(["expert", "eval", "--checkpoint", str(tmp_path / "nope.pt"), "--tasks", "speed"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "nope.pt not found" in err


def test_dribble_planner_lines_up_behind_the_ball_then_pushes_through():
    from mango_loco.navigation import plan_direction

    ball, u = np.array([5.0, 5.0]), np.array([1.0, 0.0])  # push the ball toward +x
    # Right behind the ball, on the line: walk through it, along u.
    d = plan_direction(np.array([3.8, 5.0]), ball, u)
    assert d[0] > 0.99
    # Behind but 1 m off the line: head back toward the line and not past the ball yet.
    d = plan_direction(np.array([3.5, 6.0]), ball, u)
    assert d[1] < -0.3
    # In front of the ball: walk back around it (against u), keeping to the side the ant is on.
    d = plan_direction(np.array([6.0, 5.3]), ball, u)
    assert d[0] < 0 and d[1] > 0


@needs_checkpoint
def test_dribble_controller_acts_in_antsoccer_medium():
    from mango_loco import make_env
    from mango_loco.expert.soccer_controller import DribbleController

    env = make_env("antsoccer-medium-navigate-v0", "2x4")
    env.reset(seed=0, options={"task_id": 1})
    controller = DribbleController(env.maze, load_expert(model=env.maze.model))
    start = env.maze.get_agent_ball_xy()
    goal = env.maze.cur_goal_xy
    for _ in range(60):
        action = controller.act(env.state(), goal)
        assert action.shape == (8,) and np.all(np.abs(action) <= 1.0)
        env.step(dict(zip(env.possible_agents, env.partition.local_actions(action))))
    ant_ball_before = np.linalg.norm(start[0] - start[1])
    now = env.maze.get_agent_ball_xy()
    env.close()
    # Task 1 starts the ant two cells from the ball: in 60 steps it walks most of the way to it.
    assert np.linalg.norm(now[0] - now[1]) < ant_ball_before - 2.0


@needs_checkpoint
def test_dribbler_input_is_the_same_for_the_whole_scene_rotated_about_z():
    """The learned dribbler sees the scene in the ant's heading frame: turning ant, ball, their velocities and
    the two commanded directions by any angle about z leaves its 35-d input unchanged, and the yaw is gone."""
    from mango_loco import make_env
    from mango_loco.expert.geometry import qmul, qz
    from mango_loco.expert.learned_dribbler import DRIBBLE_OBS_DIM, DribblerInput

    env = make_env("antsoccer-arena-navigate-v0", "2x4")
    env.reset(seed=0, options={"task_id": 2})
    rng = np.random.default_rng(0)
    for _ in range(15):  # a pose with nonzero velocities
        env.step(dict(zip(env.possible_agents, env.partition.local_actions(rng.uniform(-1, 1, 8)))))
    model, g = env.maze.model, env.state().copy()
    env.close()
    inputs = DribblerInput(model)
    walk, u = np.array([0.6, -0.8]), np.array([-1.0, 0.0])
    ref = inputs(g, walk, u)
    assert ref.shape == (DRIBBLE_OBS_DIM,)
    nq = model.nq
    for angle in (0.7, -2.0, np.pi):
        c, s = np.cos(angle), np.sin(angle)
        rot = np.array([[c, -s], [s, c]])
        h = g.copy()
        for xy in (slice(0, 2), slice(15, 17), slice(nq, nq + 2), slice(nq + 14, nq + 16)):  # positions, lin. vel.
            h[xy] = rot @ g[xy]
        for q in (slice(3, 7), slice(18, 22)):  # torso and ball orientations
            h[q] = qmul(qz(angle), g[q])
        assert np.allclose(inputs(h, rot @ walk, rot @ u), ref, atol=1e-9)
    assert not np.allclose(inputs(g, walk, -u), ref)  # and it does see the direction


def test_symmetric_walker_sees_a_physically_identical_ant_and_walks_with_every_front():
    import mujoco

    from mango_loco import make_env
    from mango_loco.expert.soccer_controller import SymmetricWalker

    env = make_env("antsoccer-arena-navigate-v0", "2x4")
    env.reset(seed=0, options={"task_id": 1})
    maze = env.maze
    walker = SymmetricWalker(maze.model, load_expert(model=maze.model))
    for _ in range(20):  # a mid-stride pose with velocities
        env.step(dict(zip(env.possible_agents, env.partition.local_actions(walker(env.state(), np.array([1.0, 0.0]))))))
    ankles = ["left_ankle_geom", "right_ankle_geom", "third_ankle_geom", "fourth_ankle_geom"]
    ids = [mujoco.mj_name2id(maze.model, mujoco.mjtObj.mjOBJ_GEOM, n) for n in ankles]

    def feet(obs):
        data = mujoco.MjData(maze.model)
        data.qpos[:], data.qvel[:] = obs[:maze.model.nq], obs[maze.model.nq:]
        mujoco.mj_forward(maze.model, data)
        vel = np.zeros((4, 6))
        for r, g in enumerate(ids):
            mujoco.mj_objectVelocity(maze.model, data, mujoco.mjtObj.mjOBJ_GEOM, g, vel[r], 0)
        return np.concatenate([data.geom_xpos[ids] - data.qpos[:3], vel], axis=1)

    real = feet(env.state())
    for k in range(4):
        virtual, turn = walker.virtual_obs(env.state(), k)
        seen = feet(virtual)
        # The expert's view is the real ant turned by -turn about z, its legs relabelled: the same feet.
        back = seen.copy()
        for cols in ((0, 1), (3, 4), (6, 7)):  # feet position, angular and linear velocity xy
            back[:, cols] = seen[:, cols] @ np.array([[np.cos(turn), np.sin(turn)], [-np.sin(turn), np.cos(turn)]])
        for leg in back:
            assert np.min(np.linalg.norm(real - leg, axis=1)) < 1e-6
    for k in range(4):
        env.reset(seed=1, options={"task_id": 1})
        start = env.maze.get_agent_ball_xy()[0]
        for _ in range(40):
            action = walker(env.state(), np.array([0.0, 1.0]), k)  # the ant starts by the arena's -y wall
            env.step(dict(zip(env.possible_agents, env.partition.local_actions(action))))
        moved = env.maze.get_agent_ball_xy()[0] - start
        assert moved[1] > 2.0 and abs(moved[0]) < moved[1], f"front {k}: commanded +y, moved {moved}"
    env.close()


@needs_checkpoint
def test_dribble_controller_moves_the_ball_toward_the_goal_in_the_arena():
    from mango_loco import make_env
    from mango_loco.expert.soccer_controller import DribbleController
    from mango_loco.oracle import OraclePolicy

    env = make_env("antsoccer-arena-navigate-v0", "2x4")
    env.reset(seed=0, options={"task_id": 1})
    policy = OraclePolicy(env, controller=DribbleController(env.maze, load_expert(model=env.maze.model)))
    goal = env.maze.cur_goal_xy
    before = np.linalg.norm(env.maze.get_agent_ball_xy()[1] - goal)
    pushed = 0
    for _ in range(600):
        env.step(policy.act())
        pushed += policy.controller.mode == "push"
    after = np.linalg.norm(env.maze.get_agent_ball_xy()[1] - goal)
    env.close()
    # Task 1: the ant walks ~12 m to the ball, then pushes it; the ball starts 13 m from the goal.
    assert pushed > 100 and after < before - 3.0, (pushed, before, after)


def test_dribble_training_task_places_ball_and_goal_as_documented():
    from mango_loco.expert.learned_dribbler import DRIBBLE_OBS_DIM, make_dribble_env

    env = make_dribble_env(episode_steps=5)
    base = env.unwrapped
    starts = []
    for seed in (0, 1, 2, 0):
        obs, _ = env.reset(seed=seed)
        ant, ball = base.get_agent_ball_xy()
        assert obs.shape == (DRIBBLE_OBS_DIM,) and np.isfinite(obs).all()
        assert 0.5 - 1e-6 <= np.linalg.norm(ball - ant) <= 4.0 + 1e-6
        assert 6.0 - 1e-6 <= np.linalg.norm(base.cur_goal_xy - ball) <= 14.0 + 1e-6
        # the heading-frame ball offset has the world offset's length
        assert np.isclose(np.linalg.norm(obs[29:31]), np.linalg.norm(ball - ant))
        starts.append(np.concatenate([ant, ball, base.cur_goal_xy]))
    assert np.array_equal(starts[0], starts[3]) and not np.array_equal(starts[0], starts[1])  # seeded
    steps = 0
    while True:
        _, _, term, trunc, _ = env.step(np.zeros(8))
        steps += 1
        if term or trunc:
            break
    assert steps == 5 and trunc
    env.close()


def test_learned_dribbler_takes_over_only_near_the_ball():
    """Far from the ball the walker follows the planner; within 3 m (4 m once dribbling) the learned dribbler
    gets the planner's direction and the unit direction from the ball to its target."""
    from mango_loco import make_env
    from mango_loco.expert.soccer_controller import DribbleController

    calls = []

    def walker(g, d):
        calls.append(("walk", np.asarray(d).copy()))
        return np.zeros(8)

    def dribbler(g, d, u):
        calls.append(("dribble", np.asarray(u).copy()))
        return np.ones(8)

    env = make_env("antsoccer-arena-navigate-v0", "2x4")
    env.reset(seed=0, options={"task_id": 1})
    maze = env.maze
    ctrl = DribbleController(maze, walker, dribbler)
    ant, _ = maze.get_agent_ball_xy()
    goal = np.array(maze.cur_goal_xy, dtype=float)
    toward = (goal - ant) / np.linalg.norm(goal - ant)  # the ball stays inside the arena
    assert np.linalg.norm(goal - ant) > 7.0
    for dist, expected in ((6.0, "walk"), (2.5, "dribble"), (3.5, "dribble"), (4.5, "walk"), (3.5, "walk")):
        maze.set_agent_ball_xy(ant, ant + dist * toward)
        action = ctrl.act(np.concatenate([maze.data.qpos, maze.data.qvel]), goal)
        assert calls[-1][0] == expected, (dist, calls[-1][0])
        assert np.all(action == (1.0 if expected == "dribble" else 0.0))
        if expected == "dribble":
            assert np.isclose(np.linalg.norm(calls[-1][1]), 1.0, atol=1e-5)
    env.close()
