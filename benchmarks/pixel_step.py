"""Pixel training-step speed of every baseline beside its encoder floor (``train_step.py --pixels``).

For each algorithm (Table 6 manipulation config: IMPALA-small encoders, 3 x 512 MLPs, AWR, k = 10, random
crop on half the batches), batch size and precision, a step = sample a batch of uint8 images from a
GoalSampler over a synthetic two-agent 64x64x3 dataset + all losses forward/backward + Adam (+ target update).
DP (its preset: Diffusion Policy's image defaults, U-Net 256/512/1024) runs at its own batch, 64, only.
The summary gives each method's time for its preset budget on both tasks, and as a share of DP's.

The *encoder floor* of a step is measured in the same run: one step is recorded to list every call of an
image encoder (its stack, batch, channels, and whether it ran with gradients), then exactly those calls are
replayed on bare encoders (forward, and backward where the step had gradients) and timed. A step cannot be
faster than its floor; ``step / floor`` is the overhead of everything else (MLPs, sampling, crops, Adam).
The images are random: speed does not depend on their content.
"""

from __future__ import annotations

import statistics
import time

import numpy as np
import torch

from baselines import encoders, runtime
from baselines.algos import ALGOS, agent_class
from baselines.common import Spec
from baselines.config import config_from_dict
from baselines.sampler import GoalSampler
from baselines.train import machine_name, resolve_config
from mango_core.multiagent_dataset import MultiAgentDataset


# OGBench's own JAX pixel agents (impala_small, one agent, fp32): seconds per step, hard-coded from earlier
# sittings, NOT measured in this run; each key names the CPU (and how it was timed), each printed ratio names
# its key, and the run prints its own CPU beside them (compare with the entry of the same CPU, if any).
# The authors ran one such process per agent.
OGBENCH_REFERENCES = {
    "an AVX512-BF16 Intel CPU (issue 10)": {256: {"ihiql": 8.25, "icrl": 6.88, "gcmbc": 1.26},
                                           64: {"ihiql": 1.93, "gcmbc": 0.31}},
    "an AVX2 AMD EPYC (issue 24)": {256: {"ihiql": 13.6, "gcmbc": 2.54}},
    # 2026-12-18, OGBench's agents driven on synthetic batches by a measuring aid outside the project; process
    # CPU time per step at 1 XLA thread (median of 3), two training runs and other jobs on the cores
    "a 2-core Intel Xeon Sapphire Rapids, AVX512-BF16/AMX (issue 24, 1 thread, CPU time)": {
        256: {"ihiql": 15.9, "gcmbc": 2.62}},
}


DP_BATCH = 64  # DP's preset batch (Diffusion Policy's image default); --dp-batch changes it


def budget_steps(algo: str, task: str) -> int:
    return resolve_config("synthetic", "2x1arm", algo, task)["steps"]


def synthetic_pixels(steps=4000, episode=100, seed=0):
    rng = np.random.default_rng(seed)
    images = [rng.integers(0, 256, (steps, 64, 64, 3), dtype=np.uint8) for _ in range(2)]
    actions = [rng.uniform(-1, 1, (steps, 8)).astype(np.float32) for _ in range(2)]
    term = np.zeros(steps, np.float32)
    term[episode - 1::episode] = 1
    term[-1] = 1
    return MultiAgentDataset("synthetic-pixels", "2x1arm", ["agent_0", "agent_1"], None, images, actions, term)


def build(algo, sampler, precision, device, tiny=False):
    from train_step import tiny_settings

    cls = agent_class(algo)
    over = {**tiny_settings(algo), "encoder_dim": 16} if tiny else {}
    agent_cfg = resolve_config("synthetic", "2x1arm", algo, "lift-barrier", over)["agent"]  # Table 6 manipulation
    agent = cls(Spec.from_sampler(sampler), config_from_dict(cls.Config, agent_cfg)).to(device)
    agent.precision = precision
    agent.configure_optimizer()
    return agent


def record_encoder_calls(agent, sampler, batch_size):
    """(stack, batch, height, width, channels, grad, encoder out_dim) of every image-encoder call of one step."""
    calls, original = [], encoders.ImpalaEncoder.forward

    def spy(self, images):
        calls.append((*images.shape, torch.is_grad_enabled(), self.out_dim))
        return original(self, images)

    encoders.ImpalaEncoder.forward = spy
    try:
        agent.update(agent.make_batch(sampler, batch_size))
    finally:
        encoders.ImpalaEncoder.forward = original
    return calls


def floor_seconds(calls, precision, device, sync, rounds=2):
    """Time of the recorded encoder calls on bare encoders: forward (+ backward where the step had gradients)."""
    bare = {}
    for s, b, h, w, c, grad, out in calls:
        if (s, c, out) not in bare:
            bare[(s, c, out)] = encoders.ImpalaEncoder(s, (h, w, c), out_dim=out).to(device)
    inputs = [torch.randint(0, 256, (s, b, h, w, c), dtype=torch.uint8, device=device) for s, b, h, w, c, *_ in calls]
    best = float("inf")
    for r in range(rounds + 1):  # the first round warms oneDNN's kernels up and is not counted
        sync()
        t = time.perf_counter()
        for x, (s, b, h, w, c, grad, out) in zip(inputs, calls):
            with torch.set_grad_enabled(grad), torch.autocast(device.type, dtype=torch.bfloat16,
                                                              enabled=precision == "bf16"):
                y = bare[(s, c, out)](x)
            if grad:
                y.float().sum().backward()
        sync()
        if r:
            best = min(best, time.perf_counter() - t)
    return best


def run(args, device, sync):
    precisions = [p.strip() for p in args.precision.split(",") if p.strip()]
    if "bf16" in precisions and not runtime.bf16_is_native(device):
        print("warning: no native bfloat16 on this CPU (AVX512-BF16/AMX); bf16 figures are emulated")
    batches = [int(b) for b in args.pixel_batches.split(",")]
    algos = [a.strip() for a in args.algos.split(",") if a.strip()] if args.algos else list(ALGOS)
    sampler = GoalSampler(synthetic_pixels(400 if args.tiny else 4000), device=device, seed=0)
    print(f"pixel steps: two agents, 64x64x3 uint8 images, device {device}, threads {torch.get_num_threads()}, "
          f"steps {args.steps} x {args.repeats} rounds (medians)")
    print(f"this run: {machine_name(device)}; OGBench figures below are hard-coded from: "
          + "; ".join(OGBENCH_REFERENCES))
    variants = {}
    for precision in precisions:
        for batch in batches:
            for algo in algos:
                if algo == "dp" and batch != args.dp_batch:
                    continue
                agent = build(algo, sampler, precision, device, args.tiny)
                calls = record_encoder_calls(agent, sampler, batch)  # also the warm-up step
                variants[(algo, batch, precision)] = (agent, calls)
    times, floors = time_variants(variants, sampler, args.steps, args.repeats, device, sync)
    print_table(variants, times, floors)
    print("--- summary ---")
    for precision in precisions:
        print_summary(times, precision, batches, algos, args.dp_batch)


def time_variants(variants: dict, sampler, steps: int, repeats: int, device, sync) -> tuple[dict, dict]:
    """Seconds per step of each variant and of its encoder floor, one entry per round (interleaved rounds)."""
    times = {k: [] for k in variants}
    floors = {k: [] for k in variants}
    for _ in range(repeats):
        for k, (agent, calls) in variants.items():
            algo, batch, precision = k
            sync()
            t = time.perf_counter()
            for _ in range(steps):
                agent.update(agent.make_batch(sampler, batch))
            sync()
            times[k].append((time.perf_counter() - t) / steps)
            floors[k].append(floor_seconds(calls, precision, device, sync, rounds=1))
    return times, floors


def print_table(variants: dict, times: dict, floors: dict) -> None:
    print(f"{'algo':10s} {'batch':>5s} {'prec':>5s} {'s/step':>8s} {'steps/s':>8s} {'floor s':>8s} "
          f"{'step/floor':>10s} {'enc calls (grad/no-grad images)':>32s}")
    for k in variants:
        algo, batch, precision = k
        t, f = statistics.median(times[k]), statistics.median(floors[k])
        calls = variants[k][1]
        g = sum(s * b for s, b, *_rest, grad, _o in calls if grad)
        ng = sum(s * b for s, b, *_rest, grad, _o in calls if not grad)
        print(f"{algo:10s} {batch:5d} {precision:>5s} {t:8.2f} {1 / t:8.3f} {f:8.2f} {t / f:10.2f} "
              f"{len(calls):6d} ({g}/{ng})", flush=True)


def print_summary(times: dict, precision: str, batches, algos, dp_batch: int) -> None:
    """Each variant against OGBench's hard-coded figures, and each method's preset budget in hours."""
    for batch in batches:
        for algo in algos:
            k = (algo, batch, precision)
            if k not in times:
                continue
            t = statistics.median(times[k])
            line = f"{algo} batch {batch} {precision}: {t:.2f} s/step"
            name = "ihiql" if algo == "hiql_ctde" else algo
            for cpu, by_batch in OGBENCH_REFERENCES.items():
                if name in by_batch.get(batch, {}):
                    ref = 2 * by_batch[batch][name]
                    line += (f"; two OGBench {'HIQL' if 'hiql' in algo else algo.upper()} agents on {cpu} "
                             f"{ref:.2f} s -> {ref / t:.2f}x")
            print(line)
    print(f"preset budgets ({precision}; each method at its preset batch; DP: {dp_batch})")
    dp_key = ("dp", dp_batch, precision)
    for algo in algos:
        k = (algo, dp_batch if algo == "dp" else 256, precision)
        if k not in times:
            continue
        t = statistics.median(times[k])
        parts = []
        for task in ("lift-barrier", "place-food"):
            steps = budget_steps(algo, task)
            hours = steps * t / 3600
            part = f"{task} {steps} steps {hours:.1f} h"
            if dp_key in times and algo != "dp":
                dp_hours = budget_steps("dp", task) * statistics.median(times[dp_key]) / 3600
                part += f" ({100 * hours / dp_hours:.0f}% of DP's)"
            parts.append(part)
        print(f"  {algo:10s} batch {k[1]}: " + "; ".join(parts))
    if ("ihiql", 256, precision) in times:
        t = statistics.median(times[("ihiql", 256, precision)])
        print(f"target: two-agent pixel IHIQL at batch 256 <= 5.5 s in bf16; {precision}: {t:.2f} s "
              f"({'met' if t <= 5.5 else 'not met'})")


if __name__ == "__main__":  # this benchmark's options are train_step.py's: run it as `train_step.py --pixels`
    import sys

    import train_step
    from mangobench.commands import run_script

    sys.exit(run_script(lambda argv: train_step.main(["--pixels", *argv]), "pixel_step.py", sys.argv[1:]))
