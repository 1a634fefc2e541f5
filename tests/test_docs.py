"""The examples in README.md and docs/ run as written, so the docs cannot drift from the code.

Every command of every ``bash`` block is parsed by the real parser (and `mango train`'s settings resolved
against the presets); the commands that finish in seconds once shrunk (fewer steps, episodes and env steps)
are run, in document order, in one scratch folder whose data folder holds tiny real datasets; every
``python`` block is run as it stands. What is not run says why in ``NOT_RUN``.
"""

from __future__ import annotations

import argparse
import re
import shlex
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from baselines import train as training
from eval import run_goals
from mangobench import cli

ROOT = Path(__file__).resolve().parents[1]
DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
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
    "mango report": "its runs are not evaluated in the docs (final evaluation 0); tests/test_report.py runs it",
    "python benchmarks/": "a speed measurement; its flags are checked against its --help",
    "cp runs/expert": "copies into assets/",
}


def _blocks(lang: str):
    for doc in DOCS:
        text = doc.read_text()
        for m in re.finditer(r"^```(\w*)\n(.*?)^```", text, re.S | re.M):
            if m.group(1) == lang:
                yield f"{doc.relative_to(ROOT)}:{text[:m.start()].count(chr(10)) + 2}", m.group(2)


def _commands():
    """(where, argv) for each command of the bash blocks; `[--opt X]` (optional parts) are kept, unbracketed."""
    out = []
    for where, block in _blocks("bash"):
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


_HELP = {}


def _check(argv, capsys):
    if argv[0] == "make":
        assert argv[1] in re.findall(r"^(\w[\w-]*):", (ROOT / "Makefile").read_text(), re.M)
        return
    if argv[0] == "cp":
        return
    if argv[0] == "python" and argv[1].startswith("benchmarks/"):
        if argv[1] not in _HELP:
            _HELP[argv[1]] = subprocess.run([sys.executable, str(ROOT / argv[1]), "--help"], capture_output=True,
                                            text=True, timeout=120, cwd=ROOT).stdout
        flags = [a for a in argv[2:] if a.startswith("--")]
        assert all(f in _HELP[argv[1]] for f in flags), (flags, _HELP[argv[1]])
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


@pytest.mark.parametrize("where,argv", COMMANDS, ids=[f"{w}:{' '.join(a)[:40]}" for w, a in COMMANDS])
def test_every_documented_command_parses(where, argv, capsys):
    _check(argv, capsys)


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
        _put(a, "--batch-size", 8)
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
        a.append("--no-progress")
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


@pytest.mark.parametrize("where,code", list(_blocks("python")), ids=[w for w, _ in _blocks("python")])
def test_python_examples_run(where, code, scratch, monkeypatch):
    work, data = scratch
    monkeypatch.chdir(work)
    monkeypatch.setenv("MANGOBENCH_DATA", str(data))
    exec(compile(code, where, "exec"), {"__name__": "__docs__"})
