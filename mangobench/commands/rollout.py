"""`mango rollout`: drive a task's predefined goals with a scripted policy, print success, write a video."""

HELP = ("run a scripted policy (maze oracle + ant expert, manipulation expert, or random) on every predefined goal; "
        "print success, write an mp4")


def add_arguments(parser):
    parser.add_argument("name", help="task name, e.g. pointmaze-medium-navigate-v0 (see `mango envs`)")
    parser.add_argument("--agent-conf", default=None,
                        help="factorization: 2x4, 2x4d, 4x2 (ant) or 2x1 (pointmaze); not used by manipulation tasks")
    parser.add_argument("--policy", choices=["oracle", "random", "expert"], default=None,
                        help="oracle (locomotion, default), expert (manipulation, default) or random")
    parser.add_argument("--episodes", type=int, default=1, help="episodes per goal (default 1)")
    parser.add_argument("--noise", type=float, default=0.0, help="Gaussian action noise of the oracle")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--goals", type=int, nargs="+", default=None, help="goal ids to run (default: all five)")
    parser.add_argument("--video", default=None, help="mp4 path: the first episode of every goal")


def run(args):
    import mango_manip

    if args.name in mango_manip.TASKS:
        from mango_manip.rollout import run_cli

        return run_cli(args)
    if args.agent_conf is None:
        raise ValueError(f"--agent-conf is required for {args.name}: one of 2x4, 2x4d, 4x2 (ant) or 2x1 (pointmaze)")
    args.policy = args.policy or "oracle"
    if args.policy == "expert":
        raise ValueError("--policy expert is for manipulation tasks; use oracle or random for locomotion")
    from mango_loco import make_env
    from mango_loco.oracle import OraclePolicy, RandomPolicy
    from mangobench.io import write_video
    from eval.loco import evaluate_goals

    if args.episodes < 1:
        raise ValueError(f"--episodes must be >= 1, got {args.episodes}")
    env = make_env(args.name, args.agent_conf)
    if args.policy == "oracle":
        policy = OraclePolicy(env, noise=args.noise, seed=args.seed)
    else:
        policy = RandomPolicy(env, seed=args.seed)
    report, frames = evaluate_goals(
        env, policy, args.episodes, seed=args.seed, video_episodes=1 if args.video else 0, goal_ids=args.goals
    )
    print("\n".join(report.lines()))
    if args.video:
        path = write_video(args.video, frames, fps=30)
        print(f"video: {path} ({len(frames)} frames)")
    env.close()
    return 0
