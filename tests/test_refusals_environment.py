"""The environment variables every entry point reads (MUJOCO_GL, MANGOBENCH_DATA, MANGOBENCH_CACHE): a bad
value is one line naming the variable and the fix, exit code 2, before any work and with nothing written."""

import os
import subprocess
import sys
from pathlib import Path

import pytest

from mangobench.cli import main
from mangobench.commands.evaluate import main as run_goals
from test_refusals_audit import POINT, refused, tree

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture
def no_work(monkeypatch):
    """A command that gets past its checks fails the test."""
    import mangobench.commands.datagen as datagen_command
    import mangobench.commands.envs as envs_command

    def work(*args, **kwargs):
        raise AssertionError("the command ran; the environment should have been refused before it")

    monkeypatch.setattr(envs_command, "run", work)
    monkeypatch.setattr(datagen_command, "run", work)


@pytest.mark.parametrize("entry,argv", [(main, ["envs"]), (run_goals, ["--policy", "random", "--task", POINT])])
def test_an_unknown_mujoco_gl_is_one_line_naming_egl_and_osmesa(entry, argv, monkeypatch, capsys, no_work):
    monkeypatch.setenv("MUJOCO_GL", "nonsense")
    refused(argv, capsys, "MUJOCO_GL='nonsense'", "MUJOCO_GL=egl", "MUJOCO_GL=osmesa", entry=entry)


def test_a_script_refuses_an_unknown_mujoco_gl_before_importing_mujoco(tmp_path):
    # the check runs at the script's import, so only a fresh process shows it
    out = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "env_step.py"), "--steps", "1"], cwd=tmp_path,
                         capture_output=True, text=True, timeout=120,
                         env={**os.environ, "MUJOCO_GL": "nonsense", "PYTHONPATH": str(ROOT)})
    err = out.stderr.strip()
    assert out.returncode == 2 and len(err.splitlines()) == 1 and "Traceback" not in err, err
    assert err.startswith("env_step.py: error: MUJOCO_GL='nonsense'") and "osmesa" in err, err
    assert out.stdout == "" and tree(tmp_path) == []


@pytest.mark.parametrize("variable,hint", [("MANGOBENCH_DATA", "unset: ~/.mangobench/data"),
                                           ("MANGOBENCH_CACHE", "MANGOBENCH_CACHE=off")])
@pytest.mark.parametrize("below", ["", "sub"])
def test_a_data_or_cache_variable_naming_a_file_is_one_line(variable, hint, below, tmp_path, monkeypatch, capsys,
                                                             no_work):
    a_file = tmp_path / "a_file"
    a_file.write_text("")
    monkeypatch.setenv(variable, str(a_file / below) if below else str(a_file))
    refused(["datagen", POINT, "--episodes", 1, "--out", tmp_path / "d.hdf5"], capsys, variable, str(a_file),
            "is a file, not a folder", hint)
    assert tree(tmp_path) == ["a_file"]


def test_the_library_says_the_same_where_no_entry_point_checked(tmp_path, monkeypatch):
    from mango_core.paths import cache_dir, task_file

    monkeypatch.setenv("MANGOBENCH_DATA", str(tmp_path / "x.hdf5"))
    (tmp_path / "x.hdf5").write_text("")
    with pytest.raises(ValueError, match="MANGOBENCH_DATA=.*x.hdf5 is a file, not a folder"):
        task_file(POINT)
    monkeypatch.setenv("MANGOBENCH_CACHE", "OFF")
    assert cache_dir() is None
    monkeypatch.setenv("MANGOBENCH_CACHE", str(tmp_path / "cache"))  # missing: made on the first write
    assert cache_dir() == tmp_path / "cache"
