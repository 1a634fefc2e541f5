"""scripts/lift_barrier_credit.py: what an episode did to the bar, from the simulator, beside its credited goals."""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "scripts"))
import lift_barrier_credit  # noqa: E402
import numpy as np  # noqa: E402
from eval.policies import scripted_policy  # noqa: E402


def test_the_expert_raises_and_holds_the_bar_with_every_goal_credited_and_a_random_policy_never_raises_it():
    (goals, held, pads, rise, per_arm), = lift_barrier_credit.credit(scripted_policy("expert", "manip"), 1)
    # the episode ends once hold has been kept for its 20 steps: raised, level and touched on every one of them
    assert goals == per_arm == 5 and held >= 20 and pads >= held and rise > 0.10, (goals, held, pads, rise)
    (goals, held, pads, rise, per_arm), = lift_barrier_credit.credit(scripted_policy("random", "manip"), 1, max_steps=40)
    assert goals == per_arm < 4 and held == 0 and pads == 0 and abs(rise) < 0.05, (goals, held, pads, rise)


def test_a_per_arm_dock_credits_arms_that_dock_one_after_the_other():
    def row(holds, dock0=False, dock1=False):  # the columns bar_state records
        return np.array([0, 0, 0, 0, 0, 0, dock0, dock1, *holds], float)

    nothing = [0] * 5
    steps = [row(nothing), row([1, 0, 0, 0, 0]), row(nothing, dock0=True), row(nothing, dock1=True),
             row([0, 0, 1, 0, 0]), row([0, 0, 1, 1, 0]), row([0, 0, 1, 1, 1])]
    assert lift_barrier_credit.goals_with_per_arm_dock(steps) == 5  # one goal per step, as the env credits them
    assert lift_barrier_credit.goals_with_per_arm_dock(steps[:3] + steps[4:]) == 1  # arm 1 never docked
    early = [row(nothing), row(nothing, dock0=True, dock1=True), row([1, 0, 0, 0, 0])] + steps[4:]
    assert lift_barrier_credit.goals_with_per_arm_dock(early) == 1  # docks before descend do not count
