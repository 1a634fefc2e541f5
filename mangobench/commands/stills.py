"""`mango stills`: the docs' still images of the manipulation tasks (agent views and goal images)."""

from mango_manip.tasks import TASKS
from mangobench.commands import nonnegative_int

HELP = "write each manipulation task's agent views and five goal images as PNGs (the docs' stills)"


def add_arguments(parser):
    parser.add_argument("--out", default="runs/stills", help="folder for the PNGs (default runs/stills; the committed "
                        "ones are in assets/manip)")
    parser.add_argument("--seed", type=nonnegative_int, default=0, help="reset seed of the views (default 0)")
    parser.add_argument("--tasks", nargs="+", default=list(TASKS), choices=TASKS, help="the tasks (default: both)")


def run(args):
    from mango_manip.stills import stills
    from mango_core.io import check_writable_dir

    check_writable_dir(args.out, "--out")
    for name in args.tasks:
        stills(name, args.out, args.seed)
        print(f"{name}: stills in {args.out}/{name}/ and {args.out}/{name}_goals.png")
    return 0
