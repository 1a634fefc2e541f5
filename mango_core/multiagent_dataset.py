"""The in-memory multi-agent view of an offline dataset: where environments and algorithms meet.

Layout follows OGBench's compact convention: arrays in time order, episodes back to back, and
``terminals[t] == 1`` exactly at the last step of each episode. A transition ``t -> t+1`` exists iff
``valids[t] == 1`` (i.e. ``t`` is not an episode's last step); the action stored at an episode's last step
has no successor and is never trained on. Goals are dataset *indices*: the local goal of agent ``i`` for
index ``j`` is ``local_observations[i][j]`` and the global goal is ``observations[j]``, so all agents' goals
are views of one state.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class MultiAgentDataset:
    name: str
    agent_conf: str
    agents: list[str]
    observations: np.ndarray | None  # (T, *global_obs_shape): the global observation (CTDE critics); None:
    # the agents' local observations together are the global one (pixels: every agent's camera image)
    local_observations: list[np.ndarray]  # per agent (T, *obs_shape_i)
    local_actions: list[np.ndarray]  # per agent (T, action_dim_i)
    terminals: np.ndarray  # (T,) float32, 1 at each episode's last step
    meta: dict = field(default_factory=dict)

    def __post_init__(self):
        n = len(self.terminals)
        arrays = [*self.local_observations, *self.local_actions]
        arrays += [self.observations] if self.observations is not None else []
        if any(len(a) != n for a in arrays):
            raise ValueError(f"dataset {self.name}: arrays have different lengths {[len(a) for a in arrays]} vs {n}")
        if len(self.local_observations) != len(self.agents) or len(self.local_actions) != len(self.agents):
            raise ValueError(f"dataset {self.name}: need one observation and action array per agent {self.agents}")
        if n == 0 or self.terminals[-1] != 1:
            raise ValueError(f"dataset {self.name}: empty, or the last step is not marked terminal")

    def __len__(self) -> int:
        return len(self.terminals)

    @property
    def num_agents(self) -> int:
        return len(self.agents)

    @property
    def valids(self) -> np.ndarray:
        return 1.0 - self.terminals

    @property
    def episode_ends(self) -> np.ndarray:
        """Index of the last step of each episode."""
        return np.flatnonzero(self.terminals)

    @property
    def episode_starts(self) -> np.ndarray:
        ends = self.episode_ends
        return np.concatenate([[0], ends[:-1] + 1])

    def episode_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Per step: (start index, final index) of the episode that contains it."""
        ends = self.episode_ends
        episode_of_step = np.searchsorted(ends, np.arange(len(self)))
        return self.episode_starts[episode_of_step], ends[episode_of_step]


def from_global_arrays(name, agent_conf, partition, observations, actions, terminals, meta=None) -> MultiAgentDataset:
    """Cut global arrays into the per-agent views of ``partition`` (a mango_loco.partitions.Partition)."""
    observations = np.asarray(observations, dtype=np.float32)
    actions = np.asarray(actions, dtype=np.float32)
    return MultiAgentDataset(
        name=name,
        agent_conf=agent_conf,
        agents=[f"agent_{i}" for i in range(partition.num_agents)],
        observations=observations,
        local_observations=[np.ascontiguousarray(o) for o in partition.local_obs(observations)],
        local_actions=[np.ascontiguousarray(a) for a in partition.local_actions(actions)],
        terminals=np.asarray(terminals, dtype=np.float32),
        meta=dict(meta or {}),
    )


def pad_stack(arrays: list[np.ndarray], width: int | None = None) -> tuple[np.ndarray, list[int]]:
    """Stack per-agent (T, d_i) arrays to (A, T, width) float32 (default width: the widest agent's), zero-padding
    agents with fewer dims: the agent-stacked layout of every training batch (``baselines.sampler``) and every acting call (``eval.policies``). Also the d_i."""
    dims = [a.shape[-1] for a in arrays]
    width = max(dims) if width is None else width
    out = np.zeros((len(arrays), len(arrays[0]), width), dtype=np.float32)
    for i, a in enumerate(arrays):
        out[i, :, : a.shape[-1]] = a
    return out, dims
