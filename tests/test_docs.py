"""The examples in README.md and docs/ run as written, so the docs cannot drift from the code.

Every command of every ``bash`` block is parsed by the real parser (and `mango train`'s settings resolved
against the presets; a benchmark's flags, in code spans too, by the script's own parser; `make` targets by
what their recipes run; a `cp` by the command that wrote its source); the commands that finish in seconds
once shrunk (fewer steps, episodes and env steps) are run, in document order, in one scratch folder whose
data folder holds tiny real datasets; every ``python`` block is run as it stands, statement by statement, and
what its comments say a value is (a shape, a dtype, a space, a class) is checked. What is not run says why
in ``NOT_RUN``.
"""

from __future__ import annotations

import argparse
import ast
import importlib
import importlib.util
import inspect
import io
import json
import re
import shlex
import shutil
import tokenize
import tomllib
import types
from pathlib import Path
from unittest import mock

import numpy as np
import pytest
import torch

from baselines import train as training
from mangobench.commands import evaluate as run_goals
from mangobench import cli

ROOT = Path(__file__).resolve().parents[1]
DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
GUIDE = ROOT / "docs" / "adding-an-algorithm.md"  # its commands need its algorithm registered: run by its own test
SHELL_ONLY = {".", "source", "export"}  # set-up lines of a block, not commands
NOT_RUN = {  # command prefix -> why it is parsed but not run here
    "make": "the quickstart itself: CI runs `make test`, and a fresh clone runs `make demo`",
    "mango datagen lift-barrier": "a minute per episode; tests/test_manip_data.py generates small files",
    "mango datagen place-food": "minutes per episode; tests/test_manip_data.py generates small files",
    "mango expert train --task dribble": "20 ant-and-ball episodes per evaluation; tests/test_expert.py checks its task",
    "mango expert-success": "an expert episode per seed; tests/test_cli.py runs one",
    "mango stills": "renders every goal image of both tasks; tests/test_manip.py checks the goal images",
    "mango dataset info ~/.ogbench": "needs OGBench's own files",
    "mango rollout place-food": "the same path as the lift-barrier rollout before it, with a slower scene",
    "python eval/run_goals.py --run runs/cpu/": "the same evaluation as `--run runs/lb-ihiql` before it",
    "python eval/run_goals.py --checkpoint lb-ihiql-t6.pt": "the export a GPU check brings back; tests/test_gpu_check.py "
                                                           "loads the one its CPU run makes",
    "mango report runs/lb-": "its runs are the documented CPU recipes, not trained here; tests/test_report.py runs it",
    "mango report runs/sweeps": "its sweep is not run here; tests/test_sweep.py reports one",
    "mango sweep": "starts Ray and trains every cell; tests/test_sweep.py runs sweeps/smoke.toml on a local Ray",
    "python benchmarks/": "a speed measurement; its flags are checked against its --help",
    "python scripts/": "a helper over run folders or assets; its flags are parsed by its own parser",
    "cp runs/expert": "copies into assets/",
}


def _blocks(lang: str, docs=None):
    for doc in DOCS if docs is None else docs:
        if docs is None and doc == GUIDE and lang == "bash":
            continue
        text = doc.read_text()
        for m in re.finditer(r"^```(\w*)\n(.*?)^```", text, re.S | re.M):
            if m.group(1) == lang:
                yield f"{doc.relative_to(ROOT)}:{text[:m.start()].count(chr(10)) + 2}", m.group(2)


def _commands(docs=None):
    """(where, argv) for each command of the bash blocks; `[--opt X]` (optional parts) are kept, unbracketed."""
    out = []
    for where, block in _blocks("bash", docs):
        for line in block.replace("\\\n", " ").splitlines():
            tokens = shlex.split(re.sub(r"\[(--[^\]]*)\]", r"\1", line), comments=True)
            argv = []
            for t in tokens + ["&&"]:
                if t != "&&":
                    argv.append(t)
                elif argv and argv[0] not in SHELL_ONLY:
                    out.append((where, argv))
                    argv = []
                else:
                    argv = []
    return out


COMMANDS = _commands()


def _why_not_run(argv) -> str | None:
    text = " ".join(argv)
    return next((why for prefix, why in NOT_RUN.items() if text.startswith(prefix)), None)


def _parse(argv):
    if argv[0] == "mango":
        return cli.build_parser().parse_args(argv[1:])
    if argv[:2] == ["python", "eval/run_goals.py"]:
        p = argparse.ArgumentParser(prog="run_goals.py")
        run_goals.add_arguments(p)
        return p.parse_args(argv[2:])
    raise AssertionError(f"{' '.join(argv)}: not a command this test knows")


def _make_recipe(target: str) -> list[list[str]]:
    """The commands `make TARGET` runs, the Makefile's variables expanded."""
    text = (ROOT / "Makefile").read_text().replace("\\\n", " ")
    variables = dict(re.findall(r"^(\w+)\s*[:?]?=\s*(.*?)\s*$", text, re.M))
    m = re.search(rf"^{re.escape(target)}:[^\n]*\n((?:\t[^\n]*\n)+)", text, re.M)
    assert m, f"the Makefile has no recipe for `make {target}`"

    def expand(line):
        while "$(" in line:
            line = re.sub(r"\$\((\w+)\)", lambda v: variables[v.group(1)], line)
        return line

    return [shlex.split(expand(line.strip())) for line in m.group(1).splitlines()]


def _check_make(target, capsys):
    """`make demo` / `make demo-pointmaze`: each command of the recipe parses and names files that exist; `make
    test`: the README's and CI's test command, pytest in the venv with one worker per core."""
    readme = (ROOT / "README.md").read_text()
    venv = ".venv/bin/"
    if target == "test":
        assert _make_recipe("test") == [[venv + "python", "-m", "pytest"]]
        project = tomllib.loads((ROOT / "pyproject.toml").read_text())
        assert "-n auto" in project["tool"]["pytest"]["ini_options"]["addopts"]  # README: one worker per core
        assert any(d.startswith("pytest-xdist") for d in project["project"]["optional-dependencies"]["test"])
        assert f"`{venv}python -m pytest -n 0" in readme  # the README's one-process form: the same runner
        ci = [line.strip() for line in (ROOT / ".ci" / "run").read_text().splitlines()
              if line.strip() and not line.lstrip().startswith("#")]
        assert "make test" in ci  # CI runs the README's test command, not one of its own
        return
    recipe = _make_recipe(target)
    assert recipe
    for cmd in recipe:
        assert cmd[0] in (venv + "python", venv + "mango"), cmd  # what the setup target installs
        argv = ["python", *cmd[1:]] if cmd[0].endswith("python") else ["mango", *cmd[1:]]
        try:
            args = _parse(argv)
        except SystemExit:
            raise AssertionError(capsys.readouterr().err) from None
        if argv[:2] == ["python", "eval/run_goals.py"] and args.checkpoint:
            from baselines.checkpoints import read_checkpoint

            config = read_checkpoint(ROOT / args.checkpoint)["config"]  # committed, and a readable checkpoint
            task = config["task"]
            assert task == "lift-barrier" and f"**pixel {config['algo'].upper()}**" in readme  # what the README says it is
            stem = str(Path(args.out).with_suffix(""))
            for said in (args.checkpoint, f"{args.episodes} episodes", f"`{stem}.{{json,csv}}`",
                         f"`{args.video_dir}/{task}_ep0.mp4`"):
                assert said in readme, said  # what the README says the demo does and writes
        if argv[:2] == ["mango", "rollout"] and args.video:
            assert f"`{args.video}`" in readme


class _Parsed(Exception):
    def __init__(self, namespace):
        self.namespace = namespace


_BENCHMARKS = {}


def _benchmark_args(argv, capsys):
    """Parse a documented ``python benchmarks/X.py ...`` with X's own argparse parser, in this process, and
    stop X before it measures anything. A placeholder value (NAME, N, PATH) becomes a valid one of its flag."""
    script = argv[1]
    if script not in _BENCHMARKS:
        assert (ROOT / script).is_file(), f"{script} does not exist"
        spec = importlib.util.spec_from_file_location(f"_bench_{Path(script).stem}", ROOT / script)
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
        _BENCHMARKS[script] = module
    real = argparse.ArgumentParser.parse_args

    def parse(parser, args=None, namespace=None):
        args = list(argv[2:])
        for i, a in enumerate(args[1:], 1):
            action = parser._option_string_actions.get(args[i - 1])
            if action is not None and action.nargs is None and re.fullmatch(r"[A-Z][A-Z_]*", a):
                args[i] = str(action.choices[0]) if action.choices else "1" if action.type in (int, float) else a
        raise _Parsed(real(parser, args, namespace))

    try:
        with mock.patch.object(argparse.ArgumentParser, "parse_args", parse):
            _BENCHMARKS[script].main()
    except _Parsed as parsed:
        return parsed.namespace
    except SystemExit:
        raise AssertionError(f"{' '.join(argv)}: {capsys.readouterr().err}") from None
    raise AssertionError(f"{script} ran without parsing its arguments")


def _code_span_benchmarks():
    """``python benchmarks/...`` in the docs' prose and tables (code spans), as (where, argv)."""
    out = []
    for doc in DOCS:
        text = doc.read_text()
        for m in re.finditer(r"`(python benchmarks/[^`]+)`", text):
            line = re.sub(r"\[(--[^\]]*)\]", r"\1", m.group(1))
            out.append((f"{doc.relative_to(ROOT)}:{text[:m.start()].count(chr(10)) + 1}", shlex.split(line)))
    return out


def _check_copy(index):
    """A documented `cp` copies what an earlier command of the same page wrote (its --out folder, or a file the
    command says it writes there); a copy into assets/ lands where the code loads its default from."""
    where, argv = COMMANDS[index]
    src, dst = argv[-2], argv[-1]
    page = where.split(":")[0]
    folder = src if "-r" in argv else str(Path(src).parent)
    writers = [a for w, a in COMMANDS[:index] if w.split(":")[0] == page and "--out" in a
               and a[a.index("--out") + 1] == folder]
    assert writers, f"{where}: `cp {src}`: no earlier command on the page writes {folder}"
    writer = writers[-1]
    if "-r" not in argv:
        module = importlib.import_module(cli.COMMANDS[writer[1]])
        assert Path(src).name in inspect.getsource(module), f"{where}: `{' '.join(writer)}` does not write {src}"
    if dst.startswith("assets/"):
        from mango_loco.expert import DEFAULT_CHECKPOINT
        from mango_loco.expert.learned_dribbler import DEFAULT_DRIBBLER

        dribble = writer[:2] == ["mango", "expert"] and "--task" in writer and writer[writer.index("--task") + 1] == "dribble"
        assert (ROOT / dst).resolve() == (DEFAULT_DRIBBLER if dribble else DEFAULT_CHECKPOINT).resolve(), where


def _check(argv, capsys, index=None):
    if argv[0] == "make":
        _check_make(argv[1], capsys)
        return
    if argv[0] == "cp":
        _check_copy(index)
        return
    if argv[0] == "python" and argv[1].startswith(("benchmarks/", "scripts/")):
        _benchmark_args(argv, capsys)
        return
    try:
        args = _parse(argv)
    except SystemExit:
        raise AssertionError(capsys.readouterr().err) from None
    if argv[:2] == ["mango", "train"] and not args.resume and args.dataset:
        from mango_loco.tasks import LOCO_TASKS, default_conf
        from mango_manip import TASKS
        from mangobench.commands.train import _kv

        if args.dataset in LOCO_TASKS or args.dataset in TASKS:
            conf = default_conf(args.dataset, args.agent_conf) if args.dataset in LOCO_TASKS else None
            over = {"steps": args.steps, "batch_size": args.batch_size, "hidden": args.hidden, "layers": args.layers,
                    "precision": args.precision, **dict(_kv(s) for s in args.set)}
            training.resolve_config(args.dataset, conf, args.algo, args.dataset, over)


@pytest.mark.parametrize("index", range(len(COMMANDS)), ids=[f"{w}:{' '.join(a)[:40]}" for w, a in COMMANDS])
def test_every_documented_command_parses(index, capsys):
    _check(COMMANDS[index][1], capsys, index)


BENCHMARK_SPANS = _code_span_benchmarks()


@pytest.mark.parametrize("where,argv", BENCHMARK_SPANS, ids=[f"{w}:{' '.join(a)[7:47]}" for w, a in BENCHMARK_SPANS])
def test_every_benchmark_command_in_the_prose_parses(where, argv, capsys):
    _benchmark_args(argv, capsys)


def _put(argv, flag, value, append=True):
    if flag in argv:
        argv[argv.index(flag) + 1] = str(value)
    elif append:
        argv += [flag, str(value)]


def _shrunk(argv):
    """The same command at a size that runs in seconds; what it exercises is unchanged."""
    a = list(argv)
    what = a[1] if a[0] == "mango" else "run_goals"
    if what == "train" and "--resume" in a:
        _put(a, "--steps", 4, append=False)
    elif what == "train":
        pixels = a[a.index("--dataset") + 1] in ("lift-barrier", "place-food")
        _put(a, "--steps", 2)
        _put(a, "--batch-size", 2 if pixels else 8)  # a pixel step at the documented network sizes is the cost
        _put(a, "--final-eval-episodes", 0 if pixels else 1)
        _put(a, "--eval-every", 1, append=False)
        _put(a, "--eval-episodes", 1, append=False)
        _put(a, "--eval-max-steps", 10)
        _put(a, "--save-every", 1)
        _put(a, "--log-every", 1)
        a.append("--no-progress")
    elif what in ("eval", "run_goals", "rollout"):
        _put(a, "--episodes", 1)
        _put(a, "--max-steps", 10)
    elif what == "datagen":
        _put(a, "--episodes", 2)
        _put(a, "--steps", 30)
        a += ["--no-progress", "--overwrite"]  # the scratch data folder holds the tasks' tiny datasets already
    elif what == "devdata":
        _put(a, "--episodes", 2)
    elif what == "expert" and a[2] == "train":
        _put(a, "--steps", 90 if "--resume" in a else 60)
        if "--resume" not in a:
            _put(a, "--learning-starts", 20)
            _put(a, "--batch-size", 16)
            _put(a, "--eval-every", 30, append=False)
            _put(a, "--eval-episodes", 1)
    elif what == "expert":
        _put(a, "--episodes", 1)
        _put(a, "--max-steps", 30)
    return a


@pytest.fixture(scope="module")
def scratch(tmp_path_factory, small_lift_barrier):
    """A working folder and a data folder with tiny real datasets of the tasks the docs train on by name."""
    from mango_loco.datagen import generate

    root = tmp_path_factory.mktemp("docs")
    data = root / "data"
    data.mkdir()
    shutil.copy(small_lift_barrier, data / "lift-barrier.hdf5")
    generate("pointmaze-medium-navigate-v0", episodes=4, steps=200, val_episodes=1, out=data / "pointmaze-medium-navigate-v0.hdf5",
             progress=False)
    generate("antmaze-medium-navigate-v0", episodes=2, steps=60, val_episodes=1, out=data / "antmaze-medium-navigate-v0.hdf5",
             progress=False)
    (root / "work" / "runs").mkdir(parents=True)
    for split in ("", "-val"):  # datasets.md reads runs/my.hdf5 under 4x2
        shutil.copy(data / f"antmaze-medium-navigate-v0{split}.hdf5", root / "work" / "runs" / f"my{split}.hdf5")
    return root / "work", data


def test_documented_commands_run_shrunk(scratch, monkeypatch, capsys):
    work, data = scratch
    monkeypatch.chdir(work)
    monkeypatch.setenv("MANGOBENCH_DATA", str(data))
    threads, ran = torch.get_num_threads(), 0
    for where, argv in COMMANDS:
        if _why_not_run(argv) is not None:
            continue
        if argv[0] == "cp":
            shutil.copytree(argv[-2], argv[-1]) if "-r" in argv else shutil.copy(argv[-2], argv[-1])
            continue
        a = _shrunk(argv)
        code = cli.main(a[1:]) if a[0] == "mango" else run_goals.main(a[2:])
        torch.set_num_threads(threads)  # `--threads 1` is process-wide: the next command gets the cores back
        err = capsys.readouterr().err
        assert code == 0, f"{where}: {' '.join(a)}\n{err[-2000:]}"
        ran += 1
    assert ran >= 25


DTYPES = ("uint8", "float32", "float64", "int64", "bool")


def _said_values(value):
    """The arrays a commented expression shows: its value, or each of a tuple of arrays; a (shape, dtype) pair
    (``x.shape, x.dtype``) is one array's description."""
    if isinstance(value, tuple) and len(value) == 2 and isinstance(value[0], tuple) and isinstance(value[1], np.dtype):
        return [types.SimpleNamespace(shape=value[0], dtype=value[1])]
    return list(value) if isinstance(value, tuple) else [value]


def _check_comment(value, comment: str, sizes: dict) -> int:
    """Check what ``comment`` says ``value`` is; the number of claims checked. Claims: a leading shape
    ``(T, 29)`` (a name is a size, the same throughout the block), dtype names, ``HxW`` (an image's size), a
    leading ``Box(...)`` (a gymnasium space), ``PettingZoo ParallelEnv``, ``N ... actions`` (an action's size)."""
    import gymnasium
    from pettingzoo import ParallelEnv

    text, checked = comment.lstrip("#").strip(), 0
    shape = re.match(r"\(((?:\s*\w+\s*,)*\s*\w+\s*,?)\)", text)
    if shape and not text.startswith("(+"):
        dims = [d.strip() for d in shape.group(1).split(",") if d.strip()]
        for v in _said_values(value):
            assert len(v.shape) == len(dims), (text, v.shape)
            for d, n in zip(dims, v.shape):
                assert (int(d) if d.isdigit() else sizes.setdefault(d, n)) == n, (text, v.shape, sizes)
        checked += 1
    for name in DTYPES:
        if re.search(rf"\b{name}\b", text):
            assert all(np.dtype(v.dtype) == np.dtype(name) for v in _said_values(value)), (text, value)
            checked += 1
    size = re.search(r"\b(\d+)x(\d+)\b", text)
    if size:
        assert tuple(np.shape(value))[:2] == (int(size.group(1)), int(size.group(2))), (text, np.shape(value))
        checked += 1
    if text.startswith("Box("):
        depth, end = 0, 0
        for end, c in enumerate(text):
            depth += {"(": 1, ")": -1}.get(c, 0)
            if depth == 0 and c == ")":
                break
        assert value == eval("gymnasium.spaces." + text[:end + 1], {"gymnasium": gymnasium}), (text, value)
        checked += 1
    if text.startswith("PettingZoo ParallelEnv"):
        assert isinstance(value, ParallelEnv), (text, type(value))
        checked += 1
    actions = re.match(r"(\d+) [\w -]*?actions\b", text)
    if actions:
        assert np.shape(value) == (int(actions.group(1)),), (text, np.shape(value))
        checked += 1
    return checked


def run_checking_comments(code: str, where: str) -> int:
    """Run a python block statement by statement; check what the comment on each expression (or on a plain
    ``name = ...``) says its value is. Returns the number of claims checked."""
    comments = {t.start[0]: t.string for t in tokenize.generate_tokens(io.StringIO(code).readline)
                if t.type == tokenize.COMMENT}
    namespace, sizes, checked = {"__name__": "__docs__"}, {}, 0
    for stmt in ast.parse(code).body:
        comment = comments.get(stmt.end_lineno, "")
        if isinstance(stmt, ast.Expr):
            value = eval(compile(ast.Expression(stmt.value), where, "eval"), namespace)
        else:
            exec(compile(ast.Module([stmt], []), where, "exec"), namespace)
            single = isinstance(stmt, ast.Assign) and len(stmt.targets) == 1 and isinstance(stmt.targets[0], ast.Name)
            if not single:
                continue
            value = namespace[stmt.targets[0].id]
        if comment:
            checked += _check_comment(value, comment, sizes)
    return checked


@pytest.mark.parametrize("where,code", list(_blocks("python")), ids=[w for w, _ in _blocks("python")])
def test_python_examples_run_and_their_values_are_as_commented(where, code, scratch, monkeypatch):
    work, data = scratch
    monkeypatch.chdir(work)
    monkeypatch.setenv("MANGOBENCH_DATA", str(data))
    assert run_checking_comments(code, where) >= 1, f"{where}: no comment says what a value is (a shape, a dtype, ...)"


def test_the_comment_checker_catches_a_wrong_claim():
    import numpy  # noqa: F401  (the blocks below import it themselves)

    assert run_checking_comments("import numpy as np\nx = np.zeros((5, 3), np.float32)\nx  # (T, 3) float32\n", "ok") == 2
    for wrong in ("x  # (T, 4)", "x  # (5, 3) uint8", "x, x[:4]  # (T, 3)", "x  # 5x4 image"):
        with pytest.raises(AssertionError):
            run_checking_comments(f"import numpy as np\nx = np.zeros((5, 3), np.float32)\n{wrong}\n", wrong)


def test_the_add_an_algorithm_guide_runs_end_to_end(tmp_path, monkeypatch, capsys):
    """docs/adding-an-algorithm.md as a developer follows it: its file written as a module of ``baselines``, its
    registry lines applied (first without the preset: one line naming presets.py), then its commands, shrunk:
    datagen, train, run_goals.py and mango report, which lists the new method."""
    import sys

    import baselines
    from baselines import algos, presets

    module_code, algo_line, preset_line = [code for _, code in _blocks("py", [GUIDE])]
    name, module, cls = re.fullmatch(r'\s*"(\w+)": \("([\w.]+)", "(\w+)"\),\s*', algo_line).groups()
    preset_name, preset_fn = re.fullmatch(r'\s*"(\w+)": (\w+),\s*', preset_line).groups()
    assert preset_name == name and module.startswith("baselines.")
    folder = tmp_path / "guide"
    folder.mkdir()
    (folder / f"{module.split('.')[-1]}.py").write_text(module_code)
    monkeypatch.setattr(baselines, "__path__", [*baselines.__path__, str(folder)])  # baselines/NAME.py, as written
    monkeypatch.delitem(sys.modules, module, raising=False)
    monkeypatch.setitem(algos.ALGO_CLASSES, name, (module, cls))
    work = tmp_path / "work"
    work.mkdir()
    monkeypatch.chdir(work)
    monkeypatch.setenv("MANGOBENCH_DATA", str(tmp_path / "data"))
    commands = [argv for _, argv in _commands([GUIDE])]
    assert [a[:2] for a in commands] == [["mango", "datagen"], ["mango", "train"], ["python", "eval/run_goals.py"],
                                         ["mango", "report"]]
    assert cli.main(_shrunk(commands[0])[1:]) == 0
    capsys.readouterr()
    assert cli.main(_shrunk(commands[1])[1:]) == 2  # registered, its preset not yet written
    (line,) = capsys.readouterr().err.strip().splitlines()
    assert "baselines/presets.py" in line and repr(name) in line, line
    monkeypatch.setitem(presets.PRESETS, name, getattr(presets, preset_fn))
    threads = torch.get_num_threads()
    for argv in commands[1:]:
        a = _shrunk(argv)
        code = cli.main(a[1:]) if a[0] == "mango" else run_goals.main(a[2:])
        torch.set_num_threads(threads)
        assert code == 0, f"{' '.join(a)}\n{capsys.readouterr().err[-2000:]}"
    run = Path(commands[1][commands[1].index("--out") + 1])
    config = json.loads((run / "config.json").read_text())
    assert config["algo"] == name and config["agent"]["huber_delta"] == 0.5  # its own setting, from --set
    report = Path(commands[3][commands[3].index("--out") + 1]) / "report.md"
    assert f"| {name} |" in report.read_text() or f" {name} " in report.read_text()
    assert name in cli.build_parser()._subparsers._group_actions[0].choices["train"].format_help()  # from the registry
