"""robosuite's control step for our controllers, without the work the env never reads.

``TwoArmEnv.step`` runs, for each of its 25 physics substeps, every robot's composite controller in full
(site Jacobians, end-effector velocities, action-limit properties, proprioception buffers) and then
updates every observable; our env reads none of it. With the JOINT_POSITION arms and the simple gripper
(``arena.controller_config``) what reaches ``data.ctrl`` is, per arm,
``clip(M_arm @ (kp (goal - q) - kd qdot) + qfrc_bias_arm)``, and a gripper command fixed for the whole
control step. ``control_step`` sets the goals through robosuite's own controllers, once per control step
as robosuite does, and then computes just those torques, with the same numpy operations in the same
order, so trajectories are bit-identical to ``TwoArmEnv.step`` (tests/test_manip_step.py checks it
against a stored reference).
"""

from __future__ import annotations

import mujoco
import numpy as np


class _Arm:
    """Index arrays and gains of one robot's arm and gripper controllers, read from robosuite's objects."""

    def __init__(self, robot):
        parts = robot.composite_controller.part_controllers
        self.robot, self.arm, self.gripper = robot, parts["right"], parts["right_gripper"]
        if type(self.arm).__name__ != "JointPositionController" or self.arm.interpolator is not None:
            raise RuntimeError("control_step assumes robosuite's JOINT_POSITION arm without interpolation")
        self.qpos = np.array(self.arm.qpos_index)
        self.qvel = np.array(self.arm.qvel_index)
        self.arm_ctrl = np.array(robot._ref_actuators_indexes_dict["right"])
        self.grip_ctrl = np.array(robot._ref_actuators_indexes_dict["right_gripper"])
        self.action_dim = robot.action_dim


class FastControl:
    """Steps a robosuite ``TwoArmEnv`` whose robots use ``arena.controller_config``."""

    def __init__(self, env):
        self.env = env
        self.model, self.data = env.sim.model._model, env.sim.data._data
        self.substeps = int(env.control_timestep / env.model_timestep)
        self._mass = np.zeros((self.model.nv, self.model.nv))
        self._arms = None
        self._controllers = None

    def _arm_list(self):
        # robosuite builds new controller objects on every reset: look them up again when that happened
        current = [r.composite_controller.part_controllers["right"] for r in self.env.robots]
        if self._controllers != current:
            self._arms, self._controllers = [_Arm(r) for r in self.env.robots], current
        return self._arms

    def _set_goals(self, arms, action):
        cutoff = 0
        for arm in arms:
            arm.robot.composite_controller.set_goal(action[cutoff:cutoff + arm.action_dim])
            cutoff += arm.action_dim

    def step(self, action):
        env, model, data = self.env, self.model, self.data
        arms = self._arm_list()
        env.timestep += 1
        grip_ctrl = None
        for substep in range(self.substeps):
            mujoco.mj_step1(model, data)
            if substep == 0:
                self._set_goals(arms, action)
                grip_ctrl = [self._gripper_command(arm) for arm in arms]
            else:  # the first substep acts on the controllers' cached mass matrices (below)
                mujoco.mj_fullM(model, self._mass, data.qM)
            for arm, grip in zip(arms, grip_ctrl):
                c = arm.arm
                if substep == 0:
                    # robosuite's controller reads the state only when its ``new_update`` flag is set, which each
                    # substep's run leaves set but a reset clears: so the first substep after a reset acts on
                    # the state cached at reset time. Using the controller's cache here keeps that quirk.
                    joint_pos, joint_vel, mass = c.joint_pos, c.joint_vel, c.mass_matrix
                else:
                    joint_pos, joint_vel = data.qpos[arm.qpos], data.qvel[arm.qvel]
                    mass = self._mass[arm.qvel, :][:, arm.qvel]
                position_error = c.goal_qpos - joint_pos
                vel_pos_error = -joint_vel
                desired_torque = np.multiply(position_error, c.kp) + np.multiply(vel_pos_error, c.kd)
                torques = np.dot(mass, desired_torque) + data.qfrc_bias[arm.qvel]
                lo, hi = model.actuator_ctrlrange[arm.arm_ctrl, 0], model.actuator_ctrlrange[arm.arm_ctrl, 1]
                data.ctrl[arm.arm_ctrl] = np.clip(torques, lo, hi)
                data.ctrl[arm.grip_ctrl] = grip
            mujoco.mj_step2(model, data)
        for arm in arms:
            arm.arm.new_update = arm.gripper.new_update = True  # as robosuite's run_controller leaves them
        env.cur_time += env.control_timestep

    def _gripper_command(self, arm):
        g = arm.gripper
        ctrl_range = np.stack([g.actuator_min, g.actuator_max], axis=-1)
        bias = 0.5 * (ctrl_range[:, 1] + ctrl_range[:, 0])
        weight = 0.5 * (ctrl_range[:, 1] - ctrl_range[:, 0])
        command = bias + weight * np.array(g.goal_qvel)
        lo, hi = self.model.actuator_ctrlrange[arm.grip_ctrl, 0], self.model.actuator_ctrlrange[arm.grip_ctrl, 1]
        return np.clip(command, lo, hi)
