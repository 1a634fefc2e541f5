"""Goal evaluation with many episodes in lockstep: one batched policy call per step for all running episodes.

Same episodes, seeds and report as ``eval.loco.evaluate_goals`` (episode ``ep`` of goal ``k`` resets with
seed ``seed + 1000 k + ep``); only the policy's forward passes are batched, which is what dominates a
small policy's evaluation on CPU. Policies here are agents (``act`` on stacked tensors), not dicts.
"""

from __future__ import annotations

import numpy as np
import torch
from tqdm import tqdm


def _stack(per_env: list[dict], names, width) -> torch.Tensor:
    x = np.zeros((len(names), len(per_env), width), dtype=np.float32)
    for e, d in enumerate(per_env):
        for i, n in enumerate(names):
            v = np.asarray(d[n], dtype=np.float32).reshape(-1)
            x[i, e, : v.shape[0]] = v
    return torch.from_numpy(x)


def evaluate_batched(agent, config, episodes: int, seed: int = 0, parallel: int = 25, progress: bool = False,
                     **env_kwargs):
    """GoalReport of ``agent`` on the task's goals, ``episodes`` per goal, temperature 0."""
    from eval.loco import GoalReport
    from mango_loco import make_env

    names, action_dims = config["agents"], config["action_dims"]
    width = agent.spec.obs_dim
    device = next(agent.parameters()).device
    envs = [make_env(config["task"], config["agent_conf"], **env_kwargs) for _ in range(min(parallel, episodes))]
    report = GoalReport(envs[0].task_name, envs[0].agent_conf)
    was_training = agent.training
    agent.eval()
    bar = tqdm(total=envs[0].num_tasks * episodes, desc=f"eval {config['task']}", disable=not progress, leave=False)
    try:
        for task_id in range(1, envs[0].num_tasks + 1):
            report.per_goal[task_id] = []
            for first in range(0, episodes, len(envs)):
                group = envs[: min(len(envs), episodes - first)]
                obs, goals = [], []
                for j, env in enumerate(group):
                    o, infos = env.reset(seed=seed + 1000 * task_id + first + j, options={"task_id": task_id})
                    obs.append(o)
                    goals.append({a: infos[a]["goal"] for a in env.agents})
                success = [0.0] * len(group)
                live = list(range(len(group)))
                while live:
                    with torch.no_grad():
                        act = agent.act(_stack([obs[j] for j in live], names, width).to(device),
                                        _stack([goals[j] for j in live], names, width).to(device))
                    act = act.cpu().numpy().astype(np.float64)
                    still = []
                    for col, j in enumerate(live):
                        env = group[j]
                        o, _, _, _, infos = env.step({n: act[i, col, : action_dims[i]] for i, n in enumerate(names)})
                        obs[j] = o
                        success[j] = max(success[j], next(iter(infos.values()))["success"])
                        if env.agents:
                            still.append(j)
                    live = still
                report.per_goal[task_id] += success
                bar.update(len(group))
    finally:
        bar.close()
        agent.train(was_training)
        for env in envs:
            env.close()
    return report
