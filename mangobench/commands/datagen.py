"""`mango datagen NAME`: generate a task's offline dataset (train + `-val` HDF5 files): OGBench's recipe for the
mazes, the scripted expert for manipulation."""

from pathlib import Path

import mango_manip
from mango_core.paths import task_file
from mangobench.commands import nonnegative_float, nonnegative_int, positive_int

HELP = ("generate a task's offline dataset (OGBench's recipe for the mazes, the scripted expert for manipulation; "
        "parallel, resumable), e.g. `mango datagen NAME`")


def add_arguments(parser):
    # No `choices=`: other task families dispatch on NAME in run(); names are validated there.
    parser.add_argument("name", help="dataset name, e.g. antmaze-medium-navigate-v0 (see `mango envs`)")
    parser.add_argument("--episodes", type=positive_int, default=None, help="training episodes (default: the recipe's; manipulation: 150 successful ones)")
    parser.add_argument("--steps", type=positive_int, default=None, help="steps per episode, locomotion only (default: the recipe's; a manipulation episode runs until "
                        "its expert is done)")
    parser.add_argument("--noise", type=nonnegative_float, default=None, help="Gaussian action noise std (default: the recipe's)")
    parser.add_argument("--val-episodes", type=nonnegative_int, default=None, help="episodes of the -val split (default N // 10)")
    parser.add_argument("--workers", type=positive_int, default=1, help="worker processes (default 1)")
    parser.add_argument("--out", default=None,
                        help="train file path (.hdf5; the -val file goes beside it); default $MANGOBENCH_DATA "
                             "or ~/.mangobench/data/NAME.hdf5")
    parser.add_argument("--seed", type=nonnegative_int, default=0,
                        help="seed of the episodes' reset seeds (each episode has its own, drawn from it; default 0)")
    parser.add_argument("--expert", default=None, help="ant expert checkpoint (default: assets/ant_expert.pt)")
    parser.add_argument("--dribbler", default=None,
                        help="antsoccer dribbler checkpoint (default: assets/ant_expert_dribble.pt if committed)")
    parser.add_argument("--chunk-episodes", type=positive_int, default=None,
                        help="episodes per resumable part file (manipulation: expert attempts, default 5)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.add_argument("--keep-failed", action="store_true", help="manipulation: keep failed expert episodes too")
    parser.add_argument("--overwrite", action="store_true",
                        help="replace the dataset at --out (or the task's default file) if there is one already")


def check_flags_used(args, manip: bool):
    """A flag the task's generator has no use for is refused, not dropped."""
    from mango_loco import tasks

    if manip:
        unused = {"--steps": "an episode runs until the scripted expert is done (at most 500 steps)",
                  "--expert": "the manipulation expert is scripted (mango_manip/expert.py), not a checkpoint",
                  "--dribbler": "it is antsoccer's ball dribbler"}
    else:
        unused = {"--keep-failed": "locomotion datasets keep every episode (there is no success filter)"}
        if tasks.family(args.name) == "pointmaze":
            unused["--expert"] = "the point mass takes the oracle's direction as its action, no learned expert"
        if tasks.family(args.name) != "antsoccer":
            unused["--dribbler"] = "it is antsoccer's ball dribbler"
    for flag, why in unused.items():
        if getattr(args, flag[2:].replace("-", "_")) not in (None, False):
            raise ValueError(f"{flag} is not used by {args.name}: {why}; leave it out")


def run(args):
    from mango_loco import tasks

    manip = args.name in mango_manip.TASKS
    if not manip and args.name not in tasks.LOCO_TASKS:
        valid = tuple(tasks.LOCO_TASKS) + tuple(mango_manip.TASKS)
        raise ValueError(f"unknown dataset {args.name!r}; valid names: {', '.join(valid)}")
    check_flags_used(args, manip)
    if args.out:  # before any work: a path that cannot be written fails now, not after the generation
        from mango_core.io import check_writable_file

        check_writable_file(args.out, "--out")
    out = Path(args.out).expanduser() if args.out else task_file(args.name)
    if out.exists() and not args.overwrite:  # as `mango train` refuses a folder that holds a run
        raise ValueError(f"{out} holds a dataset already; pass --overwrite to replace it, or choose another --out")
    if manip:
        from mango_manip.datagen import run_cli

        return run_cli(args)

    from mango_loco.datagen import generate
    from mango_loco.dataset_files import stats

    result = generate(args.name, episodes=args.episodes, steps=args.steps, noise=args.noise, seed=args.seed,
                      workers=args.workers, out=args.out, val_episodes=args.val_episodes,
                      chunk_episodes=args.chunk_episodes, expert=args.expert, dribbler=args.dribbler,
                      progress=not args.no_progress)
    reused = (f" ({result['steps_run']} made now, {result['reused_parts']} parts reused from an earlier run)"
              if result["reused_parts"] else "")
    print(f"{args.name}: {result['steps']} steps{reused} in {result['wall_s']:.1f} s "
          f"({result['steps_per_s']:.0f} steps/s on {args.workers} worker(s))")
    for path in result["paths"]:
        print(format_stats(stats(path)))
    return 0


def format_stats(s: dict) -> str:
    line = (f"  {s['path']}: {s['episodes']} episode{'s' * (s['episodes'] != 1)}, {s['steps']} steps, {s['transitions']} transitions, "
            f"cells visited {s['cells_visited']}/{s['free_cells']} ({100 * s['cells_visited_share']:.0f}%)")
    if "ball_cells_visited_share" in s:
        line += f", ball cells {100 * s['ball_cells_visited_share']:.0f}%"
    if "episode_success" in s:
        line += f", episode success {100 * s['episode_success']:.1f}%"
    if "goals_reached_per_episode" in s:
        line += f", goals reached/episode {s['goals_reached_per_episode']:.2f}"
    return line
