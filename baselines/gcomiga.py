"""GCOMIGA: goal-conditioned OMIGA (supplement §1.5, eqs. 10-11), CTDE value decomposition.

Per agent i (stacked): a local Q_i(o_i, a_i, g_i) with a target copy, a local V_i(o_i, g_i) and a policy
pi_i(a_i | o_i, g_i); one mixing network over the global observation o gives weights w(o) >= 0 and a bias b(o):

  eq. 10   Q_tot(o, a, g) = sum_i w_i(o) Q_i(o_i, a_i, g_i) + b(o),   V_tot(o, g) = sum_i w_i(o) V_i(o_i, g_i) + b(o)
  Q loss   L_Q = E[ (Q_tot(o, a, g) - (r + gamma m Vbar_tot(o', g)))^2 ],  Vbar_tot: the target mixer's w, b at o'
           over V_i(o_i', g_i) (no gradient)
  V loss   L_V = E[ sum_i exp(w_i(o) (Qbar_i - V_i) / alpha) + w_i(o) V_i / alpha ]   (OMIGA's implicit local value
           regularization; its minimum has E[exp(w_i (Qbar_i - V_i) / alpha)] = 1, a soft in-sample max; w and
           the target Qbar_i enter without gradient)
  eq. 11   J(pi_i) = E[ exp(w_i(o) / alpha (Qbar_i - V_i)) log pi_i(a_i | o_i, g_i) ]

Goals: one relabeled goal index per sample from IHIQL's value mixture (current 0.2, same-trajectory
geometric future 0.5, random 0.3), so agent i's goal g_i is its own view of the shared goal state and the
reward is the team's r = 1{g = o} - 1; all three losses use that goal (eq. 11's p_mixed).

Choices and where they come from: w = |hypernetwork(o)| (QMIX's absolute-value mixing weights, which OMIGA
keeps); the mixer has one hidden layer of 128 and alpha = 10 (Table 6); Polyak targets for Q and the mixer
with tau = 0.005 (as the other baselines); the V loss's exponent is clipped at 5 and eq. 11's weight capped at
100 (ours, for numerical safety: the supplement states neither; the cap is OGBench's AWR cap). Execution is
decentralized: agent i acts from (o_i, g_i) only.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass

import torch

from .common import Agent, goal_transitions, hidden_sizes
from .config import AMOUNT, COUNT, ActorConfig, EncoderConfig, MLPConfig, TargetConfig, ValueGoalConfig, setting
from .encoders import GCEncoder, fused_shape, make_encoder
from .networks import GaussianActor, StackedMLP


@dataclass
class GCOMIGAConfig(ValueGoalConfig, ActorConfig, TargetConfig, MLPConfig, EncoderConfig):
    alpha: float = setting(10.0, "temperature alpha of the V loss and eq. 11's weights (Table 6: 10)", AMOUNT)
    mix_hidden: int = setting(128, "hidden width of the mixing network (Table 6: 128)", COUNT)
    max_exponent: float = setting(5.0, "clip of the V loss's exponent (ours, for numerical safety)", AMOUNT)
    max_weight: float = setting(100.0, "cap of eq. 11's weight (OGBench's AWR cap)", AMOUNT)


class LocalCritic(torch.nn.Module):
    """f_i(encoder(o_i ‖ g_i) [, a_i]) -> (S, B): Q_i with actions, V_i without."""

    def __init__(self, cfg, spec, action_dim: int):
        super().__init__()
        n = spec.num_agents
        self.encoder = GCEncoder(concat=make_encoder(cfg, n, fused_shape(spec.obs_shape)))
        self.mlp = StackedMLP(n, self.encoder.out_dim + action_dim, hidden_sizes(cfg), 1)

    def forward(self, obs, goals, actions=None):
        x = self.encoder(obs, goals)
        if actions is not None:
            x = torch.cat([x, actions.to(x.dtype)], -1)
        return self.mlp(x).squeeze(-1)


class Mixer(torch.nn.Module):
    """(w(o) >= 0 of shape (N, B), b(o) of shape (B,)) from the global observations o (1, B, *global_shape)."""

    def __init__(self, cfg, spec):
        super().__init__()
        self.encoder = make_encoder(cfg, 1, spec.global_obs_shape)
        self.mlp = StackedMLP(1, self.encoder.out_dim, (cfg.mix_hidden,), spec.num_agents + 1)
        self.num_agents = spec.num_agents

    def forward(self, global_obs):
        out = self.mlp(self.encoder(global_obs))[0].float()  # (B, N + 1)
        return out[:, : self.num_agents].abs().T, out[:, self.num_agents]


def mix(w, b, local_values):
    """sum_i w_i v_i + b for w, v (N, B) and b (B,): eq. 10."""
    return (w * local_values).sum(0) + b


def policy_weights(w, target_q, v, alpha, max_weight):
    """Eq. 11's weight exp(w_i / alpha (Qbar_i - V_i)), capped."""
    return torch.exp(w / alpha * (target_q - v)).clamp(max=max_weight)


def implicit_value_loss(v, target_q, w, alpha, max_exponent):
    """OMIGA's local value objective per agent, (N,): mean_B exp(w (Qbar - V) / alpha) + w V / alpha."""
    z = (w * (target_q - v) / alpha).clamp(max=max_exponent)
    return (torch.exp(z) + w * v / alpha).mean(-1)


class GCOMIGA(Agent):
    Config = GCOMIGAConfig
    target_pairs = (("q", "target_q"), ("mixer", "target_mixer"))
    training_only = ("q", "target_q", "v", "mixer", "target_mixer")

    def __init__(self, spec, cfg: GCOMIGAConfig):
        super().__init__(spec, cfg)
        self.q = LocalCritic(cfg, spec, spec.action_dim)
        self.target_q = copy.deepcopy(self.q).requires_grad_(False)
        self.v = LocalCritic(cfg, spec, 0)
        self.mixer = Mixer(cfg, spec)
        self.target_mixer = copy.deepcopy(self.mixer).requires_grad_(False)
        self.actor_encoder = GCEncoder(concat=make_encoder(cfg, spec.num_agents, fused_shape(spec.obs_shape)))
        self.actor = GaussianActor(spec.num_agents, self.actor_encoder.out_dim, hidden_sizes(cfg), spec.action_dim,
                                   cfg.const_std, cfg.actor_layer_norm)

    def make_batch(self, s, batch_size):
        batch = goal_transitions(s, batch_size, self.cfg)
        t = batch.pop("idxs")
        batch.update(global_obs=s.global_obs(t).unsqueeze(0), global_next_obs=s.global_obs(t + 1).unsqueeze(0))  # (1, B, ...)
        return s.augment(batch, ("obs", "next_obs", "goals", "global_obs", "global_next_obs"), self.cfg.p_aug)

    def q_loss(self, batch, w, b):
        c = self.cfg
        with torch.no_grad():
            next_w, next_b = self.target_mixer(batch["global_next_obs"])
            next_v = mix(next_w, next_b, self.v(batch["next_obs"], batch["goals"]).float())
            target = batch["rewards"] + c.discount * batch["masks"] * next_v
        q_tot = mix(w, b, self.q(batch["obs"], batch["goals"], batch["actions"]).float())
        loss = (q_tot - target).square().mean()
        return loss, {"q/loss": loss.detach(), "q/q_tot": q_tot.mean().detach()}

    def v_loss(self, v, target_q, w):
        c = self.cfg
        loss = implicit_value_loss(v, target_q, w, c.alpha, c.max_exponent).sum()
        return loss, {"v/loss": loss.detach(), "v/mean": v.mean().detach()}

    def actor_loss(self, batch, v, target_q, w):
        c = self.cfg
        with torch.no_grad():
            weights = policy_weights(w, target_q, v, c.alpha, c.max_weight)  # (N, B)
        logp = self.actor.log_prob(self.actor_encoder(batch["obs"], batch["goals"]), batch["actions"])
        loss = -(weights * logp).mean(-1).sum()
        return loss, {"actor/loss": loss.detach(), "actor/weight": weights.mean()}

    def losses(self, batch):
        w, b = self.mixer(batch["global_obs"])
        q_loss, info = self.q_loss(batch, w, b)
        w = w.detach()
        with torch.no_grad():
            target_q = self.target_q(batch["obs"], batch["goals"], batch["actions"]).float()
        v = self.v(batch["obs"], batch["goals"]).float()
        v_loss, v_info = self.v_loss(v, target_q, w)
        actor_loss, a_info = self.actor_loss(batch, v.detach(), target_q, w)
        return q_loss + v_loss + actor_loss, {**info, **v_info, **a_info, "mixer/w": w.mean()}

    @torch.no_grad()
    def act(self, obs, goals, temperature=0.0, generator=None):
        return self.actor.sample(self.actor_encoder(obs, goals), temperature, generator).clamp(-1.0, 1.0)
