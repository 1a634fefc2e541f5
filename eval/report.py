"""Result reports: run folders and ``run_goals.py`` outputs -> the paper's tables and plots (``mango report``).

An entry is one evaluation: a run folder (its ``config.json``, ``results.json`` and the ``run_goals.py``
JSON inside it with the most episodes, else its final evaluation) or a ``run_goals.py`` JSON file (a scripted
policy, or a run's evaluation written elsewhere). Entries are grouped by (task, agent_conf, method, steps,
batch, machine, evaluation episodes' length); a group's runs (seeds) are averaged, never two budgets or two
machines, and the report lists what each group combined.

  * Table 7's shape (manipulation): per task, per method, per-goal and whole-task success and training time,
    with each time as a percentage of DP's on the same task and machine;
  * Table 8's shape (locomotion): per dataset and agent_conf, mean success over the five goals, mean ± std
    over seeds, values >= 95% of the row's best in bold;
  * markdown (``report.md``), CSV (``table7.csv``, ``table8.csv``) and PNG plots: per-goal success bars per
    task and method, learning curves from each run's ``eval.csv``.
"""

from __future__ import annotations

import csv
import io
import json
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

SCRIPTED = ("expert", "oracle", "random")
# Table 7 of the paper (100 seeds, the authors' machine): whole-task success (%) and training time (min)
PAPER_TABLE7 = {
    "lift-barrier": {"ihiql": (82, 14), "gcmbc": (47, 3), "icrl": (56, 10), "dp": (58, 300)},
    "place-food": {"ihiql": (23, 34), "gcmbc": (21, 10.4), "icrl": (35, 24), "dp": (20, 300)},
}
DP_METHODS = ("dp", "dp-plain")  # the reference of the time percentages, in order of preference


def known_methods() -> tuple[str, ...]:
    from baselines.algos import ALGOS

    return (*ALGOS, "dp-plain", *SCRIPTED)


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
    curve: list = field(default_factory=list)  # (step, mean success) from eval.csv

    @property
    def group_key(self) -> tuple:
        return (self.task, self.agent_conf, self.method, self.steps, self.batch_size, self.machine, self.max_steps)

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


def _is_evaluation(data: dict) -> bool:
    return isinstance(data.get("per_goal"), dict) and "task" in data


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
        return [(int(r["step"]), float(r["mean"])) for r in csv.DictReader(f) if r.get("mean")]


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
        if isinstance(data, dict) and _is_evaluation(data):
            found.append((int(data.get("episodes", 0)), path.stat().st_mtime, data, path.name))
    if found:
        _, _, data, name = max(found, key=lambda x: x[:2])
        return data, name
    if isinstance(results.get("final_eval"), dict) and _is_evaluation(results["final_eval"]):
        return results["final_eval"], "results.json (final evaluation)"
    raise ValueError(f"{run}: no evaluation found; run `python eval/run_goals.py --run {run} --out {run}/goals.json`")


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
        eval_file = str(path)
        source = Path(str(evaluation.get("source", "")))
        if evaluation.get("source") and (source / "config.json").exists():
            run = source
    config, results = {}, {}
    if run is not None:
        if not (run / "config.json").exists():
            raise ValueError(f"{run} is not a run folder (no config.json); pass a `mango train --out` folder")
        config = _read_json(run / "config.json", "run config")
        if not (run / "results.json").exists():
            raise ValueError(f"{run} has no results.json: its training has not finished; "
                             f"finish it with `mango train --out {run} --resume`")
        results = _read_json(run / "results.json", "results file")
        if evaluation is None:
            evaluation, name = _evaluation_of_run(run, results)
            eval_file = str(run / name)
        if evaluation["task"] != config.get("task"):
            raise ValueError(f"{eval_file} evaluates {evaluation['task']} but {run} trained on {config.get('task')}; "
                             "a row of the report is one task: evaluate the run on its own task")
    method = _method(config) if config else str(evaluation.get("policy", ""))
    if method not in known_methods():
        raise ValueError(f"{eval_file}: unknown method {method!r}; the report knows {', '.join(known_methods())}")
    per_goal = {int(k): float(v) for k, v in evaluation["per_goal"].items()}
    wall = results.get("train_wall_s")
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
        train_wall_s=None if wall is None else float(wall),
        machine=str(results.get("machine", "unknown")) if run is not None else "-",
        curve=_curve(run) if run is not None else [])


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


def group_entries(entries: list[Entry]) -> list[Group]:
    groups = defaultdict(list)
    for e in entries:
        groups[e.group_key].append(e)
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


def _pct(mean_std: tuple, runs: int) -> str:
    m, s = mean_std
    if np.isnan(m):
        return "-"
    return f"{100 * m:.1f}" + (f" ± {100 * s:.1f}" if runs > 1 else "")


def table7(groups: list[Group]) -> list[dict]:
    rows = []
    for g in groups:
        if g.first.family != "manip":
            continue
        ref = dp_reference(groups, g)
        t = g.train_min
        e = g.first
        row = {"task": e.task, "method": e.method, "runs": g.runs, "budget": e.budget, "machine": e.machine,
               "eval": f"{sum(x.episodes for x in g.entries)} episodes x {e.max_steps or 'horizon'} steps"}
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
    budgets = defaultdict(set)
    for g in loco:
        budgets[g.first.method].add(g.first.budget)
    label = lambda g: g.first.method if len(budgets[g.first.method]) == 1 else f"{g.first.method} ({g.first.budget})"
    columns = list(dict.fromkeys(label(g) for g in loco))
    rows = []
    for key in dict.fromkeys((g.first.task, g.first.agent_conf) for g in loco):
        cells = {label(g): g for g in loco if (g.first.task, g.first.agent_conf) == key}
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


def plot_goal_bars(groups: list[Group], task: str, path: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = [g for g in groups if g.first.task == task]
    goals = sorted({k for g in rows for k in g.entries[0].per_goal})
    names = rows[0].first.goal_names
    width = 0.8 / len(rows)
    fig, ax = plt.subplots(figsize=(1.6 + 1.3 * len(goals), 3.6))
    for i, g in enumerate(rows):
        means = [100 * g.goal(k)[0] for k in goals]
        errs = [100 * g.goal(k)[1] for k in goals]
        x = np.arange(len(goals)) + (i - (len(rows) - 1) / 2) * width
        bars = ax.bar(x, means, width, yerr=errs if g.runs > 1 else None, capsize=2,
                      label=f"{g.first.method} ({g.first.budget})" if g.first.steps else g.first.method)
        ax.bar_label(bars, fmt="%.0f", fontsize=6, padding=1)  # zeros stay visible as labels
    ax.set_xticks(np.arange(len(goals)), [f"{k} {names.get(k, '')}".strip() for k in goals])
    ax.set_ylim(0, 105)
    ax.set_ylabel("success (%)")
    ax.set_title(f"{task}: per-goal success" + (f" ({rows[0].first.agent_conf})" if rows[0].first.family == "loco" else ""))
    ax.legend(fontsize=7, loc="upper right")
    fig.tight_layout()
    return _save(fig, path)


def plot_curves(groups: list[Group], task: str, path: Path) -> Path | None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = [g for g in groups if g.first.task == task and any(e.curve for e in g.entries)]
    if not rows:
        return None
    fig, ax = plt.subplots(figsize=(5.5, 3.6))
    for g in rows:
        for e in g.entries:
            if e.curve:
                steps, means = zip(*e.curve)
                ax.plot(steps, [100 * m for m in means], marker=".", label=f"{g.first.method} seed {e.seed}")
    ax.set_xlabel("gradient step")
    ax.set_ylabel("mean success over goals (%)")
    ax.set_ylim(0, 105)
    ax.set_title(f"{task}: periodic evaluation (eval.csv)")
    ax.legend(fontsize=7)
    fig.tight_layout()
    return _save(fig, path)


def _save(fig, path: Path) -> Path:
    from mangobench.io import atomic_path

    import matplotlib.pyplot as plt

    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=110)
    plt.close(fig)
    return path


# ------------------------------------------------------------------------------------------ report


def build_report(paths, out) -> tuple[str, list[Path]]:
    """Write report.md, table7.csv, table8.csv and the plots under ``out``; returns (markdown, files)."""
    from mangobench.io import atomic_path

    if not paths:
        raise ValueError("give at least one run folder or run_goals.py JSON file")
    entries = [load_entry(p) for p in paths]
    groups = group_entries(entries)
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise ValueError(f"--out {out} is a file; choose a folder")
    out.mkdir(parents=True, exist_ok=True)
    written = []
    md = ["# MangoBench report", "", f"{len(entries)} evaluation{'s' * (len(entries) != 1)} in {len(groups)} "
          "group(s); runs are averaged only within one task, method, budget (steps x batch), machine and episode length."]
    t7, t8 = table7(groups), table8(groups)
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
    for task in dict.fromkeys(g.first.task for g in groups):
        curve = plot_curves(groups, task, out / f"curves_{_safe(task)}.png")
        if curve:
            written.append(curve)
            md += [f"![{task} learning curves]({curve.name})", ""]
    md += ["", "## What each group combined", ""]
    for g in groups:
        srcs = ", ".join(f"{e.source} ({Path(e.eval_file).name}, {e.episodes} episodes)" for e in g.entries)
        md.append(f"- {g.first.task} {g.first.agent_conf} {g.first.method} {g.first.budget} on {g.first.machine}: {srcs}")
    text = "\n".join(md) + "\n"
    for name, content in (("report.md", text), ("table7.csv", csv_text(t7)), ("table8.csv", csv_text(t8))):
        if name != "report.md" and not content:
            continue
        with atomic_path(out / name) as tmp:
            tmp.write_text(content)
        written.append(out / name)
    return text, written
