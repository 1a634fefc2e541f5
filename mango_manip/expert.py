"""Scripted experts: per-arm damped-least-squares IK that drives each gripper through a task's waypoints.

An ``ArmIK`` turns a desired gripper pose into the 7 joint deltas of robosuite's JOINT_POSITION
controller (dq = J^T (J J^T + lambda^2 I)^-1 e, on MuJoCo's site Jacobian). A task script, declared in
the task's own file (``tasks/lift_barrier.py``'s ``LiftBarrierScript``, ``tasks/place_food.py``'s
``PlaceFoodScript``), is a list of stages; each stage gives every arm a target pose and a gripper command,
and says when the arm is done with it. The scripts read privileged simulator state (object poses); the
learned agents see only their cameras. ``run_expert_episode`` runs one expert episode on a raw task.
"""

from __future__ import annotations

import mujoco
import numpy as np

from mango_core.blas import single_threaded_blas

from .arena import JOINT_DELTA_MAX
from .credit import credit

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
    """One arm's part of a stage: where to go, the gripper command, and how long to dwell there. ``jitter``:
    whether the expert's timing jitter lengthens this dwell (not where a still arm's next command would be a
    coin toss to an agent that sees only this arm)."""

    def __init__(self, pos, rot, grip, tol=0.01, dwell=0, max_steps=120, speed=None, jitter=True):
        self.pos, self.rot, self.grip, self.tol, self.dwell, self.max_steps = pos, rot, grip, tol, dwell, max_steps
        self.speed, self.jitter = speed, jitter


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
        # per stage and arm, steps at the stage's target: dwelling there, and done but waiting for the other arm
        # (what an agent that sees only its own arm cannot time: scripts/expert_goal_times.py --waits)
        self.dwelt = np.zeros((self.script.num_stages, 2), dtype=int)
        self.waited = np.zeros((self.script.num_stages, 2), dtype=int)

    @property
    def done(self):
        """Every moving arm has finished the script."""
        return all(self.stage[i] >= self.script.num_stages for i in (0, 1) if i != self.frozen)

    def _finished(self, i, spec):
        return self.settled[i] > spec.dwell + (self.extra[i] if spec.jitter else 0) or self.count[i] >= spec.max_steps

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
        stages = list(self.stage)
        if self.sync and len(active) == 2:
            if all(finished.values()) and self.stage[0] == self.stage[1]:
                for i in active:
                    self._advance(i)
        else:
            for i in active:
                if finished[i]:
                    self._advance(i)
        for i in active:
            s = stages[i]
            if s < self.script.num_stages and self.stage[i] == s:
                if finished[i]:
                    self.waited[s, i] += 1
                elif self.settled[i] > 0:
                    self.dwelt[s, i] += 1
        return {f"agent_{i}": a.astype(np.float32) for i, a in enumerate(actions)}

    def _advance(self, i):
        self.script.on_stage_end(self.env, self.arms, i, self.stage[i])
        self.stage[i] += 1
        self.count[i] = self.settled[i] = 0
        self.extra[i] = int(self.rng.integers(0, self.jitter + 1))


def make_expert(env, **kwargs):
    """The scripted expert of a ``mango_manip`` env (the ParallelEnv or the raw robosuite task): the script its
    task registered (``spec.expert_script``)."""
    task = getattr(env, "task", env)
    return ScriptedExpert(task, task.spec.expert_script(), **kwargs)


def run_expert_episode(task, seed, noise=0.0, jitter=0, frozen=None, max_steps=None, settle_steps=20,
                       on_reached=None, on_step=None, on_expert=None):
    """Run the scripted expert on a raw task from ``seed``: the goal images of ``mango_manip.env`` and the
    success counts of ``mango expert-success`` both come from here.

    Returns ``(first, ever, extra)``: the step at which each goal was first reached in order, whether each
    goal's predicate held at any step regardless of order, and the greatest rise of each of the task's
    ``rise_heights()`` (lift-barrier: ``end_rise``, each bar end above its rest height). ``on_reached(k)`` is
    called as goal ``k`` is first reached in order, ``on_step(holds)`` after every control step with the
    goals' flags at it, ``on_expert(expert)`` once with the ``ScriptedExpert`` before the first step (its
    ``dwelt``/``waited`` counts are read after the run). The run stops when every goal is reached, or
    ``settle_steps`` after the script ran out (objects settle; None: at ``max_steps``, default the horizon).
    """
    with single_threaded_blas():  # the expert's per-step solves; see mango_core.blas
        return _expert_episode(task, seed, noise, jitter, frozen, max_steps, settle_steps, on_reached, on_step,
                               on_expert)


def _expert_episode(task, seed, noise, jitter, frozen, max_steps, settle_steps, on_reached, on_step, on_expert):
    task.reset(seed=seed)
    expert = make_expert(task, seed=seed, noise=noise, jitter=jitter, frozen=frozen)
    if on_expert is not None:
        on_expert(expert)
    n = len(task.spec.goal_names)
    first, ever, k, done_at = [None] * n, [False] * n, 0, None
    rest = task.rise_heights()
    rise = {name: [0.0] * len(h) for name, h in rest.items()}
    for step in range(max_steps or task.spec.horizon):
        a = expert.act()
        task.control_step(np.concatenate([a["agent_0"], a["agent_1"]]))
        holds = task.goals_held()
        if on_step is not None:
            on_step(holds)
        ever = [e or h for e, h in zip(ever, holds)]
        for name, heights in task.rise_heights().items():
            rise[name] = [max(r, h - h0) for r, h, h0 in zip(rise[name], heights, rest[name])]
        reached_to = credit(holds, k)
        for j in range(k, reached_to):
            first[j] = step + 1
            if on_reached is not None:
                on_reached(j)
        k = reached_to
        if done_at is None and expert.done:
            done_at = step
        if k == n or (settle_steps is not None and done_at is not None and step >= done_at + settle_steps):
            break
    return first, ever, rise
