"""``mango rollout lift-barrier|place-food --policy expert``: sequential goals, per-stage success, an mp4.

Each video frame shows the global camera beside a 2x2 grid: agent 0's view and its current goal image
(top), agent 1's view and its goal (bottom), the 64x64 images scaled up 2x.
"""

from __future__ import annotations

import numpy as np


def video_frame(env, obs, infos):
    big = env.render()
    scale = big.shape[0] // (2 * env.image_size)
    tiles = []
    for a in env.possible_agents:
        view = obs[a]["image"] if isinstance(obs[a], dict) else obs[a]
        goal = infos[a].get("goal", np.zeros_like(view))
        tiles.append(np.concatenate([view, goal], axis=1))
    grid = np.concatenate(tiles, axis=0)
    grid = np.kron(grid, np.ones((scale, scale, 1), dtype=np.uint8)) if scale > 1 else grid
    pad = big.shape[0] - grid.shape[0]
    grid = np.pad(grid, ((0, max(pad, 0)), (0, 0), (0, 0)))
    return np.concatenate([big, grid[: big.shape[0]]], axis=1)


def rollout(name, policy="expert", episodes=1, seed=0, noise=0.0, video=None, progress=True):
    """Run ``episodes`` sequential-goal episodes from seeds ``seed, seed+1, ...``; returns the per-goal success."""
    from tqdm import tqdm

    from .env import make_env
    from .expert import make_expert

    if policy not in ("expert", "random"):
        raise ValueError(f"--policy for manipulation tasks must be 'expert' or 'random', got {policy!r}")
    if episodes < 1:
        raise ValueError(f"--episodes must be >= 1, got {episodes}")
    env = make_env(name)
    reached = np.zeros((episodes, len(env.goal_names)), bool)
    frames = []
    rng = np.random.default_rng(seed)
    for e in tqdm(range(episodes), desc=f"rollout {name}", disable=not progress):
        obs, infos = env.reset(seed=seed + e)
        expert = make_expert(env, seed=seed + e, noise=noise) if policy == "expert" else None
        if video and e == 0:
            frames.append(video_frame(env, obs, infos))
        while env.agents:
            if expert is not None:
                actions = expert.act()
            else:
                actions = {a: rng.uniform(-1, 1, 8).astype(np.float32) for a in env.possible_agents}
            obs, _, _, _, infos = env.step(actions)
            if video and e == 0:
                frames.append(video_frame(env, obs, infos))
        reached[e] = infos["agent_0"]["reached"]
    env.close()
    report = {g: float(reached[:, k].mean()) for k, g in enumerate(env.goal_names)}
    return report, frames


def run_cli(args) -> int:
    from mangobench.io import write_video

    policy = "expert" if args.policy in (None, "oracle") else args.policy
    report, frames = rollout(args.name, policy=policy, episodes=args.episodes, seed=args.seed, noise=args.noise,
                             video=args.video)
    print(f"{args.name} ({policy}, {args.episodes} episode(s), seeds {args.seed}..{args.seed + args.episodes - 1})")
    for g, v in report.items():
        print(f"  {g:8s} {100 * v:5.1f}%")
    print(f"  task     {100 * list(report.values())[-1]:5.1f}%")
    if args.video:
        path = write_video(args.video, frames, fps=20)
        print(f"video: {path} ({len(frames)} frames)")
    return 0
