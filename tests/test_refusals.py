"""Bad checkpoints and bad dataset files, given to every entry point that reads them: exit 2, one line naming
the file and the problem, no traceback, nothing on disk changed."""

import shutil

import h5py
import numpy as np
import pytest
import torch

from baselines import train as training
from mangobench.commands.evaluate import main as run_goals
from mangobench.cli import main
from conftest import train_run

TASK = "pointmaze-medium-navigate-v0"


@pytest.fixture(scope="module")
def finished_run(pm_file, tmp_path_factory):
    run = tmp_path_factory.mktemp("run") / "gcmbc"
    cfg = training.resolve_config(str(pm_file), "2x1", "gcmbc", TASK, {
        "steps": 3, "batch_size": 16, "hidden": 16, "layers": 1, "save_every": 3, "final_eval_episodes": 0})
    train_run(cfg, run, progress=False)
    return run


def _truncated(ckpt, path):
    path.write_bytes(ckpt.read_bytes()[: ckpt.stat().st_size // 2])


def _random_bytes(ckpt, path):
    path.write_bytes(np.random.default_rng(0).bytes(4096))


def _not_ours(ckpt, path):
    torch.save({"state_dict": {"w": torch.zeros(2)}}, path)


def _other_dims(ckpt, path):  # the weights of a 2-d pointmaze agent under a config that says 3-d observations
    saved = torch.load(ckpt, weights_only=True)
    saved["config"]["obs_dims"] = [3, 3]
    torch.save(saved, path)


@pytest.mark.parametrize("damage,needle", [
    (_truncated, "not a complete torch archive"),
    (_random_bytes, "not a complete torch archive"),
    (_not_ours, "is not a MangoBench checkpoint"),
    (_other_dims, "its config says 2 agents with obs_dims [3, 3]"),
])
@pytest.mark.parametrize("entry", ["eval --checkpoint", "eval --run", "run_goals --run", "train --resume"])
def test_bad_checkpoints_are_refused_by_every_reader(finished_run, tmp_path, capsys, damage, needle, entry):
    run = tmp_path / "run"
    shutil.copytree(finished_run, run)
    ckpt = run / "checkpoint.pt"
    damage(finished_run / "checkpoint.pt", ckpt)
    before = {p.name: p.read_bytes() for p in run.iterdir() if p.is_file()}
    argv = {"eval --checkpoint": ["eval", "--checkpoint", str(ckpt), "--episodes", "1"],
            "eval --run": ["eval", "--run", str(run), "--episodes", "1"],
            "run_goals --run": ["--run", str(run), "--episodes", "1"],
            "train --resume": ["train", "--out", str(run), "--resume", "--steps", "5"]}[entry]
    code = run_goals(argv) if entry.startswith("run_goals") else main(argv)
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1 and "Traceback" not in err, err
    assert needle in err and str(ckpt) in err, err
    assert {p.name: p.read_bytes() for p in run.iterdir() if p.is_file()} == before


def _npz(pm_file, path, **change):
    arrays = dict(np.load(pm_file))
    for key, fn in change.items():
        arrays[key] = fn(arrays[key])
    np.savez(path, **arrays)


def _set_nan(a):
    a = a.copy()
    a[5, 0] = np.nan
    return a


def _refused_alike(bad, tmp_path, capsys, needle):
    """`mango dataset info` and `mango train` refuse ``bad`` with the same one line (one validator), and
    nothing is left on disk."""
    before = sorted(p.name for p in tmp_path.iterdir())
    said = []
    for argv in (["dataset", "info", str(bad)], ["train", "--dataset", str(bad), "--algo", "gcmbc", "--steps", "1",
                                                 "--out", str(tmp_path / "run")]):
        assert main(argv) == 2, argv
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and needle in err and str(bad) in err, err
        said.append(err.split(": error: ", 1)[1])
    assert said[0] == said[1]
    assert sorted(p.name for p in tmp_path.iterdir()) == before


def _set_actions(path, key, row, col, value):
    with h5py.File(path, "r+") as h5:
        a = h5[key][...]
        a[row, col] = value
        h5[key][...] = a


@pytest.mark.parametrize("make,needle", [
    (lambda pm, p: _npz(pm, p, actions=lambda a: a * 50), "'actions' leave [-1, 1] (min -50, max 50)"),
    (lambda pm, p: _npz(pm, p, observations=_set_nan), "NaN"),
    (lambda pm, p: _npz(pm, p, observations=lambda o: o[:, :1]), "'observations'"),
    (lambda pm, p: p.write_bytes(pm.read_bytes()[:3000]), "not a readable .npz file"),
])
def test_dataset_info_and_train_refuse_the_same_files_alike(pm_file, tmp_path, capsys, make, needle):
    bad = tmp_path / "copy.npz"
    make(pm_file, bad)
    _refused_alike(bad, tmp_path, capsys, needle)


def test_a_locomotion_hdf5_is_refused_alike_by_dataset_info_and_train(tmp_path, capsys):
    from mango_loco.datagen import generate

    bad = tmp_path / "pointmaze-medium-navigate-v0.hdf5"
    generate("pointmaze-medium-navigate-v0", episodes=2, steps=50, val_episodes=0, out=bad, progress=False)
    _set_actions(bad, "actions", 7, 1, 50.0)  # `dataset info` used to skip the actions
    _refused_alike(bad, tmp_path, capsys, "'actions' leave [-1, 1] (min -1, max 50)")


def test_a_manipulation_file_is_refused_alike_by_dataset_info_and_train(small_lift_barrier, tmp_path, capsys):
    bad = tmp_path / "copy.hdf5"
    shutil.copy(small_lift_barrier, bad)
    _set_actions(bad, "actions/agent_1", 0, 0, 50.0)
    _refused_alike(bad, tmp_path, capsys, "'actions/agent_1' has values outside [-1, 1]")
