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
    check_keeps_runs(args.run, args.out, args.overwrite)
    path = export_checkpoint(args.run, args.out)
    agent, config, step = load_agent(path)  # the export loads back, or this fails
    print(f"wrote {path} ({path.stat().st_size / 1e6:.1f} MB): {config['algo']} on {config['task']} at step {step}")
    return 0


def check_keeps_runs(run, out, overwrite: bool):
    """An export replaces no training checkpoint (a run that could no longer resume), and, unless
    ``overwrite``, neither an existing file nor writes into a run folder (where the trainer's files are)."""
    from baselines.checkpoints import CHECKPOINT, checkpoint_path, is_run_folder

    target = Path(out).expanduser().resolve()
    if target == checkpoint_path(run).resolve() or (target.name == CHECKPOINT and is_run_folder(target.parent)):
        raise ValueError(f"{out} is a run's training checkpoint: the export would replace it and the run could no "
                         "longer resume; write the export outside the run folder (e.g. exports/NAME.pt)")
    if overwrite:
        return
    folder = next((p for p in target.parents if is_run_folder(p)), None)
    if folder is not None:
        raise ValueError(f"{out} is inside the run folder {folder}; write the export outside it (e.g. exports/NAME.pt), "
                         "or pass --overwrite to write there")
    if target.exists():
        raise ValueError(f"{out} exists; give another file name, or pass --overwrite to replace it")
