"""Baselines: losses against hand-computed values, goal sampling, decentralization, stacked networks."""

import math

import numpy as np
import pytest
import torch

from baselines.common import Spec, awr_weights, expectile_loss
from baselines.config import GoalMixture
from baselines.gcmbc import GCMBC, GCMBCConfig
from baselines.gcomar import GCOMAR, GCOMARConfig
from baselines.gcomiga import GCOMIGA, GCOMIGAConfig
from baselines.hiql_ctde import HIQLCTDE, HIQLCTDEConfig
from baselines.icrl import ICRL, ICRLConfig, contrastive_loss
from baselines.ihiql import IHIQL, IHIQLConfig
from baselines.encoders import ImpalaEncoder, VectorInput
from baselines.networks import GoalValue, StackedMLP
from baselines.sampler import GoalSampler
from mango_core.multiagent_dataset import MultiAgentDataset


def toy_dataset(episode_lengths=(300, 200, 500), agents=2, obs_dim=3, act_dim=2, seed=0):
    """Episodes back to back; global obs = concat of local obs, so agent views are distinct."""
    rng = np.random.default_rng(seed)
    n = sum(episode_lengths)
    local = [rng.standard_normal((n, obs_dim)).astype(np.float32) for _ in range(agents)]
    acts = [rng.uniform(-1, 1, (n, act_dim)).astype(np.float32) for _ in range(agents)]
    term = np.zeros(n, np.float32)
    term[np.cumsum(episode_lengths) - 1] = 1
    return MultiAgentDataset("toy", "2x1", [f"agent_{i}" for i in range(agents)], np.concatenate(local, -1), local,
                             acts, term)


# ------------------------------------------------------------------------------------------ losses


def test_expectile_loss_hand_values():
    adv = torch.tensor([0.5, -0.5, 0.0])
    diff = torch.tensor([2.0, 2.0, -3.0])
    # weight 0.7 where adv >= 0 (including 0), 0.3 below
    assert torch.allclose(expectile_loss(adv, diff, 0.7), torch.tensor([0.7 * 4, 0.3 * 4, 0.7 * 9]))


def test_contrastive_loss_known_logits():
    logits = torch.tensor([[2.0, -1.0], [0.5, 3.0]]).view(1, 1, 2, 2)
    sp = lambda x: math.log1p(math.exp(x))  # softplus: -log sigma(-x)
    # positives on the diagonal: -log sigma(l) = softplus(-l); negatives: -log(1 - sigma(l)) = softplus(l)
    expected = (sp(-2.0) + sp(-1.0) + sp(0.5) + sp(-3.0)) / 4
    assert contrastive_loss(logits).item() == pytest.approx(expected, rel=1e-6)


def test_awr_weights_and_cap():
    w = awr_weights(torch.tensor([0.0, 0.5, -1.0, 10.0]), alpha=3.0)
    assert torch.allclose(w, torch.tensor([1.0, math.exp(1.5), math.exp(-3.0), 100.0]))


def test_value_target_hand_value_ihiql_and_ctde():
    """Eq. 6 / eq. 9 on one sample with fixed values: r=-1, m=1, gamma=0.99, kappa=0.7."""
    next_vt = torch.tensor([-2.0, -3.0])  # target heads at o'
    vt_now = torch.tensor([-4.0, -5.0])  # target heads at o
    v = torch.tensor([-3.0, -4.0])  # online heads at o

    def target(obs, goals):  # called on [o'; o] concatenated along the batch
        return torch.stack([next_vt, vt_now], -1).view(1, 2, 2), None

    def online(obs, goals):
        return v.view(1, 2, 1), None

    q = -1 + 0.99 * torch.tensor([-2.0, -3.0])  # per-head targets
    adv = -1 + 0.99 * -3.0 - (-4.5)  # min over next heads, mean over current: 0.53 >= 0 -> weight 0.7
    expected = (0.7 * (q - v) ** 2).sum().item()
    x = torch.zeros(1, 1, 1)
    for cls, cfg in ((IHIQL, IHIQLConfig(hidden=8, layers=1)), (HIQLCTDE, HIQLCTDEConfig(hidden=8, layers=1))):
        agent = cls(Spec(1, 1, 1, 1), cfg)
        loss, _ = agent.value_loss(online, target, x, x, x, torch.tensor([-1.0]), torch.tensor([1.0]))
        assert adv > 0 and loss.item() == pytest.approx(expected, rel=1e-5)


def test_ctde_value_is_trained_on_global_observations():
    torch.manual_seed(0)
    ds = toy_dataset()
    s = GoalSampler(ds, seed=0)
    agent = HIQLCTDE(Spec.from_sampler(s), HIQLCTDEConfig(hidden=16, layers=1))
    batch = agent.make_batch(s, 8)
    assert batch["g_obs"].shape == (1, 8, 6)  # the global observation, both agents' parts
    base, _ = agent.losses(batch)
    batch2 = dict(batch, g_obs=batch["g_obs"].clone())
    batch2["g_obs"][0, :, 3:] += 1.0  # agent 1's part of the global state only
    assert agent.losses(batch2)[0].item() != pytest.approx(base.item())


def test_ddpgbc_term_hand_formula_and_frozen_critic():
    torch.manual_seed(0)
    ds = toy_dataset()
    s = GoalSampler(ds, seed=0)
    agent = ICRL(Spec.from_sampler(s), ICRLConfig(hidden=16, layers=1, latent_dim=8, alpha=0.3))
    batch = agent.make_batch(s, 16)
    loss, info = agent.actor_loss(batch)
    x = torch.cat([batch["obs"], batch["actor_goals"]], -1)
    with torch.no_grad():
        mean, _ = agent.actor(x)
        q = agent.critic(batch["obs"], batch["actor_goals"], mean.clamp(-1, 1)).min(1).values  # (A, B)
        logp = agent.actor.log_prob(x, batch["actions"])
    expected = (-q.mean(-1) / q.abs().mean(-1) - 0.3 * logp.mean(-1)).sum()
    assert loss.item() == pytest.approx(expected.item(), rel=1e-5)
    agent.zero_grad(set_to_none=True)
    loss.backward()
    assert all(p.grad is None for p in agent.critic.parameters())  # the Q term moves only the actor
    assert any(p.grad is not None and p.grad.abs().sum() > 0 for p in agent.actor.parameters())


def test_icrl_awr_weights_use_q_minus_v():
    torch.manual_seed(0)
    s = GoalSampler(toy_dataset(), seed=0)
    agent = ICRL(Spec.from_sampler(s), ICRLConfig(hidden=16, layers=1, latent_dim=8, actor_loss="awr", alpha=3.0))
    batch = agent.make_batch(s, 16)
    loss, _ = agent.actor_loss(batch)
    with torch.no_grad():
        q = agent.critic(batch["obs"], batch["actor_goals"], batch["actions"]).min(1).values
        v = agent.value(batch["obs"], batch["actor_goals"])[:, 0]
        logp = agent.actor.log_prob(torch.cat([batch["obs"], batch["actor_goals"]], -1), batch["actions"])
    expected = -(torch.exp(3.0 * (q - v)).clamp(max=100) * logp).mean(-1).sum()
    assert loss.item() == pytest.approx(expected.item(), rel=1e-5)


# ------------------------------------------------------------------------------------- goal sampling


@pytest.fixture(scope="module")
def sampler():
    return GoalSampler(toy_dataset(), seed=1)


def test_goal_mixture_shares(sampler):
    n = 40000
    t = sampler.transition_idxs(n)
    g = sampler.goal_idxs(t, GoalMixture(0.2, 0.5, 0.3, geom_sample=True), discount=0.99)
    end = sampler.episode_end[t]
    cur = (g == t).float().mean().item()
    in_future = ((g > t) & (g <= end)).float().mean().item()
    # a random goal lands in the same episode's future with probability ~ (end - t) / T; correct for it
    outside = 1 - cur - in_future
    p_future_given_rand = ((end - t).float() / sampler.size).mean().item()
    assert cur == pytest.approx(0.2 + 0.3 / sampler.size, abs=0.01)
    assert outside == pytest.approx(0.3 * (1 - p_future_given_rand - 1 / sampler.size), abs=0.015)
    assert (g >= 0).all() and (g < sampler.size).all()


def test_transitions_never_episode_ends(sampler):
    t = sampler.transition_idxs(20000)
    assert (t < sampler.episode_end[t]).all()


def test_geometric_offsets_inside_episode(sampler):
    t = sampler.transition_idxs(50000)
    g = sampler.future_idxs(t, geom=True, discount=0.97)
    end = sampler.episode_end[t]
    assert ((g > t) & (g <= end)).all()
    far = (end - t) > 400  # truncation negligible there: mean offset 1 / (1 - discount)
    assert (g - t)[far].float().mean().item() == pytest.approx(1 / 0.03, rel=0.05)


def test_uniform_future_goals(sampler):
    t = torch.full((20000,), 100)  # episode 0 ends at index 299
    g = sampler.future_idxs(t, geom=False, discount=0.99)
    assert g.min().item() == 101 and g.max().item() == 299
    assert g.float().mean().item() == pytest.approx(200, abs=2)


def test_subgoal_is_min_t_plus_k_and_episode_end(sampler):
    t = torch.tensor([0, 280, 299 - 25, 300, 499, 990])
    assert sampler.subgoal_idxs(t, 25).tolist() == [25, 299, 299, 325, 499, 999]
    goal, target = sampler.high_idxs(t.repeat(500), 25, GoalMixture(0.0, 1.0, 0.0, False), discount=0.99)
    assert (target == torch.minimum(t.repeat(500) + 25, goal)).all()


def test_reward_and_mask(sampler):
    r, m = GoalSampler.reward_mask(torch.tensor([3, 4]), torch.tensor([3, 9]))
    assert r.tolist() == [0.0, -1.0] and m.tolist() == [0.0, 1.0]


def test_goals_are_one_state_seen_by_every_agent():
    ds = toy_dataset()
    s = GoalSampler(ds, seed=0)
    agent = HIQLCTDE(Spec.from_sampler(s), HIQLCTDEConfig(hidden=8, layers=1))
    b = agent.make_batch(s, 64)
    # the global goal is exactly the concatenation of the agents' local goals: one relabeled state
    assert torch.equal(b["g_high_goals"][0], torch.cat([b["high_goals"][0], b["high_goals"][1]], -1))


# ------------------------------------------------------------------------------------ decentralization


def every_algo(width: int):
    """(agent class, small config) of each algorithm, for parametrized tests."""
    return [(GCMBC, GCMBCConfig(hidden=width, layers=2)),
            (ICRL, ICRLConfig(hidden=width, layers=2, latent_dim=width // 2)),
            (IHIQL, IHIQLConfig(hidden=width, layers=2)),
            (HIQLCTDE, HIQLCTDEConfig(hidden=width, layers=2)),
            (GCOMIGA, GCOMIGAConfig(hidden=width, layers=2, mix_hidden=8)),
            (GCOMAR, GCOMARConfig(hidden=width, layers=2, rect_samples=4, rect_elites=2))]


@pytest.mark.parametrize("cls,cfg", every_algo(16))
def test_agent_i_action_ignores_agent_j_inputs(cls, cfg):
    torch.manual_seed(0)
    agent = cls(Spec(3, 4, 2, 12), cfg)
    obs, goals = torch.randn(3, 5, 4), torch.randn(3, 5, 4)
    base = agent.act(obs, goals)
    obs2, goals2 = obs.clone(), goals.clone()
    obs2[2] += 5.0
    goals2[2] -= 3.0
    moved = agent.act(obs2, goals2)
    assert torch.equal(moved[:2], base[:2])  # bit-identical for agents 0, 1
    assert not torch.allclose(moved[2], base[2])
    if cls is HIQLCTDE:  # the centralized critic does see agent 2
        g = torch.randn(5, 12)
        o = torch.randn(5, 12)
        o2 = o.clone()
        o2[:, 8:] += 5.0
        assert not torch.allclose(agent.critic_value(o, g), agent.critic_value(o2, g))


@pytest.mark.parametrize("cls,cfg", every_algo(64))
def test_bf16_autocast_losses_match_fp32_and_keep_float32_state(cls, cfg):
    """precision="bf16": the same batch and weights give losses within bfloat16 rounding of the float32 ones;
    narrow outputs, parameters and optimizer state stay float32 and an update still moves the weights."""
    torch.manual_seed(0)
    sampler = GoalSampler(toy_dataset(), seed=0)
    agent = cls(Spec.from_sampler(sampler), cfg)
    agent.configure_optimizer()
    batch = agent.make_batch(sampler, 64)
    loss32, _ = agent.losses(batch)
    agent.precision = "bf16"
    with agent.autocast():
        loss16, _ = agent.losses(batch)
        v, rep = state_goal_value(2, 3, (64,), 10)(torch.randn(2, 8, 3), torch.randn(2, 8, 3))
        assert torch.is_autocast_enabled("cpu")
    assert loss16.dtype == torch.float32 and v.dtype == rep.dtype == torch.float32
    assert not torch.equal(loss16, loss32)  # the matmuls did run in bfloat16
    assert abs(loss16.item() - loss32.item()) <= 0.05 * abs(loss32.item()) + 1e-3, (loss16.item(), loss32.item())
    before = [p.detach().clone() for p in agent.parameters()]
    agent.update(batch)
    assert all(p.dtype == torch.float32 for p in agent.parameters())
    assert any(not torch.equal(a, b) for a, b in zip(before, agent.parameters()))
    state = agent.optimizer.state_dict()["state"]
    assert all(t.dtype == torch.float32 for s in state.values() for k, t in s.items() if k != "step")


# ------------------------------------------------------------------------------------------ networks


def test_stacked_mlp_equals_per_agent_networks():
    torch.manual_seed(0)
    mlp = StackedMLP(3, 5, (7, 7), 2)
    x = torch.randn(3, 4, 5)
    out = mlp(x)
    for i in range(3):  # agent i alone, through its own slice of every parameter
        h = x[i]
        for layer in mlp.net:
            if hasattr(layer, "weight") and layer.weight.dim() == 3 and layer.weight.shape[1] != 1:
                h = h @ layer.weight[i] + layer.bias[i]
            elif hasattr(layer, "weight"):
                h = torch.nn.functional.layer_norm(h, h.shape[-1:], eps=layer.eps) * layer.weight[i] + layer.bias[i]
            else:
                h = layer(h)
        assert torch.allclose(out[i], h, atol=1e-5)


@pytest.mark.parametrize("layer_norm,out_dim", [(True, 2), (True, None), (False, 2), (False, None)])
def test_stacked_mlp_fold_equals_layer_by_layer(layer_norm, out_dim):
    """forward folds each LayerNorm's per-member affine into the next linear layer; with non-trivial
    affine parameters it must give the same outputs and gradients as running ``net`` layer by layer."""
    torch.manual_seed(0)
    mlp = StackedMLP(3, 5, (7, 7), out_dim, layer_norm=layer_norm)
    with torch.no_grad():
        for p in mlp.parameters():
            p.normal_()
    x = torch.randn(3, 4, 5, requires_grad=True)
    fast, ref = mlp(x), mlp.net(x)
    assert torch.allclose(fast, ref, atol=1e-5, rtol=1e-5)
    g = torch.randn_like(ref)
    grads_fast = torch.autograd.grad(fast, [x, *mlp.parameters()], g)
    grads_ref = torch.autograd.grad(ref, [x, *mlp.parameters()], g)
    for a, b in zip(grads_fast, grads_ref):
        assert torch.allclose(a, b, atol=1e-4, rtol=1e-4)


def state_goal_value(stack, obs_dim, hidden_dims, rep_dim):
    """A two-head GoalValue over state vectors: the ``mlp`` encoders of o and of the fused o ‖ g."""
    return GoalValue(stack, hidden_dims, rep_dim, state_encoder=VectorInput(stack, (obs_dim,)),
                     rep_encoder=VectorInput(stack, (2 * obs_dim,)), ensemble=2)


def test_goal_value_ensemble_shapes():
    v, rep = state_goal_value(2, 3, (8,), 10)(torch.randn(2, 6, 3), torch.randn(2, 6, 3))
    assert v.shape == (2, 2, 6) and rep.shape == (2, 6, 10)
    assert torch.allclose(rep.norm(dim=-1), torch.full((2, 6), math.sqrt(10)), atol=1e-4)


def test_impala_encoder_on_synthetic_images_is_per_agent():
    torch.manual_seed(0)
    enc = ImpalaEncoder(2, out_dim=32)
    img = torch.randint(0, 256, (2, 3, 64, 64, 3), dtype=torch.uint8)
    out = enc(img)
    assert out.shape == (2, 3, 32) and torch.isfinite(out).all()
    img2 = img.clone()
    img2[1] = 255 - img2[1]
    out2 = enc(img2)
    assert torch.equal(out2[0], out[0]) and not torch.allclose(out2[1], out[1])
    out.sum().backward()
    assert all(p.grad is not None for p in enc.parameters())
