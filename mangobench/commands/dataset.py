"""`mango dataset info PATH|NAME`: validate a dataset file and print its statistics."""

HELP = "inspect dataset files: `mango dataset info PATH_OR_NAME` validates and prints sizes, coverage, success"


def add_arguments(parser):
    sub = parser.add_subparsers(dest="action", metavar="ACTION")
    sub.required = True
    info = sub.add_parser("info", help="validate a file and print its statistics and metadata")
    info.add_argument("target", help="an .hdf5/.npz path or a task name (looked up in $MANGOBENCH_DATA, ~/.ogbench/data)")
    info.add_argument("--split", choices=["train", "val"], default="train")
    info.add_argument("--json", action="store_true", help="print one JSON object")


def run(args):
    import json

    from mango_loco.datasets import stats

    from .datagen import format_stats

    s = stats(args.target, args.split)
    if args.json:
        print(json.dumps(s, default=str))
    else:
        print(f"{s['name']} ({s['recipe']})")
        print(format_stats(s))
        extra = {k: s[k] for k in ("seed", "noise", "controller", "expert_sha256", "dribbler_sha256", "small_default") if k in s}
        if extra:
            print("  " + ", ".join(f"{k}={v}" for k, v in extra.items()))
    return 0
