"""Regenerates ``manip_step_reference.npz``: qpos along a noisy expert run on each manipulation task, stepped
by robosuite's own ``step``. The file was made with the code before the fast control step existed, and
``tests/test_manip_step.py`` checks the fast step against it.

    python tests/data/make_step_reference.py
"""

import os
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np

import mango_manip
from mango_manip.expert import make_expert

STEPS = 150
SEED = 7


def reference(name):
    env = mango_manip.make_env(name, goals=False)
    env.reset(seed=SEED, options={"goals": False})
    expert = make_expert(env, seed=SEED, noise=0.3, jitter=0)
    actions, qpos = [], []
    for _ in range(STEPS):
        a = expert.act()
        action = env.task_action(a)
        env.task.step(action)  # robosuite's TwoArmEnv.step
        actions.append(action)
        qpos.append(env.data.qpos.copy())
    env.close()
    return np.array(actions), np.array(qpos)


def main():
    out = {}
    for name in mango_manip.TASKS:
        actions, qpos = reference(name)
        key = name.replace("-", "_")
        out[f"{key}/actions"], out[f"{key}/qpos"] = actions, qpos
    path = Path(__file__).with_name("manip_step_reference.npz")
    np.savez_compressed(path, seed=SEED, **out)
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
