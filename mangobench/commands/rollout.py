"""`mango rollout`: drive a task's predefined goals with a scripted policy, print success, write a video."""

import mango_manip
from mangobench.commands import nonnegative_float, nonnegative_int, positive_int

HELP = ("run a scripted policy (maze oracle + ant expert, manipulation expert, or random) on every predefined goal; "
        "print success, write an mp4")


def add_arguments(parser):
    parser.add_argument("name", help="task name, e.g. pointmaze-medium-navigate-v0 (see `mango envs`)")
    parser.add_argument("--agent-conf", default=None,
                        help="factorization: 2x4, 2x4d, 4x2 (ant) or 2x1 (pointmaze, the default there); "
                        "not used by manipulation tasks")
    parser.add_argument("--policy", choices=["oracle", "random", "expert"], default=None,
                        help="oracle (locomotion, default), expert (manipulation, default) or random")
    parser.add_argument("--episodes", type=positive_int, default=1, help="episodes per goal (locomotion) or episodes (default 1)")
    parser.add_argument("--noise", type=nonnegative_float, default=0.0, help="Gaussian action noise of the oracle / expert")
    parser.add_argument("--seed", type=nonnegative_int, default=0, help="first reset seed of the episodes (default 0)")
    parser.add_argument("--goals", type=positive_int, nargs="+", default=None, help="locomotion goal ids to run (default: all five)")
    parser.add_argument("--max-steps", type=positive_int, default=None, help="episode length limit (default: the task's)")
    parser.add_argument("--video", default=None, help="mp4 path: the first episode (of every goal, locomotion)")


def run(args):
    from eval.evaluator import evaluate
    from mango_core.io import check_writable_file
    from eval.policies import scripted_policy
    from mango_core.io import write_video

    manip = args.name in mango_manip.TASKS
    if manip and args.agent_conf not in (None, "2x1arm"):
        raise ValueError(f"--agent-conf is not used by {args.name} (one arm per agent); leave it out")
    if manip and args.policy == "oracle":
        raise ValueError(f"--policy oracle is the maze oracle; {args.name} has expert or random")
    if not manip:
        from mango_loco.tasks import LOCO_TASKS, check_conf, default_conf

        if args.name not in LOCO_TASKS:
            raise ValueError(f"unknown locomotion task {args.name!r}; see `mango envs` for the list")
        args.agent_conf = default_conf(args.name, args.agent_conf)
        check_conf(args.name, args.agent_conf)
        if args.policy == "expert":
            raise ValueError("--policy expert is for manipulation tasks; use oracle or random for locomotion")
    if args.video:
        check_writable_file(args.video, "--video")
    kind = args.policy or ("expert" if manip else "oracle")
    policy = scripted_policy(kind, "manip" if manip else "loco", args.noise)
    videos = {}
    report = evaluate(policy, args.name, args.agent_conf, args.episodes, args.seed, envs=1,
                      video_episodes=1 if args.video else 0, max_steps=args.max_steps, goal_ids=args.goals,
                      policy_name=kind, videos=videos, threads=None)
    print("\n".join(report.lines()))
    if args.video:
        frames = [f for clip in videos.values() for f in clip]
        path = write_video(args.video, frames, fps=20 if manip else 30)
        print(f"video: {path} ({len(frames)} frames)")
    return 0
