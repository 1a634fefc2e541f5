"""DP: Diffusion Policy (Chi et al., 2023), the imitation baseline of Table 7, one policy per agent.

Agent i denoises a chunk of its own actions, A_t = (a_{t-1}, ..., a_{t+H-2}) with horizon H = 16 starting
n_obs_steps - 1 = 1 step back, conditioned on its last two camera frames and, by default, its goal image:

  L(theta_i) = E_{k ~ U{0..K-1}, eps ~ N(0, I)} || eps - eps_theta_i(sqrt(abar_k) A_t + sqrt(1 - abar_k) eps, k, c_i) ||^2
  c_i = [f_i(o_{t-1}), f_i(o_t), f_i(g_i)]      (f_i: the agent's image encoder; g_i left out when plain)

The noising is diffusers' ``DDPMScheduler`` (K = 100, ``squaredcos_cap_v2``, epsilon prediction); sampling
runs diffusers' ``DDIMScheduler`` for ``inference_steps`` (10) steps from Gaussian noise. Actions are
normalized to [-1, 1] per dimension from the dataset's range. eps_theta is the DP paper's conditional 1-D
temporal U-Net, written here: residual blocks Conv1d -> GroupNorm -> Mish whose condition [step embedding,
c_i] sets a per-channel scale and bias (FiLM), strided-conv down- and transposed-conv up-sampling.

Goals are future frames of the same trajectory (uniform, as GCMBC's actor goals), so the policy can be
given the evaluator's sequential goals; ``goal_conditioned = False`` is the authors' plain DP. Evaluation
uses the EMA weights (DP's schedule: power 0.75, at most 0.9999) and executes actions n_obs_steps - 1 ..
n_obs_steps + n_action_steps - 2 of each sampled chunk (8 of 16) before planning again; the history and
the action queue live in ``eval.policies.ChunkedPolicy``. Optimizer: AdamW, lr 1e-4, linear warm-up then
cosine decay over the run (DP's image defaults).

Both agents' networks run as one: every convolution is grouped by agent (channels agent-major, GroupNorm
groups never straddle two agents), so agent i's output depends only on its own images and actions.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass
from functools import partial

import torch
import torch.nn.functional as F
from torch import nn

from .common import Agent
from .config import AMOUNT, COUNT, COUNT_OR_ZERO, POSITIVE, PROBABILITY, EncoderConfig, setting
from .encoders import make_encoder
from .networks import StackedLinear


@dataclass
class DPConfig(EncoderConfig):
    """Diffusion Policy's image defaults (its own, not Table 6's)."""

    lr: float = setting(1e-4, "AdamW learning rate (DP's)", POSITIVE)
    weight_decay: float = setting(1e-6, "AdamW weight decay", AMOUNT)
    betas: tuple = setting((0.95, 0.999), "AdamW betas", PROBABILITY, items=float, length=2)
    lr_warmup_steps: int = setting(500, "linear warm-up steps before the cosine decay", COUNT_OR_ZERO)
    horizon: int = setting(16, "actions per denoised chunk H (a multiple of 2^(levels - 1))", COUNT)
    n_obs_steps: int = setting(2, "camera frames the policy is conditioned on", COUNT)
    n_action_steps: int = setting(8, "actions of each chunk executed before planning again", COUNT)
    down_dims: tuple = setting((256, 512, 1024), "U-Net channels per level (multiples of n_groups)", COUNT, items=int)
    kernel_size: int = setting(5, "the U-Net's Conv1d kernel size", COUNT)
    n_groups: int = setting(8, "GroupNorm groups per agent", COUNT)
    step_embed_dim: int = setting(128, "width of the diffusion-step embedding", COUNT)
    num_train_timesteps: int = setting(100, "DDPM noising steps K", COUNT)
    inference_steps: int = setting(10, "DDIM sampling steps at acting (at most num_train_timesteps)", COUNT)
    ema_power: float = setting(0.75, "power of the EMA weights' decay schedule", PROBABILITY)
    ema_max_decay: float = setting(0.9999, "cap of the EMA decay", PROBABILITY)
    goal_conditioned: bool = setting(True, "condition on the goal image (false: the authors' plain DP)")

    def __post_init__(self):  # the settings that must fit together, checked where the config is made
        check_config(self)


def check_config(cfg: DPConfig):
    levels = len(cfg.down_dims)
    if levels < 1 or any(int(d) <= 0 or int(d) % cfg.n_groups for d in cfg.down_dims):
        raise ValueError(f"dp down_dims must be positive multiples of n_groups={cfg.n_groups}, got {list(cfg.down_dims)}")
    if cfg.horizon <= 0 or cfg.horizon % 2 ** (levels - 1):
        raise ValueError(f"dp horizon {cfg.horizon} must be a positive multiple of 2^{levels - 1} "
                         f"(the U-Net halves it {levels - 1} times)")
    if cfg.n_obs_steps < 1 or cfg.n_action_steps < 1 or cfg.n_obs_steps - 1 + cfg.n_action_steps > cfg.horizon:
        raise ValueError(f"dp needs n_obs_steps >= 1, n_action_steps >= 1 and n_obs_steps - 1 + n_action_steps <= "
                         f"horizon, got {cfg.n_obs_steps}, {cfg.n_action_steps}, {cfg.horizon}")
    if not 1 <= cfg.inference_steps <= cfg.num_train_timesteps:
        raise ValueError(f"dp inference_steps must be in 1..num_train_timesteps={cfg.num_train_timesteps}, "
                         f"got {cfg.inference_steps}")


def ema_decay(step: int, power: float = 0.75, max_decay: float = 0.9999) -> float:
    """DP's EMA decay at the ``step``-th update (0-based): 0 for the first two, then 1 - (1 + step)^-power, capped."""
    step = step - 1
    if step <= 0:
        return 0.0
    return min(max_decay, 1.0 - (1.0 + step) ** -power)


def cosine_with_warmup(step: int, warmup: int, total: int | None) -> float:
    """Learning-rate factor: linear warm-up over ``warmup`` steps, then a half cosine to 0 at ``total``."""
    if step < warmup:
        return step / max(1, warmup)
    if not total or total <= warmup:
        return 1.0
    progress = min(1.0, (step - warmup) / (total - warmup))
    return 0.5 * (1.0 + math.cos(math.pi * progress))


def sinusoidal_embedding(k: torch.Tensor, dim: int) -> torch.Tensor:
    """(S, B) diffusion steps -> (S, B, dim): sines and cosines of k at geometric frequencies 1 .. 1/10^4."""
    half = dim // 2
    freqs = torch.exp(torch.arange(half, device=k.device) * (-math.log(10000.0) / (half - 1)))
    angles = k.float()[..., None] * freqs
    return torch.cat([angles.sin(), angles.cos()], -1)


def _channels(x: torch.Tensor) -> torch.Tensor:
    """(S, B, C) per-agent vectors -> (B, S*C, 1): agent-major channels, broadcast over time."""
    return x.transpose(0, 1).reshape(x.shape[1], -1, 1)


def _cat_channels(x: torch.Tensor, y: torch.Tensor, stack: int) -> torch.Tensor:
    """Concatenate (B, S*C1, T) and (B, S*C2, T) per agent, so each agent's channels stay one block."""
    b, _, t = x.shape
    return torch.cat([x.reshape(b, stack, -1, t), y.reshape(b, stack, -1, t)], 2).reshape(b, -1, t)


def mish(x: torch.Tensor) -> torch.Tensor:
    """Mish, x tanh(softplus x). On the CPU torch's fused kernel is not vectorized: measured at 512 x 32 x 16,
    forward 1.9 ms against 0.7 ms for these three vectorized ops, forward + backward 3.4 against 2.1 ms
    (Intel Xeon, one thread); equal to 1e-6. A GPU keeps the fused kernel (not measured there)."""
    return F.mish(x) if x.is_cuda else x * torch.tanh(F.softplus(x))


class Mish(nn.Module):
    def forward(self, x):
        return mish(x)


class ConvBlock(nn.Module):
    """Conv1d -> GroupNorm -> Mish for ``stack`` agents at once."""

    def __init__(self, stack, c_in, c_out, kernel, n_groups):
        super().__init__()
        self.conv = nn.Conv1d(stack * c_in, stack * c_out, kernel, padding=kernel // 2, groups=stack)
        self.norm = nn.GroupNorm(stack * n_groups, stack * c_out)

    def forward(self, x):
        return mish(self.norm(self.conv(x)))


class FiLMResBlock(nn.Module):
    """Two conv blocks; between them the condition scales and shifts every channel; a 1x1 conv on the skip
    where the width changes."""

    def __init__(self, stack, c_in, c_out, cond_dim, kernel, n_groups):
        super().__init__()
        self.block0 = ConvBlock(stack, c_in, c_out, kernel, n_groups)
        self.block1 = ConvBlock(stack, c_out, c_out, kernel, n_groups)
        self.film = StackedLinear(stack, cond_dim, 2 * c_out)
        self.skip = nn.Conv1d(stack * c_in, stack * c_out, 1, groups=stack) if c_in != c_out else nn.Identity()

    def forward(self, x, cond):  # x (B, S*c_in, T), cond (S, B, cond_dim)
        scale, bias = self.film(mish(cond)).chunk(2, -1)
        h = self.block0(x) * _channels(scale) + _channels(bias)
        return self.block1(h) + self.skip(x)


class ConditionalUnet1D(nn.Module):
    """eps_theta for ``stack`` agents: (S, B, H, a) noisy chunks, (S, B) steps, (S, B, cond) -> (S, B, H, a)."""

    def __init__(self, stack, action_dim, cond_dim, down_dims=(256, 512, 1024), kernel=5, n_groups=8,
                 step_embed_dim=128):
        super().__init__()
        self.stack, self.step_embed_dim = stack, step_embed_dim
        self.step_mlp = nn.Sequential(StackedLinear(stack, step_embed_dim, 4 * step_embed_dim), Mish(),
                                      StackedLinear(stack, 4 * step_embed_dim, step_embed_dim))
        block = partial(FiLMResBlock, stack, cond_dim=step_embed_dim + cond_dim, kernel=kernel, n_groups=n_groups)
        dims = [action_dim, *down_dims]
        levels = list(zip(dims[:-1], dims[1:]))
        self.down = nn.ModuleList()
        for i, (c_in, c_out) in enumerate(levels):
            last = i == len(levels) - 1
            shrink = nn.Identity() if last else nn.Conv1d(stack * c_out, stack * c_out, 3, 2, 1, groups=stack)
            self.down.append(nn.ModuleList([block(c_in, c_out), block(c_out, c_out), shrink]))
        self.mid = nn.ModuleList([block(dims[-1], dims[-1]), block(dims[-1], dims[-1])])
        self.up = nn.ModuleList()
        for c_in, c_out in reversed(levels[1:]):  # the skip from the first (full-length) level is not used, as in DP
            grow = nn.ConvTranspose1d(stack * c_in, stack * c_in, 4, 2, 1, groups=stack)
            self.up.append(nn.ModuleList([block(2 * c_out, c_in), block(c_in, c_in), grow]))
        self.final = nn.Sequential(ConvBlock(stack, down_dims[0], down_dims[0], kernel, n_groups),
                                   nn.Conv1d(stack * down_dims[0], stack * action_dim, 1, groups=stack))

    def forward(self, sample, k, cond):
        s, b, h, a = sample.shape
        x = sample.permute(1, 0, 3, 2).reshape(b, s * a, h)
        c = torch.cat([self.step_mlp(sinusoidal_embedding(k, self.step_embed_dim)), cond], -1)
        skips = []
        for res0, res1, shrink in self.down:
            x = res1(res0(x, c), c)
            skips.append(x)
            x = shrink(x)
        for res in self.mid:
            x = res(x, c)
        for res0, res1, grow in self.up:
            x = grow(res1(res0(_cat_channels(x, skips.pop(), s), c), c))
        return self.final(x).reshape(b, s, a, h).permute(1, 0, 3, 2)


class ChunkDenoiser(nn.Module):
    """The encoder and the U-Net: what the EMA copy averages."""

    def __init__(self, encoder, unet):
        super().__init__()
        self.encoder, self.unet = encoder, unet

    def condition(self, obs, goals=None):
        """c = [f(o_{t-n+1}), ..., f(o_t), f(g)]: obs (S, B, n, *shape), goals (S, B, *shape) or None -> (S, B, cond).
        Frames and goals go through the encoder in one pass."""
        s, b, n = obs.shape[:3]
        images = obs.reshape(s, b * n, *obs.shape[3:])
        if goals is not None:
            images = torch.cat([images, goals], 1)
        feats = self.encoder(images)
        cond = feats[:, : b * n].reshape(s, b, -1)
        return cond if goals is None else torch.cat([cond, feats[:, b * n:]], -1)


class DP(Agent):
    Config = DPConfig
    export_pairs = (("ema", "model"),)  # an export keeps the EMA weights; the online ones are loaded from them

    def __init__(self, spec, cfg: DPConfig):
        super().__init__(spec, cfg)
        # diffusers takes seconds to import (and pulls in huggingface_hub): only DP needs it
        from diffusers.schedulers import DDIMScheduler, DDPMScheduler

        n, a = spec.num_agents, spec.action_dim
        encoder = make_encoder(cfg, n, spec.obs_shape)
        cond_dim = encoder.out_dim * (cfg.n_obs_steps + int(cfg.goal_conditioned))
        unet = ConditionalUnet1D(n, a, cond_dim, tuple(cfg.down_dims), cfg.kernel_size, cfg.n_groups, cfg.step_embed_dim)
        self.model = ChunkDenoiser(encoder, unet)
        self.ema = copy.deepcopy(self.model).requires_grad_(False)
        self.register_buffer("action_low", -torch.ones(n, 1, 1, a))
        self.register_buffer("action_high", torch.ones(n, 1, 1, a))
        self.register_buffer("updates", torch.zeros((), dtype=torch.long))
        self.noise_scheduler = DDPMScheduler(num_train_timesteps=cfg.num_train_timesteps, beta_schedule="squaredcos_cap_v2",
                                             clip_sample=True, prediction_type="epsilon")
        self.sampling_scheduler = DDIMScheduler.from_config(self.noise_scheduler.config)
        self.sampling_scheduler.set_timesteps(cfg.inference_steps)
        self.total_steps = None

    # --- data ---------------------------------------------------------------------------------------

    def prepare(self, sampler, total_steps):
        """Action range from the dataset (per agent and dimension) and the run's length for the lr schedule."""
        acts = sampler.local_actions  # (A, T, a)
        low, high = acts.amin(1), acts.amax(1)
        flat = (high - low) < 1e-6  # constant (or padding) dimensions map to 0 instead of dividing by 0
        self.action_low.copy_(torch.where(flat, low - 1.0, low)[:, None, None])
        self.action_high.copy_(torch.where(flat, low + 1.0, high)[:, None, None])
        self.total_steps = total_steps

    def normalize(self, actions):
        return (actions - self.action_low) / (self.action_high - self.action_low) * 2.0 - 1.0

    def unnormalize(self, x):
        return (x + 1.0) * 0.5 * (self.action_high - self.action_low) + self.action_low

    def make_batch(self, s, batch_size):
        c = self.cfg
        t = s.transition_idxs(batch_size)
        before = c.n_obs_steps - 1
        batch = {"obs": s.local(s.window_idxs(t, before, c.n_obs_steps)),  # (A, B, n, H, W, C)
                 "actions": s.actions(s.window_idxs(t, before, c.horizon))}  # (A, B, horizon, a)
        keys = ("obs",)
        if c.goal_conditioned:
            batch["goals"] = s.local(s.future_idxs(t, geom=False, discount=0.0))
            keys += ("goals",)
        return s.augment(batch, keys, c.p_aug)

    # --- training -----------------------------------------------------------------------------------

    def make_optimizer(self, params, fused):
        c = self.cfg
        return torch.optim.AdamW(params, lr=c.lr, betas=tuple(c.betas), weight_decay=c.weight_decay, fused=fused)

    def losses(self, batch):
        x0 = self.normalize(batch["actions"])
        s, b = x0.shape[:2]
        noise = torch.randn(x0.shape, generator=self.rng, device=x0.device, dtype=x0.dtype)
        k = torch.randint(0, self.cfg.num_train_timesteps, (s, b), generator=self.rng, device=x0.device)
        noisy = self.noise_scheduler.add_noise(x0.flatten(0, 1), noise.flatten(0, 1), k.flatten()).view_as(x0)
        cond = self.model.condition(batch["obs"], batch.get("goals"))
        eps = self.model.unet(noisy, k, cond).float()
        loss = (eps - noise).square().mean((1, 2, 3)).sum()
        return loss, {"dp/loss": loss.detach()}

    def update(self, batch):
        factor = cosine_with_warmup(int(self.updates), self.cfg.lr_warmup_steps, self.total_steps)
        for group in self.optimizer.param_groups:
            group["lr"] = self.cfg.lr * factor
        info = super().update(batch)
        self.update_ema(int(self.updates))
        self.updates += 1
        return {**info, "dp/lr": torch.tensor(self.cfg.lr * factor)}

    @torch.no_grad()
    def update_ema(self, step: int):
        d = ema_decay(step, self.cfg.ema_power, self.cfg.ema_max_decay)
        torch._foreach_lerp_(list(self.ema.parameters()), list(self.model.parameters()), 1.0 - d)

    # --- acting -------------------------------------------------------------------------------------

    @torch.no_grad()
    def predict_action(self, obs, goals=None, generator=None, noise=None):
        """Actions to execute now and in the next ``n_action_steps - 1`` steps: obs (A, K, n_obs_steps, *shape)
        (the last frames, oldest first), goals (A, K, *shape) -> (A, K, n_action_steps, action_dim). The
        denoising starts from ``noise`` (A, K, horizon, action_dim) if given, else from ``generator``'s."""
        c = self.cfg
        cond = self.ema.condition(obs, goals if c.goal_conditioned else None)
        s, k = obs.shape[:2]
        x = noise if noise is not None else torch.randn((s, k, c.horizon, self.spec.action_dim), generator=generator,
                                                        device=cond.device)
        steps = torch.empty((s, k), dtype=torch.long, device=cond.device)
        for t in self.sampling_scheduler.timesteps:
            eps = self.ema.unet(x, steps.fill_(int(t)), cond).float()
            x = self.sampling_scheduler.step(eps, t, x).prev_sample
        start = c.n_obs_steps - 1
        return self.unnormalize(x[:, :, start:start + c.n_action_steps]).clamp(-1.0, 1.0)

    @torch.no_grad()
    def act(self, obs, goals, temperature=0.0, generator=None):
        """The first action of a chunk planned from ``obs`` (A, K, *shape) as every history frame (no memory;
        the evaluator uses ``predict_action`` with the real history)."""
        history = obs.unsqueeze(2).expand(-1, -1, self.cfg.n_obs_steps, *obs.shape[2:])
        return self.predict_action(history, goals, generator)[:, :, 0]
