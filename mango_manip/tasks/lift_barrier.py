"""lift-barrier: both arms lift a 0.6 m bar together, each by the grasp region at its own end.

The bar lies along the line joining the two bases (the y axis) in the middle of the table; agent 0
(at -y) owns the -y end, agent 1 the +y end. One arm alone cannot satisfy *lift*: it needs both ends
raised while both grippers hold the bar.
"""

from __future__ import annotations

import numpy as np
from robosuite.models.objects import CompositeObject

from ..arena import HORIZON, TABLE_TOP_Z, TwoPandaTable
from ..expert import CLOSE, OPEN, Stage, rot_z
from . import register_task

BAR_HALF = (0.018, 0.30, 0.02)  # half sizes (m): 3.6 cm wide (fits the 8 cm gripper), 0.6 m long
GRASP_OFFSET = 0.22  # grasp regions' centres along the bar (m from its centre)
GRASP_HALF_LEN = 0.04

DESCEND_HEIGHT = (0.04, 0.12)  # gripper this far above its grasp region (m)
XY_TOL = 0.025
OPEN_MIN = 0.06  # finger gap that counts as open (m)
ACROSS_MAX = 0.5  # |cos| of the angle between the finger axis and the bar: the fingers within 30 deg of across it
FIT_TOL = 0.003  # the bar's width may press this far into the pads (soft contacts) and still lie between them (m)
CLAMP_GAP = 2 * BAR_HALF[0] + 0.006  # finger gap of fingers closed on the bar: its width, and a few mm (m)
LIFT_HEIGHT = 0.10  # both ends raised by at least this (m)
LEVEL_TOL = 0.04  # |z(end0) - z(end1)| while holding (m)
HOLD_STEPS = 20  # consecutive lifted-and-level steps for *hold*

GOALS = ("descend", "dock", "grab", "lift", "hold")


def make_bar():
    """The bar: a grey middle and two coloured grasp regions (agent 0's red, agent 1's blue)."""
    hx, hy, hz = BAR_HALF
    inner = GRASP_OFFSET - GRASP_HALF_LEN
    outer_len = hy - GRASP_OFFSET - GRASP_HALF_LEN
    pieces = [  # (centre y, half length y, rgba, name)
        (0.0, inner, (0.55, 0.55, 0.55, 1), "middle"),
        (-GRASP_OFFSET, GRASP_HALF_LEN, (0.85, 0.15, 0.1, 1), "grip0"),
        (GRASP_OFFSET, GRASP_HALF_LEN, (0.1, 0.3, 0.9, 1), "grip1"),
        (-(hy - outer_len / 2), outer_len / 2, (0.55, 0.55, 0.55, 1), "tip0"),
        (hy - outer_len / 2, outer_len / 2, (0.55, 0.55, 0.55, 1), "tip1"),
    ]
    return CompositeObject(
        name="bar",
        total_size=BAR_HALF,
        geom_types=["box"] * len(pieces),
        geom_locations=[(0.0, y, 0.0) for y, _, _, _ in pieces],
        geom_sizes=[(hx, h, hz) for _, h, _, _ in pieces],
        geom_rgbas=[c for _, _, c, _ in pieces],
        geom_names=[n for _, _, _, n in pieces],
        geom_frictions=[(1.5, 0.01, 0.001)] * len(pieces),
        density=1500.0,  # ~1.3 kg: held at one end it tips, so a single arm cannot raise both ends
        locations_relative_to_center=True,
    )


class LiftBarrierScript:
    """The expert: both arms above their end, down onto it, close, lift together, hold."""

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


@register_task(name="lift-barrier", goal_names=GOALS, horizon=HORIZON,
               state_dim=25 + 24,  # qpos || qvel: two 9-dof Pandas (7 joints, 2 fingers) + the bar's free joint
               expert_script=LiftBarrierScript, expert_version=2)
class LiftBarrier(TwoPandaTable):
    def objects(self):
        self.bar = make_bar()
        return [self.bar]

    def _setup_references(self):
        super()._setup_references()
        self.bar_body = self.sim.model.body_name2id(self.bar.root_body)

    def place_objects(self, rng):
        # small shifts and a small yaw keep every episode reachable by both arms
        pos = np.array([rng.uniform(-0.06, 0.06), rng.uniform(-0.03, 0.03), TABLE_TOP_Z + BAR_HALF[2]])
        self.set_free_pose(self.bar, pos, yaw=rng.uniform(-0.25, 0.25))

    # quantities the predicates and the expert read ---------------------------------------------
    def end_pos(self, i):
        """World position of agent i's grasp region centre."""
        body = self.sim.data
        mat = body.body_xmat[self.bar_body].reshape(3, 3)
        local = np.array([0.0, (-1.0 if i == 0 else 1.0) * GRASP_OFFSET, 0.0])
        return body.body_xpos[self.bar_body] + mat @ local

    def bar_yaw(self):
        mat = self.sim.data.body_xmat[self.bar_body].reshape(3, 3)
        return float(np.arctan2(-mat[0, 1], mat[1, 1]))  # angle of the bar's long (y) axis from world y

    def grasp_geoms(self):
        return self.bar.contact_geoms

    def rise_heights(self):
        return {"end_rise": [self.end_pos(i)[2] for i in (0, 1)]}  # one arm alone raises only its own end

    # goal predicates, in order ---------------------------------------------------------------------
    # Each reads what a person watching would check: where the grasp region sits relative to the fingers.
    def around_region(self, i):
        """Arm i's grasp region lies between its fingers: the finger axis runs across the bar, the bar's width
        fits between the pads' inner faces with the region's centre between them, the pads' midpoint is over
        the coloured region along the bar, and both fingertips reach below the bar's top face there. Holds with
        the fingers open around the bar and with them closed on it."""
        pads, half_thick = self.finger_pads(i)
        gap = pads[1] - pads[0]
        width = float(np.linalg.norm(gap))
        if width < 1e-6:
            return False
        across = gap / width
        rot = self.sim.data.body_xmat[self.bar_body].reshape(3, 3)
        bar_axis, bar_up = rot[:, 1], rot[:, 2]
        centre = self.end_pos(i)
        inner = width - 2 * half_thick  # between the pads' inner faces
        # where the region's centre lies across the gap, from the middle of the gap (m)
        offset = float((centre - pads[0]) @ across) - width / 2
        fits = inner >= 2 * BAR_HALF[0] - 2 * FIT_TOL and abs(offset) <= inner / 2 - BAR_HALF[0] + FIT_TOL
        along = abs(float((pads.mean(0) - centre) @ bar_axis))
        top = float((centre + BAR_HALF[2] * bar_up)[2])
        return bool(abs(float(across @ bar_axis)) < ACROSS_MAX and fits and along <= GRASP_HALF_LEN
                    and np.all(self.fingertip_z(i) < top))

    def descend(self, i):
        """Arm i's gripper, open, has come down over its grasp region: 4-12 cm above it, or already around it."""
        d = self.grip_pos(i) - self.end_pos(i)
        over = np.hypot(d[0], d[1]) < XY_TOL and DESCEND_HEIGHT[0] < d[2] < DESCEND_HEIGHT[1]
        return bool(over and self.gripper_opening(i) > OPEN_MIN) or self.dock(i)

    def dock(self, i):
        """Arm i's fingers straddle its grasp region (open, or closing on it)."""
        return self.around_region(i)

    def grab(self, i):
        """Arm i holds the bar by its grasp region: the fingers are closed on it (their gap within a few mm of
        its width, the region between them) and touch it. One finger touching is enough: a held bar shifts
        between the fingers and leaves one of them for a step now and then. The fingertips alone may pinch
        it, above the pads."""
        return (self.gripper_opening(i) < CLAMP_GAP and any(self.fingers_touch(i, self.grasp_geoms()))
                and self.around_region(i))

    def lifted(self):
        rest = TABLE_TOP_Z + BAR_HALF[2]
        return all(self.end_pos(i)[2] > rest + LIFT_HEIGHT for i in (0, 1)) and all(self.grab(i) for i in (0, 1))

    def level(self):
        return abs(self.end_pos(0)[2] - self.end_pos(1)[2]) < LEVEL_TOL

    def reset_goal_counters(self):
        self.hold_steps = 0  # consecutive lifted-and-level steps so far

    def goal_checks(self):
        """Which of the five goals hold now. Call once per control step: *hold* counts steps."""
        lifted = self.lifted()
        self.hold_steps = self.hold_steps + 1 if (lifted and self.level()) else 0
        return {
            "descend": bool(self.descend(0) and self.descend(1)),
            "dock": bool(self.dock(0) and self.dock(1)),
            "grab": bool(self.grab(0) and self.grab(1)),
            "lift": lifted,
            "hold": self.hold_steps >= HOLD_STEPS,
        }
