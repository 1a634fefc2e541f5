"""Development data: pointmaze navigate-style rollouts of the maze oracle, saved as global arrays (.npz).

A quick file for experiments without the HDF5 pipeline (``mango datagen`` makes the real datasets): the
training CLI reads the ``.npz`` files written here, through ``mango_loco.dataset_files`` like any other file
(the ``name`` and ``agent_conf`` entries say what they hold). Recipe (OGBench navigate): the oracle drives to a uniformly drawn free cell, a new goal is
drawn on arrival, Gaussian action noise; every episode is ``max_episode_steps`` long.

    mango devdata --name pointmaze-medium-navigate-v0 --episodes 200 --out runs/data/pm.npz
"""

from __future__ import annotations

import numpy as np
from tqdm import tqdm

from mango_core.io import atomic_path

from .env import make_env
from .oracle import OraclePolicy


def generate(name: str, agent_conf: str, episodes: int, noise: float, seed: int, progress: bool = True):
    env = make_env(name, agent_conf, terminate_at_goal=False)  # goals are redrawn on arrival instead
    maze = env.maze
    rng = np.random.default_rng(seed)
    free = np.argwhere(maze.maze_map == 0)
    policy = OraclePolicy(env, noise=noise, seed=seed)
    obs_l, act_l, term_l = [], [], []
    for ep in tqdm(range(episodes), desc="devdata", disable=not progress):
        env.reset(seed=seed * 100003 + ep)
        maze.set_goal(goal_ij=tuple(free[rng.integers(len(free))]))
        obs, acts = [env.state()], []
        while env.agents:
            if np.linalg.norm(maze.get_xy() - maze.cur_goal_xy) <= 0.5:  # arrived: draw the next goal
                maze.set_goal(goal_ij=tuple(free[rng.integers(len(free))]))
            a = policy.act()
            acts.append(env.partition.global_action([a[k] for k in env.possible_agents]))
            env.step(a)
            obs.append(env.state())
        acts.append(np.zeros_like(acts[-1]))  # the last step has no successor; never trained on
        term = np.zeros(len(obs), np.float32)
        term[-1] = 1
        obs_l.append(np.asarray(obs, np.float32)), act_l.append(np.asarray(acts, np.float32)), term_l.append(term)
    env.close()
    return np.concatenate(obs_l), np.concatenate(act_l), np.concatenate(term_l)


def save_npz(path, name, agent_conf, observations, actions, terminals):
    """Write the arrays as the ``.npz`` the trainer reads (atomically)."""
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as fh:
            np.savez(fh, observations=observations, actions=actions, terminals=terminals, name=name, agent_conf=agent_conf)
