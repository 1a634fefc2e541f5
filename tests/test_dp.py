"""Diffusion Policy: the schedulers as DP uses them, the U-Net, FiLM, EMA, the sampler's windows, the chunked
evaluation adapter, checkpoints and exports, and (slow) learning on the real pointmaze task."""

import math
import os

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np
import pytest
import torch

from baselines import train as training
from baselines.common import Spec
from baselines.dp import DP, ConditionalUnet1D, DPConfig, cosine_with_warmup, ema_decay
from baselines.sampler import GoalSampler, shift_crop
from eval.policies import ChunkedPolicy, policy_for
from test_pixels import coded_images
from conftest import train_run

TINY = {"down_dims": (16, 32), "step_embed_dim": 16, "n_groups": 4, "horizon": 8, "n_action_steps": 4}
PM_TASK = "pointmaze-medium-navigate-v0"


def vector_dp(**kw):
    return DP(Spec(2, 3, 2, 6), DPConfig(**{**TINY, **kw}))


def test_noised_chunk_with_its_true_noise_denoises_to_the_chunk():
    agent = vector_dp()
    x0 = torch.rand(4, 8, 2) * 2 - 1
    noise = torch.randn_like(x0)
    noised = lambda t: agent.noise_scheduler.add_noise(x0, noise, torch.full((4,), int(t)))  # noqa: E731
    for t in (0, 1, 37, 99):
        back = agent.noise_scheduler.step(noise, t, noised(t)).pred_original_sample
        assert torch.allclose(back, x0, atol=1e-3), t  # float32 error grows as sqrt(abar_t) -> 0
    assert not torch.allclose(noised(50), x0, atol=0.1)
    # DDIM, as predict_action samples: 10 of the 100 training steps, 90 down to 0. Given the true noise, each
    # of its steps recovers the chunk and moves the noised chunk exactly to the next (less noised) level ...
    ddim = agent.sampling_scheduler
    steps = [int(t) for t in ddim.timesteps]
    assert steps == list(range(90, -1, -10))
    for t, prev in zip(steps, steps[1:] + [None]):
        out = ddim.step(noise, t, noised(t))
        assert torch.allclose(out.pred_original_sample, x0, atol=1e-4), t
        assert torch.allclose(out.prev_sample, x0 if prev is None else noised(prev), atol=1e-4), t
        assert not torch.allclose(out.prev_sample, noised(t), atol=1e-3), t  # it did move
    # ... so the whole chain from the most noised level ends at the chunk
    x = noised(steps[0])
    for t in steps:
        x = ddim.step(noise, t, x).prev_sample
    assert torch.allclose(x, x0, atol=1e-4)


@pytest.mark.parametrize("horizon,levels", [(8, 3), (16, 3), (32, 3), (12, 2)])
def test_unet_keeps_the_chunk_shape(horizon, levels):
    unet = ConditionalUnet1D(2, 3, 5, down_dims=(8, 16, 24)[:levels], kernel=5, n_groups=4, step_embed_dim=8)
    out = unet(torch.randn(2, 4, horizon, 3), torch.randint(0, 100, (2, 4)), torch.randn(2, 4, 5))
    assert out.shape == (2, 4, horizon, 3)


def test_horizons_the_unet_cannot_halve_are_refused():
    with pytest.raises(ValueError, match="horizon 10 must be a positive multiple of 2\\^2"):
        vector_dp(down_dims=(8, 16, 24), horizon=10)
    with pytest.raises(ValueError, match="n_action_steps"):
        vector_dp(n_action_steps=8)  # 1 + 8 > horizon 8


def test_film_condition_and_step_reach_the_output_and_agents_stay_apart():
    torch.manual_seed(0)
    unet = ConditionalUnet1D(2, 3, 5, down_dims=(8, 16), kernel=3, n_groups=4, step_embed_dim=8)
    x, k, c = torch.randn(2, 4, 8, 3), torch.randint(0, 100, (2, 4)), torch.randn(2, 4, 5)
    base = unet(x, k, c)
    assert torch.equal(unet(x, k, c), base)  # nothing changed: same output
    c2 = c.clone()
    c2[1] += 1.0
    moved = unet(x, k, c2)
    assert not torch.allclose(moved[1], base[1], atol=1e-4)  # agent 1's condition changes agent 1's chunk
    assert torch.equal(moved[0], base[0])  # and not agent 0's
    k2 = k.clone()
    k2[0] = (k2[0] + 50) % 100
    assert not torch.allclose(unet(x, k2, c)[0], base[0], atol=1e-4)
    x2 = x.clone()
    x2[0] += 1.0
    assert torch.equal(unet(x2, k, c)[1], base[1])


def test_ema_follows_dps_decay_by_hand():
    assert ema_decay(0) == ema_decay(1) == 0.0
    assert ema_decay(2) == pytest.approx(1 - 2 ** -0.75)
    assert ema_decay(11) == pytest.approx(1 - 11 ** -0.75)
    assert ema_decay(10**9) == 0.9999
    assert cosine_with_warmup(0, 10, 110) == 0 and cosine_with_warmup(5, 10, 110) == 0.5
    assert cosine_with_warmup(60, 10, 110) == pytest.approx(0.5) and cosine_with_warmup(110, 10, 110) == pytest.approx(0)

    torch.manual_seed(0)
    agent = vector_dp(lr_warmup_steps=0)
    agent.configure_optimizer()
    batch = {"obs": torch.randn(2, 5, 2, 3), "actions": torch.rand(2, 5, 8, 2) * 2 - 1, "goals": torch.randn(2, 5, 3)}
    expected = [p.detach().clone() for p in agent.model.parameters()]
    for step in range(4):
        agent.update(batch)
        d = {0: 0.0, 1: 0.0, 2: 1 - 2 ** -0.75, 3: 1 - 3 ** -0.75}[step]
        expected = [d * e + (1 - d) * p.detach() for e, p in zip(expected, agent.model.parameters())]
    for e, p in zip(expected, agent.ema.parameters()):
        assert torch.allclose(p, e, atol=1e-6)
    assert not all(torch.equal(p, q) for p, q in zip(agent.ema.parameters(), agent.model.parameters()))
    assert int(agent.updates) == 4


def test_windows_stop_at_episode_edges_and_crops_move_a_history_together():
    s = GoalSampler(coded_images(steps=100, episode=50), seed=0)
    w = s.window_idxs(torch.tensor([0, 10, 48, 50, 99]), before=1, length=4)
    assert w.tolist() == [[0, 0, 1, 2], [9, 10, 11, 12], [47, 48, 49, 49], [50, 50, 51, 52], [98, 99, 99, 99]]
    agent = DP(Spec.from_sampler(s), DPConfig(**TINY, encoder="impala_small", encoder_dim=8, p_aug=1.0))
    agent.prepare(s, 10)
    batch = agent.make_batch(s, 16)
    assert batch["obs"].dtype == torch.uint8 and batch["obs"].shape == (2, 16, 2, 64, 64, 3)
    assert batch["actions"].shape == (2, 16, 8, 8) and batch["goals"].shape == (2, 16, 64, 64, 3)
    images = torch.randint(0, 255, (2, 5, 3, 8, 8, 1), dtype=torch.uint8)
    oy, ox = torch.tensor([0, 1, 2, 3, 8]), torch.tensor([8, 0, 4, 4, 1])
    together = shift_crop(images, oy, ox, 4)
    for f in range(3):
        assert torch.equal(together[:, :, f], shift_crop(images[:, :, f], oy, ox, 4))


def test_actions_are_normalized_from_the_dataset_range():
    s = GoalSampler(coded_images(steps=100, episode=50), seed=0)
    agent = DP(Spec.from_sampler(s), DPConfig(**TINY, encoder="impala_small", encoder_dim=8))
    agent.prepare(s, 10)
    x = agent.normalize(s.local_actions[:, :, None])
    assert x.min() == pytest.approx(-1, abs=1e-6) and x.max() == pytest.approx(1, abs=1e-6)
    assert torch.allclose(agent.unnormalize(x), s.local_actions[:, :, None], atol=1e-5)


class _CountingPlanner(torch.nn.Module):
    """predict_action returns chunks whose actions number the call and the step within it."""

    def __init__(self):
        super().__init__()
        self.w = torch.nn.Parameter(torch.zeros(1))
        self.cfg = DPConfig(n_obs_steps=2, n_action_steps=3)
        self.spec = Spec(2, 1, 1, 2)
        self.calls = []

    def predict_action(self, history, goals, generator=None, noise=None):
        self.calls.append((history.clone(), goals.clone()))
        a, k = history.shape[:2]
        steps = torch.arange(3, dtype=torch.float32)[None, None, :, None]
        return (len(self.calls) * 10 + steps).expand(a, k, 3, 1)


def test_chunked_policy_plans_every_n_action_steps_and_on_a_new_goal():
    planner = _CountingPlanner()
    policy = policy_for(planner, ["agent_0", "agent_1"], [1, 1])
    assert isinstance(policy, ChunkedPolicy)
    obs = lambda v: {"agent_0": np.array([v]), "agent_1": np.array([-v])}
    goal = obs(100.0)
    policy.reset(0, None, 0)
    got = [policy.act([0], [obs(t)], [goal])[0]["agent_0"][0] for t in range(7)]
    assert got == [10, 11, 12, 20, 21, 22, 30]  # a new chunk every 3 actions
    first_history = planner.calls[0][0]
    assert first_history.shape == (2, 32, 2, 1)  # one slot, padded to the fixed batch of vectors
    assert first_history[0, 0, :, 0].tolist() == [0, 0]  # the first observation twice
    assert planner.calls[1][0][0, 0, :, 0].tolist() == [2, 3]  # the last two observations, oldest first
    assert policy.act([0], [obs(7)], [obs(5.0)])[0]["agent_0"][0] == 40  # the goal changed: plan again
    policy.reset(0, None, 1)
    assert policy.act([0], [obs(9)], [obs(5.0)])[0]["agent_0"][0] == 50  # reset empties queue and history
    assert planner.calls[-1][0][0, 0, :, 0].tolist() == [9, 9]


def test_a_slot_plans_the_same_chunk_alone_or_beside_other_slots():
    """Slots due at the same step plan in one call; each one's actions must still be what it gets alone
    (its own history, goal and seeded noise), or results would depend on how many envs run at once."""
    torch.manual_seed(0)
    agent = vector_dp()
    names = ["agent_0", "agent_1"]
    rng = np.random.default_rng(0)
    obs = [{n: rng.normal(size=3) for n in names} for _ in range(3)]
    goals = [{n: rng.normal(size=3) for n in names} for _ in range(3)]
    together = policy_for(agent, names, [2, 2])
    for slot in range(3):
        together.reset(slot, None, 10 + slot)
    joint = [together.act([0, 1, 2], obs, goals) for _ in range(6)]  # horizon 8, 4 actions a chunk: 2 plans
    for slot in range(3):
        alone = policy_for(agent, names, [2, 2])
        alone.reset(0, None, 10 + slot)
        for t in range(6):
            got = alone.act([0], [obs[slot]], [goals[slot]])[0]
            assert all(np.array_equal(got[n], joint[t][slot][n]) for n in names), (slot, t)
    assert not np.array_equal(joint[0][0]["agent_0"], joint[0][1]["agent_0"])  # seeds apart: noise apart


def tiny_run(pm_file, steps=6, **kw):
    over = {"steps": steps, "batch_size": 16, "log_every": 2, "save_every": 3, "final_eval_episodes": 0,
            **{k: list(v) if isinstance(v, tuple) else v for k, v in TINY.items()}, **kw}
    return training.resolve_config(str(pm_file), "2x1", "dp", PM_TASK, over)


def test_dp_resumes_bit_for_bit_and_exports_its_ema_weights(pm_file, tmp_path, resumed_equals_uninterrupted):
    from baselines.checkpoints import export_checkpoint, load_agent

    a = resumed_equals_uninterrupted(tiny_run(pm_file, steps=8))
    assert int(a["agent"]["updates"]) == 8

    export_checkpoint(tmp_path / "full", tmp_path / "dp.pt")
    saved = torch.load(tmp_path / "dp.pt", weights_only=True)["agent"]
    assert not any(k.startswith("model.") for k in saved) and any(k.startswith("ema.") for k in saved)
    run_agent, _, _ = load_agent(tmp_path / "full")
    exp_agent, _, _ = load_agent(tmp_path / "dp.pt")
    obs, goals = torch.randn(2, 3, 2, 2), torch.randn(2, 3, 2)
    same = lambda ag: ag.predict_action(obs, goals, torch.Generator().manual_seed(0))
    assert torch.allclose(same(run_agent), same(exp_agent), atol=2e-2)
    assert same(run_agent).shape == (2, 3, 4, 1)


def test_plain_dp_ignores_the_goal(pm_file, tmp_path):
    train_run(tiny_run(pm_file, steps=2, goal_conditioned=False), tmp_path / "plain", progress=False)
    agent, _, _ = training.load_agent(tmp_path / "plain")
    obs = torch.randn(2, 3, 2, 2)
    act = lambda g: agent.predict_action(obs, g, torch.Generator().manual_seed(0))
    assert torch.equal(act(torch.randn(2, 3, 2)), act(torch.randn(2, 3, 2)))


@pytest.mark.slow
def test_tiny_dp_on_pointmaze_beats_random(pm_oracle_40, tmp_path):
    """Goal-conditioned DP (state vectors, a 16/32/64 U-Net planning 8-step chunks and acting on 4 of them,
    1000 steps of batch 256) trained on real oracle data reaches goals that a random policy never does on the
    same seeds, evaluated through run_goals with the chunked adapter on 10 episodes per goal. Measured (Intel
    Xeon, 2026-12-18), training seeds 0 / 1 / 2: 10 / 8 / 9 of 50 episodes, random 0 of 50: a margin of 8 to
    10 episodes over random, and 4 to 6 over the bar below (at least 4). DP's own chunks (16 planned, 8
    acted) at 1500 steps reached 7 / 6 / 7 for twice the training time; at batch 64, 5 / 3 / 2."""
    from eval.policies import scripted_policy
    from eval.evaluator import evaluate, evaluate_agent

    cfg = training.resolve_config(str(pm_oracle_40), "2x1", "dp", PM_TASK, {
        "steps": 1000, "batch_size": 256, "down_dims": [16, 32, 64], "step_embed_dim": 32, "lr": 1e-3,
        "horizon": 8, "n_action_steps": 4, "lr_warmup_steps": 100, "log_every": 250, "save_every": 1000,
        "final_eval_episodes": 0, "threads": 1})
    train_run(cfg, tmp_path / "run", progress=False)
    agent, config, _ = training.load_agent(tmp_path / "run")
    # all 50 episodes in lockstep: with 25 envs, the slots freed by early successes start their next episodes
    # out of step and plan at different steps, each plan a padded batch of 10 U-Net passes (same outcomes,
    # seed by seed, for any number of envs; measured on seed 0 beside two trainings: 277 s against 122 s)
    learned = evaluate_agent(agent, config, episodes=10, seed=7, envs=50)
    random_report = evaluate(scripted_policy("random", "loco"), PM_TASK, "2x1", 10, seed=7, progress=False)
    print("\n".join(learned.lines() + random_report.lines()))
    assert random_report.mean == 0.0
    assert sum(sum(v) for v in learned.per_goal.values()) >= 4, (learned.lines(), random_report.lines())
    assert math.isfinite(float(np.loadtxt(tmp_path / "run" / "metrics.csv", delimiter=",", skiprows=1)[-1, 1]))


def test_dp_presets_train_on_as_many_samples_as_table6():
    from baselines.presets import preset

    for task, steps in (("lift-barrier", 15000), ("place-food", 38800)):
        p = preset(task, "dp")
        assert p["train"] == {"steps": 4 * steps, "batch_size": 64}
        assert p["agent"] == {"encoder": "impala_small", "p_aug": 0.5}  # encoder_dim: its default 512
    cfg = training.resolve_config("lift-barrier", "2x1arm", "dp", "lift-barrier")
    assert cfg["agent"]["lr"] == 1e-4  # DP keeps its own 1e-4, not the GC baselines' 3e-4
    with pytest.raises(ValueError, match="unknown setting 'hidden'"):
        training.resolve_config("lift-barrier", "2x1arm", "dp", "lift-barrier", {"hidden": 64})
