"""Evaluation video frames: what the policy saw, what it was asked for, and how far it got.

Manipulation: the global camera beside a 2x2 grid (agent 0's view and its current goal image on top,
agent 1's below, the 64x64 images scaled up); locomotion: the env's render. A text bar on top names the
current goal and the goals reached.
"""

from __future__ import annotations

import numpy as np
from PIL import Image, ImageDraw, ImageFont

BAR = 22  # pixels of the text bar above each frame


def with_caption(frame: np.ndarray, text: str) -> np.ndarray:
    """``frame`` under a black bar with ``text`` in white."""
    h, w, _ = frame.shape
    canvas = Image.new("RGB", (w, h + BAR))
    canvas.paste(Image.fromarray(frame), (0, BAR))
    try:
        font = ImageFont.load_default(size=14)
    except TypeError:  # Pillow < 10.1: the fixed bitmap font
        font = ImageFont.load_default()
    ImageDraw.Draw(canvas).text((4, 3), text, fill=(255, 255, 255), font=font)
    return np.asarray(canvas)


def manip_frame(env, obs, infos) -> np.ndarray:
    big = env.render()
    scale = max(1, big.shape[0] // (2 * env.image_size))
    tiles = []
    # agents that observe state vectors: their cameras drawn for the film alone, and no goal image (black)
    drawn = env.agent_images() if getattr(env, "obs_mode", "pixels") == "state" else None
    for i, a in enumerate(env.possible_agents):
        view = drawn[i] if drawn is not None else obs[a]["image"] if isinstance(obs[a], dict) else obs[a]
        goal = infos[a].get("goal", np.zeros_like(view)) if drawn is None else np.zeros_like(view)
        tiles.append(np.concatenate([view, goal], axis=1))
    grid = np.concatenate(tiles, axis=0)
    grid = np.kron(grid, np.ones((scale, scale, 1), dtype=np.uint8)) if scale > 1 else grid
    grid = np.pad(grid, ((0, max(big.shape[0] - grid.shape[0], 0)), (0, 0), (0, 0)))[: big.shape[0]]
    info = infos[env.possible_agents[0]]
    n = len(env.goal_names)
    if info["success"]:
        text = f"all {n} goals reached"
    else:
        k = info["goal_index"]
        text = f"goal {k + 1}/{n} {env.goal_names[k]}   reached {info['stage']}/{n}   step {env.steps}"
    return with_caption(np.concatenate([big, grid], axis=1), text + "      views | goals")


def loco_goal_frame(env, obs, infos) -> np.ndarray:
    """A locomotion frame as the evaluator records it, captioned with the goal the episode was reset to."""
    return loco_frame(env, env.maze.cur_task_id, next(iter(infos.values()))["success"])


def loco_frame(env, goal: int, success: float) -> np.ndarray:
    state = "reached" if success else "not reached"
    return with_caption(env.render(), f"goal {goal}/{env.num_tasks} {state}")
