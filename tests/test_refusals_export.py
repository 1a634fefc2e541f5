"""`mango export` loses nothing: it never replaces a run's training checkpoint, and writes neither over an
existing file nor into a run folder unless given --overwrite; a run whose checkpoint is an export is refused by
`mango train --resume` in one line. Each refusal comes before any work and leaves the disk as it was."""

import shutil

import pytest

from conftest import train_run
from mangobench.cli import main
from test_refusals_audit import refused

POINT = "pointmaze-medium-navigate-v0"


def snapshot(root):
    """Every file under ``root`` with its bytes: what a refusal must leave as it was."""
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


@pytest.fixture(scope="module")
def run(pm_file, tmp_path_factory):
    """A 2-step GCMBC run on the real pointmaze data: a run folder with a training checkpoint."""
    from baselines import train as training

    out = tmp_path_factory.mktemp("export") / "run"
    config = training.resolve_config(str(pm_file), "2x1", "gcmbc", POINT, {
        "steps": 2, "batch_size": 4, "hidden": 16, "layers": 1, "final_eval_episodes": 0, "log_every": 1})
    train_run(config, out, progress=False)
    return out


@pytest.fixture
def work(run, tmp_path):
    """A copy of the run in ``tmp_path/run``: the tests may damage it."""
    shutil.copytree(run, tmp_path / "run")
    return tmp_path / "run"


def test_export_never_replaces_the_runs_checkpoint(work, capsys):
    before = snapshot(work.parent)
    for out in (work / "checkpoint.pt", work / "." / "checkpoint.pt"):
        for extra in ([], ["--overwrite"]):
            refused(["export", work, out, *extra], capsys, out, "training checkpoint", "could no longer resume",
                    "outside the run folder")
    other = work.parent / "other"  # another run's checkpoint, given as the output of this run's export
    shutil.copytree(work, other)
    refused(["export", work, other / "checkpoint.pt", "--overwrite"], capsys, "training checkpoint")
    shutil.rmtree(other)
    assert snapshot(work.parent) == before


def test_export_into_a_run_folder_or_over_a_file_needs_overwrite(work, capsys):
    inside, existing = work / "agent.pt", work.parent / "agent.pt"
    existing.write_bytes(b"someone's file")
    before = snapshot(work.parent)
    refused(["export", work, inside], capsys, inside, f"inside the run folder {work}", "--overwrite")
    refused(["export", work, work / "exports" / "agent.pt"], capsys, "inside the run folder", "--overwrite")
    refused(["export", work, existing], capsys, existing, "exists", "--overwrite")
    assert snapshot(work.parent) == before

    assert main(["export", str(work), str(existing), "--overwrite"]) == 0
    assert existing.read_bytes() != b"someone's file" and (work / "checkpoint.pt").read_bytes() == before["run/checkpoint.pt"]
    assert main(["export", str(work), str(inside), "--overwrite"]) == 0 and inside.is_file()


def test_resuming_a_run_whose_checkpoint_is_an_export_says_so(work, capsys):
    export = work.parent / "agent.pt"
    assert main(["export", str(work), str(export)]) == 0
    export.replace(work / "checkpoint.pt")  # what an export into the run's checkpoint used to leave
    before = snapshot(work.parent)
    refused(["train", "--out", work, "--resume", "--steps", 4], capsys, work / "checkpoint.pt", "is an export",
            "cannot be resumed", "--checkpoint")
    assert snapshot(work.parent) == before
