"""IHIQL training-step throughput: agent-stacked networks vs a per-agent loop, 2x4 vs 4x2, FLOPs and GFLOP/s.

One run prints everything with ratios, since the shared CPU's absolute speed varies from minute to minute:

    python benchmarks/train_step.py                 # Table 6 locomotion config (batch 1024, hidden 512)
    python benchmarks/train_step.py --steps 3 --repeats 5 --breakdown
    python benchmarks/train_step.py --steps 3 --device cuda
    python benchmarks/train_step.py --precision fp32     # skip the bfloat16-autocast variants
    python benchmarks/train_step.py --pixels             # the pixel baselines (and DP) beside their encoder floor
    python benchmarks/train_step.py --compile --precision fp32 --threads 1 --cpu-time   # + the compiled 2x4 step

A step = sample a batch from a GoalSampler over an ant-sized synthetic dataset (on the same device) +
forward/backward of all IHIQL losses + fused Adam + target update. FLOPs are counted by torch's
FlopCounterMode on one step (matmuls only, forward and backward). The matmul peak is measured in the same
run with a stacked (2, 1024, 512) x (2, 512, 512) bmm, in float32 and in bfloat16.

``--precision fp32,bf16`` (the default) times every variant both ways: bf16 is ``mango train --precision
bf16``, the losses under bfloat16 autocast (``baselines.common.Agent.autocast``) with float32 parameters,
optimizer, narrow output layers and losses.

Every variant is built first; then ``--repeats`` rounds each time ``--steps`` steps of every variant in
turn (interleaved, so a busy minute hits all of them), and the printed figures are medians over rounds,
ratios included (the median of the per-round ratios).
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time

import numpy as np
import torch
from torch.utils.flop_counter import FlopCounterMode

from baselines import runtime
from baselines.algos import ALGOS
from baselines.common import Spec
from baselines.config import PRECISIONS, check_precision
from baselines.ihiql import IHIQL, IHIQLConfig
from baselines.sampler import GoalSampler
from mango_core.multiagent_dataset import MultiAgentDataset
from mangobench.commands import OneLineErrorParser, positive_int, run_script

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

    def __init__(self, agents, spec, cfg, precision="fp32"):
        self.agents = [IHIQL(Spec(1, spec.obs_dim, spec.action_dim, spec.global_obs_dim), cfg).to(DEVICE)
                       for _ in range(agents)]
        for a in self.agents:
            a.precision = precision
            a.configure_optimizer()

    def make_batch(self, sampler, batch_size):
        return self.agents[0].make_batch(sampler, batch_size)

    def update(self, batch):
        for i, a in enumerate(self.agents):
            a.update({k: (v[i:i + 1] if v.dim() == 3 else v) for k, v in batch.items()})


def timed(agent, sampler, batch_size, steps):
    sync()
    t = CLOCK()
    for _ in range(steps):
        agent.update(agent.make_batch(sampler, batch_size))
    sync()
    return steps / (CLOCK() - t)


def sync():
    if DEVICE.type == "cuda":
        torch.cuda.synchronize()


def step_flops(agent, sampler, batch_size):
    batch = agent.make_batch(sampler, batch_size)
    with FlopCounterMode(display=False) as fc:
        agent.update(batch)
    return fc.get_total_flops()


def matmul_peak(dtype=torch.float32):
    a = torch.randn(2, 1024, 512, device=DEVICE, dtype=dtype)
    w = torch.randn(2, 512, 512, device=DEVICE, dtype=dtype)
    for _ in range(5):
        torch.bmm(a, w)
    sync()
    n, t = 40, CLOCK()
    for _ in range(n):
        torch.bmm(a, w)
    sync()
    return n * 2 * 2 * 1024 * 512 * 512 / (CLOCK() - t) / 1e9


def breakdown(agent, sampler, batch_size, steps):
    """Median seconds per phase of a step: sampling, loss forward, backward, Adam, target update."""
    phases = {k: [] for k in ("sample", "forward", "backward", "adam", "target")}
    for _ in range(steps):
        marks = [CLOCK()]
        batch = agent.make_batch(sampler, batch_size)
        sync(), marks.append(CLOCK())
        with agent.autocast():
            loss, _ = agent.losses(batch)
        sync(), marks.append(CLOCK())
        agent.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        sync(), marks.append(CLOCK())
        agent.optimizer.step()
        sync(), marks.append(CLOCK())
        agent.update_targets()
        sync(), marks.append(CLOCK())
        for k, a, b in zip(phases, marks, marks[1:]):
            phases[k].append(b - a)
    return {k: statistics.median(v) for k, v in phases.items()}


def _listed(parse_item):
    """A comma-list argument checked item by item when parsed; the text is kept (the benchmark splits it)."""
    def parse(text):
        items = [x.strip() for x in text.split(",") if x.strip()]
        if not items:
            raise argparse.ArgumentTypeError(f"expected a comma list, got {text!r}")
        for item in items:
            parse_item(item)
        return text

    return parse


def _algo(name):
    if name not in ALGOS:
        raise argparse.ArgumentTypeError(f"unknown algorithm {name!r}; choose among {', '.join(ALGOS)}")


def _precision(name):
    if name not in PRECISIONS:
        raise argparse.ArgumentTypeError(f"unknown precision {name!r}; choose among {', '.join(PRECISIONS)}")


def parse_args(argv=None):
    p = OneLineErrorParser(prog="train_step.py", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--steps", type=positive_int, default=5, help="timed steps per variant per round")
    p.add_argument("--repeats", type=int, default=3, help="interleaved rounds; figures are medians over rounds")
    p.add_argument("--device", default="cpu")
    p.add_argument("--threads", type=int, default=0, help="torch threads (0: torch's default)")
    p.add_argument("--breakdown", action="store_true", help="also time the phases of the 2x4 Table 6 step")
    p.add_argument("--cpu-time", action="store_true",
                   help="time steps by this process's CPU time instead of wall time: with --threads 1 on a busy "
                        "machine this measures the work per step, unaffected by other jobs' share of the cores")
    p.add_argument("--precision", default="fp32,bf16", type=_listed(_precision),
                   help="comma list of fp32, bf16: the training precisions to time (default both)")
    p.add_argument("--pixels", action="store_true",
                   help="time the pixel steps of every baseline (Table 6 manipulation) and DP instead; see pixel_step.py")
    p.add_argument("--pixel-batches", default="256,64", type=_listed(positive_int),
                   help="with --pixels: comma list of batch sizes")
    p.add_argument("--algos", default=None, type=_listed(_algo),
                   help="instead: comma list of algorithms (e.g. ihiql,gcomiga,gcomar) timed at Table 6's locomotion "
                        "config (2x4, batch 1024, 3 x 512), interleaved, with ratios to the first; with --pixels: "
                        "the algorithms timed (default all)")
    p.add_argument("--dp-batch", type=positive_int, default=64, help="with --pixels: DP's batch (its preset: 64)")
    p.add_argument("--tiny", action="store_true",
                   help="shrink every network and batch: a smoke run of the benchmark itself (gpu_check.sh --tiny "
                        "on a CPU); its figures measure nothing")
    p.add_argument("--compile", action="store_true",
                   help="also time the 2x4 step compiled (baselines.compiled, mango train --compile) beside the eager "
                        "one; its first step, which compiles, is timed apart")
    p.add_argument("--glibc-default-malloc", action="store_true",
                   help="do not apply baselines.runtime.keep_freed_memory (for A/B runs in separate processes)")
    args = p.parse_args(argv)
    for flag, value, low in (("--repeats", args.repeats, 1), ("--threads", args.threads, 0)):
        if value < low:
            p.error(f"argument {flag}: must be >= {low}, got {value}")
    return args


def setup(args):
    """Device, clock, threads and allocator as the flags say."""
    global DEVICE, CLOCK
    try:
        DEVICE = runtime.check_device(args.device)
    except ValueError as exc:  # one line naming the devices torch can use here, before anything is built
        print(f"train_step.py: error: {exc}", file=sys.stderr)
        raise SystemExit(2) from None
    if args.cpu_time:
        CLOCK = time.process_time
    if args.threads:
        torch.set_num_threads(args.threads)
    if not args.glibc_default_malloc and DEVICE.type == "cpu":
        runtime.keep_freed_memory()
    torch.manual_seed(0)


class CompiledIHIQL:
    """An eager-built agent whose update is ``baselines.compiled.compiled_update``; ``first_step_s`` is the wall
    time of its first (compiling) step."""

    def __init__(self, agent, sampler, batch_size):
        from baselines.compiled import compiled_update

        self.agent, self.update = agent, compiled_update(agent)
        t = time.perf_counter()
        self.update(agent.make_batch(sampler, batch_size))
        self.first_step_s = time.perf_counter() - t

    def sample(self, sampler, batch_size):
        return self.agent.make_batch(sampler, batch_size)


def build_variants(precisions, compile_2x4=False) -> dict:
    """(batch, hidden, conf, kind, precision) -> (agent, sampler, FLOPs per step); kind: stacked, loop or
    compiled (2x4 only)."""
    variants = {}
    datasets = {conf: synthetic_dataset(*dims) for conf, dims in CONFS.items()}
    for precision in precisions:
        for batch_size, hidden in ((1024, 512), (256, 256)):
            for conf, (n, d, a) in CONFS.items():
                sampler = GoalSampler(datasets[conf], device=DEVICE, seed=0)
                cfg = IHIQLConfig(hidden=hidden)
                agent = IHIQL(Spec.from_sampler(sampler), cfg).to(DEVICE)
                agent.precision = precision
                agent.configure_optimizer()
                flops = step_flops(agent, sampler, batch_size)
                variants[(batch_size, hidden, conf, "stacked", precision)] = (agent, sampler, flops)
                if conf == "2x4" and compile_2x4:
                    torch.manual_seed(0)
                    twin = IHIQL(Spec.from_sampler(sampler), cfg).to(DEVICE)
                    twin.precision = precision
                    twin.configure_optimizer()
                    variants[(batch_size, hidden, conf, "compiled", precision)] = (
                        CompiledIHIQL(twin, sampler, batch_size), sampler, flops)
                if conf == "4x2":
                    loop = LoopIHIQL(n, Spec.from_sampler(sampler), cfg, precision)
                    variants[(batch_size, hidden, conf, "loop", precision)] = (loop, sampler, None)
    return variants


def time_rounds(variants, steps, repeats) -> dict:
    """Steps/s of every variant per round, the variants interleaved within each round (after a warm-up)."""
    for (batch_size, *_), (agent, sampler, _) in variants.items():
        timed(agent, sampler, batch_size, 2)
    rounds = {k: [] for k in variants}
    for _ in range(repeats):
        for k, (agent, sampler, _) in variants.items():
            rounds[k].append(timed(agent, sampler, k[0], steps))
    return rounds


def print_variants(variants, rounds):
    for k, v in rounds.items():
        batch_size, hidden, conf, kind, precision = k
        sps, flops, spread = statistics.median(v), variants[k][2], f"[{min(v):.2f}-{max(v):.2f}]"
        if kind == "compiled":
            ratio = statistics.median(c / e for c, e in zip(v, rounds[(batch_size, hidden, conf, "stacked", precision)]))
            print(f"IHIQL {conf} batch {batch_size} hidden {hidden} {precision} compiled: {sps:6.2f} steps/s {spread}, "
                  f"{ratio:.2f}x the eager stacked step; its first step (compiling) took "
                  f"{variants[k][0].first_step_s:.1f} s", flush=True)
        elif kind == "stacked":
            print(f"IHIQL {conf} batch {batch_size} hidden {hidden} {precision} stacked: {sps:6.2f} steps/s {spread}, "
                  f"{flops / 1e9:6.1f} GFLOP/step, {sps * flops / 1e9:6.1f} GFLOP/s", flush=True)
        else:
            print(f"IHIQL {conf} batch {batch_size} hidden {hidden} {precision} per-agent loop: {sps:6.2f} steps/s "
                  f"{spread}", flush=True)


def print_summary(variants, rounds, precisions, peak):
    med = {k: statistics.median(v) for k, v in rounds.items()}

    def ratio(a, b):  # median over rounds of time(a) / time(b)
        return statistics.median(rb / ra for ra, rb in zip(rounds[a], rounds[b]))

    for precision in precisions:
        s24, s42 = (1024, 512, "2x4", "stacked", precision), (1024, 512, "4x2", "stacked", precision)
        loop42 = (1024, 512, "4x2", "loop", precision)
        f24, f42 = variants[s24][2], variants[s42][2]
        print(f"--- summary, {precision} (Table 6 locomotion config: batch 1024, hidden 512) ---")
        print(f"2x4: {med[s24]:.2f} steps/s  (per-agent parity target 2.2, aim 2.7 on an idle 2-core CPU); "
              f"{med[s24] * f24 / 1e9:.0f} GFLOP/s = {med[s24] * f24 / 1e9 / peak:.0%} of the float32 reference bmm; "
              f"a step at the float32 reference rate would be {peak * 1e9 / f24:.2f} steps/s")
        print(f"4x2 / 2x4 step time: {ratio(s42, s24):.2f}x  (target <= 1.5x; FLOP ratio {f42 / f24:.2f}x)")
        print(f"stacked vs per-agent loop at 4 agents: {ratio(loop42, s42):.2f}x faster  (target >= 1.5x)")
        small = (256, 256, "4x2")
        print(f"batch 256 hidden 256: 2x4 {med[(256, 256, '2x4', 'stacked', precision)]:.2f} steps/s, "
              f"4x2 {med[small + ('stacked', precision)]:.2f} steps/s, stacked vs per-agent loop at 4 agents "
              f"{ratio(small + ('loop', precision), small + ('stacked', precision)):.2f}x faster")
    if set(precisions) == {"fp32", "bf16"}:
        key = (1024, 512, "2x4", "stacked")
        print(f"bf16 vs fp32, 2x4 Table 6 config: {ratio(key + ('fp32',), key + ('bf16',)):.2f}x faster")


TINY_MLP = {"hidden": 16, "layers": 1}  # --tiny
TINY_UNET = {"down_dims": [8, 16], "step_embed_dim": 8, "n_groups": 4, "horizon": 4, "n_action_steps": 2}
TINY_BATCH = 16


def tiny_settings(algo: str) -> dict:
    """--tiny's agent settings: the smallest networks each algorithm builds."""
    return TINY_UNET if algo == "dp" else TINY_MLP


def compare_algos(algos, precisions, steps, repeats, tiny=False):
    """Steps/s of each algorithm at Table 6's locomotion config on the 2x4 ant's sizes, in one run."""
    from baselines.algos import agent_class
    from baselines.config import config_from_dict
    from baselines.train import resolve_config

    sampler = GoalSampler(synthetic_dataset(*CONFS["2x4"]), device=DEVICE, seed=0)
    batch = TINY_BATCH if tiny else 1024
    variants = {}
    for precision in precisions:
        for algo in algos:
            cls = agent_class(algo)
            over = tiny_settings(algo) if tiny else {}
            agent_cfg = resolve_config("synthetic", "2x4", algo, "antmaze-medium-navigate-v0", over)["agent"]
            agent = cls(Spec.from_sampler(sampler), config_from_dict(cls.Config, agent_cfg)).to(DEVICE)
            agent.precision = precision
            agent.configure_optimizer()
            variants[(algo, precision)] = (agent, sampler, None)
    rounds = {k: [] for k in variants}
    for agent, s, _ in variants.values():
        timed(agent, s, batch, 1)
    for _ in range(repeats):
        for k, (agent, s, _) in variants.items():
            rounds[k].append(timed(agent, s, batch, steps))
    size = f"--tiny: batch {batch}, 1 x 16" if tiny else "batch 1024, 3 x 512"
    print(f"Table 6 locomotion config (2x4 ant sizes, {size}), device {DEVICE}, threads "
          f"{torch.get_num_threads()}, {steps} steps x {repeats} rounds (medians)")
    for precision in precisions:
        ref = statistics.median(rounds[(algos[0], precision)])
        for algo in algos:
            sps = statistics.median(rounds[(algo, precision)])
            print(f"{algo:10s} {precision}: {sps:6.2f} steps/s  ({sps / ref:.2f}x {algos[0]}'s; 1M steps: {1e6 / sps / 3600:.1f} h)")


def main(argv=None):
    args = parse_args(argv)
    precisions = [check_precision(x.strip()) for x in args.precision.split(",") if x.strip()]
    setup(args)
    if args.pixels:
        import pixel_step

        return pixel_step.run(args, DEVICE, sync)
    if args.algos:
        return compare_algos([a.strip() for a in args.algos.split(",") if a.strip()], precisions, args.steps, args.repeats,
                             args.tiny)
    print(f"device {DEVICE}, torch {torch.__version__}, threads {torch.get_num_threads()}, "
          f"malloc keeps freed memory: {bool(runtime._ALLOCATOR_TUNED)}, steps {args.steps} x {args.repeats} rounds, "
          f"clock: {'process CPU time' if args.cpu_time else 'wall'}")
    peak0 = matmul_peak()
    print(f"reference bmm (2x1024x512 @ 512x512) now: {peak0:.0f} GFLOP/s", flush=True)
    if "bf16" in precisions:
        print(f"same bmm in bfloat16: {matmul_peak(torch.bfloat16):.0f} GFLOP/s", flush=True)
    variants = build_variants(precisions, args.compile)
    rounds = time_rounds(variants, args.steps, args.repeats)
    print_variants(variants, rounds)
    if args.breakdown:
        for precision in precisions:
            agent, sampler, flops = variants[(1024, 512, "2x4", "stacked", precision)]
            ph = breakdown(agent, sampler, 1024, max(3, args.steps))
            total = sum(ph.values())
            print(f"2x4 batch 1024 hidden 512 {precision} step phases (median s): " +
                  ", ".join(f"{k} {v:.3f} ({v / total:.0%})" for k, v in ph.items()) + f"; total {total:.3f}")
    peak1 = matmul_peak()
    print(f"reference bmm after: {peak1:.0f} GFLOP/s")
    print_summary(variants, rounds, precisions, (peak0 + peak1) / 2)


DEVICE = torch.device("cpu")
CLOCK = time.perf_counter

if __name__ == "__main__":
    sys.exit(run_script(main, "train_step.py"))
