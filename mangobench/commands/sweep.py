"""`mango sweep`: a grid of trainings and evaluations from a TOML spec, run as Ray tasks; resumable."""

import argparse

from mangobench.commands import nonnegative_float, positive_int

HELP = ("run a benchmark grid (a TOML spec under sweeps/) on Ray, locally or on a cluster: one run folder per cell, "
        "trained and evaluated; rerun to resume")


def _positive(text):
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not value > 0:
        raise argparse.ArgumentTypeError(f"must be > 0, got {text}")
    return value


def add_arguments(parser):
    parser.add_argument("spec", metavar="SPEC", help="the sweep's TOML file (sweeps/smoke.toml, sweeps/table7.toml, ...)")
    parser.add_argument("--out", default=None, metavar="DIR", help="the sweep folder (default: the spec's `out`, else runs/sweeps/<name>)")
    parser.add_argument("--address", default=None, metavar="ADDR",
                        help="join the Ray cluster there (`ray start --head` prints it; `auto`: the one this machine "
                             "belongs to); default: a local Ray with one CPU per core")
    parser.add_argument("--max-parallel", type=positive_int, default=None, metavar="N", help="at most N cells at once (default: as many as fit)")
    parser.add_argument("--dry-run", action="store_true", help="list the cells and what a run would do with each; start nothing")
    parser.add_argument("--only", action="append", default=[], metavar="FILTER",
                        help="run only these cells: KEY=VALUE[,KEY=VALUE] over dataset, agent_conf, algo, seed, set, "
                             "or a glob of cell names; repeatable")
    parser.add_argument("--cpus-per-cell", type=positive_int, default=None, metavar="N", help="CPUs Ray gives each cell (spec: [resources] cpus)")
    parser.add_argument("--gpus-per-cell", type=nonnegative_float, default=None, metavar="F",
                        help="GPUs each cell gets where the cluster has them, e.g. 0.25 for four cells per GPU, 0 for "
                             "none (spec: [resources] gpus, default 1)")
    parser.add_argument("--refresh", type=_positive, default=10.0, metavar="SECONDS", help="seconds between reprints of the progress table")


def run(args):
    from mangobench.sweep.driver import run_sweep
    from mangobench.sweep.spec import load_spec

    spec = load_spec(args.spec, args.out)
    return run_sweep(spec, address=args.address, max_parallel=args.max_parallel, only=args.only, dry_run=args.dry_run,
                     refresh=args.refresh, cpus=args.cpus_per_cell, gpus=args.gpus_per_cell)
