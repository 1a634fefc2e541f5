"""`mango eval`: the evaluator, `eval/run_goals.py`, as a subcommand (same options, same output)."""

HELP = ("evaluate a trained run, a checkpoint or a scripted policy on a task's five goals: per-goal success, "
        "JSON/CSV, mp4s (= python eval/run_goals.py)")


def add_arguments(parser):
    from eval.run_goals import add_arguments as add

    add(parser)


def run(args):
    from eval.run_goals import run as run_goals

    return run_goals(args)
