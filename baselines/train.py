"""Training loop: config resolution (Table 6 presets + overrides), logging (tqdm, CSV, TensorBoard),
periodic goal evaluation, atomic checkpoints and exact resume.

A run folder holds ``config.json`` (the resolved config), ``checkpoint.pt`` (agent, optimizer, sampler RNG,
torch RNG, step), ``metrics.csv``, ``eval.csv``, ``tb/`` and, after the final evaluation, ``results.json``.
On CPU a run is a deterministic function of its config: the sampler draws from its own seeded generator
and evaluation never touches it, so ``--resume`` continues bit-for-bit where an uninterrupted run would be.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import os
import platform
import time
from pathlib import Path

import torch
from tqdm import tqdm

from mangobench.io import atomic_path

from .algos import agent_class
from .checkpoints import (  # noqa: F401  (the run API)
    CHECKPOINT, agent_config, check_dims, check_run_folder, load_agent, load_weights, read_checkpoint, restore_generators,
    save_checkpoint,
)
from .common import Spec, check_precision, check_setting_range, config_from_dict
from .compiled import use_compiled_update
from .presets import preset
from .runtime import prepare_process, warn_if_bf16_emulated
from .sampler import GoalSampler

TRAIN_DEFAULTS = {
    "seed": 0, "device": "cpu", "log_every": 1000, "eval_every": 0, "eval_episodes": 5,
    "final_eval_episodes": 50, "save_every": 10000, "threads": 0, "precision": "fp32",
    "eval_max_steps": None,  # episode length of the periodic and final evaluations (None: the task's)
    "deterministic": False,  # deterministic GPU kernels (runtime.use_deterministic_algorithms)
    "compile": False,  # torch.compile the losses of the training step (baselines.compiled)
}

AGENT_RNG_STREAM = 0x5EED_A6E7  # the agent's generator draws a stream apart from the sampler's (same seed)


def resolve_config(dataset: str, agent_conf: str, algo: str, task: str, overrides: dict | None = None) -> dict:
    """Preset for (task, algo), then ``overrides``: keys of the train section or of the algorithm's config."""
    cls = agent_class(algo)
    p = preset(task, algo)
    agent_fields = {f.name for f in dataclasses.fields(cls.Config)}
    agent = {k: v for k, v in p["agent"].items() if k in agent_fields}
    train = {**TRAIN_DEFAULTS, **p["train"]}
    for k, v in (overrides or {}).items():
        if v is None:
            continue
        if k in train:
            train[k] = v
        elif k in agent_fields:
            agent[k] = v
        else:
            raise ValueError(f"unknown setting {k!r}; train settings: {sorted(train)}, {algo} settings: {sorted(agent_fields)}")
    # validated now, not after the dataset loads; every setting is recorded, so later defaults cannot change the run
    agent = dataclasses.asdict(config_from_dict(cls.Config, agent))
    for k, v in train.items():  # --set steps=0 and the like, which argparse's checks do not see
        if k != "eval_max_steps" or v is not None:
            check_setting_range(k, v)
    check_precision(train["precision"])
    return {"dataset": str(dataset), "agent_conf": agent_conf, "algo": algo, "task": task, **train, "agent": agent}


def build(config: dict, ds):
    """(agent with optimizer, sampler) for a resolved config; the seed fixes initialization and sampling."""
    device = prepare_process(config["device"], config.get("deterministic", False))
    torch.manual_seed(config["seed"])
    sampler = GoalSampler(ds, device=device, seed=config["seed"])
    cls = agent_class(config["algo"])
    agent = cls(Spec.from_sampler(sampler), agent_config(cls, config["agent"])).to(device)
    agent.seed_rng(config["seed"] ^ AGENT_RNG_STREAM)
    agent.precision = check_precision(config.get("precision", "fp32"))  # runs from before the option: fp32
    if agent.precision == "bf16":
        warn_if_bf16_emulated(device)
    agent.prepare(sampler, config["steps"])
    agent.configure_optimizer()
    use_compiled_update(agent, config.get("compile", False))  # runs from before the option: eager
    return agent, sampler


def machine_name(device) -> str:
    """What trained a run, for reports that must not average times across machines: the GPU's name, or
    the CPU's model and core count."""
    device = torch.device(device)
    if device.type == "cuda":
        return torch.cuda.get_device_name(device)
    model = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as f:
            model = next((line.split(":", 1)[1].strip() for line in f if line.startswith("model name")), model)
    except OSError:
        pass
    return f"{model} ({os.cpu_count()} cores)"


def _logged_wall(metrics_path, until_step: int) -> float:
    """Training seconds up to ``until_step`` summed from metrics.csv's logged intervals (rows' steps/s)."""
    if not Path(metrics_path).exists():
        return 0.0
    total, prev = 0.0, 0
    with open(metrics_path) as f:
        for row in csv.DictReader(f):
            step = int(row["step"])
            if step > until_step:
                break
            total += (step - prev) / max(float(row["steps_per_s"]), 1e-9)
            prev = step
    return total


class _CSV:
    """Append-only CSV; on resume rows past the checkpoint step are dropped so the file matches the run."""

    def __init__(self, path, keep_until_step=None):
        self.path, self.fields = Path(path), None
        if keep_until_step is not None and self.path.exists():
            with open(self.path) as f:
                rows = list(csv.DictReader(f))
            if rows:
                self.fields = list(rows[0].keys())
            with open(self.path, "w", newline="") as f:
                if self.fields:
                    w = csv.DictWriter(f, self.fields)
                    w.writeheader()
                    w.writerows(r for r in rows if int(r["step"]) <= keep_until_step)
        elif self.path.exists():
            self.path.unlink()

    def write(self, row: dict):
        new = self.fields is None
        if new:
            self.fields = list(row.keys())
        with open(self.path, "a", newline="") as f:
            w = csv.DictWriter(f, self.fields, extrasaction="ignore")
            if new:
                w.writeheader()
            w.writerow(row)


# --steps may extend a run; --threads may follow the machine (bit-exact resume needs the same count)
CHANGEABLE_ON_RESUME = ("steps", "threads")


def train(config: dict, run_dir, resume: bool = False, progress: bool = True, ds=None, evaluate=None) -> dict:
    """Train (or resume) the run in ``run_dir``; returns {"step", "train_wall_s", "final_eval"}.

    ``evaluate(agent, config, episodes, seed) -> report`` runs the periodic and final evaluations
    (``eval.run_goals.evaluate_agent``; the ``mango train`` command passes it). Without it the run is
    not evaluated."""
    run_dir = Path(run_dir)
    ckpt_path = run_dir / CHECKPOINT
    if resume:
        ckpt = read_checkpoint(ckpt_path)
        check_run_folder(ckpt_path, ckpt)
        saved = ckpt["config"]
        check_dims(ckpt_path, saved)
        config = {"threads": 0, **saved, **{k: config[k] for k in CHANGEABLE_ON_RESUME if k in config}}
        done = run_dir / "results.json"
        if int(ckpt["step"]) >= config["steps"] and done.is_file():  # finished: keep its evaluation, add none
            return {**json.loads(done.read_text()), "already_finished": True}
    elif ckpt_path.exists():
        raise ValueError(f"{run_dir} already holds a run; pass --resume to continue it or choose another --out")
    if config["threads"]:
        torch.set_num_threads(int(config["threads"]))
    if ds is None:
        from mangobench.loading import load_dataset

        ds = load_dataset(config["dataset"], config["agent_conf"])
    agent, sampler = build(config, ds)
    config = {**config, "agents": list(ds.agents), "obs_dims": sampler.obs_dims, "action_dims": sampler.action_dims,
              "spec": dataclasses.asdict(agent.spec), "dataset_seeds": list(ds.meta.get("episode_seeds", []))}
    step, prior_wall = 0, 0.0
    if resume:
        for key in ("obs_dims", "action_dims"):
            if saved.get(key) not in (None, config[key]):
                raise ValueError(f"{config['dataset']} now gives {key} {config[key]}, the run in {run_dir} was trained "
                                 f"with {saved[key]}; restore that dataset or start a new run")
        prior_wall = ckpt.get("train_wall_s")
        if prior_wall is None:  # checkpoints from before the field: the logged intervals' times
            prior_wall = _logged_wall(run_dir / "metrics.csv", int(ckpt["step"]))
        load_weights(agent, ckpt["agent"], ckpt_path, saved)
        agent.optimizer.load_state_dict(ckpt["optimizer"])
        sampler.load_state_dict(ckpt["sampler"])
        restore_generators(ckpt, agent)
        step = int(ckpt["step"])
    run_dir.mkdir(parents=True, exist_ok=True)
    with atomic_path(run_dir / "config.json") as tmp:
        tmp.write_text(json.dumps(config, indent=2))

    from torch.utils.tensorboard import SummaryWriter

    tb = SummaryWriter(str(run_dir / "tb"), purge_step=step if resume else None)
    metrics = _CSV(run_dir / "metrics.csv", step if resume else None)
    evals = _CSV(run_dir / "eval.csv", step if resume else None)

    def run_eval(episodes):
        extra = {"max_steps": config["eval_max_steps"]} if config.get("eval_max_steps") else {}
        report = evaluate(agent, config, episodes, seed=config["seed"], **extra)
        row = {"step": step, **{f"goal_{k}": report.rate(k) for k in sorted(report.per_goal)}, "mean": report.mean}
        if report.family == "manip":
            row["goals_reached"] = report.goals_reached
        evals.write(row)
        for k, v in row.items():
            if k != "step":
                tb.add_scalar(f"eval/{k}", v, step)
        return report

    bar = tqdm(total=config["steps"], initial=step, desc=f"{config['algo']} {config['task']}", disable=not progress)
    t0, last_t, last_step = time.time(), time.time(), step
    eval_s = 0.0  # periodic evaluations do not count as training time

    def train_wall():
        return prior_wall + time.time() - t0 - eval_s

    agent.train()
    while step < config["steps"]:
        info = agent.update(agent.sample(sampler, config["batch_size"]))
        step += 1
        bar.update(1)
        if step % config["log_every"] == 0 or step == config["steps"]:
            now = time.time()
            row = {"step": step, **{k: float(v) for k, v in info.items()},
                   "steps_per_s": (step - last_step) / max(now - last_t, 1e-9), "train_wall_s": train_wall()}
            last_t, last_step = now, step
            metrics.write(row)
            for k, v in row.items():
                if k != "step":
                    tb.add_scalar(k, v, step)
            bar.set_postfix({k.split("/")[0]: f"{v:.3g}" for k, v in row.items() if k.endswith("loss")})
        if evaluate and config["eval_every"] and step % config["eval_every"] == 0 and step < config["steps"]:
            te = time.time()
            report = run_eval(config["eval_episodes"])
            eval_s += time.time() - te
            last_t += time.time() - te
            bar.write(f"step {step}: eval mean success {100 * report.mean:.1f}%")
        if step % config["save_every"] == 0 or step == config["steps"]:
            save_checkpoint(ckpt_path, step, agent, sampler, config, train_wall_s=train_wall())
    bar.close()
    result = {"step": step, "batch_size": config["batch_size"], "train_wall_s": train_wall(),
              "device": str(config["device"]), "threads": torch.get_num_threads(), "machine": machine_name(config["device"])}
    if evaluate and config["final_eval_episodes"]:
        te = time.time()
        report = run_eval(config["final_eval_episodes"])
        result["final_eval"] = {**report.summary(), "eval_wall_s": time.time() - te}
        print("\n".join(report.lines()))
    with atomic_path(run_dir / "results.json") as tmp:
        tmp.write_text(json.dumps(result, indent=2))
    tb.close()
    return result
