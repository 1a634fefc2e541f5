"""Dataset-generation steps/s on one worker beside the raw simulator step rate, in the same run.

    python benchmarks/datagen.py [--name antmaze-medium-navigate-v0] [--episodes 4] [--steps 501] [--repeats 3]

Three rates per repeat, interleaved so machine noise hits them alike:
  raw      ogbench's unwrapped env stepping pre-drawn random actions (physics + ogbench's step bookkeeping);
  +policy  the same env driven by the recipe's controller and BFS oracle (no recording, no files);
  datagen  ``mango_loco.datagen.generate`` on 1 worker end to end (env setup, recording, part file, merge,
           gzip HDF5 of train + val), i.e. what ``mango datagen --workers 1`` achieves.
The default task is the ant one when the ant expert checkpoint exists, else pointmaze.
"""

import argparse
import sys
import tempfile
import time
from pathlib import Path

from mango_core.process_setup import prepare_entry_point

prepare_entry_point()  # before anything imports mujoco

import numpy as np

from mango_loco import datagen, oracle, tasks
from mango_core.blas import single_threaded_blas
from mangobench.commands import OneLineErrorParser, nonnegative_int, positive_int, run_script


def raw_rate(env, steps: int) -> float:
    actions = np.random.default_rng(0).uniform(-1, 1, (steps, env.action_space.shape[0]))
    env.reset(seed=0)
    t = time.perf_counter()
    for a in actions:
        env.step(a)
    return steps / (time.perf_counter() - t)


def policy_rate(episode_fn, env, guide, controller, kind: str, steps: int, noise: float) -> float:
    draws = datagen.episode_randomness(0, "train", 0)
    t = time.perf_counter()
    with single_threaded_blas():
        episode_fn(env, guide, controller, kind, steps, noise, draws)
    return steps / (time.perf_counter() - t)


def main(argv=None):
    p = OneLineErrorParser(prog="datagen.py", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--name", default=None, choices=tasks.LOCO_TASKS, metavar="TASK", help="a locomotion task")
    p.add_argument("--episodes", type=positive_int, default=4, help="episodes per datagen repeat (+10%% val, at least 0)")
    p.add_argument("--steps", type=positive_int, default=501)
    p.add_argument("--repeats", type=positive_int, default=3)
    p.add_argument("--expert", default=None)
    args = p.parse_args(argv)
    name = args.name
    if name is None:
        has_expert = oracle.expert_checkpoint(args.expert).is_file()
        name = "antmaze-medium-navigate-v0" if has_expert else "pointmaze-medium-navigate-v0"
    kind = tasks.parse(name)[2]
    noise = datagen.recipe(name)["noise"]
    env, guide, controller = datagen._worker_env(name, args.expert)
    episode_fn = datagen.soccer_episode if tasks.family(name) == "antsoccer" else datagen.maze_episode
    rows = {"raw": [], "+policy": [], "datagen": []}
    with tempfile.TemporaryDirectory() as tmp:
        for r in range(args.repeats):
            rows["raw"].append(raw_rate(env, args.steps))
            rows["+policy"].append(policy_rate(episode_fn, env, guide, controller, kind, args.steps, noise))
            res = datagen.generate(name, episodes=args.episodes, steps=args.steps, workers=1, seed=r,
                                   out=Path(tmp) / f"bench{r}.hdf5", expert=args.expert, progress=False)
            rows["datagen"].append(res["steps_per_s"])
    raw = float(np.median(rows["raw"]))
    print(f"{name}: {args.steps}-step episodes, median of {args.repeats} repeats, 1 worker")
    for label, rates in rows.items():
        med = float(np.median(rates))
        print(f"  {label:8s} {med:8.0f} steps/s  ({100 * med / raw:5.1f}% of raw)  runs: "
              + ", ".join(f"{x:.0f}" for x in rates))


if __name__ == "__main__":
    sys.exit(run_script(main, "datagen.py"))
