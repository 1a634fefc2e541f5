"""Regenerates ``manip_step_reference.npz``: qpos along a noisy expert run on each manipulation task, stepped
by robosuite's own ``step``. The file was made with the code before the fast control step existed, and
``tests/test_manip_step.py`` checks the fast step against it.

    python tests/data/make_step_reference.py [TASK ...]

With task names, only those are recorded again and the others' stored runs are kept: a run recorded on
another CPU is matched over its first steps only (tests/test_manip_step.py), so a task whose placement did
not change keeps the run it has.
"""

import os
import sys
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


def main(names):
    path = Path(__file__).with_name("manip_step_reference.npz")
    unknown = sorted(set(names) - set(mango_manip.TASKS))
    if unknown:
        sys.exit(f"unknown task(s) {', '.join(unknown)}; choose from {', '.join(mango_manip.TASKS)}")
    out = {k: v for k, v in np.load(path).items() if k != "seed"} if names else {}
    for name in names or mango_manip.TASKS:
        actions, qpos = reference(name)
        key = name.replace("-", "_")
        out[f"{key}/actions"], out[f"{key}/qpos"] = actions, qpos
    np.savez_compressed(path, seed=SEED, **out)
    print(f"wrote {path}")


if __name__ == "__main__":
    main(sys.argv[1:])
