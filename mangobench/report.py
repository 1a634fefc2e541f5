"""Result reports: run folders and ``run_goals.py`` outputs -> the paper's tables and plots (``mango report``).

An entry is one evaluation: a run folder (its ``config.json``, ``results.json`` and the ``run_goals.py``
JSON inside it with the most episodes, else its final evaluation) or a ``run_goals.py`` JSON file (a scripted
policy, or a run's evaluation written elsewhere); a sweep folder (``mango sweep``, its ``sweep.json``) gives
one entry per finished cell. Entries are grouped by everything but the seed: task, agent_conf, method, budget
(steps x batch), machine, evaluation episodes' length, code version (recorded by ``mango sweep``) and every
other setting of the run's config; a group's runs (seeds) are averaged, never two budgets, machines or code
versions, and the report lists what each group combined (and which sweep cells it left out).

  * Table 7's shape (manipulation): per task, per method, per-goal and whole-task success and training time,
    with each time as a percentage of DP's on the same task and machine;
  * Table 8's shape (locomotion): per dataset and agent_conf, mean success over the five goals, mean ± std
    over seeds, values >= 95% of the row's best in bold;
  * seed statistics (``mangobench.report_stats``): per group mean ± std, the IQM, and 95 % stratified-bootstrap
    confidence intervals of the mean and the IQM (the goals are the strata); per method, the same over
    every dataset of the report where it has several;
  * markdown (``report.md``), CSV (``table7.csv``, ``table8.csv``, ``stats.csv``) and PNG plots: per-goal
    success bars per task and method with 95 % CI whiskers, learning curves (``eval.csv`` and the final
    evaluation) as the mean over seeds with its 95 % CI as a band.
"""

from __future__ import annotations

import csv
import io
import json
import textwrap
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from baselines.algos import algo_names
from mango_core.io import atomic_path
from mango_core.provenance import code_label as versions_label

from .report_stats import CONFIDENCE, RESAMPLES, SEED, pooled_stats, seed_stats, stratified_ci
from .sweep.cell import EVALUATION, STATUS, code_label

SCRIPTED = ("expert", "oracle", "random")
# Table 7 of the paper (100 seeds, the authors' machine): whole-task success (%) and training time (min)
PAPER_TABLE7 = {
    "lift-barrier": {"ihiql": (82, 14), "gcmbc": (47, 3), "icrl": (56, 10), "dp": (58, 300)},
    "place-food": {"ihiql": (23, 34), "gcmbc": (21, 10.4), "icrl": (35, 24), "dp": (20, 300)},
}
DP_METHODS = ("dp", "dp-plain")  # the reference of the time percentages, in order of preference


def known_methods() -> tuple[str, ...]:
    return (*algo_names(), "dp-plain", *SCRIPTED)


@dataclass
class Entry:
    source: str
    eval_file: str
    task: str
    agent_conf: str
    family: str
    method: str
    per_goal: dict  # goal number (1..5) -> success rate
    goal_names: dict
    mean: float
    task_success: float | None
    episodes: int
    max_steps: int | None
    seed: int | None = None
    steps: int | None = None
    batch_size: int | None = None
    train_wall_s: float | None = None
    machine: str = "unknown"
    curve: list = field(default_factory=list)  # (step, mean success) from eval.csv, then the final evaluation
    settings: dict = field(default_factory=dict)  # the config's other settings (see _settings)
    code: str = "-"  # the code version(s) that trained it, where `mango train` or `mango sweep` recorded them
    obs: str = "pixels"  # what a manipulation agent observed: its camera, or the state (`mango train --obs state`)

    def group_key(self, any_code: bool = False) -> tuple:
        return (self.task, self.agent_conf, self.method, self.steps, self.batch_size, self.machine, self.max_steps,
                None if any_code else self.code, json.dumps(self.settings, sort_keys=True, default=str))

    @property
    def budget(self) -> str:
        return "-" if self.steps is None else f"{self.steps} x {self.batch_size}"


def _read_json(path: Path, what: str) -> dict:
    try:
        data = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ValueError(f"{path}: not a readable {what} ({type(exc).__name__}); rewrite it or leave it out") from None
    if not isinstance(data, dict):
        raise ValueError(f"{path}: not a {what} (expected a JSON object)")
    return data


def _number(value, where, key, kind=float, low=None, high=None, text=False):
    """``value`` of ``key`` in file ``where`` as ``kind``; anything else (a string where JSON has numbers, a
    bool, NaN, a value out of [low, high]) is one line naming the file and the key. ``text``: a CSV cell."""
    ok = isinstance(value, (int, float)) and not isinstance(value, bool) and value == value
    if ok and kind is int:
        ok = float(value).is_integer()
    if text and isinstance(value, str):
        try:
            value = kind(value)
            ok = value == value
        except ValueError:
            pass
    if not ok or (low is not None and value < low) or (high is not None and value > high):
        span = "" if low is None else f" in {low}..{high}" if high is not None else f" >= {low}"
        raise ValueError(f"{where}: {key} is {value!r}, not {'an integer' if kind is int else 'a number'}{span}; "
                         "rewrite the file or leave the run out")
    return kind(value)


def _is_evaluation(data: dict) -> bool:
    return isinstance(data.get("per_goal"), dict) and "task" in data


def _stage_start(data: dict) -> int:
    """The goal an evaluation's episodes started at (``run_goals.py --stage-start``; 1: the ordinary start)."""
    value = data.get("stage_start", 1)
    return value if isinstance(value, int) and not isinstance(value, bool) else 1


def _method(config: dict) -> str:
    algo = config["algo"]
    if algo == "dp" and not config.get("agent", {}).get("goal_conditioned", True):
        return "dp-plain"
    return algo


def _curve(run: Path) -> list:
    path = run / "eval.csv"
    if not path.exists():
        return []
    with open(path) as f:
        return [(_number(r.get("step"), path, f"row {i + 2} step", int, 0, text=True),
                 _number(r["mean"], path, f"row {i + 2} mean", float, 0, 1, text=True))
                for i, r in enumerate(csv.DictReader(f)) if r.get("mean")]


# config keys that do not change what a run learns or how it is scored, or that the group key holds already
# (compile: the inductor step computes the eager losses; runs from before the option lack the key)
NOT_SETTINGS = {"seed", "threads", "device", "deterministic", "compile", "log_every", "save_every", "eval_every",
                "eval_episodes", "final_eval_episodes", "eval_max_steps", "agents", "obs_dims", "action_dims", "spec",
                "dataset_seeds", "task", "algo", "agent_conf", "steps", "batch_size"}


def _settings(config: dict, run: Path | None = None) -> dict:
    """The run's settings that two seeds of one experiment share: train settings and the algorithm's (flat)."""
    out = {}
    for key, value in config.items():
        if key == "agent" and isinstance(value, dict):
            out.update(value)
        elif key not in NOT_SETTINGS:
            out[key] = value
    if isinstance(out.get("dataset"), str):
        out["dataset"] = _dataset_file(out["dataset"], run)
    return json.loads(json.dumps(out, default=str))  # tuples and lists alike


def _dataset_file(dataset: str, run: Path | None) -> str:
    """A dataset path as one spelling: ``data/x.hdf5`` and ``/home/me/data/x.hdf5`` are one setting. A relative
    path is relative to where `mango train` ran: here, or else the nearest folder above the run that holds it;
    a task name, or a file found nowhere, stays as written."""
    path = Path(dataset).expanduser()
    if path.is_absolute() or not path.suffix:  # a task name has no suffix
        return str(path.resolve()) if path.is_absolute() else dataset
    for base in (Path.cwd(), *(Path(run).resolve().parents if run is not None else ())):
        if (base / path).is_file():
            return str((base / path).resolve())
    return dataset


def _check_same_run(run: Path, config: dict, results: dict, evaluation: dict, eval_file: str):
    """A run folder's config, checkpoint, final evaluation and run_goals JSON must be one run's, as `mango eval`
    and `mango export` require of its config and checkpoint: a file copied in from another run would otherwise
    be reported under this run's method without a word."""
    final = results.get("final_eval") if isinstance(results.get("final_eval"), dict) else {}
    for where, data in ((eval_file, evaluation), (f"{run / 'results.json'} (final evaluation)", final)):
        for key, want in (("policy", config.get("algo")), ("agent_conf", config.get("agent_conf"))):
            if data.get(key) is not None and want is not None and data[key] != want:
                raise ValueError(f"{where} has {key} {data[key]!r}, but {run / 'config.json'} says {want!r}; the "
                                 "folder mixes files of two runs: put each back in its own run folder")
    if (run / "checkpoint.pt").is_file():
        from baselines.checkpoints import check_run_folder, read_checkpoint  # torch: only where a checkpoint is

        check_run_folder(run, read_checkpoint(run))


def _sweep_cell(run: Path) -> dict | None:
    path = run / STATUS
    return _read_json(path, "sweep cell status") if path.is_file() else None


def _evaluation_of_run(run: Path, results: dict) -> tuple[dict, str]:
    """The run's evaluation with the most episodes (newest on a tie): a run_goals JSON in the folder, else
    the trainer's final evaluation."""
    found = []
    for path in run.glob("*.json"):
        if path.name in ("config.json", "results.json"):
            continue
        try:
            data = json.loads(path.read_text())
        except (OSError, UnicodeDecodeError, json.JSONDecodeError):
            continue
        if isinstance(data, dict) and _is_evaluation(data) and _stage_start(data) == 1:  # not a per-stage one
            found.append((_number(data.get("episodes", 0), path, "episodes", int, 0), path.stat().st_mtime, data, path.name))
    if found:
        _, _, data, name = max(found, key=lambda x: x[:2])
        return data, name
    if isinstance(results.get("final_eval"), dict) and _is_evaluation(results["final_eval"]):
        return results["final_eval"], "results.json (final evaluation)"
    raise ValueError(f"{run}: no evaluation found; run `python eval/run_goals.py --run {run} --out {run}/goals.json`, "
                     f"or `mango train --out {run} --resume` to finish its final evaluation")


def _results_of_checkpoint(run: Path, config: dict) -> dict:
    """A run whose training finished but whose final evaluation did not (no results.json): its step, budget,
    training time and machine from its checkpoint; its evaluation must come from a run_goals.py JSON."""
    from baselines.checkpoints import CHECKPOINT, read_checkpoint  # torch: only for such a run

    finish = f"finish it with `mango train --out {run} --resume`"
    if not (run / CHECKPOINT).is_file():
        raise ValueError(f"{run} has no results.json and no {CHECKPOINT}: its training has not finished; {finish}")
    ckpt = read_checkpoint(run / CHECKPOINT)
    if int(ckpt["step"]) < int(config.get("steps", 0)):
        raise ValueError(f"{run}: its training stopped at step {ckpt['step']} of {config['steps']}; {finish}")
    return {"step": int(ckpt["step"]), "batch_size": config.get("batch_size"), "train_wall_s": ckpt.get("train_wall_s"),
            "machine": ckpt.get("machine") or "unknown", "code": ckpt.get("code")}


def load_entry(path) -> Entry:
    """One entry from a run folder or a run_goals.py JSON file; bad input is a one-line ValueError."""
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"{path} does not exist; pass run folders (`mango train --out`) or run_goals.py JSON files")
    run, evaluation, eval_file = None, None, None
    if path.is_dir():
        run = path
    else:
        evaluation = _read_json(path, "run_goals.py output")
        if not _is_evaluation(evaluation):
            raise ValueError(f"{path}: not a run_goals.py output (no per_goal/task); pass its JSON file or a run folder")
        if _stage_start(evaluation) > 1:
            raise ValueError(f"{path}: episodes from goal {_stage_start(evaluation)}'s stage (`run_goals.py --stage-start`), "
                             "not the whole task; the report compares evaluations from the start")
        eval_file = str(path)
        source = Path(str(evaluation.get("source", "")))
        if evaluation.get("source") and (source / "config.json").exists():
            run = source
    config, results = {}, {}
    if run is not None:
        if not (run / "config.json").exists():
            raise ValueError(f"{run} is not a run folder (no config.json); pass a `mango train --out` folder")
        config = _read_json(run / "config.json", "run config")
        if (run / "results.json").exists():
            results = _read_json(run / "results.json", "results file")
        else:
            results = _results_of_checkpoint(run, config)
        if evaluation is None:
            evaluation, name = _evaluation_of_run(run, results)
            eval_file = str(run / name)
        if evaluation["task"] != config.get("task"):
            raise ValueError(f"{eval_file} evaluates {evaluation['task']} but {run} trained on {config.get('task')}; "
                             "a row of the report is one task: evaluate the run on its own task")
        _check_same_run(run, config, results, evaluation, eval_file)
    method = _method(config) if config else str(evaluation.get("policy", ""))
    if method not in known_methods():
        raise ValueError(f"{eval_file}: unknown method {method!r}; the report knows {', '.join(known_methods())}")
    per_goal = {_number(k, eval_file, "a per_goal key (goal number)", int, 1, text=True):
                _number(v, eval_file, f"per_goal[{k!r}]", float, 0, 1) for k, v in evaluation["per_goal"].items()}
    if not per_goal:
        raise ValueError(f"{eval_file}: per_goal is empty; rewrite the file or leave the run out")
    results_file = run / "results.json" if run is not None else None
    wall = results.get("train_wall_s")
    wall = None if wall is None else _number(wall, results_file, "train_wall_s", float, 0)
    for key in ("step", "batch_size"):
        if results.get(key) is not None:
            results[key] = _number(results[key], results_file, key, int, 0)
    for key in ("mean", "task_success"):
        if evaluation.get(key) is not None:
            evaluation[key] = _number(evaluation[key], eval_file, key, float, 0, 1)
    for key in ("episodes", "max_steps"):
        if evaluation.get(key) is not None:
            evaluation[key] = _number(evaluation[key], eval_file, key, int, 0)
    status = _sweep_cell(run) if run is not None else None
    curve = _curve(run) if run is not None else []
    if run is not None and results.get("step") is not None and evaluation.get("mean") is not None:
        if not curve or curve[-1][0] < int(results["step"]):  # the curve ends at the reported evaluation
            curve.append((int(results["step"]), float(evaluation["mean"])))
    return Entry(
        source=str(run if run is not None else path), eval_file=str(eval_file), task=str(evaluation["task"]),
        agent_conf=str(evaluation.get("agent_conf") or config.get("agent_conf") or "-"),
        family=str(evaluation.get("family", "manip" if evaluation.get("task_success") is not None else "loco")),
        method=method, per_goal=per_goal, goal_names={int(k): v for k, v in evaluation.get("goal_names", {}).items()},
        mean=float(evaluation.get("mean", np.mean(list(per_goal.values())))),
        task_success=None if evaluation.get("task_success") is None else float(evaluation["task_success"]),
        episodes=int(evaluation.get("episodes", 0)), max_steps=evaluation.get("max_steps"),
        seed=config.get("seed", evaluation.get("seed")),
        steps=results.get("step") if run is not None else None,
        batch_size=results.get("batch_size", config.get("batch_size")) if run is not None else None,
        train_wall_s=wall,
        machine=str(results.get("machine", "unknown")) if run is not None else "-",
        curve=curve, settings=_settings(config, run),
        code=code_label(status) if status else versions_label(results.get("code")),
        obs=str(config.get("obs") or evaluation.get("obs") or "pixels"))


def load_sweep(folder) -> tuple[list[Entry], list[str]]:
    """The finished cells of a `mango sweep` folder as entries, and the cells left out (with their state)."""
    folder = Path(folder)
    data = _read_json(folder / "sweep.json", "sweep file (mango sweep's sweep.json)")
    if not isinstance(data.get("cells"), list):
        raise ValueError(f"{folder / 'sweep.json'}: no cell list; rerun `mango sweep SPEC` to rewrite it")
    entries, left_out = [], []
    for cell in data["cells"]:
        run = folder / str(cell.get("run", cell.get("name", "")))
        status = _sweep_cell(run) if run.is_dir() else None
        if status and status.get("state") == "done" and (run / EVALUATION).is_file():
            entries.append(load_entry(run))
        else:
            state = (status or {}).get("state") or "not started"
            error = (status or {}).get("error")
            left_out.append(f"{data.get('name', folder.name)} / {cell.get('name')} ({state}{': ' + error if error else ''})")
    return entries, left_out


# ------------------------------------------------------------------------------------------ tables


@dataclass
class Group:
    entries: list

    @property
    def first(self) -> Entry:
        """The group's first entry: its task, method, budget and machine are every entry's."""
        return self.entries[0]

    def stat(self, values) -> tuple[float, float]:
        values = np.asarray([v for v in values if v is not None], dtype=float)
        if not len(values):
            return float("nan"), float("nan")
        return float(values.mean()), float(values.std(ddof=1)) if len(values) > 1 else 0.0

    @property
    def runs(self) -> int:
        return len(self.entries)

    @property
    def code(self) -> str:
        """Its runs' code version: one, or (with `mango report --any-code`) each of theirs, in order."""
        return " / ".join(dict.fromkeys(e.code for e in self.entries))

    def goal(self, k) -> tuple[float, float]:
        return self.stat(e.per_goal.get(k) for e in self.entries)

    @property
    def success(self) -> tuple[float, float]:
        return self.stat(e.task_success for e in self.entries)

    @property
    def mean(self) -> tuple[float, float]:
        return self.stat(e.mean for e in self.entries)

    @property
    def train_min(self) -> float | None:
        walls = [e.train_wall_s for e in self.entries if e.train_wall_s is not None]
        return float(np.mean(walls)) / 60 if walls else None

    @property
    def goals(self) -> list:
        return sorted(self.first.per_goal)

    def scores(self) -> np.ndarray:
        """Runs x goals: each run's per-goal success (the strata of the bootstrap are the goals)."""
        for e in self.entries:
            if sorted(e.per_goal) != self.goals:
                raise ValueError(f"{e.eval_file} scores goals {sorted(e.per_goal)} but {self.first.eval_file} scores "
                                 f"{self.goals}; evaluate every run of a group on the same goals")
        return np.array([[e.per_goal[k] for k in self.goals] for e in self.entries])

    @property
    def stats(self):
        if not hasattr(self, "_stats"):
            self._stats = seed_stats(self.scores())
        return self._stats

    def goal_ci(self, k):
        return stratified_ci([[e.per_goal[k] for e in self.entries]])

    def success_ci(self):
        values = [e.task_success for e in self.entries if e.task_success is not None]
        return stratified_ci([values]) if len(values) == self.runs else None


def group_entries(entries: list[Entry], any_code: bool = False) -> list[Group]:
    """Entries grouped by everything but the seed; ``any_code``: runs of different code versions together too
    (the user vouches that the changes between them leave training and evaluation as they were)."""
    groups = defaultdict(list)
    for e in entries:
        groups[e.group_key(any_code)].append(e)
    order = {m: i for i, m in enumerate(known_methods())}
    def order_key(g):
        e = g.first
        return e.family, e.task, e.agent_conf, order.get(e.method, 99), e.steps or 0

    return sorted((Group(v) for v in groups.values()), key=order_key)


def dp_reference(groups: list[Group], g: Group) -> Group | None:
    """The DP group on ``g``'s task and machine (goal-conditioned DP first; the largest budget)."""
    for method in DP_METHODS:
        same = [d for d in groups if d.first.method == method and d.first.task == g.first.task
                and d.first.machine == g.first.machine and d.train_min is not None]
        if same:
            return max(same, key=lambda d: d.first.steps or 0)
    return None


# what may set two groups of one method apart, besides their settings; each shown only where it varies
APART = ("budget", "machine", "code", "max_steps")


def _apart(g: Group, kind: str):
    e = g.first
    return {"budget": e.budget, "machine": e.machine, "code": g.code, "max_steps": e.max_steps}[kind]


def _describe(kind: str, value) -> str:
    if kind == "budget":
        return str(value)
    if kind == "machine":
        return f"on {value}"
    if kind == "code":
        return f"code {value}"
    if kind == "max_steps":
        return f"episodes of {value or 'the task horizon'} steps"
    if isinstance(value, list):
        value = "[" + ",".join(map(str, value)) + "]"
    return f"{kind}={value}"


def distinguishing(groups: list[Group]) -> dict:
    """id(group) -> [(kind, text)]: what sets it apart from the other groups of its method. Budget, machine,
    code version and episode length are named wherever they vary among the method's groups; settings only
    where they vary within one (task, agent_conf) row (presets differ from task to task by design)."""
    out = defaultdict(list)
    by_method = defaultdict(list)
    for g in groups:
        by_method[g.first.method].append(g)
    for gs in by_method.values():
        for kind in APART:
            if len({str(_apart(g, kind)) for g in gs}) > 1:
                for g in gs:
                    out[id(g)].append((kind, _describe(kind, _apart(g, kind))))
        rows = defaultdict(list)
        for g in gs:
            rows[(g.first.task, g.first.agent_conf)].append(g)
        for row in rows.values():
            keys = sorted({k for g in row for k in g.first.settings})
            for key in keys:
                # a key one group lacks (a run from before the setting existed) tells nothing: only values compare
                values = {json.dumps(g.first.settings[key], sort_keys=True) for g in row if key in g.first.settings}
                if len(values) > 1:
                    for g in row:
                        out[id(g)].append(("setting", _describe(key, g.first.settings.get(key, "(unset)"))))
    return out


def label(g: Group, apart: dict, leave_out=()) -> str:
    parts = [text for kind, text in apart.get(id(g), []) if kind not in leave_out]
    return f"{g.first.method} ({', '.join(parts)})" if parts else g.first.method


def _pct(mean_std: tuple, runs: int) -> str:
    m, s = mean_std
    if np.isnan(m):
        return "-"
    return f"{100 * m:.1f}" + (f" ± {100 * s:.1f}" if runs > 1 else "")


def table7(groups: list[Group]) -> list[dict]:
    rows = []
    manip = [g for g in groups if g.first.family == "manip"]
    apart = distinguishing(manip)
    shown = ("budget", "machine", "max_steps")  # columns of their own
    variants = any(k not in shown for g in manip for k, _ in apart.get(id(g), []))
    for g in manip:
        ref = dp_reference(groups, g)
        t = g.train_min
        e = g.first
        row = {"task": e.task, "method": e.method, "obs": e.obs, "runs": g.runs, "budget": e.budget, "machine": e.machine,
               "eval": f"{sum(x.episodes for x in g.entries)} episodes x {e.max_steps or 'horizon'} steps"}
        if variants:
            row["variant"] = ", ".join(text for kind, text in apart.get(id(g), []) if kind not in shown) or "-"
        for k in sorted(g.entries[0].per_goal):
            row[f"goal {k} {g.first.goal_names.get(k, '')}".strip()] = _pct(g.goal(k), g.runs)
        row["whole task %"] = _pct(g.success, g.runs)
        row["train min"] = "-" if t is None else f"{t:.1f}"
        row["% of DP time"] = f"{100 * t / ref.train_min:.1f}" if (t is not None and ref is not None) else "-"
        paper = PAPER_TABLE7.get(g.first.task, {}).get("dp" if g.first.method == "dp-plain" else g.first.method)
        row["paper % / min"] = f"{paper[0]} / {paper[1]}" if paper else "-"
        rows.append(row)
    return rows


def table8(groups: list[Group]) -> list[dict]:
    """One row per (dataset, agent_conf); a column per method (and budget, where a method has several)."""
    loco = [g for g in groups if g.first.family == "loco"]
    apart = distinguishing(loco)
    columns = list(dict.fromkeys(label(g, apart) for g in loco))
    rows = []
    for key in dict.fromkeys((g.first.task, g.first.agent_conf) for g in loco):
        cells = {label(g, apart): g for g in loco if (g.first.task, g.first.agent_conf) == key}
        best = max(g.mean[0] for g in cells.values())
        row = {"dataset": key[0], "agent_conf": key[1]}
        for c in columns:
            g = cells.get(c)
            if g is None:
                row[c] = "-"
                continue
            text = _pct(g.mean, g.runs)
            row[c] = f"**{text}**" if g.mean[0] >= 0.95 * best else text
        rows.append(row)
    return rows


def _ci(ci) -> str:
    return "-" if ci is None else f"[{100 * ci[0]:.1f}, {100 * ci[1]:.1f}]"


def _by_family(groups: list[Group]):
    for family in ("manip", "loco"):
        fam = [g for g in groups if g.first.family == family]
        if fam:
            yield family, fam, distinguishing(fam)


def stats_table(groups: list[Group]) -> tuple[list[dict], list[dict]]:
    """(markdown rows, CSV rows of plain numbers): each group's seed statistics of its mean success over goals."""
    rows, numbers = [], []
    for family, fam, apart in _by_family(groups):
        for g in fam:
            st, e = g.stats, g.first
            row = {"task": e.task, "agent_conf": e.agent_conf, "method": label(g, apart), "runs": g.runs,
                   "mean ± std": _pct((st.mean, st.std), g.runs), "mean 95% CI": _ci(st.mean_ci),
                   "IQM": f"{100 * st.iqm:.1f}", "IQM 95% CI": _ci(st.iqm_ci)}
            if family == "manip":
                row["whole task 95% CI"] = _ci(g.success_ci())
            rows.append(row)
            mean_ci, iqm_ci = st.mean_ci or ("", ""), st.iqm_ci or ("", "")
            numbers.append({"task": e.task, "agent_conf": e.agent_conf, "method": e.method, "label": row["method"],
                            "runs": g.runs, "mean": st.mean, "std": st.std, "mean_ci_low": mean_ci[0],
                            "mean_ci_high": mean_ci[1], "iqm": st.iqm, "iqm_ci_low": iqm_ci[0], "iqm_ci_high": iqm_ci[1]})
    return rows, numbers


def aggregate_table(groups: list[Group]) -> tuple[list[dict], dict]:
    """Per method (and variant), its mean and IQM over every (dataset, agent_conf) row it has, with 95 %
    stratified-bootstrap intervals (strata: each row's goals): rliable's aggregate. Only where a method has
    several rows; returns the rows and, per row, the groups it pooled."""
    rows, pooled = [], {}
    for family, fam, apart in _by_family(groups):
        pools = defaultdict(list)
        for g in fam:
            pools[label(g, apart)].append(g)
        for name, gs in pools.items():
            if len(gs) < 2:
                continue
            st = pooled_stats([column for g in gs for column in g.scores().T])
            runs = sorted({g.runs for g in gs})
            rows.append({"family": family, "method": name, "rows": len(gs),
                         "runs per row": str(runs[0]) if len(runs) == 1 else f"{runs[0]}-{runs[-1]}",
                         "mean": f"{100 * st.mean:.1f}", "mean 95% CI": _ci(st.mean_ci), "IQM": f"{100 * st.iqm:.1f}",
                         "IQM 95% CI": _ci(st.iqm_ci)})
            pooled[(family, name)] = gs
    return rows, pooled


def markdown_table(rows: list[dict]) -> str:
    if not rows:
        return ""
    cols = list(dict.fromkeys(k for r in rows for k in r))
    lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    lines += ["| " + " | ".join(str(r.get(c, "-")) for c in cols) + " |" for r in rows]
    return "\n".join(lines)


def csv_text(rows: list[dict]) -> str:
    buf = io.StringIO()
    if rows:
        cols = list(dict.fromkeys(k for r in rows for k in r))
        w = csv.DictWriter(buf, cols, restval="-")
        w.writeheader()
        w.writerows({k: str(v).replace("**", "") for k, v in r.items()} for r in rows)
    return buf.getvalue()


# ------------------------------------------------------------------------------------------- plots


def _safe(name: str) -> str:
    return "".join(c if c.isalnum() or c in "-_." else "_" for c in name)


def _plot_label(g: Group, apart: dict, confs: int) -> str:
    text = label(g, apart)
    if text == g.first.method and g.first.steps:
        text = f"{text} ({g.first.budget})"
    return f"{text} {g.first.agent_conf}" if confs > 1 else text


def _goal_tick(k: int, name: str) -> str:
    """A goal's tick: its name ("descend"), or "goal 3" where the name is only its number ("goal3")."""
    return f"goal {k}" if not name or name == f"goal{k}" else name


def _legend(fig, ax, width_in: float):
    """The legend below the axes, inside the figure (constrained layout makes room for it): labels wrapped to
    the figure's width, two columns where they fit."""
    handles, labels = ax.get_legend_handles_labels()
    if not handles:
        return
    columns = 2 if len(handles) > 1 and max(len(t) for t in labels) <= 5.5 * width_in else 1
    chars = max(20, int(10.5 * width_in / columns))
    wrapped = [textwrap.fill(t, chars, subsequent_indent="  ") for t in labels]
    fig.legend(handles, wrapped, loc="outside lower center", ncol=columns, fontsize=7, frameon=False)


def plot_goal_bars(groups: list[Group], task: str, path: Path) -> Path:
    """Per-goal success of each group on ``task``: the mean over its runs, whiskers its 95 % bootstrap CI."""
    plt = _pyplot()

    rows = [g for g in groups if g.first.task == task]
    apart = distinguishing(rows)
    confs = len({g.first.agent_conf for g in rows})
    goals = sorted({k for g in rows for k in g.entries[0].per_goal})
    names = rows[0].first.goal_names
    width = 0.8 / len(rows)
    width_in = max(5.5, 1.6 + 1.3 * len(goals))
    fig, ax = plt.subplots(figsize=(width_in, 3.4 + 0.3 * len(rows)), layout="constrained")
    for i, g in enumerate(rows):
        means = [100 * g.goal(k)[0] for k in goals]
        cis = [g.goal_ci(k) if k in g.first.per_goal else None for k in goals]
        yerr = None
        if all(ci is not None for ci in cis):  # one run: no interval
            yerr = np.array([[max(0.0, m - 100 * lo), max(0.0, 100 * hi - m)] for m, (lo, hi) in zip(means, cis)]).T
        x = np.arange(len(goals)) + (i - (len(rows) - 1) / 2) * width
        bars = ax.bar(x, means, width, yerr=yerr, capsize=2, label=f"{_plot_label(g, apart, confs)}, {g.runs} run{'s' * (g.runs > 1)}")
        ax.bar_label(bars, fmt="%.0f", fontsize=6, padding=1)  # zeros stay visible as labels
    ax.set_xticks(np.arange(len(goals)), [_goal_tick(k, names.get(k, "")) for k in goals])
    manip = rows[0].first.family == "manip"
    ax.set_xlabel("goal, in the order given" if manip else "evaluation goal")
    ax.set_ylim(0, 105)
    ax.set_ylabel("success (% of episodes)")
    conf = f" ({rows[0].first.agent_conf})" if not manip and confs == 1 else ""
    ax.set_title(f"{task}{conf}: per-goal success, mean over runs (whiskers: 95% CI)", fontsize=9)
    _legend(fig, ax, width_in)
    return _save(fig, path)


def plot_curves(groups: list[Group], task: str, path: Path) -> Path | None:
    """Mean success over goals against training steps (eval.csv and the final evaluation), the mean over each
    group's runs with its 95 % bootstrap CI as a band (where two runs or more have the step)."""
    plt = _pyplot()

    rows = [g for g in groups if g.first.task == task and any(e.curve for e in g.entries)]
    if not rows:
        return None
    apart = distinguishing(rows)
    confs = len({g.first.agent_conf for g in rows})
    fig, ax = plt.subplots(figsize=(5.5, 3.4 + 0.3 * len(rows)), layout="constrained")
    for g in rows:
        by_step = defaultdict(list)
        for e in g.entries:
            for step, mean in e.curve:
                by_step[step].append(mean)
        steps = sorted(by_step)
        means = np.array([100 * np.mean(by_step[s]) for s in steps])
        band = [stratified_ci([by_step[s]]) for s in steps]
        name = f"{_plot_label(g, apart, confs)}, {g.runs} run{'s' * (g.runs > 1)}"
        if len(steps) == 1:  # evaluated once: a point (its CI a whisker), not a curve
            (lo, hi) = band[0] if band[0] is not None else (means[0] / 100, means[0] / 100)
            yerr = [[max(0.0, means[0] - 100 * lo)], [max(0.0, 100 * hi - means[0])]]
            ax.errorbar(steps, means, yerr=yerr, fmt="o", capsize=3, label=f"{name}, evaluated once")
            continue
        (line,) = ax.plot(steps, means, marker=".", label=name)
        if any(b is not None for b in band):
            low = [100 * b[0] if b else m for b, m in zip(band, means)]
            high = [100 * b[1] if b else m for b, m in zip(band, means)]
            ax.fill_between(steps, low, high, color=line.get_color(), alpha=0.2, linewidth=0)
    ax.set_xlabel("gradient step")
    ax.set_ylabel("mean success over goals (%)")
    ax.set_ylim(0, 105)
    ax.set_xlim(left=0)
    ax.set_title(f"{task}: mean over runs (band: 95% CI)", fontsize=9)
    _legend(fig, ax, 5.5)
    return _save(fig, path)


def _save(fig, path: Path) -> Path:
    plt = _pyplot()

    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=110)
    plt.close(fig)
    return path


# ------------------------------------------------------------------------------------------ report


def is_sweep(path) -> bool:
    return Path(path).is_dir() and (Path(path) / "sweep.json").is_file()


def load_entries(paths) -> tuple[list[Entry], list, list[str]]:
    """(entries, the path each came from, sweep cells left out) for run folders, run_goals JSONs and sweeps."""
    entries, given, left_out = [], [], []
    for path in paths:
        if is_sweep(path):
            found, skipped = load_sweep(path)
            if not found:
                raise ValueError(f"{path}: no finished cell yet ({len(skipped)} cell(s) not done); run "
                                 "`mango sweep SPEC` to train and evaluate them")
            entries += found
            given += [path] * len(found)
            left_out += skipped
        else:
            entries.append(load_entry(path))
            given.append(path)
    return entries, given, left_out


def build_report(paths, out, any_code: bool = False) -> tuple[str, list[Path]]:
    """Write report.md, table7.csv, table8.csv, stats.csv and the plots under ``out``; returns (markdown, files).
    ``any_code``: see ``group_entries``."""
    entries, left_out = _distinct_entries(paths)
    groups = group_entries(entries, any_code)
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise ValueError(f"--out {out} is a file; choose a folder")
    out.mkdir(parents=True, exist_ok=True)
    written = []
    md = ["# MangoBench report", "", f"{len(entries)} evaluation{'s' * (len(entries) != 1)} in {len(groups)} "
          "group(s); runs are averaged only within one task, method, budget (steps x batch), machine, episode length, "
          + ("and setting, across code versions (--any-code)" if any_code else "code version and setting")
          + ": what sets groups of one method apart is named beside it."]
    t7, t8 = table7(groups), table8(groups)
    md += _table_sections(groups, t7, t8, out, written)
    stats, numbers = stats_table(groups)
    aggregate, pooled = aggregate_table(groups)
    md += _statistics_sections(stats, aggregate)
    for task in dict.fromkeys(g.first.task for g in groups):
        curve = plot_curves(groups, task, out / f"curves_{_safe(task)}.png")
        if curve:
            written.append(curve)
            md += [f"![{task} learning curves]({curve.name})", ""]
    md += _what_was_combined(groups, pooled, left_out)
    text = "\n".join(md) + "\n"
    for name, content in (("report.md", text), ("table7.csv", csv_text(t7)), ("table8.csv", csv_text(t8)),
                          ("stats.csv", csv_text(numbers))):
        if name != "report.md" and not content:
            continue
        with atomic_path(out / name) as tmp:
            tmp.write_text(content)
        written.append(out / name)
    return text, written


def _distinct_entries(paths) -> tuple[list, list]:
    """(entries, unfinished sweep cells) of the given paths; a run given twice (or with its own JSON) would
    count as two seeds, so it is refused."""
    if not paths:
        raise ValueError("give at least one run folder, sweep folder or run_goals.py JSON file")
    entries, given, left_out = load_entries(paths)
    seen = {}
    for path, entry in zip(given, entries):
        key = Path(entry.source).resolve()
        if key in seen:
            same = "is given twice" if Path(path).resolve() == Path(seen[key]).resolve() else f"is the same run as {seen[key]}"
            raise ValueError(f"{path} {same} ({entry.source}); pass each run once")
        seen[key] = path
    return entries, left_out


def _table_sections(groups, t7, t8, out: Path, written: list) -> list[str]:
    """The Table 7 and Table 8 shaped sections with their per-goal plots (appended to ``written``)."""
    md = []
    if t7:
        md += ["", "## Manipulation (Table 7's shape)", "",
               "Success is the fraction of evaluation episodes that reached each goal, the goals given in order; "
               "training time excludes evaluation. `paper % / min`: Table 7 (whole-task success, training time on "
               "the authors' machine).", ""]
        for task in dict.fromkeys(r["task"] for r in t7):
            md += [f"### {task}", "", markdown_table([{k: v for k, v in r.items() if k != "task"} for r in t7 if r["task"] == task]), ""]
            written.append(plot_goal_bars(groups, task, out / f"goals_{_safe(task)}.png"))
            md += [f"![{task} per-goal success]({written[-1].name})", ""]
    if t8:
        md += ["", "## Locomotion (Table 8's shape)", "",
               "Mean success over the five evaluation goals (%), mean ± std over seeds; bold: at least 95% of the row's best.", "",
               markdown_table(t8), ""]
        for task in dict.fromkeys(r["dataset"] for r in t8):
            written.append(plot_goal_bars([g for g in groups if g.first.family == "loco"], task, out / f"goals_{_safe(task)}.png"))
            md += [f"![{task} per-goal success]({written[-1].name})", ""]
    return md


def _statistics_sections(stats, aggregate) -> list[str]:
    md = ["", "## Seed statistics", "",
          f"Mean success over the goals (%) of each group's runs: mean ± std (ddof 1), the interquartile mean (IQM) of "
          f"all run × goal scores, and {100 * CONFIDENCE:.0f}% stratified-bootstrap confidence intervals of both "
          f"(Agarwal et al., 2021: the goals are the strata; `scipy.stats.bootstrap`, percentile, {RESAMPLES} "
          f"resamples, seed {SEED}); \"-\": one run, no interval.", "", markdown_table(stats), ""]
    if aggregate:
        md += ["## Aggregate over datasets", "",
               "Each method's mean and IQM over all its (dataset, agent_conf) rows, every row's goals a stratum.", "",
               markdown_table(aggregate), ""]
    return md


def _what_was_combined(groups, pooled, left_out) -> list[str]:
    """Where each group's numbers come from: its runs, their evaluation files, seeds and code version."""
    md = ["", "## What each group combined", ""]
    for family, fam, apart in _by_family(groups):
        for g in fam:
            srcs = ", ".join(f"{e.source} ({Path(e.eval_file).name}, {e.episodes} episodes)" for e in g.entries)
            seeds = ", ".join(str(e.seed) for e in g.entries)
            md.append(f"- {g.first.task} {g.first.agent_conf} {label(g, apart)} {g.first.budget} on {g.first.machine}, "
                      f"code {g.code}, seeds {seeds}: {srcs}")
    for (family, name), gs in pooled.items():
        md.append(f"- aggregate {family} {name}: " + ", ".join(f"{g.first.task} {g.first.agent_conf}" for g in gs))
    if left_out:
        md += ["", "## Sweep cells left out (not finished)", ""] + [f"- {c}" for c in left_out]
    return md


def _pyplot():
    """matplotlib's pyplot on the file-writing Agg backend. The backend is process-wide, so it is chosen when a
    plot is drawn, not when this module is imported."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt
