"""ICRL: independent contrastive RL (supplement §1.2, eqs. 2-5), fully decentralized.

Per agent i (stacked):
  eq. 3  f_i(o, a, g) = phi(o, a)^T psi(g) / sqrt(d), d = 512, an ensemble of two critics.
  eq. 2  J(f_i) = E[ log sigma(f(o, a, g+)) + log(1 - sigma(f(o, a, g-))) ], g+ a geometric future state;
         as in CRL/OGBench the negatives g- are the other samples' goals in the batch (a draw from the
         dataset's state marginal), so the loss is binary cross-entropy on the B x B logit matrix with
         the identity as labels.
  eq. 5  f^V_i(o, g) = phi^V(o)^T psi^V(g) / sqrt(d), the same loss without actions (AWR only).
  eq. 4  AWR (manipulation, alpha = 3): J = E[ exp(alpha (min_e f_e(o, a, g) - f^V(o, g))) log pi(a | o, g) ].
  DDPG+BC (locomotion, Table 6's alpha per dataset type):
         J = -E[ Q(o, mu(o, g), g) ] / stopgrad(E|Q|) - alpha E[ log pi(a | o, g) ],  Q = min_e f_e,
         with the critic's parameters frozen inside this term (its gradient flows only into the actor).
Encoders (OGBench CRL): the critics encode observation and goal apart (phi(s(o), a), psi(e(g)), one state
and one goal encoder per critic, shared by its ensemble); the actor reads the early-fused o ‖ g. Each
critic encodes the batch's observations once: the actor's AWR weights reuse those features.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch.func import functional_call

from .common import Agent, awr_diagnostics, awr_weights, hidden_sizes
from .config import (
    AMOUNT, COUNT, ActorConfig, ActorGoalConfig, EncoderConfig, GoalMixture, MLPConfig, goal_settings, setting,
)
from .encoders import GCEncoder, fused_shape, make_encoder
from .networks import BilinearCritic, GaussianActor, gaussian_log_prob


# OGBench CRL's critic goals: same-trajectory future states at geometric offsets (the positives g+ of eq. 2)
CRLValueGoalConfig = goal_settings("value", GoalMixture(0.0, 1.0, 0.0, True))


@dataclass
class ICRLConfig(ActorGoalConfig, CRLValueGoalConfig, ActorConfig, MLPConfig, EncoderConfig):
    latent_dim: int = setting(512, "width d of the critics' representations phi and psi (eq. 3)", COUNT)
    actor_loss: str = setting("ddpgbc", "ddpgbc (locomotion) or awr (manipulation)")
    alpha: float = setting(0.1, "DDPG+BC: BC coefficient (Table 6 per dataset type); AWR: temperature", AMOUNT)


def contrastive_loss(logits: torch.Tensor) -> torch.Tensor:
    """Eqs. 2/5 on (S, E, B, B) logits: diagonal entries are positives, off-diagonal negatives.
    Returns the per-stack mean binary cross-entropy (S,)."""
    b = logits.shape[-1]
    labels = torch.eye(b, device=logits.device, dtype=logits.dtype).expand_as(logits)
    return F.binary_cross_entropy_with_logits(logits, labels, reduction="none").mean((1, 2, 3))


class ICRL(Agent):
    Config = ICRLConfig
    training_only = ("critic", "value")

    def __init__(self, spec, cfg: ICRLConfig):
        if cfg.actor_loss not in ("ddpgbc", "awr"):
            raise ValueError(f"ICRL actor_loss must be 'ddpgbc' or 'awr', got {cfg.actor_loss!r}")
        super().__init__(spec, cfg)
        n, a, shape = spec.num_agents, spec.action_dim, spec.obs_shape

        def critic(action_dim, ensemble):
            return BilinearCritic(n, action_dim, hidden_sizes(cfg), cfg.latent_dim, ensemble=ensemble,
                                  state_encoder=make_encoder(cfg, n, shape), goal_encoder=make_encoder(cfg, n, shape))

        self.critic = critic(a, 2)
        self.value = critic(0, 1) if cfg.actor_loss == "awr" else None
        self.actor_encoder = GCEncoder(concat=make_encoder(cfg, n, fused_shape(shape)))
        self.actor = GaussianActor(n, self.actor_encoder.out_dim, hidden_sizes(cfg), a, cfg.const_std, cfg.actor_layer_norm)

    def make_batch(self, s, batch_size):
        c = self.cfg
        t = s.transition_idxs(batch_size)
        vg = s.goal_idxs(t, c.value_goals, c.discount)
        ag = s.goal_idxs(t, c.actor_goals, c.discount)
        batch = {"obs": s.local(t), "actions": s.actions(t), "value_goals": s.local(vg), "actor_goals": s.local(ag)}
        return s.augment(batch, ("obs", "value_goals", "actor_goals"), c.p_aug)

    def actor_loss(self, batch, critic_state=None, value_state=None):
        """``critic_state`` / ``value_state``: the critics' (detached) features of the batch's observations,
        when the critic losses computed them already."""
        c = self.cfg
        obs, goals, actions = batch["obs"], batch["actor_goals"], batch["actions"]
        if critic_state is None:
            with torch.no_grad():
                critic_state = self.critic.state_encoder(obs)
                value_state = self.value.state_encoder(obs) if self.value is not None else None
        mean, log_std = self.actor(self.actor_encoder(obs, goals))
        log_prob = gaussian_log_prob(mean, log_std, actions)  # (A, B)
        if c.actor_loss == "awr":
            with torch.no_grad():
                q = self.critic(obs, goals, actions, state=critic_state).min(1).values
                v = self.value(obs, goals, state=value_state)[:, 0]
                w = awr_weights(q - v, c.alpha)
            loss = -(w * log_prob).mean(-1)
            return loss.sum(), {"actor/loss": loss.mean().detach(), "actor/adv": (q - v).mean(),
                                **awr_diagnostics(w, "actor")}
        frozen = {k: p.detach() for k, p in self.critic.named_parameters()}
        q = functional_call(self.critic, frozen, (obs, goals, mean.clamp(-1.0, 1.0), critic_state)).min(1).values
        q_loss = -q.mean(-1) / (q.abs().mean(-1).detach() + 1e-6)
        bc_loss = -c.alpha * log_prob.mean(-1)
        return (q_loss + bc_loss).sum(), {"actor/q_loss": q_loss.mean().detach(), "actor/bc_loss": bc_loss.mean().detach(),
                                          "actor/q": q.mean().detach()}

    def losses(self, batch):
        obs, vg = batch["obs"], batch["value_goals"]
        critic_state = self.critic.state_encoder(obs)
        critic_loss = contrastive_loss(self.critic.logits(obs, vg, batch["actions"], state=critic_state))
        loss = critic_loss.sum()
        info = {"critic/loss": critic_loss.mean().detach()}
        value_state = None
        if self.value is not None:
            value_state = self.value.state_encoder(obs)
            value_loss = contrastive_loss(self.value.logits(obs, vg, state=value_state))
            loss = loss + value_loss.sum()
            info["value/loss"] = value_loss.mean().detach()
            value_state = value_state.detach()
        actor_loss, actor_info = self.actor_loss(batch, critic_state.detach(), value_state)
        info.update(actor_info)
        return loss + actor_loss, info

    @torch.no_grad()
    def act(self, obs, goals, temperature=0.0, generator=None):
        return self.actor.sample(self.actor_encoder(obs, goals), temperature, generator).clamp(-1.0, 1.0)
