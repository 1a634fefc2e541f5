"""The `mango` command: one subcommand per module under ``mangobench/commands``.

Each command module defines ``HELP`` (one line), ``add_arguments(parser)`` and ``run(args) -> int``, and
imports its heavy dependencies (torch, simulators) inside ``run`` so ``mango --help`` stays instant: building the
parser imports every command module, and needs nothing beyond the standard library and ``mango_manip``'s task
names (measured on a loaded 2-core machine: numpy alone adds about 0.5 s, mango_loco about 1.2 s, torch 10-13 s).
Bad user input is raised as ``ValueError``/``FileNotFoundError`` and printed as one line, exit code 2.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys

from mango_core.process_setup import prepare_entry_point
from mangobench.commands import OneLineErrorParser

# subcommand -> module; later issues add their line here.
COMMANDS = {
    "envs": "mangobench.commands.envs",
    "rollout": "mangobench.commands.rollout",
    "datagen": "mangobench.commands.datagen",
    "dataset": "mangobench.commands.dataset",
    "expert": "mangobench.commands.expert",
    "train": "mangobench.commands.train",
    "eval": "mangobench.commands.evaluate",
    "export": "mangobench.commands.export",
    "report": "mangobench.commands.report",
    "sweep": "mangobench.commands.sweep",
    "expert-success": "mangobench.commands.expert_success",
    "stills": "mangobench.commands.stills",
    "devdata": "mangobench.commands.devdata",
}


def build_parser() -> argparse.ArgumentParser:
    parser = OneLineErrorParser(prog="mango", description="MangoBench: multi-agent goal-conditioned offline RL benchmark")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=OneLineErrorParser)
    sub.required = True
    for name, module_name in COMMANDS.items():
        module = importlib.import_module(module_name)
        p = sub.add_parser(name, help=module.HELP, description=module.HELP)
        module.add_arguments(p)
        p.set_defaults(_run=module.run)
    return parser


def main(argv=None) -> int:
    try:
        prepare_entry_point("mango")  # offscreen GL and quiet robosuite logs; must precede any mujoco import
    except SystemExit as exc:  # a bad MUJOCO_GL or MANGOBENCH_* variable: its one line is printed
        return exc.code
    try:
        args = build_parser().parse_args(argv)
    except SystemExit as exc:  # argparse has printed its one line (or --help); callers get the exit code
        return exc.code if isinstance(exc.code, int) else 2
    try:
        return int(args._run(args) or 0)
    except (ValueError, FileNotFoundError) as exc:
        print(f"mango {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt as exc:  # one line; the command's message says what was kept and how to go on
        print(f"mango {args.command}: interrupted" + (f": {exc}" if str(exc) else ""), file=sys.stderr)
        return 130
    except BrokenPipeError:  # `mango envs | head`: the reader left; say nothing more
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0


if __name__ == "__main__":
    sys.exit(main())
