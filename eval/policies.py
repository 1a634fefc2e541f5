"""Policies as the evaluator drives them: K envs in lockstep, one ``act`` call per step for all live envs.

A policy has ``reset(slot, env, seed)`` (a new episode starts in env ``slot``) and
``act(slots, observations, goals) -> actions`` (lists over the live slots of dicts keyed by agent name).
``AgentPolicy`` stacks the live envs into one batch for a trained agent's single forward pass;
``ChunkedPolicy`` does the same for action-chunking agents (DP), keeping each slot's observation history
and action queue; ``ScriptedPolicy`` runs one scripted controller (maze oracle, manipulation expert,
random) per slot. ``policy_for`` picks the adapter an agent needs.
"""

from __future__ import annotations

from collections import deque

import numpy as np
import torch

from baselines.sampler import pad_stack


def stack_agents(per_env: list[dict], names, obs_shape: tuple) -> np.ndarray:
    """Per-env dicts of per-agent observations -> (A, K, *obs_shape): images as uint8, vectors as float32
    zero-padded to the widest agent (the sampler's layout)."""
    if len(obs_shape) == 3:
        return np.stack([np.stack([np.asarray(d[n], dtype=np.uint8) for d in per_env]) for n in names])
    return pad_stack([np.stack([np.asarray(d[n], dtype=np.float32).reshape(-1) for d in per_env]) for n in names],
                     width=obs_shape[0])[0]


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
            a = self.agent.act(self._tensor(observations), self._tensor(goals), self.temperature, self.generator)
        return self._per_env(a)


class ChunkedPolicy(AgentPolicy):
    """An agent that plans action chunks (``predict_action(history, goals)``, Diffusion Policy): per slot the
    last ``n_obs_steps`` observations (the first one repeated at an episode's start, as in training) and the
    queue of planned actions. Slots whose queue is empty, or whose goal just changed (so the next actions
    chase the new goal), plan together in one batched call."""

    def __init__(self, agent, agent_names, action_dims, seed: int = 0):
        super().__init__(agent, agent_names, action_dims, seed=seed)
        self.n_obs_steps = agent.cfg.n_obs_steps
        self.history, self.queue, self.goal = {}, {}, {}

    def reset(self, slot, env, seed):
        self.history[slot] = deque(maxlen=self.n_obs_steps)
        self.queue[slot] = deque()
        self.goal[slot] = None

    def act(self, slots, observations, goals) -> list[dict]:
        plan = []
        for slot, obs, goal in zip(slots, observations, goals):
            history = self.history[slot]
            history.append(obs)
            while len(history) < self.n_obs_steps:
                history.appendleft(history[0])
            if not self.queue[slot] or not _same_goal(goal, self.goal[slot]):
                plan.append((slot, goal))
                self.goal[slot] = goal
        if plan:
            # (A, K, n_obs_steps, *obs_shape): the history of each planning slot, oldest frame first
            history = np.stack([stack_agents(list(self.history[s]), self.names, self.obs_shape) for s, _ in plan], 1)
            with torch.no_grad():
                chunks = self.agent.predict_action(torch.from_numpy(history).to(self.device),
                                                   self._tensor([g for _, g in plan]), self.generator)
            for (slot, _), chunk in zip(plan, chunks.unbind(1)):  # chunk (A, n_action_steps, a): one dict per step
                self.queue[slot] = deque(self._per_env(chunk))
        return [self.queue[s].popleft() for s in slots]


def _same_goal(a: dict, b: dict | None) -> bool:
    return b is not None and all(np.array_equal(a[n], b[n]) for n in a)


def policy_for(agent, agent_names, action_dims, seed: int = 0) -> AgentPolicy:
    """The evaluation adapter for a trained agent: chunked for DP, one action per step otherwise."""
    cls = ChunkedPolicy if hasattr(agent, "predict_action") else AgentPolicy
    return cls(agent, agent_names, action_dims, seed=seed)


class ScriptedPolicy:
    """One controller per env slot, made by ``factory(env, seed)`` at each episode's start; a controller has
    ``act(observations, goals) -> dict``."""

    def __init__(self, factory, name: str):
        self.factory, self.name = factory, name
        self.controllers = {}

    def reset(self, slot, env, seed):
        self.controllers[slot] = self.factory(env, seed)

    def act(self, slots, observations, goals) -> list[dict]:
        return [self.controllers[s].act(o, g) for s, o, g in zip(slots, observations, goals)]


class _Expert:
    def __init__(self, env, seed, noise=0.0):
        from mango_manip.expert import make_expert

        self.expert = make_expert(env, seed=seed, noise=noise)

    def act(self, observations, goals):
        return self.expert.act()


def scripted_policy(kind: str, family: str, noise: float = 0.0) -> ScriptedPolicy:
    """``expert`` (manipulation: the scripted expert), ``oracle`` (locomotion: the maze oracle + ant expert)
    or ``random`` (uniform actions), for envs of ``family`` ("loco" or "manip")."""
    if kind == "random":
        from mango_loco.oracle import RandomPolicy  # uniform over each agent's action space, any ParallelEnv

        return ScriptedPolicy(lambda env, seed: RandomPolicy(env, seed=seed), "random")
    if noise < 0:
        raise ValueError(f"--noise must be >= 0, got {noise}")
    if kind == "expert" and family == "manip":
        return ScriptedPolicy(lambda env, seed: _Expert(env, seed, noise), "expert")
    if kind in ("oracle", "expert") and family == "loco":
        from mango_loco.oracle import OraclePolicy

        return ScriptedPolicy(lambda env, seed: OraclePolicy(env, noise=noise, seed=seed), "oracle")
    choices = "expert or random" if family == "manip" else "oracle or random"
    raise ValueError(f"unknown policy {kind!r} for a {'manipulation' if family == 'manip' else 'locomotion'} task; "
                     f"choose {choices}")
