"""Locomotion dataset generation: OGBench's recipes, run as resumable chunks of episodes on worker processes.

Recipes (OGBench's ``generate_locomaze.py`` / ``generate_antsoccer.py``):

- ``navigate``: start in a random free cell; the oracle drives to a random junction ("vertex") cell and a
  new goal is drawn each time one is reached; Gaussian action noise.
- ``stitch``: short episodes toward a goal exactly ``STITCH_DISTANCE`` BFS cells from the start, no resampling.
- ``explore``: a random unit direction, redrawn every ``EXPLORE_INTERVAL`` steps, heavy noise (1.0).
- soccer ``navigate``: walk to the ball, then dribble it to a goal that is redrawn on arrival (stuck for
  150 steps -> walk to a random cell first); soccer ``stitch``: each episode only walks or only dribbles.

Determinism: episode ``k`` of a split draws every random number (numpy's global RNG, which ogbench uses for
start/goal noise and teleports; the gymnasium env RNG; the action-space RNG; our own noise) from
``mango_core.seeds.stream(seed, split, k)`` (``EpisodeRandomness``), so its content does not depend on the
worker, the chunking or the order.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from mango_core.hdf5 import merge_parts, package_versions
from mango_core.jobs import Job, check_other_parts, run_jobs
from mango_core.paths import split_path
from mango_core.seeds import stream

from . import tasks
from .dataset_files import FORMAT, default_path, find_file, load_dataset
from .expert import load_expert
from .navigation import subgoal_direction, subgoal_target, unit
from .ogbench_seeding import ResetSeeds, seeded_reset
from .oracle import controller_for, dribbler_checkpoint, expert_checkpoint

STITCH_DISTANCE = 4  # BFS cells from start to goal in 'stitch'
EXPLORE_INTERVAL = 10  # steps between direction changes in 'explore'
SMALL_EPISODES = 100  # the quickstart dataset made on first use
CHUNK_STEPS = 20_000  # about this many steps per part file: short enough to lose little on interrupt

# (episodes, steps per episode, action noise) of the full-size datasets.
_OGBENCH_SIZES = {
    ("antmaze", "navigate"): (1000, 1001, 0.2),
    ("antmaze", "stitch"): (5000, 201, 0.2),
    ("antmaze", "explore"): (10000, 501, 1.0),
    ("pointmaze", "navigate"): (1000, 1001, 0.5),  # OGBench's pointmaze datasets use noise 0.5
    ("antsoccer", "navigate"): (1000, 1001, 0.2),
    ("antsoccer", "stitch"): (5000, 201, 0.2),
}
_OVERRIDES = {  # maze-specific counts OGBench uses
    "antmaze-giant-navigate-v0": (500, 2001, 0.2),
    "pointmaze-giant-navigate-v0": (500, 2001, 0.5),
    "antsoccer-medium-navigate-v0": (4000, 1001, 0.2),
    "antsoccer-medium-stitch-v0": (8000, 501, 0.2),
}


def recipe(name: str) -> dict:
    """Full-size settings of a task's dataset: recipe, episodes, steps, noise."""
    fam, _, kind = tasks.parse(name)
    episodes, steps, noise = _OVERRIDES.get(name) or _OGBENCH_SIZES[(fam, kind)]
    return {"recipe": kind, "episodes": episodes, "steps": steps, "noise": noise}


# ------------------------------------------------------------------------------------------ controllers


def sha256_of(path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def controller_info(family: str, expert=None, dribbler=None) -> dict:
    """What drives the robot, recorded in the file: controller name, checkpoint paths and sha256s."""
    if family == "pointmaze":
        return {"controller": "mango_loco.oracle.point_controller", "expert_path": "", "expert_sha256": ""}
    try:
        path = expert_checkpoint(expert)
    except ImportError as exc:
        raise ValueError(f"the ant expert package mango_loco.expert is unavailable ({exc})") from None
    if not path.is_file():
        raise FileNotFoundError(
            f"{path}: no ant expert checkpoint; train one with `mango expert train` or pass --expert PATH"
        )
    from .expert.policy import load_actor  # torch (10-13 s, loaded 2-core machine): the ant families' checkpoints only

    load_expert(path)  # an unreadable file is refused here, not by every worker after the parts folder is made
    info = {"controller": "mango_loco.expert.load_expert", "expert_path": str(path), "expert_sha256": sha256_of(path)}
    if family == "antsoccer":
        drib = dribbler_checkpoint(dribbler)
        if drib is not None and not drib.is_file():
            raise FileNotFoundError(f"{drib}: no dribbler checkpoint; train one with "
                                    "`mango expert train --task dribble` or leave --dribbler out")
        if drib is not None:
            load_actor(drib)
        info["controller"] += " + mango_loco.expert.soccer_controller.DribbleController"
        info["dribbler_path"] = "" if drib is None else str(drib)
        info["dribbler_sha256"] = "" if drib is None else sha256_of(drib)
    return info


# --------------------------------------------------------------------------------------------- episodes


class Guide:
    """Directions from ogbench's BFS oracle, memoized per (cell, goal cell): the BFS is a pure function of
    the two cells and would otherwise cost more than the physics step."""

    def __init__(self, maze):
        self.maze = maze
        self._subgoals: dict = {}
        self.free_cells = [tuple(int(v) for v in c) for c in np.argwhere(maze.maze_map == 0)]
        self.vertex_cells = [c for c in self.free_cells if not self._hallway(c)]

    def _hallway(self, c) -> bool:
        # A straight corridor cell (walls on both sides, open ahead and behind); goals avoid them, as in OGBench.
        m, (i, j) = self.maze.maze_map, c
        vertical = m[i - 1, j] == 0 and m[i + 1, j] == 0 and m[i, j - 1] == 1 and m[i, j + 1] == 1
        horizontal = m[i, j - 1] == 0 and m[i, j + 1] == 0 and m[i - 1, j] == 1 and m[i + 1, j] == 1
        return bool(vertical or horizontal)

    def subgoal(self, xy, goal_xy) -> np.ndarray:
        key = (self.maze.xy_to_ij(xy), self.maze.xy_to_ij(goal_xy))
        if key not in self._subgoals:
            self._subgoals[key] = np.asarray(self.maze.get_oracle_subgoal(xy, goal_xy)[0], dtype=np.float64)
        return self._subgoals[key]

    def target(self, xy, goal_xy) -> np.ndarray:
        """The point to head for: the next BFS cell's centre, or the goal itself once in its cell."""
        return subgoal_target(self.maze, xy, goal_xy, self.subgoal)

    def direction(self, xy, goal_xy) -> np.ndarray:
        return subgoal_direction(self.maze, xy, goal_xy, self.subgoal)

    def cells_at_distance(self, start_ij, distance: int) -> list:
        """Free cells exactly ``distance`` BFS steps from ``start_ij`` (ogbench's BFS map, run from the start)."""
        xy = self.maze.ij_to_xy(start_ij)
        bfs = self.maze.get_oracle_subgoal(xy, xy)[1]
        return [tuple(int(v) for v in c) for c in np.argwhere(bfs == distance)]


@dataclass(frozen=True)
class EpisodeRandomness:
    """Everything random in one episode: the seeds of ogbench's reset and the generator of our own draws."""

    reset: ResetSeeds
    rng: np.random.Generator  # start and goal cells, action noise, explore directions, redrawn goals


def episode_randomness(seed: int, split: str, episode: int) -> EpisodeRandomness:
    """Episode ``episode`` of ``split``, all from one SeedSequence (three words for ogbench, a child for us)."""
    ss = stream(seed, split, episode)
    words = ss.generate_state(3)
    reset = ResetSeeds(global_numpy=int(words[0]), action_space=int(words[2]), env=int(words[1]))
    return EpisodeRandomness(reset, np.random.default_rng(ss.spawn(1)[0]))


class _Recorder:
    def __init__(self, steps: int, obs_dim: int, act_dim: int, nq: int, nv: int):
        self.obs = np.empty((steps, obs_dim), np.float32)
        self.act = np.empty((steps, act_dim), np.float32)
        self.qpos = np.empty((steps, nq), np.float32)
        self.qvel = np.empty((steps, nv), np.float32)
        self.success = np.zeros(steps, np.uint8)
        self.goal = np.zeros((steps, 2), np.float32)
        self.direction = np.zeros((steps, 2), np.float32)

    def arrays(self) -> dict:
        term = np.zeros(len(self.obs), np.uint8)
        term[-1] = 1
        return {"observations": self.obs, "actions": self.act, "terminals": term, "qpos": self.qpos,
                "qvel": self.qvel, "infos/success": self.success, "infos/goal_xy": self.goal,
                "infos/direction": self.direction}


def maze_episode(env, guide: Guide, controller, kind: str, steps: int, noise: float, draws: EpisodeRandomness) -> dict:
    """One antmaze/pointmaze episode of recipe ``kind``; arrays of ``steps`` rows."""
    rng = draws.rng
    start = guide.free_cells[rng.integers(len(guide.free_cells))]
    if kind == "stitch":
        candidates = guide.cells_at_distance(start, STITCH_DISTANCE)
        goal = candidates[rng.integers(len(candidates))] if candidates else start
    else:
        goal = guide.vertex_cells[rng.integers(len(guide.vertex_cells))]
    ob, _ = seeded_reset(env, draws.reset, options={"task_info": {"init_ij": start, "goal_ij": goal}})
    model = env.model
    rec = _Recorder(steps, len(ob), model.nu, model.nq, model.nv)
    direction = None
    for t in range(steps):
        xy = env.get_xy()
        if kind == "explore":
            if t % EXPLORE_INTERVAL == 0:
                direction = unit(rng.standard_normal(2))
        else:
            direction = guide.direction(xy, env.cur_goal_xy)
        action = np.asarray(controller(ob, direction), dtype=np.float64)
        action = np.clip(action + rng.normal(0.0, noise, action.shape), -1.0, 1.0)
        rec.obs[t], rec.act[t], rec.goal[t], rec.direction[t] = ob, action, env.cur_goal_xy, direction
        rec.qpos[t], rec.qvel[t] = env.data.qpos, env.data.qvel
        ob, _, _, _, info = env.step(action)
        rec.success[t] = info["success"] > 0
        if kind == "navigate" and info["success"]:
            env.set_goal(goal_ij=guide.vertex_cells[rng.integers(len(guide.vertex_cells))])
    return rec.arrays()


def soccer_episode(env, guide: Guide, controllers, kind: str, steps: int, noise: float,
                   draws: EpisodeRandomness) -> dict:
    """One antsoccer episode: 'navigate' walks to the ball and dribbles it to redrawn goals; 'stitch' only
    walks to the goal or only dribbles (the ball then starts at the ant's cell)."""
    rng = draws.rng
    walk, dribble = controllers
    arena = env.unwrapped._maze_type == "arena"
    cells = guide.free_cells
    a, b, g = rng.choice(len(cells), 3, replace=False)
    mode = "both" if kind == "navigate" else ("walk" if rng.integers(2) == 0 else "dribble")
    ball_start = cells[a] if mode == "dribble" else cells[b]
    info = {"agent_init_ij": cells[a], "ball_init_ij": ball_start, "goal_ij": cells[g]}
    ob, _ = seeded_reset(env, draws.reset, options={"task_info": info})
    model = env.model
    rec = _Recorder(steps, len(ob), model.nu, model.nq, model.nv)
    detour = None  # a random cell to walk to after being stuck, as OGBench does
    for t in range(steps):
        agent_xy, ball_xy = (np.asarray(v, dtype=np.float64) for v in env.get_agent_ball_xy())
        goal_xy = np.asarray(env.cur_goal_xy, dtype=np.float64)
        if detour is not None:
            direction = guide.direction(agent_xy, detour) if not arena else unit(detour - agent_xy)
            action = walk(ob, direction)
        elif mode == "walk" or (mode == "both" and np.linalg.norm(agent_xy - ball_xy) > 2.0):
            target = ball_xy if mode == "both" else goal_xy
            direction = unit(target - agent_xy) if arena else guide.direction(agent_xy, target)
            action = walk(ob, direction)
        else:  # the dribble planner picks the ball's next cell itself (ogbench's oracle from the ball)
            direction = dribble.direction(ob, goal_xy)
            action = dribble.act(ob, goal_xy)
        action = np.clip(np.asarray(action, dtype=np.float64) + rng.normal(0.0, noise, 8), -1.0, 1.0)
        rec.obs[t], rec.act[t], rec.goal[t], rec.direction[t] = ob, action, goal_xy, direction
        rec.qpos[t], rec.qvel[t] = env.data.qpos, env.data.qvel
        ob, _, _, _, step_info = env.step(action)
        rec.success[t] = step_info["success"] > 0
        if detour is not None and np.linalg.norm(detour - ob[:2]) <= 0.5:
            detour = None
        if kind == "navigate":
            if step_info["success"]:
                env.set_goal(goal_ij=cells[rng.integers(len(cells))])
            recent = rec.obs[max(0, t - 149):t + 1, :2]
            if t > 150 and detour is None and np.linalg.norm(recent - ob[:2], axis=1).max() <= 2.0:
                detour = np.asarray(env.ij_to_xy(cells[rng.integers(len(cells))]), dtype=np.float64)
    return rec.arrays()


# -------------------------------------------------------------------------------------- chunk workers

_WORKER_STATE: dict = {}


def _worker_env(name: str, expert, dribbler=None):
    """One env + controller per process, reused across chunks (building them costs ~1 s)."""
    key = (name, str(expert), str(dribbler))
    if key not in _WORKER_STATE:
        env = tasks.make_ogbench(tasks.ogbench_env_id(name), terminate_at_goal=False).unwrapped
        fam = tasks.family(name)
        _WORKER_STATE[key] = (env, Guide(env), controller_for(fam, expert, maze=env, dribbler=dribbler))
    return _WORKER_STATE[key]


def generate_chunk(report, name: str, split: str, first: int, last: int, steps: int, noise: float, seed: int,
                   expert=None, dribbler=None) -> tuple[dict, dict]:
    """Episodes ``first..last-1`` of a split as one block of arrays (a job of ``mango_core.jobs.run_jobs``)."""
    env, guide, controller = _worker_env(name, expert, dribbler)
    _, _, kind = tasks.parse(name)
    episode_fn = soccer_episode if tasks.family(name) == "antsoccer" else maze_episode
    blocks = []
    for k in range(first, last):
        blocks.append(episode_fn(env, guide, controller, kind, steps, noise, episode_randomness(seed, split, k)))
        report(steps)
    arrays = {key: np.concatenate([b[key] for b in blocks]) for key in blocks[0]}
    arrays["episode_ends"] = np.arange(1, last - first + 1, dtype=np.int64) * steps - 1
    arrays["episode_ids"] = np.arange(first, last, dtype=np.int64)
    return arrays, {}


# ----------------------------------------------------------------------------------------------- driver


def _versions() -> dict:
    return package_versions("mangobench", "ogbench", "mujoco", "gymnasium", "numpy", "h5py", "torch")


def plan_jobs(split: str, episodes: int, steps: int, chunk_episodes: int, **kwargs):
    jobs = []
    for first in range(0, episodes, chunk_episodes):
        last = min(first + chunk_episodes, episodes)
        kw = dict(split=split, first=first, last=last, steps=steps, **kwargs)
        jobs.append(Job(f"{split}-{first:06d}-{last:06d}", kw, size=(last - first) * steps))
    return jobs


def generate(name: str, episodes=None, steps=None, noise=None, seed: int = 0, workers: int = 1, out=None,
             val_episodes=None, chunk_episodes=None, expert=None, dribbler=None, progress: bool = True,
             small_default=False, keep_parts: bool = False) -> dict:
    """Generate a task's train (and ``-val``) dataset files; defaults reproduce OGBench's full-size ones.

    Returns ``{"paths": [...], "steps": total steps, "wall_s", "steps_per_s", "reused_parts"}``. An
    interrupted call leaves its finished parts in ``<out>.parts-<hash>/``; the same call again resumes.
    """
    fam, maze_name, kind = tasks.parse(name)
    episodes, steps, noise, val_episodes = _sizes(name, episodes, steps, noise, val_episodes, workers)
    chunk_episodes = int(chunk_episodes or max(1, CHUNK_STEPS // steps))
    out = Path(out).expanduser() if out is not None else default_path(name)
    if out.suffix not in (".hdf5", ".h5"):
        raise ValueError(f"--out {out}: the dataset file name must end in .hdf5")
    ctrl = controller_info(fam, expert, dribbler)
    config = {"format": FORMAT, "name": name, "steps": steps, "noise": noise, "seed": seed,
              "chunk_episodes": chunk_episodes, "expert_sha256": ctrl["expert_sha256"],
              "dribbler_sha256": ctrl.get("dribbler_sha256", "")}
    digest = hashlib.sha256(json.dumps(config, sort_keys=True).encode()).hexdigest()[:10]
    parts_dir = out.with_name(f"{out.name}.parts-{digest}")

    common = dict(name=name, noise=noise, seed=seed, expert=ctrl["expert_path"] or None,
                  dribbler=ctrl.get("dribbler_path") or None)
    splits = [("train", episodes)] + ([("val", val_episodes)] if val_episodes else [])
    jobs = [j for split, n in splits for j in plan_jobs(split, n, steps, chunk_episodes, **common)]
    check_other_parts(out, parts_dir)
    result = _run_parts(jobs, parts_dir, workers, name, progress)
    created = time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())
    paths = []
    for split, n in splits:
        parts = [p for j, p in zip(jobs, result["parts"]) if j.kwargs["split"] == split]
        attrs = {
            "format": FORMAT, "name": name, "family": fam, "maze": maze_name, "recipe": kind, "split": split,
            "num_episodes": n, "num_steps": n * steps, "num_transitions": n * (steps - 1),
            "max_episode_steps": steps, "noise": noise, "seed": seed, "generator": "mango_loco.datagen",
            "stitch_distance": STITCH_DISTANCE if kind == "stitch" else 0,
            "explore_interval": EXPLORE_INTERVAL if kind == "explore" else 0,
            "small_default": bool(small_default), "created_utc": created, "versions": _versions(),
            "command": " ".join(sys.argv), **ctrl,
        }
        paths.append(merge_parts(parts, split_path(out, split), attrs, offset_keys={"episode_ends": "terminals"}))
    if not val_episodes:  # a -val file left from an earlier run would no longer match this train file
        split_path(out, "val").unlink(missing_ok=True)
    if not keep_parts:
        shutil.rmtree(parts_dir, ignore_errors=True)
    total = sum(n for _, n in splits) * steps
    return {"paths": paths, "steps": total, "steps_run": result["size_run"], "wall_s": result["wall_s"],
            "reused_parts": result["reused"], "steps_per_s": result["size_run"] / max(result["wall_s"], 1e-9)}


def _sizes(name, episodes, steps, noise, val_episodes, workers) -> tuple[int, int, float, int]:
    """(episodes, steps, noise, val_episodes): the given ones, checked, and OGBench's recipe for the rest."""
    full = recipe(name)
    episodes = full["episodes"] if episodes is None else int(episodes)
    steps = full["steps"] if steps is None else int(steps)
    noise = full["noise"] if noise is None else float(noise)
    val_episodes = episodes // 10 if val_episodes is None else int(val_episodes)
    for flag, value, low in (("--episodes", episodes, 1), ("--steps", steps, 2), ("--workers", workers, 1),
                             ("--val-episodes", val_episodes, 0)):
        if value < low:
            raise ValueError(f"{flag} must be >= {low}, got {value}")
    if not (0.0 <= noise < 10.0):
        raise ValueError(f"--noise must be in [0, 10), got {noise}")
    return episodes, steps, noise, val_episodes


def _run_parts(jobs, parts_dir: Path, workers: int, name: str, progress: bool) -> dict:
    """``run_jobs`` over the generation's jobs; a stopped run keeps its finished parts (the same command
    resumes from them) or, with none, leaves no folder behind."""
    try:
        return run_jobs(generate_chunk, jobs, parts_dir, workers=workers, desc=f"datagen {name}", progress=progress)
    except BaseException as exc:
        done = len([p for p in parts_dir.glob("*.hdf5") if ".tmp-" not in p.name]) if parts_dir.is_dir() else 0
        kept = f"{done}/{len(jobs)} finished parts kept in {parts_dir}, the same command resumes from them"
        if not done:
            shutil.rmtree(parts_dir, ignore_errors=True)
        if isinstance(exc, KeyboardInterrupt):  # Ctrl-C: the CLI's one line says what was kept
            raise KeyboardInterrupt(kept if done else "nothing finished yet, nothing kept") from None
        if done:
            print(f"datagen {name}: stopped; {kept}", file=sys.stderr)
        raise


def load_or_generate(name: str, agent_conf: str, split: str = "train"):
    """``load_dataset(name, agent_conf, split)``, first generating the quickstart dataset (``generate_small``)
    when the task has no dataset yet."""
    try:
        find_file(name, split)
    except FileNotFoundError:
        generate_small(name)
    return load_dataset(name, agent_conf, split)


def generate_small(name: str, workers: int | None = None) -> Path:
    """The quickstart dataset of a task at its default path (``SMALL_EPISODES`` episodes, 10% validation)."""
    print(f"{name}: no dataset yet; generating the {SMALL_EPISODES}-episode quickstart dataset at "
          f"{default_path(name)} (run `mango datagen {name}` for the full one)", file=sys.stderr)
    workers = min(2, os.cpu_count() or 1) if workers is None else workers
    return generate(name, episodes=SMALL_EPISODES, workers=workers, small_default=True)["paths"][0]

