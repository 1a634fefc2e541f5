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
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch.func import functional_call

from .common import Agent, awr_weights, hidden
from .networks import BilinearCritic, GaussianActor, gaussian_log_prob


@dataclass
class ICRLConfig:
    lr: float = 3e-4
    hidden: int = 512
    layers: int = 3
    latent_dim: int = 512
    discount: float = 0.99
    actor_loss: str = "ddpgbc"  # "ddpgbc" (locomotion) or "awr" (manipulation)
    alpha: float = 0.1  # DDPG+BC: BC coefficient; AWR: temperature
    const_std: bool = True
    actor_layer_norm: bool = False
    value_p_curgoal: float = 0.0
    value_p_trajgoal: float = 1.0
    value_p_randomgoal: float = 0.0
    value_geom_sample: bool = True
    actor_p_curgoal: float = 0.0
    actor_p_trajgoal: float = 1.0
    actor_p_randomgoal: float = 0.0
    actor_geom_sample: bool = False


def contrastive_loss(logits: torch.Tensor) -> torch.Tensor:
    """Eqs. 2/5 on (S, E, B, B) logits: diagonal entries are positives, off-diagonal negatives.
    Returns the per-stack mean binary cross-entropy (S,)."""
    b = logits.shape[-1]
    labels = torch.eye(b, device=logits.device, dtype=logits.dtype).expand_as(logits)
    return F.binary_cross_entropy_with_logits(logits, labels, reduction="none").mean((1, 2, 3))


class ICRL(Agent):
    Config = ICRLConfig

    def __init__(self, spec, cfg: ICRLConfig):
        if cfg.actor_loss not in ("ddpgbc", "awr"):
            raise ValueError(f"ICRL actor_loss must be 'ddpgbc' or 'awr', got {cfg.actor_loss!r}")
        super().__init__(spec, cfg)
        n, d, a = spec.num_agents, spec.obs_dim, spec.action_dim
        self.critic = BilinearCritic(n, d, a, hidden(cfg), cfg.latent_dim, ensemble=2)
        self.value = BilinearCritic(n, d, 0, hidden(cfg), cfg.latent_dim, ensemble=1) if cfg.actor_loss == "awr" else None
        self.actor = GaussianActor(n, 2 * d, hidden(cfg), a, cfg.const_std, cfg.actor_layer_norm)

    def sample(self, s, batch_size):
        c = self.cfg
        t = s.transition_idxs(batch_size)
        vg = s.goal_idxs(t, c.value_p_curgoal, c.value_p_trajgoal, c.value_p_randomgoal, c.value_geom_sample, c.discount)
        ag = s.goal_idxs(t, c.actor_p_curgoal, c.actor_p_trajgoal, c.actor_p_randomgoal, c.actor_geom_sample, c.discount)
        return {"obs": s.local(t), "actions": s.actions(t), "value_goals": s.local(vg), "actor_goals": s.local(ag)}

    def actor_loss(self, batch):
        c = self.cfg
        obs, goals, actions = batch["obs"], batch["actor_goals"], batch["actions"]
        x = torch.cat([obs, goals], -1)
        mean, log_std = self.actor(x)
        log_prob = gaussian_log_prob(mean, log_std, actions)  # (A, B)
        if c.actor_loss == "awr":
            with torch.no_grad():
                q = self.critic(obs, goals, actions).min(1).values
                v = self.value(obs, goals)[:, 0]
                w = awr_weights(q - v, c.alpha)
            loss = -(w * log_prob).mean(-1)
            return loss.sum(), {"actor/loss": loss.mean().detach(), "actor/adv": (q - v).mean()}
        frozen = {k: p.detach() for k, p in self.critic.named_parameters()}
        q = functional_call(self.critic, frozen, (obs, goals, mean.clamp(-1.0, 1.0))).min(1).values  # (A, B)
        q_loss = -q.mean(-1) / (q.abs().mean(-1).detach() + 1e-6)
        bc_loss = -c.alpha * log_prob.mean(-1)
        return (q_loss + bc_loss).sum(), {"actor/q_loss": q_loss.mean().detach(), "actor/bc_loss": bc_loss.mean().detach(),
                                          "actor/q": q.mean().detach()}

    def losses(self, batch):
        obs, vg = batch["obs"], batch["value_goals"]
        critic_loss = contrastive_loss(self.critic.logits(obs, vg, batch["actions"]))
        loss = critic_loss.sum()
        info = {"critic/loss": critic_loss.mean().detach()}
        if self.value is not None:
            value_loss = contrastive_loss(self.value.logits(obs, vg))
            loss = loss + value_loss.sum()
            info["value/loss"] = value_loss.mean().detach()
        actor_loss, actor_info = self.actor_loss(batch)
        info.update(actor_info)
        return loss + actor_loss, info

    @torch.no_grad()
    def act(self, obs, goals, temperature=0.0, generator=None):
        return self.actor.sample(torch.cat([obs, goals], -1), temperature, generator).clamp(-1.0, 1.0)
