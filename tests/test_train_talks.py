"""The trainer as a user meets it: its header, --precision auto, Ctrl-C during the final evaluation, finishing
that evaluation with --resume, and `mango report` on a run whose evaluation came from run_goals.py."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

os.environ.setdefault("MUJOCO_GL", "egl")

from baselines import runtime  # noqa: E402
from baselines import train as training  # noqa: E402
from mangobench.cli import main  # noqa: E402
from mangobench.commands import evaluate as run_goals  # noqa: E402
from mangobench.report import load_entry  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
TINY = ["--algo", "gcmbc", "--steps", "6", "--batch-size", "32", "--hidden", "16", "--layers", "1",
        "--save-every", "100", "--log-every", "2", "--threads", "1", "--no-progress"]


def test_auto_precision_is_bf16_only_where_bf16_is_native(monkeypatch, tmp_path):
    reads_cpuinfo = runtime.cpu_has_native_bf16
    for has, chosen in ((True, "bf16"), (False, "fp32")):
        monkeypatch.setattr(runtime, "cpu_has_native_bf16", lambda has=has: has)
        assert runtime.choose_precision("auto", "cpu") == chosen
        assert runtime.choose_precision("fp32", "cpu") == "fp32" and runtime.choose_precision("bf16", "cpu") == "bf16"
    monkeypatch.setattr(torch.cuda, "is_available", lambda: True)
    for native, chosen in ((True, "bf16"), (False, "fp32")):
        monkeypatch.setattr(torch.cuda, "is_bf16_supported", lambda native=native: native)
        assert runtime.choose_precision("auto", "cuda") == chosen
    info = tmp_path / "cpuinfo"
    for flags, native in (("fpu avx2 avx512f avx512bw", False), ("fpu avx2 avx512f avx512_bf16", True),
                          ("fpu avx2 amx_bf16 amx_tile", True), ("fpu avx2 fma", False)):
        info.write_text(f"processor\t: 0\nflags\t\t: {flags}\n")
        assert reads_cpuinfo(info) is native, flags  # AVX-512 alone emulates bfloat16
    assert reads_cpuinfo(tmp_path / "absent") is False


def test_the_machine_of_a_run_names_what_sets_cpus_of_one_model_apart(tmp_path, monkeypatch):
    from baselines.train import machine_name
    info = tmp_path / "cpuinfo"
    names = set()
    for simd, flags in (("AVX2", "fpu avx2 fma"), ("AVX512", "fpu avx2 avx512f"), ("AVX512", "fpu avx512f avx512_bf16")):
        monkeypatch.setattr(torch.backends.cpu, "get_cpu_capability", lambda simd=simd: simd)
        info.write_text(f"processor\t: 0\nmodel name\t: AMD EPYC\nflags\t\t: {flags}\n")
        name = machine_name("cpu", cpuinfo=info)
        assert name.startswith("AMD EPYC (") and f", {simd}" in name, name
        assert name.endswith(", native bf16)") is ("avx512_bf16" in flags), name
        names.add(name)
    assert len(names) == 3  # the report groups runs by this name: the three must not be averaged together


@pytest.mark.parametrize("native", [False, True])
def test_a_run_records_what_auto_chose_and_its_header_says_so(pm_file, tmp_path, monkeypatch, capsys, native):
    monkeypatch.setattr(runtime, "cpu_has_native_bf16", lambda: native)
    run = tmp_path / "run"
    assert main(["train", "--dataset", str(pm_file), *TINY, "--final-eval-episodes", "0", "--out", str(run)]) == 0
    chosen = "bf16" if native else "fp32"
    assert json.loads((run / "config.json").read_text())["precision"] == chosen
    (header,) = [line for line in capsys.readouterr().out.splitlines() if line.startswith("train ")]
    why = "runs bfloat16 natively" if native else "has no native bfloat16"
    for said in ("train gcmbc on pointmaze-medium-navigate-v0 (2x1)", "preset gcmbc/pointmaze-medium-navigate-v0",
                 "6 steps x batch 32", f"precision {chosen} (auto: this CPU {why}", "1 thread,", f"run folder {run}"):
        assert said in header, (said, header)
    assert "changed: " in header and "steps" in header.split("changed: ")[1]  # what the run changed of its preset


def test_a_state_manipulation_run_is_compared_with_the_state_preset(tmp_path):
    """Its header lists what the user changed, not the pixel preset's encoder settings the state preset replaces."""
    state = training.resolve_config("place-food", "2x1arm", "gcmbc", "place-food", {"obs": "state", "steps": 10})
    header = training.header(state, tmp_path)
    assert "preset gcmbc/place-food from state (changed: steps)" in header, header
    pixels = training.resolve_config("place-food", "2x1arm", "gcmbc", "place-food", {"steps": 10})
    assert "preset gcmbc/place-food (changed: steps)" in training.header(pixels, tmp_path)


def _interrupted_run(pm_file, run: Path) -> tuple[int, str]:
    """`mango train` in its own process, sent SIGINT (what Ctrl-C sends) once its final evaluation has begun."""
    argv = [sys.executable, "-m", "mangobench.cli", "train", "--dataset", str(pm_file), *TINY,
            "--final-eval-episodes", "500", "--out", str(run)]
    env = {**os.environ, "PYTHONPATH": str(ROOT), "PYTHONWARNINGS": "ignore"}
    # as from a shell: an xdist worker ignores SIGINT, and a child would inherit that and never hear the Ctrl-C
    proc = subprocess.Popen(argv, cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    deadline = time.time() + 180
    while not (run / "checkpoint.pt").exists():  # written once, at the last step (--save-every 100)
        assert proc.poll() is None and time.time() < deadline, proc.communicate()
        time.sleep(0.1)
    time.sleep(1.5)  # into the evaluation: 2500 pointmaze episodes take minutes
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    return proc.returncode, err


def test_ctrl_c_during_the_final_evaluation_is_one_line_and_resume_finishes_it_as_an_uninterrupted_run(pm_file, tmp_path):
    run, whole = tmp_path / "run", tmp_path / "whole"
    code, err = _interrupted_run(pm_file, run)
    assert code == 130, err
    (line,) = err.strip().splitlines()  # one line, no traceback
    assert line.startswith("mango train: interrupted: trained 6 steps (saved)") and "final evaluation" in line, line
    assert f"mango train --out {run} --resume" in line
    assert (run / "checkpoint.pt").is_file() and not (run / "results.json").exists()

    # `mango report` takes the trained run beside its run_goals.py JSON
    short = ["--episodes", "2", "--max-steps", "60"]
    assert run_goals.main(["--run", str(run), *short, "--out", str(run / "goals.json"), "--no-progress"]) == 0
    entry = load_entry(run)
    assert (entry.steps, entry.batch_size, entry.episodes) == (6, 32, 2) and entry.machine != "unknown"
    assert entry.train_wall_s is not None and entry.curve == [(6, entry.mean)]
    (run / "goals.json").unlink()

    # --resume finishes the evaluation only; its size and episode length are not training settings
    finish = ["--final-eval-episodes", "2", "--eval-max-steps", "60", "--no-progress"]
    assert main(["train", "--out", str(run), "--resume", *finish]) == 0
    assert main(["train", "--dataset", str(pm_file), *TINY, *finish, "--out", str(whole)]) == 0
    resumed, straight = (json.loads((d / "results.json").read_text()) for d in (run, whole))
    assert resumed["step"] == straight["step"] == 6
    for r in (resumed, straight):
        r["final_eval"].pop("eval_wall_s")
    assert resumed["final_eval"] == straight["final_eval"] and resumed["final_eval"]["episodes"] == 2
    a, b = (torch.load(d / "checkpoint.pt", weights_only=False)["agent"] for d in (run, whole))
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)  # the same agent was evaluated
    assert (run / "eval.csv").read_text() == (whole / "eval.csv").read_text()
    config = json.loads((run / "config.json").read_text())
    assert (config["final_eval_episodes"], config["eval_max_steps"]) == (2, 60)  # the run records what ran


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_ctrl_c_during_training_saves_the_whole_step_and_resume_continues_bit_exactly(pm_file, tmp_path, capsys, sig):
    """A SIGINT (Ctrl-C) or SIGTERM (a scheduler's kill) arriving mid-step (here: raised from inside the third
    update) lets the step finish, saves it, and stops; --resume then ends where an uninterrupted run ends."""
    from baselines.gcmbc import GCMBC

    real, calls = GCMBC.update, []

    def update(self, batch):
        calls.append(1)
        if len(calls) == 3:
            os.kill(os.getpid(), sig)  # delivered to the trainer's handler, mid-update
        return real(self, batch)

    run, whole = tmp_path / "run", tmp_path / "whole"
    tiny = [*TINY, "--final-eval-episodes", "0"]
    # an xdist worker ignores SIGINT (a shell's Python raises on it); SIGTERM's default would end the worker
    before = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        GCMBC.update = update
        assert main(["train", "--dataset", str(pm_file), *tiny, "--out", str(run)]) == 130
    finally:
        GCMBC.update = real
    (line,) = capsys.readouterr().err.strip().splitlines()
    assert "stopped at step 3 of 6, checkpoint saved" in line and "--resume" in line, line
    assert training.read_checkpoint(run)["step"] == 3
    assert {s: signal.getsignal(s) for s in before} == before  # the handlers are put back
    assert main(["train", "--out", str(run), "--resume", "--no-progress"]) == 0
    assert main(["train", "--dataset", str(pm_file), *tiny, "--out", str(whole)]) == 0
    a, b = (torch.load(d / "checkpoint.pt", weights_only=False)["agent"] for d in (run, whole))
    assert all(torch.equal(a[k], b[k]) for k in a)
