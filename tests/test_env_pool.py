"""The evaluator's envs in worker processes (eval/env_pool.py): the same outcomes, seed by seed, for any K."""

import numpy as np
import pytest

from eval.env_pool import LocalEnvs, WorkerEnvs, make_pool
from eval.policies import scripted_policy
from eval.evaluator import evaluate


def test_make_pool_puts_envs_in_workers_by_default_and_in_process_on_request():
    pool = make_pool("pointmaze-medium-navigate-v0", "2x1", 4, workers=2)
    local = make_pool("pointmaze-medium-navigate-v0", "2x1", 4, workers=0)
    try:
        assert isinstance(pool, WorkerEnvs) and pool.workers == 2 and pool.size == 4
        assert pool.info.task_name == "pointmaze-medium-navigate-v0" and pool.info.num_tasks == 5
        obs, infos, done, frame = pool.reset(2, 5, {"task_id": 1})
        assert set(obs) == {"agent_0", "agent_1"} and not done and frame is None
        # two groups, each one env per worker (slot s lives in worker s % 2), that the evaluator steps in turn
        assert pool.groups == [[0, 1], [2, 3]] and isinstance(local, LocalEnvs) and local.groups == [[0, 1, 2, 3]]
        # a reset sent while another slot's step of the same worker is still out: each reply goes to its request
        for p in (pool, local):
            for slot in range(4):
                p.reset(slot, 10 + slot, {"task_id": 1 + slot})
        act = [{"agent_0": np.full(1, 0.5), "agent_1": np.full(1, -0.5)}] * 2
        handle = pool.submit([0, 1], act)  # group 0: a step out in each worker
        reset_obs = pool.reset(2, 7, {"task_id": 3})[0]  # slot 2: worker 0's other env
        stepped = pool.collect(handle)
        local_stepped = local.step([0, 1], act)
        assert all(np.array_equal(reset_obs[a], local.reset(2, 7, {"task_id": 3})[0][a]) for a in reset_obs)
        for got, want in zip(stepped, local_stepped):
            assert all(np.array_equal(got[0][a], want[0][a]) for a in want[0])
        assert not np.array_equal(stepped[0][0]["agent_0"], stepped[1][0]["agent_0"])  # two different episodes
    finally:
        pool.close()
        local.close()


def test_the_default_keeps_evaluations_too_short_for_workers_in_this_process(monkeypatch):
    """Workers by default only where the evaluation repays their start: never for pointmaze, whose step is
    cheaper than a pipe round trip; for an ant maze from 20,000 env steps; for manipulation from 500, and
    from 5,000 for a scripted controller, whose steps draw no camera views."""
    from eval import evaluator
    from eval.env_pool import workers_pay

    pools = []
    real = evaluator.make_pool
    monkeypatch.setattr(evaluator, "make_pool", lambda *a, **k: pools.append(real(*a, **k)) or pools[-1])
    for task, conf in (("pointmaze-medium-navigate-v0", "2x1"), ("antmaze-medium-navigate-v0", "2x4")):
        evaluate(scripted_policy("random", "loco"), task, conf, episodes=1, max_steps=5, progress=False)
    evaluate(scripted_policy("random", "loco"), "antmaze-medium-navigate-v0", "2x4", episodes=1, max_steps=5,
             workers=2, progress=False)  # a count named by the caller is kept
    assert [type(p) for p in pools] == [LocalEnvs, LocalEnvs, WorkerEnvs]
    assert not workers_pay("pointmaze-medium-navigate-v0", 250) and not workers_pay("antmaze-medium-navigate-v0", 5)
    assert workers_pay("antmaze-medium-navigate-v0", 20) and workers_pay("antmaze-large-navigate-v0", 40, 500)
    assert not workers_pay("lift-barrier", 4, 100) and workers_pay("lift-barrier", 2, 250)
    assert workers_pay("place-food", 2)  # full-length episodes: the horizon (500) without loading the task
    assert not workers_pay("lift-barrier", 10, 250, scripted=True) and workers_pay("lift-barrier", 20, 250, scripted=True)
    assert not workers_pay("place-food", 19, scripted=True) and workers_pay("place-food", 20, scripted=True)
    assert workers_pay("antmaze-medium-navigate-v0", 20, scripted=True)  # locomotion: the same rule for any policy
    evaluate(scripted_policy("expert", "manip"), "lift-barrier", episodes=2, max_steps=250, progress=False)
    evaluate(scripted_policy("random", "manip"), "lift-barrier", episodes=2, max_steps=250, progress=False)
    # (a learned agent's 2 x 250 steps would go to workers; a scripted controller's stay here)
    assert [type(p) for p in pools[3:]] == [LocalEnvs, LocalEnvs]


def test_locomotion_outcomes_do_not_depend_on_envs_or_workers():
    # a noisy oracle on short episodes reaches some goals and misses others: outcomes that could differ
    policy = scripted_policy("oracle", "loco", noise=0.8)
    runs = [evaluate(policy, "pointmaze-medium-navigate-v0", "2x1", episodes=6, seed=3, envs=envs, workers=workers,
                     max_steps=250, goal_ids=[1, 2], progress=False) for envs, workers in ((1, 0), (4, 2), (6, 2))]
    first = runs[0].per_goal
    assert 0 < np.mean([v for g in first.values() for v in g]) < 1
    for r in runs[1:]:
        assert r.per_goal == first


def _sim_state(env, obs, infos):
    """A recorded episode's "frame": the whole simulator state (made in the env's worker; picklable by name)."""
    return env.state()


@pytest.mark.slow
def test_manipulation_outcomes_of_a_trained_agent_do_not_depend_on_envs_or_workers():
    from baselines.checkpoints import load_agent
    from eval.policies import policy_for
    from eval.evaluator import eval_seeds, run_episodes, torch_threads

    agent, config, _ = load_agent("assets/manip/lift-barrier-ihiql.pt")
    seeds = eval_seeds(3, 5)
    runs = []
    for envs, workers in ((1, 0), (4, 2)):  # 4: two groups of one env per worker, stepped in turn
        policy = policy_for(agent, config["agents"], config["action_dims"])
        pool = make_pool("lift-barrier", None, envs, workers, max_steps=60)
        try:  # the evaluator's own loop (one torch thread, as evaluate's), recording every step's simulator state
            with torch_threads(1):
                runs.append(run_episodes(pool, policy, [(s, {"goal": 0}) for s in seeds], record=range(3),
                                           frame=_sim_state))
        finally:
            pool.close()
    (out1, states1), (out2, states2) = runs
    for ep, seed in enumerate(seeds):  # per seed: the goals reached and the whole trajectory, bit for bit
        assert out1[ep][1]["agent_0"]["reached"] == out2[ep][1]["agent_0"]["reached"], seed
        assert len(states1[ep]) == len(states2[ep]) == 61, seed  # the reset and 60 steps
        assert all(np.array_equal(a, b) for a, b in zip(states1[ep], states2[ep])), seed
    assert any(out1[ep][1]["agent_0"]["reached"][0] for ep in range(3))  # the agents do reach goal 1
    # the seeds' episodes differ from one another, so outcomes swapped between seeds would not pass
    assert not np.array_equal(states1[0][-1], states1[1][-1]) and not np.array_equal(states1[1][-1], states1[2][-1])


def test_bad_input_raised_in_a_worker_stays_a_one_line_value_error():
    pool = make_pool("pointmaze-medium-navigate-v0", "2x1", 2, workers=2)
    try:
        with pytest.raises(ValueError, match="(?i)seed") as err:
            pool.reset(1, -3, {"task_id": 1})
        assert "\n" not in str(err.value)
        assert pool.reset(1, 3, {"task_id": 1})[0]  # the worker is still serving
    finally:
        pool.close()
    with pytest.raises(ValueError, match="max_episode_steps"):
        make_pool("lift-barrier", None, 2, workers=2, max_steps=600)
