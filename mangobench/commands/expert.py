"""`mango expert`: train (SAC) and evaluate the directional ant expert that drives the locomotion datasets."""

import os

from mangobench.commands import duration, nonnegative_float, nonnegative_int, positive_int

HELP = "train or evaluate the learned directional ant expert (the low-level controller of the ant datasets)"

DEFAULT_OUT = "runs/expert_ant"


def add_arguments(parser):
    sub = parser.add_subparsers(dest="expert_command", metavar="{train,eval}", parser_class=type(parser))
    sub.required = True

    t = sub.add_parser("train", help="train the expert with SAC on ogbench's online-ant-v0 directional task")
    t.add_argument("--steps", type=positive_int, default=1_000_000, help="total environment steps (default 1000000)")
    t.add_argument("--out", default=DEFAULT_OUT, help=f"run folder: checkpoint.pt, policy.pt, log.csv (default {DEFAULT_OUT})")
    t.add_argument("--resume", action="store_true", help="continue the run in --out from its checkpoint.pt")
    t.add_argument("--seed", type=nonnegative_int, default=0)
    t.add_argument("--device", choices=["cpu", "cuda"], default="cpu")
    t.add_argument("--batch-size", type=positive_int, default=None, help="SAC batch size (default 128)")
    t.add_argument("--learning-starts", type=nonnegative_int, default=None, help="random-action steps before updates (default 5000)")
    t.add_argument("--checkpoint-every", type=positive_int, default=None, help="env steps between checkpoints (default 10000)")
    t.add_argument("--eval-every", type=positive_int, default=None, help="env steps between speed evaluations (default 20000)")
    t.add_argument("--eval-episodes", type=positive_int, default=None,
                   help="episodes per evaluation (default 4; dribble: 20)")
    t.add_argument("--threads", type=positive_int, default=1, help="torch CPU threads (default 1)")
    t.add_argument("--task", choices=["direction", "dribble"], default="direction",
                   help="direction: the walking expert; dribble: the soccer dribbler, fine-tuned from --init-actor")
    t.add_argument("--init-actor", default=None,
                   help="dribble: walking policy to start from (default assets/ant_expert.pt)")

    e = sub.add_parser("eval", help="speed along commanded directions, and success when driven by the maze oracle")
    e.add_argument("--checkpoint", default=None, help="policy or training checkpoint (default: assets/ant_expert.pt)")
    e.add_argument("--episodes", type=positive_int, default=50, help="episodes per evaluation (default 50)")
    e.add_argument(
        "--tasks", default="speed,antmaze-medium",
        help="comma list of: speed, antmaze-medium, antmaze-large, antmaze-giant, antsoccer-arena, antsoccer-medium "
        "(default speed,antmaze-medium)",
    )
    e.add_argument("--max-steps", type=positive_int, default=None, help="steps per maze episode (default: the task's limit)")
    e.add_argument("--noise", type=nonnegative_float, default=0.0, help="Gaussian action noise added to the expert")
    e.add_argument("--seed", type=nonnegative_int, default=0)
    e.add_argument("--dribbler", default="default",
                   help="antsoccer: dribbler checkpoint, 'default' (assets/ant_expert_dribble.pt if present) or "
                   "'none' (the planner over the walking expert only)")


def _train(args):
    import torch

    from baselines.runtime import check_device
    from mango_loco.expert.sac import SACConfig, train

    check_device(args.device)
    os.environ.setdefault("OMP_NUM_THREADS", str(args.threads))
    torch.set_num_threads(args.threads)
    overrides = {
        k: v for k, v in {
            "batch_size": args.batch_size, "learning_starts": args.learning_starts,
            "checkpoint_every": args.checkpoint_every, "eval_every": args.eval_every,
            "eval_episodes": args.eval_episodes,
        }.items() if v is not None
    }
    if args.task == "dribble":
        from mango_loco.expert import DEFAULT_CHECKPOINT

        init = args.init_actor or str(DEFAULT_CHECKPOINT)
        # Start from the walker: critic-only updates first, a small entropy weight like the walker's.
        overrides = {"learning_starts": 5_000, "eval_every": 10_000, "eval_episodes": 20, **overrides,
                     "task": "dribble", "init_actor": init, "actor_delay": 5_000, "init_alpha": 0.02,
                     "random_warmup": False}
        from mango_loco.expert.policy import load_actor

        load_actor(init)  # fail now, with the fix, if the walker is missing
    cfg = SACConfig(total_steps=args.steps, seed=args.seed, device=args.device, **overrides)
    summary = train(cfg, args.out, resume=args.resume)
    print(
        f"trained to step {summary['step']} ({summary['episodes']} episodes, {duration(summary['wall_s'])}); "
        f"best eval speed {summary['best_speed']:.3f} m/s; policy: {summary['out_dir']}/best_policy.pt"
    )
    return 0


EVAL_TASKS = ("speed", "antmaze-medium", "antmaze-large", "antmaze-giant", "antsoccer-arena", "antsoccer-medium")


def _eval(args):
    from mango_loco.expert import DEFAULT_CHECKPOINT, load_expert
    from mango_loco.expert.maze_success import maze_success, soccer_success
    from mango_loco.expert.directional import evaluate_speed

    tasks = [t.strip() for t in args.tasks.split(",") if t.strip()]
    bad = [t for t in tasks if t not in EVAL_TASKS]
    if bad:
        raise ValueError(f"unknown --tasks entries {bad}; choose from {', '.join(EVAL_TASKS)}")
    path = args.checkpoint or DEFAULT_CHECKPOINT
    controller = load_expert(path)  # fails early, with the fix, on a missing/corrupt file
    print(f"expert {path} (trained {controller.info['steps']} steps)")
    for task in tasks:
        if task == "speed":
            mean, speeds, falls = evaluate_speed(controller.policy, args.episodes, seed=args.seed, progress=True)
            print(f"  speed along commanded direction: {mean:.3f} m/s (std {float(__import__('numpy').std(speeds)):.3f}, "
                  f"{falls}/{args.episodes} episodes fell; {args.episodes} x 1000 steps, direction resampled every 100)")
        elif task.startswith("antmaze"):
            rate, n = maze_success(task.split("-")[1], path, args.episodes, seed=args.seed, noise=args.noise,
                                   max_steps=args.max_steps)
            print(f"  {task}: oracle + expert success {100 * rate:.1f}% ({n} episodes, random start/goal cells)")
        else:
            dribbler = None if args.dribbler == "none" else args.dribbler
            rate, n = soccer_success(task.split("-")[1], path, args.episodes, seed=args.seed, noise=args.noise,
                                     max_steps=args.max_steps, dribbler=dribbler)
            print(f"  {task}: dribble success {100 * rate:.1f}% ({n} episodes, ogbench's evaluation tasks)")
    return 0


def run(args):
    return _train(args) if args.expert_command == "train" else _eval(args)
