"""Training loop: checkpoints, exact resume, CLI errors, and (slow) learning on the real pointmaze task."""

import json
import os

import numpy as np
import pytest
import torch

os.environ.setdefault("MUJOCO_GL", "egl")

from baselines import train as training  # noqa: E402
from baselines.runtime import bf16_is_native  # noqa: E402
from eval.policies import AgentPolicy, scripted_policy  # noqa: E402
from eval.evaluator import evaluate, evaluate_agent  # noqa: E402
from mangobench.cli import main  # noqa: E402
from mangobench.loading import load_dataset  # noqa: E402
from conftest import train_run  # noqa: E402

TASK = "pointmaze-medium-navigate-v0"


def tiny_config(pm_file, algo="ihiql", steps=6, **kw):
    over = {"steps": steps, "batch_size": 32, "hidden": 16, "layers": 1, "log_every": 2, "save_every": 3,
            "final_eval_episodes": 0, "eval_every": 0, **kw}
    return training.resolve_config(str(pm_file), "2x1", algo, TASK, over)


@pytest.mark.parametrize("algo", ["gcmbc", "icrl", "ihiql", "hiql_ctde"])
def test_checkpoint_roundtrip_gives_identical_actions(pm_file, tmp_path, algo):
    cfg = tiny_config(pm_file, algo)
    train_run(cfg, tmp_path / "run", progress=False)
    assert json.loads((tmp_path / "run" / "config.json").read_text())["agent"]["hidden"] == 16
    agent, config, step = training.load_agent(tmp_path / "run")
    assert step == 6
    ref, _ = training.build(cfg, load_dataset(str(pm_file), "2x1"))
    ref.load_state_dict(torch.load(tmp_path / "run" / "checkpoint.pt", weights_only=True)["agent"])
    obs, goals = torch.randn(2, 7, 2), torch.randn(2, 7, 2)
    assert torch.equal(agent.act(obs, goals), ref.act(obs, goals))
    policy = AgentPolicy(agent, config["agents"], config["action_dims"])
    out, = policy.act([0], [{"agent_0": np.zeros(2), "agent_1": np.ones(2)}], [{"agent_0": np.ones(2), "agent_1": np.zeros(2)}])
    assert set(out) == {"agent_0", "agent_1"} and out["agent_0"].shape == (1,)


def test_resume_equals_uninterrupted_run(pm_file, tmp_path):
    full = tiny_config(pm_file, "ihiql", steps=8)
    train_run(full, tmp_path / "full", progress=False)
    train_run({**full, "steps": 5}, tmp_path / "part", progress=False)  # stops at 5 (checkpoint at 3 and 5)
    train_run({"steps": 8}, tmp_path / "part", resume=True, progress=False)
    a = torch.load(tmp_path / "full" / "checkpoint.pt", weights_only=True)
    b = torch.load(tmp_path / "part" / "checkpoint.pt", weights_only=True)
    assert a["step"] == b["step"] == 8
    for k in a["agent"]:
        assert torch.equal(a["agent"][k], b["agent"][k]), k
    assert torch.equal(a["sampler"]["generator"], b["sampler"]["generator"])
    rows = (tmp_path / "part" / "metrics.csv").read_text().splitlines()
    assert [r.split(",")[0] for r in rows[1:]] == ["2", "4", "5", "6", "8"]


def test_a_run_records_the_code_of_each_leg(pm_file, tmp_path, monkeypatch):
    """The report keeps runs of different code apart, so a run names the code version of its start and of each
    resume; a resume of the same code adds none, one from a checkpoint older than the record starts with '?'."""
    here = training.code_version()
    cfg = tiny_config(pm_file, "gcmbc", steps=4)
    train_run(cfg, tmp_path / "run", progress=False)
    assert json.loads((tmp_path / "run" / "results.json").read_text())["code"] == [here]
    train_run({"steps": 5}, tmp_path / "run", resume=True, progress=False)
    assert json.loads((tmp_path / "run" / "results.json").read_text())["code"] == [here]
    monkeypatch.setattr(training, "code_version", lambda: "bbbbbbbbbbbb (git 1234567)")
    train_run({"steps": 6}, tmp_path / "run", resume=True, progress=False)
    assert json.loads((tmp_path / "run" / "results.json").read_text())["code"] == [here, "bbbbbbbbbbbb (git 1234567)"]
    assert training.read_checkpoint(tmp_path / "run")["code"] == [here, "bbbbbbbbbbbb (git 1234567)"]

    train_run({**cfg, "steps": 3}, tmp_path / "old", progress=False)
    ckpt = torch.load(tmp_path / "old" / "checkpoint.pt", weights_only=False)
    del ckpt["code"]  # as written before checkpoints recorded it
    torch.save(ckpt, tmp_path / "old" / "checkpoint.pt")
    train_run({"steps": 4}, tmp_path / "old", resume=True, progress=False)
    assert json.loads((tmp_path / "old" / "results.json").read_text())["code"] == ["?", "bbbbbbbbbbbb (git 1234567)"]


def test_resume_is_exact_with_periodic_evaluation_on(pm_file, resumed_equals_uninterrupted, tmp_path):
    """Evaluations between steps draw from their own seeds, never from the training RNG, and are not redone."""
    cfg = tiny_config(pm_file, "gcmbc", steps=8, eval_every=2, eval_episodes=1, eval_max_steps=30,
                      final_eval_episodes=1)
    resumed_equals_uninterrupted(cfg, stop=5, evaluate=evaluate_agent)
    full = (tmp_path / "full" / "eval.csv").read_text().splitlines()
    part = (tmp_path / "part" / "eval.csv").read_text().splitlines()
    assert [r.split(",")[0] for r in full[1:]] == ["2", "4", "6", "8"]
    # the stopped run's evaluations (2, 4 and its final one at 5) are kept; 6 and the final 8 come once
    assert [r.split(",")[0] for r in part[1:]] == ["2", "4", "5", "6", "8"]
    assert [r for r in part if not r.startswith("5,")] == full
    again = train_run({}, tmp_path / "part", resume=True, progress=False, evaluate=evaluate_agent)
    assert again["already_finished"] and again["step"] == 8  # a finished run is not evaluated again
    assert (tmp_path / "part" / "eval.csv").read_text().splitlines() == part


def test_training_killed_by_sigkill_resumes_to_the_uninterrupted_result(pm_file, tmp_path):
    import signal
    import subprocess
    import sys
    import time

    args = ["train", "--dataset", str(pm_file), "--algo", "gcmbc", "--steps", "3000", "--batch-size", "32",
            "--hidden", "16", "--layers", "1", "--save-every", "10", "--log-every", "10", "--final-eval-episodes", "0",
            "--no-progress"]
    killed = tmp_path / "killed"
    proc = subprocess.Popen([sys.executable, "-m", "mangobench.cli", *args, "--out", str(killed)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    deadline = time.time() + 120
    while time.time() < deadline and not (killed / "checkpoint.pt").exists() and proc.poll() is None:
        time.sleep(0.01)
    os.killpg(proc.pid, signal.SIGKILL)  # no handler runs: whatever is on disk is what a power cut leaves
    proc.wait()
    assert not (killed / "results.json").exists(), "the run finished before it could be killed"
    stopped_at = torch.load(killed / "checkpoint.pt", weights_only=True)["step"]
    assert main(["train", "--out", str(killed), "--resume", "--no-progress"]) == 0
    assert main([*args, "--out", str(tmp_path / "full")]) == 0
    a = torch.load(tmp_path / "full" / "checkpoint.pt", weights_only=True)
    b = torch.load(killed / "checkpoint.pt", weights_only=True)
    assert a["step"] == b["step"] == 3000 and stopped_at < 3000
    assert all(torch.equal(a["agent"][k], b["agent"][k]) for k in a["agent"])
    losses = [[r.split(",")[:2] for r in (run / "metrics.csv").read_text().splitlines()] for run in (tmp_path / "full", killed)]
    assert losses[0] == losses[1]  # every logged step once, with the same loss


def test_bf16_run_records_its_precision_and_resumes_exactly(pm_file, tmp_path):
    full = tiny_config(pm_file, "ihiql", steps=6, precision="bf16")
    train_run(full, tmp_path / "full", progress=False)
    train_run({**full, "steps": 3}, tmp_path / "part", progress=False)
    train_run({"steps": 6}, tmp_path / "part", resume=True, progress=False)
    assert json.loads((tmp_path / "part" / "config.json").read_text())["precision"] == "bf16"
    a = torch.load(tmp_path / "full" / "checkpoint.pt", weights_only=True)["agent"]
    b = torch.load(tmp_path / "part" / "checkpoint.pt", weights_only=True)["agent"]
    fp32 = tiny_config(pm_file, "ihiql", steps=6, precision="fp32")  # not the default: auto is bf16 on a bf16 CPU
    train_run(fp32, tmp_path / "fp32", progress=False)
    c = torch.load(tmp_path / "fp32" / "checkpoint.pt", weights_only=True)["agent"]
    assert all(torch.equal(a[k], b[k]) for k in a)
    assert any(not torch.equal(a[k], c[k]) for k in a)  # bf16 is not silently ignored
    with pytest.raises(ValueError, match="unknown precision 'fp16'"):
        tiny_config(pm_file, "ihiql", precision="fp16")


def test_existing_run_without_resume_is_refused(pm_file, tmp_path):
    cfg = tiny_config(pm_file, "gcmbc", steps=2)
    train_run(cfg, tmp_path / "r", progress=False)
    with pytest.raises(ValueError, match="--resume"):
        train_run(cfg, tmp_path / "r", progress=False)


def test_presets_follow_table6():
    def resolved(task, algo):
        return training.resolve_config("d", "2x4", algo, task)

    p = resolved("antmaze-giant-navigate-v0", "ihiql")
    assert (p["steps"], p["batch_size"]) == (1_000_000, 1024)
    assert p["agent"]["discount"] == 0.995 and p["agent"]["subgoal_steps"] == 25 and p["agent"]["low_alpha"] == 3.0
    assert resolved("antmaze-medium-explore-v0", "hiql_ctde")["agent"]["high_alpha"] == 10.0
    assert resolved("antmaze-medium-explore-v0", "icrl")["agent"]["alpha"] == 0.003
    assert resolved("antmaze-medium-navigate-v0", "icrl")["agent"]["alpha"] == 0.1
    assert resolved("antsoccer-arena-stitch-v0", "icrl")["agent"]["alpha"] == 0.3
    m = resolved("lift-barrier", "icrl")
    assert (m["steps"], m["batch_size"]) == (15000, 256) and m["agent"]["actor_loss"] == "awr"
    assert resolved("place-food", "ihiql")["agent"]["subgoal_steps"] == 10


@pytest.mark.parametrize("argv,needle", [
    (["--algo", "sac"], "unknown algo 'sac'"),
    (["--dataset", "no-such-dataset-v0"], "unknown dataset 'no-such-dataset-v0': not a file, nor a task"),
    (["--agent-conf", "2x4"], "holds agent_conf '2x1', not '2x4'; pass --agent-conf 2x1"),
    (["--set", "bogus=1"], "unknown setting 'bogus'"),
])
def test_cli_bad_input_is_one_clear_line(pm_file, tmp_path, capsys, argv, needle):
    base = {"--dataset": str(pm_file), "--agent-conf": "2x1", "--algo": "ihiql", "--out": str(tmp_path / "x")}
    extra = []
    for i in range(0, len(argv), 2):
        if argv[i] in base:
            base[argv[i]] = argv[i + 1]
        else:
            extra += argv[i:i + 2]
    args = ["train", *sum(([k, v] for k, v in base.items()), []), "--steps", "1", *extra]
    assert main(args) == 2
    err = capsys.readouterr().err.strip()
    assert needle in err and len(err.splitlines()) == 1


@pytest.mark.parametrize("argv,needle", [
    (["train", "--steps", "-5"], "argument --steps: must be >= 1, got -5"),
    (["train", "--batch-size", "0"], "argument --batch-size: must be >= 1, got 0"),
    (["train", "--save-every", "0"], "argument --save-every: must be >= 1"),
    (["train", "--eval-every", "-1"], "argument --eval-every: must be >= 0"),
    (["train", "--layers", "x"], "argument --layers: expected an integer, got 'x'"),
    (["datagen", "pointmaze-medium-navigate-v0", "--chunk-episodes", "0"], "argument --chunk-episodes: must be >= 1"),
    (["rollout", "pointmaze-medium-navigate-v0", "--noise", "-1"], "argument --noise: must be >= 0.0"),
    (["eval", "--policy", "random", "--task", "lift-barrier", "--envs", "0"], "argument --envs: must be >= 1"),
])
def test_numbers_are_range_checked_when_parsed(tmp_path, capsys, argv, needle):
    assert main(argv + ["--out" if argv[0] != "rollout" else "--video", str(tmp_path / "out.mp4")]) == 2
    err = capsys.readouterr().err.strip()
    assert needle in err and len(err.splitlines()) == 1
    assert not any(tmp_path.iterdir())  # nothing written


@pytest.mark.parametrize("algo,setting,needle", [
    ("gcmbc", "lr=abc", "setting lr must be a number, got 'abc'"),
    ("gcmbc", "layers=2.5", "setting layers must be an integer"),
    ("gcmbc", "const_std=1", "setting const_std must be true or false"),
    ("gcmbc", "hidden=0", "setting hidden must be >= 1, got 0"),  # was a ZeroDivisionError in the init
    ("ihiql", "subgoal_steps=0", "setting subgoal_steps must be >= 1, got 0"),  # was accepted
    ("gcmbc", "lr=-1", "setting lr must be a finite number > 0, got -1.0"),
    ("gcmbc", "p_aug=1.5", "setting p_aug must be in [0, 1], got 1.5"),
    ("gcmbc", "batch_size=0", "setting batch_size must be >= 1, got 0"),  # --set reaches the train settings too
    ("ihiql", "value_p_curgoal=0.5", "must sum to 1, got 0.5 + 0.5 + 0.3"),
    ("dp", "down_dims=[64,0]", "setting down_dims must be >= 1, got 0"),
])
def test_set_values_of_the_wrong_type_or_range_are_refused(pm_file, tmp_path, capsys, algo, setting, needle):
    assert main(["train", "--dataset", str(pm_file), "--agent-conf", "2x1", "--algo", algo, "--set", setting,
                 "--out", str(tmp_path / "run")]) == 2
    err = capsys.readouterr().err.strip()
    assert needle in err and len(err.splitlines()) == 1, err
    assert not (tmp_path / "run").exists()


def test_resume_refuses_flags_that_disagree_with_the_saved_run(pm_file, tmp_path, capsys):
    train_run(tiny_config(pm_file, "gcmbc", steps=4), tmp_path / "run", progress=False)
    before = (tmp_path / "run" / "checkpoint.pt").read_bytes()
    for argv, needle in [(["--algo", "icrl"], "--algo icrl disagrees with the run"),
                         (["--batch-size", "8"], "--batch-size 8 disagrees"),
                         (["--set", "lr=0.1"], "--set lr=0.1 disagrees"),
                         (["--steps", "2"], "already at step 4")]:
        assert main(["train", "--out", str(tmp_path / "run"), "--resume", *argv]) == 2
        assert needle in capsys.readouterr().err, argv
    assert (tmp_path / "run" / "checkpoint.pt").read_bytes() == before
    # flags equal to the saved run's are fine, --steps extends it, and --threads (how, not what) may change
    assert json.loads((tmp_path / "run" / "config.json").read_text())["threads"] == 0
    assert main(["train", "--out", str(tmp_path / "run"), "--resume", "--algo", "gcmbc", "--batch-size", "32",
                 "--steps", "6", "--threads", "1", "--no-progress"]) == 0
    ckpt = torch.load(tmp_path / "run" / "checkpoint.pt", weights_only=True)
    assert ckpt["step"] == 6 and ckpt["config"]["threads"] == 1
    assert json.loads((tmp_path / "run" / "config.json").read_text())["threads"] == 1


def test_cli_missing_checkpoint(tmp_path, capsys):
    assert main(["eval", "--run", str(tmp_path / "nothing")]) == 2
    err = capsys.readouterr().err
    assert "no checkpoint" in err and "nothing" in err
    assert main(["train", "--dataset", "x", "--agent-conf", "2x1", "--algo", "ihiql", "--resume",
                 "--out", str(tmp_path / "nothing")]) == 2
    assert "no checkpoint" in capsys.readouterr().err


@pytest.mark.slow
# bfloat16 autocast only where it is native: on an AVX2-only CPU it is emulated, ~10x slower than float32 (the
# bf16 case took 167 s on the AMD EPYC against ~14 s here), and there bf16 is covered by the cheap tests of its
# losses (test_baselines) and of its runs' records and resume (above)
@pytest.mark.parametrize("precision", ["fp32", "bf16"] if bf16_is_native() else ["fp32"])
def test_tiny_training_on_pointmaze_beats_random(pm_oracle_40, tmp_path, precision):
    """A tiny GCMBC (2x128 MLP, batch 256, 4000 steps; ~13 s in fp32 on the Intel Xeon) trained on real oracle
    data reaches goals a random policy does not, in float32 and, where the CPU has it natively, under bfloat16
    autocast. (GCMBC, not IHIQL: on this shared CPU IHIQL needs far more than 3 minutes to propagate values
    across the maze; IHIQL's learning is shown by the background run in docs/results.md.)"""
    cfg = training.resolve_config(str(pm_oracle_40), "2x1", "gcmbc", TASK, {
        "steps": 4000, "batch_size": 256, "hidden": 128, "layers": 2, "log_every": 500, "save_every": 4000,
        "final_eval_episodes": 0, "threads": 1, "precision": precision})
    train_run(cfg, tmp_path / "run", progress=False)
    agent, config, _ = training.load_agent(tmp_path / "run")
    learned = evaluate_agent(agent, config, episodes=2, seed=7)
    random_report = evaluate(scripted_policy("random", "loco"), TASK, "2x1", 2, seed=7, progress=False)
    print("\n".join(learned.lines() + random_report.lines()))
    assert learned.mean >= random_report.mean + 0.3, (learned.lines(), random_report.lines())


def test_lockstep_evaluation_matches_one_env_at_a_time():
    """K envs in lockstep give each episode exactly what it gets alone (same seeds, same outcomes), with a
    policy that reaches some goals and misses others (the oracle, 150-step episodes)."""
    oracle = scripted_policy("oracle", "loco")
    batched = evaluate(oracle, TASK, "2x1", 3, seed=3, envs=3, max_steps=150, progress=False)
    single = evaluate(oracle, TASK, "2x1", 3, seed=3, envs=1, max_steps=150, progress=False)
    assert batched.per_goal == single.per_goal
    outcomes = [x for v in batched.per_goal.values() for x in v]
    assert 0 < sum(outcomes) < len(outcomes), batched.per_goal


def test_a_checkpoint_copied_into_another_run_folder_is_refused(pm_file, tmp_path, capsys):
    import shutil

    train_run(tiny_config(pm_file, "gcmbc", steps=3), tmp_path / "a", progress=False)
    train_run(tiny_config(pm_file, "ihiql", steps=3), tmp_path / "b", progress=False)
    shutil.copy(tmp_path / "b" / "checkpoint.pt", tmp_path / "a" / "checkpoint.pt")
    for argv in (["eval", "--run", str(tmp_path / "a"), "--episodes", "1"],
                 ["train", "--out", str(tmp_path / "a"), "--resume", "--steps", "5"]):
        assert main(argv) == 2
        err = capsys.readouterr().err.strip()
        assert "does not belong to" in err and "its algo is 'ihiql'" in err and len(err.splitlines()) == 1, argv


@pytest.mark.parametrize("argv", [
    ["train", "--dataset", "lift-barrier", "--algo", "gcmbc", "--out", "{file}/run"],
    ["train", "--dataset", "lift-barrier", "--algo", "gcmbc", "--out", "{file}"],
    ["datagen", "pointmaze-medium-navigate-v0", "--episodes", "1", "--out", "{file}/x.hdf5"],
    ["eval", "--policy", "random", "--task", TASK, "--episodes", "1", "--out", "{file}/x.json"],
    ["rollout", TASK, "--episodes", "1", "--video", "{file}/x.mp4"],
])
def test_outputs_that_cannot_be_written_are_refused_before_the_work(tmp_path, capsys, argv):
    blocker = tmp_path / "a-file"
    blocker.write_text("")
    assert main([a.replace("{file}", str(blocker)) for a in argv]) == 2
    err = capsys.readouterr().err.strip()
    assert "is a file, not a folder" in err and len(err.splitlines()) == 1
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a-file"]  # nothing left behind


def test_trainer_evaluations_use_the_configured_episode_length(pm_file, tmp_path):
    calls = []

    def fake_evaluate(agent, config, episodes, seed, **kwargs):
        calls.append((episodes, kwargs))
        return evaluate(scripted_policy("random", "loco"), TASK, "2x1", 1, seed=seed, max_steps=kwargs.get("max_steps"),
                        progress=False)

    cfg = tiny_config(pm_file, "gcmbc", steps=4, eval_every=2, eval_episodes=1, final_eval_episodes=1, eval_max_steps=7)
    train_run(cfg, tmp_path / "run", progress=False, evaluate=fake_evaluate)
    # periodic at step 2, final at 4 (with the run's progress bar: none here)
    assert calls == [(1, {"max_steps": 7}), (1, {"max_steps": 7, "progress": False})]
