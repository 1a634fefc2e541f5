"""HIQL-CTDE: HIQL with a centralized value and decentralized hierarchical policies (supplement §1.4, eq. 9).

  eq. 9  L_V = E[ L^2_kappa( r(o, g) + gamma * m * Vbar(o', g) - V(o, g) ) ] on the *global* observation o
         and global goal g, V(o, g) = V(o, phi^global(o, g)); same target-network / two-head scheme as IHIQL.
         All agents share the reward r = 1{g = o} - 1, so one centralized value (one set of parameters)
         stands for every agent's V_i: eq. 9 would train N identical copies.
  eqs. 7-8 per agent with advantages from the centralized value:
         A^h = V(o^{t+k}, g) - V(o^t, g),   A^l = V(o^{t+1}, o^{t+k}) - V(o^t, o^{t+k})   (global states),
         pi^h_i(z_i | o_i, g_i) predicts z_i = phi^local_i(o_i^t, o_i^{t+k}),
         pi^l_i(a_i | o_i, phi^local_i(o_i^t, o_i^{t+k})).
         phi^local_i is learned separately from phi^global: through the low-level actor's loss (the only
         objective that sees it), with the high-level target z_i taken without gradient.
Execution is decentralized: agent i's action depends on (o_i, g_i) only.
Pixels: the global observation is every agent's camera image on the channel axis (64x64x6 for two arms), the
view a centralized critic gets when nothing but the agents' own cameras exists; phi^global reads the fused
global o ‖ g (12 channels). Encoders otherwise as in IHIQL.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from .common import hidden_sizes
from .encoders import fused_shape, make_encoder
from .ihiql import IMAGE_KEYS, HIQLAgent, IHIQLConfig, goal_value
from .networks import GoalRep


@dataclass
class HIQLCTDEConfig(IHIQLConfig):
    pass  # Table 6 gives HIQL-CTDE the same hyperparameters as IHIQL


GLOBAL_KEYS = ("g_obs", "g_next_obs", "g_value_goals", "g_low_goals", "g_high_goals", "g_high_targets")


class HIQLCTDE(HIQLAgent):
    """IHIQL's parts (``HIQLAgent``) on a centralized value: eq. 9 is eq. 6's ``value_loss`` on a stack of one
    global value, eqs. 7-8's ``actor_loss`` takes the advantages it gives every agent, and ``act`` runs the
    same decentralized hierarchical policies."""

    Config = HIQLCTDEConfig

    def __init__(self, spec, cfg: HIQLCTDEConfig):
        super().__init__(spec, cfg, goal_value(cfg, 1, spec.global_obs_shape))  # V(o, phi^global(o, g))
        n, r, shape = spec.num_agents, cfg.rep_dim, spec.obs_shape
        self.local_rep = GoalRep(n, hidden_sizes(cfg), r, encoder=make_encoder(cfg, n, fused_shape(shape)))
        self.add_hierarchical_actors()

    def make_batch(self, s, batch_size):
        c = self.cfg
        t = s.transition_idxs(batch_size)
        vg = s.goal_idxs(t, c.value_goals, c.discount)
        rewards, masks = s.reward_mask(t, vg)
        low = s.subgoal_idxs(t, c.subgoal_steps)
        hg, ht = s.high_idxs(t, c.subgoal_steps, c.actor_goals, c.discount)
        g = lambda i: s.global_obs(i).unsqueeze(0)  # (1, B, ...): the global stack of one
        batch = {
            "obs": s.local(t), "actions": s.actions(t), "low_goals": s.local(low),
            "high_goals": s.local(hg), "high_targets": s.local(ht), "rewards": rewards, "masks": masks,
            "g_obs": g(t), "g_next_obs": g(t + 1), "g_value_goals": g(vg),
            "g_low_goals": g(low), "g_high_goals": g(hg), "g_high_targets": g(ht),
        }
        return s.augment(batch, [k for k in IMAGE_KEYS if k in batch] + list(GLOBAL_KEYS), c.p_aug)

    def losses(self, batch):
        g_obs = batch["g_obs"]
        g_state = self.value.state_encoder(g_obs)
        value_loss, info = self.value_loss(self.value, self.target_value, g_obs, batch["g_next_obs"],
                                           batch["g_value_goals"], batch["rewards"], batch["masks"], state=g_state)
        adv_low, adv_high, _, _ = self.advantages(self.value, g_obs, batch["g_next_obs"], batch["g_low_goals"],
                                                  batch["g_high_goals"], batch["g_high_targets"], g_state.detach(),
                                                  with_z=False)  # (1, B): shared by every agent
        obs = batch["obs"]
        low_rep = self.local_rep(obs, batch["low_goals"])  # gradient from the low actor trains phi^local
        with torch.no_grad():
            high_target = self.local_rep(obs, batch["high_targets"])
        actor_loss, actor_info = self.actor_loss(batch, low_rep, high_target, adv_low, adv_high)
        info.update(actor_info)
        return value_loss + actor_loss, info

    def critic_value(self, global_obs, global_goals):
        """V(o, g) of the centralized critic, (B,): for tests and analysis."""
        v, _ = self.value(global_obs.unsqueeze(0), global_goals.unsqueeze(0))
        return v.mean(1)[0]
