"""Pixel agents on the bimanual tasks: uint8 image batches, shared random crops, per-agent encoders,
decentralized pixel policies, and a checkpoint through the trainer on a real (small) lift-barrier dataset."""

import math
import os

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np
import pytest
import torch

from baselines import train as training
from baselines.common import Spec, awr_diagnostics
from baselines.encoders import ImpalaEncoder
from baselines.runtime import bf16_is_native
from baselines.gcmbc import GCMBC, GCMBCConfig
from baselines.gcomar import GCOMAR, GCOMARConfig
from baselines.gcomiga import GCOMIGA, GCOMIGAConfig
from baselines.hiql_ctde import HIQLCTDE, HIQLCTDEConfig
from baselines.icrl import ICRL, ICRLConfig
from baselines.ihiql import IHIQL, IHIQLConfig
from baselines.networks import StackedLayerNorm
from baselines.sampler import GoalSampler
from mangobench.loading import load_dataset
from mango_core.multiagent_dataset import MultiAgentDataset
from conftest import train_run

PIXELS = {"encoder": "impala_small", "encoder_dim": 16, "hidden": 16, "layers": 1}


def coded_images(steps=250, episode=50):
    """Two agents' images whose pixels name their row, column, time step and agent, so a gathered or
    cropped batch can be checked against the dataset exactly."""
    t = np.arange(steps)[:, None, None]
    rows = np.broadcast_to(np.arange(64)[None, :, None], (steps, 64, 64))
    cols = np.broadcast_to(np.arange(64)[None, None, :], (steps, 64, 64))
    images = [np.stack([rows * 4, cols * 4, np.broadcast_to(t + i, (steps, 64, 64))], -1).astype(np.uint8)
              for i in range(2)]
    actions = [np.random.default_rng(i).uniform(-1, 1, (steps, 8)).astype(np.float32) for i in range(2)]
    term = np.zeros(steps, np.float32)
    term[episode - 1::episode] = 1
    return MultiAgentDataset("coded", "2x1arm", ["agent_0", "agent_1"], None, images, actions, term)


def test_image_batches_stay_uint8_and_goals_are_the_goal_index_images():
    ds = coded_images()
    s = GoalSampler(ds, seed=0)
    agent = IHIQL(Spec.from_sampler(s), IHIQLConfig(**PIXELS, subgoal_steps=10, p_aug=0.0))
    assert s.local_obs.dtype == torch.uint8 and s.local_obs.shape == (2, 250, 64, 64, 3)
    assert Spec.from_sampler(s).global_obs_shape == (64, 64, 6)
    b = agent.make_batch(s, 32)
    for k in ("obs", "next_obs", "value_goals", "low_goals", "high_goals", "high_targets"):
        assert b[k].dtype == torch.uint8 and b[k].shape == (2, 32, 64, 64, 3), k
    # every goal image is agent i's own camera image at one dataset row, the same row for both agents
    rows = b["value_goals"][:, :, 0, 0, 2].long() - torch.arange(2)[:, None]  # (A, B) encoded row
    assert torch.equal(rows[0], rows[1])
    for i in range(2):
        assert torch.equal(b["value_goals"][i], s.local_obs[i, rows[i]])
        assert torch.equal(b["next_obs"][i], s.local_obs[i, b["obs"][i, :, 0, 0, 2].long() - i + 1])
    ctde = HIQLCTDE(Spec.from_sampler(s), HIQLCTDEConfig(**PIXELS, p_aug=0.0))
    g = ctde.make_batch(s, 16)
    assert g["g_obs"].shape == (1, 16, 64, 64, 6) and g["g_obs"].dtype == torch.uint8
    assert torch.equal(g["g_high_goals"][0], torch.cat([g["high_goals"][0], g["high_goals"][1]], -1))


def test_random_crop_probability_and_one_offset_per_sample():
    s = GoalSampler(coded_images(), seed=1)
    agent = IHIQL(Spec.from_sampler(s), IHIQLConfig(**PIXELS, p_aug=0.5))
    cropped = 0
    trials = 200
    for _ in range(trials):
        b = agent.make_batch(s, 8)
        # uncropped images have pixel (0, 0) = (row 0, col 0); a crop shifts rows/cols by oy-4, ox-4 (clamped)
        dy = b["obs"][..., 4, 4, 0].long() // 4 - 4  # (A, B): row shift seen at pixel (4, 4)
        dx = b["obs"][..., 4, 4, 1].long() // 4 - 4
        moved = bool((dy != 0).any() or (dx != 0).any())
        cropped += moved
        for k in ("next_obs", "value_goals", "low_goals", "high_goals", "high_targets"):
            assert torch.equal(b[k][..., 4, 4, 0].long() // 4 - 4, dy) and torch.equal(b[k][..., 4, 4, 1].long() // 4 - 4, dx)
        assert torch.equal(dy[0], dy[1]) and torch.equal(dx[0], dx[1])  # both agents' images move together
        assert b["obs"].dtype == torch.uint8
        if moved:
            assert dy.abs().max() <= 4 and dx.abs().max() <= 4
    assert 0.4 * trials < cropped < 0.6 * trials, cropped  # p_aug = 0.5 per batch
    with pytest.raises(ValueError, match="needs image observations"):
        s_vec = GoalSampler(MultiAgentDataset("v", "2x1", ["a", "b"], np.zeros((10, 4), np.float32),
                                              [np.zeros((10, 2), np.float32)] * 2, [np.zeros((10, 1), np.float32)] * 2,
                                              np.r_[np.zeros(9), 1].astype(np.float32)))
        s_vec.augment({"actions": torch.zeros(2, 3, 1)}, (), 0.5)


PIXEL_ALGOS = [(GCMBC, GCMBCConfig(**PIXELS)), (ICRL, ICRLConfig(**PIXELS, latent_dim=8, actor_loss="awr")),
               (IHIQL, IHIQLConfig(**PIXELS)), (HIQLCTDE, HIQLCTDEConfig(**PIXELS)),
               (GCOMIGA, GCOMIGAConfig(**PIXELS, mix_hidden=8)), (GCOMAR, GCOMARConfig(**PIXELS, rect_samples=4, rect_elites=2))]


def _dp_pixels():
    from baselines.dp import DP, DPConfig

    return DP, DPConfig(down_dims=(16, 32), step_embed_dim=16, n_groups=4, horizon=8, n_action_steps=4,
                        encoder="impala_small", encoder_dim=8)


@pytest.mark.parametrize("algo", [c.__name__ for c, _ in PIXEL_ALGOS] + ["DP"])
def test_every_image_in_a_batch_is_cropped_at_its_sample_s_one_offset(algo):
    """Every image of a batch (found by its shape and dtype, not by the algorithm's own key list: a key left
    out of that list would stay uncropped) is the coded image moved by one offset per sample, the same for
    every key, agent and history frame; the actions and the time stamps in the pixels are untouched."""
    cls, cfg = _dp_pixels() if algo == "DP" else next((c, f) for c, f in PIXEL_ALGOS if c.__name__ == algo)
    import dataclasses

    s = GoalSampler(coded_images(), seed=3)
    agent = cls(Spec.from_sampler(s), dataclasses.replace(cfg, p_aug=1.0))
    b = agent.make_batch(s, 16)
    images = {k: v for k, v in b.items() if v.dtype == torch.uint8 and tuple(v.shape[-3:-1]) == (64, 64)}
    assert "obs" in images and len(images) == sum(v.ndim >= 5 for v in b.values()), sorted(b)
    ref = b["obs"]
    ref = ref[:, :, 0] if ref.ndim == 6 else ref  # DP: (A, B, history, H, W, C)
    dy = ref[0, :, 4, 4, 0].long() // 4 - 4  # (B,): the row shift seen at pixel (4, 4) of agent 0's observation
    dx = ref[0, :, 4, 4, 1].long() // 4 - 4
    assert bool((dy != 0).any() or (dx != 0).any()) and len(set(zip(dy.tolist(), dx.tolist()))) > 4
    grid = torch.arange(64)
    rows = ((grid[None, :] + dy[:, None]).clamp(0, 63) * 4)[:, :, None].expand(-1, -1, 64).to(torch.uint8)  # (B, H, W)
    cols = ((grid[None, :] + dx[:, None]).clamp(0, 63) * 4)[:, None, :].expand(-1, 64, -1).to(torch.uint8)
    for k, v in images.items():
        v = v if v.ndim == 6 else v[:, :, None]  # (S, B, frames, H, W, C)
        for c in range(0, v.shape[-1], 3):  # a global image stacks the agents' images on the channels
            for f in range(v.shape[2]):
                assert torch.equal(v[:, :, f, :, :, c], rows.expand(v.shape[0], -1, -1, -1)), (k, c, f)
                assert torch.equal(v[:, :, f, :, :, c + 1], cols.expand(v.shape[0], -1, -1, -1)), (k, c, f)
            t = v[:, :, :, :, :, c + 2].long()  # time stamp (+ agent): constant over each image
            assert torch.equal(t, t[..., :1, :1].expand_as(t)), k


@pytest.mark.parametrize("cls,cfg", PIXEL_ALGOS, ids=lambda x: getattr(x, "__name__", ""))
def test_pixel_agent_i_acts_on_its_own_images_only_and_trains(cls, cfg):
    torch.manual_seed(0)
    s = GoalSampler(coded_images(), seed=0)
    agent = cls(Spec.from_sampler(s), cfg)
    obs = torch.randint(0, 256, (2, 3, 64, 64, 3), dtype=torch.uint8)
    goals = torch.randint(0, 256, (2, 3, 64, 64, 3), dtype=torch.uint8)
    base = agent.act(obs, goals)
    obs2, goals2 = obs.clone(), goals.clone()
    obs2[1], goals2[1] = 255 - obs2[1], 255 - goals2[1]
    moved = agent.act(obs2, goals2)
    assert torch.equal(moved[0], base[0]) and not torch.allclose(moved[1], base[1])
    agent.configure_optimizer()
    before = [p.detach().clone() for p in agent.parameters()]
    info = agent.update(agent.make_batch(s, 8))
    assert all(np.isfinite(float(v)) for v in info.values())
    assert sum(not torch.equal(a, b) for a, b in zip(before, agent.parameters())) > len(before) // 2


def test_encoder_mlp_refuses_images_and_impala_refuses_vectors():
    with pytest.raises(ValueError, match="impala_small for images"):
        GCMBC(Spec(2, 64 * 64 * 3, 8, 64 * 64 * 6, (64, 64, 3), (64, 64, 6)), GCMBCConfig())
    with pytest.raises(ValueError, match="encoder=mlp for state vectors"):
        GCMBC(Spec(2, 4, 2, 8), GCMBCConfig(encoder="impala_small"))
    with pytest.raises(ValueError, match="unknown encoder"):
        GCMBC(Spec(2, 4, 2, 8), GCMBCConfig(encoder="resnet"))


def test_manipulation_presets_are_table6():
    for task, steps in (("lift-barrier", 15000), ("place-food", 38800)):
        for algo in ("gcmbc", "icrl", "ihiql", "hiql_ctde"):
            cfg = training.resolve_config(task, "2x1arm", algo, task)
            assert cfg["steps"] == steps and cfg["batch_size"] == 256, (task, algo)
            agent = cfg["agent"]
            assert agent["encoder"] == "impala_small" and agent["p_aug"] == 0.5 and agent["hidden"] == 512
            if algo == "icrl":
                assert agent["actor_loss"] == "awr" and agent["alpha"] == 3.0
            if algo in ("ihiql", "hiql_ctde"):
                assert agent["subgoal_steps"] == 10 and agent["low_alpha"] == agent["high_alpha"] == 3.0


def test_missing_manipulation_dataset_names_the_command(tmp_path, monkeypatch):
    monkeypatch.setenv("MANGOBENCH_DATA", str(tmp_path))
    with pytest.raises(FileNotFoundError, match="mango datagen place-food"):
        load_dataset("place-food", None)
    with pytest.raises(ValueError, match="one factorization"):
        load_dataset("place-food", "2x4")


@pytest.mark.slow
def test_tiny_pixel_gcmbc_learns_to_descend(small_lift_barrier, tmp_path):
    """GCMBC from the agents' own cameras, trained for a minute or two on 10 real expert episodes, brings both
    grippers to the descend pose (goal 1) from evaluation seeds it never saw, where a random policy never
    does. Measured on the test's data and 32 evaluation seeds, training seeds 0 / 1 / 2, random 0 of 32:
    800 steps at learning rate 1e-3 in bf16 (Intel Xeon, copies of this test run with two threads,
    2026-12-18): 6 / 14 / 3 of 32; 600 steps in fp32 (AMD EPYC, no native bf16, one thread, 2026-12-22):
    11 / 3 / 4 (at 800 steps, seed 0: 7). The smallest margin is 3 episodes, and the bar below (at least 1)
    leaves two of slack. The earlier budget, 1500 steps at 3e-4, reached 2 / 6 / 6 of 16 for twice the
    training. (The 150-episode CPU run reaches 92% of 50 episodes, docs/results.md "Learning from
    pixels".)"""
    from eval.policies import scripted_policy
    from eval.evaluator import evaluate, evaluate_agent

    # bf16 where it is native (about 2x faster); on an AVX2-only CPU emulated bf16 runs ~10x slower than fp32,
    # and fp32 there costs 0.15 s a step, so it gets the shorter of the two measured budgets
    precision, steps = ("bf16", 800) if bf16_is_native() else ("fp32", 600)
    cfg = training.resolve_config(str(small_lift_barrier), "2x1arm", "gcmbc", "lift-barrier", {
        "steps": steps, "lr": 1e-3, "batch_size": 32, "hidden": 64, "layers": 2, "encoder_dim": 64, "p_aug": 0.5,
        "final_eval_episodes": 0, "log_every": 100, "save_every": 400, "precision": precision})
    train_run(cfg, tmp_path / "run", progress=False)
    agent, config, _ = training.load_agent(tmp_path / "run")
    # in this process: beside the suite's other worker, evaluation workers cost more CPU than they save
    # (measured alone on the EPYC: 85 CPU-s in-process against 104 with two workers)
    learned = evaluate_agent(agent, config, episodes=32, seed=1, max_steps=50, envs=2, workers=0)
    random = evaluate(scripted_policy("random", "manip"), "lift-barrier", episodes=32, seed=1, max_steps=50, envs=2,
                      progress=False, workers=0)
    print("\n".join(learned.lines() + random.lines()))
    assert random.rate(1) == 0.0
    assert learned.rate(1) > random.rate(1), learned.lines()


def test_low_actor_rep_grad_decides_whether_the_low_actor_trains_phi_and_its_encoder():
    s = GoalSampler(coded_images(), seed=0)
    torch.manual_seed(0)
    on = IHIQL(Spec.from_sampler(s), IHIQLConfig(**PIXELS, subgoal_steps=10, p_aug=0.0, low_actor_rep_grad=True))
    off = IHIQL(Spec.from_sampler(s), IHIQLConfig(**PIXELS, subgoal_steps=10, p_aug=0.0))
    off.load_state_dict(on.state_dict())
    b = on.make_batch(s, 16)

    def phi_grads(agent, loss):
        agent.zero_grad()
        loss(agent).backward()
        return {n: p.grad.clone() if p.grad is not None else torch.zeros_like(p)
                for n, p in agent.value.goal_rep.named_parameters()}

    whole = lambda ag: ag.losses(b)[0]  # noqa: E731
    value_only = lambda ag: ag.value_loss(ag.value, ag.target_value, b["obs"], b["next_obs"],  # noqa: E731
                                          b["value_goals"], b["rewards"], b["masks"])[0]
    # off: phi learns from the value loss alone, whatever the actors do
    for name, g in phi_grads(off, whole).items():
        torch.testing.assert_close(g, phi_grads(off, value_only)[name], msg=name)
    # on: the low actor's loss adds its own gradient, down into phi's image encoder
    added = {n: g - phi_grads(on, value_only)[n] for n, g in phi_grads(on, whole).items()}
    encoder = [n for n in added if n.startswith("encoder.")]
    assert encoder and all(float(added[n].abs().max()) > 1e-8 for n in encoder if n.endswith("weight")), encoder


def test_the_pixel_ihiql_preset_turns_low_actor_rep_grad_on_and_state_presets_leave_it_off():
    assert training.resolve_config("lift-barrier", "2x1arm", "ihiql", "lift-barrier")["agent"]["low_actor_rep_grad"]
    state = training.resolve_config("pointmaze-medium-navigate-v0", "2x1", "ihiql", "pointmaze-medium-navigate-v0")
    assert not state["agent"].get("low_actor_rep_grad", False)


def test_impala_small_is_ogbench_s_xavier_convs_zero_biases_and_no_feature_layer_norm():
    torch.manual_seed(0)
    enc = ImpalaEncoder(3, (64, 64, 6), out_dim=64)
    assert not any(isinstance(m, StackedLayerNorm) for m in enc.modules())
    convs = [m for m in enc.modules() if isinstance(m, torch.nn.Conv2d)]
    assert len(convs) == 9  # 3 stages x (stem + 2 in the residual block)
    for conv in convs:
        assert torch.count_nonzero(conv.bias) == 0
        out_per_agent, in_per_agent = conv.out_channels // 3, conv.in_channels // 3
        limit = math.sqrt(6.0 / (9 * (in_per_agent + out_per_agent)))  # one agent's fans
        w = conv.weight.detach()
        # uniform on [-limit, limit]: its bound and its standard deviation limit / sqrt(3)
        assert float(w.abs().max()) <= limit and float(w.abs().max()) > 0.95 * limit
        assert abs(float(w.std()) / (limit / math.sqrt(3)) - 1) < 0.1, (conv, float(w.std()), limit)
    with_norm = ImpalaEncoder(3, (64, 64, 6), out_dim=64, layer_norm=True)
    assert sum(isinstance(m, StackedLayerNorm) for m in with_norm.modules()) == 1


def test_runs_saved_before_encoder_layer_norm_rebuild_with_it_and_new_runs_record_it(tmp_path):
    from baselines.checkpoints import agent_config

    new = training.resolve_config("lift-barrier", "2x1arm", "gcmbc", "lift-barrier")["agent"]
    assert new["encoder_layer_norm"] is False and new["encoder"] == "impala_small"
    legacy = {k: v for k, v in new.items() if k != "encoder_layer_norm"}  # a config.json from 2026-12-17
    assert agent_config(GCMBC, legacy).encoder_layer_norm is True
    assert agent_config(GCMBC, new).encoder_layer_norm is False
    s = GoalSampler(coded_images(), seed=0)
    agent = GCMBC(Spec.from_sampler(s), agent_config(GCMBC, {**PIXELS, "hidden": 8, "layers": 1}))
    assert any(isinstance(m, StackedLayerNorm) for m in agent.modules())  # the committed demo agent's shape


def test_awr_diagnostics_against_hand_values():
    equal = torch.full((2, 8), 3.0)
    d = awr_diagnostics(equal, "x")
    assert torch.allclose(d["x/ess"], torch.tensor(1.0)) and float(d["x/at_cap"]) == 0.0
    dominant = torch.full((1, 100), 1e-6)
    dominant[0, 7] = 100.0  # at the cap
    d = awr_diagnostics(dominant, "x")
    assert abs(float(d["x/ess"]) - 1 / 100) < 1e-4 and abs(float(d["x/at_cap"]) - 1 / 100) < 1e-9
    # by hand: w = (1, 1, 2, 4): (8)^2 / (4 * 22)
    d = awr_diagnostics(torch.tensor([[1.0, 1.0, 2.0, 4.0]]), "x")
    assert abs(float(d["x/ess"]) - 64 / 88) < 1e-6


def test_hierarchical_actor_losses_report_the_high_actor_mse_and_each_level_s_ess():
    s = GoalSampler(coded_images(), seed=0)
    torch.manual_seed(0)
    agent = IHIQL(Spec.from_sampler(s), IHIQLConfig(**PIXELS, subgoal_steps=10, p_aug=0.0))
    b = agent.make_batch(s, 16)
    _, info = agent.losses(b)
    for key in ("low_actor/ess", "high_actor/ess", "low_actor/at_cap", "high_actor/at_cap", "value/v_min"):
        assert key in info and torch.isfinite(info[key]), key
    # the MSE by hand: the high actor's mean against phi(o, high target), the target the loss regresses
    with torch.no_grad():
        mean, _ = agent.high_actor(agent.high_encoder(b["obs"], b["high_goals"]))
        z = agent.value.goal_rep(b["obs"], b["high_targets"])
    assert torch.allclose(info["high_actor/mse"], (mean - z).square().sum(-1).mean(), atol=1e-5)
    assert 0 < float(info["low_actor/ess"]) <= 1 and float(info["value/v_min"]) <= float(info["value/v_mean"])
