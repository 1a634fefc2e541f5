"""Sweep specs: a TOML file -> the grid's cells, each a run folder named from its coordinates.

    name = "smoke"                      # the sweep folder is runs/sweeps/<name> unless `out` (or --out) says
    [grid]                              # the cells: every combination of these axes
    datasets = ["pointmaze-medium-navigate-v0"]   # task names or dataset files (`tasks` is the same axis)
    agent_confs = ["2x1"]               # optional: factorizations (default: the dataset's only one)
    algos = ["gcmbc", "ihiql"]
    seeds = [0, 1]                      # or a count: `seeds = 3` is [0, 1, 2]
    sets = [{}, {low_alpha = 10.0}]     # optional: --set overrides, one coordinate each
    [settings]                          # every cell's `mango train` settings (flags and --set keys)
    steps = 400
    [[override]]                        # more settings for the cells it matches (dataset, agent_conf, algo);
    algo = "ihiql"                      # one that matches no cell is refused (a misspelt name)
    settings = { high_alpha = 10.0 }
    [eval]                              # each cell's eval/run_goals.py: episodes, max_steps, seed, envs
    episodes = 50
    [resources]                         # per cell, for Ray (not part of what a cell is)
    cpus = 1
    gpus = 1.0                          # used only where the cluster has GPUs; a fraction shares one, 0: none
    [[devdata]]                         # data made before the cells run, where missing (`mango devdata`)
    out = "runs/data/smoke-pointmaze.npz"

Relative paths are relative to the folder `mango sweep` runs in, as every command's are. What a cell is
(its ``identity``: dataset, agent_conf, algo, seed, settings, evaluation) is recorded in its folder; a spec
that gives an existing folder a different identity is refused with the difference named.
"""

from __future__ import annotations

import contextlib
import fnmatch
import hashlib
import itertools
import json
import re
import tomllib
from dataclasses import dataclass
from pathlib import Path

from baselines.algos import algo_names  # the registry alone: no torch

TOP_KEYS = ("name", "description", "out", "grid", "settings", "override", "eval", "resources", "devdata")
GRID_KEYS = ("datasets", "tasks", "agent_confs", "algos", "seeds", "sets")
EVAL_KEYS = {"episodes": 50, "max_steps": None, "seed": 0, "envs": None}
RESOURCE_KEYS = {"cpus": 1, "gpus": 1.0}
MATCH_KEYS = ("dataset", "agent_conf", "algo")
DEVDATA_KEYS = {"out": None, "name": "pointmaze-medium-navigate-v0", "agent_conf": "2x1", "episodes": 200,
                "noise": 0.5, "seed": 0}
# settings a sweep owns: the seed is a grid axis, and the final evaluation is the [eval] table's run_goals.py
NOT_SETTINGS = {"seed": "[grid] seeds", "final_eval_episodes": "[eval] episodes"}
COORDINATES = ("dataset", "agent_conf", "algo", "seed", "set")
DEFAULT_SETTINGS = {"threads": 1}  # one torch thread per cell; a cell given more CPUs may raise it


@dataclass(frozen=True)
class Cell:
    name: str  # its run folder under the sweep folder
    coords: dict  # dataset, agent_conf, algo, seed, set (the label of its --set coordinate, "" for none)
    identity: dict  # what it is trained and evaluated with: dataset, agent_conf, algo, seed, settings, eval

    def matches(self, condition: dict) -> bool:
        return all(str(self.coords[k]) == v for k, v in condition.items())


@dataclass(frozen=True)
class Spec:
    path: Path
    name: str
    out: Path
    cells: tuple
    resources: dict
    devdata: tuple
    sha256: str  # of the file's bytes, recorded in sweep.json


def _where(path, table: str) -> str:
    return f"{path}: [{table}]" if table else f"{path}:"


def _check_keys(table: dict, allowed, path, where: str):
    extra = [k for k in table if k not in allowed]
    if extra:
        raise ValueError(f"{_where(path, where)} unknown key {extra[0]!r}; valid keys: {', '.join(allowed)}")


def _table(data: dict, key: str, path) -> dict:
    value = data.get(key, {})
    if not isinstance(value, dict):
        raise ValueError(f"{path}: {key} must be a table ([{key}]), got {type(value).__name__}")
    return value


def _strings(value, where: str) -> list:
    if isinstance(value, str):
        value = [value]
    if not isinstance(value, list) or not value or not all(isinstance(v, str) and v for v in value):
        raise ValueError(f"{where} must be a non-empty list of names, got {value!r}")
    return value


def _seeds(value, where: str) -> list:
    if isinstance(value, int) and not isinstance(value, bool):
        if value < 1:
            raise ValueError(f"{where} = {value}: give a count >= 1 or a list of seeds")
        return list(range(value))
    if (not isinstance(value, list) or not value
            or not all(isinstance(s, int) and not isinstance(s, bool) and s >= 0 for s in value)):
        raise ValueError(f"{where} must be a count or a non-empty list of integers >= 0, got {value!r}")
    if len(set(value)) != len(value):
        raise ValueError(f"{where} lists a seed twice: {value}")
    return value


def _settings(value, where: str) -> dict:
    if not isinstance(value, dict):
        raise ValueError(f"{where} must be a table of settings, got {value!r}")
    for key, v in value.items():
        if key in NOT_SETTINGS:
            raise ValueError(f"{where} sets {key!r}, which a sweep takes from {NOT_SETTINGS[key]}; move it there")
        if isinstance(v, dict):
            raise ValueError(f"{where} {key} is a table; a setting is a number, string, boolean or list")
    return value


def _count(value, key: str, where: str, allow_none=False, minimum=1):
    if value is None and allow_none:
        return None
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        raise ValueError(f"{where} {key} must be an integer >= {minimum}, got {value!r}")
    return value


def _eval(table: dict, path, where: str, base: dict) -> dict:
    _check_keys(table, tuple(EVAL_KEYS), path, where)
    out = dict(base)
    for key, value in table.items():
        if key in ("max_steps", "envs"):
            out[key] = _count(value, key, _where(path, where), allow_none=True)
        else:
            out[key] = _count(value, key, _where(path, where), minimum=0 if key == "seed" else 1)
    return out


def _resources(table: dict, path) -> dict:
    _check_keys(table, tuple(RESOURCE_KEYS), path, "resources")
    out = {**RESOURCE_KEYS, **table}
    out["cpus"] = _count(out["cpus"], "cpus", _where(path, "resources"))
    gpus = out["gpus"]
    if isinstance(gpus, bool) or not isinstance(gpus, (int, float)) or not gpus >= 0:
        raise ValueError(f"{_where(path, 'resources')} gpus must be a number >= 0 (a fraction shares a GPU, 0 keeps "
                         f"the cells on CPUs), got {gpus!r}")
    out["gpus"] = float(gpus)
    return out


def _devdata(items, path) -> tuple:
    if not isinstance(items, list):
        raise ValueError(f"{path}: devdata must be an array of tables ([[devdata]])")
    out = []
    for item in items:
        if not isinstance(item, dict):
            raise ValueError(f"{path}: each [[devdata]] must be a table")
        _check_keys(item, tuple(DEVDATA_KEYS), path, "devdata")
        made = {**DEVDATA_KEYS, **item}
        if not isinstance(made["out"], str) or not made["out"].endswith(".npz"):
            raise ValueError(f"{_where(path, 'devdata')} out must be a .npz file name, got {made['out']!r}")
        made["episodes"] = _count(made["episodes"], "episodes", _where(path, "devdata"))
        made["seed"] = _count(made["seed"], "seed", _where(path, "devdata"), minimum=0)
        if isinstance(made["noise"], bool) or not isinstance(made["noise"], (int, float)) or made["noise"] < 0:
            raise ValueError(f"{_where(path, 'devdata')} noise must be a number >= 0, got {made['noise']!r}")
        out.append(made)
    return tuple(out)


def _overrides(items, path) -> list:
    if not isinstance(items, list):
        raise ValueError(f"{path}: override must be an array of tables ([[override]])")
    out = []
    for i, item in enumerate(items):
        where = f"[[override]] number {i + 1}"
        if not isinstance(item, dict):
            raise ValueError(f"{path}: {where} must be a table")
        _check_keys(item, (*MATCH_KEYS, "settings", "eval"), path, f"override {i + 1}")
        match = {k: _strings(item[k], f"{path}: {where} {k}") for k in MATCH_KEYS if k in item}
        if not match:
            raise ValueError(f"{path}: {where} matches every cell; name a dataset, agent_conf or algo "
                             "(or put its settings in [settings])")
        if "settings" not in item and "eval" not in item:
            raise ValueError(f"{path}: {where} changes nothing; give it settings = {{...}} or eval = {{...}}")
        settings = _settings(item.get("settings", {}), f"{path}: {where} settings")
        ev = item.get("eval", {})
        if not isinstance(ev, dict):
            raise ValueError(f"{path}: {where} eval must be a table")
        out.append((match, settings, ev))
    return out


def _value_text(value) -> str:
    if isinstance(value, bool):
        return str(value).lower()
    if isinstance(value, (list, tuple)):
        return "_".join(_value_text(v) for v in value)
    return str(value)


def slug(text: str) -> str:
    """A file-name-safe form of ``text``."""
    return re.sub(r"[^A-Za-z0-9._=+-]", "_", text)


def set_label(overrides: dict) -> str:
    """``{"low_alpha": 10.0, "tau": 0.01}`` -> ``low_alpha=10.0+tau=0.01`` (a cell-name part and a --only value)."""
    return "+".join(f"{k}={_value_text(v)}" for k, v in overrides.items())


def dataset_label(dataset: str) -> str:
    """A task name as it is; a dataset file by its name without the extension."""
    path = Path(dataset)
    return path.stem if (path.suffix or len(path.parts) > 1) else dataset


def cell_name(coords: dict) -> str:
    parts = [dataset_label(coords["dataset"]), coords["agent_conf"], coords["algo"], coords["set"], f"s{coords['seed']}"]
    return slug("-".join(p for p in parts if p))


def load_spec(path, out=None) -> Spec:
    """Read and check a sweep spec; bad input is a one-line ValueError naming the key and the fix."""
    path = Path(path)
    raw, data = _read_toml(path)
    _check_keys(data, TOP_KEYS, path, "")
    name = data.get("name", path.stem)
    if not isinstance(name, str) or not name or slug(name) != name:
        raise ValueError(f"{path}: name must be a folder-safe string (letters, digits, . _ = + -), got {name!r}")
    axes = _grid_axes(_table(data, "grid", path), path)
    settings = {**DEFAULT_SETTINGS, **_settings(_table(data, "settings", path), f"{path}: [settings]")}
    overrides = _overrides(data.get("override", []), path)
    base_eval = _eval(_table(data, "eval", path), path, "eval", EVAL_KEYS)
    cells = _cells(axes, settings, overrides, base_eval, path)
    folder = Path(out or data.get("out") or Path("runs") / "sweeps" / name)
    return Spec(path, name, folder, tuple(cells), _resources(_table(data, "resources", path), path),
                _devdata(data.get("devdata", []), path), hashlib.sha256(raw).hexdigest())


def _read_toml(path: Path) -> tuple[bytes, dict]:
    if path.is_dir():
        rerun = "SPEC.toml"
        with contextlib.suppress(OSError, ValueError, AttributeError):  # a sweep folder names its spec
            rerun = json.loads((path / "sweep.json").read_text())["spec"]
        raise ValueError(f"{path} is a folder; `mango sweep` takes the sweep's TOML spec (sweeps/*.toml): to rerun "
                         f"this sweep, `mango sweep {rerun} --out {path}`; to report it, `mango report {path}`")
    if not path.is_file():
        raise FileNotFoundError(f"sweep spec {path} does not exist; see sweeps/*.toml for examples")
    raw = path.read_bytes()
    try:
        return raw, tomllib.loads(raw.decode())
    except (UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise ValueError(f"{path}: not valid TOML ({exc})") from None


def _grid_axes(grid: dict, path: Path) -> tuple[list, list, list, list, list]:
    """The [grid] table's axes, checked: (datasets, agent_confs, algos, sets, seeds)."""
    _check_keys(grid, GRID_KEYS, path, "grid")
    if ("datasets" in grid) == ("tasks" in grid):
        raise ValueError(f"{path}: [grid] needs datasets = [...] (or tasks = [...], the same axis), and only one of them")
    datasets = _strings(grid.get("datasets", grid.get("tasks")), f"{path}: [grid] datasets")
    confs = [None] if "agent_confs" not in grid else _strings(grid["agent_confs"], f"{path}: [grid] agent_confs")
    if "algos" not in grid:
        raise ValueError(f"{path}: [grid] needs algos = [...] ({', '.join(algo_names())})")
    algos = _strings(grid["algos"], f"{path}: [grid] algos")
    unknown = [a for a in algos if a not in algo_names()]
    if unknown:
        raise ValueError(f"{path}: [grid] algos: unknown algo {unknown[0]!r}; choose among {', '.join(algo_names())}")
    if "seeds" not in grid:
        raise ValueError(f"{path}: [grid] needs seeds = [...] (or a count)")
    seeds = _seeds(grid["seeds"], f"{path}: [grid] seeds")
    sets = grid.get("sets", [{}])
    if not isinstance(sets, list) or not sets:
        raise ValueError(f"{path}: [grid] sets must be a non-empty list of tables, e.g. [{{}}, {{low_alpha = 10.0}}]")
    sets = [_settings(s, f"{path}: [grid] sets entry {i + 1}") for i, s in enumerate(sets)]
    for axis, values in (("datasets", datasets), ("agent_confs", confs), ("algos", algos), ("sets", [set_label(s) for s in sets])):
        dup = next((v for v in values if values.count(v) > 1), None)
        if dup is not None:
            raise ValueError(f"{path}: [grid] {axis} lists {dup or '{}'} twice")
    return datasets, confs, algos, sets, seeds


def _cells(axes, settings: dict, overrides: list, base_eval: dict, path: Path) -> list:
    """One cell per point of the grid, each with its [[override]]s applied; every override must match a cell."""
    datasets, confs, algos, sets, seeds = axes
    cells, names, used = [], {}, set()
    for dataset, conf, algo, extra, seed in itertools.product(datasets, confs, algos, sets, seeds):
        coords = {"dataset": dataset, "agent_conf": conf or "", "algo": algo, "seed": seed, "set": set_label(extra)}
        cell_settings, cell_eval = dict(settings), dict(base_eval)
        for i, (match, more, ev) in enumerate(overrides):
            if all(coords[k] in values for k, values in match.items()):
                used.add(i)
                cell_settings.update(more)
                cell_eval = _eval(ev, path, f"override {i + 1} eval", cell_eval)
        cell_settings.update(extra)
        identity = {"dataset": dataset, "agent_conf": conf, "algo": algo, "seed": seed,
                    "settings": cell_settings, "eval": cell_eval}
        cell = Cell(cell_name(coords), coords, identity)
        if cell.name in names:
            raise ValueError(f"{path}: cells {names[cell.name]} and {coords} would share the folder {cell.name}; "
                             "give the dataset files different names")
        names[cell.name] = coords
        cells.append(cell)
    idle = next((i for i in range(len(overrides)) if i not in used), None)
    if idle is not None:  # a misspelt name would otherwise leave its settings out without a word
        raise ValueError(f"{path}: [[override]] number {idle + 1} ({overrides[idle][0]}) matches no cell of the grid; "
                         "correct its names or remove it")
    return cells


# ------------------------------------------------------------------------------------- comparisons


def _flat(value, prefix="") -> dict:
    if isinstance(value, dict):
        out = {}
        for k, v in value.items():
            out.update(_flat(v, f"{prefix}{k}."))
        return out
    return {prefix[:-1]: value}


def difference(old: dict, new: dict) -> list[str]:
    """``key: old -> new`` for every leaf where two identities differ (JSON round trip: lists = tuples)."""
    old, new = _flat(json.loads(json.dumps(old))), _flat(json.loads(json.dumps(new)))
    unset = "(unset)"
    return [f"{k}: {json.dumps(old.get(k)) if k in old else unset} -> {json.dumps(new.get(k)) if k in new else unset}"
            for k in sorted(set(old) | set(new)) if old.get(k, unset) != new.get(k, unset)]


def select(cells, filters) -> list:
    """The cells ``--only`` picks: each filter is ``key=value[,key=value]`` over the coordinates (dataset,
    agent_conf, algo, seed, set) or a glob of cell names; a cell is picked if any filter matches it."""
    if not filters:
        return list(cells)
    picked = []
    for text in filters:
        if text.partition("=")[0] in COORDINATES:
            condition = {}
            for part in text.split(","):
                key, sep, value = part.partition("=")
                if not sep or key not in COORDINATES:
                    raise ValueError(f"--only {text}: {part!r} is not KEY=VALUE with KEY one of {', '.join(COORDINATES)}")
                condition[key] = value
            found = [c for c in cells if c.matches(condition)]
        else:
            found = [c for c in cells if fnmatch.fnmatchcase(c.name, text)]
        if not found:
            raise ValueError(f"--only {text} matches no cell; give KEY=VALUE ({', '.join(COORDINATES)}) or a glob "
                             f"of cell names such as {cells[0].name} (see --dry-run)")
        picked += [c for c in found if c not in picked]
    return [c for c in cells if c in picked]
