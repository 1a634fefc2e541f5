"""GCMBC: goal-conditioned multi-agent behavior cloning (supplement §1.1, eq. 1), fully decentralized.

  eq. 1  J(theta_i) = E_{(o_i, a_i) ~ D, g_i ~ p_traj(. | tau)} [ log pi_i(a_i | o_i, g_i) ]
Goals are future states of the same trajectory (uniform offsets, OGBench GCBC's actor_p_trajgoal = 1).
The actor reads its encoder's features of the early-fused o_i ‖ g_i (pixels: one CNN over both images).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from .common import Agent, hidden_sizes
from .config import ActorConfig, ActorGoalConfig, EncoderConfig, MLPConfig
from .encoders import GCEncoder, fused_shape, make_encoder
from .networks import GaussianActor


@dataclass
class GCMBCConfig(ActorGoalConfig, ActorConfig, MLPConfig, EncoderConfig):
    """The shared settings only (the discount matters only to geometric goal offsets)."""


class GCMBC(Agent):
    Config = GCMBCConfig

    def __init__(self, spec, cfg: GCMBCConfig):
        super().__init__(spec, cfg)
        n = spec.num_agents
        self.actor_encoder = GCEncoder(concat=make_encoder(cfg, n, fused_shape(spec.obs_shape)))
        self.actor = GaussianActor(n, self.actor_encoder.out_dim, hidden_sizes(cfg), spec.action_dim,
                                   cfg.const_std, cfg.actor_layer_norm)

    def make_batch(self, s, batch_size):
        c = self.cfg
        t = s.transition_idxs(batch_size)
        g = s.goal_idxs(t, c.actor_goals, c.discount)
        batch = {"obs": s.local(t), "actions": s.actions(t), "actor_goals": s.local(g)}
        return s.augment(batch, ("obs", "actor_goals"), c.p_aug)

    def losses(self, batch):
        logp = self.actor.log_prob(self.actor_encoder(batch["obs"], batch["actor_goals"]), batch["actions"])  # (A, B)
        loss = -logp.mean(-1).sum()
        return loss, {"actor/loss": loss.detach(), "actor/log_prob": logp.mean().detach()}

    @torch.no_grad()
    def act(self, obs, goals, temperature=0.0, generator=None):
        return self.actor.sample(self.actor_encoder(obs, goals), temperature, generator).clamp(-1.0, 1.0)
