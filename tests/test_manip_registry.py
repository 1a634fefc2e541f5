"""The manipulation task registry: lookups, named goal flags, the task's own RNG, and the expert version.

``tests/data/expert_fingerprint.npz`` pairs each task's ``expert_version`` with what its noisy expert did
from seed 0 (actions and goal flags) and the simulator states it acted on. Datasets record the version, not
the code's bytes, so a change of behaviour without a version bump must fail here. The expert is replayed on
the stored states rather than run in closed loop, which would tie the check to one machine's last bits
(tests/data/make_expert_fingerprint.py says why).
"""

import os
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco
import numpy as np
import pytest

import mango_manip
from mango_manip.datagen import DEFAULT_JITTER, DEFAULT_NOISE
from mango_manip.dataset_files import EXPERT_SHA256_OF_VERSION_1, expert_version
from mango_manip.expert import make_expert
from mango_manip.tasks import TASKS, declared_expert_version, task_spec

FINGERPRINT = np.load(Path(__file__).parent / "data" / "expert_fingerprint.npz")
REGENERATE = "python tests/data/make_expert_fingerprint.py"


@pytest.fixture(scope="module", params=TASKS)
def task(request):
    t = task_spec(request.param).task_class()
    yield t
    t.close()


def load_step(task, state):
    """The simulator as a control step leaves it in ``state``: qpos, qvel and the kinematics of that state."""
    model, data = task.sim.model._model, task.sim.data._data
    nq = model.nq
    data.qpos[:], data.qvel[:] = state[:nq], state[nq:]
    mujoco.mj_forward(model, data)


def replay_expert(task, states):
    """The noisy expert's actions and the goal flags, stepped along the stored simulator states."""
    task.reset(seed=int(FINGERPRINT["seed"]))
    expert = make_expert(task, seed=int(FINGERPRINT["seed"]), noise=DEFAULT_NOISE, jitter=DEFAULT_JITTER)
    actions, holds = [], []
    for t in range(len(states) - 1):
        load_step(task, states[t])
        if t > 0:
            holds.append(task.goals_held())
        a = expert.act()
        actions.append(np.concatenate([a["agent_0"], a["agent_1"]]))
    load_step(task, states[-1])
    holds.append(task.goals_held())
    return np.array(actions), np.array(holds, dtype=np.uint8)


def test_expert_actions_match_the_stored_fingerprint_of_the_expert_version(task):
    spec = task.spec
    key = spec.name.replace("-", "_")
    version = int(FINGERPRINT[f"{key}/expert_version"])
    if spec.expert_version != version:
        pytest.fail(f"{spec.name} is at expert_version {spec.expert_version}, the stored fingerprint is of version "
                    f"{version}: run `{REGENERATE}`")
    actions, holds = replay_expert(task, FINGERPRINT[f"{key}/states"])
    changed = (not np.allclose(actions, FINGERPRINT[f"{key}/actions"], rtol=0, atol=1e-6)
               or not np.array_equal(holds, FINGERPRINT[f"{key}/holds"]))
    assert not changed, (
        f"the {spec.name} expert's actions or goals on seed 0 changed, but its expert_version is still {version}: "
        f"raise expert_version in mango_manip/tasks/{key}.py, regenerate its datasets (`mango datagen "
        f"{spec.name}`), and run `{REGENERATE}`")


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
        assert f"{name.replace('-', '_')}/actions" in FINGERPRINT, f"store an expert fingerprint: run `{REGENERATE}`"


def test_registration_refuses_a_task_outside_its_file():
    from mango_manip.arena import TwoPandaTable
    from mango_manip.tasks import register_task

    with pytest.raises(ValueError, match="move it to mango_manip/tasks/stack_cups.py"):
        register_task(name="stack-cups", goal_names=("grab",), horizon=10, state_dim=1, expert_script=object,
                      expert_version=1)(type("StackCups", (TwoPandaTable,), {}))
    assert "stack-cups" not in TASKS


@pytest.mark.parametrize("task", TASKS)
def test_declared_expert_version_read_from_the_source_is_the_registered_one(task):
    assert declared_expert_version(task) == task_spec(task).expert_version
    with pytest.raises(ValueError, match="unknown manipulation task"):
        declared_expert_version("lift-barrel")


def test_dataset_expert_version_of_new_and_old_files():
    assert expert_version({"expert_version": np.int64(2)}) == 2
    assert expert_version({"expert_sha256": EXPERT_SHA256_OF_VERSION_1}) == 1  # the files made before the constant
    assert expert_version({"expert_sha256": "0" * 64}) is None  # older code than version 1
    assert expert_version({}) is None
