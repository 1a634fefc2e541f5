"""`eval/run_goals.py` as a user runs it: scripted and trained policies on the bimanual tasks, JSON/CSV, mp4s,
and bad input (one line, exit 2, no traceback)."""

import json
import subprocess
import sys
from pathlib import Path

import imageio.v3 as iio
import pytest

from baselines import train as training
from conftest import train_run

RUN_GOALS = str(Path(__file__).resolve().parents[1] / "eval" / "run_goals.py")


def run_goals(*args, timeout=600):
    return subprocess.run([sys.executable, RUN_GOALS, *map(str, args)], capture_output=True, text=True, timeout=timeout)


@pytest.fixture(scope="module")
def tiny_run(small_lift_barrier, tmp_path_factory):
    """A 2-step pixel GCMBC run on the small real dataset (what a checkpoint looks like, not a good policy)."""
    out = tmp_path_factory.mktemp("runs") / "lb-gcmbc"
    cfg = training.resolve_config(str(small_lift_barrier), "2x1arm", "gcmbc", "lift-barrier", {
        "steps": 2, "batch_size": 4, "hidden": 16, "layers": 1, "encoder_dim": 16, "final_eval_episodes": 0,
        "log_every": 1, "save_every": 2})
    train_run(cfg, out, progress=False)
    return out


def test_expert_reaches_all_five_goals_in_order(tmp_path):
    res = run_goals("--policy", "expert", "--task", "lift-barrier", "--episodes", 2, "--envs", 2,
                    "--out", tmp_path / "expert.json", "--no-progress")
    assert res.returncode == 0, res.stderr
    report = json.loads((tmp_path / "expert.json").read_text())
    assert report["per_goal"] == {str(k): 1.0 for k in range(1, 6)} and report["task_success"] == 1.0
    assert report["goals_reached"] == 5.0 and len(set(report["seeds"])) == 2
    assert "whole task: success 100.0%" in res.stdout and res.stderr.count("WARNING") == 0


def test_checkpoint_writes_json_csv_and_decodable_mp4(tiny_run, tmp_path):
    res = run_goals("--run", tiny_run, "--episodes", 2, "--max-steps", 12, "--video-dir", tmp_path / "videos",
                    "--out", tmp_path / "report.json", "--no-progress")
    assert res.returncode == 0, res.stderr
    report = json.loads((tmp_path / "report.json").read_text())
    assert report["policy"] == "gcmbc" and report["step"] == 2 and report["episodes"] == 2
    assert set(report["per_goal"]) == {"1", "2", "3", "4", "5"}
    rows = (tmp_path / "report.csv").read_text().splitlines()
    assert rows[0].startswith("task,agent_conf,policy,goal") and len(rows) == 6 and rows[1].split(",")[4] == "descend"
    videos = sorted((tmp_path / "videos").glob("*.mp4"))
    assert [v.name for v in videos] == ["lift-barrier_ep0.mp4"]
    frames = iio.imread(videos[0])
    from eval.video import BAR, LABEL

    # reset + 12 steps; the caption bar over the global view beside the two agents' labelled view and goal tiles
    assert frames.shape == (13, BAR + 2 * (LABEL + 128), 512, 3)


def test_a_dataset_s_episode_seed_is_never_an_evaluation_seed(tiny_run, tmp_path):
    """The datasets' seeds (stream 0) and the evaluation's (stream 2) never meet by chance, so a check that the
    report's seeds avoid the run's dataset seeds passes whatever the evaluator does: plant the first evaluation
    seed among the dataset seeds of a copy of the run's checkpoint and evaluate that checkpoint."""
    import torch

    from eval.evaluator import eval_seeds
    from mangobench.commands.evaluate import main

    first, second, third = eval_seeds(3, 0)
    ckpt = torch.load(tiny_run / "checkpoint.pt", weights_only=True)
    assert len(ckpt["config"]["dataset_seeds"]) == 10  # the small dataset's own episode seeds
    ckpt["config"]["dataset_seeds"] = [*ckpt["config"]["dataset_seeds"], first]
    planted = tmp_path / "planted.pt"
    torch.save(ckpt, planted)
    assert main(["--checkpoint", str(planted), "--episodes", "2", "--envs", "1", "--workers", "0", "--max-steps", "2",
                 "--out", str(tmp_path / "planted.json"), "--no-progress"]) == 0
    assert json.loads((tmp_path / "planted.json").read_text())["seeds"] == [second, third]  # skipped, not reused


def test_bad_input_is_one_line_and_exit_2(tiny_run, tmp_path):
    garbage = tmp_path / "garbage.pt"
    garbage.write_bytes(b"\x00not a checkpoint" * 100)
    truncated = tmp_path / "truncated.pt"
    truncated.write_bytes((tiny_run / "checkpoint.pt").read_bytes()[:5000])
    blocker = tmp_path / "a_file"
    blocker.write_text("")
    cases = [
        (["--run", tiny_run, "--task", "place-food"], "holds a lift-barrier run"),
        (["--checkpoint", garbage], "not a readable checkpoint"),
        (["--checkpoint", truncated], "not a readable checkpoint"),
        (["--run", tmp_path / "nowhere"], "no checkpoint at"),
        (["--policy", "magic", "--task", "lift-barrier"], "invalid choice: 'magic'"),
        (["--policy", "oracle", "--task", "lift-barrier"], "choose expert or random"),
        (["--policy", "expert"], "--policy needs --task"),
        (["--policy", "random", "--task", "lift-barel"], "unknown task"),
        (["--run", tiny_run, "--video-dir", blocker / "videos"], "a_file is a file, not a folder"),
        (["--run", tiny_run, "--video-dir", blocker], "is a file"),
        (["--run", tiny_run, "--episodes", 0], "argument --episodes: must be >= 1, got 0"),
        (["--run", tiny_run, "--video-episodes", 3], "--video-episodes needs --video-dir"),  # not silently dropped
        (["--run", tiny_run, "--noise", 0.1], "--noise is for the scripted --policy"),
    ]
    for args, needle in cases:
        res = run_goals(*args, "--no-progress")
        assert res.returncode == 2, (args, res.stderr)
        err = res.stderr.strip()
        assert needle in err and len(err.splitlines()) == 1 and "Traceback" not in err, (args, err)


def test_export_is_small_and_acts_like_the_run(tiny_run, tmp_path):
    import torch

    from baselines.checkpoints import load_agent
    from mangobench.cli import main

    out = tmp_path / "tiny.pt"
    assert main(["export", str(tiny_run), str(out)]) == 0
    assert out.stat().st_size < (tiny_run / "checkpoint.pt").stat().st_size / 2  # no optimizer, float16
    run_agent, run_config, step = load_agent(tiny_run)
    exp_agent, exp_config, exp_step = load_agent(out)
    assert exp_step == step and exp_config["dataset_seeds"] == run_config["dataset_seeds"]
    obs = torch.randint(0, 256, (2, 5, 64, 64, 3), dtype=torch.uint8)
    goals = torch.randint(0, 256, (2, 5, 64, 64, 3), dtype=torch.uint8)
    assert torch.allclose(exp_agent.act(obs, goals), run_agent.act(obs, goals), atol=1e-2)
    assert main(["export", str(tiny_run), str(tmp_path / "tiny.bin")]) == 2
