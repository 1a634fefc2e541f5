"""Steps/s of the multi-agent locomotion env beside the raw ogbench env it wraps, in the same run, and the
cost of a video frame with the env's shadow maps beside ogbench's.

    python benchmarks/env_step.py [--steps 3000] [--repeats 5] [--frames 10]

Both envs get the same pre-drawn random actions (dict-of-agents for the wrapper, 8-d for ogbench);
timings alternate between the two so machine noise hits both alike. Prints the wrapper overhead. Frames:
the same state drawn by the env (1024 x 1024 shadow maps) and by a renderer with ogbench's 4096 x 4096
maps, alternating, with the mean pixel difference between the two.
"""

import argparse
import sys
import time

from mango_core.process_setup import prepare_entry_point

prepare_entry_point()  # before anything imports mujoco

import numpy as np

from mango_loco import make_env, tasks
from mangobench.commands import OneLineErrorParser, positive_int, run_script


def time_raw(env, actions):
    env.reset(seed=0)
    t = time.perf_counter()
    for a in actions:
        _, _, term, trunc, _ = env.step(a)
        if term or trunc:
            env.reset()
    return len(actions) / (time.perf_counter() - t)


def time_wrapped(env, actions):
    env.reset(seed=0)
    t = time.perf_counter()
    for a in actions:
        env.step(a)
        if not env.agents:
            env.reset()
    return len(actions) / (time.perf_counter() - t)


def main(argv=None):
    p = OneLineErrorParser(prog="env_step.py", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--steps", type=positive_int, default=3000)
    p.add_argument("--repeats", type=positive_int, default=5)
    p.add_argument("--frames", type=positive_int, default=10, help="frames timed per renderer")
    args = p.parse_args(argv)
    cases = [("antmaze-medium-navigate-v0", "2x4"), ("antmaze-medium-navigate-v0", "4x2"),
             ("antsoccer-arena-navigate-v0", "2x4"), ("pointmaze-medium-navigate-v0", "2x1")]
    print(f"{'task':30s} {'conf':5s} {'raw steps/s':>12s} {'multi-agent':>12s} {'ratio':>6s} {'overhead':>9s}")
    for name, conf in cases:
        raw = tasks.make_ogbench(tasks.ogbench_env_id(name))
        ma = make_env(name, conf)
        rng = np.random.default_rng(0)
        global_actions = rng.uniform(-1, 1, (args.steps, ma.partition.global_action_dim))
        local = [dict(zip(ma.possible_agents, ma.partition.local_actions(a))) for a in global_actions]
        raw_rates, ma_rates = [], []
        for _ in range(args.repeats):
            raw_rates.append(time_raw(raw, global_actions))
            ma_rates.append(time_wrapped(ma, local))
        r, m = np.median(raw_rates), np.median(ma_rates)
        print(f"{name:30s} {conf:5s} {r:12.0f} {m:12.0f} {m / r:6.3f} {100 * (r / m - 1):8.1f}%")
        ma.close()
    print(f"\n{'video frame (200 x 200)':30s} {'ms, env':>9s} {'ms, 4096 maps':>14s} {'speed-up':>9s} {'mean |diff|':>12s}")
    for name, conf in (("antmaze-medium-navigate-v0", "2x4"), ("pointmaze-medium-navigate-v0", "2x1")):
        ours, theirs, diff = time_frames(make_env(name, conf), args.frames)
        print(f"{name:30s} {ours:9.1f} {theirs:14.1f} {theirs / ours:8.2f}x {diff:12.4f}")


def time_frames(env, frames):
    """Median ms per frame of the env's render and of a renderer with ogbench's shadow maps, same state."""
    import mujoco

    env.reset(seed=0, options={"task_id": 1})
    model, data = env.maze.model, env.maze.data
    ours_size = model.vis.quality.shadowsize
    model.vis.quality.shadowsize = 4096  # read when a renderer is made
    theirs = mujoco.Renderer(model, 200, 200)
    model.vis.quality.shadowsize = ours_size

    def draw_theirs():
        theirs.update_scene(data, camera=env.maze.custom_camera)
        return theirs.render()

    times = {"ours": [], "theirs": []}
    for _ in range(frames):
        for key, draw in (("ours", env.render), ("theirs", draw_theirs)):
            t = time.perf_counter()
            image = draw()
            times[key].append(time.perf_counter() - t)
            if key == "ours":
                mine = image
    diff = float(np.abs(mine.astype(int) - image.astype(int)).mean())
    theirs.close()
    env.close()
    return 1000 * np.median(times["ours"][1:]), 1000 * np.median(times["theirs"][1:]), diff


if __name__ == "__main__":
    sys.exit(run_script(main, "env_step.py"))
