"""Manipulation from state (``make_env(name, obs="state")``, ``mango train --obs state``): the vector's layout,
its agreement with stored datasets, the goal vectors, and the train + evaluate path. One lift-barrier env per
module; real simulator, real dataset (tests/conftest.py's small_lift_barrier)."""

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import json

import numpy as np
import pytest
import torch

import mango_manip
from mango_manip import dataset_files, state_obs
from mango_manip.expert import make_expert

PROPRIO, POSE = state_obs.PROPRIO_DIM, state_obs.POSE_DIM


@pytest.fixture(scope="module")
def env():
    e = mango_manip.make_env("lift-barrier", obs="state")
    yield e
    e.close()


def test_each_agent_observes_its_proprioception_and_the_bar_s_pose_and_no_camera_is_drawn(env):
    obs, infos = env.reset(seed=3)
    for _ in range(5):
        obs, *_, infos = env.step({a: np.full(8, 0.3, np.float32) for a in env.possible_agents})
    qpos = env.data.qpos
    assert qpos.shape == (25,) and state_obs.state_dim(25) == PROPRIO + POSE == 30
    for i, a in enumerate(env.possible_agents):
        assert obs[a].shape == (30,) and obs[a].dtype == np.float32 and env.observation_space(a).contains(obs[a])
        np.testing.assert_array_equal(obs[a][:PROPRIO], env.proprioception(i).astype(np.float32))
        np.testing.assert_array_equal(obs[a][PROPRIO:], qpos[18:25].astype(np.float32))  # bar position, quaternion
        assert infos[a]["goal"].shape == (30,) and infos[a]["goal"].dtype == np.float32
    assert not np.array_equal(obs["agent_0"], obs["agent_1"])  # each its own arm; the bar's pose they share
    np.testing.assert_array_equal(obs["agent_0"][PROPRIO:], obs["agent_1"][PROPRIO:])
    assert env._agent_cam is None and env.goal_images is None  # nothing drawn, goals included


def test_the_free_joints_of_every_task_follow_the_two_arms_in_qpos_in_the_order_of_its_objects():
    """What state_obs reads without the model (training machines have no simulator), checked on the models."""
    import mujoco

    from mango_manip.tasks import task_spec

    for name, objects in (("lift-barrier", ["bar"]), ("place-food", ["pot", "lid", "food"])):
        task = task_spec(name).task_class()
        try:
            m = task.sim.model._model
            arm = [j for r in task.robots for j in (*r._ref_joint_pos_indexes, *r._ref_gripper_joint_pos_indexes["right"])]
            assert sorted(arm) == list(range(state_obs.ROBOT_QPOS))
            free = [j for j in range(m.njnt) if m.jnt_type[j] == mujoco.mjtJoint.mjJNT_FREE]
            assert [int(m.jnt_qposadr[j]) for j in free] == [18 + POSE * k for k in range(len(objects))]
            assert [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, j) for j in free] == [f"{o}_joint0" for o in objects]
            assert state_obs.num_objects(m.nq) == len(objects) and m.nq == 18 + POSE * len(objects)
        finally:
            task.close()
    assert state_obs.state_dim(39) == 44  # place-food: 23 + pot, lid, food


def test_a_dataset_loads_as_the_vectors_the_env_observes_on_the_same_states(env, small_lift_barrier):
    ds = dataset_files.load_multiagent(small_lift_barrier, obs="state")
    arrays, _ = dataset_files.load(small_lift_barrier)
    assert [o.shape for o in ds.local_observations] == [(len(ds), 30)] * 2 and ds.meta["obs"] == "state"
    np.testing.assert_array_equal(ds.observations, np.concatenate(ds.local_observations, axis=1))
    # replayed from the episode's seed with its stored actions, the env observes each row's vector exactly
    first_end = int(arrays["episode_ends"][0])
    obs, _ = env.reset(seed=int(arrays["episode_seeds"][0]), options={"goals": False})
    for t in range(first_end + 1):
        for i, a in enumerate(env.possible_agents):
            np.testing.assert_array_equal(obs[a], ds.local_observations[i][t], err_msg=f"row {t}, {a}")
        obs, *_ = env.step({a: arrays[f"actions/{a}"][t] for a in env.possible_agents})
    # a stored state restored: the same vector, but for the gripper pose, which a step leaves as MuJoCo's
    # kinematics of its last physics substep (2 ms earlier) and set_state recomputes at the state itself
    gripper = slice(16, PROPRIO)
    for row in (0, 40, len(ds) - 1):
        env.set_state(np.r_[arrays["qpos"][row], arrays["qvel"][row]])
        restored = env.state_observation()
        for i in range(2):
            stored = ds.local_observations[i][row]
            np.testing.assert_array_equal(np.delete(restored[i], gripper), np.delete(stored, gripper))
            np.testing.assert_allclose(restored[i][gripper], stored[gripper], atol=1e-3)


def test_each_goal_vector_is_the_observation_where_the_expert_was_first_credited_with_it(env):
    obs, infos = env.reset(seed=0)
    states, vectors = env.expert_goal_states(0)
    assert states.shape == (5, 49) and states.dtype == np.float64 and vectors.shape == (5, 2, 30)
    np.testing.assert_array_equal(infos["agent_1"]["goal"], vectors[0, 1])
    expert = make_expert(env, seed=0)
    credited = {}
    for _ in range(env.max_episode_steps):
        obs, _, terms, _, infos = env.step(expert.act())
        for k, done in enumerate(infos["agent_0"]["reached"]):
            if done and k not in credited:
                credited[k] = (obs, env.state())
        if terms["agent_0"]:
            break
    assert sorted(credited) == [0, 1, 2, 3, 4]
    for k, (seen, state) in credited.items():
        np.testing.assert_array_equal(state, states[k])
        for i, a in enumerate(env.possible_agents):
            np.testing.assert_array_equal(seen[a], vectors[k, i])
    assert not np.array_equal(vectors[0], vectors[4])


def test_goal_states_come_back_from_the_disk_cache_and_a_bad_file_is_computed_again(env, tmp_path, monkeypatch):
    import mango_manip.env as env_module

    monkeypatch.setenv("MANGOBENCH_CACHE", str(tmp_path))
    env._goal_states.clear()
    states, vectors = env.expert_goal_states(12)
    (cached,) = tmp_path.rglob("seed-12.npz")
    assert cached.parent.parent.name == "goal-states"

    def no_expert(*args, **kwargs):
        raise AssertionError("the expert ran although the seed's goal states are cached")

    env._goal_states.clear()
    monkeypatch.setattr(env_module, "run_expert_episode", no_expert)
    again = env.expert_goal_states(12)
    np.testing.assert_array_equal(again[0], states)
    np.testing.assert_array_equal(again[1], vectors)
    cached.write_bytes(cached.read_bytes()[:300])
    env._goal_states.clear()
    with pytest.raises(AssertionError, match="the expert ran"):
        env.expert_goal_states(12)
    env._goal_states.clear()


def test_observation_modes_and_their_refusals():
    with pytest.raises(ValueError, match="obs must be one of pixels, pixels\\+proprio, state, got 'depth'"):
        mango_manip.make_env("lift-barrier", obs="depth")
    with pytest.raises(ValueError, match="proprio=True is obs='pixels\\+proprio'"):
        mango_manip.make_env("lift-barrier", obs="state", proprio=True)
    with pytest.raises(ValueError, match="proprioception of agent 1 has shape"):
        state_obs.state_vectors(np.zeros(25), [np.zeros(23), np.zeros(22)])
    with pytest.raises(ValueError, match="a qpos of 20 entries is not two Pandas"):
        state_obs.state_vectors(np.zeros(20), [np.zeros(23)] * 2)


@pytest.fixture(scope="module")
def state_run(small_lift_barrier, tmp_path_factory):
    """`mango train --obs state`: a 3-step GCMBC run (what such a checkpoint looks like, not a good policy)."""
    from mangobench.cli import main as mango

    run = tmp_path_factory.mktemp("runs") / "lb-state"
    assert mango(["train", "--dataset", str(small_lift_barrier), "--algo", "gcmbc", "--obs", "state", "--steps", "3",
                  "--batch-size", "8", "--hidden", "16", "--layers", "1", "--final-eval-episodes", "0",
                  "--log-every", "1", "--out", str(run), "--no-progress"]) == 0
    return run


def test_train_from_state_records_the_mode_and_the_evaluator_acts_from_state(state_run, tmp_path):
    """The MLPs on the vectors, no crops; `run_goals.py --run` evaluates in state mode because the checkpoint
    says so, and films the cameras it drew for the film alone."""
    import imageio.v3 as iio

    from baselines.checkpoints import load_agent
    from mangobench.commands.evaluate import main as run_goals

    agent, config, step = load_agent(state_run)
    assert step == 3 and config["obs"] == "state" and config["obs_dims"] == [30, 30]
    assert config["agent"]["encoder"] == "mlp" and config["agent"]["p_aug"] == 0.0
    assert tuple(agent.spec.obs_shape) == (30,) and tuple(agent.spec.global_obs_shape) == (60,)
    out = tmp_path / "goals.json"
    assert run_goals(["--run", str(state_run), "--episodes", "2", "--envs", "1", "--workers", "0", "--max-steps", "3",
                      "--video-dir", str(tmp_path / "videos"), "--out", str(out), "--no-progress"]) == 0
    report = json.loads(out.read_text())
    assert report["obs"] == "state" and report["episodes"] == 2 and set(report["per_goal"]) == {"1", "2", "3", "4", "5"}
    frames = iio.imread(tmp_path / "videos" / "lift-barrier_ep0.mp4")
    from eval.video import BAR, LABEL

    top = BAR + LABEL  # agent 0's view tile: under the caption bar and its label strip
    assert frames.shape == (4, BAR + 2 * (LABEL + 128), 512, 3) and frames[:, top:top + 128, 256:384].std() > 5


def test_the_state_presets_are_the_mlp_ones_and_pixels_stay_the_default(small_lift_barrier):
    from baselines import train as training

    # OGBench's state HIQL: the low actor leaves the goal representation to the value loss
    cfg = training.resolve_config(str(small_lift_barrier), "2x1arm", "ihiql", "lift-barrier", {"obs": "state"})
    assert cfg["obs"] == "state" and not cfg["agent"]["low_actor_rep_grad"] and cfg["agent"]["encoder"] == "mlp"
    assert cfg["steps"] == 15000 and cfg["batch_size"] == 256 and cfg["agent"]["subgoal_steps"] == 10
    assert cfg["agent"]["state_norm"]  # manipulation's vectors are z-scored; images and locomotion's are not
    pixels = training.resolve_config(str(small_lift_barrier), "2x1arm", "ihiql", "lift-barrier")
    assert pixels["obs"] == "pixels" and pixels["agent"]["encoder"] == "impala_small" and pixels["agent"]["low_actor_rep_grad"]
    assert not pixels["agent"]["state_norm"]
    loco = training.resolve_config("pointmaze-medium-navigate-v0", "2x1", "gcmbc", "pointmaze-medium-navigate-v0")
    assert loco["obs"] == "state" and not loco["agent"]["state_norm"]
    with pytest.raises(ValueError, match="--obs pixels: pointmaze-medium-navigate-v0 is a locomotion task"):
        training.resolve_config("pointmaze-medium-navigate-v0", "2x1", "gcmbc", "pointmaze-medium-navigate-v0",
                                {"obs": "pixels"})


@pytest.mark.parametrize("algo", ["gcmbc", "ihiql", "icrl", "hiql_ctde", "gcomiga", "gcomar", "dp"])
def test_every_state_input_is_z_scored_by_the_data_and_the_checkpoint_keeps_it(small_lift_barrier, tmp_path, algo):
    """With state_norm (the manipulation state preset), every vector input of every network reads the data's
    per-dimension mean and std: its own agent's, fused with the goal's (the same statistics twice), or the
    global vector's; on the dataset's own vectors it gives mean 0 and std 1 wherever the data's std is above
    the floor. A checkpoint carries them, and an agent loaded from it normalizes alike."""
    from baselines import train as training
    from baselines.encoders import STATE_STD_FLOOR, VectorInput
    from conftest import train_run
    from mango_manip.dataset_files import load_multiagent

    over = {"obs": "state", "steps": 1, "batch_size": 8, "final_eval_episodes": 0, "log_every": 1, "save_every": 1}
    over.update({"down_dims": [8, 16], "step_embed_dim": 8} if algo == "dp" else {"hidden": 8, "layers": 1})
    train_run(training.resolve_config(str(small_lift_barrier), "2x1arm", algo, "lift-barrier", over),
              tmp_path / "run", progress=False)
    agent, config, _ = training.load_agent(tmp_path / "run")
    assert config["agent"]["state_norm"]
    local = np.stack(load_multiagent(str(small_lift_barrier), obs="state").local_observations).astype(np.float64)
    mean, std = local.mean(1), np.maximum(local.std(1), STATE_STD_FLOOR)  # (2, 30)
    expected = {(2, 30): (mean, std), (2, 60): (np.tile(mean, 2), np.tile(std, 2)),
                (1, 60): (mean.reshape(1, -1), std.reshape(1, -1)), (1, 120): (np.tile(mean.reshape(1, -1), 2),
                                                                       np.tile(std.reshape(1, -1), 2))}
    inputs = [m for m in agent.modules() if isinstance(m, VectorInput)]
    assert inputs and all(m.normalize for m in inputs)
    for m in inputs:
        want_mean, want_std = expected[tuple(m.mean.shape)]
        np.testing.assert_allclose(m.mean.numpy(), want_mean, atol=1e-6)
        np.testing.assert_allclose(m.std.numpy(), want_std, rtol=1e-5)
    local_input = next((m for m in inputs if tuple(m.mean.shape) == (2, 30)), None)
    if local_input is not None:
        z = local_input(torch.as_tensor(local, dtype=torch.float32)).double().numpy()
        moving = local.std(1) > STATE_STD_FLOOR
        np.testing.assert_allclose(z.mean(1), 0.0, atol=1e-4)
        np.testing.assert_allclose(z.std(1)[moving], 1.0, atol=1e-4)


def test_state_training_refuses_random_crops_and_locomotion_refuses_pixels(small_lift_barrier, capsys):
    from mangobench.cli import main as mango
    from mangobench.loading import load_dataset

    assert mango(["train", "--dataset", str(small_lift_barrier), "--algo", "gcmbc", "--obs", "state",
                  "--set", "p_aug=0.5", "--steps", "1"]) == 2
    assert "random crops need image observations, and --obs state reads state vectors" in capsys.readouterr().err
    with pytest.raises(ValueError, match="locomotion datasets are state vectors"):
        load_dataset("pointmaze-medium-navigate-v0", None, "pixels")
    with pytest.raises(ValueError, match="obs must be pixels or state for a manipulation dataset"):
        dataset_files.load_multiagent(small_lift_barrier, obs="pixels+proprio")


# per-stage resets ----------------------------------------------------------------------------------------------


def test_a_stage_start_is_the_expert_s_state_where_the_previous_goal_was_first_credited(env):
    states, vectors = env.expert_goal_states(0)
    ordinary, _ = env.reset(seed=0, options={"stage_start": 0})
    start = env.state()
    for k in range(1, 5):
        obs, infos = env.reset(seed=0, options={"stage_start": k})
        np.testing.assert_array_equal(env.state(), states[k - 1])
        info = infos["agent_0"]
        assert info["goal_index"] == k and info["stage"] == k and info["goal_name"] == env.goal_names[k]
        assert info["reached"] == [False] * 5 and info["success"] == 0.0  # goals before k count as given
        for i, a in enumerate(env.possible_agents):
            np.testing.assert_array_equal(infos[a]["goal"], vectors[k, i])
            # the arm's controller reads the restored joints: its first step is relative to them, not to the reset's
            arm = env.task.robots[i].composite_controller.part_controllers["right"]
            np.testing.assert_array_equal(arm.joint_pos, states[k - 1][arm.qpos_index])
    env.reset(seed=0, options={"stage_start": 0})
    np.testing.assert_array_equal(env.state(), start)


def test_a_bad_stage_start_is_refused(env):
    for bad in (5, -1, 1.5, True, "2"):
        with pytest.raises(ValueError, match=r"options\['stage_start'\] must be an integer in 0..4 \(the goal whose stage"):
            env.reset(seed=0, options={"stage_start": bad})
    with pytest.raises(ValueError, match=r"options\['goal'\]=1 contradicts options\['stage_start'\]=2"):
        env.reset(seed=0, options={"goal": 1, "stage_start": 2})
    env.reset(seed=0, options={"goal": 2, "stage_start": 2})  # the same goal, said twice


class HoldStill:
    """Every joint where it is, grippers closed: from *hold*'s stage start that holds the lifted bar."""

    def reset(self, slot, env, seed):
        pass

    def act(self, slots, observations, goals):
        return [{a: np.r_[np.zeros(7), 1.0] for a in obs} for obs in observations]


def test_the_evaluator_runs_each_episode_from_a_stage_start_and_reports_the_goals_from_there():
    from eval.evaluator import evaluate

    common = dict(episodes=2, seed=0, envs=1, workers=0, max_steps=30, progress=False, obs="state", policy_name="still")
    held = evaluate(HoldStill(), "lift-barrier", stage_start=5, **common)
    assert held.per_goal == {5: [1.0, 1.0]} and held.goal_names == ["hold"] and held.summary()["stage_start"] == 5
    assert held.lines()[0].endswith("each from the start of goal 5 (hold): the expert's state there")
    still = evaluate(HoldStill(), "lift-barrier", **common)  # from the ordinary start, holding still reaches nothing
    assert sorted(still.per_goal) == [1, 2, 3, 4, 5] and still.mean == 0.0 and "stage_start" not in still.summary()
    with pytest.raises(ValueError, match=r"--stage-start must be a goal number in 1..5 \(descend, dock, grab, lift, hold\), got 6"):
        evaluate(HoldStill(), "lift-barrier", stage_start=6, **common)
    with pytest.raises(ValueError, match="--stage-start is for manipulation tasks"):
        evaluate(HoldStill(), "pointmaze-medium-navigate-v0", "2x1", stage_start=2, episodes=1, progress=False)


def test_run_goals_stage_start_from_a_checkpoint(state_run, tmp_path):
    from mangobench.commands.evaluate import main as run_goals

    out = tmp_path / "from-lift.json"
    assert run_goals(["--run", str(state_run), "--stage-start", "4", "--episodes", "1", "--envs", "1", "--workers", "0",
                      "--max-steps", "2", "--out", str(out), "--no-progress"]) == 0
    report = json.loads(out.read_text())
    assert report["stage_start"] == 4 and set(report["per_goal"]) == {"4", "5"}
    assert report["goal_names"] == {"4": "lift", "5": "hold"}


@pytest.mark.slow
def test_tiny_state_gcmbc_learns_to_descend_and_dock(small_lift_barrier, tmp_path):
    """GCMBC from state vectors, trained on 10 real expert episodes for 1500 steps (seconds of CPU), brings both
    grippers to the descend and the dock poses (goals 1 and 2) from evaluation seeds it never saw, where a
    random policy reaches neither. Measured on the test's data, 16 evaluation seeds, 60 steps, training seeds
    0 / 1 / 2 (AMD EPYC, load average 10-12, 2026-12-23): descend 14 / 7 / 13 of 16, dock 13 / 6 / 13; 600
    steps gave 2 / 0 / 7 descend. About 23 s of CPU for training and evaluation."""
    from baselines import train as training
    from conftest import train_run
    from eval.evaluator import evaluate, evaluate_agent
    from eval.policies import scripted_policy

    cfg = training.resolve_config(str(small_lift_barrier), "2x1arm", "gcmbc", "lift-barrier", {
        "obs": "state", "steps": 1500, "lr": 1e-3, "batch_size": 256, "hidden": 256, "layers": 2, "threads": 1,
        "final_eval_episodes": 0, "log_every": 500, "save_every": 1500})
    train_run(cfg, tmp_path / "run", progress=False)
    agent, config, _ = training.load_agent(tmp_path / "run")
    learned = evaluate_agent(agent, config, episodes=16, seed=1, max_steps=60, envs=2, workers=0)
    random = evaluate(scripted_policy("random", "manip"), "lift-barrier", episodes=16, seed=1, max_steps=60, envs=2,
                      progress=False, workers=0, obs="state")
    print("\n".join(learned.lines() + random.lines()))
    assert random.rate(1) == random.rate(2) == 0.0
    assert learned.rate(1) >= 4 / 16 and learned.rate(2) >= 2 / 16, learned.lines()
