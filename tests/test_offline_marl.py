"""GCOMIGA and GCOMAR: the mixing network, eq. 11's weights, OMIGA's value loss, the CQL penalty, actor
rectification, and bit-exact resume through the trainer (decentralized execution: test_baselines.py)."""

import math
import os

os.environ.setdefault("MUJOCO_GL", "egl")

import pytest
import torch

from baselines import train as training
from baselines.common import Spec
from baselines.gcomar import cql_penalty, rectify
from baselines.gcomiga import GCOMIGAConfig, Mixer, implicit_value_loss, mix, policy_weights

SPEC = Spec(2, 5, 3, 10)
SMALL = {"hidden": 16, "layers": 1}
TASK = "pointmaze-medium-navigate-v0"


def test_mixing_weights_are_nonnegative_and_q_tot_is_their_weighted_sum():
    torch.manual_seed(0)
    mixer = Mixer(GCOMIGAConfig(**SMALL, mix_hidden=8), SPEC)
    global_obs = 100 * torch.randn(1, 64, 10)  # any input, large too
    w, b = mixer(global_obs)
    assert w.shape == (2, 64) and b.shape == (64,) and bool((w >= 0).all())
    q = torch.randn(2, 64)
    assert torch.allclose(mix(w, b, q), w[0] * q[0] + w[1] * q[1] + b)


def test_eq11_weight_and_the_implicit_value_loss_by_hand():
    w = torch.tensor([[2.0, 0.5, 5.0]])
    q = torch.tensor([[1.0, 30.0, 90.0]])
    v = torch.tensor([[0.5, -10.0, -10.0]])
    weights = policy_weights(w, q, v, alpha=10.0, max_weight=100.0)
    assert weights[0, 0].item() == pytest.approx(math.exp(2.0 / 10 * 0.5))
    assert weights[0, 1].item() == pytest.approx(math.exp(0.5 / 10 * 40))
    assert weights[0, 2].item() == 100.0  # exp(5 / 10 * 100) is capped
    loss = implicit_value_loss(v, q, w, alpha=10.0, max_exponent=5.0)
    by_hand = [math.exp(2.0 * 0.5 / 10) + 2.0 * 0.5 / 10,
               math.exp(0.5 * 40 / 10) + 0.5 * -10.0 / 10,
               math.exp(5.0) + 5.0 * -10.0 / 10]  # exponent 50 clipped at 5
    assert loss.item() == pytest.approx(sum(by_hand) / 3, rel=1e-6)


def test_cql_penalty_by_hand():
    q_sampled = torch.tensor([[[[1.0, 0.0], [2.0, -1.0], [0.0, 3.0]]]])  # (S=1, E=1, K=3, B=2)
    q_data = torch.tensor([[[1.5, 0.5]]])
    lse0 = math.log(math.e ** 1 + math.e ** 2 + math.e ** 0)
    lse1 = math.log(math.e ** 0 + math.e ** -1 + math.e ** 3)
    assert cql_penalty(q_sampled, q_data).item() == pytest.approx(((lse0 - 1.5) + (lse1 - 0.5)) / 2, rel=1e-6)


def test_rectification_returns_the_elite_mean_within_bounds_and_improves_q():
    target = torch.tensor([0.7, -0.9])
    q_fn = lambda a: -(a - target).square().sum(-1)  # noqa: E731  (a known quadratic critic)
    mu = torch.full((1, 4, 2), -0.5)
    a_hat, q_hat = rectify(q_fn, mu, iters=1, samples=50, elites=5, sigma=1.0, generator=torch.Generator().manual_seed(3))
    noise = torch.randn((1, 50, 4, 2), generator=torch.Generator().manual_seed(3))
    cand = (mu.unsqueeze(1) + noise).clamp(-1, 1)
    top = q_fn(cand).topk(5, dim=1).indices
    elite_mean = cand.gather(1, top.unsqueeze(-1).expand(1, 5, 4, 2)).mean(1)
    assert torch.allclose(a_hat, elite_mean)  # here the elite mean beats mu everywhere
    assert bool((q_fn(a_hat) > q_fn(mu)).all()) and torch.allclose(q_hat, q_fn(a_hat))
    a2, _ = rectify(q_fn, mu, iters=2, samples=20, elites=5, sigma=3.0)
    assert bool((a2.abs() <= 1.0).all())
    at_best = target.expand(1, 4, 2).clone()
    a3, _ = rectify(q_fn, at_best, iters=2, samples=20, elites=5, sigma=1.0)
    assert torch.equal(a3, at_best)  # nothing beats the optimum: no pull away from it


@pytest.mark.parametrize("algo", ["gcomiga", "gcomar"])
def test_resume_is_bit_exact_and_the_checkpoint_acts(pm_file, tmp_path, algo, resumed_equals_uninterrupted):
    over = {"steps": 8, "batch_size": 32, "hidden": 16, "layers": 1, "log_every": 2, "save_every": 3,
            "final_eval_episodes": 0}
    resumed_equals_uninterrupted(training.resolve_config(str(pm_file), "2x1", algo, TASK, over))
    agent, config, step = training.load_agent(tmp_path / "full")
    assert step == 8 and agent.act(torch.randn(2, 3, 2), torch.randn(2, 3, 2)).shape == (2, 3, 1)


def test_presets_follow_table6():
    def agent(task, algo):
        return training.resolve_config("d", "2x4", algo, task)["agent"]

    assert agent("antmaze-medium-navigate-v0", "gcomar")["beta"] == 0.5
    assert agent("antmaze-medium-navigate-v0", "gcomar")["cql_alpha"] == 5.0
    assert agent("antmaze-large-stitch-v0", "gcomar")["beta"] == 0.7
    assert agent("antmaze-medium-explore-v0", "gcomar")["cql_alpha"] == 1.0
    assert agent("antsoccer-arena-navigate-v0", "gcomar")["beta"] == 1.0
    assert agent("antsoccer-arena-stitch-v0", "gcomar")["cql_alpha"] == 5.0
    m = agent("antmaze-medium-navigate-v0", "gcomiga")
    assert m["alpha"] == 10.0 and m["mix_hidden"] == 128
