"""Scripted maze policies: ogbench's BFS oracle picks the next cell, a low-level controller moves toward it.

The oracle reads the global state (it is privileged by design); it is used to generate datasets and as a
sanity-check policy in `mango rollout`, never by the learning agents.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .expert import DEFAULT_CHECKPOINT, expert_available, load_expert
from .expert.learned_dribbler import DEFAULT_DRIBBLER, load_dribbler
from .expert.soccer_controller import DribbleController
from .navigation import subgoal_direction  # noqa: F401  (part of the oracle's API)


def point_controller(global_obs: np.ndarray, direction: np.ndarray) -> np.ndarray:
    """The point mass moves 0.2 * action per step, so the direction is already the full-speed action."""
    return direction


def random_controller(rng: np.random.Generator, action_dim: int):
    return lambda global_obs, direction: rng.uniform(-1.0, 1.0, size=action_dim)


def expert_checkpoint(path=None) -> Path:

    return Path(DEFAULT_CHECKPOINT if path is None else path).expanduser()


def dribbler_checkpoint(path=None) -> Path | None:
    """The learned soccer dribbler to use: ``path``, else the committed one if it exists, else None (planner only)."""
    if path is not None:
        return Path(path).expanduser()

    return DEFAULT_DRIBBLER if DEFAULT_DRIBBLER.is_file() else None


def controller_for(family: str, expert=None, maze=None, dribbler=None):
    """``controller(global_obs, direction) -> action`` for a family (generation's and the oracle's).

    Pointmaze: the oracle direction is the action. Ant: the learned directional expert (joints looked up in
    ``maze.model`` when given). AntSoccer returns ``(walk, dribble)``: the expert for walking and a
    ``mango_loco.expert.soccer_controller.DribbleController`` (``act(global_obs, goal_xy)``) for dribbling, over the
    learned dribbler when one is committed or given, else over the walking expert.
    """
    if family == "pointmaze":
        return point_controller

    model = None if maze is None else maze.model
    walk = load_expert(expert_checkpoint(expert), model=model)
    if family == "antmaze":
        return walk

    if maze is None:
        raise ValueError("antsoccer dribbling needs the maze env: controller_for('antsoccer', maze=env)")
    drib = dribbler_checkpoint(dribbler)
    return walk, DribbleController(maze, walk, None if drib is None else load_dribbler(drib, model=model))


def default_ant_controller(env, rng: np.random.Generator):
    """The committed learned expert (in antsoccer a DribbleController over it and the committed dribbler, if any);
    random actions if no expert is committed."""

    if not expert_available():
        return random_controller(rng, env.partition.global_action_dim)
    controller = controller_for(env.family, maze=env.maze)
    return controller[1] if env.family == "antsoccer" else controller  # the dribbler walks where it needs to


class OraclePolicy:
    """Drive a MultiAgentMazeEnv to its current goal; returns per-agent action dicts."""

    def __init__(self, env, controller=None, noise: float = 0.0, seed: int = 0):
        self.env = env
        self.rng = np.random.default_rng(seed)
        if controller is None:
            if env.family == "pointmaze":
                controller = point_controller
            else:
                controller = default_ant_controller(env, self.rng)
        self.controller = controller
        self.noise = noise

    def act(self, observations=None, goals=None) -> dict[str, np.ndarray]:
        maze = self.env.maze
        if hasattr(self.controller, "act"):  # goal-level controllers (soccer dribbling) plan their own directions
            action = np.asarray(self.controller.act(self.env.state(), maze.cur_goal_xy), dtype=np.float64)
        else:
            xy = maze.get_xy() if self.env.family != "antsoccer" else maze.get_agent_ball_xy()[0]
            direction = subgoal_direction(maze, xy, maze.cur_goal_xy)
            action = np.asarray(self.controller(self.env.state(), direction), dtype=np.float64)
        if self.noise > 0:
            action = action + self.noise * self.rng.standard_normal(action.shape)
        action = np.clip(action, -1.0, 1.0)
        return dict(zip(self.env.possible_agents, self.env.partition.local_actions(action)))
