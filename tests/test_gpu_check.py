"""The prepared GPU check, run here at tiny sizes on the CPU, in a process that cannot import a simulator: the GPU
machine has PyTorch, h5py, imageio and matplotlib but no mujoco, robosuite, ogbench, PettingZoo or gymnasium."""

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SIMULATORS = ("mujoco", "robosuite", "ogbench", "pettingzoo", "gymnasium", "dm_control")


@pytest.fixture(scope="module")
def no_simulators(tmp_path_factory):
    """Environment variables for a subprocess in which importing any simulator raises ImportError."""
    site = tmp_path_factory.mktemp("no-simulators")
    (site / "sitecustomize.py").write_text(textwrap.dedent(f"""
        import importlib.abc, sys

        class NoSimulators(importlib.abc.MetaPathFinder):
            def find_spec(self, name, path=None, target=None):
                if name.split(".")[0] in {SIMULATORS!r}:
                    raise ImportError(f"{{name}} is not installed on the GPU machine")

        sys.meta_path.insert(0, NoSimulators())
    """))
    env = {**os.environ, "PYTHONPATH": f"{site}{os.pathsep}{ROOT}", "MUJOCO_GL": "egl"}
    probe = subprocess.run([sys.executable, "-c", "import mujoco"], env=env, capture_output=True, text=True)
    assert probe.returncode != 0 and "not installed on the GPU machine" in probe.stderr  # the blocker holds
    return env


def test_gpu_check_runs_at_tiny_sizes_on_the_cpu_without_any_simulator(small_lift_barrier, tmp_path, no_simulators):
    """Every step of the script, and so `mango train` on a dataset file and `mango export`, runs in a process
    where importing a simulator fails."""
    python = os.path.relpath(sys.executable, ROOT)  # relative, as `PYTHON=.venv/bin/python benchmarks/gpu_check.sh`
    env = {**no_simulators, "PYTHON": python, "DATA": str(small_lift_barrier), "RESULTS": str(tmp_path / "out"),
           "WORK": str(tmp_path / "work"), "BUNDLE": str(tmp_path / "no-bundle"), "ALGOS": "gcmbc,dp"}
    done = subprocess.run(["bash", str(ROOT / "benchmarks" / "gpu_check.sh"), "--device", "cpu", "--tiny"], env=env,
                          capture_output=True, text=True, cwd=ROOT, timeout=600)
    log = done.stdout
    assert done.returncode == 0 and "gpu_check.sh:" not in log, (log + done.stderr)[-3000:]  # no step failed
    for section in ("state training steps", "pixel training steps", "IHIQL on lift-barrier at Table 6's budget",
                    "the cost of --deterministic", "done in"):
        assert f"=== {section}" in log, section
    for algo in ("gcmbc", "dp"):  # each timed, state and pixels, in both precisions
        assert sum(line.startswith(f"{algo} ") and "fp32" in line for line in log.splitlines()) >= 2, algo
        assert sum(line.startswith(f"{algo} ") and "bf16" in line for line in log.splitlines()) >= 2, algo
    out = tmp_path / "out"
    summary = json.loads((out / "gpu_check.json").read_text())
    assert summary["finished"] and summary["step"] == summary["steps"] == 4 and summary["steps_per_s"] > 0
    assert "IHIQL Table 6: finished at step 4 of 4" in log
    assert sorted(p.name for p in out.iterdir()) == ["gpu_check.json", "gpu_check.log", "lb-ihiql-t6-config.json",
                                                     "lb-ihiql-t6-metrics.csv", "lb-ihiql-t6.pt"]
    assert (out / "gpu_check.log").read_text() == log
    assert sum("steps/s (last logged interval)" in line for line in log.splitlines()) == 2  # with and without

    from baselines.checkpoints import load_agent

    agent, config, step = load_agent(out / "lb-ihiql-t6.pt")  # the export comes back and loads for evaluation
    assert config["algo"] == "ihiql" and step == 4


def test_gpu_check_refuses_cuda_where_torch_sees_none(tmp_path, no_simulators):
    env = {**no_simulators, "PYTHON": sys.executable, "RESULTS": str(tmp_path / "out"), "WORK": str(tmp_path / "w"),
           "CUDA_VISIBLE_DEVICES": ""}  # no GPU visible, even on a machine that has one
    done = subprocess.run(["bash", str(ROOT / "benchmarks" / "gpu_check.sh")], env=env, capture_output=True, text=True,
                          cwd=ROOT, timeout=120)
    assert done.returncode == 2 and "torch sees no CUDA device; use --device cpu" in done.stdout + done.stderr
