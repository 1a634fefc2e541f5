"""The learned AntSoccer dribbler: its heading-frame input, its training task and its evaluation.

Input (35), all in the ant's *heading frame* (the world turned by minus the torso's yaw, so the policy never
sees its absolute yaw and one skill covers every heading): the walking expert's 27-d state with the yaw taken
out of the torso quaternion and the root's xy velocity turned ‖ the planner's walking direction (2, the
walking expert's direction slot) ‖ ball - ant (2) ‖ ball velocity (2) ‖ u, the unit direction from the ball to
its target (2). The first 29 inputs are the walking expert's, so ``mango expert train --task dribble`` starts
the actor as the walker (new inputs with zero weights): at step 0 it walks the planner's direction.

Training task (``make_dribble_env``): ogbench's ``online-antball-v0`` (the maze ant and the soccer ball on an
open floor) with its own reward, 10 x (2.5 x ball-goal progress + ant-ball progress) per 0.1 s step, but
episodes shaped like AntSoccer's: the ball 0.5-4 m from the ant in any direction, the goal 6-14 m from the
ball, a new goal each time the ball arrives, 400 steps, ending when the ant falls or climbs the ball.
"""

from __future__ import annotations

from pathlib import Path

import gymnasium
import numpy as np

from mango_loco.navigation import plan_direction
from mango_loco.partitions import joint_slices
from mango_loco.tasks import make_ogbench

from ..ogbench_seeding import seed_global_numpy
from .geometry import qmul, qz, rot, unit, yaw_of

# .policy is imported inside the functions that need a network: it imports torch (10-13 s, loaded 2-core machine),
# and the oracle imports this module for the dribbler's checkpoint path

DRIBBLE_OBS_DIM = 27 + 2 + 2 + 2 + 2
DEFAULT_DRIBBLER = Path(__file__).resolve().parents[2] / "assets" / "ant_expert_dribble.pt"
EPISODE_STEPS = 400


class DribblerInput:
    """Builds the 35-d heading-frame input from a global ``qpos ‖ qvel`` observation of any model holding the
    ant and the ball (ogbench's antsoccer mazes or ``online-antball-v0``), joints looked up by name."""

    def __init__(self, model):
        from .policy import ant_state_index

        self.state_index, self.ctrl_index = ant_state_index(model)
        sl = joint_slices(model, observes_qvel=True)
        self.ant_xy, self.quat = sl[("qpos", "root")][:2], sl[("qpos", "root")][3:7]
        self.ball_xy, self.ball_vxy = sl[("qpos", "ball_root")][:2], sl[("qvel", "ball_root")][:2]
        # Positions of the quaternion and the root's xy velocity inside the 27-d expert state.
        where = {int(j): i for i, j in enumerate(self.state_index)}
        self.s_quat = [where[int(j)] for j in self.quat]
        self.s_vxy = [where[int(j)] for j in sl[("qvel", "root")][:2]]

    def __call__(self, global_obs: np.ndarray, walk_dir: np.ndarray, u: np.ndarray) -> np.ndarray:
        g = np.asarray(global_obs, dtype=np.float64)
        yaw = yaw_of(g[self.quat])
        q = qmul(qz(-yaw), g[self.quat])  # the torso's orientation with its yaw taken out
        to_heading = rot(-yaw)
        state = g[self.state_index]
        state[self.s_quat] = q if q[0] >= 0 else -q
        state[self.s_vxy] = to_heading @ state[self.s_vxy]
        ball_rel = g[self.ball_xy] - g[self.ant_xy]
        return np.concatenate([state, to_heading @ walk_dir, to_heading @ ball_rel, to_heading @ g[self.ball_vxy],
                               to_heading @ u])

    def ant_ball(self, global_obs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        g = np.asarray(global_obs, dtype=np.float64)
        return g[self.ant_xy], g[self.ball_xy]


class LearnedDribbler:
    """``dribbler(global_obs, walk_dir, u) -> 8-d action`` (actuator order) of a 35-input policy."""

    def __init__(self, policy, model, info: dict | None = None):
        self.policy, self.inputs, self.info = policy, DribblerInput(model), info or {}

    def __call__(self, global_obs, walk_dir, u) -> np.ndarray:
        out = self.policy(self.inputs(global_obs, np.asarray(walk_dir, float), np.asarray(u, float)))
        action = np.empty_like(out)
        action[self.inputs.ctrl_index] = out  # policy output order -> the model's actuator order
        return action


def load_dribbler(path=None, model=None) -> LearnedDribbler:
    """The dribbling policy (default: the committed ``assets/ant_expert_dribble.pt``) for ``model``'s layout
    (default: ogbench's antsoccer-arena)."""
    from .policy import NumpyPolicy, load_actor

    actor, payload = load_actor(DEFAULT_DRIBBLER if path is None else path)
    if payload["obs_dim"] != DRIBBLE_OBS_DIM:
        raise ValueError(f"{path or DEFAULT_DRIBBLER} is a {payload['obs_dim']}-input policy, not the "
                         f"{DRIBBLE_OBS_DIM}-input dribbler; train one with `mango expert train --task dribble`")
    if model is None:
        env = make_ogbench("antsoccer-arena-v0")
        model = env.unwrapped.model
        env.close()
    info = {k: payload[k] for k in ("steps", "hidden", "layers", "config")}
    return LearnedDribbler(NumpyPolicy(actor), model, info)


# --- the training task -----------------------------------------------------------------------------------

def make_dribble_env(episode_steps: int = EPISODE_STEPS):
    """The dribbling task (module docstring) as a gymnasium env whose observation is the dribbler's input and
    whose action is the policy's output order."""
    class DribbleTask(gymnasium.Wrapper):
        def __init__(self, env):
            super().__init__(env)
            self.inputs = DribblerInput(env.unwrapped.model)
            self.observation_space = gymnasium.spaces.Box(-np.inf, np.inf, (DRIBBLE_OBS_DIM,), np.float64)
            self.rng = np.random.default_rng(0)

        def _global(self):
            d = self.env.unwrapped.data
            return np.concatenate([d.qpos, d.qvel])

        def _new_goal(self, ball):
            angle, dist = self.rng.uniform(-np.pi, np.pi), self.rng.uniform(6.0, 14.0)
            self.env.unwrapped.set_goal(ball + dist * np.array([np.cos(angle), np.sin(angle)]))

        def _obs(self):
            g = self._global()
            ant, ball = self.inputs.ant_ball(g)
            u = unit(np.asarray(self.env.unwrapped.cur_goal_xy) - ball)
            return self.inputs(g, plan_direction(ant, ball, u), u)

        def reset(self, *, seed=None, options=None):
            if seed is not None:
                self.rng = np.random.default_rng(seed)
                seed_global_numpy(seed % 2**32)  # ogbench places its own start from numpy's global RNG
            self.env.reset(seed=seed, options=options)
            base = self.env.unwrapped
            ant, _ = base.get_agent_ball_xy()
            angle, dist = self.rng.uniform(-np.pi, np.pi), self.rng.uniform(0.5, 4.0)
            ball = ant + dist * np.array([np.cos(angle), np.sin(angle)])
            base.set_agent_ball_xy(ant, ball)
            self._new_goal(ball)
            return self._obs(), {}

        def step(self, action):
            ctrl = np.empty(8)
            ctrl[self.inputs.ctrl_index] = action  # policy output order -> actuator order
            _, reward, terminated, truncated, info = self.env.step(ctrl)
            if info.get("success"):
                self._new_goal(self.env.unwrapped.get_agent_ball_xy()[1])
            return self._obs(), reward, terminated, truncated, info

    # ogbench renders once in its constructor (to place its camera), so a render mode is required.
    env = make_ogbench("online-antball-v0", render_mode="rgb_array", width=32, height=32,
                       max_episode_steps=episode_steps)
    return DribbleTask(env)


def evaluate_dribble(policy, episodes: int = 10, seed: int = 0) -> tuple[float, int]:
    """(mean speed of the ball toward its current goal in m/s, number of falls) over ``episodes`` deterministic
    episodes of the training task; goals reached count their full progress."""
    env = make_dribble_env()
    base = env.unwrapped
    progress, steps, falls = 0.0, 0, 0
    for ep in range(episodes):
        obs, _ = env.reset(seed=seed + ep)
        while True:
            before = np.linalg.norm(base.get_agent_ball_xy()[1] - base.cur_goal_xy)
            goal = np.array(base.cur_goal_xy)
            obs, _, term, trunc, _ = env.step(policy(obs))
            progress += before - np.linalg.norm(base.get_agent_ball_xy()[1] - goal)
            steps += 1
            if term or trunc:
                falls += int(term)
                break
    env.close()
    return progress / (steps * base.dt), falls
