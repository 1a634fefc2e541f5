"""The evaluator (eval/run_goals.py, eval/env_pool.py, eval/policies.py, eval/video.py) against hand-scripted
episodes whose outcome is known in advance.

Manipulation: real lift-barrier envs in the evaluator's own pool (``LocalEnvs``), stepped by the real
sequential-goal logic of ``BimanualEnv.step``; only the task's goal predicates are scripted (which goals hold
at which step of which episode), so every per-goal figure below is counted by hand from the script.
Locomotion: real pointmaze envs, with a scripted policy that puts the point on its goal at a chosen step.
"""

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import csv
import json
import types

import numpy as np
import pytest
import torch

from eval.env_pool import LocalEnvs
from eval.policies import policy_for
from eval.evaluator import GoalReport, eval_seeds, evaluate, evaluate_manip, run_episodes, write_outputs
from mango_core.seeds import loco_eval_seed

MAX_STEPS = 10
N_GOALS = 5
# goal images whose every pixel names the goal and the agent: 20 k + 10 i + 10
CODED_GOALS = np.stack([np.stack([np.full((64, 64, 3), 20 * k + 10 * i + 10, np.uint8) for i in range(2)])
                        for k in range(N_GOALS)])

# scripts: step (1-based, as env.steps counts) -> the goal indices (0-based) whose predicate holds then
TWO_THEN_TIMEOUT = {2: [0], 4: [1]}  # goals 1, 2 reached; nothing more until the step limit
ALL_FIVE = {1: [0], 2: [1], 3: [2], 4: [3], 5: [4]}  # the whole task by step 5: the episode ends there
LATER_EARLY = {1: [2, 4], 2: [1, 2, 3, 4], 3: [0], 5: [2], 6: [4]}  # goals 2-5 hold, but only out of turn
NEVER_FIRST = {t: [1, 2, 3, 4] for t in range(1, MAX_STEPS + 1)}  # every goal but the first, every step


def coded_goal_index(image) -> tuple[int, int]:
    """(goal, agent) of a CODED_GOALS image."""
    v = int(np.asarray(image)[0, 0, 0]) - 10
    return v // 20, (v % 20) // 10


@pytest.fixture(scope="module")
def pool():
    """Two real lift-barrier envs in the evaluator's in-process pool, episodes cut at MAX_STEPS."""
    p = LocalEnvs("lift-barrier", None, 2, max_steps=MAX_STEPS)
    yield p
    p.close()


@pytest.fixture
def script(pool, monkeypatch):
    """``script(plans, goal_images=CODED_GOALS)``: episode seed -> its script, on every env of the pool."""

    def apply(plans, goal_images=CODED_GOALS):
        for slot in pool._slots:
            env = slot.env
            if goal_images is not None:
                monkeypatch.setattr(env, "expert_goal_images", lambda seed: goal_images)
            monkeypatch.setattr(env.task, "goal_checks", lambda env=env: {
                name: k in plans[env.seed_value].get(env.steps, ()) for k, name in enumerate(env.goal_names)})

    return apply


class MovingPolicy:
    """An evaluation policy (``reset``/``act``) that swings both arms' base joints, so the views change every
    step, and records what it was given per episode seed."""

    def __init__(self):
        self.seen, self.slot_seed = {}, {}

    def reset(self, slot, env, seed):
        self.slot_seed[slot] = seed
        self.seen[seed] = []

    def act(self, slots, observations, goals):
        for slot, obs, goal in zip(slots, observations, goals):
            self.seen[self.slot_seed[slot]].append((obs, goal))
        return [{a: np.r_[0.8, 0.4, 0, 0, 0, 0, 0, -1.0] for a in obs} for obs in observations]


def as_k1(pool):
    """The same pool's first env alone: K = 1."""
    return types.SimpleNamespace(size=1, info=pool.info, reset=pool.reset, step=pool.step, groups=[[0]],
                                 submit=pool.submit, collect=pool.collect)


def test_goals_one_and_two_then_a_time_out(pool, script):
    (seed,) = eval_seeds(1, 0)
    script({seed: TWO_THEN_TIMEOUT})
    policy = MovingPolicy()
    report, _ = evaluate_manip(pool, policy, episodes=1, seed=0)
    assert report.seeds == [seed]
    assert [report.per_goal[k] for k in range(1, 6)] == [[1.0], [1.0], [0.0], [0.0], [0.0]]
    assert report.goals_reached == 2.0 and report.task_success == 0.0 and report.mean == pytest.approx(0.4)
    seen = policy.seen[seed]
    assert len(seen) == MAX_STEPS  # it ran to the step limit
    # the goal image each agent was given moved on with the active goal: goal 1 before step 2, 2 before step 4, then 3
    assert [coded_goal_index(g["agent_0"])[0] for _, g in seen] == [0, 0, 1, 1, 2, 2, 2, 2, 2, 2]
    assert all(coded_goal_index(g["agent_1"]) == (coded_goal_index(g["agent_0"])[0], 1) for _, g in seen)


def test_a_later_goal_holding_early_does_not_count(pool, script):
    seeds = eval_seeds(3, 0)
    script({seeds[0]: LATER_EARLY, seeds[1]: NEVER_FIRST, seeds[2]: ALL_FIVE})
    report, _ = evaluate_manip(pool, MovingPolicy(), episodes=3, seed=0)
    # LATER_EARLY: goal 1 at step 3; goal 3 holds at step 5 while goal 2 is the active one; goals 2-5 held only
    # before goal 1 was reached. NEVER_FIRST: goals 2-5 hold throughout, goal 1 never. ALL_FIVE: everything.
    assert report.per_goal == {1: [1.0, 0.0, 1.0], 2: [0.0, 0.0, 1.0], 3: [0.0, 0.0, 1.0], 4: [0.0, 0.0, 1.0],
                               5: [0.0, 0.0, 1.0]}
    assert report.goals_reached == pytest.approx(2.0) and report.task_success == pytest.approx(1 / 3)


def test_two_envs_in_lockstep_give_every_seed_the_outcome_of_one_env(pool, script):
    """Episodes of different lengths (ALL_FIVE ends at step 5) make the two slots start their next episodes at
    different steps; each seed must still get its own outcome, as with one env."""
    seeds = eval_seeds(5, 0)
    plans = [TWO_THEN_TIMEOUT, ALL_FIVE, LATER_EARLY, NEVER_FIRST, ALL_FIVE]
    script(dict(zip(seeds, plans)))
    runs = {}
    for k, p in (("K=1", as_k1(pool)), ("K=2", pool)):
        policy = MovingPolicy()
        runs[k] = evaluate_manip(p, policy, episodes=5, seed=0)[0], policy
    want = {1: [1, 1, 1, 0, 1], 2: [1, 1, 0, 0, 1], 3: [0, 1, 0, 0, 1], 4: [0, 1, 0, 0, 1], 5: [0, 1, 0, 0, 1]}
    for k, (report, policy) in runs.items():
        assert report.seeds == seeds, k
        assert report.per_goal == {g: [float(v) for v in vs] for g, vs in want.items()}, k
        assert [len(policy.seen[s]) for s in seeds] == [10, 5, 10, 10, 5], k  # each episode's own length
    one, two = runs["K=1"][1], runs["K=2"][1]
    for s in seeds:  # the same observations and goals, step by step, whichever slot ran the seed
        for (o1, g1), (o2, g2) in zip(one.seen[s], two.seen[s]):
            for a in o1:
                np.testing.assert_array_equal(o1[a], o2[a])
                np.testing.assert_array_equal(g1[a], g2[a])


def test_a_scripted_policy_s_episodes_skip_the_goal_images_and_cameras_except_those_filmed(pool, script,
                                                                                           monkeypatch):
    from eval.policies import scripted_policy

    seeds = eval_seeds(3, 0)
    script(dict(zip(seeds, (ALL_FIVE, TWO_THEN_TIMEOUT, LATER_EARLY))), goal_images=None)
    made, drawn = [], []  # episode seeds whose goal images were made; whose cameras were drawn (once per draw)
    for slot in pool._slots:
        env = slot.env
        monkeypatch.setattr(env, "expert_goal_images", lambda seed: made.append(seed) or CODED_GOALS)
        real = env.agent_images
        monkeypatch.setattr(env, "agent_images", lambda env=env, real=real: drawn.append(env.seed_value) or real())
    # per goal, the three episodes: the whole task; goals 1 and 2; goal 1 (its later goals held out of turn)
    by_hand = [[1.0, 1.0, 1.0], [1.0, 1.0, 0.0], [1.0, 0.0, 0.0], [1.0, 0.0, 0.0], [1.0, 0.0, 0.0]]
    for filmed in (0, 1):
        made.clear(), drawn.clear()
        report, videos = evaluate_manip(pool, scripted_policy("random", "manip"), episodes=3, seed=0,
                                        video_episodes=filmed)
        assert [report.per_goal[k] for k in range(1, 6)] == by_hand
        assert made == seeds[:filmed] and len(videos) == filmed
        # the filmed episode (ALL_FIVE: 5 steps) is drawn at its reset and every step, the others never
        assert drawn == [seeds[0]] * 6 * filmed
    made.clear(), drawn.clear()
    policy = MovingPolicy()  # a learned agent's policy is given its goals and its cameras' images
    evaluate_manip(pool, policy, episodes=3, seed=0)
    assert sorted(made) == sorted(seeds)
    assert sorted(set(drawn)) == sorted(seeds) and len(drawn) == 3 + 5 + 2 * MAX_STEPS
    assert all(obs["agent_0"].any() for s in seeds for obs, _ in policy.seen[s])  # not the black blind images


def test_video_tiles_show_each_agent_s_current_view_and_goal_and_the_caption_follows_the_goal(pool, script):
    from eval.video import BAR, LABEL, labelled_tile, manip_frame, with_caption

    (seed,) = eval_seeds(1, 0)
    pool._slots[0].env.expert_goal_images(seed)  # the real goal images (the expert's run from the seed), cached
    script({seed: TWO_THEN_TIMEOUT}, goal_images=None)  # before the predicates are scripted
    frame = lambda env, obs, infos: (manip_frame(env, obs, infos), obs, env.goal_images)  # noqa: E731
    _, (clip,) = run_episodes(pool, MovingPolicy(), [(seed, {"goal": 0})], record=[0], frame=frame)
    assert len(clip) == MAX_STEPS + 1  # the reset and every step
    goals = clip[0][2]
    assert all(not np.array_equal(goals[k], goals[k + 1]) for k in range(2))
    names = pool.info.goal_names
    tile = LABEL + 128  # each 64x64 image drawn at 2x under its label strip
    blank = np.zeros((64, 64, 3), np.uint8)
    for t, (image, obs, _) in enumerate(clip):
        assert image.shape == (BAR + 2 * tile, 512, 3) and image.dtype == np.uint8
        k = 0 if t < 2 else 1 if t < 4 else 2  # the script: goal 1 reached at step 2, goal 2 at step 4
        grid = image[BAR:, 256:]
        for i, a in enumerate(("agent_0", "agent_1")):
            view = grid[tile * i + LABEL:tile * (i + 1), :128]
            goal = grid[tile * i + LABEL:tile * (i + 1), 128:256]
            for dy in (0, 1):  # nearest-neighbour: every pixel a 2x2 block of the agent's image
                for dx in (0, 1):
                    assert np.array_equal(view[dy::2, dx::2], obs[a]), (t, a)
                    assert np.array_equal(goal[dy::2, dx::2], goals[k, i]), (t, a)
            for j, what in enumerate(("view", "goal")):  # each tile under its own label
                label = grid[tile * i:tile * i + LABEL, 128 * j:128 * (j + 1)]
                assert np.array_equal(label, labelled_tile(blank, 2, f"agent {i} {what}")[:LABEL]), (t, a, what)
                assert label.any()
        caption = f"goal {k + 1}/5 {names[k]}   reached {k}/5   step {t}"
        assert np.array_equal(image[:BAR], with_caption(np.zeros((1, 512, 3), np.uint8), caption)[:BAR]), t
    labels = [labelled_tile(blank, 2, f"agent {i} {w}")[:LABEL] for i in (0, 1) for w in ("view", "goal")]
    assert all(not np.array_equal(labels[0], other) for other in labels[1:])  # the labels say different things
    assert not np.array_equal(clip[0][1]["agent_0"], clip[0][1]["agent_1"])  # a swapped tile would be seen
    assert all(not np.array_equal(clip[t][1]["agent_0"], clip[t + 1][1]["agent_0"]) for t in range(MAX_STEPS))
    assert not np.array_equal(clip[1][0][:BAR], clip[2][0][:BAR])  # the caption changed with the goal


def _pixel_agent(kind):
    from baselines.common import Spec
    from baselines.sampler import GoalSampler
    from test_pixels import PIXELS, coded_images

    spec = Spec.from_sampler(GoalSampler(coded_images(steps=100), seed=0))
    torch.manual_seed(0)
    if kind == "dp":
        from baselines.dp import DP, DPConfig

        return DP(spec, DPConfig(down_dims=(16, 32), step_embed_dim=16, n_groups=4, horizon=8, n_action_steps=4,
                                 encoder="impala_small", encoder_dim=8))
    from baselines.gcmbc import GCMBC, GCMBCConfig

    return GCMBC(spec, GCMBCConfig(**PIXELS))


@pytest.mark.parametrize("kind", ["gcmbc", "dp"])
def test_a_trained_agent_is_given_the_env_s_uint8_images_unchanged(pool, script, monkeypatch, kind):
    """The encoders accept floats too, so a float cast (or a /255) on the way from the env to the agent would
    go unnoticed by every other test: record what the agent's own entry point receives."""
    torch.set_num_threads(1)  # as evaluate() acts (restored after the test)
    (seed,) = eval_seeds(1, 0)
    script({seed: TWO_THEN_TIMEOUT})
    agent = _pixel_agent(kind)
    policy = policy_for(agent, ["agent_0", "agent_1"], [8, 8])
    given, received = [], []
    entry = "predict_action" if kind == "dp" else "act"
    inner = getattr(agent, entry)
    monkeypatch.setattr(agent, entry,
                        lambda obs, goals, *a, **kw: received.append((obs, goals)) or inner(obs, goals, *a, **kw))
    outer = policy.act
    monkeypatch.setattr(policy, "act", lambda s, o, g: given.append((o, g)) or outer(s, o, g))
    evaluate_manip(pool, policy, episodes=1, seed=0)
    assert len(given) == MAX_STEPS and received
    for obs, goals in received:
        assert obs.dtype == torch.uint8 and goals.dtype == torch.uint8
    if kind == "dp":  # plans every n_action_steps = 4 steps and when the goal changes, from the last 2 frames
        planned_at = [0, 2, 4, 8]  # step 2: goal 2 active; 4: goal 3; 8: the queue ran out
        assert len(received) == len(planned_at)
        for (hist, goals), t in zip(received, planned_at):
            assert hist.shape == (2, 2, 2, 64, 64, 3) and goals.shape == (2, 2, 64, 64, 3)  # padded to 2 envs
            frames = [given[max(t - 1, 0)][0][0], given[t][0][0]]
            for i, a in enumerate(("agent_0", "agent_1")):
                for f in range(2):
                    assert torch.equal(hist[i, 0, f], torch.from_numpy(frames[f][a]))
                assert torch.equal(goals[i, 0], torch.from_numpy(given[t][1][0][a]))
    else:
        assert len(received) == MAX_STEPS
        for (obs, goals), (o, g) in zip(received, given):
            assert obs.shape == (2, 2, 64, 64, 3)  # one env padded to the fixed batch of 2
            for i, a in enumerate(("agent_0", "agent_1")):
                assert torch.equal(obs[i, 0], torch.from_numpy(o[0][a])) and torch.equal(goals[i, 0], torch.from_numpy(g[0][a]))


# ------------------------------------------------------------------------------------------ locomotion


class GoalAtStep:
    """A scripted locomotion policy: puts the point on its goal (at rest) just before step ``when[(goal, ep)]``
    of the episode, zero actions otherwise; it knows the episode by its seed (``loco_eval_seed(base, k, ep)``)."""

    runs_beside_env = True
    name = "teleport"

    def __init__(self, base, when):
        self.when = {loco_eval_seed(base, k, ep): at for (k, ep), at in when.items()}

    def controller(self, env, seed):
        return _Teleport(env, self.when.get(seed))


class _Teleport:
    def __init__(self, env, at):
        self.env, self.at, self.steps = env, at, 0

    def act(self, observations, goals):
        self.steps += 1
        if self.steps == self.at:
            self.env.maze.set_state(np.array(self.env.maze.cur_goal_xy), np.zeros(2))
        return {a: np.zeros(1) for a in self.env.possible_agents}


def test_locomotion_success_per_episode_is_the_hand_count():
    # max_steps 6: a goal reached at step 6 counts, one at step 7 is past the end of the episode
    when = {(1, 0): 2, (1, 2): 6, (1, 3): 7, (2, 0): 4, (2, 1): 1, (2, 3): 3}
    report = evaluate(GoalAtStep(3, when), "pointmaze-medium-navigate-v0", "2x1", episodes=4, seed=3, envs=2,
                      workers=0, max_steps=6, goal_ids=[1, 2], progress=False)
    assert report.per_goal == {1: [1.0, 0.0, 1.0, 0.0], 2: [1.0, 1.0, 0.0, 1.0]}
    assert report.rate(1) == 0.5 and report.rate(2) == 0.75 and report.mean == 0.625
    assert report.lines() == ["pointmaze-medium-navigate-v0 (2x1) teleport",
                              "  goal 1: success  50.0%  (4 episodes)", "  goal 2: success  75.0%  (4 episodes)",
                              "  mean over goals:  62.5%"]


# -------------------------------------------------------------------------------------------- report


def test_report_summary_mean_goals_reached_and_csv_by_hand(tmp_path):
    names = ["descend", "dock", "grab", "lift", "hold"]
    per_goal = {1: [1, 1, 1, 0], 2: [1, 1, 0, 0], 3: [1, 0, 0, 0], 4: [1, 0, 0, 0], 5: [0, 0, 0, 0]}
    report = GoalReport("lift-barrier", "2x1arm", "manip", names, {k: [float(x) for x in v] for k, v in per_goal.items()},
                        policy="gcmbc", seeds=[11, 12, 13, 14])
    # goals reached per episode: 4, 2, 1, 0 -> 7 / 4; per-goal rates .75 .5 .25 .25 0 -> mean 1.75 / 5
    assert report.goals_reached == 1.75 and report.mean == pytest.approx(0.35) and report.task_success == 0.0
    assert report.summary() == {
        "task": "lift-barrier", "agent_conf": "2x1arm", "family": "manip", "policy": "gcmbc", "episodes": 4,
        "per_goal": {"1": 0.75, "2": 0.5, "3": 0.25, "4": 0.25, "5": 0.0},
        "goal_names": {"1": "descend", "2": "dock", "3": "grab", "4": "lift", "5": "hold"},
        "mean": pytest.approx(0.35), "goals_reached": 1.75, "task_success": 0.0}
    assert report.lines()[-2:] == ["  goals reached: 1.75 of 5 per episode", "  whole task: success   0.0%"]
    paths = write_outputs(report, tmp_path / "r.json", {"seed": 3})
    assert [p.name for p in paths] == ["r.json", "r.csv"]
    saved = json.loads(paths[0].read_text())
    assert saved["seed"] == 3 and saved["seeds"] == [11, 12, 13, 14] and saved["goals_reached"] == 1.75
    with open(paths[1]) as f:
        rows = list(csv.reader(f))
    assert rows[0] == ["task", "agent_conf", "policy", "goal", "goal_name", "success", "episodes"]
    assert rows[1:] == [["lift-barrier", "2x1arm", "gcmbc", str(k), n, r, "4"]
                        for k, n, r in zip(range(1, 6), names, ["0.7500", "0.5000", "0.2500", "0.2500", "0.0000"])]
    loco = GoalReport("antmaze-medium-navigate-v0", "4x2", "loco", ["goal2", "goal4"], {2: [1.0, 0.0], 4: [1.0, 1.0]})
    assert loco.summary()["per_goal"] == {"2": 0.5, "4": 1.0} and loco.summary()["mean"] == 0.75
    assert "goals_reached" not in loco.summary() and "task_success" not in loco.summary()
