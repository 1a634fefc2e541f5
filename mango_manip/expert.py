"""Scripted experts: per-arm damped-least-squares IK that drives each gripper through a task's waypoints.

An ``ArmIK`` turns a desired gripper pose into the 7 joint deltas of robosuite's JOINT_POSITION
controller (dq = J^T (J J^T + lambda^2 I)^-1 e, on MuJoCo's site Jacobian). A task script
(``LiftBarrierScript``, ``PlaceFoodScript``) is a list of stages; each stage gives every arm a target
pose and a gripper command, and says when the arm is done with it. Both scripts read privileged
simulator state (object poses); the learned agents see only their cameras.
"""

from __future__ import annotations

import mujoco
import numpy as np

from .arena import JOINT_DELTA_MAX

OPEN, CLOSE = -1.0, 1.0  # robosuite gripper convention


def rot_z(angle):
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


class ArmIK:
    """Maps a target gripper-site pose of arm ``i`` to an 8-d action (7 joint deltas + gripper)."""

    def __init__(self, env, i, damping=0.05, max_lin_step=0.012, max_rot_step=0.08, gain=2.0):
        self.env, self.i = env, i
        self.model, self.data = env.sim.model._model, env.sim.data._data
        robot = env.robots[i]
        self.site = robot.eef_site_id["right"]
        self.dofs = np.array(robot._ref_joint_vel_indexes)
        self.damping, self.max_lin_step, self.max_rot_step, self.gain = damping, max_lin_step, max_rot_step, gain
        self._jacp = np.zeros((3, self.model.nv))
        self._jacr = np.zeros((3, self.model.nv))

    def pos(self):
        return self.data.site_xpos[self.site].copy()

    def rot(self):
        return self.data.site_xmat[self.site].reshape(3, 3).copy()

    def action(self, target_pos, target_rot, grip, speed=None):
        err_p = np.asarray(target_pos) - self.pos()
        n = np.linalg.norm(err_p)
        step = speed or self.max_lin_step
        if n > step:  # move along a straight line at a bounded speed (m per control step)
            err_p *= step / n
        cur = self.rot()
        err_r = 0.5 * sum(np.cross(cur[:, k], target_rot[:, k]) for k in range(3))
        n = np.linalg.norm(err_r)
        if n > self.max_rot_step:
            err_r *= self.max_rot_step / n
        mujoco.mj_jacSite(self.model, self.data, self._jacp, self._jacr, self.site)
        jac = np.vstack([self._jacp[:, self.dofs], self._jacr[:, self.dofs]])
        err = np.concatenate([err_p, err_r])
        # gain > 1: the joint controller moves only part of its commanded delta within one control step
        dq = jac.T @ np.linalg.solve(jac @ jac.T + self.damping**2 * np.eye(6), err)
        return np.concatenate([np.clip(self.gain * dq / JOINT_DELTA_MAX, -1.0, 1.0), [grip]])


class Stage:
    """One arm's part of a stage: where to go, the gripper command, and how long to dwell there."""

    def __init__(self, pos, rot, grip, tol=0.01, dwell=0, max_steps=120, speed=None):
        self.pos, self.rot, self.grip, self.tol, self.dwell, self.max_steps = pos, rot, grip, tol, dwell, max_steps
        self.speed = speed


class ScriptedExpert:
    """Runs a task script on both arms; ``sync`` makes both arms finish a stage before either starts the next.

    ``noise``: std of Gaussian noise added to the joint-delta actions (action units). ``jitter``: up to this
    many extra dwell steps per arm and stage, drawn at random, so demonstrations differ in timing.
    ``frozen``: an arm index that never moves (its gripper stays open), for the cooperation check.
    """

    def __init__(self, env, script, noise=0.0, jitter=0, seed=0, frozen=None, sync=True):
        self.env, self.script = env, script
        self.noise, self.jitter, self.frozen, self.sync = noise, jitter, frozen, sync
        self.rng = np.random.default_rng(seed)
        self.reset()

    def reset(self, seed=None):
        if seed is not None:
            self.rng = np.random.default_rng(seed)
        self.arms = [ArmIK(self.env, i) for i in (0, 1)]
        self.script.reset(self.env, self.arms)
        self.stage = [0, 0]
        self.count = [0, 0]  # steps in the current stage
        self.settled = [0, 0]  # consecutive steps within tolerance
        self.extra = [int(self.rng.integers(0, self.jitter + 1)) for _ in (0, 1)]

    @property
    def done(self):
        """Every moving arm has finished the script."""
        return all(self.stage[i] >= self.script.num_stages for i in (0, 1) if i != self.frozen)

    def _finished(self, i, spec):
        return self.settled[i] > spec.dwell + self.extra[i] or self.count[i] >= spec.max_steps

    def act(self):
        actions = []
        specs = []
        for i, arm in enumerate(self.arms):
            s = min(self.stage[i], self.script.num_stages - 1)
            spec = self.script.stage(self.env, i, s)
            specs.append(spec)
            if i == self.frozen:
                actions.append(np.concatenate([np.zeros(7), [OPEN]]))
                continue
            a = arm.action(spec.pos, spec.rot, spec.grip, spec.speed)
            if self.noise > 0:
                a[:7] = np.clip(a[:7] + self.rng.normal(0.0, self.noise, 7), -1.0, 1.0)
            actions.append(a)
        # bookkeeping after choosing the actions: advance stages on the state the actions were chosen from
        for i, spec in enumerate(specs):
            if i == self.frozen:
                continue
            self.count[i] += 1
            close = np.linalg.norm(self.arms[i].pos() - spec.pos) < spec.tol
            self.settled[i] = self.settled[i] + 1 if close else 0
        active = [i for i in (0, 1) if i != self.frozen]
        finished = {i: self._finished(i, specs[i]) for i in active}
        if self.sync and len(active) == 2:
            if all(finished.values()) and self.stage[0] == self.stage[1]:
                for i in active:
                    self._advance(i)
        else:
            for i in active:
                if finished[i]:
                    self._advance(i)
        return {f"agent_{i}": a.astype(np.float32) for i, a in enumerate(actions)}

    def _advance(self, i):
        self.script.on_stage_end(self.env, self.arms, i, self.stage[i])
        self.stage[i] += 1
        self.count[i] = self.settled[i] = 0
        self.extra[i] = int(self.rng.integers(0, self.jitter + 1))


class LiftBarrierScript:
    """Both arms: above the end, down onto it, close, lift together, hold."""

    num_stages = 5
    approach_height = 0.08
    lift_height = 0.16

    def reset(self, env, arms):
        self.rot = [rot_z(env.bar_yaw()) @ arm.rot() for arm in arms]  # top-down, fingers across the bar
        self.grasp_at = [None, None]

    def on_stage_end(self, env, arms, i, stage):
        if stage == 2:
            self.grasp_at[i] = arms[i].pos()

    def stage(self, env, i, s):
        end = env.end_pos(i)
        if s == 0:
            return Stage(end + [0, 0, self.approach_height], self.rot[i], OPEN, tol=0.012, dwell=2)
        if s == 1:
            return Stage(end + [0, 0, 0.004], self.rot[i], OPEN, tol=0.006, dwell=3)
        if s == 2:
            return Stage(end + [0, 0, 0.004], self.rot[i], CLOSE, tol=1.0, dwell=10)
        base = self.grasp_at[i] if self.grasp_at[i] is not None else end
        if s == 3:
            return Stage(base + [0, 0, self.lift_height], self.rot[i], CLOSE, tol=0.015, dwell=2, max_steps=150)
        return Stage(base + [0, 0, self.lift_height], self.rot[i], CLOSE, tol=1.0, dwell=30)


SCRIPTS = {"lift-barrier": LiftBarrierScript}


def make_expert(env, **kwargs):
    """The scripted expert of a ``mango_manip`` env (the ParallelEnv or the raw robosuite task)."""
    task = getattr(env, "task", env)
    name = getattr(env, "task_name", None) or task.task_name
    return ScriptedExpert(task, SCRIPTS[name](), **kwargs)


class PlaceFoodScript:
    """Lid-arm: grab the knob, lift, carry the lid aside, set it down. Food-arm: grab the food, lift, wait
    until the lid is clear of the pot, carry the food over the pot, lower it in, let go."""

    num_stages = 8
    approach_height = 0.08
    carry_height = 0.16  # above the rim while carrying

    def reset(self, env, arms):
        yaws = (env.yaw_of(env.lid_body), env.yaw_of(env.food_body))
        # a cube is symmetric every 90 degrees: turn the hand by the smallest equivalent angle
        food_yaw = (yaws[1] + np.pi / 4) % (np.pi / 2) - np.pi / 4
        self.rot = [rot_z(yaws[0]) @ arms[0].rot(), rot_z(food_yaw) @ arms[1].rot()]
        self.grasp_at = [None, None]
        self.carry = [None, None]

    def target(self, env, i):
        return env.knob_pos() + [0, 0, 0.008] if i == 0 else env.food_pos() + [0, 0, 0.003]

    def on_stage_end(self, env, arms, i, stage):
        if stage == 2:
            self.grasp_at[i] = arms[i].pos()
            if i == 0:
                self.lid_offset = arms[0].pos() - env.lid_pos()

    def stage(self, env, i, s):
        rot = self.rot[i]
        if s <= 2:
            tgt = self.target(env, i)
            if s == 0:
                return Stage(tgt + [0, 0, self.approach_height], rot, OPEN, tol=0.012, dwell=2)
            return Stage(tgt, rot, OPEN if s == 1 else CLOSE, tol=0.006 if s == 1 else 1.0, dwell=3 if s == 1 else 10)
        g = self.grasp_at[i]
        rim = env.rim_z()
        up = rim + self.carry_height
        pot = env.pot_pos()
        if i == 0:  # the lid-arm: carry the lid so that its centre ends over ``env.aside``
            off = self.lid_offset
            aside = env.aside[:2] + off[:2]
            if s == 3:
                return Stage([g[0], g[1], up], rot, CLOSE, tol=0.015, dwell=1)
            if s == 4:
                return Stage([aside[0], aside[1], up], rot, CLOSE, tol=0.02, dwell=1, max_steps=150, speed=0.02)
            down = env.lid_rest_z + off[2] + 0.01  # lid plate just above the table
            if s == 5:
                return Stage([aside[0], aside[1], down], rot, CLOSE, tol=0.012, dwell=2, max_steps=120)
            if s == 6:
                return Stage([aside[0], aside[1], down], rot, OPEN, tol=1.0, dwell=8)
            return Stage([aside[0], aside[1], down + 0.1], rot, OPEN, tol=0.02, dwell=1)
        # the food-arm
        if s == 3:
            return Stage([g[0], g[1], up], rot, CLOSE, tol=0.015, dwell=1)
        if s == 4:
            if not env.lid_clear():  # the pot is still covered: wait beside it, on this arm's side
                return Stage([pot[0], pot[1] + 0.2, up], rot, CLOSE, tol=0.0, dwell=1, max_steps=400, speed=0.02)
            return Stage([pot[0], pot[1], up], rot, CLOSE, tol=0.015, dwell=2, max_steps=150, speed=0.02)
        if s == 5:
            return Stage([pot[0], pot[1], rim + 0.02], rot, CLOSE, tol=0.01, dwell=2, max_steps=120)
        if s == 6:
            return Stage([pot[0], pot[1], rim + 0.02], rot, OPEN, tol=1.0, dwell=8)
        return Stage([pot[0], pot[1], up], rot, OPEN, tol=0.02, dwell=1)


SCRIPTS["place-food"] = PlaceFoodScript
