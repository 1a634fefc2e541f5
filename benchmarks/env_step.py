"""Steps/s of the multi-agent locomotion env beside the raw ogbench env it wraps, in the same run.

    python benchmarks/env_step.py [--steps 3000] [--repeats 5]

Both envs get the same pre-drawn random actions (dict-of-agents for the wrapper, 8-d for ogbench);
timings alternate between the two so machine noise hits both alike. Prints the wrapper overhead.
"""

import argparse
import time

from mango_core.process_setup import prepare_entry_point

prepare_entry_point()  # before anything imports mujoco

import numpy as np

from mango_loco import make_env, tasks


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


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--steps", type=int, default=3000)
    p.add_argument("--repeats", type=int, default=5)
    args = p.parse_args()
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


if __name__ == "__main__":
    main()
