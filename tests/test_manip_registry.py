"""The manipulation task registry: lookups, named goal flags, the task's own RNG, and the expert version.

``EXPERT_FINGERPRINTS`` pairs each task's ``expert_version`` with a hash of what its noisy expert does on a
fixed seed (actions and goal flags, no rendering). Datasets record the version, not the code's bytes, so a
change of behaviour without a version bump must fail here.
"""

import hashlib
import os

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np
import pytest

import mango_manip
from mango_manip.datagen import DEFAULT_JITTER, DEFAULT_NOISE
from mango_manip.dataset_files import EXPERT_SHA256_OF_VERSION_1, expert_version
from mango_manip.expert import make_expert
from mango_manip.tasks import TASKS, task_spec

# task -> (expert_version, sha256 of its expert's first FINGERPRINT_STEPS steps from seed 0 with the datasets'
# noise and jitter)
EXPERT_FINGERPRINTS = {
    "lift-barrier": (1, "d0f5daaee807b65eb192ffb661d6be8bfa6c8f4b5f5887b7e830991615f28db9"),
    "place-food": (1, "1ded4597daa7ae9fe553dad2b0cb0f2ef5faf58a0f719c273194491abb2f7c7d"),
}
FINGERPRINT_STEPS = 120  # lift-barrier's whole task, place-food's first three goals


@pytest.fixture(scope="module", params=TASKS)
def task(request):
    t = task_spec(request.param).task_class()
    yield t
    t.close()


def expert_fingerprint(task, steps=FINGERPRINT_STEPS) -> str:
    """sha256 of the noisy expert's actions (rounded to 1e-3, so that last-bit differences between machines'
    linear algebra do not count) and the goal flags along ``steps`` steps from seed 0."""
    task.reset(seed=0)
    expert = make_expert(task, seed=0, noise=DEFAULT_NOISE, jitter=DEFAULT_JITTER)
    actions, holds = [], []
    for _ in range(steps):
        a = expert.act()
        action = np.concatenate([a["agent_0"], a["agent_1"]])
        task.control_step(action)
        actions.append(action)
        holds.append(task.goals_held())
    rounded = np.round(np.array(actions, np.float64), 3) + 0.0  # + 0.0: -0.0 and 0.0 hash alike
    return hashlib.sha256(rounded.tobytes() + np.array(holds, np.uint8).tobytes()).hexdigest()


def test_expert_actions_match_the_stored_fingerprint_of_the_expert_version(task):
    spec = task.spec
    got = expert_fingerprint(task)
    version, stored = EXPERT_FINGERPRINTS[spec.name]
    module = f"mango_manip/tasks/{spec.name.replace('-', '_')}.py"
    if spec.expert_version == version:
        assert got == stored, (
            f"the {spec.name} expert's actions or goals on seed 0 changed, but its expert_version is still {version}: "
            f"raise expert_version in {module}, regenerate its datasets (`mango datagen {spec.name}`), and store "
            f"EXPERT_FINGERPRINTS[{spec.name!r}] = ({version + 1}, {got!r}) in {__file__}")
    else:
        pytest.fail(f"{spec.name} is at expert_version {spec.expert_version}, the stored fingerprint is of version "
                    f"{version}: store EXPERT_FINGERPRINTS[{spec.name!r}] = ({spec.expert_version}, {got!r})")


def test_the_spec_is_what_the_task_compiles_to(task):
    spec = task.spec
    assert task_spec(spec.name) is spec and spec.task_class is type(task)
    assert task.sim.model.nq + task.sim.model.nv == spec.state_dim == mango_manip.task_dims(spec.name)["state_dim"]
    assert task.horizon == spec.horizon
    task.reset(seed=0)
    flags = task.goal_checks()
    assert tuple(flags) == spec.goal_names and all(type(v) is bool for v in flags.values())
    assert task.goals_held() == [False] * len(spec.goal_names)


def test_the_task_owns_its_placement_stream(task):
    def placed(seed=None):
        task.reset(seed=seed)
        return task.sim.data.qpos[18:].copy()  # the objects' free joints, after the two arms' 9 + 9

    first = placed(4)
    np.testing.assert_array_equal(placed(4), first)  # the same seed places the objects alike...
    assert not np.array_equal(placed(5), first)  # ...another seed elsewhere
    np.testing.assert_array_equal(placed(4), first)
    assert not np.array_equal(placed(), first)  # no seed: the stream goes on


def test_misnamed_goal_flags_are_refused(task, monkeypatch):
    names = list(task.spec.goal_names)
    monkeypatch.setattr(task, "goal_checks", lambda: dict.fromkeys(names[::-1], False))
    with pytest.raises(ValueError, match=f"{task.spec.name}: goal_checks\\(\\) named .* one flag per registered goal"):
        task.goals_held()


def test_registry_lookups_and_unknown_names():
    assert TASKS == mango_manip.TASKS == ("lift-barrier", "place-food")
    assert task_spec("lift-barrier").goal_names == ("descend", "dock", "grab", "lift", "hold")
    assert task_spec("place-food").goal_names == ("descend", "grab", "lift", "move", "place")
    with pytest.raises(ValueError, match="^unknown manipulation task 'lift-barrel'; choose one of lift-barrier, "
                                         "place-food$"):
        task_spec("lift-barrel")
    for name in TASKS:
        assert name in EXPERT_FINGERPRINTS, f"store an expert fingerprint for the new task {name}"


def test_registration_refuses_a_task_outside_its_file():
    from mango_manip.arena import TwoPandaTable
    from mango_manip.tasks import register_task

    with pytest.raises(ValueError, match="move it to mango_manip/tasks/stack_cups.py"):
        register_task(name="stack-cups", goal_names=("grab",), horizon=10, state_dim=1, expert_script=object,
                      expert_version=1)(type("StackCups", (TwoPandaTable,), {}))
    assert "stack-cups" not in TASKS


def test_dataset_expert_version_of_new_and_old_files():
    assert expert_version({"expert_version": np.int64(2)}) == 2
    assert expert_version({"expert_sha256": EXPERT_SHA256_OF_VERSION_1}) == 1  # the files made before the constant
    assert expert_version({"expert_sha256": "0" * 64}) is None  # older code than version 1
    assert expert_version({}) is None
