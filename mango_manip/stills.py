"""Still images for the docs: each agent's view at reset and the five goal images, for both tasks.

    mango stills [--out runs/stills] [--seed 0] [--tasks lift-barrier place-food]

Writes, per task, the raw 64x64 PNGs (``TASK/agentI_view.png``, ``TASK/agentI_goalK_NAME.png``), the two
views side by side (``TASK_views.png``) and a grid ``TASK_goals.png`` (rows: agent 0, agent 1; columns: the
five goals), both scaled 3x for the docs.
"""

from __future__ import annotations

from pathlib import Path

import imageio.v2 as imageio
import numpy as np

from mango_core.io import atomic_path

from .env import make_env


def _save(path, image):
    with atomic_path(path) as tmp:
        imageio.imwrite(tmp, image)


def stills(name, out, seed=0):
    out = Path(out)
    env = make_env(name)
    obs, _ = env.reset(seed=seed)
    goals = env.goal_images
    for i, a in enumerate(env.possible_agents):
        _save(out / name / f"agent{i}_view.png", obs[a])
        for k, g in enumerate(env.goal_names):
            _save(out / name / f"agent{i}_goal{k}_{g}.png", goals[k, i])
    views = np.concatenate([obs[a] for a in env.possible_agents], axis=1)
    _save(out / f"{name}_views.png", np.kron(views, np.ones((3, 3, 1), np.uint8)))
    sep = np.full((64, 4, 3), 255, np.uint8)
    rows = [np.concatenate(sum([[goals[k, i], sep] for k in range(len(env.goal_names))], [])[:-1], axis=1) for i in (0, 1)]
    grid = np.concatenate([rows[0], np.full((4, rows[0].shape[1], 3), 255, np.uint8), rows[1]], axis=0)
    _save(out / f"{name}_goals.png", np.kron(grid, np.ones((3, 3, 1), np.uint8)))
    env.close()
