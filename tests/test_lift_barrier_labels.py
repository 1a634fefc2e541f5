"""Lift-barrier's goal credit against episodes labelled by looking (tests/data/lift_barrier_labels).

Each labelled episode is replayed from its stored simulator states through the task's predicates and the one
crediting rule; the step at which each goal is first credited must fall where the episode's label puts it: after
the last contact-sheet frame at which a person saw the goal not yet reached, and no later than the first frame at
which they saw it reached (``TOLERANCE`` steps either side), or never when the label says never. The few
disagreements the README explains are listed in labels.json with their kind, and must stay of that kind.
"""

import json
import os
import sys
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import pytest

DATA = Path(__file__).resolve().parent / "data"
sys.path.insert(0, str(DATA))
import make_lift_barrier_labels as labels_data  # noqa: E402

LABELS = json.loads((labels_data.HERE / "labels.json").read_text())


@pytest.fixture(scope="module")
def agreement():
    return labels_data.agreement()


def test_the_labelled_set_covers_every_source_and_enough_episodes():
    episodes = labels_data.load_episodes()
    assert len(episodes) == len(LABELS["episodes"]) >= 60
    assert {src for src, *_ in episodes} == {src for src, *_ in labels_data.SOURCES}
    for (source, seed, states), label in zip(episodes, LABELS["episodes"]):
        assert (label["source"], label["seed"], label["steps"]) == (source, seed, len(states) - 1)


def test_the_credit_agrees_with_every_label_but_the_explained_ones(agreement):
    explained = {(d["episode"], d["goal"]): d["kind"] for d in LABELS["disagreements"]}
    found = {(ep, goal): kind for ep, goal, kind, *_ in agreement if kind != "agree"}
    assert found == explained, (
        "the credit disagrees with labels that tests/data/lift_barrier_labels/README.md does not explain: "
        + "; ".join(f"episode {ep} {goal}: {kind}" for (ep, goal), kind in sorted(found.items())
                    if explained.get((ep, goal)) != kind)
        + " | explained but no longer found: "
        + "; ".join(f"episode {ep} {goal}" for (ep, goal) in sorted(set(explained) - set(found))))


def test_no_episode_is_credited_a_goal_its_labels_deny(agreement):
    denied = [(ep, goal, credited) for ep, goal, kind, credited, _ in agreement if kind == "credited, label never"]
    assert not denied, denied
