"""place-food's goal predicates on hand-made states, and where its objects are placed.

One real task (robosuite/MuJoCo) per module; the objects are posed by hand, and the grippers' positions,
openings and finger contacts are set by hand too (the fingers themselves stay where the reset put them), so
each check says which part of a predicate makes it true or false.
"""

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np
import pytest

from conftest import pose_object
from mango_manip.tasks import place_food as pf
from mango_manip.tasks import task_spec


@pytest.fixture(scope="module")
def task():
    t = task_spec("place-food").task_class()
    yield t
    t.close()


@pytest.fixture
def arms(task, monkeypatch):
    """Gripper positions, openings and finger contacts (per arm, each finger) set by hand."""
    task.reset(seed=0)
    state = {"grip": {0: np.zeros(3), 1: np.zeros(3)}, "opening": {0: 0.08, 1: 0.08},
             "touch": {0: [False, False], 1: [False, False]}}
    monkeypatch.setattr(task, "grip_pos", lambda i: np.asarray(state["grip"][i], float))
    monkeypatch.setattr(task, "gripper_opening", lambda i: state["opening"][i])
    monkeypatch.setattr(task, "fingers_touch", lambda i, geoms: list(state["touch"][i]))
    return state


def _close_on(state, *agents):
    for i in agents:
        state["opening"][i] = pf.OPEN_MIN - 0.02
        state["touch"][i] = [True, True]


def test_objects_are_placed_in_their_ranges_the_food_at_the_pots_x_toward_agent_1(task):
    pots = []
    for seed in range(12):
        task.reset(seed=seed)
        pot, lid, food = task.pot_pos(), task.lid_pos(), task.food_pos()
        assert -0.05 <= pot[0] <= 0.05 and -0.07 <= pot[1] <= -0.03, (seed, pot)
        np.testing.assert_allclose(food[:2], pot[:2] + [0.0, pf.FOOD_FROM_POT], atol=2e-3)  # it settles a little
        np.testing.assert_allclose(lid[:2], pot[:2], atol=2e-3)  # the lid on the pot
        assert lid[2] > task.rim_z() and food[2] - pf.FOOD_HALF < pf.TABLE_TOP_Z + 0.005  # on the pot; on the table
        assert not task.pot_open() and task.goals_held() == [False] * 5
        pots.append(pot[:2])
    spread = np.ptp(np.array(pots), axis=0)
    assert spread[0] > 0.05 and spread[1] > 0.02  # the seeds really spread the pot over its range


def test_descend_is_an_open_gripper_over_its_object_from_12_cm_above_down_to_it(task, arms):
    def over(dz, dx=0.0, agent=(0, 1)):
        for i in agent:
            target = task.knob_pos() if i == 0 else task.food_pos()
            arms["grip"][i] = target + [dx, 0.0, dz]

    for dz in (0.10, 0.05, 0.0):  # the band and the grasp pose: the whole way down counts
        over(dz)
        assert task.descend(), dz
    over(pf.DESCEND_HEIGHT[1] + 0.01, agent=(1,))
    assert not task.descend()  # the food-arm still too high
    over(0.05)
    over(0.05, dx=pf.XY_TOL + 0.005, agent=(0,))
    assert not task.descend()  # the lid-arm beside the knob
    over(0.05)
    arms["opening"][1] = pf.OPEN_MIN - 0.01
    assert not task.descend()  # closed is not descend


def test_grab_needs_both_arms_closed_with_both_fingers_on_their_object(task, arms):
    _close_on(arms, 0, 1)
    assert task.grab()
    arms["touch"][1] = [True, False]  # one finger on the food: pushing, not holding
    assert not task.grab()
    _close_on(arms, 1)
    arms["opening"][0] = pf.OPEN_MIN + 0.005  # both fingers on the knob, but open
    assert not task.grab()


def test_lift_needs_lid_and_food_raised_while_both_are_held(task, arms):
    pot, food = task.pot_pos(), task.food_pos()
    lid_up = task.lid_pos() + [0, 0, pf.LIFT_HEIGHT + 0.02]
    pose_object(task, task.lid, lid_up)
    pose_object(task, task.food, food + [0, 0, pf.LIFT_HEIGHT + 0.02])
    _close_on(arms, 0, 1)
    assert task.lifted()
    arms["touch"][0] = [False, False]
    assert not task.lifted()  # the lid up but not held
    _close_on(arms, 0)
    pose_object(task, task.food, food + [0, 0, pf.LIFT_HEIGHT - 0.02])
    assert not task.lifted()  # the food not high enough
    assert np.allclose(task.pot_pos(), pot)


def test_move_needs_the_pot_open_and_the_food_held_over_it_above_the_rim(task, arms):
    pot = task.pot_pos()
    lid_rest = task.lid_pos()
    over_pot = [pot[0] + pf.POT_RADIUS - 0.01, pot[1], task.rim_z() + pf.FOOD_HALF + 0.03]
    pose_object(task, task.food, over_pot)
    _close_on(arms, 1)
    pose_object(task, task.lid, lid_rest + [0, 0, pf.LID_HOLD + 0.02])  # held up high, straight above the pot
    assert task.pot_open() and task.moved()
    pose_object(task, task.lid, lid_rest + [0, 0, pf.LID_HOLD - 0.02])
    assert not task.pot_open() and not task.moved()  # the lid up, but too low for the food to pass below
    pose_object(task, task.lid, [pot[0] - pf.LID_CLEAR - 0.02, pot[1], pf.TABLE_TOP_Z + 0.04])  # set aside
    assert task.pot_open() and task.moved()
    pose_object(task, task.food, [pot[0] + pf.POT_RADIUS + 0.01, pot[1], over_pot[2]])
    assert not task.moved()  # beside the pot, not over it
    pose_object(task, task.food, [pot[0], pot[1], task.rim_z() + pf.FOOD_HALF - 0.01])
    assert not task.moved()  # the food's bottom below the rim: that is placing it
    pose_object(task, task.food, over_pot)
    arms["touch"][1] = [False, False]
    assert not task.moved()  # let go above the pot


def test_place_needs_the_food_let_go_in_the_open_pot(task, arms):
    pot = task.pot_pos()
    lid_rest = task.lid_pos()
    pose_object(task, task.lid, lid_rest + [0, 0, pf.LID_HOLD + 0.05])
    pose_object(task, task.food, [pot[0], pot[1] + 0.02, pf.TABLE_TOP_Z + 0.01 + pf.FOOD_HALF])
    _close_on(arms, 1)
    assert not task.placed()  # still in the gripper
    arms["touch"][1] = [False, False]
    assert task.placed()
    pose_object(task, task.lid, lid_rest)
    assert not task.placed()  # the lid back on the pot
    pose_object(task, task.lid, lid_rest + [0, 0, pf.LID_HOLD + 0.05])
    pose_object(task, task.food, [pot[0], pot[1] + pf.POT_RADIUS + 0.03, pf.TABLE_TOP_Z + pf.FOOD_HALF])
    assert not task.placed()  # on the table beside the pot
