"""The scene both tasks share: a table, two Panda arms facing each other across it, and three cameras.

Tasks subclass ``TwoPandaTable`` (a robosuite ``TwoArmEnv``) and only add their objects, their
placement on reset and their goal predicates, the way robosuite's own tasks are written; each registers
itself in ``mango_manip.tasks``, which gives the class its ``spec``.
"""

from __future__ import annotations

import numpy as np
import mujoco

from robosuite.controllers import load_composite_controller_config
from robosuite.environments.manipulation.two_arm_env import TwoArmEnv
from robosuite.models.arenas import TableArena
from robosuite.models.tasks import ManipulationTask

from .control import FastControl

TABLE_TOP_Z = 0.8
BASE_DISTANCE = 0.75  # each arm's base sits this far from the table centre (m): both reach past the bar's ends
TABLE_SIZE = (0.8, 2 * (BASE_DISTANCE - 0.16), 0.05)  # robosuite puts the Panda base 0.16 m behind the edge
CONTROL_FREQ = 20
HORIZON = 500  # both tasks' episode length (each declares its own in its registration)
JOINT_DELTA_MAX = 0.05  # rad per control step at action 1.0 (robosuite JOINT_POSITION output_max)

AGENT_CAMERAS = ("head0", "head1")
GLOBAL_CAMERA = "overview"


def look_at(pos, target):
    """MuJoCo (w, x, y, z) camera quaternion for a camera at ``pos`` looking at ``target`` with z up."""
    pos, target = np.asarray(pos, float), np.asarray(target, float)
    fwd = (target - pos) / np.linalg.norm(target - pos)
    right = np.cross(fwd, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    up = np.cross(right, fwd)
    mat = np.stack([right, up, -fwd], axis=1)  # camera frame: x right, y up, looking along -z
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, mat.flatten())
    return quat


def controller_config():
    """BASIC composite controller with JOINT_POSITION arms (JOINT_VELOCITY is broken in robosuite 1.5.2)."""
    cfg = load_composite_controller_config(controller="BASIC", robot="Panda")
    arm = cfg["body_parts"]["right"]
    arm.update(
        type="JOINT_POSITION",
        input_max=1,
        input_min=-1,
        output_max=JOINT_DELTA_MAX,
        output_min=-JOINT_DELTA_MAX,
        kp=300,  # stiffer than the default 50: the arm tracks its targets (and a loaded bar) within a step or two
        damping_ratio=1,
        impedance_mode="fixed",
        interpolation=None,
    )
    for key in ("uncouple_pos_ori", "input_ref_frame", "position_limits", "orientation_limits"):
        arm.pop(key, None)
    return cfg


class TwoPandaTable(TwoArmEnv):
    """Two Panda arms at y = -0.75 (agent 0) and y = +0.75 (agent 1), facing each other across a table.

    The task owns its randomness and its goal state: ``reset(seed)`` places the objects from ``seed``'s own
    stream and clears what goal checks count across steps; ``goal_checks()`` names which goals hold now.
    """

    spec = None  # the task's ``mango_manip.tasks.TaskSpec``, set by ``@register_task``

    def __init__(self, **kwargs):
        if self.spec is None:
            raise TypeError(f"{type(self).__name__} is not a registered task; decorate it with @register_task")
        self.table_full_size = TABLE_SIZE
        self.table_offset = np.array((0.0, 0.0, TABLE_TOP_Z))
        # robosuite's constructor already places the objects once: from this stream until reset(seed) is called
        self._placement_rng = np.random.default_rng(0)
        defaults = dict(
            robots=["Panda", "Panda"],
            env_configuration="opposed",
            controller_configs=controller_config(),
            gripper_types="default",
            initialization_noise=None,  # the arms start alike; the objects' poses carry the randomness
            use_camera_obs=False,  # we render the agent views ourselves (render.py), cheaper
            has_renderer=False,
            has_offscreen_renderer=False,
            render_camera=None,
            control_freq=CONTROL_FREQ,
            horizon=self.spec.horizon,
            ignore_done=True,
            hard_reset=False,
        )
        defaults.update(kwargs)
        super().__init__(**defaults)

    def control_step(self, action):
        """One control step, bit-identical to robosuite's ``step`` but without its observables (control.py)."""
        fast = getattr(self, "_fast_control", None)
        if fast is None or fast.data is not self.sim.data._data:  # a hard reset builds a new simulator
            self._fast_control = fast = FastControl(self)
        fast.step(action)
        # MuJoCo's last substep leaves the kinematics (poses, contacts) of the state before it; bring them to
        # the state itself, so that the goal checks and the expert read what a stored qpos/qvel restores (the
        # physics is unchanged: the next substep recomputes them from the same state)
        mujoco.mj_forward(self.sim.model._model, self.sim.data._data)

    # robosuite hooks -------------------------------------------------------------------------
    def edit_model_xml(self, xml_str):
        # keep the XML the simulator is compiled from: the agent cameras' light twin is built from it
        self.sim_xml = super().edit_model_xml(xml_str)
        return self.sim_xml

    def reward(self, action=None):
        return 0.0  # datasets are reward-free; success comes from the goal predicates

    def _check_success(self):
        return False

    def objects(self):
        """The task's robosuite objects (overridden by each task)."""
        raise NotImplementedError

    def _load_model(self):
        super()._load_model()
        for robot, side in zip(self.robots, (-1.0, 1.0)):
            # agent 0 at -y faces +y, agent 1 at +y faces -y
            yaw = -side * np.pi / 2
            robot.robot_model.set_base_xpos((0.0, side * BASE_DISTANCE, 0.0))
            robot.robot_model.set_base_ori((0.0, 0.0, yaw))
        arena = TableArena(table_full_size=self.table_full_size, table_offset=self.table_offset)
        arena.set_origin([0, 0, 0])
        workspace = (0.0, 0.0, TABLE_TOP_Z + 0.05)
        for name, side in zip(AGENT_CAMERAS, (-1.0, 1.0)):
            # "head" camera: behind and above its own arm's base, looking at the shared workspace; set off
            # 0.55 m to the arm's left so the arm's own links do not hide its gripper (mirrored for agent 1)
            pos = (-side * 0.55, side * (BASE_DISTANCE + 0.15), TABLE_TOP_Z + 1.0)
            target = (0.0, side * 0.03, TABLE_TOP_Z + 0.02)
            arena.set_camera(name, pos, look_at(pos, target), camera_attribs={"fovy": "45"})
        pos = (1.45, 0.0, TABLE_TOP_Z + 0.75)
        arena.set_camera(GLOBAL_CAMERA, pos, look_at(pos, workspace), camera_attribs={"fovy": "60"})
        self.model = ManipulationTask(
            mujoco_arena=arena,
            mujoco_robots=[robot.robot_model for robot in self.robots],
            mujoco_objects=self.objects(),
        )

    def reset(self, seed=None):
        """A new episode, its objects placed from ``seed``'s own random stream (None: the current stream goes
        on); robosuite's observations, which the env does not read."""
        if seed is not None:
            self._placement_rng = np.random.default_rng(seed)
        return super().reset()

    def _reset_internal(self):
        super()._reset_internal()
        self.place_objects(self._placement_rng)
        self.reset_goal_counters()

    def place_objects(self, rng):
        """Set the objects' free-joint poses for a new episode (overridden by each task)."""
        raise NotImplementedError

    # goals -------------------------------------------------------------------------------------
    def reset_goal_counters(self):
        """Clear what the goal checks count across steps (overridden by a task with such goals)."""

    def goal_checks(self) -> dict:
        """Which goals hold now: ``{goal name: bool}`` in ``spec.goal_names`` order (overridden by each
        task). Call it once per control step: a goal may count steps."""
        raise NotImplementedError

    def goals_held(self) -> list:
        """``goal_checks()`` as a list in goal order, for callers that number the goals."""
        flags = self.goal_checks()
        if tuple(flags) != self.spec.goal_names:
            raise ValueError(f"{self.spec.name}: goal_checks() named {tuple(flags)}, expected "
                             f"{self.spec.goal_names}; return one flag per registered goal, in order")
        return [bool(v) for v in flags.values()]

    def rise_heights(self) -> dict:
        """Heights (m) whose greatest rise over an expert episode ``run_expert_episode`` reports, by name, one
        per arm (overridden by a task that measures one)."""
        return {}

    def set_free_pose(self, obj, pos, yaw=0.0):
        quat = np.array([np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)])
        self.sim.data.set_joint_qpos(obj.joints[0], np.concatenate([pos, quat]))

    # helpers the task predicates and the expert read --------------------------------------------
    def grip_pos(self, i):
        return np.array(self.sim.data.site_xpos[self.robots[i].eef_site_id["right"]])

    def gripper_opening(self, i):
        """Distance between the two finger joints' positions (m): ~0.08 open, ~0 closed on nothing."""
        robot = self.robots[i]
        q = self.sim.data.qpos[robot._ref_gripper_joint_pos_indexes["right"]]
        return float(abs(q[0] - q[1]))

    def grasping(self, i, geoms):
        """robosuite's grasp test: both finger pads of arm ``i`` touch one of ``geoms``."""
        return bool(self._check_grasp(gripper=self.robots[i].gripper["right"], object_geoms=geoms))

    # the fingers' geometry, for predicates that say where an object sits between them ----------------
    def _finger_geom_ids(self, i):
        """Per finger of arm ``i`` (left, right): its collision geoms' ids (the finger's mesh and its pad)."""
        cache = self.__dict__.setdefault("_finger_ids", {})
        if (i, self.sim.model._model) not in cache:  # a hard reset compiles a new model
            important = self.robots[i].gripper["right"].important_geoms
            ids = tuple(tuple(self.sim.model.geom_name2id(n) for n in important[side])
                        for side in ("left_finger", "right_finger"))
            pads = tuple(self.sim.model.geom_name2id(important[side][0])
                         for side in ("left_fingerpad", "right_fingerpad"))
            cache[(i, self.sim.model._model)] = ids, pads
        return cache[(i, self.sim.model._model)]

    def finger_pads(self, i):
        """World centres of arm ``i``'s two finger pads, (2, 3), and the pads' half thickness across the gap."""
        _, pads = self._finger_geom_ids(i)
        model = self.sim.model._model
        return np.array([self.sim.data.geom_xpos[g] for g in pads]), float(model.geom_size[pads[0]][1])

    def fingertip_z(self, i):
        """Height of the lowest point of each of arm ``i``'s two fingers (their collision meshes' hulls), (2,)."""
        model, data = self.sim.model._model, self.sim.data._data
        tips = []
        for finger in self._finger_geom_ids(i)[0]:
            low = np.inf
            for g in finger:
                if model.geom_type[g] == mujoco.mjtGeom.mjGEOM_MESH:
                    mesh = model.geom_dataid[g]
                    verts = model.mesh_vert[model.mesh_vertadr[mesh]:model.mesh_vertadr[mesh] + model.mesh_vertnum[mesh]]
                    low = min(low, float((data.geom_xpos[g][2] + verts @ data.geom_xmat[g].reshape(3, 3)[2])
                                         .min()))
                else:  # a box pad: its lowest corner
                    half = model.geom_size[g]
                    low = min(low, float(data.geom_xpos[g][2] - np.abs(data.geom_xmat[g].reshape(3, 3)[2]) @ half))
            tips.append(low)
        return np.array(tips)

    def fingers_touch(self, i, geom_names):
        """Whether each of arm ``i``'s two fingers (any of its collision geoms, the pad or the finger's own
        mesh) touches one of ``geom_names``: an object pinched by the fingertips, above the pads, is held too."""
        targets = {self.sim.model.geom_name2id(n) for n in geom_names}
        fingers = self._finger_geom_ids(i)[0]
        touch = [False, False]
        data = self.sim.data._data
        for c in data.contact[:data.ncon]:
            for mine, other in ((c.geom1, c.geom2), (c.geom2, c.geom1)):
                if other in targets:
                    for k, finger in enumerate(fingers):
                        touch[k] |= mine in finger
        return touch
