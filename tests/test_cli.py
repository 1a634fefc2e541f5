"""The `mango` console script as a user runs it: real subprocesses, real video files."""

import subprocess
import sys

import imageio.v3 as iio
import numpy as np
import pytest


def mango(*args, timeout=300):
    return subprocess.run([sys.executable, "-m", "mangobench.cli", *args], capture_output=True, text=True,
                          timeout=timeout)


def test_envs_lists_every_task_with_table1_dims():
    out = mango("envs").stdout.splitlines()
    rows = {(r.split()[0], r.split()[1]): r.split() for r in out[1:]}
    assert len([k for k in rows if k[0].startswith(("antmaze", "antsoccer"))]) == 15 * 3
    assert rows[("antmaze-giant-stitch-v0", "4x2")][3:5] == ["17", "2"]
    assert rows[("antsoccer-medium-navigate-v0", "2x4d")][3:5] == ["34", "4"]
    assert rows[("pointmaze-teleport-navigate-v0", "2x1")][3:5] == ["2", "1"]
    assert any(k[0] == "lift-barrier" for k in rows) and any(k[0] == "place-food" for k in rows)


@pytest.mark.parametrize("args,needle", [
    (["bogus"], "invalid choice: 'bogus'"),
    (["rollout", "antmaze-huge-navigate-v0", "--agent-conf", "2x4"], "unknown locomotion task"),
    (["rollout", "antmaze-medium-navigate-v0", "--agent-conf", "8x1"], "agent_conf '8x1' is not valid"),
    (["rollout", "pointmaze-medium-navigate-v0", "--agent-conf", "2x1", "--policy", "magic"], "invalid choice"),
    (["rollout", "pointmaze-medium-navigate-v0", "--agent-conf", "2x1", "--goals", "9"], "goal ids must be among"),
])
def test_bad_input_is_one_line_and_exit_2(args, needle):
    res = mango(*args)
    assert res.returncode == 2
    assert needle in res.stderr and len(res.stderr.strip().splitlines()) == 1 and "Traceback" not in res.stderr


def test_oracle_rollout_succeeds_and_writes_mp4(tmp_path):
    video = tmp_path / "rollout.mp4"
    res = mango("rollout", "pointmaze-medium-navigate-v0", "--agent-conf", "2x1", "--goals", "3", "4",
                "--video", str(video))
    assert res.returncode == 0, res.stderr
    assert "goal 3: success 100.0%" in res.stdout and "goal 4: success 100.0%" in res.stdout
    frames = iio.imread(video)
    assert frames.ndim == 4 and frames.shape[0] > 10 and frames.shape[-1] == 3
    assert not list(tmp_path.glob("*.tmp-*")), "temporary video file left behind"
    assert "Exception ignored" not in res.stderr and "Traceback" not in res.stderr  # renderers freed before exit


def test_random_policy_moves_but_does_not_reach_a_far_goal():
    """A random walk of the point for the whole episode does not get to goal 1 (the command); the same episode,
    run again through the evaluator's loop with the point's position recorded, shows that it did walk (a policy
    or env that never moved would fail the goal just the same) and never came near the goal."""
    from eval.env_pool import LocalEnvs
    from eval.policies import scripted_policy
    from eval.evaluator import run_episodes
    from mango_core.seeds import loco_eval_seed

    res = mango("rollout", "pointmaze-medium-navigate-v0", "--agent-conf", "2x1", "--policy", "random", "--goals", "1")
    assert res.returncode == 0 and "goal 1: success   0.0%" in res.stdout
    pool = LocalEnvs("pointmaze-medium-navigate-v0", "2x1", 1)
    episode = (loco_eval_seed(0, 1, 0), {"task_id": 1})  # the command's: episode 0 of goal 1 under seed 0
    try:
        (outcome,), (xy,) = run_episodes(pool, scripted_policy("random", "loco"), [episode], record=[0],
                                         frame=lambda env, obs, infos: (env.state(), np.array(env.maze.cur_goal_xy)))
    finally:
        pool.close()
    assert outcome[0] == 0.0 and len(xy) == 1001  # the reset and all 1000 steps: it ran to the limit
    path = np.array([p for p, _ in xy])
    goal = xy[0][1]
    assert np.ptp(path[:, 0]) > 1.0 and np.ptp(path[:, 1]) > 1.0  # each agent moved the point along its axis
    assert np.linalg.norm(path - goal, axis=1).min() > 1.0  # never within ogbench's goal tolerance (1 m)


def test_devdata_and_expert_success_commands(tmp_path, capsys):
    import json

    from mangobench.loading import load_dataset
    from mangobench.cli import main as mango

    out = tmp_path / "dev.npz"
    assert mango(["devdata", "--episodes", "2", "--out", str(out)]) == 0
    assert len(load_dataset(str(out), "2x1")) == 2 * 1001
    assert mango(["devdata", "--episodes", "2", "--out", str(tmp_path / "dev.hdf5")]) == 2
    assert "must end in .npz" in capsys.readouterr().err
    assert mango(["expert-success", "lift-barrier", "--seeds", "1", "--workers", "1", "--out", str(tmp_path / "e.json")]) == 0
    result = json.loads((tmp_path / "e.json").read_text())
    assert result["task_success"] == 1.0 and result["seeds"] == 1
