"""Dataset generation: determinism, OGBench recipe properties, worker/chunk invariance, resume after a kill."""

import os
import signal
import subprocess
import sys
import time

import h5py
import numpy as np
import pytest

from mango_loco import datagen, load_dataset, oracle
from mango_loco.datagen import Guide, generate, maze_episode
from mango_loco.oracle import point_controller
from mango_loco.tasks import make_ogbench
from mangobench.cli import main as mango

POINT = "pointmaze-medium-navigate-v0"
KEYS = ("observations", "actions", "terminals", "qpos", "qvel", "episode_ends", "episode_ids", "infos/success",
        "infos/goal_xy", "infos/direction")


def read(path):
    with h5py.File(path) as f:
        return {k: f[k][...] for k in KEYS}, dict(f.attrs)


def assert_same(a, b):
    """Byte-identical arrays: same dtype, shape and bytes (not merely equal values)."""
    for k in KEYS:
        assert (a[k].dtype, a[k].shape) == (b[k].dtype, b[k].shape) and a[k].tobytes() == b[k].tobytes(), k


@pytest.fixture(scope="module")
def point_env():
    env = make_ogbench("pointmaze-medium-v0", terminate_at_goal=False).unwrapped
    return env, Guide(env)


def test_same_seed_same_arrays_other_seed_differs(tmp_path):
    kw = dict(episodes=3, steps=60, val_episodes=1, progress=False)
    a = generate(POINT, seed=7, out=tmp_path / "a.hdf5", **kw)
    b = generate(POINT, seed=7, out=tmp_path / "b.hdf5", chunk_episodes=1, **kw)  # other chunking too
    c = generate(POINT, seed=8, out=tmp_path / "c.hdf5", **kw)
    (ra, attrs), (rb, _), (rc, _) = (read(r["paths"][0]) for r in (a, b, c))
    assert_same(ra, rb)
    assert not np.array_equal(ra["observations"], rc["observations"])
    assert attrs["seed"] == 7 and attrs["noise"] == 0.5 and attrs["recipe"] == "navigate" and attrs["split"] == "train"
    assert attrs["expert_sha256"] == "" and "ogbench" in attrs["versions"]
    val, vattrs = read(a["paths"][1])
    assert vattrs["split"] == "val" and len(val["terminals"]) == 60
    assert not np.array_equal(val["observations"], ra["observations"][:60])  # val is its own random stream
    assert not list(tmp_path.glob("*.parts-*")), "part files left after a finished run"


def test_workers_do_not_change_the_data(tmp_path):
    kw = dict(episodes=4, steps=50, val_episodes=0, chunk_episodes=1, progress=False)
    one = generate(POINT, workers=1, out=tmp_path / "w1.hdf5", **kw)
    two = generate(POINT, workers=2, out=tmp_path / "w2.hdf5", **kw)
    assert_same(read(one["paths"][0])[0], read(two["paths"][0])[0])


def test_navigate_resamples_the_goal_on_arrival(point_env):
    env, guide = point_env
    draws = datagen.episode_randomness(0, "train", 0)
    ep = maze_episode(env, guide, point_controller, "navigate", 600, 0.5, draws)
    goal, success = ep["infos/goal_xy"], ep["infos/success"].astype(bool)
    changed = np.any(goal[1:] != goal[:-1], axis=1)
    assert success.sum() >= 2, "the oracle should reach several goals in 600 steps"
    np.testing.assert_array_equal(changed, success[:-1])  # a new goal exactly after each arrival, never otherwise
    vertex = set(guide.vertex_cells)
    assert all(env.xy_to_ij(g) in vertex for g in goal)
    # Each recorded arrival is real: the next observation is within ogbench's tolerance of the old goal.
    for t in np.flatnonzero(success[:-1]):
        assert np.linalg.norm(ep["observations"][t + 1, :2] - goal[t]) <= 1.0


def test_stitch_goal_is_four_bfs_cells_from_the_start(point_env):
    env, guide = point_env
    for k in range(12):
        draws = datagen.episode_randomness(0, "train", k)
        ep = maze_episode(env, guide, point_controller, "stitch", 30, 0.2, draws)
        start_ij = env.xy_to_ij(ep["observations"][0, :2])
        goal = ep["infos/goal_xy"]
        assert np.all(goal == goal[0]), "stitch never resamples its goal"
        _, bfs = env.get_oracle_subgoal(goal[0], goal[0])  # ogbench's BFS distances from the goal cell
        assert bfs[start_ij] == datagen.STITCH_DISTANCE


def test_explore_direction_changes_every_ten_steps(point_env):
    env, guide = point_env
    draws = datagen.episode_randomness(0, "train", 0)
    ep = maze_episode(env, guide, point_controller, "explore", 95, 1.0, draws)
    d = ep["infos/direction"]
    np.testing.assert_allclose(np.linalg.norm(d, axis=1), 1.0, atol=1e-5)
    changed = np.any(d[1:] != d[:-1], axis=1)
    np.testing.assert_array_equal(np.flatnonzero(changed) + 1, np.arange(10, 95, 10))


def test_recipe_sizes_match_ogbench():
    assert datagen.recipe("antmaze-medium-navigate-v0") == {"recipe": "navigate", "episodes": 1000, "steps": 1001, "noise": 0.2}
    assert datagen.recipe("antmaze-giant-navigate-v0")["episodes"] == 500
    assert datagen.recipe("antmaze-giant-navigate-v0")["steps"] == 2001
    assert datagen.recipe("antmaze-large-stitch-v0") == {"recipe": "stitch", "episodes": 5000, "steps": 201, "noise": 0.2}
    assert datagen.recipe("antmaze-teleport-explore-v0") == {"recipe": "explore", "episodes": 10000, "steps": 501, "noise": 1.0}
    assert datagen.recipe("antsoccer-medium-stitch-v0")[("episodes")] == 8000
    assert datagen.recipe("antsoccer-medium-navigate-v0")["episodes"] == 4000


def test_killed_generation_resumes_without_lost_or_duplicate_episodes(tmp_path, capsys):
    args = ["--episodes", "30", "--steps", "300", "--val-episodes", "0", "--chunk-episodes", "1", "--no-progress"]
    out = tmp_path / "run.hdf5"
    proc = subprocess.Popen([sys.executable, "-m", "mangobench.cli", "datagen", POINT, "--out", str(out), *args],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    deadline = time.time() + 120
    parts = []
    while time.time() < deadline and len(parts) < 3 and proc.poll() is None:
        parts = list(tmp_path.glob("run.hdf5.parts-*/*.hdf5"))
        time.sleep(0.02)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    assert not out.exists(), "the run finished before it could be interrupted"
    # a part being written when the kill came is a temporary sibling (name.tmp-PID.hdf5), not a finished part
    finished = len([p for p in tmp_path.glob("run.hdf5.parts-*/*.hdf5") if ".tmp-" not in p.name])
    assert 3 <= finished < 30
    capsys.readouterr()
    assert mango(["datagen", POINT, "--out", str(out), *args]) == 0
    said = capsys.readouterr().out
    assert f"({(30 - finished) * 300} made now, {finished} parts reused from an earlier run)" in said, said
    resumed, attrs = read(out)
    np.testing.assert_array_equal(resumed["episode_ids"], np.arange(30))
    assert attrs["num_episodes"] == 30 and len(resumed["terminals"]) == 30 * 300
    reference = generate(POINT, episodes=30, steps=300, val_episodes=0, out=tmp_path / "ref.hdf5", progress=False)
    assert_same(resumed, read(reference["paths"][0])[0])
    assert not list(tmp_path.glob("run.hdf5.parts-*")) and not list(tmp_path.glob("*.tmp-*"))


def test_datagen_cli_reports_and_rejects_bad_input(tmp_path, capsys):
    out = tmp_path / "cli.hdf5"
    assert mango(["datagen", POINT, "--episodes", "2", "--steps", "40", "--out", str(out), "--no-progress"]) == 0
    text = capsys.readouterr().out
    assert "2 episodes, 80 steps, 78 transitions" in text and "cli-val.hdf5" not in text  # 2 // 10 == 0 val episodes
    assert len(load_dataset(out, "2x1")) == 80
    for argv, needle in [
        (["datagen", "antmaze-huge-navigate-v0"], "unknown dataset 'antmaze-huge-navigate-v0'; valid names: antmaze-medium-navigate-v0"),
        (["datagen", POINT, "--episodes", "0"], "argument --episodes: must be >= 1, got 0"),
        (["datagen", POINT, "--out", str(tmp_path / "x.npz")], "must end in .hdf5"),
    ]:
        assert mango(argv) == 2
        err = capsys.readouterr().err
        assert needle in err and len(err.strip().splitlines()) == 1, err


@pytest.fixture(scope="module")
def expert_ckpt(tmp_path_factory):
    """A random-weights ant expert in the committed one's format, never the default (assets/ant_expert.pt): a
    generate() that ignored ``expert=`` would use (and record) the default one, and the tests would see it."""
    import torch
    from mango_loco.expert.policy import Actor, policy_payload

    torch.manual_seed(0)
    path = tmp_path_factory.mktemp("expert") / "random_expert.pt"
    torch.save(policy_payload(Actor(), 256, 2, 0, {}), path)
    assert datagen.sha256_of(path) != datagen.sha256_of(oracle.expert_checkpoint())
    return path


@pytest.fixture(scope="module")
def dribbler_ckpt(tmp_path_factory):
    import torch
    from mango_loco.expert.learned_dribbler import DRIBBLE_OBS_DIM
    from mango_loco.expert.policy import Actor, policy_payload

    torch.manual_seed(1)
    path = tmp_path_factory.mktemp("dribbler") / "random_dribbler.pt"
    payload = policy_payload(Actor(obs_dim=DRIBBLE_OBS_DIM), 256, 2, 0, {})
    torch.save(payload, path)
    return path


@pytest.mark.parametrize("name,conf,local_dim", [("antmaze-medium-navigate-v0", "2x4", 21),
                                                  ("antmaze-large-explore-v0", "2x4d", 21),
                                                  ("antsoccer-arena-navigate-v0", "4x2", 30)])
def test_ant_datasets_record_the_expert_checksum(tmp_path, expert_ckpt, dribbler_ckpt, name, conf, local_dim):
    soccer = name.startswith("antsoccer")
    result = generate(name, episodes=2, steps=40, val_episodes=0, out=tmp_path / "ant.hdf5", expert=expert_ckpt,
                      dribbler=dribbler_ckpt if soccer else None, progress=False)
    ds = load_dataset(result["paths"][0], conf)
    assert ds.meta["expert_sha256"] == datagen.sha256_of(expert_ckpt) and "load_expert" in ds.meta["controller"]
    if soccer:
        assert ds.meta["dribbler_sha256"] == datagen.sha256_of(dribbler_ckpt)
    assert ds.meta["noise"] == datagen.recipe(name)["noise"]
    assert ds.local_observations[0].shape == (80, local_dim)
    assert np.abs(ds.observations[1:40, :2] - ds.observations[0, :2]).max() > 0.01  # the ant moved
    # the given expert drove the ant: the same recipe and seed with the default expert gives other actions
    default = generate(name, episodes=2, steps=40, val_episodes=0, out=tmp_path / "default.hdf5",
                       dribbler=dribbler_ckpt if soccer else None, progress=False)
    ds_default = load_dataset(default["paths"][0], conf)
    assert ds_default.meta["expert_sha256"] == datagen.sha256_of(oracle.expert_checkpoint()) != ds.meta["expert_sha256"]
    assert not np.array_equal(ds.local_actions[0], ds_default.local_actions[0])


@pytest.mark.parametrize("name", ["antmaze-medium-stitch-v0", "antmaze-medium-explore-v0", "antsoccer-arena-stitch-v0",
                                  "antsoccer-arena-navigate-v0"])
def test_ant_and_soccer_datasets_same_seed_same_bytes_other_seed_differs(tmp_path, name):
    """The committed expert (and, in antsoccer, the committed dribbler) under every ant recipe: the same seed gives
    byte-identical arrays whatever the chunking, another seed other data."""
    kw = dict(episodes=4, steps=30, val_episodes=0, progress=False)
    a = generate(name, seed=0, out=tmp_path / "a.hdf5", **kw)
    b = generate(name, seed=0, out=tmp_path / "b.hdf5", chunk_episodes=1, **kw)
    c = generate(name, seed=1, out=tmp_path / "c.hdf5", **kw)
    (ra, attrs), (rb, _), (rc, _) = (read(r["paths"][0]) for r in (a, b, c))
    assert_same(ra, rb)
    assert not np.array_equal(ra["qpos"], rc["qpos"]) and not np.array_equal(ra["actions"], rc["actions"])
    assert attrs["recipe"] == datagen.recipe(name)["recipe"] and attrs["expert_sha256"]
    if name.startswith("antsoccer"):
        assert attrs["dribbler_sha256"] == datagen.sha256_of(oracle.dribbler_checkpoint())
    if name == "antsoccer-arena-stitch-v0":  # its dribble episodes start at the ball (navigate walks there first)
        env, _, _ = datagen._worker_env(name, None)
        ball = env.model.joint("ball_root").qposadr[0]
        moved = [np.linalg.norm(ep[-1, ball:ball + 2] - ep[0, ball:ball + 2]) for ep in np.split(ra["qpos"], 4)]
        assert max(moved) > 0.1, moved  # the dribbled ball is part of what came out the same


def test_ant_workers_do_not_change_the_data(tmp_path, expert_ckpt):
    kw = dict(episodes=2, steps=40, val_episodes=0, chunk_episodes=1, expert=expert_ckpt, progress=False)
    one = generate("antmaze-medium-navigate-v0", workers=1, out=tmp_path / "w1.hdf5", **kw)
    two = generate("antmaze-medium-navigate-v0", workers=2, out=tmp_path / "w2.hdf5", **kw)
    a, b = read(one["paths"][0])[0], read(two["paths"][0])[0]
    assert_same(a, b)
    assert not np.array_equal(a["observations"][:40], a["observations"][40:])  # two different episodes


def test_soccer_stitch_episodes_either_walk_or_dribble(expert_ckpt):
    env, guide, controllers = datagen._worker_env("antsoccer-medium-stitch-v0", str(expert_ckpt))
    ball = env.model.joint("ball_root").qposadr[0]
    modes = []
    for k in range(16):
        draws = datagen.episode_randomness(0, "train", k)
        ep = datagen.soccer_episode(env, guide, controllers, "stitch", 3, 0.2, draws)
        ant_ij = env.xy_to_ij(ep["qpos"][0, :2])
        ball_ij = env.xy_to_ij(ep["qpos"][0, ball:ball + 2])
        goal_ij = env.xy_to_ij(ep["infos/goal_xy"][0])
        modes.append(ant_ij == ball_ij)  # dribble episodes start with the ball in the ant's cell
        assert goal_ij != ant_ij
    assert 0 < sum(modes) < len(modes), "both kinds of stitch episode should occur"
