"""Policies as the evaluator drives them: K envs in lockstep, one ``act`` call per step for all live envs.

A policy has ``reset(slot, env, seed)`` (a new episode starts in env ``slot``) and
``act(slots, observations, goals) -> actions`` (lists over the live slots of dicts keyed by agent name).
``AgentPolicy`` stacks the live envs into one batch for a trained agent's single forward pass;
``ChunkedPolicy`` keeps each slot's observation history and action queue for action-chunking agents (DP);
``ScriptedPolicy`` makes one scripted controller (maze oracle, manipulation expert, random) per episode,
beside its env (it reads the simulator), so it is built in the env's worker process. ``policy_for`` picks
the adapter an agent needs.

Outcomes never depend on how many envs run at once: a forward pass is made over a batch of a fixed size
(padded with copies of its last row), because torch's CPU kernels round a batch of 1 differently from a
batch of 2; DP plans the slots that are due together in the same fixed batches, each slot's starting noise
from a generator seeded by its episode and step.
"""

from __future__ import annotations

from collections import deque

import numpy as np
import torch

from mango_core.multiagent_dataset import pad_stack
from mango_loco.oracle import OraclePolicy


def stack_agents(per_env: list[dict], names, obs_shape: tuple) -> np.ndarray:
    """Per-env dicts of per-agent observations -> (A, K, *obs_shape): images as uint8, vectors as float32
    zero-padded to the widest agent (the sampler's layout)."""
    if len(obs_shape) == 3:
        return np.stack([np.stack([np.asarray(d[n], dtype=np.uint8) for d in per_env]) for n in names])
    return pad_stack([np.stack([np.asarray(d[n], dtype=np.float32).reshape(-1) for d in per_env]) for n in names],
                     width=obs_shape[0])[0]


FIXED_BATCH = {"images": 2, "vectors": 32}  # rows per forward pass (more envs: several passes)


def fixed_batches(fn, *tensors):
    """``fn`` over the K axis (dim 1) of ``tensors`` in chunks of a fixed size, the last padded with copies
    of its last row; the outputs (K on dim 1) are joined and cut back to K."""
    k = tensors[0].shape[1]
    size = FIXED_BATCH["images" if tensors[0].dim() >= 5 else "vectors"]
    outs = []
    for start in range(0, k, size):
        chunk = [t[:, start:start + size] for t in tensors]
        pad = size - chunk[0].shape[1]
        if pad:
            chunk = [torch.cat([c, c[:, -1:].expand(-1, pad, *c.shape[2:])], 1) for c in chunk]
        outs.append(fn(*chunk)[:, : size - pad])
    return torch.cat(outs, 1)


class AgentPolicy:
    """A trained agent (``act(obs, goals)`` on stacked tensors) as an evaluation policy, temperature 0 by default."""

    def __init__(self, agent, agent_names, action_dims, temperature: float = 0.0, seed: int = 0):
        self.agent = agent.eval()
        self.names, self.action_dims = list(agent_names), list(action_dims)
        self.obs_shape = tuple(agent.spec.obs_shape)
        self.temperature = temperature
        self.device = next(agent.parameters()).device
        self.generator = torch.Generator(device=self.device)
        self.generator.manual_seed(seed)

    def reset(self, slot, env, seed):
        pass  # memoryless

    def _tensor(self, per_env):
        return torch.from_numpy(stack_agents(per_env, self.names, self.obs_shape)).to(self.device)

    def _per_env(self, a) -> list[dict]:
        a = a.float().cpu().numpy().astype(np.float64)  # (A, K, action_dim)
        return [{n: a[i, k, : self.action_dims[i]] for i, n in enumerate(self.names)} for k in range(a.shape[1])]

    def act(self, slots, observations, goals) -> list[dict]:
        with torch.no_grad():
            a = fixed_batches(lambda o, g: self.agent.act(o, g, self.temperature, self.generator),
                              self._tensor(observations), self._tensor(goals))
        return self._per_env(a)


class ChunkedPolicy(AgentPolicy):
    """An agent that plans action chunks (``predict_action(history, goals)``, Diffusion Policy): per slot the
    last ``n_obs_steps`` observations (the first one repeated at an episode's start, as in training) and the
    queue of planned actions. A slot plans when its queue is empty or its goal just changed (so the next
    actions chase the new goal), from noise seeded by its episode seed and step; the slots due at a step
    plan in one batched call."""

    def __init__(self, agent, agent_names, action_dims, seed: int = 0):
        super().__init__(agent, agent_names, action_dims, seed=seed)
        self.seed = seed
        self.n_obs_steps = agent.cfg.n_obs_steps
        self.history, self.queue, self.goal, self.episode, self.steps = {}, {}, {}, {}, {}

    def reset(self, slot, env, seed):
        self.history[slot] = deque(maxlen=self.n_obs_steps)
        self.queue[slot] = deque()
        self.goal[slot] = None
        self.episode[slot], self.steps[slot] = seed, 0

    def _noise(self, slot) -> torch.Tensor:
        """The slot's starting noise (A, 1, horizon, action_dim), from its episode seed and step alone."""
        self.generator.manual_seed(int(np.random.SeedSequence([self.seed, self.episode[slot], self.steps[slot]])
                                       .generate_state(1)[0]))
        shape = (len(self.names), 1, self.agent.cfg.horizon, self.agent.spec.action_dim)
        return torch.randn(shape, generator=self.generator, device=self.device)

    def _plan(self, slots):
        """New chunks for ``slots``, planned together in fixed batches (as ``AgentPolicy`` acts), so a slot's
        chunk depends on its own history, goal and noise only, whatever K is."""
        history = np.concatenate([stack_agents(list(self.history[s]), self.names, self.obs_shape)[:, None]
                                  for s in slots], axis=1)  # (A, n, T, ...)
        noise = torch.cat([self._noise(s) for s in slots], 1)
        with torch.no_grad():
            chunks = fixed_batches(lambda h, g, z: self.agent.predict_action(h, g, noise=z),
                                   torch.from_numpy(history).to(self.device),
                                   self._tensor([self.goal[s] for s in slots]), noise)
        for i, slot in enumerate(slots):
            self.queue[slot] = deque(self._per_env(chunks[:, i]))  # (A, n_action_steps, a): one dict per step

    def act(self, slots, observations, goals) -> list[dict]:
        due = []
        for slot, obs, goal in zip(slots, observations, goals):
            history = self.history[slot]
            history.append(obs)
            while len(history) < self.n_obs_steps:
                history.appendleft(history[0])
            if not self.queue[slot] or not _same_goal(goal, self.goal[slot]):
                self.goal[slot] = goal
                due.append(slot)
        if due:
            self._plan(due)
        out = []
        for slot in slots:
            self.steps[slot] += 1
            out.append(self.queue[slot].popleft())
        return out


def _same_goal(a: dict, b: dict | None) -> bool:
    return b is not None and all(np.array_equal(a[n], b[n]) for n in a)


def policy_for(agent, agent_names, action_dims, seed: int = 0) -> AgentPolicy:
    """The evaluation adapter for a trained agent: chunked for DP, one action per step otherwise."""
    cls = ChunkedPolicy if hasattr(agent, "predict_action") else AgentPolicy
    return cls(agent, agent_names, action_dims, seed=seed)


class ScriptedPolicy:
    """A scripted controller per episode, made beside its env by ``controller(env, seed)``; a controller has
    ``act(observations, goals) -> dict``. Picklable, so a worker process can make its own controllers."""

    runs_beside_env = True

    def __init__(self, kind: str, family: str, noise: float = 0.0):
        self.kind, self.family, self.noise = kind, family, noise
        self.name = "oracle" if kind == "oracle" else kind

    def controller(self, env, seed):
        if self.kind == "random":
            return RandomPolicy(env, seed=seed)
        if self.family == "manip":
            return _Expert(env, seed, self.noise)
        return OraclePolicy(env, noise=self.noise, seed=seed)


class _Expert:
    def __init__(self, env, seed, noise=0.0):
        # robosuite (4.6-5.6 s, measured on a loaded 2-core machine) only for the manipulation expert, which
        # runs in its env's worker: that worker quiets robosuite's logs before this import
        from mango_manip.expert import make_expert

        self.expert = make_expert(env, seed=seed, noise=noise)

    def act(self, observations, goals):
        return self.expert.act()


def scripted_policy(kind: str, family: str, noise: float = 0.0) -> ScriptedPolicy:
    """``expert`` (manipulation: the scripted expert), ``oracle`` (locomotion: the maze oracle + ant expert)
    or ``random`` (uniform actions), for envs of ``family`` ("loco" or "manip")."""
    if kind == "random":
        if noise:  # uniform actions have nothing to add noise to; dropping it would be silent
            raise ValueError(f"--noise {noise} is the oracle's / expert's action noise; --policy random takes none")
        return ScriptedPolicy("random", family)
    if noise < 0:
        raise ValueError(f"--noise must be >= 0, got {noise}")
    if kind == "expert" and family == "manip":
        return ScriptedPolicy("expert", family, noise)
    if kind == "oracle" and family == "loco":  # not "expert": a report must name the policy that ran
        return ScriptedPolicy("oracle", family, noise)
    choices = "expert or random" if family == "manip" else "oracle or random"
    raise ValueError(f"unknown policy {kind!r} for a {'manipulation' if family == 'manip' else 'locomotion'} task; "
                     f"choose {choices}")


class RandomPolicy:
    """Uniform in [-1, 1] over each agent's action space, for any PettingZoo ParallelEnv (both families)."""

    def __init__(self, env, seed: int = 0):
        self.env = env
        self.rng = np.random.default_rng(seed)

    def act(self, observations=None, goals=None) -> dict[str, np.ndarray]:
        return {a: self.rng.uniform(-1, 1, self.env.action_space(a).shape) for a in self.env.possible_agents}
