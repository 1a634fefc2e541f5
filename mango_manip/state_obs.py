"""Manipulation from state (``make_env(name, obs="state")``), after ManiSkill3's ``obs_mode="state"``: each
agent observes one flat float32 vector, its own proprioception and the poses of the task's objects, and its goal
is the same vector at the goal state. No camera is drawn.

    agent i's vector = proprio_i (23: joint angles 7, joint velocities 7, finger positions 2, gripper-site
                       position 3 and quaternion wxyz 4; ``BimanualEnv.proprioception``)
                    || each object's free-joint pose from qpos (position 3, quaternion wxyz 4), in the order the
                       task declares its objects (lift-barrier: the bar; place-food: pot, lid, food)

Every position and orientation is in the world frame, the frame the gripper pose of the proprioception is
already given in, so that the gripper's and the objects' positions in one vector compare by a subtraction.

``state_vectors`` is the one function that makes these vectors, for the env (``BimanualEnv._observe``) and for
the dataset loader (``dataset_files.load_multiagent(..., obs="state")``), from a state's ``qpos`` and the
agents' proprioception at that state. A dataset row stores both (``qpos``, ``proprio/agent_i``, the latter
the env's ``proprioception(i)`` as float32), so every existing dataset loads in state mode as it is. The
proprioception is an input, not recomputed here, because its gripper pose is the model's forward kinematics,
and this module imports neither MuJoCo nor robosuite: a training machine may have neither.
"""

from __future__ import annotations

import numpy as np

PROPRIO_DIM = 23  # joint qpos 7, joint qvel 7, finger qpos 2, gripper-site position 3, quaternion (wxyz) 4
ROBOT_QPOS = 18  # the two Pandas' joints (7 arm + 2 fingers each) lead qpos; the objects' free joints follow
POSE_DIM = 7  # a free joint's qpos: position 3, quaternion (wxyz) 4


def num_objects(nq: int) -> int:
    """The objects (free joints) of a model whose qpos has ``nq`` entries."""
    objects, rest = divmod(int(nq) - ROBOT_QPOS, POSE_DIM)
    if objects < 0 or rest:
        raise ValueError(f"a qpos of {nq} entries is not two Pandas ({ROBOT_QPOS}) and free joints ({POSE_DIM} each)")
    return objects


def state_dim(nq: int) -> int:
    """The size of one agent's state vector for a model whose qpos has ``nq`` entries."""
    return PROPRIO_DIM + POSE_DIM * num_objects(nq)


def state_vectors(qpos, proprio) -> np.ndarray:
    """The agents' state vectors, (A, ..., D) float32, from ``qpos`` (..., nq) and ``proprio``, one (..., 23)
    array per agent (the same leading shape: one state, or a dataset's T rows)."""
    qpos = np.asarray(qpos)
    num_objects(qpos.shape[-1])
    poses = qpos[..., ROBOT_QPOS:].astype(np.float32)
    out = []
    for i, p in enumerate(proprio):
        p = np.asarray(p)
        if p.shape != qpos.shape[:-1] + (PROPRIO_DIM,):
            raise ValueError(f"proprioception of agent {i} has shape {p.shape}, expected "
                             f"{qpos.shape[:-1] + (PROPRIO_DIM,)} (one {PROPRIO_DIM}-vector per state)")
        out.append(np.concatenate([p.astype(np.float32), poses], axis=-1))
    return np.stack(out)
