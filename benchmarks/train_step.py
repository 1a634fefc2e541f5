"""IHIQL training-step throughput: agent-stacked networks vs a per-agent loop, 2x4 vs 4x2, FLOPs and GFLOP/s.

One run prints everything with ratios, since the shared CPU's absolute speed varies from minute to minute:

    python benchmarks/train_step.py                 # Table 6 locomotion config (batch 1024, hidden 512)
    python benchmarks/train_step.py --steps 3 --device cuda

A step = sample a batch from a GoalSampler over an ant-sized synthetic dataset (on the same device) +
forward/backward of all IHIQL losses + fused Adam + target update. FLOPs are counted by torch's
FlopCounterMode on one step (matmuls only, forward and backward). The matmul peak is measured in the same
run with a stacked (2, 1024, 512) x (2, 512, 512) bmm.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch
from torch.utils.flop_counter import FlopCounterMode

from baselines.common import Spec
from baselines.ihiql import IHIQL, IHIQLConfig
from baselines.sampler import GoalSampler
from mangobench.dataset import MultiAgentDataset

CONFS = {"2x4": (2, 21, 4), "4x2": (4, 17, 2)}  # agents, local obs dim, local action dim (Table 1)


def synthetic_dataset(agents, obs_dim, act_dim, steps=100_000, episode=1001, seed=0):
    rng = np.random.default_rng(seed)
    local = [rng.standard_normal((steps, obs_dim)).astype(np.float32) for _ in range(agents)]
    acts = [rng.uniform(-1, 1, (steps, act_dim)).astype(np.float32) for _ in range(agents)]
    term = np.zeros(steps, np.float32)
    term[episode - 1::episode] = 1
    term[-1] = 1
    return MultiAgentDataset("synthetic", f"{agents}x", [f"agent_{i}" for i in range(agents)],
                             rng.standard_normal((steps, 29)).astype(np.float32), local, acts, term)


class LoopIHIQL:
    """The same per-agent networks as separate single-agent modules, updated one agent after another."""

    def __init__(self, agents, spec, cfg):
        self.agents = [IHIQL(Spec(1, spec.obs_dim, spec.action_dim, spec.global_obs_dim), cfg).to(DEVICE)
                       for _ in range(agents)]
        for a in self.agents:
            a.configure_optimizer()

    def sample(self, sampler, batch_size):
        return self.agents[0].sample(sampler, batch_size)

    def update(self, batch):
        for i, a in enumerate(self.agents):
            a.update({k: (v[i:i + 1] if v.dim() == 3 else v) for k, v in batch.items()})


def timed(agent, sampler, batch_size, steps, warmup=2):
    for _ in range(warmup):
        agent.update(agent.sample(sampler, batch_size))
    sync()
    t = time.perf_counter()
    for _ in range(steps):
        agent.update(agent.sample(sampler, batch_size))
    sync()
    return steps / (time.perf_counter() - t)


def sync():
    if DEVICE.type == "cuda":
        torch.cuda.synchronize()


def step_flops(agent, sampler, batch_size):
    batch = agent.sample(sampler, batch_size)
    with FlopCounterMode(display=False) as fc:
        agent.update(batch)
    return fc.get_total_flops()


def matmul_peak():
    a = torch.randn(2, 1024, 512, device=DEVICE)
    w = torch.randn(2, 512, 512, device=DEVICE)
    for _ in range(5):
        torch.bmm(a, w)
    sync()
    n, t = 40, time.perf_counter()
    for _ in range(n):
        torch.bmm(a, w)
    sync()
    return n * 2 * 2 * 1024 * 512 * 512 / (time.perf_counter() - t) / 1e9


def main():
    global DEVICE
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--steps", type=int, default=5, help="timed steps per measurement")
    p.add_argument("--device", default="cpu")
    p.add_argument("--threads", type=int, default=0, help="torch threads (0: torch's default)")
    args = p.parse_args()
    DEVICE = torch.device(args.device)
    if args.threads:
        torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    print(f"device {DEVICE}, torch {torch.__version__}, threads {torch.get_num_threads()}")
    peak0 = matmul_peak()
    print(f"reference bmm (2x1024x512 @ 512x512) now: {peak0:.0f} GFLOP/s")

    results = {}
    for batch_size, hidden in ((1024, 512), (256, 256)):
        for conf, (n, d, a) in CONFS.items():
            ds = synthetic_dataset(n, d, a)
            sampler = GoalSampler(ds, device=DEVICE, seed=0)
            cfg = IHIQLConfig(hidden=hidden)
            agent = IHIQL(Spec.from_sampler(sampler), cfg).to(DEVICE)
            agent.configure_optimizer()
            flops = step_flops(agent, sampler, batch_size)
            sps = timed(agent, sampler, batch_size, args.steps)
            results[(batch_size, hidden, conf, "stacked")] = sps
            print(f"IHIQL {conf} batch {batch_size} hidden {hidden} stacked: {sps:6.2f} steps/s, "
                  f"{flops / 1e9:6.1f} GFLOP/step, {sps * flops / 1e9:6.1f} GFLOP/s", flush=True)
            if conf == "4x2" and batch_size == 1024:
                loop = LoopIHIQL(n, Spec.from_sampler(sampler), cfg)
                sps_loop = timed(loop, sampler, batch_size, args.steps)
                results[(batch_size, hidden, conf, "loop")] = sps_loop
                print(f"IHIQL {conf} batch {batch_size} hidden {hidden} per-agent loop: {sps_loop:6.2f} steps/s", flush=True)
    peak1 = matmul_peak()
    print(f"reference bmm after: {peak1:.0f} GFLOP/s")
    big = {k[2:]: v for k, v in results.items() if k[:2] == (1024, 512)}
    t24, t42 = 1 / big[("2x4", "stacked")], 1 / big[("4x2", "stacked")]
    print("--- summary (Table 6 locomotion config: batch 1024, hidden 512) ---")
    print(f"2x4: {big[('2x4', 'stacked')]:.2f} steps/s  (per-agent parity target 2.2, aim 2.7 on an idle 2-core CPU)")
    print(f"4x2 / 2x4 step time: {t42 / t24:.2f}x  (target <= 1.5x)")
    print(f"stacked vs per-agent loop at 4 agents: {big[('4x2', 'stacked')] / big[('4x2', 'loop')]:.2f}x faster  (target >= 1.5x)")
    print(f"batch 256 hidden 256: 2x4 {results[(256, 256, '2x4', 'stacked')]:.2f} steps/s, "
          f"4x2 {results[(256, 256, '4x2', 'stacked')]:.2f} steps/s")


DEVICE = torch.device("cpu")

if __name__ == "__main__":
    main()
