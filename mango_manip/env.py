"""PettingZoo ParallelEnv over the robosuite tasks: one Panda arm per agent, each seeing its own camera.

Goals are sequential: the episode starts with goal ``options["goal"]`` (default 0) active and the next goal
becomes active once the active one holds; goals that hold together at one step are credited together
(``credit.py``); ``success`` is 1 once the last goal has been reached. Each goal's
image is what each agent's camera saw when the scripted expert, run from this episode's own initial
state (same seed), first satisfied that goal's predicate; snapshots are cached per seed.

``obs`` picks what an agent observes: ``"pixels"`` (its camera), ``"pixels+proprio"`` (the camera and its
proprioception) or ``"state"`` (``state_obs.py``: its proprioception and the objects' poses, no camera drawn;
the goal is the same vector at the goal state). ``reset(options={"stage_start": k})`` starts an episode at
goal k's stage: in the expert's state where goal k-1 was first credited, with goal k active.
"""

from __future__ import annotations

import mujoco
import numpy as np
from gymnasium.spaces import Box, Dict
from pettingzoo import ParallelEnv

from mango_core.env_api import agent_action, check_finite_state, check_flag, check_open, reset_options
from mango_core.process_setup import robosuite_quiet

from . import goal_cache
from .credit import credit
from .arena import AGENT_CAMERAS, GLOBAL_CAMERA
from .expert import run_expert_episode
from .light_meshes import light_model
from .render import Camera
from .state_obs import PROPRIO_DIM, state_dim, state_vectors
from .tasks import task_spec

AGENTS = ("agent_0", "agent_1")
OBS_MODES = ("pixels", "pixels+proprio", "state")
RESET_OPTIONS = ("goal", "sequential", "goals", "images", "stage_start")


def observation_mode(obs, proprio=False) -> str:
    """``obs`` checked, with the older ``proprio=True`` read as ``obs="pixels+proprio"``."""
    if obs is None:
        return "pixels+proprio" if proprio else "pixels"
    if obs not in OBS_MODES:
        raise ValueError(f"obs must be one of {', '.join(OBS_MODES)}, got {obs!r}")
    if proprio and obs != "pixels+proprio":
        raise ValueError(f"proprio=True is obs='pixels+proprio', which obs={obs!r} contradicts; pass obs alone")
    return obs


def _is_int(value) -> bool:
    return isinstance(value, (int, np.integer)) and not isinstance(value, bool)  # True is an int to Python only


MAX_IMAGE_SIZE = 1024  # pixels per side of an agent camera (the tasks' is 64; each goal image is kept per seed)
MAX_RENDER_SIDE = 4096  # pixels: beyond what GL renderbuffers are sure to take


class BimanualEnv(ParallelEnv):
    metadata = {"name": "mango_manip", "render_modes": ["rgb_array"], "is_parallelizable": True}

    @robosuite_quiet()  # robosuite's set-up advice and controller warnings, from Python as from the CLI
    def __init__(self, name, image_size=64, render_size=(256, 256), proprio=False, effects=False, goals=True,
                 max_episode_steps=None, light=True, obs=None):
        spec = task_spec(name)
        self.obs_mode = observation_mode(obs, proprio)  # before the model is built: a typo costs no 10 s
        max_episode_steps = spec.horizon if max_episode_steps is None else max_episode_steps
        if not (_is_int(max_episode_steps) and 1 <= max_episode_steps <= spec.horizon):
            raise ValueError(f"max_episode_steps must be an integer in 1..{spec.horizon}, got {max_episode_steps!r}")
        if not (_is_int(image_size) and 1 <= image_size <= MAX_IMAGE_SIZE):
            raise ValueError(f"image_size must be a positive integer (pixels per side) of at most {MAX_IMAGE_SIZE}, "
                             f"got {image_size!r}")
        if not (isinstance(render_size, (tuple, list)) and len(render_size) == 2
                and all(_is_int(v) and 1 <= v <= MAX_RENDER_SIDE for v in render_size)):
            raise ValueError(f"render_size must be (width, height), two positive integers of at most {MAX_RENDER_SIDE}, "
                             f"got {render_size!r}")
        for flag, value in (("proprio", proprio), ("effects", effects), ("goals", goals), ("light", light)):
            check_flag(value, flag)
        # the simulator keeps the task's full horizon: goal images come from the expert's whole run even when
        # an episode is cut shorter
        self.task = spec.task_class()
        self.task_name = name
        self.goal_names = spec.goal_names
        self.proprio = self.obs_mode == "pixels+proprio"
        self.image_size, self.render_size, self.effects = image_size, tuple(render_size), effects
        self.compute_goals = goals  # False skips the expert snapshot rollout on reset (dataset generation)
        self.light = light  # agent cameras draw the light meshes (light_meshes.py); False: the full ones
        self.max_episode_steps = max_episode_steps
        self.render_mode = "rgb_array"
        self.possible_agents = list(AGENTS)
        self.agents = []
        image = Box(0, 255, (image_size, image_size, 3), np.uint8)
        space = {"pixels": image, "state": Box(-np.inf, np.inf, (state_dim(self.model.nq),), np.float32),
                 "pixels+proprio": Dict({"image": image, "proprio": Box(-np.inf, np.inf, (PROPRIO_DIM,), np.float64)})}
        self._obs_spaces = {a: space[self.obs_mode] for a in AGENTS}
        self._act_spaces = {a: Box(-1.0, 1.0, (8,), np.float32) for a in AGENTS}
        self._agent_cam = self._global_cam = None
        self._goal_cache = {}
        self._goal_states = {}  # seed -> (states, state vectors) where the expert first reached each goal
        self.draw_images = True  # False (reset option "images"): black observations, the cameras left undrawn
        self.goal_images = None  # (5, 2, H, W, 3) uint8 for the current episode (pixel observations)
        self.goal_observations = None  # what infos["goal"] shows: the goal images, or (5, 2, D) state vectors
        self.seed_value = None
        self._np_random = np.random.default_rng()
        self._closed = False  # close() sets it: reset and step then say so

    def observation_space(self, agent):  # PettingZoo wants the same object each call: the dict's
        return self._obs_spaces[agent]

    def action_space(self, agent):
        return self._act_spaces[agent]

    # simulator access ----------------------------------------------------------------------------
    @property
    def model(self):
        return self.task.sim.model._model

    @property
    def data(self):
        return self.task.sim.data._data

    def state(self) -> np.ndarray:
        """Global simulator state ``qpos || qvel`` (enough to restore and re-render any frame)."""
        return np.concatenate([self.data.qpos, self.data.qvel]).copy()

    def set_state(self, state):
        state = check_finite_state(state, self.task_name)
        nq, nv = self.model.nq, self.model.nv
        if state.shape != (nq + nv,):
            raise ValueError(f"state for {self.task_name} must have shape ({nq + nv},), got {state.shape}")
        self.data.qpos[:], self.data.qvel[:] = state[:nq], state[nq:]
        mujoco.mj_forward(self.model, self.data)

    def proprioception(self, i):
        robot = self.task.robots[i]
        d = self.data
        site = robot.eef_site_id["right"]
        quat = np.zeros(4)
        mujoco.mju_mat2Quat(quat, d.site_xmat[site])
        return np.concatenate([
            d.qpos[robot._ref_joint_pos_indexes], d.qvel[robot._ref_joint_vel_indexes],
            d.qpos[robot._ref_gripper_joint_pos_indexes["right"]], d.site_xpos[site], quat,
        ])

    # rendering -------------------------------------------------------------------------------------
    def agent_images(self):
        """Both agents' camera images now, (2, H, W, 3) uint8."""
        if self._agent_cam is None:
            model = light_model(self.task.sim_xml, self.model) if self.light else self.model
            self._agent_cam = Camera(model, self.image_size, self.image_size, effects=self.effects)
        return np.stack([self._agent_cam.render(self.data, cam) for cam in AGENT_CAMERAS])

    def render(self):
        """The global camera at ``render_size`` (width, height), with shadows: for videos."""
        if self._global_cam is None:
            self._global_cam = Camera(self.model, *self.render_size, effects=True)
        return self._global_cam.render(self.data, GLOBAL_CAMERA)

    def state_observation(self) -> np.ndarray:
        """Both agents' state vectors now, (2, D) float32 (``state_obs.state_vectors``)."""
        return state_vectors(self.data.qpos, [self.proprioception(i) for i in range(len(AGENTS))])

    def _observe(self):
        if self.obs_mode == "state":
            vectors = self.state_observation()
            return {a: vectors[i] for i, a in enumerate(AGENTS)}
        # a scripted controller reads the simulator: drawing the cameras it ignores was 70% of its evaluation
        images = self.agent_images() if self.draw_images else np.zeros((2, self.image_size, self.image_size, 3), np.uint8)
        if not self.proprio:
            return {a: images[i] for i, a in enumerate(AGENTS)}
        return {a: {"image": images[i], "proprio": self.proprioception(i)} for i, a in enumerate(AGENTS)}

    # goals -------------------------------------------------------------------------------------------
    def expert_goal_images(self, seed):
        """Run the noise-free expert from ``seed``'s initial state; images when each goal first holds in order."""
        if seed in self._goal_cache:
            return self._goal_cache[seed]
        cached_at = goal_cache.seed_file(self.task_name, seed, self.image_size, self.light, self.effects)
        shape = (len(self.goal_names), len(AGENTS), self.image_size, self.image_size, 3)
        images = goal_cache.load(cached_at, shape)
        if images is not None:
            self._goal_cache[seed] = images
            return images
        images = self._run_expert(seed, draw=True)
        self._goal_cache[seed] = images
        goal_cache.save(cached_at, images)
        return images

    def expert_goal_states(self, seed):
        """The same expert run as ``expert_goal_images``: ``(states, vectors)``, the simulator state ``qpos || qvel``
        (n_goals, nq + nv) float64 and both agents' state vectors (n_goals, 2, D) float32 at the step where each
        goal was first credited; cached per seed, in memory and on disk."""
        if seed in self._goal_states:
            return self._goal_states[seed]
        n, width = len(self.goal_names), self.model.nq + self.model.nv
        cached_at = goal_cache.states_file(self.task_name, seed)
        got = goal_cache.load_states(cached_at, (n, width), (n, len(AGENTS), state_dim(self.model.nq)))
        if got is None:
            self._run_expert(seed, draw=False)
            got = self._goal_states[seed]
            goal_cache.save_states(cached_at, *got)
        self._goal_states[seed] = got
        return got

    def _run_expert(self, seed, draw):
        """The noise-free expert from ``seed``'s initial state; where each goal is first credited (in order) its
        state and state vectors go to ``_goal_states`` and, with ``draw``, both agents' images are returned."""
        states, vectors, snaps = [], [], []

        def reached(k):
            # as the env observes after a step: its state vectors are what an agent's observation there would be
            states.append(self.state())
            vectors.append(self.state_observation())
            if draw:
                snaps.append(self.agent_images())

        first, _, _ = run_expert_episode(self.task, seed, max_steps=self.task.spec.horizon, settle_steps=None,
                                         on_reached=reached)
        if None in first:
            raise RuntimeError(
                f"the {self.task_name} expert did not reach goal {self.goal_names[first.index(None)]!r} from seed "
                f"{seed}; use another seed"
            )
        self._goal_states[seed] = (np.stack(states), np.stack(vectors))
        return np.stack(snaps) if draw else None

    def set_goal(self, k):
        if not (_is_int(k) and 0 <= k < len(self.goal_names)):
            raise ValueError(f"goal must be an integer in 0..{len(self.goal_names) - 1} ({', '.join(self.goal_names)}), got {k!r}")
        self.active_goal = int(k)

    def _infos(self, holds):
        k = min(self.active_goal, len(self.goal_names) - 1)
        infos = {}
        for i, a in enumerate(AGENTS):
            infos[a] = {
                "goal_index": k,
                "goal_name": self.goal_names[k],
                "stage": self.stage,
                "success": float(self.success),
                "holds": list(holds),
                "reached": list(self.reached),
            }
            if self.goal_observations is not None:
                infos[a]["goal"] = self.goal_observations[k, i]
        return infos

    # PettingZoo API ----------------------------------------------------------------------------------
    @robosuite_quiet()
    def reset(self, seed=None, options=None):
        check_open(self._closed, "reset", self.task_name, "mango_manip.make_env")
        options = reset_options(options, RESET_OPTIONS, self.task_name, stacklevel=4)  # 4: robosuite_quiet's frame
        for key in ("goals", "sequential", "images"):
            if key in options and not isinstance(options[key], (bool, np.bool_)):
                raise ValueError(f"options[{key!r}] must be True or False, got {options[key]!r}")
        if seed is None:
            seed = int(self._np_random.integers(2**31))
        if not _is_int(seed) or seed < 0:
            raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
        self.seed_value = int(seed)
        self.set_goal(options.get("goal", 0))  # checked before the goal images' expert rollout
        stage_start = self._stage_start(options)
        want_goals = options.get("goals", self.compute_goals)
        if self.obs_mode == "state":
            self.goal_images = None
            self.goal_observations = self.expert_goal_states(self.seed_value)[1] if want_goals else None
        else:
            self.goal_images = self.goal_observations = self.expert_goal_images(self.seed_value) if want_goals else None
        self.task.reset(seed=self.seed_value)
        if stage_start:
            self._start_at(self.expert_goal_states(self.seed_value)[0][stage_start - 1])
        self.start_goal = self.active_goal
        self.sequential = bool(options.get("sequential", True))
        self.draw_images = bool(options.get("images", True))
        self.reached = [False] * len(self.goal_names)
        self.stage = self.active_goal  # goals before the starting one count as given
        self.success = False
        self.steps = 0
        self.agents = list(AGENTS)
        return self._observe(), self._infos([False] * len(self.goal_names))

    def _stage_start(self, options) -> int:
        """``options["stage_start"]`` checked (0: the ordinary reset); k > 0 also makes goal k the active one."""
        k = options.get("stage_start", 0)
        n = len(self.goal_names)
        if not (_is_int(k) and 0 <= k < n):
            raise ValueError(f"options['stage_start'] must be an integer in 0..{n - 1} (the goal whose stage the "
                             f"episode starts at: {', '.join(self.goal_names)}), got {k!r}")
        if k and "goal" in options and options["goal"] != k:
            raise ValueError(f"options['goal']={options['goal']!r} contradicts options['stage_start']={k}, which "
                             f"makes goal {k} the active one; pass one of them")
        if k:
            self.set_goal(k)
        return int(k)

    def _start_at(self, state):
        """Put the reset task in ``state``, the expert's; the arms' controllers read it afresh, since the first
        control step after a reset acts on the joints they read at reset time (``control.py``)."""
        self.set_state(state)
        for robot in self.task.robots:
            for part in robot.composite_controller.part_controllers.values():
                part.update(force=True)

    def task_action(self, actions) -> np.ndarray:
        """Validate the agents' actions and concatenate them in robosuite's order (arm 0, arm 1)."""
        if not isinstance(actions, dict) or set(actions) != set(AGENTS):
            got = sorted(actions) if isinstance(actions, dict) else type(actions).__name__
            raise ValueError(f"actions must be a dict with keys {list(AGENTS)}, got {got}")
        parts = []
        for a in AGENTS:
            act = agent_action(actions[a], a, (8,))  # 7 joint deltas + gripper
            if not np.all(np.isfinite(act)):
                raise ValueError(f"action for {a} contains NaN or inf: {act}")
            parts.append(np.clip(act, -1.0, 1.0))
        return np.concatenate(parts)

    def step(self, actions):
        check_open(self._closed, "step", self.task_name, "mango_manip.make_env")
        if not self.agents:
            raise ValueError("step() called on a finished episode; call reset() first")
        self.task.control_step(self.task_action(actions))
        self.steps += 1
        holds = self.task.goals_held()
        k, n = self.active_goal, len(self.goal_names)
        if not self.success:
            reached_to = credit(holds, k, self.sequential)  # mango_manip/credit.py: the rule the goal images use
            for j in range(k, reached_to):
                self.reached[j] = True
            if reached_to > k:
                if self.sequential and reached_to < n:
                    self.active_goal = self.stage = reached_to
                else:
                    self.stage = n if self.sequential else self.stage
                    self.success = True
        obs = self._observe()
        infos = self._infos(holds)
        terminated = self.success
        truncated = self.steps >= self.max_episode_steps and not terminated
        rewards = {a: float(self.success) - 1.0 for a in AGENTS}
        terms = {a: terminated for a in AGENTS}
        truncs = {a: truncated for a in AGENTS}
        if terminated or truncated:
            self.agents = []
        return obs, rewards, terms, truncs, infos

    def close(self):
        if self._closed:
            return
        self._closed = True
        for cam in (self._agent_cam, self._global_cam):
            if cam is not None:
                cam.close()
        self._agent_cam = self._global_cam = None
        self.task.close()


def make_env(name: str, **kwargs) -> BimanualEnv:
    """The two-agent env of a manipulation task, e.g. ``make_env("lift-barrier")``."""
    return BimanualEnv(name, **kwargs)
