"""Goal-reaching evaluation of a multi-agent policy on the predefined goals of a locomotion task.

A policy is any object with ``act(observations, goals) -> actions`` (dicts keyed by agent name) and an
optional ``reset()``. Each of the task's goals (ogbench's five) starts from a fresh reset; Table 8's
number is the mean over goals of the per-goal success rate.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from tqdm import tqdm


@dataclass
class GoalReport:
    task: str
    agent_conf: str
    per_goal: dict[int, list[float]] = field(default_factory=dict)  # task_id -> success per episode

    def rate(self, task_id: int) -> float:
        return float(np.mean(self.per_goal[task_id]))

    @property
    def mean(self) -> float:
        return float(np.mean([self.rate(k) for k in self.per_goal]))

    def lines(self) -> list[str]:
        out = [f"{self.task} ({self.agent_conf})"]
        for k in sorted(self.per_goal):
            out.append(f"  goal {k}: success {100 * self.rate(k):5.1f}%  ({len(self.per_goal[k])} episodes)")
        out.append(f"  mean over goals: {100 * self.mean:5.1f}%")
        return out


def run_episode(env, policy, task_id: int, seed: int, record: bool = False):
    """One episode toward goal ``task_id``; returns (success, frames)."""
    obs, infos = env.reset(seed=seed, options={"task_id": task_id})
    goals = {a: infos[a]["goal"] for a in env.agents}
    if hasattr(policy, "reset"):
        policy.reset()
    frames = [env.render()] if record else []
    success = 0.0
    while env.agents:
        obs, _, _, _, infos = env.step(policy.act(obs, goals))
        success = max(success, next(iter(infos.values()))["success"])
        if record:
            frames.append(env.render())
    return success, frames


def evaluate_goals(env, policy, episodes: int, seed: int = 0, video_episodes: int = 0, progress: bool = True,
                   goal_ids=None):
    """Run ``episodes`` episodes per goal (all goals, or ``goal_ids``).

    Returns (GoalReport, frames of the first ``video_episodes`` episodes of every goal).
    """
    report = GoalReport(env.task_name, env.agent_conf)
    frames = []
    all_ids = list(range(1, env.num_tasks + 1))
    goal_ids = all_ids if goal_ids is None else list(goal_ids)
    if not goal_ids or any(k not in all_ids for k in goal_ids):
        raise ValueError(f"goal ids must be among {all_ids} for {env.task_name}, got {goal_ids}")
    bar = tqdm(total=len(goal_ids) * episodes, desc=f"eval {env.task_name}", disable=not progress, leave=False)
    for task_id in goal_ids:
        report.per_goal[task_id] = []
        for ep in range(episodes):
            record = ep < video_episodes
            success, ep_frames = run_episode(env, policy, task_id, seed=seed + 1000 * task_id + ep, record=record)
            report.per_goal[task_id].append(success)
            frames += ep_frames
            bar.update(1)
    bar.close()
    return report, frames
