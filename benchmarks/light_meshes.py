"""How faithful the agent cameras' light meshes are: full-mesh against light-mesh 64x64 agent views.

    python benchmarks/light_meshes.py [--states 120] [--png assets/manip/light_meshes.png]

The states are those of dataset episodes: the datagen's noisy expert from the train split's first episode
seeds, sampled every few steps. For each task it prints the mean absolute pixel difference (0-255, over
all pixels and channels of both agents' views), its 99th percentile per image, and the render rate of
either model measured in the same run; the PNG shows a few states side by side (full | light | |diff| x4).
"""

import argparse
import sys
import time

from mango_core.process_setup import prepare_entry_point

prepare_entry_point()  # before anything imports mujoco

import numpy as np

import mango_manip
from mango_manip.datagen import DEFAULT_JITTER, DEFAULT_NOISE, episode_seed
from mango_manip.expert import make_expert
from mangobench.commands import OneLineErrorParser, positive_int, run_script


def dataset_states(env, n, every=6):
    """``n`` (qpos, qvel) states of the noisy expert's episodes, every ``every`` steps."""
    states, attempt = [], 0
    while len(states) < n:
        seed = episode_seed(0, "train", attempt)
        env.reset(seed=seed, options={"goals": False})
        expert = make_expert(env, seed=seed, noise=DEFAULT_NOISE, jitter=DEFAULT_JITTER)
        for t in range(env.max_episode_steps):
            if t % every == 0:
                states.append(env.state())
            env.task.control_step(env.task_action(expert.act()))
            if expert.done or len(states) >= n:
                break
        attempt += 1
    return states[:n]


def views(env, states):
    images, t = [], time.perf_counter()
    for s in states:
        env.set_state(s)
        images.append(env.agent_images())
    return np.stack(images), 2 * len(states) / (time.perf_counter() - t)


def main(argv=None):
    from mango_core.io import check_writable_file

    p = OneLineErrorParser(prog="light_meshes.py", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--states", type=positive_int, default=120)
    p.add_argument("--png", default=None, help="write a side-by-side PNG here")
    a = p.parse_args(argv)
    if a.png is not None:
        check_writable_file(a.png, "--png")  # before the renders, not after them
        if not a.png.lower().endswith(".png"):
            p.error(f"--png {a.png}: the file name must end in .png")
    rows = []
    for name in mango_manip.TASKS:
        full = mango_manip.make_env(name, goals=False, light=False)
        light = mango_manip.make_env(name, goals=False, light=True)
        states = dataset_states(full, a.states)
        light.reset(seed=0, options={"goals": False})
        full_img, full_fps = views(full, states)
        light_img, light_fps = views(light, states)
        diff = np.abs(full_img.astype(np.int16) - light_img.astype(np.int16))
        per_image_p99 = np.percentile(diff.reshape(len(states) * 2, -1), 99, axis=1)
        print(f"{name}: {len(states)} dataset states x 2 agents; mean |full - light| {diff.mean():.2f} / 255, "
              f"99th pct per image {per_image_p99.mean():.1f}; pixels differing by > 32: "
              f"{100 * (diff.max(-1) > 32).mean():.2f} %; frames/s full {full_fps:.0f}, light {light_fps:.0f}")
        pick = np.linspace(0, len(states) - 1, 4).astype(int)
        for k in pick:
            for i in (0, 1):
                rows.append(np.concatenate([full_img[k, i], light_img[k, i],
                                            np.clip(diff[k, i] * 4, 0, 255).astype(np.uint8)], axis=1))
        full.close()
        light.close()
    if a.png:
        import imageio.v2 as imageio

        grid = np.concatenate([np.concatenate(rows[j:j + 4], axis=1) for j in range(0, len(rows), 4)], axis=0)
        big = np.repeat(np.repeat(grid, 2, axis=0), 2, axis=1)  # 2x nearest-neighbour, to be seen
        imageio.imwrite(a.png, big)
        print(f"wrote {a.png}: rows of 2 states x (full | light | |diff| x4), lift-barrier then place-food")


if __name__ == "__main__":
    sys.exit(run_script(main, "light_meshes.py"))
