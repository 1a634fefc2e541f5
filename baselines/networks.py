"""Shared networks. Every module holds the parameters of S "stacked" copies (agents, or agents x ensemble
members) and runs them as one batched matmul: inputs are (S, B, in), outputs (S, B, out). No Python loop
over agents ever runs in a training step.

Conventions follow OGBench's reference agents: Dense -> GELU -> LayerNorm blocks, Xavier-uniform init,
small final-layer init for actor means, length-normalized goal representations, constant-std Gaussians.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn


def _xavier_(w: torch.Tensor, scale: float = 1.0) -> torch.Tensor:
    # variance_scaling(scale, fan_avg, uniform) per stacked copy; w is (S, in, out)
    fan_in, fan_out = w.shape[-2], w.shape[-1]
    limit = math.sqrt(3.0 * scale / ((fan_in + fan_out) / 2))
    with torch.no_grad():
        return w.uniform_(-limit, limit)


class StackedLinear(nn.Module):
    """S independent linear layers applied as one ``baddbmm``: (S, B, in) -> (S, B, out)."""

    def __init__(self, stack: int, in_dim: int, out_dim: int, init_scale: float = 1.0):
        super().__init__()
        self.weight = nn.Parameter(_xavier_(torch.empty(stack, in_dim, out_dim), init_scale))
        self.bias = nn.Parameter(torch.zeros(stack, 1, out_dim))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return stacked_affine(x, self.weight, self.bias)


NARROW_OUT = 32  # outputs at most this wide are computed transposed (see stacked_affine)


def stacked_affine(x: torch.Tensor, weight: torch.Tensor, bias: torch.Tensor) -> torch.Tensor:
    """``bias + x @ weight`` for stacks x (S, B, in), weight (S, in, out), bias (S, 1, out).

    Narrow outputs (value heads: 1, goal representations: 10, actions) are computed as
    ``(bias^T + weight^T @ x^T)^T``: MKL's batched GEMM with a 1-10 column output runs 2x slower than the
    same product with the long B axis as its column dimension. Same products and sums per output; the
    result is a transposed view (S, B, out).

    Under bfloat16 autocast (``Agent.precision == "bf16"``) narrow outputs stay float32: they are cheap, and
    values, goal representations and action means need more than bfloat16's 8 significant bits."""
    if weight.shape[-1] <= NARROW_OUT:
        if torch.is_autocast_enabled(x.device.type):
            with torch.autocast(x.device.type, enabled=False):
                return stacked_affine(x.float(), weight.float(), bias.float())
        return torch.baddbmm(bias.transpose(1, 2), weight.transpose(1, 2), x.transpose(1, 2)).transpose(1, 2)
    return torch.baddbmm(bias, x, weight)


class StackedLayerNorm(nn.Module):
    def __init__(self, stack: int, dim: int, eps: float = 1e-6):
        super().__init__()
        self.weight = nn.Parameter(torch.ones(stack, 1, dim))
        self.bias = nn.Parameter(torch.zeros(stack, 1, dim))
        self.eps = eps

    def forward(self, x):
        return torch.addcmul(self.bias, F.layer_norm(x, x.shape[-1:], eps=self.eps), self.weight)


class StackedMLP(nn.Module):
    """S MLPs in parallel: [Linear -> GELU -> LayerNorm] per hidden layer, then a linear output layer
    (``out_dim=None``: no output layer, the last hidden layer is the output)."""

    def __init__(self, stack, in_dim, hidden_dims, out_dim, layer_norm=True, final_init_scale=1.0):
        super().__init__()
        layers, d = [], in_dim
        for h in hidden_dims:
            layers += [StackedLinear(stack, d, h), nn.GELU()]
            if layer_norm:
                layers.append(StackedLayerNorm(stack, h))
            d = h
        if out_dim is not None:
            layers.append(StackedLinear(stack, d, out_dim, init_scale=final_init_scale))
        self.net = nn.Sequential(*layers)
        self.stack, self.in_dim, self.out_dim = stack, in_dim, out_dim
        # plain tuples (not registered twice): ((linear, layer norm or None) per block, output linear or None)
        step = 3 if layer_norm else 2
        self._plan = (tuple((layers[j], layers[j + 2] if layer_norm else None)
                            for j in range(0, len(hidden_dims) * step, step)),
                      layers[-1] if out_dim is not None else None)

    def forward(self, x):
        """Same function as ``self.net(x)``, with each LayerNorm's per-member affine folded into the next
        linear layer: ``(n * g + beta) @ W + b = n @ (g^T * W) + (beta @ W + b)``. The fold costs weight-sized
        work instead of an activation-sized pass forward and three backward (the affine's multiply, its
        gradient and the gamma reduction), which matters on CPU where the (S, B, 512) activations leave
        the caches."""
        blocks, out = self._plan
        h, affine = x, None
        for lin, ln in blocks:
            h = F.gelu(_folded_linear(lin, affine, h))
            if ln is not None:
                h, affine = F.layer_norm(h, h.shape[-1:], eps=ln.eps), (ln.weight, ln.bias)
        if out is not None:
            return _folded_linear(out, affine, h)
        return h if affine is None else torch.addcmul(affine[1], h, affine[0])


def _folded_linear(lin: StackedLinear, affine, h):
    """``lin(h * g + beta)`` for a pending LayerNorm affine ``(g, beta)`` of shape (S, 1, in), without
    materializing the affine output."""
    if affine is None:
        return stacked_affine(h, lin.weight, lin.bias)
    g, beta = affine
    return stacked_affine(h, g.transpose(1, 2) * lin.weight, torch.baddbmm(lin.bias, beta, lin.weight))


def repeat_stack(x: torch.Tensor, times: int) -> torch.Tensor:
    """(A, B, d) -> (A * times, B, d): feed the same agent input to its ``times`` ensemble members."""
    a, b, d = x.shape
    return x.unsqueeze(1).expand(a, times, b, d).reshape(a * times, b, d)


def length_normalize(z: torch.Tensor) -> torch.Tensor:
    """Project onto the sphere of radius sqrt(dim), as HIQL does for goal representations."""
    return z / (z.norm(dim=-1, keepdim=True) + 1e-6) * math.sqrt(z.shape[-1])


class GaussianActor(nn.Module):
    """Per-agent diagonal Gaussian over actions (or subgoal representations), no tanh squashing.

    ``const_std=True`` fixes std = 1 (OGBench's default for offline GCRL); otherwise a learned,
    state-independent log-std per agent and action dimension.
    """

    def __init__(self, stack, in_dim, hidden_dims, action_dim, const_std=True, layer_norm=False,
                 log_std_min=-5.0, log_std_max=2.0):
        super().__init__()
        # OGBench's actors use no LayerNorm by default (its value networks do); configurable per algorithm.
        self.trunk = StackedMLP(stack, in_dim, hidden_dims, None, layer_norm=layer_norm)
        self.mean = StackedLinear(stack, hidden_dims[-1], action_dim, init_scale=1e-2)
        self.const_std = const_std
        self.log_std = None if const_std else nn.Parameter(torch.zeros(stack, 1, action_dim))
        self.log_std_min, self.log_std_max = log_std_min, log_std_max

    def forward(self, x) -> tuple[torch.Tensor, torch.Tensor]:
        """Returns (mean, log_std), both broadcastable to (S, B, action_dim)."""
        mean = self.mean(self.trunk(x))
        if self.const_std:
            log_std = torch.zeros((), device=x.device, dtype=x.dtype)
        else:
            log_std = self.log_std.clamp(self.log_std_min, self.log_std_max)
        return mean, log_std

    def log_prob(self, x, target) -> torch.Tensor:
        """log N(target | mean(x), std) summed over the last dim: (S, B)."""
        mean, log_std = self(x)
        return gaussian_log_prob(mean, log_std, target)

    def sample(self, x, temperature: float = 0.0, generator=None) -> torch.Tensor:
        mean, log_std = self(x)
        if temperature == 0.0:
            return mean
        noise = torch.randn(mean.shape, generator=generator, device=mean.device, dtype=mean.dtype)
        return mean + temperature * log_std.exp() * noise


def gaussian_log_prob(mean, log_std, target):
    z = (target - mean) * torch.exp(-log_std)
    return (-0.5 * z.square() - log_std - 0.5 * math.log(2 * math.pi)).sum(-1)


def fuse(obs: torch.Tensor, goals: torch.Tensor) -> torch.Tensor:
    """Early fusion of an observation and its goal: concatenation on the last axis, which is the feature
    axis of a state vector and the channel axis of an (H, W, C) image."""
    return torch.cat([obs, goals], -1)


class GoalRep(nn.Module):
    """phi(o, g) = normalize(MLP(encoder(o ‖ g))): HIQL's subgoal representation, length-normalized to ``rep_dim``.

    ``encoder`` (from ``encoders.make_encoder``) reads the early-fused pair: for state vectors the raw ``[o, g]``."""

    def __init__(self, stack, hidden_dims, rep_dim, *, encoder, layer_norm=True):
        super().__init__()
        self.encoder = encoder
        self.mlp = StackedMLP(stack, self.encoder.out_dim, hidden_dims, rep_dim, layer_norm=layer_norm)

    def forward(self, obs, goals):
        return length_normalize(self.mlp(self.encoder(fuse(obs, goals))))


class GoalValue(nn.Module):
    """V(s(o), phi(o, g)) with an ensemble of ``ensemble`` heads sharing one goal representation.

    ``state_encoder`` s (of o) and ``rep_encoder`` (of the fused o ‖ g, for the goal representation) come from
    the algorithm's config. ``forward`` returns values (S, E, B) and the representation (S, B, rep_dim),
    so callers can reuse it; ``state`` passes features ``s(o)`` computed earlier in the step.
    """

    def __init__(self, stack, hidden_dims, rep_dim, *, state_encoder, rep_encoder, ensemble=2, layer_norm=True):
        super().__init__()
        self.state_encoder = state_encoder
        self.goal_rep = GoalRep(stack, hidden_dims, rep_dim, encoder=rep_encoder, layer_norm=layer_norm)
        self.heads = StackedMLP(stack * ensemble, self.state_encoder.out_dim + rep_dim, hidden_dims, 1,
                                layer_norm=layer_norm)
        self.stack, self.ensemble = stack, ensemble

    def head_values(self, state, rep):
        """The ensemble's values (S, E, B) for state features (S, B, f) and representations (S, B, rep_dim)."""
        v = self.heads(repeat_stack(torch.cat([state, rep], -1), self.ensemble))
        return v.reshape(self.stack, self.ensemble, -1)

    def forward(self, obs, goals, state=None):
        rep = self.goal_rep(obs, goals)
        state = self.state_encoder(obs) if state is None else state
        return self.head_values(state, rep), rep


class BilinearCritic(nn.Module):
    """Contrastive critic f(o, [a], g) = phi(s(o), a)^T psi(e(g)) / sqrt(d), an ensemble per agent (CRL, eq. 3).

    The state encoder s and goal encoder e are shared by the ensemble's members, as in OGBench's CRL;
    observation and goal are encoded apart. ``phi_psi`` returns phi and psi (S, E, B, d); ``logits`` all
    B x B pairs (S, E, B, B); ``state`` passes ``s(o)`` computed earlier.
    """

    def __init__(self, stack, action_dim, hidden_dims, latent_dim, *, state_encoder, goal_encoder, ensemble=2,
                 layer_norm=True):
        super().__init__()
        self.state_encoder, self.goal_encoder = state_encoder, goal_encoder
        self.phi = StackedMLP(stack * ensemble, self.state_encoder.out_dim + action_dim, hidden_dims, latent_dim,
                              layer_norm=layer_norm)
        self.psi = StackedMLP(stack * ensemble, self.goal_encoder.out_dim, hidden_dims, latent_dim, layer_norm=layer_norm)
        self.stack, self.ensemble, self.latent_dim = stack, ensemble, latent_dim

    def phi_psi(self, obs, goals, actions=None, state=None):
        state = self.state_encoder(obs) if state is None else state
        x = state if actions is None else torch.cat([state, actions.to(state.dtype)], -1)
        phi = self.phi(repeat_stack(x, self.ensemble))
        psi = self.psi(repeat_stack(self.goal_encoder(goals), self.ensemble))
        shape = (self.stack, self.ensemble, phi.shape[1], self.latent_dim)
        return phi.reshape(shape), psi.reshape(shape)

    def forward(self, obs, goals, actions=None, state=None):
        """Matched pairs: f for each sample, (S, E, B)."""
        phi, psi = self.phi_psi(obs, goals, actions, state)
        return (phi.float() * psi.float()).sum(-1) / math.sqrt(self.latent_dim)

    def logits(self, obs, goals, actions=None, state=None):
        phi, psi = self.phi_psi(obs, goals, actions, state)
        with torch.autocast(phi.device.type, enabled=False):  # float32 logits also under bf16 autocast
            return phi.float() @ psi.float().transpose(-1, -2) / math.sqrt(self.latent_dim)
