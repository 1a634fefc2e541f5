"""Manipulation datasets from the scripted experts: ``mango datagen lift-barrier|place-food``.

Episodes are *attempts* numbered 0, 1, 2, ... within a split's random stream; attempt ``k`` is reset
with seed ``mango_core.seeds.episode_seed(seed, split, k)`` and runs the noisy expert until its script
ends (at most 500 steps). Failed attempts are dropped (unless ``keep_failed``) and more attempts are planned until the
split has its episodes; the expert's success rate before filtering is stored in the file. Jobs of a few
attempts each run in worker processes and write part files (``mango_core.jobs.run_jobs``); a rerun of
the same command resumes from the finished parts, and the parts are merged, in attempt order, atomically.
"""

from __future__ import annotations

import hashlib
import json
import shutil
import sys
import time
from pathlib import Path

import numpy as np

from mango_core.hdf5 import package_versions, read_h5
from mango_core.jobs import Job, check_other_parts, run_jobs
from mango_core.paths import split_path, task_file
from mango_core.process_setup import quiet_third_party_logs
from mango_core.seeds import episode_seed

from .dataset_files import FORMAT, STEP_KEYS, read_episodes, write_episodes
from .tasks import task_spec

# .env and .expert import robosuite (4.6-5.6 s, measured on a loaded 2-core machine): a spawned worker imports
# this module and must quiet robosuite's logs first (see _env); .light_meshes imports mujoco, which reads
# MUJOCO_GL when first imported, and the parent process only needs its digest()

DEFAULT_NOISE = 0.1  # std of the Gaussian noise on the joint-delta actions (action units)
DEFAULT_JITTER = 3  # up to this many extra dwell steps per arm and stage
CHUNK_ATTEMPTS = 5

_ENVS = {}


def _env(name):
    if name not in _ENVS:  # one env per worker process: building the model takes ~10 s
        quiet_third_party_logs()  # a spawned worker starts without its parent's logging set-up; before robosuite
        from .env import make_env

        _ENVS[name] = make_env(name, goals=False)
    return _ENVS[name]


def run_episode(env, seed, noise, jitter, report=None):
    """One noisy expert episode from ``seed``: (step arrays, success)."""
    from .expert import make_expert

    obs, infos = env.reset(seed=seed, options={"goals": False})
    expert = make_expert(env, seed=seed, noise=noise, jitter=jitter)
    rows = {k: [] for k in ("img0", "img1", "pro0", "pro1", "act0", "act1", "qpos", "qvel", "stages", "holds")}
    holds = [False] * len(env.goal_names)
    success, after_done = False, 0
    for t in range(env.max_episode_steps):
        actions = expert.act()
        rows["img0"].append(obs["agent_0"])
        rows["img1"].append(obs["agent_1"])
        rows["pro0"].append(env.proprioception(0))
        rows["pro1"].append(env.proprioception(1))
        rows["act0"].append(actions["agent_0"])
        rows["act1"].append(actions["agent_1"])
        rows["qpos"].append(env.data.qpos.copy())
        rows["qvel"].append(env.data.qvel.copy())
        rows["stages"].append(env.stage)
        rows["holds"].append(holds)
        obs, _, terms, truncs, infos = env.step(actions)
        holds = infos["agent_0"]["holds"]
        success = bool(infos["agent_0"]["success"])
        if report is not None:
            report(1)
        if expert.done:
            after_done += 1
        if terms["agent_0"] or truncs["agent_0"] or after_done > 5:
            break
    n = len(rows["stages"])
    ep = {
        "images/agent_0": np.stack(rows["img0"]), "images/agent_1": np.stack(rows["img1"]),
        "proprio/agent_0": np.array(rows["pro0"], np.float32), "proprio/agent_1": np.array(rows["pro1"], np.float32),
        "actions/agent_0": np.array(rows["act0"], np.float32), "actions/agent_1": np.array(rows["act1"], np.float32),
        "qpos": np.array(rows["qpos"]), "qvel": np.array(rows["qvel"]),
        "stages": np.array(rows["stages"], np.int8), "holds": np.array(rows["holds"], np.uint8),
        "terminals": np.zeros(n, np.uint8),
    }
    ep["terminals"][-1] = 1
    return ep, success


def generate_chunk(report, name, split, first, last, seed, noise, jitter, keep_failed):
    """Attempts ``first..last-1`` of a split (a ``run_jobs`` job); only successful ones unless ``keep_failed``."""
    env = _env(name)
    kept, successes = [], 0
    for attempt in range(first, last):
        s = episode_seed(seed, split, attempt)
        ep, ok = run_episode(env, s, noise, jitter)
        report(1)  # the bar counts attempts: an expert episode's length is not known before it ends
        successes += ok
        if ok or keep_failed:
            ep.update(seed=s, attempt=attempt, success=ok)
            kept.append(ep)
    arrays = _stack(kept, env)
    arrays["episode_success"] = np.array([e["success"] for e in kept], np.uint8)
    return arrays, {"attempts": last - first, "successes": successes}


def _stack(episodes, env):
    if not episodes:  # an all-failure part: zero rows with the right trailing shapes
        shapes = {"images/agent_0": (0, env.image_size, env.image_size, 3), "images/agent_1": (0, env.image_size, env.image_size, 3)}
        out = {}
        for k in STEP_KEYS:
            if k.startswith("images/"):
                out[k] = np.zeros(shapes[k], np.uint8)
            elif k.startswith("proprio/"):
                out[k] = np.zeros((0, 23), np.float32)
            elif k.startswith("actions/"):
                out[k] = np.zeros((0, 8), np.float32)
            elif k == "qpos":
                out[k] = np.zeros((0, env.model.nq))
            elif k == "qvel":
                out[k] = np.zeros((0, env.model.nv))
            elif k == "holds":
                out[k] = np.zeros((0, len(env.goal_names)), np.uint8)
            else:
                out[k] = np.zeros(0, np.int8 if k == "stages" else np.uint8)
        out["episode_ends"] = np.zeros(0, np.int64)
        out["episode_seeds"] = np.zeros(0, np.int64)
        out["episode_attempts"] = np.zeros(0, np.int64)
        return out
    out = {k: np.concatenate([e[k] for e in episodes]) for k in STEP_KEYS}
    out["episode_ends"] = np.cumsum([len(e["terminals"]) for e in episodes]) - 1
    out["episode_seeds"] = np.array([e["seed"] for e in episodes], np.int64)
    out["episode_attempts"] = np.array([e["attempt"] for e in episodes], np.int64)
    return out


def _versions() -> dict:
    return package_versions("mangobench", "robosuite", "mujoco", "numpy", "h5py")


def generate(name, episodes=150, workers=2, out=None, seed=0, noise=DEFAULT_NOISE, jitter=DEFAULT_JITTER,
             keep_failed=False, val_episodes=None, chunk_attempts=CHUNK_ATTEMPTS, progress=True, keep_parts=False):
    """Generate a manipulation task's train (and ``-val``) files; returns a summary dict with ``paths``.

    Expert attempts run as resumable part files in ``OUT.parts-<config digest>``, more attempts are planned
    until every split has enough successful episodes, and each split is then merged into its file."""
    from .light_meshes import digest

    val_episodes = max(1, episodes // 10) if val_episodes is None else int(val_episodes)
    out = _check_request(name, episodes, workers, val_episodes, noise, out)
    spec = task_spec(name)
    config = {"format": FORMAT, "name": name, "seed": seed, "noise": noise, "jitter": jitter, "keep_failed": keep_failed,
              "chunk": chunk_attempts, "expert_version": spec.expert_version, "light_meshes": digest(),
              "max_episode_steps": spec.horizon}
    digest = hashlib.sha256(json.dumps(config, sort_keys=True).encode()).hexdigest()[:10]
    parts_dir = out.with_name(f"{out.name}.parts-{digest}")
    check_other_parts(out, parts_dir)
    want = {"train": episodes, "val": val_episodes}
    common = dict(name=name, seed=seed, noise=noise, jitter=jitter, keep_failed=keep_failed)
    jobs, wall, reused = _run_attempts(name, want, common, parts_dir, chunk_attempts, workers, progress)
    paths, summary = [], {}
    created = time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())
    for split, n in want.items():
        if n == 0:
            continue
        path = out if split == "train" else split_path(out, "val")
        summary[split] = _merge_split(path, split, n, [j for j in jobs if j.kwargs["split"] == split], parts_dir,
                                      {**config, "created_utc": created})
        paths.append(path)
    if not val_episodes:
        split_path(out, "val").unlink(missing_ok=True)
    if not keep_parts:
        shutil.rmtree(parts_dir, ignore_errors=True)
    return {"paths": paths, "wall_s": wall, "reused_parts": reused, "splits": summary}


def _check_request(name, episodes, workers, val_episodes, noise, out) -> Path:
    """The output path, once the task and numbers are valid."""
    task_spec(name)  # an unknown task: the registry's one-line error
    for flag, value, low in (("--episodes", episodes, 1), ("--workers", workers, 1), ("--val-episodes", val_episodes, 0)):
        if value < low:
            raise ValueError(f"{flag} must be >= {low}, got {value}")
    if not 0.0 <= noise < 1.0:
        raise ValueError(f"--noise must be in [0, 1) for the manipulation experts, got {noise}")
    out = Path(out).expanduser() if out is not None else task_file(name)
    if out.suffix not in (".hdf5", ".h5"):
        raise ValueError(f"--out {out}: the dataset file name must end in .hdf5")
    return out


def _run_attempts(name, want, common, parts_dir, chunk_attempts, workers, progress):
    """Run expert attempts in chunks until every split has ``want[split]`` successes (at most 8 rounds,
    each planning 1.3x the shortfall); returns (all jobs, wall seconds, reused parts)."""
    planned = {s: 0 for s in want}
    jobs, wall, reused = [], 0.0, 0
    for _round in range(8):
        new = []
        for split, n in want.items():
            missing = n - _count(jobs, parts_dir, split, read_h5)
            if missing <= 0:
                continue
            extra = missing if _round == 0 else int(np.ceil(missing * 1.3)) + 1
            for first in range(planned[split], planned[split] + extra, chunk_attempts):
                last = min(first + chunk_attempts, planned[split] + extra)
                new.append(Job(f"{split}-{first:06d}-{last:06d}", dict(split=split, first=first, last=last, **common),
                               size=last - first))
            planned[split] += extra
        if not new:
            break
        jobs += new
        result = run_jobs(generate_chunk, new, parts_dir, workers=workers, desc=f"datagen {name}", unit="attempt",
                          progress=progress)
        wall += result["wall_s"]
        reused += result["reused"]
    return jobs, wall, reused


def _merge_split(path, split, n, jobs, parts_dir, config) -> dict:
    """Write the first ``n`` successful episodes of a split's part files to ``path``; returns its summary."""
    episodes_kept, attempts, successes = [], 0, 0
    for job in jobs:
        eps, attrs = read_episodes(parts_dir / f"{job.id}.hdf5")
        attempts += int(attrs["attempts"])
        successes += int(attrs["successes"])
        episodes_kept += eps
    if len(episodes_kept) < n:
        raise RuntimeError(f"{config['name']}: only {len(episodes_kept)} of {n} {split} episodes succeeded in "
                           f"{attempts} attempts")
    episodes_kept = episodes_kept[:n]
    rate = successes / max(attempts, 1)
    attrs = {"format": config["format"], "name": config["name"], "split": split, "num_episodes": n,
             "num_steps": int(sum(len(e["terminals"]) for e in episodes_kept)), "seed": config["seed"],
             "noise": config["noise"], "jitter": config["jitter"], "keep_failed": config["keep_failed"],
             "attempts": attempts, "successes": successes, "expert_success_rate": rate,
             "max_episode_steps": config["max_episode_steps"], "generator": "mango_manip.datagen",
             "expert_version": config["expert_version"], "versions": _versions(),
             "created_utc": config["created_utc"], "command": " ".join(sys.argv)}
    write_episodes(path, episodes_kept, attrs)
    return {"episodes": n, "attempts": attempts, "successes": successes, "expert_success_rate": rate,
            "steps": attrs["num_steps"]}


def _count(jobs, parts_dir, split, read_h5):
    n = 0
    for j in jobs:
        if j.kwargs["split"] == split:
            arrays, _ = read_h5(parts_dir / f"{j.id}.hdf5", keys=["episode_ends"])
            n += len(arrays["episode_ends"])
    return n


def add_arguments(parser):
    """The manip-only flags, for a parser of its own (``mango datagen`` adds them to its shared one)."""
    parser.add_argument("--jitter", type=int, default=DEFAULT_JITTER, help="manip: max extra dwell steps per stage")
    parser.add_argument("--keep-failed", action="store_true", help="manip: keep failed expert episodes too")


def run_cli(args) -> int:
    """``mango datagen lift-barrier|place-food`` (dispatched from mangobench/commands/datagen.py)."""
    noise = DEFAULT_NOISE if getattr(args, "noise", None) is None else args.noise
    episodes = 150 if getattr(args, "episodes", None) is None else args.episodes
    r = generate(args.name, episodes=episodes, workers=getattr(args, "workers", 2) or 2, out=args.out,
                 seed=args.seed, noise=noise, jitter=getattr(args, "jitter", DEFAULT_JITTER),
                 keep_failed=getattr(args, "keep_failed", False), val_episodes=getattr(args, "val_episodes", None),
                 chunk_attempts=getattr(args, "chunk_episodes", None) or CHUNK_ATTEMPTS,
                 progress=not getattr(args, "no_progress", False))
    for split, s in r["splits"].items():
        print(f"{args.name} {split}: {s['episodes']} episode{'s' * (s['episodes'] != 1)}, {s['steps']} steps; "
              f"expert success before filtering "
              f"{s['successes']}/{s['attempts']} = {100 * s['expert_success_rate']:.1f}%")
    print(f"wall time {r['wall_s']:.1f} s on {args.workers} worker(s)" + (f", {r['reused_parts']} parts reused" if r["reused_parts"] else ""))
    for p in r["paths"]:
        print(f"  {p}")
    return 0
