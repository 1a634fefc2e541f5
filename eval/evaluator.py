"""Evaluate a policy on a task's predefined goals: the one evaluator of MangoBench. Its command line is
``eval/run_goals.py`` (= ``mango eval``, parsed in ``mangobench/commands/evaluate.py``).

Goals are numbered 1..5 in both families.
  * Locomotion: OGBench's five goals, each from a fresh reset (episode ``ep`` of goal ``k`` has the seed
    ``mango_core.seeds.loco_eval_seed(seed, k, ep)``, a stream of its own); ``--episodes`` per goal, all
    goals' episodes sharing the K envs; the mean over goals is Table 8's metric.
  * Manipulation: one episode gives the five goals in order (goal k+1 once goal k's predicate holds);
    ``--episodes`` episodes; per goal the fraction of episodes that reached it, the mean number of goals
    reached, and whole-task success (goal 5). Episode seeds come from their own stream
    (``mango_core.seeds.eval_seeds``), never one of the dataset's episode seeds. ``stage_start=K`` starts each
    episode at goal K's stage instead (the expert's state where goal K-1 was first reached, goal K active) and
    reports goals K..5.
K envs run in lockstep with one batched policy call per step, in W worker processes (by default one per core
when the evaluation is long enough to repay their start, else this process; eval/env_pool.py); an episode's
outcome does not depend on K or W. The trainer's periodic evaluation calls ``evaluate_agent``.
"""

from __future__ import annotations

import contextlib
import csv
import io
import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from tqdm import tqdm

from eval.env_pool import default_workers, family_of, make_pool, workers_pay
from eval.video import loco_goal_frame, manip_frame
from mango_core.io import atomic_path, write_video
from mango_core.seeds import eval_seeds, loco_eval_seed

LOCO_GOALS = 5  # OGBench's evaluation goals per locomotion task (all of them, by default)

# torch (10-13 s, measured on a loaded 2-core machine; eval.policies imports it) is imported inside the functions
# that act with a network: scripted evaluations (`mango rollout`) and `import eval.evaluator` do without it


@dataclass
class GoalReport:
    """Per-goal success of one evaluation. ``per_goal[k]`` (k = 1..5) holds one 0/1 per episode."""

    task: str
    agent_conf: str
    family: str  # "loco" or "manip"
    goal_names: list = field(default_factory=list)
    per_goal: dict = field(default_factory=dict)
    policy: str = ""
    seeds: list = field(default_factory=list)
    stage_start: int = 1  # manipulation: the goal whose stage each episode started at (1: the ordinary start)

    def rate(self, k: int) -> float:
        return float(np.mean(self.per_goal[k]))

    @property
    def mean(self) -> float:
        """Mean over goals of the per-goal success rate (Table 8's metric; manipulation: goals reached / 5)."""
        return float(np.mean([self.rate(k) for k in self.per_goal]))

    @property
    def goals_reached(self) -> float:
        """Manipulation: the mean number of goals an episode reached (goals are reached in order)."""
        return float(sum(self.rate(k) for k in self.per_goal))

    @property
    def task_success(self) -> float:
        return self.rate(max(self.per_goal))

    def summary(self) -> dict:
        out = {"task": self.task, "agent_conf": self.agent_conf, "family": self.family, "policy": self.policy,
               "episodes": len(next(iter(self.per_goal.values()))),
               "per_goal": {str(k): self.rate(k) for k in sorted(self.per_goal)},
               "goal_names": {str(k): n for k, n in zip(sorted(self.per_goal), self.goal_names)}, "mean": self.mean}
        if self.family == "manip":
            out.update(goals_reached=self.goals_reached, task_success=self.task_success)
            if self.stage_start > 1:
                out["stage_start"] = self.stage_start
        return out

    def lines(self) -> list[str]:
        n = len(next(iter(self.per_goal.values())))
        if self.family == "loco":
            out = [f"{self.task} ({self.agent_conf}) {self.policy}".rstrip()]
            out += [f"  goal {k}: success {100 * self.rate(k):5.1f}%  ({n} episode{'s' * (n != 1)})"
                    for k in sorted(self.per_goal)]
            return out + [f"  mean over goals: {100 * self.mean:5.1f}%"]
        out = [f"{self.task} {self.policy}: {n} episode{'s' * (n != 1)}, the goals given in order".replace("  ", " ")]
        if self.stage_start > 1:
            out[0] += f", each from the start of goal {self.stage_start} ({self.goal_names[0]}): the expert's state there"
        out += [f"  goal {k} {name:<8s}: success {100 * self.rate(k):5.1f}%" for k, name in zip(sorted(self.per_goal), self.goal_names)]
        out.append(f"  goals reached: {self.goals_reached:.2f} of {len(self.per_goal)} per episode")
        return out + [f"  whole task: success {100 * self.task_success:5.1f}%"]


# ------------------------------------------------------------------------------------------ running


def run_episodes(pool, policy, resets, record=(), frame=None, bar=None):
    """Run one episode per ``(seed, options)`` in ``resets`` on the pool's K envs, its groups in turn, each in
    lockstep.

    Returns (outcomes, videos): per episode ``(max success over its steps, its last infos)``; the frames
    (``frame(env, obs, infos)``, made beside the env) of the episodes whose indices are in ``record``, in
    index order."""
    outcomes = [None] * len(resets)
    clips = {ep: [] for ep in sorted(set(record))}
    scripted = policy if getattr(policy, "runs_beside_env", False) else None
    state = {}  # slot -> [episode, obs, goals, success]
    pending = iter(range(len(resets)))

    def start(slot):
        ep = next(pending, None)
        if ep is None:
            return
        seed, options = resets[ep]
        obs, infos, _, image = pool.reset(slot, seed, options, scripted, frame if ep in clips else None)
        if scripted is None:
            policy.reset(slot, None, seed)
        state[slot] = [ep, obs, {a: infos[a].get("goal") for a in infos}, 0.0]
        if image is not None:
            clips[ep].append(image)

    def finish(slots, handle):
        for slot, (obs, infos, done, image) in zip(slots, pool.collect(handle)):
            st = state[slot]
            first = next(iter(infos.values()))
            st[1], st[3] = obs, max(st[3], float(first["success"]))
            if "goal" in first:  # manipulation: the goal image moves on with the active goal
                st[2] = {a: infos[a]["goal"] for a in infos}
            if image is not None:
                clips[st[0]].append(image)
            if done:
                outcomes[st[0]] = (st[3], infos)
                del state[slot]
                if bar is not None:
                    bar.update(1)
                start(slot)

    for slot in range(pool.size):
        start(slot)
    # the groups take turns: while the workers step one group, the policy acts for the next (one group: lockstep)
    groups, in_flight = pool.groups, {}
    while state:
        for g, group in enumerate(groups):
            if g in in_flight:
                finish(*in_flight.pop(g))
            slots = [s for s in group if s in state]
            if not slots:
                continue
            if scripted is None:
                actions = policy.act(slots, [state[s][1] for s in slots], [state[s][2] for s in slots])
            else:
                actions = [None] * len(slots)
            in_flight[g] = (slots, pool.submit(slots, actions))
    return outcomes, list(clips.values())


# a manipulation reset for a scripted controller: from goal 0, without the goal images or the agent cameras
SCRIPTED_RESET = {"goal": 0, "goals": False, "images": False}


def evaluate_manip(pool, policy, episodes, seed, exclude_seeds=(), video_episodes=0, bar=None, stage_start=1):
    """Sequential-goal episodes of a manipulation task, each from goal ``stage_start``'s stage (1..5; 1: the
    ordinary reset): (GoalReport of goals ``stage_start``..5, videos)."""
    info = pool.info
    n = len(info.goal_names)
    if not (isinstance(stage_start, int) and 1 <= stage_start <= n):
        raise ValueError(f"--stage-start must be a goal number in 1..{n} ({', '.join(info.goal_names)}), got {stage_start!r}")
    seeds = eval_seeds(episodes, seed, exclude_seeds)
    # from a stage's start the env's option (0-based) makes that goal the active one
    start = {"stage_start": stage_start - 1} if stage_start > 1 else {"goal": 0}
    # a scripted controller reads the simulator, neither the goal images nor its cameras: its episodes skip the
    # expert rollout that makes the goals (about as long as a short episode) and the camera drawing, except
    # those filmed, whose frames show both
    scripted = getattr(policy, "runs_beside_env", False)
    unfilmed = {**start, "goals": False, "images": False}  # from goal 1: SCRIPTED_RESET
    resets = [(s, unfilmed if scripted and i >= video_episodes else start) for i, s in enumerate(seeds)]
    outcomes, videos = run_episodes(pool, policy, resets, range(video_episodes), manip_frame, bar)
    report = GoalReport(info.task_name, "2x1arm", "manip", list(info.goal_names[stage_start - 1:]), seeds=seeds,
                        stage_start=stage_start)
    for k in range(stage_start - 1, n):  # the goals before the stage's start were given, not reached
        report.per_goal[k + 1] = [float(infos["agent_0"]["reached"][k]) for _, infos in outcomes]
    return report, videos


def evaluate_loco(pool, policy, goals, episodes: int, seed: int, video_episodes=0, bar=None):
    """OGBench goals of a locomotion task, each episode from a fresh reset: ({goal: successes}, {(goal, ep):
    video}). All goals' episodes share the K envs in one lockstep run: a goal's few episodes alone (the
    trainer's evaluations, the tests) would leave most envs idle for the whole 1000-step horizon."""
    resets = [(loco_eval_seed(seed, k, ep), {"task_id": k}) for k in goals for ep in range(episodes)]
    shown = [i * episodes + ep for i in range(len(goals)) for ep in range(min(video_episodes, episodes))]
    outcomes, clips = run_episodes(pool, policy, resets, shown, loco_goal_frame, bar)
    per_goal = {k: [success for success, _ in outcomes[i * episodes:(i + 1) * episodes]] for i, k in enumerate(goals)}
    return per_goal, {(goals[i // episodes], i % episodes): clip for i, clip in zip(shown, clips)}


@contextlib.contextmanager
def torch_threads(n: int | None):
    """Acting is many small forward passes: one intra-op thread is fastest on a busy machine."""
    if not n:
        yield
        return
    import torch

    before = torch.get_num_threads()
    torch.set_num_threads(n)
    try:
        yield
    finally:
        torch.set_num_threads(before)


def evaluate(policy, task: str, agent_conf: str | None = None, episodes: int = 50, seed: int = 0, envs: int | None = None,
             video_dir=None, video_episodes: int = 0, max_steps: int | None = None, exclude_seeds=(), threads: int | None = 1,
             progress: bool = True, policy_name: str = "", goal_ids=None, videos: dict | None = None,
             workers: int | None = None, obs: str | None = None, stage_start: int = 1) -> GoalReport:
    """Evaluate ``policy`` (see ``eval.policies``) on ``task``'s goals; records the first ``video_episodes``
    episodes (of every goal, for locomotion) as mp4s under ``video_dir`` and/or as frames into ``videos``.
    ``goal_ids`` picks locomotion goals (default all five); manipulation episodes always give all in order.
    The ``envs`` envs run in ``workers`` processes (default: one per core where the evaluation is long
    enough to repay their start, ``env_pool.workers_pay``; 0: in this process). ``obs``: what a manipulation
    env's agents observe (the run's ``obs``: ``pixels`` or ``state``); ``stage_start``: the goal (1..5) whose
    stage each manipulation episode starts at (``evaluate_manip``)."""
    if episodes < 1:
        raise ValueError(f"--episodes must be >= 1, got {episodes}")
    video_episodes = min(video_episodes, episodes)  # an episode not run has no frames to write
    family = family_of(task)
    at_once = episodes * (len(goal_ids) if goal_ids else LOCO_GOALS) if family == "loco" else episodes
    if workers is None and not workers_pay(task, at_once, max_steps, getattr(policy, "runs_beside_env", False)):
        workers = 0
    # manipulation: two envs per worker, so that the workers step one env each while the policy acts for the
    # other's (run_episodes' groups)
    processes = default_workers() if workers is None else workers
    count = min(envs or (2 * max(1, processes) if family == "manip" else 25), at_once)
    if count < 1:
        raise ValueError(f"--envs must be >= 1, got {envs}")
    if goal_ids is not None and family == "manip":
        raise ValueError(f"--goals is for locomotion tasks; {task}'s episodes give all five goals in order")
    if stage_start != 1 and family != "manip":
        raise ValueError(f"--stage-start is for manipulation tasks; each of {task}'s goals starts from a fresh reset")
    if workers is not None and workers < 0:
        raise ValueError(f"--workers must be >= 0, got {workers}")
    pool = make_pool(task, agent_conf, count, workers, max_steps, obs)
    goals = None
    if family == "loco":
        all_ids = list(range(1, pool.info.num_tasks + 1))
        goals = all_ids if goal_ids is None else list(goal_ids)
        if not goals or any(k not in all_ids for k in goals):
            pool.close()
            raise ValueError(f"goal ids must be among {all_ids} for {task}, got {goals}")
    total = episodes * (len(goals) if goals else 1)
    bar = tqdm(total=total, desc=f"eval {task}", unit="episode", disable=not progress, leave=False)
    videos = {} if videos is None else videos
    try:
        with torch_threads(threads):
            if family == "manip":
                report, clips = evaluate_manip(pool, policy, episodes, seed, exclude_seeds, video_episodes, bar,
                                               stage_start)
                videos.update({f"{task}_ep{i}": c for i, c in enumerate(clips)})
            else:
                info = pool.info
                report = GoalReport(info.task_name, info.agent_conf, "loco", [f"goal{k}" for k in goals])
                report.per_goal, clips = evaluate_loco(pool, policy, goals, episodes, seed, video_episodes, bar)
                videos.update({f"{task}_goal{k}_ep{ep}": c for (k, ep), c in clips.items()})
    finally:
        bar.close()
        pool.close()
    report.policy = policy_name or getattr(policy, "name", "")
    if video_dir is not None:
        for name, frames in videos.items():
            write_video(Path(video_dir) / f"{name}.mp4", frames, fps=20)
    return report


def evaluate_agent(agent, config: dict, episodes: int, seed: int = 0, progress: bool = False, **kwargs) -> GoalReport:
    """A trained agent on its run's task (the trainer's periodic and final evaluation)."""
    from eval.policies import policy_for

    policy = policy_for(agent, config["agents"], config["action_dims"])
    was_training = agent.training
    try:
        return evaluate(policy, config["task"], config.get("agent_conf"), episodes, seed, progress=progress,
                        exclude_seeds=config.get("dataset_seeds", ()), policy_name=config["algo"],
                        obs=config.get("obs"), **kwargs)
    finally:
        agent.train(was_training)


# ------------------------------------------------------------------------------------------- output


def write_outputs(report: GoalReport, out, meta: dict) -> list[Path]:
    """``out`` (.json) and its .csv sibling (one row per goal), atomically."""
    json_path = Path(out)
    csv_path = json_path.with_suffix(".csv")
    with atomic_path(json_path) as tmp:
        tmp.write_text(json.dumps({**meta, **report.summary(), "seeds": report.seeds}, indent=2))
    buf = io.StringIO()
    w = csv.writer(buf)
    w.writerow(["task", "agent_conf", "policy", "goal", "goal_name", "success", "episodes"])
    for k, name in zip(sorted(report.per_goal), report.goal_names):
        w.writerow([report.task, report.agent_conf, report.policy, k, name, f"{report.rate(k):.4f}", len(report.per_goal[k])])
    with atomic_path(csv_path) as tmp:
        tmp.write_text(buf.getvalue())
    return [json_path, csv_path]
