"""Settings and devices refused before any work: `--device` names the devices torch can use, in `mango train`,
`eval/run_goals.py` and `benchmarks/train_step.py` (one validator); DP's list settings are type-checked; the
image encoder's settings are refused with the mlp encoder, naming the encoder that reads them; `--resume --set`
of a key no run has is an unknown setting. Each refusal comes before the data loads and leaves nothing on disk."""

import sys
from pathlib import Path

import pytest
import torch

import mangobench.loading as loading
from mangobench.commands.evaluate import main as run_goals
from test_refusals_audit import refused, tree

ROOT = Path(__file__).resolve().parents[1]
POINT = "pointmaze-medium-navigate-v0"
BAD_DEVICES = [("nonsense", "'nonsense' is not a device torch can use here; use cpu"),
               ("", "'' is not a device torch can use here; use cpu"),
               ("mps", "'mps' is not a device torch can use here; use cpu"),
               ("meta", "'meta' is not a device torch can use here; use cpu"),
               ("cuda", "'cuda' requested but torch sees no CUDA device; use --device cpu"),
               ("cuda:1", "'cuda:1' requested but torch sees no CUDA device; use --device cpu")]


@pytest.fixture
def no_data(monkeypatch):
    """Loading a dataset fails the test: what is refused must be refused before the data loads."""
    def load(*args, **kwargs):
        raise AssertionError("the dataset loaded; the settings should have been refused before it")

    monkeypatch.setattr(loading, "load_dataset", load)


@pytest.fixture
def no_cuda(monkeypatch):
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)  # as here, even on a machine with a GPU


@pytest.mark.parametrize("device,needle", BAD_DEVICES)
def test_train_refuses_a_device_torch_cannot_use(device, needle, no_cuda, no_data, tmp_path, capsys):
    for flags in (["--device", device], ["--set", f"device={device}"]):
        refused(["train", "--dataset", POINT, "--algo", "gcmbc", *flags, "--out", tmp_path / "run"], capsys, needle)
    assert tree(tmp_path) == []


@pytest.mark.parametrize("device,needle", BAD_DEVICES)
def test_run_goals_refuses_a_device_torch_cannot_use(device, needle, no_cuda, tmp_path, capsys):
    with pytest.raises(SystemExit) as done:  # the parser's refusal, before the checkpoint is looked at
        run_goals(["--checkpoint", str(tmp_path / "none.pt"), "--device", device, "--out", str(tmp_path / "g.json")])
    err = capsys.readouterr().err.strip()
    assert done.value.code == 2 and len(err.splitlines()) == 1 and "argument --device" in err and needle in err, err
    assert tree(tmp_path) == []


@pytest.mark.parametrize("device,needle", BAD_DEVICES[:3] + BAD_DEVICES[4:5])
def test_train_step_benchmark_refuses_a_device_torch_cannot_use(device, needle, no_cuda, capsys, monkeypatch):
    monkeypatch.syspath_prepend(str(ROOT / "benchmarks"))
    import train_step

    monkeypatch.setattr(sys, "argv", ["train_step.py", "--device", device, "--steps", "1"])
    with pytest.raises(SystemExit) as done:
        train_step.main()
    err = capsys.readouterr().err.strip()
    assert done.value.code == 2 and len(err.splitlines()) == 1 and needle in err, err


@pytest.mark.parametrize("sets,needle", [
    (["down_dims=[16,\"a\"]"], "setting down_dims must be a list of integers, got [16, 'a']"),
    (["down_dims=[16,32]", "betas=[0.9]"], "setting betas must be a list of 2 numbers, got [0.9]"),
    (["betas=[0.9,\"x\"]"], "setting betas must be a list of 2 numbers"),
    (["down_dims=[16,30]"], "dp down_dims must be positive multiples of n_groups=8"),
])
def test_dp_list_settings_are_type_checked(sets, needle, no_data, tmp_path, capsys):
    argv = ["train", "--dataset", "lift-barrier", "--algo", "dp", "--out", tmp_path / "run"]
    for s in sets:
        argv += ["--set", s]
    refused(argv, capsys, needle)
    assert tree(tmp_path) == []


@pytest.mark.parametrize("setting", ["encoder_layer_norm=true", "encoder_dim=64"])
def test_image_encoder_settings_are_refused_with_the_mlp_encoder(setting, no_data, tmp_path, capsys):
    key = setting.split("=")[0]
    refused(["train", "--dataset", POINT, "--algo", "ihiql", "--set", setting, "--out", tmp_path / "run"], capsys,
            f"setting {setting} is read only by the impala_small image encoder", "encoder is mlp", f"leave {key} out")
    assert tree(tmp_path) == []


def test_state_norm_is_refused_with_an_image_encoder(no_data, tmp_path, capsys):
    refused(["train", "--dataset", "lift-barrier", "--algo", "gcmbc", "--set", "state_norm=true", "--out",
             tmp_path / "run"], capsys, "setting state_norm=true z-scores state vectors", "encoder is impala_small",
            "leave state_norm out")
    assert tree(tmp_path) == []


def test_resume_with_an_unknown_setting_says_unknown_setting(tmp_path, capsys):
    run = tmp_path / "run"
    run.mkdir()
    torch.save({"step": 1, "config": {"algo": "gcmbc", "agent": {"lr": 3e-4}, "task": POINT}, "agent": {},
                "optimizer": {}}, run / "checkpoint.pt")
    before = (run / "checkpoint.pt").read_bytes()
    err = refused(["train", "--out", run, "--resume", "--set", "bogus=1"], capsys, "unknown setting 'bogus'",
                  "gcmbc settings")
    assert "disagrees" not in err
    refused(["train", "--out", run, "--resume", "--set", "lr=0.1"], capsys, "--set lr=0.1 disagrees with the run")
    assert tree(tmp_path) == ["run", "run/checkpoint.pt"] and (run / "checkpoint.pt").read_bytes() == before
