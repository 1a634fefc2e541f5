"""Training loop: config resolution (Table 6 presets + overrides), logging (tqdm, CSV, TensorBoard),
periodic goal evaluation, atomic checkpoints and exact resume.

A run folder holds ``config.json`` (the resolved config), ``checkpoint.pt`` (agent, optimizer, sampler RNG,
torch RNG, step), ``metrics.csv``, ``eval.csv``, ``tb/`` and, after the final evaluation, ``results.json``.
On CPU a run is a deterministic function of its config: the sampler draws from its own seeded generator
and evaluation never touches it, so ``--resume`` continues bit-for-bit where an uninterrupted run would be.
"""

from __future__ import annotations

import contextlib
import csv
import dataclasses
import json
import os
import platform
import signal
import threading
import time
from pathlib import Path

import torch
from tqdm import tqdm

from mango_core.io import atomic_path
from mango_core.provenance import UNKNOWN, code_version

from .algos import agent_class
from .checkpoints import (  # noqa: F401  (the run API)
    CHECKPOINT, agent_config, check_dims, check_run_folder, load_agent, load_weights, read_checkpoint, read_training_checkpoint,
    restore_generators, save_checkpoint,
)
from .common import Spec
from .config import TrainConfig, check_precision, config_from_dict, field_names
from .compiled import use_compiled_update
from .encoders import fit_state_norm
from .presets import observations, preset
from .runtime import choose_precision, cpu_has_native_bf16, prepare_process, why_precision
from .sampler import GoalSampler

AGENT_RNG_STREAM = 0x5EED_A6E7  # the agent's generator draws a stream apart from the sampler's (same seed)


def resolve_config(dataset: str, agent_conf: str, algo: str, task: str, overrides: dict | None = None) -> dict:
    """Preset for (task, algo), then ``overrides``: keys of ``TrainConfig`` or of the algorithm's config.

    Validated now, not after the dataset loads; every setting is recorded, so later defaults cannot change the run."""
    cls = agent_class(algo)
    obs = observations(task, (overrides or {}).get("obs"))
    p = preset(task, algo, obs)
    for section, config_cls in (("train", TrainConfig), ("agent", cls.Config)):
        stray = sorted(set(p[section]) - field_names(config_cls))
        if stray:  # a preset's typo or a key meant for another algorithm: a bug in presets.py, not the user's
            raise ValueError(f"the {task} preset for {algo} sets {stray}, which {config_cls.__name__} lacks; "
                             "fix baselines/presets.py")
    train_over, agent_over = split_overrides(overrides or {}, cls.Config, algo)
    train = dataclasses.asdict(config_from_dict(TrainConfig, {**p["train"], **train_over, "obs": obs}))
    agent = dataclasses.asdict(config_from_dict(cls.Config, {**p["agent"], **agent_over}))
    check_encoder_settings(agent, agent_over)
    return {"dataset": str(dataset), "agent_conf": agent_conf, "algo": algo, "task": task, **train, "agent": agent}


def check_encoder_settings(agent: dict, given: dict):
    """The image encoders' settings, given to a run whose encoder would not read them, are refused: recorded in
    its config and ignored, they would misdescribe the run."""
    from .encoders import ENCODERS

    for key in ("encoder_dim", "encoder_layer_norm"):
        if key in given and agent.get("encoder") == "mlp":
            readers = " and ".join(name for name in ENCODERS if name != "mlp")
            raise ValueError(f"setting {key}={json.dumps(given[key])} is read only by the {readers} image encoder, and "
                             f"this run's encoder is mlp (state vectors); leave {key} out")
    if agent.get("state_norm") and agent.get("encoder") != "mlp":
        raise ValueError(f"setting state_norm=true z-scores state vectors, and this run's encoder is "
                         f"{agent.get('encoder')} (images, which it scales itself); leave state_norm out")


def split_overrides(overrides: dict, agent_config, algo: str) -> tuple[dict, dict]:
    """(train settings, algorithm settings) of ``overrides``, leaving out keys given as None (flags not passed)."""
    train_keys, agent_keys = field_names(TrainConfig), field_names(agent_config)
    train, agent = {}, {}
    for k, v in overrides.items():
        if v is None:
            continue
        if k in train_keys:
            train[k] = v
        elif k in agent_keys:
            agent[k] = v
        else:
            raise ValueError(f"unknown setting {k!r}; train settings: {sorted(train_keys)}, {algo} settings: "
                             f"{sorted(agent_keys)}")
    return train, agent


def build(config: dict, ds):
    """(agent with optimizer, sampler) for a resolved config; the seed fixes initialization and sampling."""
    # runs from before the option: fp32; "auto" resolved here for callers that skip train()
    precision = choose_precision(check_precision(config.get("precision", "fp32")), config["device"])
    device = prepare_process(config["device"], config.get("deterministic", False), config.get("threads", 0), precision)
    torch.manual_seed(config["seed"])
    sampler = GoalSampler(ds, device=device, seed=config["seed"])
    cls = agent_class(config["algo"])
    agent = cls(Spec.from_sampler(sampler), agent_config(cls, config["agent"])).to(device)
    agent.seed_rng(config["seed"] ^ AGENT_RNG_STREAM)
    agent.precision = precision
    agent.prepare(sampler, config["steps"])
    if agent.cfg.state_norm:  # every config has it (EncoderConfig), as make_encoder assumes
        fit_state_norm(agent, sampler.local_obs, sampler.obs)
    agent.configure_optimizer()
    use_compiled_update(agent, config.get("compile", False))  # runs from before the option: eager
    return agent, sampler


def machine_name(device, cpuinfo="/proc/cpuinfo") -> str:
    """What trained a run, for reports that must not average times across machines: the GPU's name, or
    the CPU's model, core count, the vector instructions torch's kernels use, and whether bfloat16 is native.
    The last two are named because cloud CPUs of one model name differ in them, and bf16 training runs many
    times slower where it is emulated."""
    device = torch.device(device)
    if device.type == "cuda":
        return torch.cuda.get_device_name(device)
    model = platform.processor() or platform.machine()
    try:
        with open(cpuinfo) as f:
            model = next((line.split(":", 1)[1].strip() for line in f if line.startswith("model name")), model)
    except OSError:
        pass
    simd = torch.backends.cpu.get_cpu_capability()
    bf16 = ", native bf16" if cpu_has_native_bf16(cpuinfo) else ""
    return f"{model} ({os.cpu_count()} cores, {simd}{bf16})"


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


# --steps may extend a run; --threads may follow the machine (bit-exact resume needs the same count); the final
# evaluation's size and the evaluations' episode length are not training settings (evaluation never touches the
# sampler's or the agent's generators)
CHANGEABLE_ON_RESUME = ("steps", "threads", "final_eval_episodes", "eval_max_steps")


def train(config: dict, run_dir, ds, resume: bool = False, progress: bool = True, evaluate=None) -> dict:
    """Train (or resume) the run in ``run_dir`` on the dataset ``ds`` (a ``MultiAgentDataset``; for a resume,
    the one its checkpoint names: ``mangobench.loading.dataset_of_config``); returns {"step", "train_wall_s",
    "final_eval"}. ``evaluate(agent, config, episodes, seed) -> report`` runs the periodic and final evaluations
    (``eval.evaluator.evaluate_agent``; the ``mango train`` command passes it); without it, none."""
    run_dir = Path(run_dir)
    ckpt_path = run_dir / CHECKPOINT
    ckpt = None
    if resume:
        ckpt, config = _saved_run(ckpt_path, config)
        done = run_dir / "results.json"
        if int(ckpt["step"]) >= config["steps"] and done.is_file():  # finished: keep its evaluation, add none
            return {**json.loads(done.read_text()), "already_finished": True}
    elif ckpt_path.exists():
        raise ValueError(f"{run_dir} already holds a run; pass --resume to continue it or choose another --out")
    chosen = ""
    if config.get("precision") == "auto":  # the run records what was chosen, and a resume keeps it
        config = {**config, "precision": choose_precision("auto", config["device"])}
        chosen = why_precision(config["precision"], config["device"])
    config = {**config, **_expert_version_of(ds, config, run_dir if resume else None)}
    agent, sampler = build(config, ds)
    config = {**config, "agents": list(ds.agents), "obs_dims": sampler.obs_dims, "action_dims": sampler.action_dims,
              "spec": dataclasses.asdict(agent.spec), "dataset_seeds": list(ds.meta.get("episode_seeds", []))}
    step, prior_wall = _restore(agent, sampler, ckpt, ckpt_path, config) if resume else (0, 0.0)
    run_dir.mkdir(parents=True, exist_ok=True)
    with atomic_path(run_dir / "config.json") as tmp:
        tmp.write_text(json.dumps(config, indent=2))
    logs = _Logs(run_dir, step if resume else None)

    def run_eval(episodes, shown=False):
        extra = {"max_steps": config["eval_max_steps"]} if config.get("eval_max_steps") else {}
        if shown:
            extra["progress"] = progress
        report = evaluate(agent, config, episodes, seed=config["seed"], **extra)
        logs.evaluation(step, report)
        return report

    print(header(config, run_dir, step, chosen), flush=True)
    bar = tqdm(total=config["steps"], initial=step, desc=f"{config['algo']} {config['task']}",
               disable=not progress or step >= config["steps"])
    clock = _TrainClock(prior_wall, step)
    machine = machine_name(config["device"])
    code = _code_legs(ckpt if resume else None, step)
    agent.train()
    with _interrupt_between_steps() as interrupted:
        while step < config["steps"]:
            info = agent.update(agent.make_batch(sampler, config["batch_size"]))
            step += 1
            bar.update(1)
            if step % config["log_every"] == 0 or step == config["steps"]:
                row = logs.step(step, info, clock)
                bar.set_postfix({k.split("/")[0]: f"{v:.3g}" for k, v in row.items() if k.endswith("loss")})
            if evaluate and config["eval_every"] and step % config["eval_every"] == 0 and step < config["steps"]:
                with clock.paused():
                    report = run_eval(config["eval_episodes"])
                bar.write(f"step {step}: eval mean success {100 * report.mean:.1f}%")
            if step % config["save_every"] == 0 or step == config["steps"]:
                save_checkpoint(ckpt_path, step, agent, sampler, config, clock.train_wall(), machine, code)
            if interrupted():
                break
        if interrupted():  # the step is whole: saved, --resume goes on from here bit-exactly
            save_checkpoint(ckpt_path, step, agent, sampler, config, clock.train_wall(), machine, code)
            bar.close()
            logs.close()
            raise KeyboardInterrupt(f"stopped at step {step} of {config['steps']}, checkpoint saved; "
                                    f"`mango train --out {run_dir} --resume` continues it")
    bar.close()
    result = {"step": step, "batch_size": config["batch_size"], "train_wall_s": clock.train_wall(),
              "device": str(config["device"]), "threads": torch.get_num_threads(), "machine": machine, "code": code}
    if evaluate and config["final_eval_episodes"]:
        te = time.time()
        try:
            report = run_eval(config["final_eval_episodes"], shown=True)
        except KeyboardInterrupt:
            logs.close()
            raise KeyboardInterrupt(f"trained {step} steps (saved), the final evaluation unfinished; `mango train "
                                    f"--out {run_dir} --resume` runs it") from None
        result["final_eval"] = {**report.summary(), "eval_wall_s": time.time() - te}
        print("\n".join(report.lines()))
    with atomic_path(run_dir / "results.json") as tmp:
        tmp.write_text(json.dumps(result, indent=2))
    logs.close()
    return result


def header(config: dict, run_dir, step: int = 0, precision_why: str = "") -> str:
    """What a training run is, in one line before its first step: task, algorithm, preset and what the run
    changes of it, steps x batch, precision, threads, run folder."""
    obs = config.get("obs")  # a state run is compared with the state preset, not with the pixel one
    preset_config = resolve_config(config["dataset"], config.get("agent_conf"), config["algo"], config["task"],
                                   {"obs": obs})
    def differs(value, preset_value):  # a saved config's lists are a fresh one's tuples
        return json.loads(json.dumps(value)) != json.loads(json.dumps(preset_value))

    changed = [f.name for f in dataclasses.fields(TrainConfig) if f.name not in ("precision", "threads", "device")
               and f.name in config and differs(config[f.name], preset_config[f.name])]
    changed += [k for k, v in config["agent"].items() if differs(v, preset_config["agent"].get(k))]
    from_obs = f" from {obs}" if obs and obs != observations(config["task"], None) else ""
    preset_text = (f"preset {config['algo']}/{config['task']}{from_obs}"
                   + (f" (changed: {', '.join(changed)})" if changed else ""))
    where = f"from step {step}" if step else "from scratch"
    threads = config.get("threads") or torch.get_num_threads()
    return (f"train {config['algo']} on {config['task']} ({config.get('agent_conf')}), {preset_text}: "
            f"{config['steps']} steps x batch {config['batch_size']}, {where}, precision {config['precision']}"
            f"{f' ({precision_why})' if precision_why else ''}, "
            f"{threads} thread{'s' * (threads != 1)}, {config['device']}, run folder {run_dir}")


@contextlib.contextmanager
def _interrupt_between_steps():
    """Ctrl-C during training stops after the current step (one a half-applied optimizer step would spoil);
    a second Ctrl-C stops at once. SIGTERM counts as a Ctrl-C: it is what a batch scheduler, a session's end or
    `kill` sends before they kill, and the steps since the last --save-every would otherwise be lost.
    Yields ``interrupted() -> bool``. Only in the main thread (signals)."""
    if threading.current_thread() is not threading.main_thread():
        yield lambda: False
        return
    hits = []

    def handler(signum, frame):
        hits.append(signum)
        if len(hits) > 1:
            raise KeyboardInterrupt("stopped mid-step; `mango train --out DIR --resume` continues from the last "
                                    "checkpoint")

    previous = {sig: signal.signal(sig, handler) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield lambda: bool(hits)
    finally:
        for sig, handler_before in previous.items():
            signal.signal(sig, handler_before)


def _expert_version_of(ds, config: dict, resumed_dir) -> dict:
    """``{"dataset_expert_version": N}`` for a dataset of scripted demonstrations (manipulation), recorded so that
    runs on two versions of a task's expert are never averaged together (`mango report` keeps them apart); a
    resume onto data of another version is refused."""
    version = ds.meta.get("expert_version")
    if version is None:
        return {}
    saved = config.get("dataset_expert_version")
    if resumed_dir is not None and saved is not None and int(saved) != int(version):
        raise ValueError(f"{resumed_dir} was trained on {config['dataset']} from expert version {saved}, the dataset "
                         f"is now version {version}; start a new run (another --out) on it")
    return {"dataset_expert_version": int(version)}


def _saved_run(ckpt_path: Path, config: dict) -> tuple[dict, dict]:
    """(checkpoint, config to continue with): the saved config, with the settings a resume may change."""
    ckpt = read_training_checkpoint(ckpt_path)
    check_run_folder(ckpt_path, ckpt)
    saved = ckpt["config"]
    check_dims(ckpt_path, saved)
    return ckpt, {"threads": 0, **saved, **{k: config[k] for k in CHANGEABLE_ON_RESUME if k in config}}


def _restore(agent, sampler, ckpt: dict, ckpt_path: Path, config: dict) -> tuple[int, float]:
    """Load a checkpoint's weights, optimizer and generators; returns (step, training wall time so far)."""
    saved = ckpt["config"]
    for key in ("obs_dims", "action_dims"):
        if saved.get(key) not in (None, config[key]):
            raise ValueError(f"{config['dataset']} now gives {key} {config[key]}, the run in {ckpt_path.parent} was "
                             f"trained with {saved[key]}; restore that dataset or start a new run")
    prior_wall = ckpt.get("train_wall_s")
    if prior_wall is None:  # checkpoints from before the field: the logged intervals' times
        prior_wall = _logged_wall(ckpt_path.parent / "metrics.csv", int(ckpt["step"]))
    load_weights(agent, ckpt["agent"], ckpt_path, saved)
    agent.optimizer.load_state_dict(ckpt["optimizer"])
    sampler.load_state_dict(ckpt["sampler"])
    restore_generators(ckpt, agent)
    return int(ckpt["step"]), prior_wall


def _code_legs(ckpt: dict | None, step: int) -> list[str]:
    """The code version of each leg of the run, this one last; a checkpoint from before the field has trained
    its steps with code nobody recorded."""
    legs = [] if ckpt is None else list(ckpt.get("code") or ([UNKNOWN] if step else []))
    return legs if legs and legs[-1] == code_version() else legs + [code_version()]


class _TrainClock:
    """Training wall time (periodic evaluations excluded) and the steps/s of each logging interval."""

    def __init__(self, prior_wall: float, step: int):
        self.prior_wall, self.eval_s = prior_wall, 0.0
        self.t0 = self.last_t = time.time()
        self.last_step = step

    def train_wall(self) -> float:
        return self.prior_wall + time.time() - self.t0 - self.eval_s

    def steps_per_s(self, step: int) -> float:
        now = time.time()
        rate = (step - self.last_step) / max(now - self.last_t, 1e-9)
        self.last_t, self.last_step = now, step
        return rate

    @contextlib.contextmanager
    def paused(self):
        start = time.time()
        try:
            yield
        finally:
            paused = time.time() - start
            self.eval_s += paused
            self.last_t += paused


class _Logs:
    """metrics.csv, eval.csv and TensorBoard of a run; a resume from ``step`` drops what was logged after it."""

    def __init__(self, run_dir: Path, resume_step: int | None):
        from torch.utils.tensorboard import SummaryWriter  # about 2 s to import; only a training needs it

        self.tb = SummaryWriter(str(run_dir / "tb"), purge_step=resume_step)
        self.metrics = _CSV(run_dir / "metrics.csv", resume_step)
        self.evals = _CSV(run_dir / "eval.csv", resume_step)

    def step(self, step: int, info: dict, clock: _TrainClock) -> dict:
        row = {"step": step, **{k: float(v) for k, v in info.items()},
               "steps_per_s": clock.steps_per_s(step), "train_wall_s": clock.train_wall()}
        self._write(self.metrics, row, "")
        return row

    def evaluation(self, step: int, report) -> None:
        row = {"step": step, **{f"goal_{k}": report.rate(k) for k in sorted(report.per_goal)}, "mean": report.mean}
        if report.family == "manip":
            row["goals_reached"] = report.goals_reached
        self._write(self.evals, row, "eval/")

    def _write(self, csv_file, row: dict, prefix: str) -> None:
        csv_file.write(row)
        for k, v in row.items():
            if k != "step":
                self.tb.add_scalar(prefix + k, v, row["step"])

    def close(self) -> None:
        self.tb.close()
