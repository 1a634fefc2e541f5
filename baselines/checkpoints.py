"""Checkpoint files: save, validated load, and the slim export an evaluation needs.

A training checkpoint (``checkpoint.pt`` in a run folder) holds the step, the resolved config, the agent's and
optimizer's state, the sampler's and torch's RNG state, and the training wall time so far (evaluations
excluded, summed over resumed segments). An export (``mango export``-style, for committing)
holds only the step, the config and the acting networks' weights (no target networks, DP's EMA weights
without the online ones, no optimizer), in
float16. Both load through ``load_agent``; anything else gets a one-line error naming the file.
"""

from __future__ import annotations

import json
import pickle
import zipfile
from pathlib import Path

import torch

from mango_core.io import atomic_path

from .algos import agent_class
from .common import Spec
from .config import config_from_dict, field_names
from .runtime import check_device

CHECKPOINT = "checkpoint.pt"
EXPORT_FORMAT = "mangobench-agent-v1"


def save_checkpoint(path, step, agent, sampler, config, train_wall_s: float = 0.0, machine: str = "", code=()):
    """Everything a resumed run needs to continue bit-exactly: weights, optimizer, and the state of every
    generator a step draws from (the sampler's, the agent's, torch's CPU one and, where CUDA is in use, each
    GPU's default one)."""
    state = {
        "step": step, "config": config, "agent": agent.state_dict(), "optimizer": agent.optimizer.state_dict(),
        "sampler": sampler.state_dict(), "torch_rng": torch.get_rng_state(), "train_wall_s": float(train_wall_s),
        "machine": machine,  # what trained it, for `mango report` of a run whose final evaluation did not finish
        "code": list(code),  # the code version of each leg (start, then every resume), for the same report
        "agent_rng": agent.rng.get_state() if agent.rng is not None else None,
        # only where this process uses CUDA: reading the states would start CUDA in a CPU run on a GPU machine
        "cuda_rng": torch.cuda.get_rng_state_all() if torch.cuda.is_available() and torch.cuda.is_initialized() else None,
    }
    with atomic_path(path) as tmp:
        torch.save(state, tmp)


def restore_generators(ckpt: dict, agent):
    """The generator states ``save_checkpoint`` wrote, back in place (checkpoints from before a field: as seeded)."""
    torch.set_rng_state(ckpt["torch_rng"])
    if ckpt.get("agent_rng") is not None and agent.rng is not None:
        agent.rng.set_state(ckpt["agent_rng"].cpu())
    if ckpt.get("cuda_rng") is not None and torch.cuda.is_available():
        states = list(ckpt["cuda_rng"])[: torch.cuda.device_count()]
        torch.cuda.set_rng_state_all([t.cpu() for t in states])


def checkpoint_path(run_or_file) -> Path:
    path = Path(run_or_file)
    return path / CHECKPOINT if path.is_dir() else path


def read_checkpoint(path, device="cpu") -> dict:
    """The checkpoint dict of a run folder or file; a missing, unreadable or foreign file is a ValueError."""
    path = checkpoint_path(path)
    if not path.exists():
        where = path.parent if path.name == CHECKPOINT else path
        raise FileNotFoundError(f"no checkpoint at {path}; train first (`mango train ... --out {where}`)")
    if not zipfile.is_zipfile(path):  # what torch.save writes; a cut-off copy loses the zip's end record
        raise ValueError(f"{path} is not a readable checkpoint: not a complete torch archive (truncated, or another "
                         "kind of file); use another file or retrain")
    try:
        ckpt = torch.load(path, map_location=device, weights_only=True)
    except (RuntimeError, EOFError, OSError, pickle.UnpicklingError, zipfile.BadZipFile, ValueError) as exc:
        first = str(exc).strip().splitlines()[0][:100] if str(exc).strip() else type(exc).__name__
        raise ValueError(f"{path} is not a readable checkpoint, probably truncated or corrupt ({first}); "
                         "use another file or retrain") from None
    if not isinstance(ckpt, dict) or not {"config", "agent", "step"} <= set(ckpt):
        raise ValueError(f"{path} is not a MangoBench checkpoint (no config/agent/step); pass a `mango train` run")
    return ckpt


def read_training_checkpoint(path) -> dict:
    """``read_checkpoint`` of a checkpoint a run resumes from: an export (no optimizer state) is refused."""
    ckpt = read_checkpoint(path)
    if ckpt.get("format") == EXPORT_FORMAT:
        raise ValueError(f"{checkpoint_path(path)} is an export (`mango export`: float16 acting networks, no optimizer "
                         "state), not a training checkpoint, so the run cannot be resumed; evaluate it with "
                         "eval/run_goals.py --checkpoint, or train a new run with another --out")
    if "optimizer" not in ckpt:
        raise ValueError(f"{checkpoint_path(path)} holds no optimizer state, so the run cannot be resumed; train a new "
                         "run with another --out")
    return ckpt


def is_run_folder(path) -> bool:
    """Whether ``path`` is a folder `mango train` writes a run in (its checkpoint or its config is there)."""
    path = Path(path)
    return (path / CHECKPOINT).is_file() or (path / "config.json").is_file()


def check_run_folder(path, ckpt: dict):
    """A run folder's config.json and its checkpoint must describe the same run (a checkpoint copied in
    from another run would otherwise be evaluated or resumed under the wrong name)."""
    path = checkpoint_path(path)
    config_file = path.parent / "config.json"
    if path.name != CHECKPOINT or not config_file.exists():
        return
    try:
        folder = json.loads(config_file.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError):
        raise ValueError(f"{config_file} is not readable JSON; restore it or delete it (the checkpoint holds "
                         "its own copy of the config)") from None
    saved = json.loads(json.dumps(ckpt["config"], default=str))  # tuples as the JSON file has them: lists
    for key in ("algo", "task", "agent_conf", "spec", "agent"):
        if key in folder and folder.get(key) != saved.get(key):
            raise ValueError(f"{path} does not belong to {path.parent}: its {key} is {saved.get(key)!r}, the "
                             f"folder's config.json says {folder.get(key)!r}; put the checkpoint back in its own run folder")


# settings added after runs had been saved, with the value that rebuilds those runs' networks; a run made since
# records every setting of its config (train.resolve_config), so only older runs lack a key
LEGACY_SETTINGS = {"encoder_layer_norm": True}


def agent_config(cls, values: dict):
    """``cls``'s config from a run's recorded settings."""
    legacy = {k: v for k, v in LEGACY_SETTINGS.items() if k in field_names(cls.Config) and k not in values}
    return config_from_dict(cls.Config, {**legacy, **values})


def build_agent(config: dict, device="cpu"):
    cls = agent_class(config["algo"])
    return cls(Spec(**config["spec"]), agent_config(cls, config["agent"])).to(device)


def load_agent(run_or_file, device="cpu"):
    """(agent in eval mode, config, step) from a run folder, its checkpoint.pt, or an export."""
    device = check_device(device)
    path = checkpoint_path(run_or_file)
    ckpt = read_checkpoint(path, device)
    check_run_folder(path, ckpt)
    config = dict(ckpt["config"], device=str(device))
    try:
        check_dims(path, config)
        agent = build_agent(config, device)
    except (KeyError, TypeError) as exc:
        raise ValueError(f"{path}: its config cannot build an agent ({exc}); the file is from another version") from None
    state = ckpt["agent"]
    exported = ckpt.get("format") == EXPORT_FORMAT
    if exported:  # float16 weights of the acting networks; each dropped module is a copy of its kept one
        full = agent.state_dict()
        state = {k: v.to(full[k].dtype) for k, v in state.items() if k in full}
        for kept, dropped in agent.export_pairs:
            for k, v in list(state.items()):
                if k.startswith(kept + "."):
                    state.setdefault(dropped + k[len(kept):], v)
        for k, v in full.items():  # a training-only module keeps the freshly built agent's initialization
            if k.startswith(agent.left_out_of_export):
                state.setdefault(k, v)
    load_weights(agent, state, path, config)
    return agent.eval(), config, int(ckpt["step"])


def check_dims(path, config: dict):
    """The agents' sizes a config records (what envs and datasets are checked against) are its networks'."""
    spec = Spec(**config["spec"])
    have = (len(config["agents"]), max(config["obs_dims"]), max(config["action_dims"]))
    if have != (spec.num_agents, spec.obs_dim, spec.action_dim):
        raise ValueError(f"{path}: its config says {have[0]} agents with obs_dims {config['obs_dims']} and action_dims "
                         f"{config['action_dims']}, its networks are for {spec.num_agents} agents of obs {spec.obs_dim} "
                         f"and action {spec.action_dim}; the file was edited or is from another version")


def load_weights(agent, state: dict, path, config: dict):
    """``agent.load_state_dict(state)``; weights of another shape or set are one line naming the file."""
    try:
        agent.load_state_dict(state)
    except RuntimeError as exc:
        detail = str(exc).strip().splitlines()
        raise ValueError(f"{path}: the weights do not fit a {config['algo']} agent of its config "
                         f"({detail[1].strip() if len(detail) > 1 else detail[0][:120]})") from None


def export_checkpoint(run_or_file, out, dtype=torch.float16, overwrite: bool = False) -> Path:
    """Write the acting networks of a checkpoint (no targets, values or critics, no optimizer) in ``dtype``:
    never over a training checkpoint, and over an existing file or into a run folder only if ``overwrite``."""
    check_export_path(run_or_file, out, overwrite)
    ckpt = read_checkpoint(run_or_file)
    agent, _, step = load_agent(run_or_file)
    left_out = agent.left_out_of_export
    weights = {k: v.to(dtype) if v.is_floating_point() else v for k, v in ckpt["agent"].items() if not k.startswith(left_out)}
    with atomic_path(out) as tmp:
        torch.save({"format": EXPORT_FORMAT, "step": step, "config": ckpt["config"], "agent": weights}, tmp)
    return Path(out)


def check_export_path(run, out, overwrite: bool):
    """An export replaces no training checkpoint (a run that could no longer resume), and, unless
    ``overwrite``, neither an existing file nor writes into a run folder (where the trainer's files are)."""
    target = Path(out).expanduser().resolve()
    if target == checkpoint_path(run).resolve() or (target.name == CHECKPOINT and is_run_folder(target.parent)):
        raise ValueError(f"{out} is a run's training checkpoint: the export would replace it and the run could no "
                         "longer resume; write the export outside the run folder (e.g. exports/NAME.pt)")
    if overwrite:
        return
    folder = next((p for p in target.parents if is_run_folder(p)), None)
    if folder is not None:
        raise ValueError(f"{out} is inside the run folder {folder}; write the export outside it (e.g. exports/NAME.pt), "
                         "or pass --overwrite to write there")
    if target.exists():
        raise ValueError(f"{out} exists; give another file name, or pass --overwrite to replace it")
