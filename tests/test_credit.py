"""One crediting rule (mango_manip/credit.py) for the env's episodes and the expert's goal images."""

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np
import pytest

import mango_manip
from mango_manip import expert as expert_module
from mango_manip.credit import credit

T, F = True, False


@pytest.mark.parametrize("holds, active, expected", [
    ([F, F, F, F, F], 0, 0),
    ([T, F, F, F, F], 0, 1),
    ([T, T, F, F, F], 0, 2),  # two predicates hold at once: both credited at this step
    ([T, T, T, T, T], 0, 5),
    ([F, T, T, F, F], 0, 0),  # later goals hold, the active one does not: nothing is credited
    ([F, T, T, F, T], 1, 3),
    ([F, F, F, F, T], 4, 5),
    ([T, T, T, T, T], 5, 5),
])
def test_credit_runs_on_through_every_goal_that_holds_from_the_active_one(holds, active, expected):
    assert credit(holds, active) == expected


def test_a_goal_given_alone_is_credited_alone():
    assert credit([T, T, T, F, F], 1, sequential=False) == 2
    assert credit([T, F, T, F, F], 1, sequential=False) == 1


def test_an_active_goal_outside_the_goals_is_refused():
    with pytest.raises(ValueError, match="active goal must be in 0..5"):
        credit([F] * 5, 6)


@pytest.fixture(scope="module")
def env():
    e = mango_manip.make_env("lift-barrier", goals=False)
    yield e
    e.close()


def scripted_flags(env, monkeypatch, flags):
    steps = iter(flags)
    monkeypatch.setattr(env.task, "goals_held", lambda: list(next(steps)))


def test_the_env_credits_two_goals_that_hold_at_one_step(env, monkeypatch):
    env.reset(seed=0)
    scripted_flags(env, monkeypatch, [[T, F, F, F, F], [F, T, T, F, F], [F, F, F, T, T]])
    act = {a: np.zeros(8, np.float32) for a in env.possible_agents}
    _, _, _, _, infos = env.step(act)
    assert infos["agent_0"]["reached"] == [T, F, F, F, F] and infos["agent_0"]["goal_index"] == 1
    _, _, _, _, infos = env.step(act)
    assert infos["agent_0"]["reached"] == [T, T, T, F, F] and infos["agent_0"]["goal_index"] == 3
    _, rewards, terms, _, infos = env.step(act)
    assert infos["agent_0"]["reached"] == [T] * 5 and infos["agent_0"]["success"] == 1.0
    assert all(terms.values()) and rewards["agent_0"] == 0.0


def test_the_expert_credits_by_the_same_rule_as_the_env(env, monkeypatch):
    calls = []
    monkeypatch.setattr(expert_module, "credit", lambda holds, k, *a: calls.append((list(holds), k)) or k + 1)
    first, _, _ = expert_module.run_expert_episode(env.task, seed=0, max_steps=5, settle_steps=None)
    assert first == [1, 2, 3, 4, 5] and [k for _, k in calls] == [0, 1, 2, 3, 4]


def test_the_goal_image_cache_key_changes_with_the_predicates(tmp_path, monkeypatch):
    from mango_manip import goal_cache

    package = tmp_path / "mango_manip"
    (package / "tasks").mkdir(parents=True)
    task_file = package / "tasks" / "lift_barrier.py"
    task_file.write_text("OPEN_MIN = 0.06\n")
    monkeypatch.setattr(goal_cache, "PACKAGE", package)
    goal_cache.code_fingerprint.cache_clear()
    before = goal_cache.code_fingerprint()
    task_file.write_text("OPEN_MIN = 0.05\n")  # a predicate's tolerance: the images it snapshots may change
    goal_cache.code_fingerprint.cache_clear()
    after = goal_cache.code_fingerprint()
    goal_cache.code_fingerprint.cache_clear()
    assert before != after
