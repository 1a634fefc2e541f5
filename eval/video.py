"""Evaluation video frames: what the policy saw, what it was asked for, and how far it got.

Manipulation: the global camera beside a 2x2 grid (agent 0's view and its current goal image on top,
agent 1's below, the 64x64 images scaled up by pixel repetition, each under a label strip naming it);
locomotion: the env's render. A text bar on top names the current goal and the goals reached.
Drawn with OpenCV (opencv-python-headless).
"""

from __future__ import annotations

import cv2
import numpy as np

BAR = 22  # pixels of the text bar above each frame
LABEL = 16  # pixels of the label strip above each agent tile
FONT = cv2.FONT_HERSHEY_SIMPLEX


def _text(image: np.ndarray, text: str, height: int, scale: float) -> None:
    """Write ``text`` in white into the top ``height`` rows of ``image`` (in place), vertically centred; drawn
    on the strip alone, so no stroke reaches the picture below."""
    (_, h), below = cv2.getTextSize(text, FONT, scale, 1)
    strip = np.ascontiguousarray(image[:height])
    cv2.putText(strip, text, (4, (height + h - below) // 2 + 1), FONT, scale, (255, 255, 255), 1, cv2.LINE_AA)
    image[:height] = strip


def with_caption(frame: np.ndarray, text: str) -> np.ndarray:
    """``frame`` under a black bar with ``text`` in white."""
    h, w, _ = frame.shape
    canvas = np.zeros((h + BAR, w, 3), np.uint8)
    canvas[BAR:] = frame
    _text(canvas, text, BAR, 0.5)
    return canvas


def labelled_tile(image: np.ndarray, scale: int, label: str) -> np.ndarray:
    """A 64x64 image scaled by ``scale`` with nearest-neighbour interpolation (each pixel a block, no
    smoothing: what the agent saw), under a black strip with ``label``."""
    h, w, _ = image.shape
    big = cv2.resize(np.ascontiguousarray(image), (w * scale, h * scale), interpolation=cv2.INTER_NEAREST)
    tile = np.zeros((LABEL + h * scale, w * scale, 3), np.uint8)
    tile[LABEL:] = big
    _text(tile, label, LABEL, 0.4)
    return tile


def manip_frame(env, obs, infos) -> np.ndarray:
    big = env.render()
    scale = max(1, big.shape[0] // (2 * env.image_size))
    rows = []
    # agents that observe state vectors: their cameras drawn for the film alone, and no goal image (black)
    drawn = env.agent_images() if getattr(env, "obs_mode", "pixels") == "state" else None
    for i, a in enumerate(env.possible_agents):
        view = drawn[i] if drawn is not None else obs[a]["image"] if isinstance(obs[a], dict) else obs[a]
        goal = infos[a].get("goal", np.zeros_like(view)) if drawn is None else np.zeros_like(view)
        rows.append(np.concatenate([labelled_tile(view, scale, f"agent {i} view"),
                                    labelled_tile(goal, scale, f"agent {i} goal")], axis=1))
    grid = np.concatenate(rows, axis=0)
    height = max(big.shape[0], grid.shape[0])
    big = np.pad(big, ((0, height - big.shape[0]), (0, 0), (0, 0)))
    grid = np.pad(grid, ((0, height - grid.shape[0]), (0, 0), (0, 0)))
    info = infos[env.possible_agents[0]]
    n = len(env.goal_names)
    if info["success"]:
        text = f"all {n} goals reached   step {env.steps}"
    else:
        k = info["goal_index"]
        text = f"goal {k + 1}/{n} {env.goal_names[k]}   reached {info['stage']}/{n}   step {env.steps}"
    return with_caption(np.concatenate([big, grid], axis=1), text)


def loco_goal_frame(env, obs, infos) -> np.ndarray:
    """A locomotion frame as the evaluator records it, captioned with the goal the episode was reset to."""
    return loco_frame(env, env.maze.cur_task_id, next(iter(infos.values()))["success"])


def loco_frame(env, goal: int, success: float) -> np.ndarray:
    state = "reached" if success else "not reached"
    return with_caption(env.render(), f"goal {goal}/{env.num_tasks} {state}")
