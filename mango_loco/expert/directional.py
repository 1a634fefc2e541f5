"""The "move in direction d" task the expert is trained on: ogbench's ``online-ant-v0`` under its ``GymXYWrapper``.

ogbench's wrapper appends a random unit direction to the 27-d ant state, resamples it every
``resample_interval`` steps, and replaces the reward by the xy displacement along it. The ant terminates
when its torso leaves z in [0.2, 1.0] (ogbench's healthy range), so falling over ends the episode.
"""

from __future__ import annotations

import numpy as np
from tqdm import tqdm

from mango_loco.tasks import make_ogbench

from ..ogbench_seeding import seed_global_numpy

# ogbench and mujoco (together 1.2-1.8 s, measured on a loaded 2-core machine) are imported where an env is
# made or a model is in hand, as everywhere in mango_loco: mujoco reads MUJOCO_GL when first imported

DT = 0.1  # seconds per control step (timestep 0.02 x frame_skip 5, as in the maze ant)


def make_direction_env(resample_interval: int = 100):
    from ogbench.online_locomotion.wrappers import GymXYWrapper

    return GymXYWrapper(make_ogbench("online-ant-v0"), resample_interval=resample_interval)


def check_same_ant(online_model, maze_model) -> None:
    """The expert only transfers if the maze ant is the online ant: same joints, ranges, gears, timestep."""
    import mujoco

    def signature(m):
        joints = {}
        for j in range(m.njnt):
            name = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, j)
            if name in ("root",) or name.startswith(("hip_", "ankle_")):
                joints[name] = tuple(np.round(m.jnt_range[j], 6))
        acts = tuple(
            (mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, m.actuator_trnid[a, 0]), float(m.actuator_gear[a, 0]))
            for a in range(m.nu)
        )
        return joints, acts, float(m.opt.timestep), int(m.opt.integrator)

    a, b = signature(online_model), signature(maze_model)
    if a != b:
        raise ValueError(f"maze ant differs from the online ant the expert was trained on: {a} vs {b}")


def evaluate_speed(policy, episodes: int = 10, seed: int = 0, max_steps: int = 1000, progress: bool = False):
    """Mean speed (m/s) along the commanded direction of a deterministic policy(obs29) -> action.

    Directions are resampled every 100 steps as in training; an episode that falls ends early and counts
    with the distance it made (so falling lowers the figure). Returns (mean speed, per-episode speeds, falls).
    """
    env = make_direction_env()
    seed_global_numpy(seed)  # ogbench's wrapper draws the directions from numpy's global RNG
    speeds, falls = [], 0
    for ep in tqdm(range(episodes), desc="speed eval", disable=not progress, leave=False):
        obs, _ = env.reset(seed=seed + ep)
        total, steps = 0.0, 0
        for _ in range(max_steps):
            obs, r, term, trunc, _ = env.step(policy(obs))
            total += r
            steps += 1
            if term:
                falls += 1
                break
            if trunc:
                break
        speeds.append(total / (max_steps * DT))
    env.close()
    return float(np.mean(speeds)), speeds, falls
