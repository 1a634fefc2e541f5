"""Training steps per second of one manipulation dataset read from state (``--obs state``) beside pixels.

Both variants are the Table 6 manipulation preset of the algorithm (batch 256, 3 x 512 MLPs; pixels through
``impala_small`` with random crops on half the batches, state through the MLPs alone), built by the trainer
itself (``baselines.train.build``) on the same file. ``--repeats`` rounds each time ``--steps`` steps of both in
turn, so that a busy minute on a shared machine hits both; the figures are medians over rounds, the ratio the
median of the per-round ratios.

    python benchmarks/manip_obs_step.py --dataset lift-barrier
    python benchmarks/manip_obs_step.py --dataset /tmp/lb.hdf5 --steps 10 --repeats 3 --algo gcmbc
"""

from __future__ import annotations

import argparse
import statistics
import time

from baselines.train import build, machine_name, resolve_config
from mangobench.loading import load_dataset, task_of


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--dataset", default="lift-barrier", help="a manipulation task or dataset file")
    p.add_argument("--algo", default="gcmbc")
    p.add_argument("--steps", type=int, default=10, help="timed steps per variant per round")
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--batch-size", type=int, default=None, help="default: the preset's (256)")
    p.add_argument("--threads", type=int, default=0)
    args = p.parse_args()

    variants = {}
    for obs in ("state", "pixels"):
        ds = load_dataset(args.dataset, None, obs)
        overrides = {"obs": obs, "threads": args.threads, "batch_size": args.batch_size}
        config = resolve_config(args.dataset, ds.agent_conf, args.algo, task_of(ds),
                                {k: v for k, v in overrides.items() if v is not None})
        agent, sampler = build(config, ds)
        agent.update(agent.make_batch(sampler, config["batch_size"]))  # first step: allocations, not timed
        variants[obs] = (agent, sampler, config)
    rates = {obs: [] for obs in variants}
    for _ in range(args.repeats):
        for obs, (agent, sampler, config) in variants.items():
            start = time.perf_counter()
            for _ in range(args.steps):
                agent.update(agent.make_batch(sampler, config["batch_size"]))
            rates[obs].append(args.steps / (time.perf_counter() - start))
    _, _, config = variants["state"]
    print(f"{args.algo} on {args.dataset}, batch {config['batch_size']}, {args.repeats} rounds of {args.steps} steps, "
          f"{machine_name('cpu')}")
    for obs, r in rates.items():
        print(f"  {obs:<6s}: {statistics.median(r):8.2f} steps/s (rounds: {', '.join(f'{x:.2f}' for x in r)})")
    ratio = statistics.median(s / q for s, q in zip(rates["state"], rates["pixels"]))
    print(f"  state / pixels: {ratio:.1f}x")


if __name__ == "__main__":
    main()
