"""Soft Actor-Critic for the directional ant expert (one file, CleanRL-style).

Task: ogbench's ``online-ant-v0`` + ``GymXYWrapper`` (see ``directional.py``); reward = displacement along
the commanded direction / dt, i.e. speed in m/s, so rewards are O(1) for the automatic entropy tuning.

Outputs in ``out_dir``: ``checkpoint.pt`` (everything needed to resume: networks, optimizers, alpha, step
count, RNG states; the replay buffer is rebuilt), ``policy.pt`` (latest policy only), ``best_policy.pt``
(best deterministic eval speed), ``log.csv``. Every file is written atomically.
"""

from __future__ import annotations

import csv
import dataclasses
import pickle
import random
import signal
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F

from mango_core.io import atomic_path

from ..ogbench_seeding import global_numpy_state, seed_global_numpy, set_global_numpy_state
from tqdm import tqdm

from .directional import DT, evaluate_speed, make_direction_env
from .learned_dribbler import DRIBBLE_OBS_DIM, evaluate_dribble, make_dribble_env
from .policy import ACT_DIM, OBS_DIM, Actor, NumpyPolicy, load_actor, policy_payload

LOG_FIELDS = [
    "step", "episodes", "train_speed", "eval_speed", "eval_falls", "q_loss", "actor_loss", "alpha", "entropy",
    "updates_per_s", "wall_s",
]


@dataclass
class SACConfig:
    total_steps: int = 1_000_000
    learning_starts: int = 5_000  # uniform random actions before the first update
    batch_size: int = 128  # 128 rather than 256: ~1.7x the updates per CPU second, similar learning per update
    hidden: int = 256
    layers: int = 2
    gamma: float = 0.99
    tau: float = 0.005
    lr: float = 3e-4
    buffer_size: int = 1_000_000
    resample_interval: int = 100  # steps between direction changes (ogbench's wrapper default)
    log_every: int = 2_000
    eval_every: int = 20_000
    eval_episodes: int = 4
    checkpoint_every: int = 10_000
    seed: int = 0
    device: str = "cpu"
    # "direction": the walking expert; "dribble": the soccer dribbler (see dribbler.py), fine-tuned from one.
    task: str = "direction"
    init_actor: str = ""  # policy checkpoint whose weights start the actor (new inputs get zero weights)
    actor_delay: int = 0  # critic-only updates first, so a pretrained actor is not steered by a random critic
    init_alpha: float = 1.0
    random_warmup: bool = True  # uniform actions before learning_starts (off when starting from a pretrained actor)


class EnsembleLinear(nn.Module):
    """E independent linear layers applied as one batched matmul (both Q-functions in one pass)."""

    def __init__(self, ensemble: int, inp: int, out: int):
        super().__init__()
        bound = 1.0 / np.sqrt(inp)  # nn.Linear's default init range
        self.weight = nn.Parameter(torch.empty(ensemble, inp, out).uniform_(-bound, bound))
        self.bias = nn.Parameter(torch.empty(ensemble, 1, out).uniform_(-bound, bound))

    def forward(self, x):  # x: (E, B, inp)
        return torch.baddbmm(self.bias, x, self.weight)


class TwinQ(nn.Module):
    def __init__(self, obs_dim: int, act_dim: int, hidden: int, layers: int):
        super().__init__()
        dims = [obs_dim + act_dim] + [hidden] * layers
        self.layers = nn.ModuleList(EnsembleLinear(2, i, o) for i, o in zip(dims[:-1], dims[1:]))
        self.out = EnsembleLinear(2, hidden, 1)

    def forward(self, obs, act):  # -> (2, B)
        h = torch.cat([obs, act], -1).unsqueeze(0).expand(2, -1, -1)
        for layer in self.layers:
            h = F.relu(layer(h))
        return self.out(h).squeeze(-1)


def task_obs_dim(task: str) -> int:
    return {"direction": OBS_DIM, "dribble": DRIBBLE_OBS_DIM}[task]


def make_task_env(cfg: "SACConfig"):
    if cfg.task == "dribble":
        return make_dribble_env()
    return make_direction_env(cfg.resample_interval)


def evaluate_task(cfg: "SACConfig", policy, seed: int):
    """The figure that picks best_policy.pt: speed (m/s) for walking, ball-to-goal success for dribbling."""
    if cfg.task == "dribble":
        return evaluate_dribble(policy, cfg.eval_episodes, seed=seed)
    speed, _, falls = evaluate_speed(policy, cfg.eval_episodes, seed=seed)
    return speed, falls


def _init_from(actor: Actor, path) -> None:
    """Copy a pretrained policy into ``actor``; inputs it did not have start with zero weights (no effect)."""
    src, _ = load_actor(path)
    sd = src.state_dict()
    w = actor.body[0].weight
    with torch.no_grad():
        w.zero_()
        w[:, : sd["body.0.weight"].shape[1]] = sd["body.0.weight"]
        for k, v in actor.state_dict().items():
            if k != "body.0.weight":
                v.copy_(sd[k])


class ReplayBuffer:
    def __init__(self, size: int, obs_dim: int, act_dim: int, rng: np.random.Generator):
        self.obs = np.zeros((size, obs_dim), np.float32)
        self.next_obs = np.zeros((size, obs_dim), np.float32)
        self.act = np.zeros((size, act_dim), np.float32)
        self.rew = np.zeros(size, np.float32)
        self.done = np.zeros(size, np.float32)
        self.size, self.ptr, self.full, self.rng = size, 0, False, rng

    def __len__(self):
        return self.size if self.full else self.ptr

    def add(self, obs, act, rew, next_obs, done):
        i = self.ptr
        self.obs[i], self.act[i], self.rew[i], self.next_obs[i], self.done[i] = obs, act, rew, next_obs, done
        self.ptr = (i + 1) % self.size
        self.full = self.full or self.ptr == 0

    def sample(self, n: int, device):
        idx = self.rng.integers(0, len(self), n)
        return tuple(
            torch.as_tensor(a[idx], device=device) for a in (self.obs, self.act, self.rew, self.next_obs, self.done)
        )


class SAC:
    def __init__(self, cfg: SACConfig):
        self.cfg = cfg
        dev = torch.device(cfg.device)
        self.device = dev
        self.obs_dim = obs_dim = task_obs_dim(cfg.task)
        self.actor = Actor(obs_dim, ACT_DIM, cfg.hidden, cfg.layers).to(dev)
        if cfg.init_actor:
            _init_from(self.actor, cfg.init_actor)
        self.q = TwinQ(obs_dim, ACT_DIM, cfg.hidden, cfg.layers).to(dev)
        self.q_target = TwinQ(obs_dim, ACT_DIM, cfg.hidden, cfg.layers).to(dev)
        self.n_updates = 0
        self.q_target.load_state_dict(self.q.state_dict())
        self.q_target.requires_grad_(False)
        self.log_alpha = torch.tensor(float(np.log(cfg.init_alpha)), device=dev, requires_grad=True)
        self.target_entropy = -float(ACT_DIM)
        self.actor_opt = torch.optim.Adam(self.actor.parameters(), lr=cfg.lr)
        self.q_opt = torch.optim.Adam(self.q.parameters(), lr=cfg.lr)
        self.alpha_opt = torch.optim.Adam([self.log_alpha], lr=cfg.lr)

    def update(self, batch) -> dict:
        obs, act, rew, next_obs, done = batch
        alpha = self.log_alpha.exp().detach()
        with torch.no_grad():
            next_act, next_logp = self.actor.sample(next_obs)
            target_q = self.q_target(next_obs, next_act).min(0).values - alpha * next_logp
            target = rew + self.cfg.gamma * (1.0 - done) * target_q
        q_loss = F.mse_loss(self.q(obs, act), target.unsqueeze(0).expand(2, -1), reduction="none").mean(1).sum()
        self.q_opt.zero_grad(set_to_none=True)
        q_loss.backward()
        self.q_opt.step()
        self.n_updates += 1
        if self.n_updates <= self.cfg.actor_delay:
            with torch.no_grad():
                for p, tp in zip(self.q.parameters(), self.q_target.parameters()):
                    tp.lerp_(p, self.cfg.tau)
            return {"q_loss": q_loss.item(), "alpha": alpha.item()}

        new_act, logp = self.actor.sample(obs)
        actor_loss = (alpha * logp - self.q(obs, new_act).min(0).values).mean()
        self.actor_opt.zero_grad(set_to_none=True)
        actor_loss.backward()  # also fills q's grads; they are cleared before the next critic step
        self.actor_opt.step()

        alpha_loss = -(self.log_alpha * (logp.detach() + self.target_entropy)).mean()
        self.alpha_opt.zero_grad(set_to_none=True)
        alpha_loss.backward()
        self.alpha_opt.step()

        with torch.no_grad():
            for p, tp in zip(self.q.parameters(), self.q_target.parameters()):
                tp.lerp_(p, self.cfg.tau)
        return {"q_loss": q_loss.item(), "actor_loss": actor_loss.item(), "alpha": alpha.item(), "entropy": -logp.mean().item()}

    def act(self, obs: np.ndarray) -> np.ndarray:
        with torch.no_grad():
            a, _ = self.actor.sample(torch.as_tensor(obs, dtype=torch.float32, device=self.device).unsqueeze(0))
        return a[0].cpu().numpy()

    def state_dict(self) -> dict:
        return {
            "actor": self.actor.state_dict(), "q": self.q.state_dict(), "q_target": self.q_target.state_dict(),
            "log_alpha": self.log_alpha.detach().cpu(), "actor_opt": self.actor_opt.state_dict(),
            "q_opt": self.q_opt.state_dict(), "alpha_opt": self.alpha_opt.state_dict(),
        }

    def load_state_dict(self, sd: dict) -> None:
        self.actor.load_state_dict(sd["actor"])
        self.q.load_state_dict(sd["q"])
        self.q_target.load_state_dict(sd["q_target"])
        with torch.no_grad():
            self.log_alpha.copy_(sd["log_alpha"])
        self.actor_opt.load_state_dict(sd["actor_opt"])
        self.q_opt.load_state_dict(sd["q_opt"])
        self.alpha_opt.load_state_dict(sd["alpha_opt"])


def _rng_state(np_rng: np.random.Generator) -> dict:
    # numpy's global state (ogbench's direction wrapper draws from it) as a tensor, so the checkpoint loads with
    # torch.load(weights_only=True) like any other
    name, keys, pos, has_gauss, cached = global_numpy_state()
    return {
        "torch": torch.get_rng_state(), "python": random.getstate(), "np_rng": np_rng.bit_generator.state,
        "numpy_global": (name, torch.from_numpy(keys.astype(np.int64)), pos, has_gauss, cached),
    }


def _set_rng_state(state: dict, np_rng: np.random.Generator) -> None:
    torch.set_rng_state(state["torch"])
    name, keys, pos, has_gauss, cached = state["numpy_global"]
    set_global_numpy_state((name, np.asarray(keys, dtype=np.uint32), pos, has_gauss, cached))
    random.setstate(state["python"])
    np_rng.bit_generator.state = state["np_rng"]


def load_training_checkpoint(path) -> dict:
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no training checkpoint at {path}; start a run without --resume")
    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError:  # written before the RNG states were tensors: our own file, numpy inside
        ckpt = torch.load(path, map_location="cpu", weights_only=False)
    except Exception as exc:
        raise ValueError(f"training checkpoint {path} is unreadable ({type(exc).__name__}); delete it or pick another --out") from None
    if not isinstance(ckpt, dict) or "sac" not in ckpt or "step" not in ckpt:
        raise ValueError(f"{path} is not a `mango expert train` checkpoint; pick another --out")
    return ckpt


@dataclass
class _Progress:
    """What a run has done so far; saved in its checkpoint."""

    step: int = 0
    episodes: int = 0
    best_speed: float = -np.inf
    wall_before: float = 0.0  # seconds spent by the run's earlier sessions


def _start(cfg: SACConfig, out: Path, resume: bool, np_rng: np.random.Generator):
    """``(cfg, agent, progress)``: a fresh run seeded from ``cfg``, or the run saved in ``out``. A resumed run
    keeps its learning settings; only the budget and the device may change."""
    if not resume:
        random.seed(cfg.seed)
        seed_global_numpy(cfg.seed)  # the training env's commanded directions
        torch.manual_seed(cfg.seed)
        (out / "log.csv").unlink(missing_ok=True)
        return cfg, SAC(cfg), _Progress()
    ckpt = load_training_checkpoint(out / "checkpoint.pt")
    cfg = dataclasses.replace(SACConfig(**ckpt["config"]), total_steps=cfg.total_steps, device=cfg.device)
    agent = SAC(cfg)
    agent.load_state_dict(ckpt["sac"])
    _set_rng_state(ckpt["rng"], np_rng)
    return cfg, agent, _Progress(ckpt["step"], ckpt["episodes"], ckpt["best_speed"], ckpt["wall_s"])


def _save(out: Path, cfg: SACConfig, agent: SAC, done: _Progress, np_rng, wall_s: float):
    """``checkpoint.pt`` (everything to resume) and ``policy.pt`` (the latest policy), atomically."""
    state = {
        "sac": agent.state_dict(), "config": dataclasses.asdict(cfg), "step": done.step, "episodes": done.episodes,
        "best_speed": done.best_speed, "wall_s": wall_s, "rng": _rng_state(np_rng),
        "policy": policy_payload(agent.actor, cfg.hidden, cfg.layers, done.step, dataclasses.asdict(cfg)),
    }
    with atomic_path(out / "checkpoint.pt") as tmp:
        torch.save(state, tmp)
    with atomic_path(out / "policy.pt") as tmp:
        torch.save(state["policy"], tmp)


def _evaluate_and_keep_best(out: Path, cfg: SACConfig, agent: SAC, done: _Progress):
    """The deterministic policy's evaluation figure and falls; a new best becomes ``best_policy.pt``."""
    policy = NumpyPolicy(agent.actor)
    speed, falls = evaluate_task(cfg, policy, seed=10_000 + done.step)
    if speed > done.best_speed:
        done.best_speed = speed
        with atomic_path(out / "best_policy.pt") as tmp:
            torch.save(policy_payload(agent.actor, cfg.hidden, cfg.layers, done.step, dataclasses.asdict(cfg)), tmp)
    return speed, falls


def _log_row(done: _Progress, recent: list, evaluation, stats: dict, updates_per_s: float, wall_s: float) -> dict:
    speed, falls = evaluation if evaluation is not None else ("", "")
    return {
        "step": done.step, "episodes": done.episodes, "train_speed": f"{np.mean(recent):.4f}" if recent else "",
        "eval_speed": f"{speed:.4f}" if speed != "" else "", "eval_falls": falls,
        **{k: f"{stats[k]:.5g}" for k in ("q_loss", "actor_loss", "alpha", "entropy") if k in stats},
        "updates_per_s": f"{updates_per_s:.1f}", "wall_s": f"{wall_s:.1f}",
    }


class _Rollout:
    """The env side of training: the current observation, the running episode's return and length, and the
    last 20 episodes' scores (walking: mean speed along the direction, m/s; dribbling: the shaped return)."""

    def __init__(self, env, cfg: SACConfig, np_rng):
        self.env, self.cfg, self.np_rng = env, cfg, np_rng
        self.obs, _ = env.reset(seed=int(np_rng.integers(2**31)))
        self.ret, self.len, self.recent = 0.0, 0, []

    def step(self, action, buffer, done) -> None:
        next_obs, reward, terminated, truncated, _ = self.env.step(action)
        # Time-limit truncation is not a terminal state: bootstrap through it.
        buffer.add(self.obs, action, reward / DT if self.cfg.task == "direction" else reward, next_obs, float(terminated))
        self.obs, self.ret, self.len = next_obs, self.ret + reward, self.len + 1
        done.step += 1
        if terminated or truncated:
            done.episodes += 1
            score = self.ret / (self.len * DT) if self.cfg.task == "direction" else self.ret
            self.recent = (self.recent + [score])[-20:]
            self.obs, _ = self.env.reset(seed=int(self.np_rng.integers(2**31)))
            self.ret, self.len = 0.0, 0


def train(cfg: SACConfig, out_dir, resume: bool = False, progress: bool = True) -> dict:
    """Train (or continue) the expert; returns a summary dict. Stops at ``cfg.total_steps`` env steps.

    A row goes to ``log.csv`` every ``log_every`` steps and at every evaluation (every ``eval_every`` steps)."""
    out = Path(out_dir)
    np_rng = np.random.default_rng(cfg.seed)
    cfg, agent, done = _start(cfg, out, resume, np_rng)
    out.mkdir(parents=True, exist_ok=True)  # after _start: a refused --resume leaves no empty folder
    buffer = ReplayBuffer(min(cfg.buffer_size, cfg.total_steps), agent.obs_dim, ACT_DIM, np_rng)
    # After a resume the buffer is empty: refill it with the current policy before updating again.
    warmup_until = done.step + (cfg.learning_starts if resume else 0)
    env = make_task_env(cfg)
    rollout = _Rollout(env, cfg, np_rng)
    stats, n_updates = {}, 0
    t0 = t_updates = time.time()
    log_file, writer = _open_log(out / "log.csv")

    def on_term(signum, frame):  # `kill PID` of a background run: checkpoint, then stop
        raise KeyboardInterrupt

    previous_handler = signal.signal(signal.SIGTERM, on_term)
    bar = tqdm(total=cfg.total_steps, initial=done.step, desc="expert SAC", disable=not progress, dynamic_ncols=True)
    try:
        while done.step < cfg.total_steps:
            if done.step < cfg.learning_starts and cfg.random_warmup:
                action = np_rng.uniform(-1.0, 1.0, ACT_DIM)
            else:
                action = agent.act(rollout.obs)
            rollout.step(action, buffer, done)
            last = done.step == cfg.total_steps
            if done.step > cfg.learning_starts and done.step > warmup_until:
                stats = agent.update(buffer.sample(cfg.batch_size, agent.device))
                n_updates += 1
            evaluate = done.step % cfg.eval_every == 0 or last
            if evaluate or done.step % cfg.log_every == 0:
                evaluation = _evaluate_and_keep_best(out, cfg, agent, done) if evaluate else None
                now = time.time()
                row = _log_row(done, rollout.recent, evaluation, stats, n_updates / max(now - t_updates, 1e-9),
                               done.wall_before + now - t0)
                n_updates, t_updates = 0, now
                writer.writerow(row)
                log_file.flush()
                bar.set_postfix(speed=row["train_speed"], eval=row["eval_speed"] or "-", ups=row["updates_per_s"])
            if done.step % cfg.checkpoint_every == 0 or last:
                _save(out, cfg, agent, done, np_rng, done.wall_before + time.time() - t0)
            bar.update(1)
    except KeyboardInterrupt:
        _save(out, cfg, agent, done, np_rng, done.wall_before + time.time() - t0)  # `--resume` continues here
        raise
    finally:
        signal.signal(signal.SIGTERM, previous_handler)
        bar.close()
        log_file.close()
        env.close()
    return {"step": done.step, "episodes": done.episodes, "best_speed": done.best_speed,
            "wall_s": done.wall_before + time.time() - t0, "out_dir": str(out)}


def _open_log(path: Path):
    """(file, csv writer) appending to the run's log, with the header if the file is new."""
    new_log = not path.exists()
    log_file = open(path, "a", newline="")
    writer = csv.DictWriter(log_file, LOG_FIELDS)
    if new_log:
        writer.writeheader()
    return log_file, writer
