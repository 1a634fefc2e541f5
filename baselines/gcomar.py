"""GCOMAR: goal-conditioned OMAR (supplement §1.6, eq. 12), fully decentralized.

Per agent i (stacked): twin critics Q^e_i(o_i, a_i, g_i) (e = 1, 2) with Polyak targets, and a deterministic
policy mu_i(o_i, g_i) = tanh(m_i(o_i, g_i)) in the action box [-1, 1]:

  critic   L_Q = sum_e E[ (Q^e(o, a, g) - (r + gamma m min_e Qbar^e(o', mu(o', g), g)))^2 ]
                 + cql_alpha sum_e E[ log sum_{a~} exp Q^e(o, a~, g) - Q^e(o, a, g) ]          (CQL)
           a~: ``cql_samples`` uniform actions in the box and as many mu(o, g) + N(0, cql_sigma^2), clipped;
  eq. 12   min E[ -(1 - beta) Q^1(o, mu(o, g), g) + beta || mu(o, g) - a_hat ||^2 ]
           a_hat: actor rectification, a zeroth-order search around the policy: starting from
           N(mu(o, g), rect_sigma^2), ``rect_iters`` rounds draw ``rect_samples`` actions (clipped to the box),
           keep the ``rect_elites`` with the highest Q^1 and refit the Gaussian to them (mean and std); the
           final mean replaces mu(o, g) as the target where its Q^1 is higher, else a_hat = mu(o, g) (no pull).

Goals: IHIQL's value mixture (current 0.2, same-trajectory geometric future 0.5, random 0.3) for critics and
actor alike, with the team's reward r = 1{g = o} - 1.

Choices and where they come from: twin critics and min over targets (OMAR builds on MATD3); the CQL term
without importance weights (CQL(H)'s log-sum-exp over sampled actions; a constant log of the sample count
does not change its gradient); the rectification's Gaussian refit and the comparison with the policy's own
action (OMAR); 2 iterations, 20 samples, 5 elites, beta and cql_alpha per dataset type (Table 6); the
initial search std 1.0 (half the action box), 10 CQL samples of each kind and policy noise 0.3 (ours: the
supplement gives none); targets for the next action use the online policy without noise (ours). Execution
is decentralized: agent i acts from (o_i, g_i) only.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass

import torch

from .common import Agent, goal_transitions, hidden_sizes
from .config import AMOUNT, COUNT, EncoderConfig, MLPConfig, TargetConfig, ValueGoalConfig, setting
from .encoders import GCEncoder, fused_shape, make_encoder
from .networks import StackedMLP, repeat_stack


@dataclass
class GCOMARConfig(ValueGoalConfig, TargetConfig, MLPConfig, EncoderConfig):
    beta: float = setting(0.5, "actor coefficient of eq. 12 (Table 6: 0.5 antmaze-navigate, 0.7 stitch, 1.0 "
                          "explore / antsoccer)", AMOUNT)
    cql_alpha: float = setting(5.0, "weight of the CQL term (Table 6: 5 antmaze-navigate / antsoccer, 1 stitch / "
                               "explore)", AMOUNT)
    cql_samples: int = setting(10, "CQL actions of each kind (uniform, policy + noise) per sample", COUNT)
    cql_sigma: float = setting(0.3, "std of the noise on the policy's CQL actions", AMOUNT)
    rect_iters: int = setting(2, "rounds of the actor rectification's search (Table 6: 2)", COUNT)
    rect_samples: int = setting(20, "actions the rectification draws per round (Table 6: 20)", COUNT)
    rect_elites: int = setting(5, "actions with the highest Q^1 it refits to (Table 6: 5)", COUNT)
    rect_sigma: float = setting(1.0, "the search's initial std (half the action box)", AMOUNT)


class TwinCritic(torch.nn.Module):
    """Q^e_i(encoder(o_i ‖ g_i), a_i) for e = 1..ensemble: (S, B, a) actions -> (S, E, B). With the encoder's
    features (S, B, f) passed in (``feats``), K actions per sample can be scored at once: (S, K*B, a)
    actions, ordered k * B + b, -> (S, E, K*B)."""

    def __init__(self, cfg, spec, ensemble=2):
        super().__init__()
        n = spec.num_agents
        self.encoder = GCEncoder(concat=make_encoder(cfg, n, fused_shape(spec.obs_shape)))
        # Q^1 on its own (it alone drives the actor and the rectification), the other members stacked
        self.first = StackedMLP(n, self.encoder.out_dim + spec.action_dim, hidden_sizes(cfg), 1)
        self.rest = StackedMLP(n * (ensemble - 1), self.encoder.out_dim + spec.action_dim, hidden_sizes(cfg), 1)
        self.stack, self.ensemble = n, ensemble

    def _inputs(self, obs, goals, actions, feats):
        feats = self.encoder(obs, goals) if feats is None else feats
        reps = actions.shape[1] // feats.shape[1]
        return torch.cat([feats.repeat(1, reps, 1), actions.to(feats.dtype)], -1)

    def forward(self, obs, goals, actions, feats=None):
        x = self._inputs(obs, goals, actions, feats)
        q1 = self.first(x).reshape(self.stack, 1, -1)
        rest = self.rest(repeat_stack(x, self.ensemble - 1)).reshape(self.stack, self.ensemble - 1, -1)
        return torch.cat([q1, rest], 1).float()

    def q1(self, obs, goals, actions, feats=None):
        """Q^1 alone: (S, B) or (S, K*B)."""
        return self.first(self._inputs(obs, goals, actions, feats)).squeeze(-1).float()


def cql_penalty(q_sampled: torch.Tensor, q_data: torch.Tensor) -> torch.Tensor:
    """CQL's conservative term per agent: mean over B of logsumexp over the K sampled actions' Q minus the
    data action's Q. q_sampled (S, E, K, B), q_data (S, E, B) -> (S,) summed over the ensemble."""
    return (torch.logsumexp(q_sampled, dim=2) - q_data).mean(-1).sum(1)


def rectify(q_fn, mu, iters, samples, elites, sigma, generator=None):
    """OMAR's actor rectification around ``mu`` (S, B, a): returns (a_hat, its Q) with a_hat the final
    elite mean where it beats ``mu`` under ``q_fn`` ((S, K*B, a) actions -> (S, K*B) values), else ``mu``."""
    s, b, a = mu.shape
    mean, std = mu, torch.full_like(mu, sigma)
    for _ in range(iters):
        noise = torch.randn((s, samples, b, a), generator=generator, device=mu.device, dtype=mu.dtype)
        cand = (mean.unsqueeze(1) + std.unsqueeze(1) * noise).clamp(-1.0, 1.0)  # (S, K, B, a)
        q = q_fn(cand.reshape(s, samples * b, a)).reshape(s, samples, b)
        top = q.topk(elites, dim=1).indices  # (S, elites, B)
        best = cand.gather(1, top.unsqueeze(-1).expand(s, elites, b, a))
        mean, std = best.mean(1), best.std(1, unbiased=False)
    q_mean, q_mu = q_fn(mean).reshape(s, b), q_fn(mu).reshape(s, b)
    better = (q_mean > q_mu).unsqueeze(-1)
    return torch.where(better, mean, mu), torch.maximum(q_mean, q_mu)


class GCOMAR(Agent):
    Config = GCOMARConfig
    target_pairs = (("critic", "target_critic"),)
    training_only = ("critic", "target_critic")

    def __init__(self, spec, cfg: GCOMARConfig):
        if not 0.0 <= cfg.beta <= 1.0:
            raise ValueError(f"GCOMAR beta must be in [0, 1], got {cfg.beta}")
        if not 1 <= cfg.rect_elites <= cfg.rect_samples:
            raise ValueError(f"GCOMAR needs 1 <= rect_elites <= rect_samples, got {cfg.rect_elites}, {cfg.rect_samples}")
        super().__init__(spec, cfg)
        n = spec.num_agents
        self.critic = TwinCritic(cfg, spec)
        self.target_critic = copy.deepcopy(self.critic).requires_grad_(False)
        self.actor_encoder = GCEncoder(concat=make_encoder(cfg, n, fused_shape(spec.obs_shape)))
        self.actor = StackedMLP(n, self.actor_encoder.out_dim, hidden_sizes(cfg), spec.action_dim, layer_norm=False,
                                final_init_scale=1e-2)

    def policy(self, obs, goals):
        return torch.tanh(self.actor(self.actor_encoder(obs, goals)).float())

    def make_batch(self, s, batch_size):
        batch = goal_transitions(s, batch_size, self.cfg)
        del batch["idxs"]
        return s.augment(batch, ("obs", "next_obs", "goals"), self.cfg.p_aug)

    def critic_loss(self, batch, feats, mu):
        c = self.cfg
        obs, goals, actions = batch["obs"], batch["goals"], batch["actions"]
        s, b, a = actions.shape
        with torch.no_grad():
            next_mu = self.policy(batch["next_obs"], goals)
            next_q = self.target_critic(batch["next_obs"], goals, next_mu).min(1).values  # (S, B)
            target = batch["rewards"] + c.discount * batch["masks"] * next_q
            draws = {"generator": self.rng, "device": actions.device}
            uniform = torch.rand((s, c.cql_samples, b, a), **draws) * 2.0 - 1.0
            noisy = mu.detach().unsqueeze(1) + c.cql_sigma * torch.randn((s, c.cql_samples, b, a), **draws)
            sampled = torch.cat([uniform, noisy.clamp(-1.0, 1.0)], 1)  # (S, 2K, B, a)
        q = self.critic(obs, goals, actions, feats=feats)  # (S, E, B)
        td = (q - target.unsqueeze(1)).square().mean(-1).sum(1)  # (S,)
        k = sampled.shape[1]
        q_sampled = self.critic(obs, goals, sampled.reshape(s, k * b, a), feats=feats).reshape(s, -1, k, b)
        cql = cql_penalty(q_sampled, q)
        loss = (td + c.cql_alpha * cql).sum()
        return loss, {"critic/loss": loss.detach(), "critic/td": td.mean().detach(), "critic/cql": cql.mean().detach(),
                      "critic/q": q.mean().detach()}

    def actor_loss(self, batch, feats, mu):
        c = self.cfg
        frozen = feats.detach()

        def q1(actions):
            return self.critic.q1(batch["obs"], batch["goals"], actions, feats=frozen)

        with torch.no_grad():
            a_hat, _ = rectify(q1, mu.detach(), c.rect_iters, c.rect_samples, c.rect_elites, c.rect_sigma, self.rng)
        self.critic.requires_grad_(False)  # the Q term's gradient reaches only the policy
        try:
            q_pi = q1(mu)
        finally:
            self.critic.requires_grad_(True)
        bc = (mu - a_hat).square().sum(-1)  # (S, B)
        loss = (-(1.0 - c.beta) * q_pi + c.beta * bc).mean(-1).sum()
        return loss, {"actor/loss": loss.detach(), "actor/bc": bc.mean().detach(), "actor/q": q_pi.mean().detach()}

    def losses(self, batch):
        feats = self.critic.encoder(batch["obs"], batch["goals"])
        mu = self.policy(batch["obs"], batch["goals"])
        critic_loss, info = self.critic_loss(batch, feats, mu)
        actor_loss, a_info = self.actor_loss(batch, feats, mu)
        return critic_loss + actor_loss, {**info, **a_info}

    @torch.no_grad()
    def act(self, obs, goals, temperature=0.0, generator=None):
        mu = self.policy(obs, goals)
        if temperature:
            mu = (mu + temperature * torch.randn(mu.shape, generator=generator, device=mu.device)).clamp(-1.0, 1.0)
        return mu
