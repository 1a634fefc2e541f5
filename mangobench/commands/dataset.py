"""`mango dataset info PATH|NAME`: validate a dataset file and print its statistics."""

import json
from pathlib import Path

from mango_core.paths import task_file
from mango_manip import TASKS

from .datagen import format_stats

HELP = "inspect dataset files: `mango dataset info PATH_OR_NAME` validates and prints sizes, coverage, success"


def add_arguments(parser):
    sub = parser.add_subparsers(dest="action", metavar="ACTION")
    sub.required = True
    info = sub.add_parser("info", help="validate a file and print its statistics and metadata")
    info.add_argument("target", help="an .hdf5/.npz path or a task name (looked up in $MANGOBENCH_DATA, ~/.ogbench/data)")
    info.add_argument("--split", choices=["train", "val"], default="train")
    info.add_argument("--json", action="store_true", help="print one JSON object")


def _manip_file(target: str, split: str):
    """The path of a manipulation dataset named or given by ``target``, else None."""
    from mango_core.hdf5 import read_h5

    path = Path(target).expanduser()
    if target in TASKS:
        path = task_file(target, split)
        if not path.is_file():
            raise FileNotFoundError(f"{path}: no such file; generate it with `mango datagen {target}`")
        return path
    if path.suffix in (".hdf5", ".h5") and path.is_file():
        _, attrs = read_h5(path, attrs_only=True)
        if str(attrs.get("format", "")).startswith("mangobench-manip"):
            return path
    return None


def _version_note(s) -> str:
    if s["expert_version"] == s["current_expert_version"]:
        return ""
    return (f" (this release's is {s['current_expert_version']}: training refuses the file; regenerate it with "
            f"`mango datagen {s['name']}`)")


def run(args):
    from mango_loco.dataset_files import stats

    manip = _manip_file(args.target, args.split)
    if manip is not None:
        from mango_manip.dataset_files import info

        s = info(manip)
        print(json.dumps(s, default=str) if args.json else
              f"{s['name']} (manipulation, {s['split']}): {s['episodes']} episodes, {s['steps']} steps, "
              f"mean length {s['mean_length']:.0f}, expert success before filtering "
              f"{s['expert_success_rate']}, noise {s['noise']}, expert version {s['expert_version']}"
              f"{_version_note(s)}\n  {s['path']}")
        return 0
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
