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
import importlib
import json
import time
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from mangobench.io import atomic_path

from .common import Spec, check_precision, config_from_dict
from .presets import ALGOS, preset
from .sampler import GoalSampler

ALGO_CLASSES = {
    "gcmbc": ("baselines.gcmbc", "GCMBC"),
    "icrl": ("baselines.icrl", "ICRL"),
    "ihiql": ("baselines.ihiql", "IHIQL"),
    "hiql_ctde": ("baselines.hiql_ctde", "HIQLCTDE"),
}
CHECKPOINT = "checkpoint.pt"
TRAIN_DEFAULTS = {
    "seed": 0, "device": "cpu", "log_every": 1000, "eval_every": 0, "eval_episodes": 5,
    "final_eval_episodes": 50, "save_every": 10000, "threads": 0, "precision": "fp32",
}


def agent_class(algo: str):
    if algo not in ALGO_CLASSES:
        raise ValueError(f"unknown algo {algo!r}; choose one of {', '.join(ALGOS)}")
    module, name = ALGO_CLASSES[algo]
    return getattr(importlib.import_module(module), name)


def load_dataset(name_or_path: str, agent_conf: str):
    """The MultiAgentDataset for ``--dataset`` (a dataset name or a file path) under ``agent_conf``."""
    path = Path(name_or_path)
    if path.suffix == ".npz" and path.exists():
        with np.load(path) as f:
            is_dev = "agent_conf" in f.files and "name" in f.files
        if is_dev:  # written by `python -m baselines.devdata`
            from .devdata import load_npz

            ds = load_npz(path, agent_conf)
            return ds
    try:
        from mango_loco import load_dataset as loco_load
    except ImportError:
        if not path.exists() and path.suffix:
            raise FileNotFoundError(f"dataset file {path} does not exist; check --dataset")
        raise ValueError(f"cannot load dataset {name_or_path!r}: mango_loco.load_dataset is not available; "
                         "pass a .npz written by `python -m baselines.devdata`")
    ds = loco_load(name_or_path, agent_conf)
    if ds.agent_conf != agent_conf:
        raise ValueError(f"dataset {name_or_path} was built for agent_conf {ds.agent_conf!r}, not {agent_conf!r}; "
                         f"pass --agent-conf {ds.agent_conf}")
    return ds


def task_of(ds) -> str:
    return str(ds.meta.get("task", ds.name))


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
    config_from_dict(cls.Config, agent)  # validate now, not after the dataset loads
    check_precision(train["precision"])
    return {"dataset": str(dataset), "agent_conf": agent_conf, "algo": algo, "task": task, **train, "agent": agent}


def build(config: dict, ds):
    """(agent with optimizer, sampler) for a resolved config; the seed fixes initialization and sampling."""
    device = torch.device(config["device"])
    if device.type == "cuda" and not torch.cuda.is_available():
        raise ValueError("--device cuda requested but torch sees no CUDA device; use --device cpu")
    torch.manual_seed(config["seed"])
    sampler = GoalSampler(ds, device=device, seed=config["seed"])
    cls = agent_class(config["algo"])
    agent = cls(Spec.from_sampler(sampler), config_from_dict(cls.Config, config["agent"])).to(device)
    agent.precision = check_precision(config.get("precision", "fp32"))  # runs from before the option: fp32
    agent.configure_optimizer()
    return agent, sampler


def save_checkpoint(path, step, agent, sampler, config):
    state = {
        "step": step, "config": config, "agent": agent.state_dict(), "optimizer": agent.optimizer.state_dict(),
        "sampler": sampler.state_dict(), "torch_rng": torch.get_rng_state(),
    }
    with atomic_path(path) as tmp:
        torch.save(state, tmp)


def read_checkpoint(path, device="cpu"):
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"no checkpoint at {path}; train first (`mango train ... --out {path.parent}`)")
    return torch.load(path, map_location=device, weights_only=True)


def load_agent(run_dir, device="cpu"):
    """(agent, config, step) from a run folder's checkpoint, for evaluation."""
    ckpt = read_checkpoint(Path(run_dir) / CHECKPOINT, device)
    config = dict(ckpt["config"], device=str(device))
    ds_spec = config["spec"]
    cls = agent_class(config["algo"])
    agent = cls(Spec(**ds_spec), config_from_dict(cls.Config, config["agent"])).to(device)
    agent.load_state_dict(ckpt["agent"])
    return agent.eval(), config, ckpt["step"]


def make_policy(agent, config, temperature=0.0):
    from .policy import AgentPolicy

    return AgentPolicy(agent, config["agents"], config["obs_dims"], config["action_dims"], temperature)


def evaluate(agent, config, episodes: int, seed: int = 0, progress=False):
    """GoalReport over the task's five goals (Table 8's metric is its mean); episodes run in lockstep with
    batched policy calls (``baselines.evaluate``), same seeds as ``eval.loco.evaluate_goals``."""
    from .evaluate import evaluate_batched

    return evaluate_batched(agent, config, episodes, seed=seed, progress=progress)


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


def train(config: dict, run_dir, resume: bool = False, progress: bool = True, ds=None) -> dict:
    """Train (or resume) the run in ``run_dir``; returns {"step", "wall_s", "final_eval"}."""
    run_dir = Path(run_dir)
    ckpt_path = run_dir / CHECKPOINT
    if resume:
        ckpt = read_checkpoint(ckpt_path)
        saved = ckpt["config"]
        config = {**saved, "steps": config.get("steps", saved["steps"])}  # --steps may extend a run
    elif ckpt_path.exists():
        raise ValueError(f"{run_dir} already holds a run; pass --resume to continue it or choose another --out")
    if config["threads"]:
        torch.set_num_threads(int(config["threads"]))
    ds = ds if ds is not None else load_dataset(config["dataset"], config["agent_conf"])
    agent, sampler = build(config, ds)
    config = {**config, "agents": list(ds.agents), "obs_dims": sampler.obs_dims, "action_dims": sampler.action_dims,
              "spec": dataclasses.asdict(agent.spec)}
    step = 0
    if resume:
        agent.load_state_dict(ckpt["agent"])
        agent.optimizer.load_state_dict(ckpt["optimizer"])
        sampler.load_state_dict(ckpt["sampler"])
        torch.set_rng_state(ckpt["torch_rng"])
        step = int(ckpt["step"])
    run_dir.mkdir(parents=True, exist_ok=True)
    with atomic_path(run_dir / "config.json") as tmp:
        tmp.write_text(json.dumps(config, indent=2))

    from torch.utils.tensorboard import SummaryWriter

    tb = SummaryWriter(str(run_dir / "tb"), purge_step=step if resume else None)
    metrics = _CSV(run_dir / "metrics.csv", step if resume else None)
    evals = _CSV(run_dir / "eval.csv", step if resume else None)

    def run_eval(episodes):
        report = evaluate(agent, config, episodes, seed=config["seed"])
        row = {"step": step, **{f"goal_{k}": report.rate(k) for k in sorted(report.per_goal)}, "mean": report.mean}
        evals.write(row)
        for k, v in row.items():
            if k != "step":
                tb.add_scalar(f"eval/{k}", v, step)
        return report

    bar = tqdm(total=config["steps"], initial=step, desc=f"{config['algo']} {config['task']}", disable=not progress)
    t0, last_t, last_step = time.time(), time.time(), step
    agent.train()
    while step < config["steps"]:
        info = agent.update(agent.sample(sampler, config["batch_size"]))
        step += 1
        bar.update(1)
        if step % config["log_every"] == 0 or step == config["steps"]:
            now = time.time()
            row = {"step": step, **{k: float(v) for k, v in info.items()},
                   "steps_per_s": (step - last_step) / max(now - last_t, 1e-9)}
            last_t, last_step = now, step
            metrics.write(row)
            for k, v in row.items():
                if k != "step":
                    tb.add_scalar(k, v, step)
            bar.set_postfix({k.split("/")[0]: f"{v:.3g}" for k, v in row.items() if k.endswith("loss")})
        if config["eval_every"] and step % config["eval_every"] == 0 and step < config["steps"]:
            report = run_eval(config["eval_episodes"])
            bar.write(f"step {step}: eval mean success {100 * report.mean:.1f}%")
        if step % config["save_every"] == 0 or step == config["steps"]:
            save_checkpoint(ckpt_path, step, agent, sampler, config)
    bar.close()
    wall = time.time() - t0
    result = {"step": step, "train_wall_s": wall}
    if config["final_eval_episodes"]:
        te = time.time()
        report = run_eval(config["final_eval_episodes"])
        result["final_eval"] = {"per_goal": {k: report.rate(k) for k in sorted(report.per_goal)}, "mean": report.mean,
                                "episodes_per_goal": config["final_eval_episodes"], "eval_wall_s": time.time() - te}
        print("\n".join(report.lines()))
    with atomic_path(run_dir / "results.json") as tmp:
        tmp.write_text(json.dumps(result, indent=2))
    tb.close()
    return result
