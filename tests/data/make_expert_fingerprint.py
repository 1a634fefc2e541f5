"""Regenerates ``expert_fingerprint.npz``: what each task's noisy expert does from seed 0 (its actions and the
goal flags), with the simulator states it acted on, for ``tests/test_manip_registry.py`` to replay.

    python tests/data/make_expert_fingerprint.py

A closed-loop fingerprint (a hash of the actions along a run) does not carry from one machine to another:
from the first contacts on, last-bit differences of the BLAS under robosuite's controllers and the expert's
solves grow to 2e-2 in place-food's actions within 40 steps (the AMD EPYC against a run recorded on the Intel
Xeon; on one machine, OpenBLAS's Prescott kernels against its Zen ones do the like). Replayed on stored
states the expert's actions differ only in their last bits, so a change of the expert still shows.

A control step ends with the simulator's kinematics (site poses, Jacobians, contacts) brought to its new
state (``TwoPandaTable.control_step``), so one stored ``qpos || qvel`` per step restores all that the expert
and the goal checks read.
"""

import os
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco
import numpy as np

from mango_manip.datagen import DEFAULT_JITTER, DEFAULT_NOISE
from mango_manip.expert import make_expert
from mango_manip.tasks import TASKS, task_spec

PATH = Path(__file__).with_name("expert_fingerprint.npz")
SEED = 0
STEPS = {"lift-barrier": 120, "place-food": 300}  # each task's whole task


def state(data) -> np.ndarray:
    return np.concatenate([data.qpos, data.qvel])


def record(name):
    """(qpos-qvel states, actions, goal flags): the expert's t-th action was chosen on state t; the flags of
    step t were read on state t + 1."""
    task = task_spec(name).task_class()
    task.reset(seed=SEED)
    expert = make_expert(task, seed=SEED, noise=DEFAULT_NOISE, jitter=DEFAULT_JITTER)
    data = task.sim.data._data
    states, actions, holds = [state(data)], [], []
    for _ in range(STEPS[name]):
        a = expert.act()
        action = np.concatenate([a["agent_0"], a["agent_1"]])
        task.control_step(action)
        actions.append(action)
        holds.append(task.goals_held())
        states.append(state(data))
    task.close()
    return np.array(states), np.array(actions), np.array(holds, dtype=np.uint8)


def main():
    out = {"seed": SEED}
    for name in TASKS:
        key = name.replace("-", "_")
        out[f"{key}/states"], out[f"{key}/actions"], out[f"{key}/holds"] = record(name)
        out[f"{key}/expert_version"] = task_spec(name).expert_version
    np.savez_compressed(PATH, **out)
    print(f"wrote {PATH}")


if __name__ == "__main__":
    main()
