"""`mango train`: train a baseline on a dataset with Table 6's preset for its task (every value overridable)."""

HELP = "train a baseline (gcmbc, icrl, ihiql, hiql_ctde, gcomiga, gcomar, dp) on a dataset; presets from Table 6"


def _kv(text):
    if "=" not in text:
        raise ValueError(f"--set expects KEY=VALUE, got {text!r}")
    import json

    key, value = text.split("=", 1)
    try:
        return key, json.loads(value)
    except json.JSONDecodeError:
        return key, value


def add_arguments(parser):
    from mangobench.commands import nonnegative_int, positive_int

    parser.add_argument("--dataset", default=None,
                        help="dataset name (lift-barrier, place-food, a locomotion task) or file path")
    parser.add_argument("--agent-conf", default=None,
                        help="factorization: 2x4, 2x4d, 4x2 (ant); 2x1 (pointmaze) and manipulation need none")
    parser.add_argument("--algo", default=None, help="gcmbc, icrl, ihiql, hiql_ctde, gcomiga, gcomar or dp (Diffusion Policy)")
    parser.add_argument("--steps", type=positive_int, default=None, help="gradient steps (preset: 1M locomotion)")
    parser.add_argument("--batch-size", type=positive_int, default=None, help="preset: 1024 locomotion, 256 manipulation")
    parser.add_argument("--hidden", type=positive_int, default=None, help="hidden width of every MLP (preset 512)")
    parser.add_argument("--layers", type=positive_int, default=None, help="hidden layers per MLP (default 3)")
    parser.add_argument("--seed", type=nonnegative_int, default=None)
    parser.add_argument("--device", default=None, help="cpu (default) or cuda")
    parser.add_argument("--out", default=None, help="run folder (default runs/<task>-<conf>-<algo>-s<seed>)")
    parser.add_argument("--resume", action="store_true",
                        help="continue the run in --out from its checkpoint (its saved config; --steps may extend it, "
                             "--threads may change; the same thread count keeps it bit-exact)")
    parser.add_argument("--eval-every", type=nonnegative_int, default=None, help="evaluate every N steps (0: only at the end)")
    parser.add_argument("--eval-episodes", type=positive_int, default=None, help="episodes per goal, periodic evaluations")
    parser.add_argument("--final-eval-episodes", type=nonnegative_int, default=None, help="episodes per goal at the end (default 50)")
    parser.add_argument("--eval-max-steps", type=positive_int, default=None,
                        help="episode length of the trainer's evaluations (default: the task's; manipulation CPU runs: 250)")
    parser.add_argument("--log-every", type=positive_int, default=None)
    parser.add_argument("--save-every", type=positive_int, default=None)
    parser.add_argument("--threads", type=nonnegative_int, default=None, help="torch intra-op threads (default: torch's)")
    parser.add_argument("--precision", choices=["fp32", "bf16"], default=None,
                        help="fp32 (default) or bf16: bfloat16 autocast of the hidden-layer matmuls, ~2x faster "
                        "on GPUs and AVX512-BF16 CPUs; parameters, optimizer and losses stay float32")
    parser.add_argument("--deterministic", action="store_true", default=None,
                        help="deterministic GPU kernels (cuDNN without autotuning, torch's deterministic algorithms, "
                        "a fixed cuBLAS workspace): GPU runs repeat bit-exactly, at some cost in speed (see "
                        "docs/baselines.md); CPU runs are deterministic without it")
    parser.add_argument("--compile", action="store_true", default=None,
                        help="torch.compile the training step's losses, forward and backward (Adam stays eager; DP "
                        "trains eagerly). Losses equal eager ones to float32 rounding and a compiled run resumes "
                        "bit-exactly, but on the 2-core CPU it measured no faster (1.0x) after a first step that "
                        "compiles for 15 s (inductor's cache warm) to minutes: see docs/baselines.md, \"Compiled "
                        "training step\"")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="override any algorithm setting, e.g. --set low_alpha=10 --set actor_loss=awr")
    parser.add_argument("--no-progress", action="store_true")


def run(args):
    from pathlib import Path

    from baselines import train as training
    from eval.run_goals import evaluate_agent
    from mangobench.commands import duration
    from mangobench.loading import load_dataset, task_of

    overrides = {
        "steps": args.steps, "batch_size": args.batch_size, "hidden": args.hidden, "layers": args.layers,
        "seed": args.seed, "device": args.device, "eval_every": args.eval_every, "eval_episodes": args.eval_episodes,
        "final_eval_episodes": args.final_eval_episodes, "eval_max_steps": args.eval_max_steps,
        "log_every": args.log_every, "save_every": args.save_every,
        "threads": args.threads, "precision": args.precision, "deterministic": args.deterministic,
        "compile": args.compile, **dict(_kv(s) for s in args.set),
    }
    if args.resume:
        if not args.out:
            raise ValueError("--resume needs --out DIR (the run folder to continue)")
        check_resume_flags(args, overrides, training.read_checkpoint(args.out))
        changed = {k: getattr(args, k) for k in training.CHANGEABLE_ON_RESUME if getattr(args, k) is not None}
        result = training.train(changed, args.out, resume=True,
                                progress=not args.no_progress, evaluate=evaluate_agent)
        if result.get("already_finished"):
            print(f"{args.out} finished at step {result['step']} already (results in {Path(args.out) / 'results.json'});"
                  f" pass a larger --steps to train it further")
            return 0
    else:
        if not args.dataset or not args.algo:
            raise ValueError("--dataset and --algo are required (or --out DIR --resume to continue a run)")
        if args.out:
            from mangobench.io import check_folder_path

            check_folder_path(args.out, "--out")
        training.agent_class(args.algo)  # unknown algo: fail before loading data
        check_for_dataset(args.dataset, overrides)
        ds = load_dataset(args.dataset, args.agent_conf)
        config = training.resolve_config(args.dataset, ds.agent_conf, args.algo, task_of(ds), overrides)
        out = args.out or f"runs/{config['task']}-{ds.agent_conf}-{args.algo}-s{config['seed']}"
        result = training.train(config, Path(out), progress=not args.no_progress, ds=ds, evaluate=evaluate_agent)
        print(f"run folder: {out}")
    print(f"trained {result['step']} steps in {duration(result['train_wall_s'])} (evaluations not counted)")
    return 0


def check_for_dataset(dataset, overrides: dict):
    """Settings the dataset's family rules out, refused before it loads: the trainer itself finds out only at
    its first batch (random crops of state vectors) or its first evaluation (an episode longer than the
    manipulation env allows), after the run folder is made."""
    import mango_manip
    from mango_manip.dataset_files import is_manip_file

    pixels = str(dataset) in mango_manip.TASKS or is_manip_file(dataset)  # manipulation data is images
    p_aug = overrides.get("p_aug")
    if not pixels and isinstance(p_aug, (int, float)) and 0 < p_aug <= 1:  # out of range: the range check says so
        raise ValueError(f"--set p_aug={p_aug}: random crops need image observations, and {dataset} holds state "
                         "vectors; leave p_aug out (0) for it")
    limit = overrides.get("eval_max_steps")
    if pixels and isinstance(limit, int):
        from mango_manip.arena import HORIZON

        if limit > HORIZON:
            raise ValueError(f"--eval-max-steps {limit}: a manipulation episode lasts at most {HORIZON} steps; "
                             f"give at most {HORIZON}, or leave it out for the task's length")


def check_resume_flags(args, overrides: dict, ckpt: dict):
    """``--resume`` continues the saved run: a flag that disagrees with its config is an error, not ignored."""
    from baselines.train import CHANGEABLE_ON_RESUME

    saved = ckpt["config"]
    named = {"dataset": args.dataset, "agent_conf": args.agent_conf, "algo": args.algo}
    for key, value in {**named, **overrides}.items():
        if value is None or key in CHANGEABLE_ON_RESUME:
            continue
        was = saved.get(key, saved.get("agent", {}).get(key, "<unset>"))
        if key == "dataset" and str(value) in (saved.get("task"), saved.get("dataset")):
            continue
        if isinstance(was, list):
            was = tuple(was)
        if (tuple(value) if isinstance(value, list) else value) != was:
            flag = f"--{key.replace('_', '-')} {value}" if key in named or key in saved else f"--set {key}={value}"
            raise ValueError(f"{flag} disagrees with the run in {args.out} ({key} = {was}); --resume "
                             "continues the saved config: drop the flag, or train a new run with another --out")
    if args.steps is not None and args.steps < int(ckpt["step"]):
        raise ValueError(f"--steps {args.steps}: the run in {args.out} is already at step {ckpt['step']}; "
                         "give a larger --steps, or leave it out to finish the saved one")
