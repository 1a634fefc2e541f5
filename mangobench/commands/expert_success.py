"""`mango expert-success`: the manipulation expert's per-goal success over many seeds, without rendering."""

import json

from mango_manip.tasks import TASKS
from mangobench.commands import nonnegative_float, nonnegative_int, positive_int

HELP = "a manipulation task's scripted-expert success per goal over many seeds (no rendering; fast)"


def add_arguments(parser):
    parser.add_argument("name", choices=TASKS, help="manipulation task")
    parser.add_argument("--seeds", type=positive_int, default=100, help="episodes, seeds 0..N-1 (default 100)")
    parser.add_argument("--noise", type=nonnegative_float, default=0.0, help="Gaussian action noise of the expert")
    parser.add_argument("--jitter", type=nonnegative_int, default=0, help="max extra dwell steps per stage")
    parser.add_argument("--frozen", type=nonnegative_int, choices=(0, 1), default=None,
                        help="an arm that never moves: 0 or 1 (the tasks have two arms)")
    parser.add_argument("--workers", type=positive_int, default=2)
    parser.add_argument("--out", default=None, help="also write the result as JSON here")


def run(args):
    from mango_manip.expert_success import expert_success
    from mango_core.io import atomic_path, check_writable_file

    if args.out:
        check_writable_file(args.out, "--out")
    r = expert_success(args.name, args.seeds, args.noise, args.jitter, args.frozen, args.workers)
    print(json.dumps({k: v for k, v in r.items() if k != "first_steps"}))
    if args.out:
        with atomic_path(args.out) as tmp:
            tmp.write_text(json.dumps(r, indent=1))
    return 0
