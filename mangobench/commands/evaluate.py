"""`mango eval`: load a run's checkpoint and evaluate it on the task's predefined goals."""

HELP = "evaluate a trained run (checkpoint in --run) on the task's five goals; per-goal and mean success"


def add_arguments(parser):
    parser.add_argument("--run", required=True, help="run folder written by `mango train`")
    parser.add_argument("--episodes", type=int, default=50, help="episodes per goal (default 50)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--json", default=None, help="also write the report to this json file")


def run(args):
    import json

    from baselines.train import evaluate, load_agent
    from mangobench.io import atomic_path

    if args.episodes < 1:
        raise ValueError(f"--episodes must be >= 1, got {args.episodes}")
    agent, config, step = load_agent(args.run, args.device)
    report = evaluate(agent, config, args.episodes, seed=args.seed, progress=True)
    print(f"{config['algo']} at step {step}")
    print("\n".join(report.lines()))
    if args.json:
        with atomic_path(args.json) as tmp:
            tmp.write_text(json.dumps({"step": step, "algo": config["algo"], "mean": report.mean,
                                       "per_goal": {k: report.rate(k) for k in sorted(report.per_goal)}}, indent=2))
    return 0
