"""`mango export`: a run's acting networks as one small file (float16, no optimizer, no target networks)."""

from pathlib import Path

HELP = "write a run's acting networks as a small float16 checkpoint (for committing; eval/run_goals.py --checkpoint)"


def add_arguments(parser):
    parser.add_argument("run", help="run folder written by `mango train` (or its checkpoint.pt)")
    parser.add_argument("out", help="the .pt file to write (outside every run folder; not an existing file)")
    parser.add_argument("--overwrite", action="store_true",
                        help="replace an existing OUT, or write inside a run folder (never over a training checkpoint)")


def run(args):
    from baselines.checkpoints import export_checkpoint, load_agent
    from mango_core.io import check_writable_file

    if Path(args.out).suffix != ".pt":
        raise ValueError(f"{args.out}: the exported checkpoint's name must end in .pt")
    check_writable_file(args.out, "output")  # a folder, a file in the way or /proc: refused before the run loads
    path = export_checkpoint(args.run, args.out, overwrite=args.overwrite)  # its path is checked first
    agent, config, step = load_agent(path)  # the export loads back, or this fails
    print(f"wrote {path} ({path.stat().st_size / 1e6:.1f} MB): {config['algo']} on {config['task']} at step {step}")
    return 0

