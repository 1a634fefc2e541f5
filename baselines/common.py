"""What every algorithm shares: the problem spec, the agent base class (one Adam over all parameters, fused
where torch supports it), target-network updates and the loss primitives the equations name."""

from __future__ import annotations

from contextlib import nullcontext
from dataclasses import dataclass

import torch
from torch import nn

from .networks import gaussian_log_prob


@dataclass(frozen=True)
class Spec:
    """Sizes of one multi-agent problem (local dims padded to the widest agent).

    ``obs_shape`` is one agent's observation: ``(obs_dim,)`` for state vectors, ``(H, W, C)`` for images;
    ``global_obs_shape`` the CTDE critic's (for images: every agent's camera on the channel axis)."""

    num_agents: int
    obs_dim: int
    action_dim: int
    global_obs_dim: int
    obs_shape: tuple | None = None
    global_obs_shape: tuple | None = None

    def __post_init__(self):  # runs saved before pixels had no shapes: they were vectors
        object.__setattr__(self, "obs_shape", tuple(self.obs_shape or (self.obs_dim,)))
        object.__setattr__(self, "global_obs_shape", tuple(self.global_obs_shape or (self.global_obs_dim,)))

    @classmethod
    def from_sampler(cls, s):
        return cls(s.num_agents, s.obs_dim, s.action_dim, s.global_obs_dim, s.obs_shape, s.global_obs_shape)

    @property
    def pixels(self) -> bool:
        return len(self.obs_shape) == 3


def goal_transitions(s, batch_size: int, cfg) -> dict:
    """A batch of transitions (o, o', a) with one goal index per sample from ``cfg``'s value mixture, each
    agent's goal its own view of it, and the team reward and mask of that goal."""
    t = s.transition_idxs(batch_size)
    g = s.goal_idxs(t, cfg.value_goals, cfg.discount)
    rewards, masks = s.reward_mask(t, g)
    return {"obs": s.local(t), "next_obs": s.local(t + 1), "actions": s.actions(t), "goals": s.local(g),
            "rewards": rewards, "masks": masks, "idxs": t}


def expectile_loss(adv: torch.Tensor, diff: torch.Tensor, expectile: float) -> torch.Tensor:
    """L^2_tau: asymmetric squared error; the weight tau applies where the advantage is >= 0."""
    weight = torch.where(adv >= 0, expectile, 1.0 - expectile)
    return weight * diff.square()


AWR_MAX_WEIGHT = 100.0


def awr_weights(adv: torch.Tensor, alpha: float, max_weight: float = AWR_MAX_WEIGHT) -> torch.Tensor:
    """exp(alpha * A), capped at 100 as in OGBench so one large advantage cannot dominate a batch."""
    return torch.exp(alpha * adv).clamp(max=max_weight)


@torch.no_grad()
def awr_diagnostics(weights: torch.Tensor, prefix: str, max_weight: float = AWR_MAX_WEIGHT) -> dict:
    """How much of a batch an AWR loss learns from, averaged over the stacked agents (weights (S, B)):
    the effective sample size (sum w)^2 / (B sum w^2), 1 for equal weights and 1/B for one dominant weight,
    and the fraction of weights at the cap."""
    ess = weights.sum(-1).square() / (weights.shape[-1] * weights.square().sum(-1))
    return {f"{prefix}/ess": ess.mean(), f"{prefix}/at_cap": (weights >= max_weight).float().mean()}


def hierarchical_actor_losses(low_actor, high_actor, low_input, high_input, high_target, actions,
                              adv_low, adv_high, low_alpha, high_alpha):
    """AWR losses of HIQL's low-level (eq. 8) and high-level (eq. 7) policies, summed over agents.

    ``low_input`` = [s^l(o), phi(o, o^{t+k})] and ``high_input`` = the high actor's encoding of (o, g).
    Besides the losses it reports each level's AWR diagnostics and the high actor's squared error to its
    target z (summed over the rep dims, averaged over the batch): whether the subgoals it proposes are the
    ones the data reaches."""
    low_w, high_w = awr_weights(adv_low, low_alpha), awr_weights(adv_high, high_alpha)
    low_loss = -(low_w * low_actor.log_prob(low_input, actions)).mean(-1).sum()  # log_prob: (A, B)
    high_mean, high_log_std = high_actor(high_input)
    high_loss = -(high_w * gaussian_log_prob(high_mean, high_log_std, high_target)).mean(-1).sum()
    info = {"low_actor/loss": low_loss.detach(), "high_actor/loss": high_loss.detach(),
            "low_actor/adv": adv_low.mean(), "high_actor/adv": adv_high.mean(),
            "high_actor/mse": (high_mean.detach().float() - high_target).square().sum(-1).mean(),
            **awr_diagnostics(low_w, "low_actor"), **awr_diagnostics(high_w, "high_actor")}
    return low_loss + high_loss, info


def hidden_sizes(cfg) -> tuple[int, ...]:
    """The hidden layers' widths of the config's MLPs: ``cfg.layers`` layers of ``cfg.hidden`` units."""
    return (cfg.hidden,) * cfg.layers


class Agent(nn.Module):
    """Base class: subclasses build networks in ``__init__``, then define ``make_batch``, ``losses`` and ``act``.

    ``update`` runs one gradient step over all agents at once (their losses are summed; parameters are
    disjoint per agent, so each agent's gradient is that of its own loss).

    ``precision = "bf16"`` runs the losses under bfloat16 autocast: the hidden-layer matmuls take bfloat16
    inputs (on CPUs with AVX512-BF16, and on GPUs, about twice the fp32 GEMM rate) while the parameters, the
    Adam state, the narrow output layers (values, goal representations, action means; see
    ``networks.stacked_affine``), contrastive logits and the loss arithmetic stay float32.
    """

    Config: type = None
    target_pairs: tuple[tuple[str, str], ...] = ()  # (online module, target module) names, Polyak-averaged
    precision: str = "fp32"
    rng: torch.Generator | None = None  # the training step's own draws (DP's noise, GCOMAR's CQL samples)

    # modules acting never reads (values, critics, their targets): an export leaves them out, and an exported
    # agent keeps their initialization; it acts like the run, but cannot continue its training
    training_only: tuple[str, ...] = ()

    @property
    def left_out_of_export(self) -> tuple[str, ...]:
        """State-dict prefixes an export does not hold: each dropped copy and every training-only module."""
        return tuple(d + "." for _, d in self.export_pairs) + tuple(m + "." for m in self.training_only)

    @property
    def export_pairs(self) -> tuple[tuple[str, str], ...]:
        """(kept, dropped) module names: an export leaves out each dropped module, which loads as a copy of
        its kept one. Default: keep the online networks, drop their targets."""
        return self.target_pairs

    def __init__(self, spec: Spec, config):
        super().__init__()
        self.spec, self.cfg = spec, config

    def configure_optimizer(self):
        params = [p for p in self.parameters() if p.requires_grad]
        fused = params[0].device.type in ("cpu", "cuda")  # fused Adam for the parameters' own device type
        self.optimizer = self.make_optimizer(params, fused)
        return self.optimizer

    def seed_rng(self, seed: int) -> torch.Generator:
        """The generator every random draw of a training step takes, on the agent's device. A checkpoint holds
        its state, so a resumed run continues the same draws on a GPU too, where torch's CPU RNG state (the
        checkpoint's ``torch_rng``) says nothing about CUDA's default generator."""
        self.rng = torch.Generator(device=next(self.parameters()).device)
        self.rng.manual_seed(seed)
        return self.rng

    def make_optimizer(self, params, fused: bool):
        return torch.optim.Adam(params, lr=self.cfg.lr, fused=fused)

    def prepare(self, sampler, total_steps: int):
        """Called once the dataset is known, before training or resuming (e.g. DP's action normalizer)."""

    def make_batch(self, sampler, batch_size: int) -> dict:
        """One training batch drawn from ``sampler`` (a ``GoalSampler``): the tensors ``losses`` reads."""
        raise NotImplementedError

    def losses(self, batch: dict) -> tuple[torch.Tensor, dict]:
        raise NotImplementedError

    @torch.no_grad()
    def act(self, obs, goals, temperature: float = 0.0, generator=None) -> torch.Tensor:
        raise NotImplementedError

    def autocast(self):
        """The context the losses run in: bfloat16 autocast for ``precision == "bf16"``, else nothing."""
        if self.precision == "bf16":
            return torch.autocast(next(self.parameters()).device.type, dtype=torch.bfloat16)
        return nullcontext()

    def update(self, batch: dict) -> dict:
        return self.gradient_step(self.losses, batch)

    def gradient_step(self, losses, batch: dict) -> dict:
        """One Adam step on ``losses(batch)``'s loss, then the targets' update; ``losses`` is ``self.losses`` or
        a compiled copy of it (``baselines.compiled``)."""
        with self.autocast():
            loss, info = losses(batch)
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        self.optimizer.step()
        if self.target_pairs:
            self.update_targets()
        return info

    @torch.no_grad()
    def update_targets(self):
        for online, target in self.target_pairs:
            tp = list(getattr(self, target).parameters())
            op = list(getattr(self, online).parameters())
            torch._foreach_lerp_(tp, op, self.cfg.tau)  # target <- (1 - tau) target + tau online
