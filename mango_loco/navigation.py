"""Where to walk: unit directions toward ogbench's BFS-oracle subgoals in a maze, and the push-line planner
of AntSoccer dribbling. NumPy only: a leaf that the oracle, the datagen guide and the dribble controllers
all call, so none of them imports another for it."""

from __future__ import annotations

import numpy as np


def unit(v) -> np.ndarray:
    v = np.asarray(v, dtype=np.float64)
    return v / (np.linalg.norm(v) + 1e-6)


def subgoal_target(maze, xy, goal_xy, subgoal=None) -> np.ndarray:
    """The point to head for: the goal itself once in the goal's cell, else the centre of the next cell on
    ogbench's BFS path (``subgoal(xy, goal_xy)``; default: the maze's oracle, uncached)."""
    if maze.xy_to_ij(xy) == maze.xy_to_ij(goal_xy):
        return np.asarray(goal_xy, dtype=np.float64)
    if subgoal is None:
        return np.asarray(maze.get_oracle_subgoal(xy, goal_xy)[0], dtype=np.float64)
    return np.asarray(subgoal(xy, goal_xy), dtype=np.float64)


def subgoal_direction(maze, xy, goal_xy, subgoal=None) -> np.ndarray:
    """Unit 2-d direction from ``xy`` toward ``subgoal_target``."""
    return unit(subgoal_target(maze, xy, goal_xy, subgoal) - xy)


def plan_aim(ant: np.ndarray, ball: np.ndarray, u: np.ndarray, behind: float = 1.2, push_through: float = 0.6,
             clearance: float = 1.2, funnel: float = 3.0) -> tuple[np.ndarray, bool]:
    """(point to walk to, whether the ant is on the wrong side of the ball) on an open floor."""
    rel = ant - ball
    along = float(rel @ u)  # < 0: the ant is behind the ball
    lat_vec = rel - along * u
    lat = float(np.linalg.norm(lat_vec))
    if along < -0.3:
        return ball + u * max(push_through - funnel * lat, -behind), False
    side = lat_vec / lat if lat > 1e-3 else np.array([-u[1], u[0]])
    return ball - behind * u + clearance * side, True


def plan_direction(ant: np.ndarray, ball: np.ndarray, u: np.ndarray, clearance: float = 1.2, **kw) -> np.ndarray:
    aim, wrong_side = plan_aim(ant, ball, u, clearance=clearance, **kw)
    d = unit(aim - ant)
    rel = ant - ball
    dist = float(np.linalg.norm(rel))
    if wrong_side and dist < clearance:  # too close on the wrong side: step away from the ball too
        d = unit(d + 2.0 * (clearance - dist) / clearance * rel / (dist + 1e-6))
    return d
