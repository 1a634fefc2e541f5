"""Transfer checks of the expert in ogbench's mazes, driven by the maze oracle (``mango_loco.oracle``).

``maze_success``: random start cell -> random other free cell, the ``OraclePolicy`` giving directions and the
expert walking them; success is ogbench's own test (within 0.5 of the goal). ``soccer_success``: ogbench's
five evaluation tasks of antsoccer, the ``DribbleController`` moving the ball; success = ball within 0.5.
Episodes run to ogbench's own limit (``max_episode_steps`` = 1000 for antsoccer arena and medium).
"""

from __future__ import annotations

import numpy as np
from tqdm import tqdm

from mango_loco import make_env
from mango_loco.oracle import OraclePolicy

from . import load_expert
from .learned_dribbler import DEFAULT_DRIBBLER, load_dribbler
from .soccer_controller import DribbleController


def _rollout(env, policy, options: dict, seed: int, max_steps: int | None) -> float:
    env.reset(seed=seed, options=options)
    if hasattr(policy, "reset"):
        policy.reset()
    success, t = 0.0, 0
    while env.agents and (max_steps is None or t < max_steps):
        _, _, _, _, infos = env.step(policy.act())
        success = max(success, next(iter(infos.values()))["success"])
        t += 1
    return success


def maze_success(maze: str, checkpoint=None, episodes: int = 50, seed: int = 0, noise: float = 0.0,
                 max_steps: int | None = None, progress: bool = True) -> tuple[float, int]:
    env = make_env(f"antmaze-{maze}-navigate-v0", "2x4")
    controller = load_expert(checkpoint, model=env.maze.model)
    policy = OraclePolicy(env, controller=controller, noise=noise, seed=seed)
    free = np.argwhere(env.maze.maze_map == 0)
    rng = np.random.default_rng(seed)
    results = []
    for ep in tqdm(range(episodes), desc=f"antmaze-{maze}", disable=not progress, leave=False):
        a, b = rng.choice(len(free), size=2, replace=False)
        options = {"task_info": {"init_ij": tuple(free[a]), "goal_ij": tuple(free[b])}}
        results.append(_rollout(env, policy, options, seed + ep, max_steps))
    env.close()
    return float(np.mean(results)), len(results)


def soccer_success(maze: str, checkpoint=None, episodes: int = 50, seed: int = 0, noise: float = 0.0,
                   max_steps: int | None = None, progress: bool = True, dribbler="default") -> tuple[float, int]:
    """Episodes cycle through ogbench's evaluation tasks 1..5 (so 50 = 10 per task).

    ``dribbler``: a dribbler checkpoint, "default" (the committed one if it exists) or None (planner only).
    """
    env = make_env(f"antsoccer-{maze}-navigate-v0", "2x4")
    controller = load_expert(checkpoint, model=env.maze.model)

    if dribbler == "default":
        dribbler = DEFAULT_DRIBBLER if DEFAULT_DRIBBLER.is_file() else None
    learned = load_dribbler(dribbler, model=env.maze.model) if dribbler is not None else None
    dribble = DribbleController(env.maze, controller, learned)
    policy = OraclePolicy(env, controller=dribble, noise=noise, seed=seed)
    results = []
    for ep in tqdm(range(episodes), desc=f"antsoccer-{maze}", disable=not progress, leave=False):
        dribble.reset()  # it also resets itself when the ant jumps or the goal changes
        results.append(_rollout(env, policy, {"task_id": ep % env.num_tasks + 1}, seed + ep, max_steps))
    env.close()
    return float(np.mean(results)), len(results)
