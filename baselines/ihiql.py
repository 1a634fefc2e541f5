"""IHIQL: independent hierarchical implicit Q-learning (supplement §1.3, eqs. 6-8), fully decentralized.

Per agent i (all agents computed at once on the stacked axis):
  eq. 6  value   L_V = E[ L^2_kappa( r(o_i, g_i) + gamma * m * Vbar(o_i', g_i) - V(o_i, g_i) ) ],
                 V(o_i, g_i) = V(o_i, phi_i(o_i, g_i)), r = 1{g_i = o_i} - 1, two heads, target net Vbar.
                 As in OGBench/HIQL the expectile weight uses the target net's advantage
                 (r + gamma m min_e Vbar_e(o') - mean_e Vbar_e(o)) and each head regresses its own target.
  eq. 7  high    J = E[ exp(alpha_h (V(o^{t+k}, g) - V(o^t, g))) log pi^h(z^{t+k} | o^t, g) ],
                 z^{t+k} = phi_i(o^t, o^{t+k}) (no gradient into phi from the high actor).
  eq. 8  low     J = E[ exp(alpha_l (V(o^{t+1}, o^{t+k}) - V(o^t, o^{t+k}))) log pi^l(a^t | o^t, z^{t+k}) ];
                 with ``low_actor_rep_grad`` (pixels, as OGBench) its gradient also trains phi and phi's encoder.
Acting: z = normalize(pi^h mean), a = clip(pi^l mean) at temperature 0.
Encoders (OGBench HIQL): V reads a state encoder s^V(o) beside phi(o, g), and phi reads the early-fused
o ‖ g; pi^l reads its own s^l(o) beside phi(o, o^{t+k}); pi^h reads the early-fused o ‖ g. Within a step
each network encodes each image once: s^V's features of o serve the value loss and (detached) the
advantages, and phi's no-gradient pairs (advantages, z^{t+k}) go through in one call.
``HIQLAgent`` holds the value loss, the advantages and the hierarchical actors; HIQL-CTDE inherits them.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass

import torch

from .common import Agent, expectile_loss, hidden_sizes, hierarchical_actor_losses
from .config import (
    AMOUNT, COUNT, PROBABILITY, ActorConfig, EncoderConfig, GoalMixture, MLPConfig, TargetConfig, ValueGoalConfig,
    goal_settings, setting,
)
from .encoders import GCEncoder, fused_shape, make_encoder
from .networks import GaussianActor, GoalValue, length_normalize


# OGBench HIQL's high-level goals: same-trajectory future states at uniform offsets, or random states
HighGoalConfig = goal_settings("actor", GoalMixture(0.0, 1.0, 0.0, False), parts=("p_randomgoal", "geom_sample"))


@dataclass
class IHIQLConfig(HighGoalConfig, ValueGoalConfig, TargetConfig, ActorConfig, MLPConfig, EncoderConfig):
    expectile: float = setting(0.7, "expectile kappa of the value loss (Table 6: 0.7)", PROBABILITY)
    low_alpha: float = setting(3.0, "AWR alpha of the low-level actor (Table 6: 3, 10 on antmaze-explore)", AMOUNT)
    high_alpha: float = setting(3.0, "AWR alpha of the high-level actor (Table 6: 3, 10 on antmaze-explore)", AMOUNT)
    subgoal_steps: int = setting(25, "subgoal horizon k (Table 6: 25 locomotion, 10 manipulation)", COUNT)
    rep_dim: int = setting(10, "width of the goal representation phi(o, g)", COUNT)
    # OGBench's low_actor_rep_grad, which its HIQL runs set for every pixel task and leave off for state
    low_actor_rep_grad: bool = setting(False, "the low actor's loss also trains phi(o, o^{t+k}) and its encoder "
                                       "(the manipulation presets turn it on)")


class HIQLAgent(Agent):
    """What IHIQL and HIQL-CTDE share: a goal value ``value`` with its target ``target_value`` (eq. 6's loss and
    eqs. 7-8's advantages, on whatever stack the value has: one per agent, or one global), and the per-agent
    hierarchical actors (their losses and acting). A subclass passes its value in and then, after any networks
    of its own, calls ``add_hierarchical_actors``; it defines ``make_batch`` and ``losses``."""

    target_pairs = (("value", "target_value"),)
    training_only = ("value", "target_value")

    def __init__(self, spec, cfg: IHIQLConfig, value: GoalValue):
        super().__init__(spec, cfg)
        self.value = value
        self.target_value = copy.deepcopy(value).requires_grad_(False)

    def add_hierarchical_actors(self):
        """HIQL's decentralized policies, per agent: pi^l on [s^l(o), phi] (the subgoal's phi comes from the
        agent's representation) and pi^h on the early-fused o ‖ g, predicting a rep_dim subgoal representation."""
        spec, cfg = self.spec, self.cfg
        n, r, shape = spec.num_agents, cfg.rep_dim, spec.obs_shape
        self.low_encoder = make_encoder(cfg, n, shape)
        self.low_actor = GaussianActor(n, self.low_encoder.out_dim + r, hidden_sizes(cfg), spec.action_dim,
                                       cfg.const_std, cfg.actor_layer_norm)
        self.high_encoder = GCEncoder(concat=make_encoder(cfg, n, fused_shape(shape)))
        self.high_actor = GaussianActor(n, self.high_encoder.out_dim, hidden_sizes(cfg), r, cfg.const_std,
                                        cfg.actor_layer_norm)

    def value_loss(self, value, target_value, obs, next_obs, goals, rewards, masks, state=None):
        """Eq. 6 for stacked values (S, E, B); shared with HIQL-CTDE, whose stack is the one global value.
        ``state``: the online value's state features of ``obs`` when already computed."""
        c, b = self.cfg, obs.shape[1]
        with torch.no_grad():
            vt, _ = target_value(torch.cat([next_obs, obs], 1), torch.cat([goals, goals], 1))
            next_vt, vt_now = vt[..., :b], vt[..., b:]
            adv = rewards + c.discount * masks * next_vt.min(1).values - vt_now.mean(1)  # (S, B)
            q = rewards + c.discount * masks * next_vt  # (S, E, B): each head's own target
        v, _ = value(obs, goals) if state is None else value(obs, goals, state=state)
        loss = expectile_loss(adv.unsqueeze(1), q - v, c.expectile).mean(-1).sum(1)  # (S,)
        return loss.sum(), {"value/loss": loss.mean().detach(), "value/v_mean": v.mean().detach(),
                            "value/v_min": v.min().detach()}

    @torch.no_grad()
    def advantages(self, value, obs, next_obs, low_goals, high_goals, high_targets, obs_state, with_z=True):
        """Eqs. 7-8's TD advantages from no-grad value calls, with ``obs_state`` = the value's (detached)
        state features of ``obs``; also returns phi(o, o^{t+k}) (the low actor's input) and, ``with_z``,
        phi(o, high target) (the high actor's target z^{t+k}; else None)."""
        b = obs.shape[1]
        next_state, target_state = value.state_encoder(torch.cat([next_obs, high_targets], 1)).split(b, 1)
        pairs_o, pairs_g = [obs, next_obs, obs, high_targets], [low_goals, low_goals, high_goals, high_goals]
        if with_z:
            pairs_o, pairs_g = pairs_o + [obs], pairs_g + [high_targets]
        rep = value.goal_rep(torch.cat(pairs_o, 1), torch.cat(pairs_g, 1))
        state = torch.cat([obs_state, next_state, obs_state, target_state], 1)
        v_lo, nv_lo, v_hi, nv_hi = value.head_values(state, rep[:, : 4 * b]).mean(1).split(b, -1)
        return nv_lo - v_lo, nv_hi - v_hi, rep[:, :b], rep[:, 4 * b:] if with_z else None

    def actor_loss(self, batch, low_rep, high_target, adv_low, adv_high):
        """Eqs. 7-8 for the per-agent hierarchical actors, given phi(o, o^{t+k}), the target z and the advantages."""
        c, obs = self.cfg, batch["obs"]
        return hierarchical_actor_losses(
            self.low_actor, self.high_actor, torch.cat([self.low_encoder(obs), low_rep], -1),
            self.high_encoder(obs, batch["high_goals"]), high_target, batch["actions"],
            adv_low, adv_high, c.low_alpha, c.high_alpha)

    @torch.no_grad()
    def act(self, obs, goals, temperature=0.0, generator=None):
        z = length_normalize(self.high_actor.sample(self.high_encoder(obs, goals), temperature, generator))
        return self.low_actor.sample(torch.cat([self.low_encoder(obs), z], -1), temperature, generator).clamp(-1.0, 1.0)


class IHIQL(HIQLAgent):
    Config = IHIQLConfig

    def __init__(self, spec, cfg: IHIQLConfig):
        super().__init__(spec, cfg, goal_value(cfg, spec.num_agents, spec.obs_shape))
        self.add_hierarchical_actors()

    def make_batch(self, s, batch_size):
        c = self.cfg
        t = s.transition_idxs(batch_size)
        value_goal = s.goal_idxs(t, c.value_goals, c.discount)
        rewards, masks = s.reward_mask(t, value_goal)
        high_goal, high_target = s.high_idxs(t, c.subgoal_steps, c.actor_goals, c.discount)
        batch = {
            "obs": s.local(t), "next_obs": s.local(t + 1), "actions": s.actions(t),
            "value_goals": s.local(value_goal), "rewards": rewards, "masks": masks,
            "low_goals": s.local(s.subgoal_idxs(t, c.subgoal_steps)),
            "high_goals": s.local(high_goal), "high_targets": s.local(high_target),
        }
        return s.augment(batch, IMAGE_KEYS, c.p_aug)

    def losses(self, batch):
        obs, next_obs = batch["obs"], batch["next_obs"]
        obs_state = self.value.state_encoder(obs)
        value_loss, info = self.value_loss(self.value, self.target_value, obs, next_obs, batch["value_goals"],
                                           batch["rewards"], batch["masks"], state=obs_state)
        adv_low, adv_high, low_rep, high_target = self.advantages(
            self.value, obs, next_obs, batch["low_goals"], batch["high_goals"], batch["high_targets"], obs_state.detach())
        if self.cfg.low_actor_rep_grad:  # the same phi(o, o^{t+k}), now with the low actor's gradient
            low_rep = self.value.goal_rep(obs, batch["low_goals"])
        actor_loss, actor_info = self.actor_loss(batch, low_rep, high_target, adv_low, adv_high)
        info.update(actor_info)
        return value_loss + actor_loss, info


IMAGE_KEYS = ("obs", "next_obs", "value_goals", "low_goals", "high_goals", "high_targets")


def goal_value(cfg, stack, shape):
    """V(s^V(o), phi(o, g)) with the config's encoders for inputs of ``shape``: IHIQL's per-agent value,
    HIQL-CTDE's global one."""
    return GoalValue(stack, hidden_sizes(cfg), cfg.rep_dim, ensemble=2,
                     state_encoder=make_encoder(cfg, stack, shape),
                     rep_encoder=make_encoder(cfg, stack, fused_shape(shape)))
