"""scripts/lift_barrier_credit.py: what an episode did to the bar, replayed from its states, beside its credit."""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "scripts"))
import lift_barrier_credit  # noqa: E402
import mango_manip  # noqa: E402
import pytest  # noqa: E402
from eval.policies import scripted_policy  # noqa: E402


@pytest.fixture(scope="module")
def env():
    e = mango_manip.make_env("lift-barrier", goals=False)
    yield e
    e.close()


def test_the_expert_raises_and_holds_the_bar_with_every_goal_credited_and_a_random_policy_never_raises_it(env):
    seeds, credited, (states,) = lift_barrier_credit.record(scripted_policy("expert", "manip"), 1)
    row = lift_barrier_credit.replay(env, states)
    # the episode ends once hold has been kept for its 20 steps: raised, level and held on every one of them;
    # the expert docks low and grasps with its pads, so the old rule credits its episode in full too
    assert credited == [5] and row["new"] == row["old"] == 5 and row["held"] >= 20 and row["rise"] > 0.10, row
    seeds, credited, (states,) = lift_barrier_credit.record(scripted_policy("random", "manip"), 1, max_steps=40)
    row = lift_barrier_credit.replay(env, states)
    assert credited[0] == row["new"] == row["old"] == 0 and row["held"] == 0 and abs(row["rise"]) < 0.05, row
