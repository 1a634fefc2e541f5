"""IHIQL: independent hierarchical implicit Q-learning (supplement §1.3, eqs. 6-8), fully decentralized.

Per agent i (all agents computed at once on the stacked axis):
  eq. 6  value   L_V = E[ L^2_kappa( r(o_i, g_i) + gamma * m * Vbar(o_i', g_i) - V(o_i, g_i) ) ],
                 V(o_i, g_i) = V(o_i, phi_i(o_i, g_i)), r = 1{g_i = o_i} - 1, two heads, target net Vbar.
                 As in OGBench/HIQL the expectile weight uses the target net's advantage
                 (r + gamma m min_e Vbar_e(o') - mean_e Vbar_e(o)) and each head regresses its own target.
  eq. 7  high    J = E[ exp(alpha_h (V(o^{t+k}, g) - V(o^t, g))) log pi^h(z^{t+k} | o^t, g) ],
                 z^{t+k} = phi_i(o^t, o^{t+k}) (no gradient into phi from the actors).
  eq. 8  low     J = E[ exp(alpha_l (V(o^{t+1}, o^{t+k}) - V(o^t, o^{t+k}))) log pi^l(a^t | o^t, z^{t+k}) ].
Acting: z = normalize(pi^h mean), a = clip(pi^l mean) at temperature 0.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass

import torch

from .common import Agent, expectile_loss, hidden, hierarchical_actor_losses
from .networks import GaussianActor, GoalValue, length_normalize


@dataclass
class IHIQLConfig:
    lr: float = 3e-4
    hidden: int = 512  # Table 6
    layers: int = 3
    discount: float = 0.99
    tau: float = 0.005  # target smoothing
    expectile: float = 0.7  # kappa
    low_alpha: float = 3.0  # Table 6: 3.0 (10.0 for antmaze-explore)
    high_alpha: float = 3.0
    subgoal_steps: int = 25  # k: 25 locomotion, 10 manipulation
    rep_dim: int = 10
    const_std: bool = True
    actor_layer_norm: bool = False  # OGBench actors have none; value and goal-rep MLPs do
    # goal mixtures (OGBench HIQL)
    value_p_curgoal: float = 0.2
    value_p_trajgoal: float = 0.5
    value_p_randomgoal: float = 0.3
    value_geom_sample: bool = True
    actor_p_randomgoal: float = 0.0  # high-level goals: same-trajectory future, uniform offsets
    actor_geom_sample: bool = False


class IHIQL(Agent):
    Config = IHIQLConfig
    target_pairs = (("value", "target_value"),)

    def __init__(self, spec, cfg: IHIQLConfig):
        super().__init__(spec, cfg)
        n, d, r = spec.num_agents, spec.obs_dim, cfg.rep_dim
        self.value = GoalValue(n, d, hidden(cfg), r, ensemble=2)
        self.target_value = copy.deepcopy(self.value).requires_grad_(False)
        self.low_actor = GaussianActor(n, d + r, hidden(cfg), spec.action_dim, cfg.const_std, cfg.actor_layer_norm)
        self.high_actor = GaussianActor(n, 2 * d, hidden(cfg), r, cfg.const_std, cfg.actor_layer_norm)

    def sample(self, s, batch_size):
        c = self.cfg
        t = s.transition_idxs(batch_size)
        value_goal = s.goal_idxs(t, c.value_p_curgoal, c.value_p_trajgoal, c.value_p_randomgoal,
                                 c.value_geom_sample, c.discount)
        rewards, masks = s.reward_mask(t, value_goal)
        high_goal, high_target = s.high_idxs(t, c.subgoal_steps, c.actor_p_randomgoal, c.actor_geom_sample, c.discount)
        return {
            "obs": s.local(t), "next_obs": s.local(t + 1), "actions": s.actions(t),
            "value_goals": s.local(value_goal), "rewards": rewards, "masks": masks,
            "low_goals": s.local(s.subgoal_idxs(t, c.subgoal_steps)),
            "high_goals": s.local(high_goal), "high_targets": s.local(high_target),
        }

    def value_loss(self, value, target_value, obs, next_obs, goals, rewards, masks):
        """Eq. 6 for stacked values (S, E, B); shared with HIQL-CTDE, whose stack is the one global value."""
        c, b = self.cfg, obs.shape[1]
        with torch.no_grad():
            vt, _ = target_value(torch.cat([next_obs, obs], 1), torch.cat([goals, goals], 1))
            next_vt, vt_now = vt[..., :b], vt[..., b:]
            adv = rewards + c.discount * masks * next_vt.min(1).values - vt_now.mean(1)  # (S, B)
            q = rewards + c.discount * masks * next_vt  # (S, E, B): each head's own target
        v, _ = value(obs, goals)
        loss = expectile_loss(adv.unsqueeze(1), q - v, c.expectile).mean(-1).sum(1)  # (S,)
        return loss.sum(), {"value/loss": loss.mean().detach(), "value/v_mean": v.mean().detach()}

    @torch.no_grad()
    def advantages(self, value, obs, next_obs, low_goals, high_goals, high_targets):
        """Eqs. 7-8's TD advantages from one batched no-grad value call; also returns phi(o, o^{t+k})."""
        b = obs.shape[1]
        v, rep = value(torch.cat([obs, next_obs, obs, high_targets], 1),
                       torch.cat([low_goals, low_goals, high_goals, high_goals], 1))
        v_lo, nv_lo, v_hi, nv_hi = v.mean(1).split(b, -1)
        return nv_lo - v_lo, nv_hi - v_hi, rep[:, :b]

    def losses(self, batch):
        c = self.cfg
        obs, next_obs = batch["obs"], batch["next_obs"]
        value_loss, info = self.value_loss(self.value, self.target_value, obs, next_obs,
                                           batch["value_goals"], batch["rewards"], batch["masks"])
        adv_low, adv_high, low_rep = self.advantages(self.value, obs, next_obs, batch["low_goals"],
                                                     batch["high_goals"], batch["high_targets"])
        with torch.no_grad():
            high_target = self.value.goal_rep(obs, batch["high_targets"])  # z^{t+k}
        actor_loss, actor_info = hierarchical_actor_losses(
            self.low_actor, self.high_actor, obs, low_rep, batch["high_goals"], high_target, batch["actions"],
            adv_low, adv_high, c.low_alpha, c.high_alpha)
        info.update(actor_info)
        return value_loss + actor_loss, info

    @torch.no_grad()
    def act(self, obs, goals, temperature=0.0, generator=None):
        z = length_normalize(self.high_actor.sample(torch.cat([obs, goals], -1), temperature, generator))
        return self.low_actor.sample(torch.cat([obs, z], -1), temperature, generator).clamp(-1.0, 1.0)
