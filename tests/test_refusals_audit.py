"""The new-user audit's refusals: bad input is one line naming the thing and the fix, exit code 2, refused
before any work, and nothing is left on disk; flags a task cannot use are refused, not dropped; the env
constructors and resets refuse what they would otherwise take wrongly."""

import json
import warnings

import numpy as np
import pytest
import torch

import eval.evaluator as evaluator_module
from mangobench.commands.evaluate import main as run_goals
from mangobench.cli import main

POINT = "pointmaze-medium-navigate-v0"


def tree(root):
    return sorted(str(p.relative_to(root)) for p in root.rglob("*"))


def refused(argv, capsys, *needles, entry=main):
    """``entry(argv)`` exits 2 with one line holding every needle, no traceback; returns the line."""
    code = entry([str(a) for a in argv])
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1 and "Traceback" not in err, err
    for needle in needles:
        assert str(needle) in err, err
    return err


@pytest.fixture
def no_evaluation(monkeypatch):
    """An evaluation that starts fails the test: what is refused must be refused before it."""
    def evaluate(*args, **kwargs):
        raise AssertionError("the evaluation ran; the input should have been refused before it")

    monkeypatch.setattr(evaluator_module, "evaluate", evaluate)


@pytest.fixture
def bad_checkpoint(tmp_path):
    path = tmp_path / "bad.pt"
    path.write_bytes(np.random.default_rng(0).bytes(4096))
    return path


# ------------------------------------------------------------------------------------------ mango export


def test_export_refuses_an_unwritable_output_before_loading_the_run(tmp_path, capsys):
    (tmp_path / "folder.pt").mkdir()
    (tmp_path / "a_file").write_text("")
    missing_run = tmp_path / "no-run"  # refused before it is read: the error is about the output, not the run
    before = tree(tmp_path)
    for out, needle in [("/proc/mango-audit.pt", "cannot write in /proc"),
                        (tmp_path / "folder.pt", "is a folder; give a file name"),
                        (tmp_path / "a_file" / "x.pt", "a_file is a file, not a folder")]:
        refused(["export", missing_run, out], capsys, needle, out)
    refused(["export", missing_run, tmp_path / "new" / "sub" / "x.pt"], capsys, missing_run)
    assert tree(tmp_path) == before  # the output's missing folders are not made for a refused export


# ------------------------------------------------------------------------------------------- mango train


def test_train_refuses_an_eval_length_above_the_manipulation_horizon_up_front(small_lift_barrier, tmp_path, capsys):
    for dataset in ("lift-barrier", small_lift_barrier):  # the task's horizon, by name or from the file's task
        refused(["train", "--dataset", dataset, "--algo", "gcmbc", "--eval-max-steps", 600, "--out", tmp_path / "run"],
                capsys, "--eval-max-steps 600", "a lift-barrier episode lasts at most 500")
    assert tree(tmp_path) == []


def test_train_refuses_random_crops_of_state_data_and_leaves_no_run_folder(pm_file, tmp_path, capsys):
    refused(["train", "--dataset", pm_file, "--algo", "gcmbc", "--set", "p_aug=0.5", "--steps", 2, "--out", tmp_path / "run"],
            capsys, "p_aug=0.5", "image observations", "leave p_aug out")
    assert tree(tmp_path) == []


def test_a_checkpoint_given_as_dataset_is_named_a_checkpoint(tmp_path, capsys):
    ckpt = tmp_path / "checkpoint.pt"
    torch.save({"agent": {}, "config": {}, "step": 1}, ckpt)
    err = refused(["train", "--dataset", ckpt, "--algo", "gcmbc", "--out", tmp_path / "run"], capsys,
                  ckpt, "is a checkpoint", "--dataset wants a task name or a dataset file")
    assert "corrupt" not in err
    assert tree(tmp_path) == ["checkpoint.pt"]


def test_dataset_info_says_a_folder_is_a_folder(tmp_path, capsys):
    err = refused(["dataset", "info", tmp_path], capsys, tmp_path, "is a folder, not a dataset file")
    assert "no such" not in err


# ------------------------------------------------------------------------------------- run_goals / eval


def test_run_goals_makes_no_video_folder_for_a_refused_checkpoint(bad_checkpoint, tmp_path, capsys):
    videos = tmp_path / "videos"
    refused(["--checkpoint", bad_checkpoint, "--episodes", 1, "--video-dir", videos], capsys, bad_checkpoint, entry=run_goals)
    assert not videos.exists()


@pytest.mark.parametrize("out,needle", [("/proc/mango-audit.json", "cannot write in /proc"),
                                        ("g.txt", "must end in .json"), ("g", "must end in .json")])
def test_run_goals_checks_its_output_before_evaluating(out, needle, no_evaluation, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    refused(["--policy", "random", "--task", POINT, "--episodes", 1, "--out", out], capsys, "--out", needle, entry=run_goals)
    assert tree(tmp_path) == []


def test_run_goals_refuses_the_expert_on_a_maze_naming_the_oracle(no_evaluation, capsys):
    refused(["--policy", "expert", "--task", POINT, "--episodes", 1], capsys, "--policy expert", "--policy oracle",
            entry=run_goals)


def test_random_actions_take_no_noise(no_evaluation, capsys):
    refused(["rollout", POINT, "--policy", "random", "--noise", 0.3], capsys, "--noise 0.3", "--policy random takes none")
    refused(["--policy", "random", "--task", POINT, "--noise", 0.3], capsys, "--policy random takes none", entry=run_goals)


# ---------------------------------------------------------------------------------- other commands


def test_expert_success_takes_only_the_two_arms(capsys):
    refused(["expert-success", "lift-barrier", "--frozen", 2], capsys, "--frozen", "invalid choice: 2", "0, 1")
    from mango_manip.expert_success import expert_success

    with pytest.raises(ValueError, match="frozen must be an arm, 0 or 1"):
        expert_success("lift-barrier", seeds=1, frozen=2)


def test_report_refuses_a_run_given_twice(tmp_path, capsys):
    from test_report import make_run

    run = make_run(tmp_path, "gcmbc0", "lift-barrier", "gcmbc", 0, [0.5] * 5, 60)
    elsewhere = tmp_path / "gcmbc0-goals.json"  # run_goals.py --run RUN --out elsewhere: it names its run
    elsewhere.write_text(json.dumps({**json.loads((run / "goals.json").read_text()), "source": str(run)}))
    out = tmp_path / "report"
    refused(["report", run, run, "--out", out], capsys, run, "is given twice", "pass each run once")
    refused(["report", run, elsewhere, "--out", out], capsys, elsewhere, f"is the same run as {run}")
    assert not out.exists()


def test_expert_train_resume_of_a_missing_run_leaves_no_folder(tmp_path, capsys):
    out = tmp_path / "expert"
    refused(["expert", "train", "--out", out, "--resume", "--steps", 10], capsys, "no training checkpoint", out)
    assert not out.exists()


# ------------------------------------------------------------------------------------------ mango datagen


@pytest.mark.parametrize("argv,needle", [
    (["lift-barrier", "--steps", 10], "--steps is not used by lift-barrier"),
    (["lift-barrier", "--expert", "x.pt"], "--expert is not used by lift-barrier"),
    ([POINT, "--keep-failed"], f"--keep-failed is not used by {POINT}"),
    ([POINT, "--expert", "x.pt"], f"--expert is not used by {POINT}"),
    (["antmaze-medium-navigate-v0", "--dribbler", "x.pt"], "--dribbler is not used by antmaze-medium-navigate-v0"),
])
def test_datagen_refuses_flags_the_task_does_not_use(argv, needle, tmp_path, capsys):
    refused(["datagen", *argv, "--out", tmp_path / "d.hdf5", "--no-progress"], capsys, needle, "leave it out")
    assert tree(tmp_path) == []


def test_datagen_refuses_an_unreadable_expert_before_making_parts(tmp_path, capsys, bad_checkpoint):
    err = refused(["datagen", "antmaze-medium-navigate-v0", "--expert", bad_checkpoint, "--episodes", 1, "--steps", 10,
                   "--out", tmp_path / "ant.hdf5", "--no-progress"], capsys, bad_checkpoint, "unreadable")
    assert "resumes" not in err
    assert tree(tmp_path) == ["bad.pt"]


def test_datagen_names_the_parts_of_a_killed_run_with_other_arguments(tmp_path, capsys):
    out = tmp_path / "pm.hdf5"
    old = tmp_path / "pm.hdf5.parts-0123456789"  # what a killed run with other settings leaves
    old.mkdir()
    (old / "train-000000-000001.hdf5").write_bytes(b"")
    before = tree(tmp_path)
    refused(["datagen", POINT, "--episodes", 1, "--steps", 20, "--val-episodes", 0, "--out", out, "--no-progress"],
            capsys, old, "other arguments", "rerun that command", "delete it")
    assert tree(tmp_path) == before


def test_datagen_replaces_a_dataset_only_with_overwrite(tmp_path, capsys):
    out = tmp_path / "pm.hdf5"
    out.write_bytes(b"a finished dataset")
    argv = ["datagen", POINT, "--episodes", 1, "--steps", 20, "--val-episodes", 0, "--out", out, "--no-progress"]
    refused(argv, capsys, out, "holds a dataset already", "--overwrite")
    assert out.read_bytes() == b"a finished dataset" and tree(tmp_path) == ["pm.hdf5"]
    assert main([str(a) for a in argv] + ["--overwrite"]) == 0
    assert out.read_bytes() != b"a finished dataset" and tree(tmp_path) == ["pm.hdf5"]


# ------------------------------------------------------------------------------------- the Python API


@pytest.fixture(scope="module")
def maze():
    import mango_loco

    env = mango_loco.make_env(POINT, "2x1")
    yield env
    env.close()


@pytest.fixture(scope="module")
def arms():
    import mango_manip

    env = mango_manip.make_env("lift-barrier", goals=False)
    yield env
    env.close()


@pytest.mark.parametrize("kwargs,needle", [
    ({"image_size": 0}, "image_size must be a positive integer"),
    ({"image_size": True}, "image_size must be a positive integer"),
    ({"render_size": (0, 0)}, "render_size must be (width, height)"),
    ({"max_episode_steps": 2.5}, "max_episode_steps must be an integer in 1..500"),
    ({"max_episode_steps": 600}, "max_episode_steps must be an integer in 1..500"),
])
def test_manipulation_env_refuses_bad_sizes(kwargs, needle):
    import mango_manip

    with pytest.raises(ValueError) as e:
        mango_manip.make_env("lift-barrier", **kwargs)
    assert needle in str(e.value)


@pytest.mark.parametrize("kwargs,needle", [
    ({"max_episode_steps": 2.5}, "max_episode_steps must be a positive integer"),
    ({"render_width": 0}, "render_width must be a positive integer"),
])
def test_maze_env_refuses_bad_sizes(kwargs, needle):
    import mango_loco

    with pytest.raises(ValueError, match=needle):
        mango_loco.make_env(POINT, "2x1", **kwargs)


@pytest.mark.parametrize("kwargs,error,needle", [
    ({"seed": True}, ValueError, "seed must be a non-negative integer"),
    ({"options": {"goal": True}}, ValueError, "goal must be an integer"),
    ({"options": {"sequential": "no"}}, ValueError, "options['sequential'] must be True or False"),
    ({"options": {"goals": 1}}, ValueError, "options['goals'] must be True or False"),
    ({"options": "goal=1"}, TypeError, "options must be a dict or None, got str"),
    ({"options": [("goal", 1)]}, TypeError, "options must be a dict or None, got list"),
])
def test_manipulation_reset_refuses_bools_taken_as_ints_and_non_dict_options(arms, kwargs, error, needle):
    with pytest.raises(error) as e:
        arms.reset(**{"seed": 0, **kwargs})
    assert needle in str(e.value)


@pytest.mark.parametrize("kwargs,error,needle", [
    ({"seed": True}, ValueError, "seed must be a non-negative integer"),
    ({"options": {"task_id": True}}, ValueError, "task_id must be an integer in 1..5"),
    ({"options": "task_id=1"}, TypeError, "options must be a dict or None, got str"),
])
def test_maze_reset_refuses_bools_taken_as_ints_and_non_dict_options(maze, kwargs, error, needle):
    with pytest.raises(error) as e:
        maze.reset(**{"seed": 0, **kwargs})
    assert needle in str(e.value)


def _warnings_of(reset):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        reset()
    return [str(w.message) for w in caught if "reset options" in str(w.message)]


def test_unknown_reset_options_are_accepted_with_one_warning_naming_the_known_keys(arms, maze):
    said = _warnings_of(lambda: arms.reset(seed=0, options={"goals": False, "audit_colour": "red"}))
    assert len(said) == 1 and "['audit_colour']" in said[0] and "goal, sequential, goals" in said[0], said
    assert _warnings_of(lambda: arms.reset(seed=0, options={"goals": False, "audit_colour": "red"})) == []
    arms.reset(seed=0, options={"goals": False, "sequential": np.bool_(False)})  # numpy bools are bools
    assert arms.sequential is False

    said = _warnings_of(lambda: maze.reset(seed=0, options={"audit_colour": "red"}))
    assert len(said) == 1 and "['audit_colour']" in said[0] and "task_id, task_info, render_goal" in said[0], said
    assert _warnings_of(lambda: maze.reset(seed=0, options={"audit_colour": "red", "task_id": np.int64(2)})) == []


def test_load_dataset_refuses_a_split_it_would_ignore(pm_file):
    import mango_loco

    with pytest.raises(ValueError, match="split must be 'train' or 'val', got 'test'"):
        mango_loco.load_dataset(pm_file, split="test")
