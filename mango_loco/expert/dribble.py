"""AntSoccer dribbling: a planner over the directional ant expert, optionally with a learned dribbler.

Planner (``plan_direction``): the ball's target is ogbench's oracle subgoal from the ball's cell toward the
goal (the goal itself in the goal's cell), u the unit vector ball -> target. Behind the ball, the ant follows
a funnel whose aim point slides from behind the ball (far off the push line) to past it (on the line), so it
closes in on the line and walks through the ball; beside or in front of it, the ant walks around it on the
side it is on. Walls are handled by the maze oracle when the straight walk is blocked.

The walking expert alone steps over the ball more often than it pushes it, so the dribbler is the walking
expert fine-tuned with SAC on ogbench's ``online-antball-v0`` (its shaped reward: ball toward goal, ant
toward ball), seeing the planner's direction plus the ball: input (33) = ant state (27) ‖ planner
direction (2) ‖ ball - ant xy (2) ‖ u (2). Train it with ``mango expert train --task dribble``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from mango_loco.oracle import subgoal_direction

DRIBBLE_OBS_DIM = 27 + 2 + 2 + 2
DEFAULT_DRIBBLER = Path(__file__).resolve().parents[2] / "assets" / "ant_expert_dribble.pt"


def _unit(v: np.ndarray) -> np.ndarray:
    return v / (np.linalg.norm(v) + 1e-6)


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
    d = _unit(aim - ant)
    rel = ant - ball
    dist = float(np.linalg.norm(rel))
    if wrong_side and dist < clearance:  # too close on the wrong side: step away from the ball too
        d = _unit(d + 2.0 * (clearance - dist) / clearance * rel / (dist + 1e-6))
    return d


class DribbleController:
    """``act(global_obs, goal_xy) -> 8-d action`` moving the ball to ``goal_xy``.

    ``expert`` is the walking ExpertController; ``dribbler`` (optional) the fine-tuned dribbling policy, an
    ExpertController over the 33-d dribble input. Without a dribbler the walking expert follows the planner.
    """

    def __init__(self, maze, expert, dribbler=None, **plan_kw):
        from mango_loco.partitions import joint_slices

        self.maze, self.expert, self.dribbler, self.plan_kw = maze, expert, dribbler, plan_kw
        sl = joint_slices(maze.model, observes_qvel=True)
        self.ant_xy = sl[("qpos", "root")][:2]
        self.ball_xy = sl[("qpos", "ball_root")][:2]

    def ball_target(self, ball_xy: np.ndarray, goal_xy: np.ndarray) -> np.ndarray:
        maze = self.maze
        # Straight at the goal when nothing is in the way (cell-centre subgoals zig-zag in the open arena).
        if maze.xy_to_ij(ball_xy) == maze.xy_to_ij(goal_xy) or self._free_segment(ball_xy, goal_xy, margin=0.6):
            return np.asarray(goal_xy, dtype=np.float64)
        return np.asarray(maze.get_oracle_subgoal(ball_xy, goal_xy)[0], dtype=np.float64)

    def _free_segment(self, a: np.ndarray, b: np.ndarray, margin: float = 0.0) -> bool:
        """Whether the straight path a -> b, widened by ``margin`` on each side, stays in free cells (every 0.5 m)."""
        n = int(np.linalg.norm(b - a) / 0.5) + 2
        shape = self.maze.maze_map.shape
        normal = _unit(np.array([a[1] - b[1], b[0] - a[0]]))
        for t in np.linspace(0.0, 1.0, n):
            for off in ((0.0, -margin, margin) if margin else (0.0,)):
                i, j = self.maze.xy_to_ij(a + t * (b - a) + off * normal)
                if not (0 <= i < shape[0] and 0 <= j < shape[1]) or self.maze.maze_map[i, j] != 0:
                    return False
        return True

    def _inputs(self, global_obs, goal_xy):
        ant = np.asarray(global_obs[self.ant_xy], dtype=np.float64)
        ball = np.asarray(global_obs[self.ball_xy], dtype=np.float64)
        u = _unit(self.ball_target(ball, np.asarray(goal_xy, dtype=np.float64)) - ball)
        aim, _ = plan_aim(ant, ball, u, **self.plan_kw)
        if not self._free_segment(ant, aim):
            d = subgoal_direction(self.maze, ant, aim)
        else:
            d = plan_direction(ant, ball, u, **self.plan_kw)
        return ant, ball, u, d

    def direction(self, global_obs: np.ndarray, goal_xy: np.ndarray) -> np.ndarray:
        return self._inputs(np.asarray(global_obs, dtype=np.float64), goal_xy)[3]

    def act(self, global_obs: np.ndarray, goal_xy: np.ndarray) -> np.ndarray:
        global_obs = np.asarray(global_obs, dtype=np.float64)
        ant, ball, u, d = self._inputs(global_obs, goal_xy)
        if self.dribbler is None:
            return self.expert(global_obs, d)
        return self.dribbler(global_obs, np.concatenate([d, ball - ant, u]))


def load_dribbler(path=None, model=None):
    """The fine-tuned dribbling policy as an ExpertController over its 33-d input (default: the committed one)."""
    from . import ExpertController
    from .policy import NumpyPolicy, ant_state_index, load_actor

    actor, payload = load_actor(DEFAULT_DRIBBLER if path is None else path)
    if payload["obs_dim"] != DRIBBLE_OBS_DIM:
        raise ValueError(f"{path or DEFAULT_DRIBBLER} is a {payload['obs_dim']}-input policy, not the "
                         f"{DRIBBLE_OBS_DIM}-input dribbler; train one with `mango expert train --task dribble`")
    state_index, ctrl_index = ant_state_index(model) if model is not None else (None, None)
    info = {k: payload[k] for k in ("steps", "hidden", "layers", "config")}
    return ExpertController(NumpyPolicy(actor), state_index, ctrl_index, info)


# --- the training task: ogbench's online-antball-v0 with the planner's inputs ------------------------------

def make_dribble_env():
    """ogbench's ``online-antball-v0`` (ant near the origin, ball within 2 m, goal within 12 m, 200 steps;
    reward = 10 x (2.5 x ball-goal progress + ant-ball progress); the ant terminates when it falls or climbs
    the ball) with the dribbler's 33-d observation."""
    import gymnasium
    import ogbench.online_locomotion  # noqa: F401

    from .policy import ant_state_index

    class DribbleTask(gymnasium.ObservationWrapper):
        def __init__(self, env):
            super().__init__(env)
            m = env.unwrapped.model
            from mango_loco.partitions import joint_slices

            self.state_index, self.ctrl_index = ant_state_index(m)
            sl = joint_slices(m, observes_qvel=True)
            self.ball_xy = sl[("qpos", "ball_root")][:2]
            self.observation_space = gymnasium.spaces.Box(-np.inf, np.inf, (DRIBBLE_OBS_DIM,), np.float64)

        def observation(self, _):
            d = self.env.unwrapped.data
            full = np.concatenate([d.qpos, d.qvel])
            ant, ball = d.qpos[:2].copy(), full[self.ball_xy]
            u = _unit(np.asarray(self.env.unwrapped.cur_goal_xy) - ball)
            return np.concatenate([full[self.state_index], plan_direction(ant, ball, u), ball - ant, u])

        def step(self, action):
            ctrl = np.empty(8)
            ctrl[self.ctrl_index] = action  # policy output order -> actuator order
            return super().step(ctrl)

    # ogbench renders once in its constructor (to place its camera), so a render mode is required.
    return DribbleTask(gymnasium.make("online-antball-v0", render_mode="rgb_array", width=32, height=32))


def evaluate_dribble(policy, episodes: int = 10, seed: int = 0) -> tuple[float, int]:
    """(success rate of moving the ball within 0.5 m of the goal in 200 steps, number of falls)."""
    env = make_dribble_env()
    np.random.seed(seed)  # ogbench draws the ant/ball/goal placement from the global numpy RNG
    wins, falls = 0, 0
    for ep in range(episodes):
        obs, _ = env.reset(seed=seed + ep)
        while True:
            obs, _, term, trunc, info = env.step(policy(obs))
            if info.get("success"):
                wins += 1
                break
            if term or trunc:
                falls += int(term)
                break
    env.close()
    return wins / episodes, falls
