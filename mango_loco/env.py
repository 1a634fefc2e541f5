"""PettingZoo ParallelEnv over an ogbench locomotion maze, factorized into agents by ``partitions``.

The maze, teleporters, evaluation goals and success test are ogbench's; this wrapper only cuts the
observation into local views, assembles the agents' actions into the simulator's actuator order and
re-expresses rewards in the goal-conditioned convention (0 at the goal, -1 elsewhere).
"""

from __future__ import annotations

import numpy as np
from gymnasium.spaces import Box
from pettingzoo import ParallelEnv

from mango_core.env_api import agent_action, check_flag, check_open, reset_options

from . import partitions, tasks
from .ogbench_seeding import ResetSeeds, seeded_reset

RESET_OPTIONS = ("task_id", "task_info", "render_goal")  # what ogbench's maze reset reads


def _is_int(value) -> bool:
    return isinstance(value, (int, np.integer)) and not isinstance(value, bool)  # True is an int to Python only


VIDEO_SHADOW_SIZE = 1024
MAX_RENDER_SIDE = 4096  # pixels: beyond what GL renderbuffers are sure to take
# the cells a reset's task_info places things in, by family (what ogbench's reset reads)
TASK_INFO_CELLS = {"antsoccer": ("agent_init_ij", "ball_init_ij", "goal_ij")}
MAZE_CELLS = ("init_ij", "goal_ij")


class MultiAgentMazeEnv(ParallelEnv):
    metadata = {"name": "mango_loco", "render_modes": ["rgb_array"], "is_parallelizable": True}

    def __init__(self, name: str, agent_conf: str, render_width: int = 200, render_height: int = 200, **ogbench_kwargs):
        self._closed = False
        self.task_name = name
        self.family = tasks.family(name)
        tasks.check_conf(name, agent_conf)
        self.agent_conf = agent_conf
        sizes = {"render_width": render_width, "render_height": render_height}
        if ogbench_kwargs.get("max_episode_steps") is not None:  # None: the task's own limit
            sizes["max_episode_steps"] = ogbench_kwargs["max_episode_steps"]
        for arg, value in sizes.items():
            if not (_is_int(value) and value >= 1):
                raise ValueError(f"{arg} must be a positive integer, got {value!r}")
            if arg != "max_episode_steps" and value > MAX_RENDER_SIDE:
                raise ValueError(f"{arg} must be at most {MAX_RENDER_SIDE} pixels, got {value!r}")

        self._env = tasks.make_ogbench(
            tasks.ogbench_env_id(name), render_mode="rgb_array", width=render_width, height=render_height, **ogbench_kwargs
        )
        self.maze = self._env.unwrapped  # ogbench MazeEnv/BallEnv: oracle subgoals, xy helpers, task infos
        # The mazes' two lights draw 4096 x 4096 shadow maps for every frame; Mesa's software renderer spends
        # most of a 200 x 200 frame on them (pointmaze 295 against 97 ms on the Intel Xeon, beside two
        # trainings). At 1024 the frames differ by about 0.01 of a grey level on average
        # (benchmarks/env_step.py). Set before ogbench makes its renderer, on the first render.
        self.maze.model.vis.quality.shadowsize = VIDEO_SHADOW_SIZE
        self.render_mode = "rgb_array"
        self.max_episode_steps = self._env.spec.max_episode_steps
        self.partition = partitions.resolve(self.family, agent_conf, self.maze.model)

        self.possible_agents = [f"agent_{i}" for i in range(self.partition.num_agents)]
        self.agents: list[str] = []
        self._obs_spaces = {
            a: Box(-np.inf, np.inf, shape=(len(idx),), dtype=np.float64)
            for a, idx in zip(self.possible_agents, self.partition.obs_index)
        }
        self._act_spaces = {
            a: Box(-1.0, 1.0, shape=(len(idx),), dtype=np.float32)
            for a, idx in zip(self.possible_agents, self.partition.action_index)
        }
        self.global_obs = None
        self.global_goal = None

    def observation_space(self, agent):  # PettingZoo wants the same object each call: the dict's
        return self._obs_spaces[agent]

    def action_space(self, agent):
        return self._act_spaces[agent]

    @property
    def num_tasks(self) -> int:
        return self.maze.num_tasks

    def _split(self, global_vec: np.ndarray) -> dict[str, np.ndarray]:
        return dict(zip(self.possible_agents, self.partition.local_obs(global_vec)))

    def reset(self, seed=None, options=None):
        check_open(self._closed, "reset", self.task_name, "mango_loco.make_env")
        options = reset_options(options, RESET_OPTIONS, self.task_name)
        task_id = options.get("task_id")
        if "task_id" in options and not (_is_int(task_id) and 1 <= task_id <= self.num_tasks):
            raise ValueError(f"task_id must be an integer in 1..{self.num_tasks} for {self.task_name} (leave it out "
                             f"for a random goal), got {task_id!r}")
        if "task_info" in options and "task_id" not in options:  # ogbench reads it only without a task_id
            self._check_task_info(options["task_info"])
        if "render_goal" in options:
            check_flag(options["render_goal"], "options['render_goal']")
        if seed is not None and not (_is_int(seed) and seed >= 0):
            raise ValueError(f"seed must be a non-negative integer or None, got {seed!r}")
        # a seeded reset seeds every RNG ogbench draws from, not only the env's (mango_loco/ogbench_seeding.py)
        ob, info = seeded_reset(self._env, None if seed is None else ResetSeeds.same(seed), options)
        self.agents = list(self.possible_agents)
        self.global_obs = ob
        self.global_goal = info["goal"]
        local_goals = self._split(self.global_goal)
        infos = {a: {"goal": local_goals[a], "success": 0.0} for a in self.agents}
        return self._split(ob), infos

    def _check_task_info(self, info):
        """A task of one's own: a dict of the maze cells ogbench places the agent, ball and goal in, each a free
        (i, j) cell of the maze map."""
        cells = TASK_INFO_CELLS.get(self.family, MAZE_CELLS)
        if not isinstance(info, dict) or not set(cells) <= set(info):
            raise ValueError(f"options['task_info'] must be a dict with the cells {', '.join(cells)} (each (i, j) in the "
                             f"maze map), got {info!r}; or pass task_id 1..{self.num_tasks}")
        grid = self.maze.maze_map
        for key in cells:
            ij = info[key]
            ok = isinstance(ij, (tuple, list, np.ndarray)) and len(ij) == 2 and all(_is_int(v) for v in ij)
            if not (ok and 0 <= ij[0] < grid.shape[0] and 0 <= ij[1] < grid.shape[1] and grid[ij[0], ij[1]] == 0):
                raise ValueError(f"options['task_info'][{key!r}] must be a free (i, j) cell of the "
                                 f"{grid.shape[0]} x {grid.shape[1]} maze map, got {ij!r}")

    def state(self) -> np.ndarray:
        return np.array(self.global_obs)

    def global_action(self, actions: dict) -> np.ndarray:
        """Validate a dict of per-agent actions and scatter it into the simulator's 8-d (or 2-d) action."""
        if not isinstance(actions, dict):
            raise ValueError(f"actions must be a dict with the keys {self.agents}, got {type(actions).__name__}")
        if len(actions) != len(self.agents) or any(a not in actions for a in self.agents):
            missing = sorted(set(self.agents) - set(actions))
            extra = sorted(set(actions) - set(self.agents))
            raise ValueError(
                f"actions must have exactly the keys {self.agents} (missing: {missing}, unexpected: {extra})"
            )
        out = np.empty(self.partition.global_action_dim)
        for agent, idx in zip(self.possible_agents, self.partition.action_index):
            out[idx] = agent_action(actions[agent], agent, idx.shape)
        if not np.isfinite(out).all():  # one check on the assembled vector keeps the common path cheap
            bad = [a for a in self.possible_agents if not np.isfinite(np.asarray(actions[a], dtype=float)).all()]
            raise ValueError(f"action for {', '.join(bad)} contains NaN or inf")
        return np.clip(out, -1.0, 1.0, out=out)

    def step(self, actions):
        check_open(self._closed, "step", self.task_name, "mango_loco.make_env")
        if not self.agents:
            raise ValueError("step() called on a finished episode; call reset() first")
        ob, _, terminated, truncated, info = self._env.step(self.global_action(actions))
        self.global_obs = ob
        success = float(info["success"])
        obs = self._split(ob)
        agents = self.agents
        rewards = dict.fromkeys(agents, success - 1.0)
        terms = dict.fromkeys(agents, bool(terminated))
        truncs = dict.fromkeys(agents, bool(truncated))
        infos = {a: {"success": success} for a in agents}
        if terminated or truncated:
            self.agents = []
        return obs, rewards, terms, truncs, infos

    def render(self):
        return self._env.render()

    def close(self):
        if self._closed:
            return
        self._closed = True
        # ogbench's own mujoco.Renderer is freed only by its __del__, which at interpreter exit runs after
        # the EGL display is gone and prints "Exception ignored ... eglGetCurrentContext": free it now
        renderer = getattr(self.maze, "custom_renderer", None)
        if renderer is not None:
            renderer.close()
            self.maze.custom_renderer = None
        self._env.close()


def make_env(name: str, agent_conf: str, **kwargs) -> MultiAgentMazeEnv:
    """The multi-agent env of a locomotion task, e.g. ``make_env("antmaze-medium-navigate-v0", "2x4")``."""
    return MultiAgentMazeEnv(name, agent_conf, **kwargs)
