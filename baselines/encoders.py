"""Observation encoders, handed to every network that reads an observation or a goal (OGBench's
``utils/encoders.py``): a registry of encoder modules (``ENCODERS``, chosen by the config's ``encoder``: the
state-vector ``mlp`` input and the ``impala_small`` CNN), ``make_encoder``, which builds the config's kind, and
``GCEncoder``, which joins a state, a goal and a concat encoder into one feature vector.

Inputs are stacked over agents: state vectors (S, B, d) float, or images (S, B, H, W, C) uint8 that become
floats only inside the encoder, on the training device. Early fusion of an observation and its goal is a
concatenation on the last axis: the channel axis of an image, the feature axis of a vector, so ``fuse``
serves both and ``encoder=mlp`` reproduces the state-vector networks exactly.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn

from .networks import StackedLayerNorm, StackedLinear, fuse


def fused_shape(shape: tuple) -> tuple:
    """Shape of ``fuse(obs, goal)`` for observations of ``shape``."""
    return tuple(shape[:-1]) + (2 * shape[-1],)


class VectorInput(nn.Module):
    """The ``mlp`` encoder: the MLPs read a state vector (S, B, ..., d) as it is, so its ``out_dim`` is d.

    It takes the image encoders' ``out_dim`` and ``layer_norm`` settings, so that every registered encoder is
    built alike, and ignores them: a vector has no features to compress. With ``normalize`` (the config's
    ``state_norm``) it z-scores each of the S stacks' d inputs by the training data's per-dimension mean and
    std, held as buffers (so a checkpoint carries them) that ``fit_state_norm`` fills before training."""

    def __init__(self, stack: int, shape: tuple, out_dim: int | None = None, layer_norm: bool = False,
                 normalize: bool = False):
        super().__init__()
        if len(shape) != 1:
            raise ValueError(f"encoder 'mlp' reads state vectors, got observations of shape {tuple(shape)}; "
                             "use --set encoder=impala_small for images")
        self.out_dim = int(shape[0])
        self.normalize = normalize
        if normalize:
            self.register_buffer("mean", torch.zeros(stack, self.out_dim))
            self.register_buffer("std", torch.ones(stack, self.out_dim))

    def forward(self, x):
        if not self.normalize:
            return x
        view = (self.mean.shape[0],) + (1,) * (x.ndim - 2) + (self.out_dim,)
        return (x - self.mean.view(view)) / self.std.view(view)


# A dimension that barely moves in the data (a fixed object's orientation, a padded slot) is divided by this
# instead of its own std, so a millimetre of simulator noise at evaluation does not become many units.
STATE_STD_FLOOR = 0.01


def fit_state_norm(agent: nn.Module, local_obs: torch.Tensor, global_obs: torch.Tensor | None):
    """Fill every normalizing ``VectorInput`` of ``agent`` from the training data: local observations (A, T, d)
    and global ones (T, D) or None. An input reads one of four things, told apart by its stack and width: each
    agent's vector (A, d), an agent's vector fused with its goal (A, 2d; a goal is the same vector at the goal
    state, so it takes the same statistics), the global vector (1, D) or the global one fused (1, 2D)."""
    stats = {}
    for x in (local_obs, None if global_obs is None else global_obs[None]):
        if x is not None:
            x = x.double()
            mean, std = x.mean(1), x.std(1, correction=0).clamp_min(STATE_STD_FLOOR)
            stats[(x.shape[0], x.shape[-1])] = (mean, std)
            stats[(x.shape[0], 2 * x.shape[-1])] = (mean.repeat(1, 2), std.repeat(1, 2))
    for module in agent.modules():
        if isinstance(module, VectorInput) and module.normalize:
            key = tuple(module.mean.shape)
            if key not in stats:
                raise ValueError(f"state_norm: an input of {key[0]} x {key[1]} values matches none of the data's "
                                 f"vectors ({', '.join(f'{a} x {b}' for a, b in stats)})")
            module.mean.copy_(stats[key][0]), module.std.copy_(stats[key][1])


def _xavier_conv_(conv: nn.Conv2d) -> nn.Conv2d:
    """Xavier-uniform weights and zero biases, as flax's ``xavier_uniform`` convs in OGBench's IMPALA stacks.

    The fans are one group's (one agent's): torch's ``xavier_uniform_`` would count every group's output
    channels in fan_out and give stacked encoders a smaller init than a single one."""
    out_per_group, in_per_group, kh, kw = conv.weight.shape
    fan_in, fan_out = in_per_group * kh * kw, out_per_group // conv.groups * kh * kw
    limit = math.sqrt(6.0 / (fan_in + fan_out))
    with torch.no_grad():
        conv.weight.uniform_(-limit, limit)
        conv.bias.zero_()
    return conv


class _GroupedResBlock(nn.Module):
    def __init__(self, groups, channels):
        super().__init__()
        c = groups * channels
        self.conv0 = _xavier_conv_(nn.Conv2d(c, c, 3, padding=1, groups=groups))
        self.conv1 = _xavier_conv_(nn.Conv2d(c, c, 3, padding=1, groups=groups))

    def forward(self, x):
        return x + self.conv1(F.relu(self.conv0(F.relu(x))))


class ImpalaEncoder(nn.Module):
    """IMPALA CNN per agent: per stage conv 3x3 -> max-pool 3x3/2 -> residual blocks; then ReLU, a dense layer
    and GELU (OGBench's ``impala_small``: stages 16/32/32, one block each, 512 units, Xavier-uniform convs with
    zero biases, no LayerNorm). ``layer_norm=True`` adds a LayerNorm on the output features: the encoder of
    runs made before 2026-12-18 (``encoder_layer_norm``), which OGBench's ``impala_small`` does not have.

    Input (S, B, H, W, C) uint8 (or float in [0, 255]); output (S, B, out_dim). The S stacked copies are the
    groups of grouped convolutions: independent parameters, one kernel call. The input is laid out
    channels-last (B, H, W, S*C), which is how the images arrive, and oneDNN's convolutions run faster on it.
    """

    def __init__(self, stack: int, shape: tuple = (64, 64, 3), out_dim: int = 512, stage_channels=(16, 32, 32),
                 blocks: int = 1, layer_norm: bool = False):
        super().__init__()
        if len(shape) != 3:
            raise ValueError(f"encoder 'impala_small' reads (H, W, C) images, got observations of shape {tuple(shape)}; "
                             "use --set encoder=mlp for state vectors")
        h, w, c = shape
        self.stack = stack
        layers = []
        for ch in stage_channels:
            layers += [_xavier_conv_(nn.Conv2d(stack * c, stack * ch, 3, padding=1, groups=stack)),
                       nn.MaxPool2d(3, 2, padding=1)]
            layers += [_GroupedResBlock(stack, ch) for _ in range(blocks)]
            c, h, w = ch, (h + 1) // 2, (w + 1) // 2
        self.convs = nn.Sequential(*layers).to(memory_format=torch.channels_last)
        self.flat_dim = c * h * w
        self.dense = StackedLinear(stack, self.flat_dim, out_dim)
        self.norm = StackedLayerNorm(stack, out_dim) if layer_norm else nn.Identity()
        self.out_dim = out_dim

    def forward(self, images):
        s, b, h, w, c = images.shape
        # (S, B, H, W, C) -> (B, H, W, S*C), read as an NCHW tensor in channels-last memory: one copy, which
        # also turns uint8 into float on the device the images already are on
        x = images.permute(1, 2, 3, 0, 4).reshape(b, h, w, s * c).to(torch.float32).mul_(1.0 / 255.0)
        x = F.relu(self.convs(x.permute(0, 3, 1, 2)))  # (B, S*C', h', w')
        x = x.reshape(b, s, -1, x.shape[-2] * x.shape[-1]).transpose(0, 1).reshape(s, b, -1)  # (S, B, C' h' w')
        return self.norm(F.gelu(self.dense(x)))


ENCODERS = {"mlp": VectorInput, "impala_small": ImpalaEncoder}


def make_encoder(cfg, stack: int, shape: tuple) -> nn.Module:
    """A fresh encoder of ``cfg.encoder``'s kind (with ``cfg.encoder_dim`` outputs and ``cfg.encoder_layer_norm``,
    the fields of ``EncoderConfig``) for ``stack`` copies of inputs of ``shape``; it has an ``out_dim`` attribute."""
    if cfg.encoder not in ENCODERS:
        raise ValueError(f"unknown encoder {cfg.encoder!r}; choose one of {', '.join(ENCODERS)}")
    extra = {}
    if cfg.state_norm:
        if cfg.encoder != "mlp":
            raise ValueError(f"state_norm z-scores state vectors; encoder {cfg.encoder!r} reads images, which it "
                             "scales itself: leave state_norm off")
        extra["normalize"] = True
    return ENCODERS[cfg.encoder](stack, tuple(shape), out_dim=cfg.encoder_dim, layer_norm=cfg.encoder_layer_norm,
                                 **extra)


class GCEncoder(nn.Module):
    """Goal-conditioned encoder: the concatenation of whichever of ``state(o)``, ``goal(g)`` and
    ``concat(fuse(o, g))`` it was given (OGBench's ``GCEncoder``)."""

    def __init__(self, state: nn.Module | None = None, goal: nn.Module | None = None, concat: nn.Module | None = None):
        super().__init__()
        if state is None and goal is None and concat is None:
            raise ValueError("GCEncoder needs at least one of state, goal, concat")
        self.state, self.goal, self.concat = state, goal, concat
        self.out_dim = sum(e.out_dim for e in (state, goal, concat) if e is not None)

    def forward(self, obs, goals=None):
        feats = []
        if self.state is not None:
            feats.append(self.state(obs))
        if self.goal is not None:
            feats.append(self.goal(goals))
        if self.concat is not None:
            feats.append(self.concat(fuse(obs, goals)))
        return feats[0] if len(feats) == 1 else torch.cat(feats, -1)
