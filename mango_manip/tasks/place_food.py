"""place-food: agent 0 takes the lid off a pot and holds it up; agent 1 puts the food in the pot.

The pot stands a little toward agent 0 (at -y) with its lid on; the food (a small cube) lies at the pot's x,
25 cm toward agent 1, as RoboFactory's PlaceFood places its meat. Every goal is a joint stage of both arms:
the lid-arm's part and the food-arm's part. The pot counts as open when its lid is held high above it or
set aside (``pot_open``); the expert holds it up.
"""

from __future__ import annotations

import numpy as np
from robosuite.models.objects import BoxObject, CompositeObject

from ..arena import HORIZON, TABLE_TOP_Z, TwoPandaTable
from ..expert import CLOSE, OPEN, Stage, rot_z
from . import register_task

POT_RADIUS = 0.085  # outer radius of the wall (m)
POT_WALL = 0.01
POT_HEIGHT = 0.07  # rim height above the table (m)
LID_RADIUS = 0.095
LID_HALF_THICK = 0.006
KNOB_HALF = (0.014, 0.03, 0.025)  # the lid's handle; fingers close across its 2.8 cm width
FOOD_HALF = 0.02
FOOD_FROM_POT = 0.25  # the food lies this far from the pot's centre, toward agent 1 (+y) (m)

# an open gripper anywhere from 12 cm above its object down to it: the whole way down, as a person watching
# credits it (a band 4-12 cm up held for 13 steps of the expert's episode, and both arms had to be in it at once)
DESCEND_HEIGHT = (-0.01, 0.12)
XY_TOL = 0.025
OPEN_MIN = 0.045  # finger gap that counts as open (m), wider than the knob and the food
LIFT_HEIGHT = 0.06  # lid and food raised by at least this above where they rested (m)
LID_CLEAR = POT_RADIUS + LID_RADIUS  # lid centre this far (xy) from the pot's: the pot is uncovered
LID_HOLD = 0.12  # or the lid held this high above where it rested on the pot: the food passes below it (m)

GOALS = ("descend", "grab", "lift", "move", "place")


def make_pot(segments=16):
    """A round pot: a disc bottom and a ring of box segments for the wall."""
    wall_h = (POT_HEIGHT - 0.01) / 2
    mid_r = POT_RADIUS - POT_WALL / 2
    seg_half_len = mid_r * np.tan(np.pi / segments) + 0.002
    types, locs, sizes, quats, names = ["cylinder"], [(0, 0, -POT_HEIGHT / 2 + 0.005)], [(POT_RADIUS, 0.005)], [(1, 0, 0, 0)], ["bottom"]
    for k in range(segments):
        a = 2 * np.pi * k / segments
        types.append("box")
        locs.append((mid_r * np.cos(a), mid_r * np.sin(a), -POT_HEIGHT / 2 + 0.01 + wall_h))
        sizes.append((POT_WALL / 2, seg_half_len, wall_h))
        quats.append((np.cos(a / 2), 0, 0, np.sin(a / 2)))
        names.append(f"wall{k}")
    return CompositeObject(
        name="pot",
        total_size=(POT_RADIUS, POT_RADIUS, POT_HEIGHT / 2),
        geom_types=types,
        geom_locations=locs,
        geom_sizes=sizes,
        geom_quats=quats,
        geom_names=names,
        geom_rgbas=[(0.25, 0.25, 0.28, 1)] * len(types),
        density=1500.0,  # heavy enough that lifting the lid or a brush of the food does not move the pot
        locations_relative_to_center=True,
    )


def make_lid():
    total_half_h = LID_HALF_THICK + KNOB_HALF[2]
    return CompositeObject(
        name="lid",
        total_size=(LID_RADIUS, LID_RADIUS, total_half_h),
        geom_types=["cylinder", "box"],
        geom_locations=[(0, 0, -total_half_h + LID_HALF_THICK), (0, 0, -total_half_h + 2 * LID_HALF_THICK + KNOB_HALF[2])],
        geom_sizes=[(LID_RADIUS, LID_HALF_THICK), KNOB_HALF],
        geom_rgbas=[(0.7, 0.55, 0.2, 1), (0.9, 0.15, 0.1, 1)],
        geom_names=["plate", "knob"],
        geom_frictions=[(1.0, 0.01, 0.001), (1.5, 0.01, 0.001)],
        density=300.0,
        locations_relative_to_center=True,
    )


class PlaceFoodScript:
    """The expert. Lid-arm: grab the knob, raise the lid and hold it up. Food-arm: grab the food, lift,
    carry it over the pot once the lid is up, lower it in, let go."""

    num_stages = 8
    approach_height = 0.08
    approach_pace = 0.005  # m per control step, for the farther arm
    carry_height = 0.16  # the food above the rim while carried
    lid_up, lid_back = 0.22, 0.16  # the lid held this high above its grasp and this far toward agent 0 (m)

    def reset(self, env, arms):
        yaws = (env.yaw_of(env.lid_body), env.yaw_of(env.food_body))
        # a cube is symmetric every 90 degrees: turn the hand by the smallest equivalent angle
        food_yaw = (yaws[1] + np.pi / 4) % (np.pi / 2) - np.pi / 4
        self.rot = [rot_z(yaws[0]) @ arms[0].rot(), rot_z(food_yaw) @ arms[1].rot()]
        self.grasp_at = [None, None]
        self.carry = [None, None]
        # Both arms reach their approach poses together: the nearer one (the food-arm) moves slower. Otherwise
        # it waited there ~28 steps for the lid-arm, a wait its agent cannot see (it observes its own arm and
        # the objects), and a policy learned from it stayed up there (issue 40). 0.5 cm a step is about the
        # lid-arm's own pace.
        dist = [np.linalg.norm(self.target(env, i) + [0, 0, self.approach_height] - arms[i].pos()) for i in (0, 1)]
        self.approach_speed = [self.approach_pace * max(dist[i] / max(dist), 0.2) for i in (0, 1)]

    def target(self, env, i):
        return env.knob_pos() + [0, 0, 0.008] if i == 0 else env.food_pos() + [0, 0, 0.003]

    def on_stage_end(self, env, arms, i, stage):
        if stage == 2:
            self.grasp_at[i] = arms[i].pos()

    def stage(self, env, i, s):
        rot = self.rot[i]
        if s <= 2:
            tgt = self.target(env, i)
            if s == 0:
                return Stage(tgt + [0, 0, self.approach_height], rot, OPEN, tol=0.012, dwell=2,
                             speed=self.approach_speed[i])
            if s == 1:  # close as soon as the grasp pose is reached: a dwell there, open, taught "stay open"
                return Stage(tgt, rot, OPEN, tol=0.006, dwell=0, jitter=False)
            return Stage(tgt, rot, CLOSE, tol=1.0, dwell=10)
        return self.lid_stage(env, s) if i == 0 else self.food_stage(env, s)

    def lid_stage(self, env, s):
        """The lid-arm after its grasp: raise the lid and hold it up, drawn back toward its own arm, for the
        rest of the episode (RoboFactory's lid-arm holds it up too)."""
        g, rot = self.grasp_at[0], self.rot[0]
        hold = [g[0], g[1] - self.lid_back, g[2] + self.lid_up]
        return Stage(hold, rot, CLOSE, tol=0.015 if s == 3 else 1.0, dwell=1)

    def food_stage(self, env, s):
        """The food-arm after its grasp: up, over the pot once it is open, down to the rim, let go."""
        g, rot = self.grasp_at[1], self.rot[1]
        rim = env.rim_z()
        up, pot = rim + self.carry_height, env.pot_pos()
        if s == 3:
            return Stage([g[0], g[1], up], rot, CLOSE, tol=0.015, dwell=1)
        if s == 4:
            if not env.pot_open():  # the lid is not up yet: wait beside the pot, on this arm's side
                return Stage([pot[0], pot[1] + 0.2, up], rot, CLOSE, tol=0.0, dwell=1, max_steps=400, speed=0.02)
            return Stage([pot[0], pot[1], up], rot, CLOSE, tol=0.015, dwell=2, max_steps=150, speed=0.02)
        if s == 5:
            return Stage([pot[0], pot[1], rim + 0.02], rot, CLOSE, tol=0.01, dwell=2, max_steps=120)
        if s == 6:
            return Stage([pot[0], pot[1], rim + 0.02], rot, OPEN, tol=1.0, dwell=8)
        return Stage([pot[0], pot[1], up], rot, OPEN, tol=0.02, dwell=1)


@register_task(name="place-food", goal_names=GOALS, horizon=HORIZON,
               state_dim=39 + 36,  # qpos || qvel: two 9-dof Pandas + the pot's, the lid's and the food's free joints
               expert_script=PlaceFoodScript, expert_version=4)
class PlaceFood(TwoPandaTable):
    def objects(self):
        self.pot, self.lid = make_pot(), make_lid()
        self.food = BoxObject(
            name="food", size=[FOOD_HALF] * 3, rgba=(0.2, 0.75, 0.2, 1), density=300.0, friction=(1.5, 0.01, 0.001)
        )
        return [self.pot, self.lid, self.food]

    def _setup_references(self):
        super()._setup_references()
        body = self.sim.model.body_name2id
        self.pot_body, self.lid_body, self.food_body = body(self.pot.root_body), body(self.lid.root_body), body(self.food.root_body)
        self.knob_geoms = [g for g in self.lid.contact_geoms if "knob" in g]
        self.knob_geom = self.sim.model.geom_name2id(self.knob_geoms[0])

    def place_objects(self, rng):
        pot = np.array([rng.uniform(-0.05, 0.05), rng.uniform(-0.07, -0.03), TABLE_TOP_Z + POT_HEIGHT / 2 + 0.001])
        self.set_free_pose(self.pot, pot)
        lid_z = TABLE_TOP_Z + POT_HEIGHT + LID_HALF_THICK + KNOB_HALF[2] + 0.002
        self.set_free_pose(self.lid, np.array([pot[0], pot[1], lid_z]), yaw=rng.uniform(-0.3, 0.3))
        # as in RoboFactory's PlaceFood: the food at the pot's x, a fixed distance toward its own arm, so that
        # the food-arm's carry is the same short move in every episode
        food = np.array([pot[0], pot[1] + FOOD_FROM_POT, TABLE_TOP_Z + FOOD_HALF + 0.001])
        self.set_free_pose(self.food, food, yaw=rng.uniform(-0.4, 0.4))
        self.sim.forward()
        self.rest = {"lid": self.knob_pos()[2], "food": self.food_pos()[2]}

    # quantities the predicates and the expert read ---------------------------------------------
    def pot_pos(self):
        return np.array(self.sim.data.body_xpos[self.pot_body])

    def knob_pos(self):
        return np.array(self.sim.data.geom_xpos[self.knob_geom])

    def lid_pos(self):
        return np.array(self.sim.data.body_xpos[self.lid_body])

    def food_pos(self):
        return np.array(self.sim.data.body_xpos[self.food_body])

    def yaw_of(self, body):
        mat = self.sim.data.body_xmat[body].reshape(3, 3)
        return float(np.arctan2(mat[1, 0], mat[0, 0]))

    def rim_z(self):
        return self.pot_pos()[2] + POT_HEIGHT / 2

    def food_over_pot(self):
        d = self.food_pos() - self.pot_pos()
        return np.hypot(d[0], d[1]) < POT_RADIUS  # the design card's "within the pot's radius"

    def lid_clear(self):
        d = self.lid_pos() - self.pot_pos()
        return np.hypot(d[0], d[1]) > LID_CLEAR

    def pot_open(self):
        """The food can go in: the lid set aside, or held up high above the pot."""
        return self.lid_clear() or self.knob_pos()[2] > self.rest["lid"] + LID_HOLD

    # goal predicates, in order -------------------------------------------------------------------
    def _above(self, i, target):
        d = self.grip_pos(i) - target
        return np.hypot(d[0], d[1]) < XY_TOL and DESCEND_HEIGHT[0] < d[2] < DESCEND_HEIGHT[1] and (
            self.gripper_opening(i) > OPEN_MIN
        )

    def descend(self):
        return self._above(0, self.knob_pos()) and self._above(1, self.food_pos())

    def holds(self, i, geoms):
        """Arm ``i``'s fingers closed on one of ``geoms``, both touching it: by the pads or by the fingers
        themselves (a pinch with the fingertips holds too; robosuite's test counts the pads only)."""
        return self.gripper_opening(i) < OPEN_MIN and all(self.fingers_touch(i, geoms))

    def grab(self):
        return self.holds(0, self.knob_geoms) and self.holds(1, self.food.contact_geoms)

    def lifted(self):
        return (self.knob_pos()[2] > self.rest["lid"] + LIFT_HEIGHT and self.food_pos()[2] > self.rest["food"] + LIFT_HEIGHT
                and self.grab())

    def moved(self):
        food_above_rim = self.food_pos()[2] - FOOD_HALF > self.rim_z()
        return self.pot_open() and self.food_over_pot() and food_above_rim and self.holds(1, self.food.contact_geoms)

    def placed(self):
        food_in = self.food_over_pot() and self.food_pos()[2] < self.rim_z()
        return food_in and self.pot_open() and not self.holds(1, self.food.contact_geoms)

    def goal_checks(self):
        """Which of the five goals hold now."""
        return {"descend": bool(self.descend()), "grab": self.grab(), "lift": bool(self.lifted()),
                "move": bool(self.moved()), "place": bool(self.placed())}
