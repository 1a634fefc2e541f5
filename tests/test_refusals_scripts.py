"""scripts/ and benchmarks/ are commands too: a bad argument is one line naming it, exit code 2, before any
work and with nothing written; `--help` prints; a failed benchmark leaves no half-made output behind."""

import importlib.util
import subprocess
from pathlib import Path

import numpy as np
import pytest

from mangobench.commands import run_script
from test_refusals import finished_run  # noqa: F401  (a 3-step pointmaze run)
from test_refusals_audit import tree

ROOT = Path(__file__).resolve().parents[1]


def load_script(path: str):
    """A script or benchmark as a module of its own name-space (``bench_x``), as its command line runs it."""
    file = ROOT / path
    spec = importlib.util.spec_from_file_location(f"bench_{file.stem}", file)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def refused_by(main, prog, argv, capsys, *needles):
    """``main(argv)`` under the command contract exits 2 with one line holding every needle; returns it."""
    try:
        code = run_script(main, prog, [str(a) for a in argv])
    except SystemExit as exc:  # argparse's one line
        code = exc.code
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1 and "Traceback" not in err, err
    assert err.startswith(f"{prog}: error: "), err
    for needle in needles:
        assert str(needle) in err, err
    return err


def no_work(*args, **kwargs):
    raise AssertionError("the work started; the input should have been refused before it")


# ---------------------------------------------------------------------------------- lift_barrier_credit.py


@pytest.fixture(scope="module")
def credit_script():
    return load_script("scripts/lift_barrier_credit.py")


@pytest.mark.parametrize("argv,needles", [
    (["--episodes", 0], ["argument --episodes: must be >= 1, got 0"]),
    (["--seed", -1], ["argument --seed: must be >= 0, got -1"]),
    (["--max-steps", 0], ["argument --max-steps: must be >= 1, got 0"]),
    (["--max-steps", 600], ["--max-steps 600: a lift-barrier episode lasts at most 500 steps"]),
    (["--checkpoint", "missing.pt"], ["no checkpoint at missing.pt"]),
    (["--checkpoint", "garbage.pt"], ["garbage.pt is not a readable checkpoint"]),
    (["--save-states", "garbage.pt/states.npz"], ["--save-states garbage.pt/states.npz: garbage.pt is a file"]),
])
def test_lift_barrier_credit_refuses_bad_arguments_before_the_episodes(argv, needles, credit_script, tmp_path,
                                                                       monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "garbage.pt").write_bytes(np.random.default_rng(0).bytes(512))
    monkeypatch.setattr(credit_script, "record", no_work)
    refused_by(credit_script.main, "lift_barrier_credit.py", argv, capsys, *needles)
    assert tree(tmp_path) == ["garbage.pt"]


def test_lift_barrier_credit_refuses_another_tasks_agent(credit_script, finished_run, monkeypatch, capsys):  # noqa: F811
    monkeypatch.setattr(credit_script, "record", no_work)
    refused_by(credit_script.main, "lift_barrier_credit.py", ["--checkpoint", finished_run], capsys,
               "holds a pointmaze-medium-navigate-v0 agent", "evaluates lift-barrier agents")


def test_lift_barrier_credit_finds_its_default_agent_from_any_folder(credit_script, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    called = {}

    def record(policy, episodes, seed, max_steps, exclude):
        called.update(episodes=episodes, max_steps=max_steps)
        raise KeyboardInterrupt  # the agent loaded: the episodes would start here

    monkeypatch.setattr(credit_script, "record", record)
    with pytest.raises(KeyboardInterrupt):
        credit_script.main(["--episodes", "1", "--max-steps", "500"])
    assert called == {"episodes": 1, "max_steps": 500} and tree(tmp_path) == []


# ---------------------------------------------------------------------------------------- plot_metrics.py


@pytest.fixture(scope="module")
def plot_script():
    return load_script("scripts/plot_metrics.py")


def test_plot_metrics_checks_its_output_before_reading_the_runs(plot_script, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "a_file").write_text("")
    (tmp_path / "plots").mkdir()
    monkeypatch.setattr(plot_script, "read_metrics", no_work)
    for out, needle in [("a_file/x.png", "a_file is a file, not a folder"), ("plots", "--out plots is a folder"),
                        ("figure", "--out figure: name the image with one of .png"),
                        ("/proc/x.png", "cannot write in /proc")]:
        refused_by(plot_script.main, "plot_metrics.py", ["run", "--out", out], capsys, needle)
    assert tree(tmp_path) == ["a_file", "plots"]


@pytest.mark.parametrize("csv_text,needle", [
    ("a,b\n1,2\n", "metrics.csv: no 'step' column (columns: a, b)"),
    ("step,dp/loss\n1,0.5\n2,zz\n", "metrics.csv, line 3: dp/loss is 'zz', not a number"),
    ("step,dp/loss\nten,0.5\n", "metrics.csv, line 2: step is 'ten', not an integer"),
])
def test_plot_metrics_names_the_file_and_cell_of_a_bad_metrics_csv(csv_text, needle, plot_script, tmp_path, capsys):
    (tmp_path / "run").mkdir()
    (tmp_path / "run" / "metrics.csv").write_text(csv_text)
    assert plot_script.main([str(tmp_path / "run"), "--keys", "dp/loss", "--out", str(tmp_path / "x.png")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and needle in err and "KeyError" not in err, err
    assert not (tmp_path / "x.png").exists()


# ------------------------------------------------------------------------------------------- benchmarks/


@pytest.fixture(scope="module")
def train_step():
    return load_script("benchmarks/train_step.py")


@pytest.mark.parametrize("argv,needle", [
    (["--steps", 0], "argument --steps: must be >= 1, got 0"),
    (["--repeats", 0], "argument --repeats: must be >= 1, got 0"),
    (["--threads", -2], "argument --threads: must be >= 0, got -2"),
    (["--algos", "ihiql,bogus"], "argument --algos: unknown algorithm 'bogus'; choose among gcmbc"),
    (["--precision", "fp16"], "argument --precision: unknown precision 'fp16'; choose among auto, fp32, bf16"),
    (["--pixels", "--pixel-batches", "256,0"], "argument --pixel-batches: must be >= 1, got 0"),
    (["--dp-batch", 0], "argument --dp-batch: must be >= 1, got 0"),
])
def test_train_step_refuses_bad_arguments_before_building_anything(argv, needle, train_step, monkeypatch, capsys):
    for name in ("build_variants", "compare_algos", "matmul_peak", "setup"):
        monkeypatch.setattr(train_step, name, no_work)
    refused_by(train_step.main, "train_step.py", argv, capsys, needle)


@pytest.mark.parametrize("path,first_work,argv,needle", [
    ("benchmarks/env_step.py", "make_env", ["--steps", 0], "argument --steps: must be >= 1, got 0"),
    ("benchmarks/env_step.py", "make_env", ["--frames", 0], "argument --frames: must be >= 1, got 0"),
    ("benchmarks/datagen.py", "raw_rate", ["--steps", 0], "argument --steps: must be >= 1, got 0"),
    ("benchmarks/datagen.py", "raw_rate", ["--name", "lift-barrier"], "argument --name: invalid choice: 'lift-barrier'"),
    ("benchmarks/light_meshes.py", "dataset_states", ["--states", 0], "argument --states: must be >= 1, got 0"),
    ("benchmarks/light_meshes.py", "dataset_states", ["--png", "a_file/x.png"], "a_file is a file, not a folder"),
    ("benchmarks/manip_step.py", "time_rounds", ["--steps", 0], "argument --steps: must be >= 1, got 0"),
    ("benchmarks/manip_step.py", "time_rounds", ["--eval-max-steps", 501], "a lift-barrier episode lasts at most 500"),
])
def test_benchmarks_refuse_bad_arguments_in_one_line(path, first_work, argv, needle, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "a_file").write_text("")
    bench = load_script(path)
    monkeypatch.setattr(bench, first_work, no_work)
    monkeypatch.setattr("mango_manip.make_env", no_work)
    refused_by(bench.main, Path(path).name, argv, capsys, needle)
    assert tree(tmp_path) == ["a_file"]


def test_pixel_step_help_prints_its_options(monkeypatch, capsys):
    import runpy

    monkeypatch.syspath_prepend(str(ROOT / "benchmarks"))
    monkeypatch.setattr("sys.argv", ["pixel_step.py", "--help"])
    with pytest.raises(SystemExit) as e:
        runpy.run_path(str(ROOT / "benchmarks" / "pixel_step.py"), run_name="__main__")
    out = capsys.readouterr().out
    assert e.value.code == 0 and "--pixel-batches" in out and "--dp-batch" in out, out


def test_gpu_bundle_leaves_no_folder_behind_when_it_fails(tmp_path, monkeypatch, capsys):
    bundle = load_script("benchmarks/gpu_bundle.py")
    data = tmp_path / "lift-barrier.hdf5"
    data.write_bytes(b"")
    monkeypatch.setattr(bundle, "find_file", lambda name: data)
    monkeypatch.setattr(bundle, "load", lambda *a: None)
    monkeypatch.setattr(bundle, "subset_dataset", lambda source, out, episodes: out.write_bytes(b"x" * 10) and out)

    def no_network(name, into):
        into.mkdir(parents=True)
        raise ValueError("pip could not download diffusers for Python 3.12")

    monkeypatch.setattr(bundle, "download_wheel", no_network)
    out = tmp_path / "bundle"
    refused_by(bundle.main, "gpu_bundle.py", ["--out", out], capsys, "pip could not download")
    assert not out.exists()
    out.mkdir()  # a folder the user had is theirs: kept
    refused_by(bundle.main, "gpu_bundle.py", ["--out", out], capsys, "pip could not download")
    assert out.is_dir()
    refused_by(bundle.main, "gpu_bundle.py", ["--episodes", 0], capsys, "argument --episodes: must be >= 1")


@pytest.mark.parametrize("argv", [["--device"], ["--device", "--tiny"], ["--device", ""]])
def test_gpu_check_device_needs_a_value(argv, tmp_path):
    out = subprocess.run(["bash", str(ROOT / "benchmarks" / "gpu_check.sh"), *argv], cwd=tmp_path,
                         capture_output=True, text=True, timeout=30, env={"PATH": "/usr/bin:/bin", "OUT": str(tmp_path / "out")})
    err = out.stderr.strip()
    assert out.returncode == 2 and err == "gpu_check.sh: --device needs a value: cpu or cuda (see gpu_check.sh --help)", err
    assert tree(tmp_path) == []


# ---------------------------------------------------------------------------------------- eval/run_goals.py


@pytest.mark.parametrize("task,per_goal", [("lift-barrier", ""), ("pointmaze-medium-navigate-v0", " per goal")])
def test_run_goals_records_at_most_the_episodes_it_runs_and_says_so_before_the_work(task, per_goal, tmp_path,
                                                                                     monkeypatch, capsys):
    import eval.evaluator as evaluator_module
    from mangobench.commands.evaluate import main as run_goals

    seen = {}

    def evaluate(policy, task, conf, episodes, seed, envs, video_dir, recorded, *args, **kwargs):
        seen.update(said=capsys.readouterr().out, episodes=episodes, recorded=recorded)
        raise ValueError("stopped before the evaluation")

    monkeypatch.setattr(evaluator_module, "evaluate", evaluate)
    videos = tmp_path / "videos"
    assert run_goals(["--policy", "random", "--task", task, "--episodes", "1", "--video-dir", str(videos),
                      "--video-episodes", "3"]) == 2
    assert seen == {"said": f"recording 1 episode{per_goal}: --video-episodes 3 is more than --episodes 1\n",
                    "episodes": 1, "recorded": 1}
    assert not videos.exists()


# ------------------------------------------------------------------------------------ expert_goal_times.py


@pytest.mark.parametrize("argv,needles", [
    (["place-fod"], ["unknown manipulation task 'place-fod'", "lift-barrier, place-food"]),
    (["place-food", "--seeds", 0], ["argument --seeds: must be >= 1, got 0"]),
    (["place-food", "--noise", -0.1], ["argument --noise: must be >= 0.0, got -0.1"]),
])
def test_expert_goal_times_refuses_bad_arguments_before_any_episode(argv, needles, capsys, monkeypatch):
    script = load_script("scripts/expert_goal_times.py")
    monkeypatch.setattr(script, "goal_times", no_work)
    refused_by(script.main, "expert_goal_times.py", argv, capsys, *needles)
