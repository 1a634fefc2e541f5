"""`mango eval` and `python eval/run_goals.py`: the evaluator's command line (``eval/evaluator.py`` does the
work). The two take the same options and write the same output; bad input exits with code 2 and one line.

    python eval/run_goals.py --run DIR | --checkpoint PATH | --policy expert|oracle|random --task NAME
        [--agent-conf C] [--episodes N] [--seed S] [--envs K] [--video-dir DIR] [--video-episodes V]
        [--workers W] [--out FILE.json] [--threads T] [--max-steps T] [--device D] [--stage-start K]
"""

from __future__ import annotations

import sys
from pathlib import Path

from mango_core.process_setup import prepare_entry_point
from mangobench.commands import nonnegative_float, nonnegative_int, positive_int

HELP = ("evaluate a trained run, a checkpoint or a scripted policy on a task's five goals: per-goal success, "
        "JSON/CSV, mp4s (= python eval/run_goals.py)")


def add_arguments(p):
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--run", help="run folder written by `mango train` (its checkpoint.pt)")
    src.add_argument("--checkpoint", help="a checkpoint file (`mango train`'s checkpoint.pt, or an exported one)")
    src.add_argument("--policy", choices=["expert", "oracle", "random"],
                     help="a scripted policy instead: expert (manipulation), oracle (locomotion) or random")
    p.add_argument("--task", help="task to evaluate on (required with --policy; else the run's own task)")
    p.add_argument("--agent-conf", default=None, help="locomotion factorization for --policy (2x4, 2x4d, 4x2, 2x1)")
    p.add_argument("--episodes", type=positive_int, default=50,
                   help="episodes (manipulation) or episodes per goal (locomotion) (default 50)")
    p.add_argument("--seed", type=nonnegative_int, default=0,
                   help="seed of the evaluation episodes' reset seeds (each episode has its own, drawn from it; default 0)")
    p.add_argument("--envs", type=positive_int, default=None, help="envs run at once (default: manipulation two per worker, 4 on 2 cores; locomotion 25)")
    p.add_argument("--workers", type=nonnegative_int, default=None,
                   help="processes the envs run in (default one per core, at most --envs, where the evaluation is "
                        "long enough to repay their start; 0: this process)")
    p.add_argument("--video-dir", default=None, help="write mp4s of the first --video-episodes episodes here")
    p.add_argument("--video-episodes", type=nonnegative_int, default=None,
                   help="episodes recorded with --video-dir (per goal, locomotion); default 1")
    p.add_argument("--out", default=None,
                   help="write the report as JSON to this .json file, and as CSV beside it (the same name, .csv)")
    p.add_argument("--threads", type=nonnegative_int, default=1, help="torch intra-op threads while acting (default 1; 0: torch's default)")
    p.add_argument("--max-steps", type=positive_int, default=None, help="episode length limit (default: the task's, 500 / ogbench's)")
    p.add_argument("--stage-start", type=positive_int, default=1, metavar="K",
                   help="manipulation: start each episode at goal K's stage (1..5, numbered as the report numbers "
                        "them): in the noise-free expert's state where goal K-1 was first reached, goal K active; "
                        "reports goals K..5 (default 1: the ordinary start)")
    p.add_argument("--noise", type=nonnegative_float, default=0.0, help="Gaussian action noise of the locomotion oracle")
    p.add_argument("--device", default="cpu", type=_device, help="where the policy acts: cpu or cuda[:N] (where torch sees a GPU; default cpu)")
    p.add_argument("--no-progress", action="store_true")


def _device(text):
    from baselines.runtime import device_flag  # torch: only when the command runs, not for `mango --help`

    return device_flag(text)


def resolve_policy(args):
    """(policy, task, agent_conf, meta) for the CLI's --run / --checkpoint / --policy."""
    from eval.env_pool import family_of
    from eval.policies import policy_for, scripted_policy

    if args.policy:
        if not args.task:
            raise ValueError("--policy needs --task NAME (see `mango envs`)")
        task, conf = args.task, args.agent_conf
        family = family_of(task)
        if family == "loco":
            from mango_loco.tasks import LOCO_TASKS, check_conf, default_conf

            if task not in LOCO_TASKS:
                raise ValueError(f"unknown task {task!r}; see `mango envs` for the list")
            conf = default_conf(task, conf)
            check_conf(task, conf)
            if args.policy == "expert":  # the locomotion scripted policy is the oracle: say so, not run it as "expert"
                raise ValueError(f"--policy expert is the manipulation expert; for {task} use --policy oracle "
                                 "(the maze oracle) or random")
        elif conf not in (None, "2x1arm"):
            raise ValueError("--agent-conf is not used by manipulation tasks (one arm per agent); leave it out")
        return scripted_policy(args.policy, family, args.noise), task, conf, {"policy": args.policy}
    from baselines.checkpoints import load_agent

    agent, config, step = load_agent(args.run or args.checkpoint, args.device)
    if args.task and args.task != config["task"]:
        raise ValueError(f"{args.run or args.checkpoint} holds a {config['task']} run, not {args.task}; "
                         f"drop --task or pass a {args.task} run")
    if args.agent_conf and args.agent_conf != config.get("agent_conf"):
        raise ValueError(f"{args.run or args.checkpoint} was trained for agent_conf {config.get('agent_conf')}, "
                         f"not {args.agent_conf}; drop --agent-conf")
    policy = policy_for(agent, config["agents"], config["action_dims"])
    meta = {"policy": config["algo"], "step": step, "source": str(args.run or args.checkpoint),
            "obs": (config.get("obs") or "pixels") if family_of(config["task"]) == "manip" else "state"}
    return policy, config["task"], config.get("agent_conf"), {**meta, "dataset_seeds": config.get("dataset_seeds", [])}


def run(args) -> int:
    from eval.evaluator import evaluate, write_outputs
    from mango_core.io import check_folder_path, check_writable_file

    if args.video_episodes is not None and not args.video_dir:
        raise ValueError("--video-episodes needs --video-dir DIR (where the mp4s go)")
    if args.noise and not args.policy:
        raise ValueError("--noise is for the scripted --policy; a trained run acts without added noise")
    # checked, not made: the folder appears with the first video, so a refusal below leaves nothing behind
    video_dir = check_folder_path(args.video_dir, "--video-dir") if args.video_dir else None
    if args.out:
        if Path(args.out).suffix != ".json":
            raise ValueError(f"--out {args.out}: the report's name must end in .json (its CSV goes beside it, as .csv)")
        check_writable_file(args.out, "--out")
        check_writable_file(Path(args.out).with_suffix(".csv"), "--out's CSV")
    policy, task, conf, meta = resolve_policy(args)
    exclude = meta.pop("dataset_seeds", [])
    recorded = (1 if args.video_episodes is None else args.video_episodes) if video_dir else 0
    if recorded > args.episodes:  # said now, not found out after the evaluation
        from eval.env_pool import family_of

        per_goal = " per goal" if family_of(task) == "loco" else ""
        print(f"recording {args.episodes} episode{'s' * (args.episodes != 1)}{per_goal}: --video-episodes {recorded} "
              f"is more than --episodes {args.episodes}")
        recorded = args.episodes
    report = evaluate(policy, task, conf, args.episodes, args.seed, args.envs, video_dir, recorded, args.max_steps,
                      exclude, args.threads or None, not args.no_progress, meta["policy"], workers=args.workers,
                      obs=meta.get("obs"), stage_start=args.stage_start)
    print("\n".join(report.lines()))
    if args.out:
        paths = write_outputs(report, args.out, {**meta, "seed": args.seed, "max_steps": args.max_steps})
        print("wrote " + ", ".join(str(p) for p in paths))
    if video_dir is not None and recorded:
        print(f"videos in {video_dir}/")
    return 0


def main(argv=None) -> int:
    """``python eval/run_goals.py``: this command outside ``mango``, with its own one-line errors."""
    try:
        prepare_entry_point("run_goals.py")
    except SystemExit as exc:  # a bad MUJOCO_GL or MANGOBENCH_* variable: its one line is printed
        return exc.code
    from mangobench.cli import OneLineErrorParser

    p = OneLineErrorParser(prog="run_goals.py", description=HELP)
    add_arguments(p)
    args = p.parse_args(argv)
    try:
        return run(args)
    except (ValueError, FileNotFoundError) as exc:
        print(f"run_goals.py: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("run_goals.py: interrupted", file=sys.stderr)
        return 130
