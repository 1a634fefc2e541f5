"""AntSoccer dribbling as a planner over the directional ant expert (no second network).

Each step: the ball's target is ogbench's oracle subgoal from the ball's cell toward the goal (the goal itself
in the goal's cell). If the ant stands behind the ball on the line ball -> target, it walks through the ball
(pushing it along that line); otherwise it walks to the point behind the ball, steering around the ball so it
does not knock it the wrong way, and through the maze with the oracle when a wall is in the way.
"""

from __future__ import annotations

import numpy as np

from mango_loco.oracle import subgoal_direction


def _unit(v: np.ndarray) -> np.ndarray:
    return v / (np.linalg.norm(v) + 1e-6)


class DribbleController:
    """``act(global_obs, goal_xy) -> 8-d action`` moving the ball to ``goal_xy`` with ``expert(global_obs, dir)``."""

    def __init__(self, maze, expert, behind: float = 1.2, push_through: float = 0.6, clearance: float = 1.2,
                 align: float = 0.5):
        from mango_loco.partitions import joint_slices

        self.maze, self.expert = maze, expert
        sl = joint_slices(maze.model, observes_qvel=True)
        self.ant_xy = sl[("qpos", "root")][:2]
        self.ball_xy = sl[("qpos", "ball_root")][:2]
        self.behind = behind  # distance behind the ball's centre to line up at (ant legs reach ~0.8)
        self.push_through = push_through  # aim this far past the ball's centre while pushing
        self.clearance = clearance  # keep this far from the ball while walking around it
        self.align = align  # lateral slack (per metre behind) that still counts as lined up

    def ball_target(self, ball_xy: np.ndarray, goal_xy: np.ndarray) -> np.ndarray:
        maze = self.maze
        if maze.xy_to_ij(ball_xy) == maze.xy_to_ij(goal_xy):
            return np.asarray(goal_xy, dtype=np.float64)
        return np.asarray(maze.get_oracle_subgoal(ball_xy, goal_xy)[0], dtype=np.float64)

    def _free_segment(self, a: np.ndarray, b: np.ndarray) -> bool:
        """Whether the straight walk a -> b stays in free cells (checked every 0.5 m)."""
        n = int(np.linalg.norm(b - a) / 0.5) + 2
        for t in np.linspace(0.0, 1.0, n):
            i, j = self.maze.xy_to_ij(a + t * (b - a))
            if not (0 <= i < self.maze.maze_map.shape[0] and 0 <= j < self.maze.maze_map.shape[1]):
                return False
            if self.maze.maze_map[i, j] != 0:
                return False
        return True

    def direction(self, global_obs: np.ndarray, goal_xy: np.ndarray) -> np.ndarray:
        ant = np.asarray(global_obs[self.ant_xy], dtype=np.float64)
        ball = np.asarray(global_obs[self.ball_xy], dtype=np.float64)
        u = _unit(self.ball_target(ball, np.asarray(goal_xy, dtype=np.float64)) - ball)
        rel = ant - ball
        along = float(rel @ u)  # < 0: the ant is behind the ball
        lateral = float(np.linalg.norm(rel - along * u))
        if along < -0.3 and lateral < self.align * -along:
            return _unit(ball + self.push_through * u - ant)  # lined up: push through the ball
        spot = ball - self.behind * u
        if not self._free_segment(ant, spot):
            return subgoal_direction(self.maze, ant, spot)
        d = _unit(spot - ant)
        dist = float(np.linalg.norm(rel))
        if dist < self.clearance:  # too close while not lined up: step away from the ball as well
            d = _unit(d + 2.0 * (self.clearance - dist) / self.clearance * rel / (dist + 1e-6))
        return d

    def act(self, global_obs: np.ndarray, goal_xy: np.ndarray) -> np.ndarray:
        global_obs = np.asarray(global_obs, dtype=np.float64)
        return self.expert(global_obs, self.direction(global_obs, goal_xy))
