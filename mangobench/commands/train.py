"""`mango train`: train a baseline on a dataset with Table 6's preset for its task (every value overridable)."""

import dataclasses
import json
from pathlib import Path

from baselines.algos import algo_names
from baselines.config import Amount, AtLeast, MLPConfig, OneOf, TrainConfig
from mangobench.commands import duration, nonnegative_float, nonnegative_int, positive_int

HELP = f"train a baseline ({', '.join(algo_names())}) on a dataset; presets from Table 6"


def _kv(text):
    if "=" not in text:
        raise ValueError(f"--set expects KEY=VALUE, got {text!r}")
    key, value = text.split("=", 1)
    try:
        return key, json.loads(value)
    except json.JSONDecodeError:
        return key, value


# algorithm settings with a flag of their own (every other one is --set KEY=VALUE): the MLP baselines' size
AGENT_FLAGS = ("hidden", "layers")


def add_arguments(parser):
    parser.add_argument("--dataset", default=None,
                        help="dataset name (lift-barrier, place-food, a locomotion task) or file path")
    parser.add_argument("--agent-conf", default=None,
                        help="factorization: 2x4, 2x4d, 4x2 (ant); 2x1 (pointmaze) and manipulation need none")
    parser.add_argument("--algo", default=None, help=f"one of {', '.join(algo_names())} (dp: Diffusion Policy; "
                        "docs/adding-an-algorithm.md adds one)")
    add_setting_flags(parser)
    parser.add_argument("--out", default=None, help="run folder (default runs/<task>-<conf>-<algo>-s<seed>)")
    parser.add_argument("--resume", action="store_true",
                        help="continue the run in --out from its checkpoint (its saved config; --steps may extend it, "
                             "--threads may change; the same thread count keeps it bit-exact)")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="override any algorithm or train setting, e.g. --set low_alpha=10 --set actor_loss=awr")
    parser.add_argument("--no-progress", action="store_true")


def setting_fields() -> list:
    """The settings with a flag: every field of ``TrainConfig``, then ``AGENT_FLAGS`` of the MLP baselines."""
    return [*dataclasses.fields(TrainConfig), *(f for f in dataclasses.fields(MLPConfig) if f.name in AGENT_FLAGS)]


def add_setting_flags(parser):
    """One flag per setting, its type, range and help from the field's declaration. Every default is None: a
    flag not given leaves the value to the preset, or, with --resume, to the saved run."""
    for f in setting_fields():
        rule, kind = f.metadata["rule"], f.metadata["type"]
        shown = "the preset's" if f.metadata.get("preset_decides") else _shown(f.default)
        options = {"default": None, "help": f"{f.metadata['help']} (default: {shown})".replace("%", "%%")}
        if kind is bool:
            options["action"] = "store_true"
        elif isinstance(rule, OneOf):
            options["choices"] = list(rule.choices)
        elif isinstance(rule, AtLeast):
            options["type"] = {0: nonnegative_int, 1: positive_int}[rule.low]
        elif isinstance(rule, Amount):  # its upper bound and > 0, if any, are config_from_dict's to check
            options["type"] = nonnegative_float
        elif kind is not str:
            raise TypeError(f"setting {f.name}: a {kind.__name__} has no flag; leave it to --set {f.name}=VALUE")
        parser.add_argument(f"--{f.name.replace('_', '-')}", **options)


def _shown(default):
    if default is None:
        return "the task's"
    if isinstance(default, bool):
        return "on" if default else "off"
    return default


def run(args):
    from baselines import train as training  # torch: inside run, as every command's heavy imports (cli.py)
    from eval.evaluator import evaluate_agent
    from mangobench.loading import dataset_of_config, load_dataset, task_of

    overrides = {**{f.name: getattr(args, f.name) for f in setting_fields()}, **dict(_kv(s) for s in args.set)}
    if args.resume:
        if not args.out:
            raise ValueError("--resume needs --out DIR (the run folder to continue)")
        ckpt = training.read_training_checkpoint(args.out)
        check_resume_flags(args, overrides, ckpt)
        changed = {k: getattr(args, k) for k in training.CHANGEABLE_ON_RESUME if getattr(args, k) is not None}
        result = training.train(changed, args.out, dataset_of_config(ckpt["config"]), resume=True,
                                progress=not args.no_progress, evaluate=evaluate_agent)
        if result.get("already_finished"):
            print(f"{args.out} finished at step {result['step']} already (results in {Path(args.out) / 'results.json'});"
                  f" pass a larger --steps to train it further")
            return 0
    else:
        if not args.dataset or not args.algo:
            raise ValueError("--dataset and --algo are required (or --out DIR --resume to continue a run)")
        if args.out:
            from mango_core.io import check_folder_path

            check_folder_path(args.out, "--out")
        check_settings(args.dataset, args.agent_conf, args.algo, overrides)  # all of it before the data loads
        ds = load_dataset(args.dataset, args.agent_conf, overrides.get("obs"))
        config = training.resolve_config(args.dataset, ds.agent_conf, args.algo, task_of(ds), overrides)
        out = args.out or f"runs/{config['task']}-{ds.agent_conf}-{args.algo}-s{config['seed']}"
        result = training.train(config, Path(out), ds, progress=not args.no_progress, evaluate=evaluate_agent)
        print(f"run folder: {out}")
    print(f"trained {result['step']} steps in {duration(result['train_wall_s'])} (evaluations not counted)")
    return 0


def check_settings(dataset, agent_conf, algo, overrides: dict, known=None, device_here: bool = True) -> dict:
    """Every check of a run's settings that needs no data, in one place: the algorithm, the dataset's task and
    factorization (from its name or its file's attributes; ``known``: a (task, agent_conf) for a file not made
    yet), each setting's name, type and range against the task's preset, what the dataset's family rules out,
    and the device (``device_here=False``: its name only). `mango train` runs it before loading the data, and
    `mango sweep` for every cell before Ray starts; returns the config the run would resolve."""
    from baselines import train as training
    from baselines.runtime import check_device
    from mangobench.loading import describe_dataset

    training.agent_class(algo)
    task, agent_conf = known or describe_dataset(dataset, agent_conf)
    check_for_dataset(dataset, overrides)
    config = training.resolve_config(dataset, agent_conf, algo, task, overrides)
    check_device(config["device"], here=device_here)
    return config


def check_for_dataset(dataset, overrides: dict):
    """Settings the dataset's family rules out, refused before it loads: the trainer itself finds out only at
    its first batch (random crops of state vectors) or its first evaluation (an episode longer than the
    manipulation env allows), after the run folder is made."""
    import mango_manip
    from mango_manip.dataset_files import is_manip_file

    manip = str(dataset) in mango_manip.TASKS or is_manip_file(dataset)
    pixels = manip and overrides.get("obs") in (None, "pixels")  # manipulation data is images unless --obs state
    p_aug = overrides.get("p_aug")
    if not pixels and isinstance(p_aug, (int, float)) and 0 < p_aug <= 1:  # out of range: the range check says so
        held = "--obs state reads" if manip else f"{dataset} holds"
        raise ValueError(f"--set p_aug={p_aug}: random crops need image observations, and {held} state "
                         "vectors; leave p_aug out (0) for it")
    limit = overrides.get("eval_max_steps")
    if manip and isinstance(limit, int):
        from mango_core.hdf5 import read_h5
        from mango_manip.tasks import task_spec

        name = str(dataset)
        if name not in mango_manip.TASKS:  # a file: its task
            name = str(read_h5(Path(dataset).expanduser(), attrs_only=True)[1].get("name"))
            if name not in mango_manip.TASKS:
                return  # a file without a known task: loading it says what is wrong
        horizon = task_spec(name).horizon
        if limit > horizon:
            raise ValueError(f"--eval-max-steps {limit}: a {name} episode lasts at most {horizon} steps; "
                             f"give at most {horizon}, or leave it out for the task's length")


def check_resume_flags(args, overrides: dict, ckpt: dict):
    """``--resume`` continues the saved run: a flag that disagrees with its config is an error, not ignored."""
    from baselines.train import CHANGEABLE_ON_RESUME, agent_class, split_overrides

    saved = ckpt["config"]
    split_overrides(overrides, agent_class(saved["algo"]).Config, saved["algo"])  # a key no run has: "unknown setting"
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
