"""Agent factorizations of the locomotion robots: the one place that says which agent owns which joint.

Tables 2 and 5 of the supplement, by joint *name*. Indices into the simulator's observation and action
vectors are resolved from the MuJoCo model at run time (``resolve``), never hard-coded, so a change in the
model's joint order cannot silently re-route an agent.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

# mujoco (0.7 s, loaded 2-core machine; it reads MUJOCO_GL when first imported) is imported inside the functions
# that are handed a model: `import mango_loco` needs the partitions but not the simulator

# Joint names as the ogbench ant model spells them; leg k = hip_k + ankle_k.
ANT_ROOT = "root"
SOCCER_BALL = "ball_root"


def _leg(k: int) -> tuple[str, str]:
    return (f"hip_{k}", f"ankle_{k}")


@dataclass(frozen=True)
class AgentSpec:
    action_joints: tuple[str, ...]  # order of this agent's action vector (Table 2)
    observed_joints: tuple[str, ...]  # order of this agent's own joint block in its observation (Table 5)


# agent_conf -> one AgentSpec per agent.
ANT_CONFS: dict[str, tuple[AgentSpec, ...]] = {
    "2x4": (
        AgentSpec(_leg(1) + _leg(2), _leg(1) + _leg(2)),
        AgentSpec(_leg(4) + _leg(3), _leg(3) + _leg(4)),
    ),
    "2x4d": (
        AgentSpec(_leg(1) + _leg(4), _leg(1) + _leg(4)),
        AgentSpec(_leg(2) + _leg(3), _leg(2) + _leg(3)),
    ),
    "4x2": tuple(AgentSpec(_leg(k), _leg(k)) for k in (1, 2, 3, 4)),
}

# The cheap point-mass task: agent 0 drives x, agent 1 drives y, both see the 2-d position.
POINT_CONFS: dict[str, tuple[AgentSpec, ...]] = {
    "2x1": (
        AgentSpec(("ballx",), ("ballx", "bally")),
        AgentSpec(("bally",), ("ballx", "bally")),
    ),
}

FAMILY_CONFS: dict[str, dict[str, tuple[AgentSpec, ...]]] = {
    "antmaze": ANT_CONFS,
    "antsoccer": ANT_CONFS,
    "pointmaze": POINT_CONFS,
}


@dataclass(frozen=True)
class Partition:
    """Index arrays that cut global vectors into per-agent views (resolved against one MuJoCo model)."""

    family: str
    agent_conf: str
    obs_index: tuple[np.ndarray, ...]  # agent i's local obs = global_obs[..., obs_index[i]]
    action_index: tuple[np.ndarray, ...]  # agent i's action k drives global_action[..., action_index[i][k]]
    global_obs_dim: int
    global_action_dim: int

    @property
    def num_agents(self) -> int:
        return len(self.obs_index)

    def local_obs(self, global_obs: np.ndarray) -> list[np.ndarray]:
        return [global_obs[..., idx] for idx in self.obs_index]

    def local_actions(self, global_action: np.ndarray) -> list[np.ndarray]:
        return [global_action[..., idx] for idx in self.action_index]

    def global_action(self, local_actions) -> np.ndarray:
        """Inverse of ``local_actions``: scatter each agent's action into the simulator's actuator order."""
        first = np.asarray(local_actions[0])
        out = np.zeros(first.shape[:-1] + (self.global_action_dim,), dtype=np.float64)
        for idx, act in zip(self.action_index, local_actions):
            out[..., idx] = act
        return out


def joint_slices(model, observes_qvel: bool) -> dict[tuple[str, str], np.ndarray]:
    """Map ("qpos"|"qvel", joint name) to its indices in the observation ``qpos ‖ qvel`` (or ``qpos`` alone)."""
    import mujoco

    qpos_width = {mujoco.mjtJoint.mjJNT_FREE: 7, mujoco.mjtJoint.mjJNT_BALL: 4}
    dof_width = {mujoco.mjtJoint.mjJNT_FREE: 6, mujoco.mjtJoint.mjJNT_BALL: 3}
    out = {}
    for j in range(model.njnt):
        name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, j)
        jtype = model.jnt_type[j]
        qa, da = model.jnt_qposadr[j], model.jnt_dofadr[j]
        out[("qpos", name)] = np.arange(qa, qa + qpos_width.get(jtype, 1))
        if observes_qvel:
            out[("qvel", name)] = model.nq + np.arange(da, da + dof_width.get(jtype, 1))
    return out


def resolve(family: str, agent_conf: str, model) -> Partition:
    """Build the Partition of ``agent_conf`` for a family, looking every joint up in ``model`` by name."""
    import mujoco

    confs = FAMILY_CONFS[family]
    if agent_conf not in confs:
        raise ValueError(
            f"agent_conf {agent_conf!r} is not defined for {family}; choose one of {sorted(confs)}"
        )
    specs = confs[agent_conf]
    observes_qvel = family != "pointmaze"
    slices = joint_slices(model, observes_qvel)

    shared: list[np.ndarray] = []
    if family in ("antmaze", "antsoccer"):
        shared += [slices[("qpos", ANT_ROOT)], slices[("qvel", ANT_ROOT)]]
    if family == "antsoccer":
        shared += [slices[("qpos", SOCCER_BALL)], slices[("qvel", SOCCER_BALL)]]

    actuator_of_joint = {}
    for a in range(model.nu):
        joint_name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, model.actuator_trnid[a, 0])
        actuator_of_joint[joint_name] = a

    obs_index, action_index = [], []
    for spec in specs:
        own = [slices[("qpos", j)] for j in spec.observed_joints]
        if observes_qvel:
            own += [slices[("qvel", j)] for j in spec.observed_joints]
        obs_index.append(np.concatenate(shared + own).astype(np.int64))
        action_index.append(np.array([actuator_of_joint[j] for j in spec.action_joints], dtype=np.int64))

    global_obs_dim = model.nq + (model.nv if observes_qvel else 0)
    return Partition(family, agent_conf, tuple(obs_index), tuple(action_index), global_obs_dim, model.nu)
