"""scripts/lift_barrier_credit.py: what an episode did to the bar, from the simulator, beside its credited goals."""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "scripts"))
import lift_barrier_credit  # noqa: E402
from eval.policies import scripted_policy  # noqa: E402


def test_the_expert_raises_and_holds_the_bar_with_every_goal_credited_and_a_random_policy_never_raises_it():
    (goals, held, pads, rise), = lift_barrier_credit.credit(scripted_policy("expert", "manip"), 1)
    # the episode ends once hold has been kept for its 20 steps: raised, level and touched on every one of them
    assert goals == 5 and held >= 20 and pads >= held and rise > 0.10, (goals, held, pads, rise)
    (goals, held, pads, rise), = lift_barrier_credit.credit(scripted_policy("random", "manip"), 1, max_steps=40)
    assert goals < 4 and held == 0 and pads == 0 and abs(rise) < 0.05, (goals, held, pads, rise)
