"""AntSoccer dribbling: a push controller over the directional ant expert, seen through the ant's symmetry.

Why the plain planner fails: the ball (radius 0.25 m, ogbench's default friction 1 / 0.5 / 0.5 with condim 6,
so it barely rolls and stops within ~0.3 s once released) only moves while it is pushed, and the walking
expert steps over it or deflects it from most contact points. Measured on an open floor: the expert does push
the ball steadily when the ball sits just ahead of its gait's front (body +x, ball at body (0.8, -0.3)) and it
walks slowly (speed command 0.3-0.5) while steering to keep the ball there, about 0.4 m/s of ball speed; from
the other three sides of its body it barely moves the ball. The expert also degrades when its yaw is far from
the yaw it was trained around (0) and cannot be told to turn.

``SymmetricWalker`` removes both limits without retraining: the ant is exactly 4-fold symmetric about its
torso's z axis (legs at 45 + 90 k degrees, hip axes z, ankle axes alternating +/-90 deg from the leg with
mirrored ranges), so relabelling the legs (with the ankle signs) and rotating the world makes the expert see a
physically identical state in which its front is any of the four body sides and its yaw is within +-45 deg of
0 (``quarter=True``, the default: the world turns by multiples of 90 deg; ``quarter=False`` turns it to yaw 0
exactly, which pushed slightly worse in pilots). The controller
then never has to turn the ant: it pushes with whichever of the four fronts points nearest the ball's target
(at most 45 deg off), leaning the push up to ``th`` toward it.

``DribbleController.act``: the ball's target is the goal (when the straight path is free) or ogbench's oracle
subgoal from the ball's cell; u is the unit vector ball -> target. *Push* while the ball is in the pocket of the
chosen front: walk along the front at speed s0 + Kx (ahead error) (capped at smax), steering K x (lateral
error) to keep the ball at ``c`` in the front's frame. Otherwise *approach*: the funnel planner (``plan_aim``)
over the push line through the pocket, full speed far from the staging point and ``slow`` near it, ogbench's
maze oracle when a wall is in the way. When the ant has walked onto the ball (ball under its front) it *backs
off* straight behind it (speed ``backoff``) instead of walking around it.

With a learned ``dribbler`` (``mango_loco.expert.learned_dribbler``, trained by ``mango expert train --task dribble``)
the funnel planner gives it its walking direction (ogbench's maze oracle around walls) and it picks the joints.
"""

from __future__ import annotations

import numpy as np

from mango_loco.navigation import plan_aim, plan_direction, subgoal_direction
from mango_loco.partitions import joint_slices

from .geometry import qmul, qz, rot as _rot, unit as _unit, wrap as _wrap, yaw_of


# Ankle joint axis = leg direction rotated by +90 deg (sign +1) or -90 deg (sign -1; those legs' ranges are negated).
_ANKLE_SIGN = {1: 1.0, 2: -1.0, 3: -1.0, 4: 1.0}


class SymmetricWalker:
    """The walking expert through the ant's 4-fold symmetry: ``walker(global_obs, direction, k)`` is the action
    that makes the ant walk as the expert does, but with the expert's front (its body +x) on the actual body
    side at k x 90 deg, and the world rotated so that the expert sees yaw 0 (``quarter``: yaw within +-45 deg,
    the world turned by a multiple of 90 deg).

    Leg i of the ant (hip_i, ankle_i) sits at 45 + 90 (i - 1) deg. With the body frame turned by k x 90 deg,
    the expert's leg i is the actual leg j = i + k (mod 4); hips map as they are, ankles with the sign
    ``_ANKLE_SIGN[i] * _ANKLE_SIGN[j]``; the free joint's angular velocity (body frame) turns with the body
    frame, its linear velocity (world frame) and the direction with the world.
    """

    def __init__(self, model, expert, quarter: bool = True):
        import mujoco  # where a model is in hand, as in mango_loco.partitions (mujoco reads MUJOCO_GL on import)

        self.expert, self.quarter = expert, quarter
        sl = joint_slices(model, observes_qvel=True)
        self.q_root, self.v_root = sl[("qpos", "root")], sl[("qvel", "root")]
        self.q_hip = {i: int(sl[("qpos", f"hip_{i}")][0]) for i in range(1, 5)}
        self.q_ankle = {i: int(sl[("qpos", f"ankle_{i}")][0]) for i in range(1, 5)}
        self.v_hip = {i: int(sl[("qvel", f"hip_{i}")][0]) for i in range(1, 5)}
        self.v_ankle = {i: int(sl[("qvel", f"ankle_{i}")][0]) for i in range(1, 5)}
        joint_of = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, model.actuator_trnid[a, 0])
                    for a in range(model.nu)]
        self.a_hip = {i: joint_of.index(f"hip_{i}") for i in range(1, 5)}
        self.a_ankle = {i: joint_of.index(f"ankle_{i}") for i in range(1, 5)}

    def yaw(self, global_obs: np.ndarray) -> float:
        return yaw_of(np.asarray(global_obs)[self.q_root[3:7]])

    def virtual_obs(self, global_obs: np.ndarray, k: int) -> tuple[np.ndarray, float]:
        """(the observation the expert sees with front k, the world rotation applied to it)."""
        g = np.asarray(global_obs, dtype=np.float64)
        o = g.copy()
        quat = qmul(g[self.q_root[3:7]], qz(k * np.pi / 2))
        turn = yaw_of(quat)
        if self.quarter:  # keep the yaw within +-45 deg, as the expert walked in training, instead of at 0
            turn = float(np.round(turn / (np.pi / 2)) * np.pi / 2)
        quat = qmul(qz(-turn), quat)
        o[self.q_root[3:7]] = quat if quat[0] >= 0 else -quat  # same rotation; the expert saw w > 0
        vel = g[self.v_root]
        o[self.v_root[:2]] = _rot(-turn) @ vel[:2]
        o[self.v_root[3:5]] = _rot(-k * np.pi / 2) @ vel[3:5]
        for i in range(1, 5):
            j = (i - 1 + k) % 4 + 1
            sign = _ANKLE_SIGN[i] * _ANKLE_SIGN[j]
            o[self.q_hip[i]], o[self.v_hip[i]] = g[self.q_hip[j]], g[self.v_hip[j]]
            o[self.q_ankle[i]], o[self.v_ankle[i]] = sign * g[self.q_ankle[j]], sign * g[self.v_ankle[j]]
        return o, turn

    def __call__(self, global_obs: np.ndarray, direction: np.ndarray, k: int = 0) -> np.ndarray:
        o, turn = self.virtual_obs(global_obs, k)
        virtual = self.expert(o, _rot(-turn) @ np.asarray(direction, dtype=np.float64))
        action = np.empty_like(virtual)
        for i in range(1, 5):
            j = (i - 1 + k) % 4 + 1
            action[self.a_hip[j]] = virtual[self.a_hip[i]]
            action[self.a_ankle[j]] = _ANKLE_SIGN[i] * _ANKLE_SIGN[j] * virtual[self.a_ankle[i]]
        return action


class DribbleController:
    """``act(global_obs, goal_xy) -> 8-d action`` moving the ball to ``goal_xy`` (see the module docstring).

    ``expert`` is the walking ExpertController; ``dribbler`` (optional) a ``LearnedDribbler`` driven by the
    funnel planner instead, within ``handover`` m of the ball (4 m once dribbling; the range it was trained
    on); farther away the walking expert follows the same planner to the ball. ``direction(global_obs,
    goal_xy)`` is the world-frame command (length = speed command) that ``act`` gives the walker for the same
    observation. The controller keeps a little state (pushing or not, which front) and resets it by itself
    when the goal changes or the ant jumps.
    """

    def __init__(self, maze, expert, dribbler=None, c=(0.8, -0.3), K: float = 3.0, s0: float = 0.3,
                 Kx: float = 1.0, smax: float = 0.7, th: float = 0.35, lose_yaw: float = np.radians(55),
                 switch_at: float = np.radians(55), stage: float = 0.7, near: float = 1.5, slow: float = 0.4,
                 enter_lat: float = 0.5, lose_lat: float = 0.8, smin: float = 0.1, lose_x: float = 0.2,
                 quarter: bool = True, body_margin: float = 0.7, backoff: float = 0.5, handover: float = 3.0,
                 **plan_kw):
        self.maze, self.expert, self.dribbler, self.plan_kw = maze, expert, dribbler, plan_kw
        sl = joint_slices(maze.model, observes_qvel=True)
        self.ant_xy = sl[("qpos", "root")][:2]
        self.ball_xy = sl[("qpos", "ball_root")][:2]
        self.walker = SymmetricWalker(maze.model, expert, quarter)
        self.c = np.asarray(c, dtype=np.float64)
        self.K, self.s0, self.Kx, self.smax, self.th = K, s0, Kx, smax, th
        self.lose_yaw, self.switch_at, self.stage, self.near, self.slow = lose_yaw, switch_at, stage, near, slow
        self.enter_lat, self.lose_lat, self.smin, self.lose_x = enter_lat, lose_lat, smin, lose_x
        self.body_margin = body_margin  # the ant's half-width, for straight walks past wall corners
        self.backoff = backoff
        # A learned dribbler was trained with the ball 0.5-4 m away: the walker brings the ant that close first.
        self.handover = handover
        self.reset()

    def reset(self):
        self.pushing, self.front, self.mode = False, None, "approach"
        self._last_ant = self._last_goal = None
        self._cache = None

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

    def _out_of_walls(self, aim, ball):
        """(aim point, whether it moved): an aim in (or at) a wall slides toward the ball until it is free;
        one still in a wall or outside the maze after 2 m becomes the ball itself."""
        moved = False
        for _ in range(10):
            if self._free_segment(aim, aim, margin=0.5):
                break
            aim, moved = aim + 0.2 * _unit(ball - aim), True
        else:
            if not self._free_segment(aim, aim):
                aim = np.array(ball, dtype=np.float64)
        return aim, moved

    def _funnel(self, ant, ball, u):
        aim, moved = self._out_of_walls(plan_aim(ant, ball, u, **self.plan_kw)[0], ball)
        if not self._free_segment(ant, aim, margin=self.body_margin):
            return subgoal_direction(self.maze, ant, aim)
        return _unit(aim - ant) if moved else plan_direction(ant, ball, u, **self.plan_kw)

    def _plan(self, g: np.ndarray, goal_xy: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, int]:
        """(world-frame command for the walker, front k) for the ball's target direction ``u``; updates the
        push state."""
        ant, ball = g[self.ant_xy], g[self.ball_xy]
        if (self._last_goal is None or np.linalg.norm(goal_xy - self._last_goal) > 1e-6
                or np.linalg.norm(ant - self._last_ant) > 1.0):
            self.pushing, self.front = False, None  # a new episode or a new goal
        self._last_ant, self._last_goal = ant.copy(), goal_xy.copy()
        if self.dribbler is not None:
            near = self.handover + (1.0 if self.mode == "dribble" else 0.0)  # hysteresis
            self.mode = "dribble" if np.linalg.norm(ball - ant) < near else "approach"
            return self._funnel(ant, ball, u), 0
        psi, phi_u = self.walker.yaw(g), float(np.arctan2(u[1], u[0]))
        errs = [abs(_wrap(phi_u - psi - k * np.pi / 2)) for k in range(4)]
        if self.pushing and errs[self.front] > self.lose_yaw:
            self.pushing = False
        if self.front is None or (not self.pushing and errs[self.front] > self.switch_at):
            self.front = int(np.argmin(errs))
        front = psi + self.front * np.pi / 2
        phi = front + float(np.clip(_wrap(phi_u - front), -self.th, self.th))
        frame = _rot(phi)
        rb = frame.T @ (ball - ant)  # the ball in the push frame
        ex, ey = rb[0] - self.c[0], rb[1] - self.c[1]
        if self.pushing:
            self.pushing = self.lose_x < rb[0] < 2.5 and abs(ey) < self.lose_lat
        else:
            self.pushing = 0.3 < rb[0] < 2.0 and abs(ey) < self.enter_lat
        if self.pushing:
            self.mode = "push"
            speed = float(np.clip(self.s0 + self.Kx * ex, self.smin, self.smax))
            return max(abs(speed), 0.1) * (frame @ _unit(np.array([speed, abs(speed) * self.K * ey]))), self.front
        if self.backoff and abs(ey) < self.lose_lat and -0.3 < rb[0] < 0.5:
            self.mode = "back off"  # on top of the ball: step straight back behind it instead of walking around
            return self.backoff * (frame @ _unit(np.array([-1.0, self.K * ey]))), self.front
        self.mode = "approach"
        line_ball = ball - frame @ np.array([0.0, self.c[1]])  # the push line passes through the pocket
        v = frame[:, 0]
        kw = dict(behind=self.c[0] + self.stage, push_through=-self.c[0])
        kw.update(self.plan_kw)
        aim, moved = self._out_of_walls(plan_aim(ant, line_ball, v, **kw)[0], ball)
        if not self._free_segment(ant, aim, margin=self.body_margin):
            d = subgoal_direction(self.maze, ant, aim)
        else:
            d = _unit(aim - ant) if moved else plan_direction(ant, line_ball, v, **kw)
        staging = line_ball - v * (self.c[0] + self.stage)
        return (self.slow if np.linalg.norm(staging - ant) < self.near else 1.0) * d, self.front

    def _cached_plan(self, global_obs, goal_xy):
        g = np.asarray(global_obs, dtype=np.float64)
        goal = np.asarray(goal_xy, dtype=np.float64)
        key = (g.tobytes(), goal.tobytes())
        if self._cache is None or self._cache[0] != key:
            ball = g[self.ball_xy]
            u = _unit(self.ball_target(ball, goal) - ball)
            self._cache = (key, self._plan(g, goal, u), u)
        return g, self._cache[1], self._cache[2]

    def direction(self, global_obs: np.ndarray, goal_xy: np.ndarray) -> np.ndarray:
        return self._cached_plan(global_obs, goal_xy)[1][0]

    def act(self, global_obs: np.ndarray, goal_xy: np.ndarray) -> np.ndarray:
        g, (d, k), u = self._cached_plan(global_obs, goal_xy)
        if self.dribbler is not None:
            return self.dribbler(g, d, u) if self.mode == "dribble" else self.expert(g, d)
        return self.walker(g, d, k)
