"""Checkpoints: bit-exact resume for every algorithm, state and pixels; the generator states a GPU run needs (a
resumed run continues every random draw from a generator its checkpoint holds); exports that act like the run."""

import pytest
import torch

from baselines import checkpoints
from baselines import train as training
from baselines.algos import ALGOS
from tests.test_pixels import coded_images
from conftest import train_run

TASK = "pointmaze-medium-navigate-v0"
TINY = {"batch_size": 8, "hidden": 16, "layers": 1, "log_every": 1, "save_every": 2, "final_eval_episodes": 0,
        "eval_every": 0}
PIXEL_TINY = {**TINY, "encoder_dim": 16, "p_aug": 0.5}  # crops on about half the steps
DP_TINY = {"down_dims": [8, 16], "step_embed_dim": 8, "n_groups": 4, "horizon": 4, "n_action_steps": 2,
           "num_train_timesteps": 10}


def pixel_config(algo, steps=6):
    over = {**PIXEL_TINY, "steps": steps}
    if algo == "dp":  # a U-Net, no MLP widths
        over = {**{k: v for k, v in over.items() if k not in ("hidden", "layers")}, **DP_TINY}
    return training.resolve_config("coded", "2x1arm", algo, "lift-barrier", over)


@pytest.mark.parametrize("algo", ["icrl", "hiql_ctde"])
def test_state_runs_resume_bit_exactly(pm_file, resumed_equals_uninterrupted, algo):
    config = training.resolve_config(str(pm_file), "2x1", algo, TASK, {**TINY, "steps": 6, "batch_size": 32})
    resumed_equals_uninterrupted(config, stop=4)


@pytest.mark.parametrize("algo", sorted(ALGOS))
def test_pixel_runs_resume_bit_exactly(tmp_path, resumed_equals_uninterrupted, algo):
    """Crop draws, image encoders and (DP) the agent's own noise and timesteps all continue where they stopped."""
    ds = coded_images()
    full = resumed_equals_uninterrupted(pixel_config(algo), stop=4, ds=ds)
    part = torch.load(tmp_path / "part" / "checkpoint.pt", weights_only=True)
    assert torch.equal(full["sampler"]["generator"], part["sampler"]["generator"])
    assert torch.equal(full["agent_rng"], part["agent_rng"])


def test_a_training_step_draws_nothing_from_torch_s_global_generator(pm_file):
    """Every draw of a step comes from the sampler's or the agent's generator, both in the checkpoint, so on a
    GPU, where torch_rng says nothing about CUDA's default generator, a resume still continues the same draws."""
    ds = coded_images()
    for algo in sorted(ALGOS):
        config = pixel_config(algo)
        agent, sampler = training.build(config, ds)
        before = torch.get_rng_state()
        agent_before = agent.rng.get_state()
        agent.update(agent.make_batch(sampler, 8))
        assert torch.equal(torch.get_rng_state(), before), f"{algo}'s step drew from torch's global generator"
        if algo in ("dp", "gcomar"):  # the two whose losses draw noise themselves
            assert not torch.equal(agent.rng.get_state(), agent_before), algo


class FakeCuda:
    """Two GPUs' default-generator states, as ``torch.cuda`` would report them on a CUDA machine."""

    def __init__(self):
        self.states = [torch.arange(16, dtype=torch.uint8), torch.arange(16, 32, dtype=torch.uint8)]
        self.restored = None

    def install(self, monkeypatch):
        monkeypatch.setattr(torch.cuda, "is_available", lambda: True)
        monkeypatch.setattr(torch.cuda, "is_initialized", lambda: True)
        monkeypatch.setattr(torch.cuda, "device_count", lambda: 2)
        monkeypatch.setattr(torch.cuda, "get_rng_state_all", lambda: [s.clone() for s in self.states])
        monkeypatch.setattr(torch.cuda, "set_rng_state_all", lambda states: setattr(self, "restored", list(states)))


def test_checkpoints_hold_and_restore_every_gpu_s_generator_state(monkeypatch, tmp_path):
    ds = coded_images()
    config = pixel_config("dp", steps=4)
    fake = FakeCuda()
    fake.install(monkeypatch)  # the run itself stays on the CPU: only torch.cuda's RNG calls are stood in for
    train_run({**config, "steps": 2}, tmp_path / "run", progress=False, ds=ds)
    ckpt = torch.load(tmp_path / "run" / "checkpoint.pt", weights_only=True)
    assert [torch.equal(a, b) for a, b in zip(ckpt["cuda_rng"], fake.states)] == [True, True]
    fake.states = [torch.zeros(16, dtype=torch.uint8)] * 2  # the GPUs' generators moved on since
    train_run({"steps": 4}, tmp_path / "run", resume=True, progress=False, ds=ds)
    assert fake.restored is not None and [int(s[1]) for s in fake.restored] == [1, 17]
    monkeypatch.setattr(torch.cuda, "device_count", lambda: 1)  # resumed on a machine with fewer GPUs
    fake.restored = None
    checkpoints.restore_generators(ckpt, training.build(config, ds)[0])
    assert len(fake.restored) == 1


def test_cpu_checkpoints_record_no_gpu_state(tmp_path):
    train_run(pixel_config("gcmbc", steps=2), tmp_path / "run", progress=False, ds=coded_images())
    ckpt = torch.load(tmp_path / "run" / "checkpoint.pt", weights_only=True)
    assert ckpt["cuda_rng"] is None and ckpt["agent_rng"] is not None


def test_device_cuda_is_refused_in_one_line_where_torch_sees_no_gpu(pm_file, tmp_path, capsys, monkeypatch):
    from mangobench.cli import main

    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    code = main(["train", "--dataset", str(pm_file), "--algo", "gcmbc", "--steps", "2", "--device", "cuda",
                 "--out", str(tmp_path / "run"), "--no-progress"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and "torch sees no CUDA device; use --device cpu" in err[0]
    assert not (tmp_path / "run").exists()


def test_deterministic_is_recorded_and_switches_torch_to_deterministic_algorithms(pm_file, tmp_path, monkeypatch):
    monkeypatch.setattr(torch.backends.cudnn, "benchmark", True)
    monkeypatch.delenv("CUBLAS_WORKSPACE_CONFIG", raising=False)
    was = torch.are_deterministic_algorithms_enabled()
    try:
        config = training.resolve_config(str(pm_file), "2x1", "gcmbc", TASK, {**TINY, "steps": 2, "deterministic": True})
        train_run(config, tmp_path / "run", progress=False)
        assert torch.are_deterministic_algorithms_enabled() and torch.backends.cudnn.deterministic
        assert not torch.backends.cudnn.benchmark
        import os

        assert os.environ["CUBLAS_WORKSPACE_CONFIG"] == ":4096:8"
    finally:
        torch.use_deterministic_algorithms(was)
        torch.backends.cudnn.deterministic = False


def test_autocast_and_fused_adam_follow_the_parameters_device(pm_file):
    agent, _ = training.build(training.resolve_config(str(pm_file), "2x1", "gcmbc", TASK,
                                                       {**TINY, "precision": "bf16"}), _pm_dataset(pm_file))
    assert agent.autocast().device == "cpu" and agent.optimizer.defaults["fused"] is True


def _pm_dataset(pm_file):
    from mangobench.loading import load_dataset

    return load_dataset(str(pm_file), "2x1")


@pytest.mark.parametrize("algo", sorted(ALGOS))
def test_an_export_leaves_out_what_acting_never_reads_and_acts_like_the_run(tmp_path, algo):
    ds = coded_images()
    train_run(pixel_config(algo, steps=2), tmp_path / "run", progress=False, ds=ds)
    checkpoints.export_checkpoint(tmp_path / "run", tmp_path / "agent.pt")
    run_agent, _, _ = checkpoints.load_agent(tmp_path / "run")
    exp_agent, _, _ = checkpoints.load_agent(tmp_path / "agent.pt")
    kept = torch.load(tmp_path / "agent.pt", weights_only=True)["agent"]
    left_out = tuple(m + "." for m in run_agent.training_only)
    assert not [k for k in kept if k.startswith(left_out)]
    assert all(k in kept for k in run_agent.state_dict() if not k.startswith(left_out + tuple(
        d + "." for _, d in run_agent.export_pairs)))
    obs = torch.randint(0, 256, (2, 3, 64, 64, 3), dtype=torch.uint8)
    goals = torch.randint(0, 256, (2, 3, 64, 64, 3), dtype=torch.uint8)
    torch.manual_seed(0)
    a = run_agent.act(obs, goals)
    torch.manual_seed(0)
    b = exp_agent.act(obs, goals)
    assert torch.allclose(a, b, atol=2e-2), (algo, (a - b).abs().max())
