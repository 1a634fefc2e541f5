"""`mango report`'s refusals: an output it cannot write, a run folder that mixes two runs' files, and values
that are not numbers, each one line naming the file (and key), exit code 2, before anything is written; and a
dataset spelled two ways is one setting."""

import json

import pytest
import torch

import mangobench.report as report_module
from mangobench.cli import main
from mangobench.report import group_entries, load_entry
from test_refusals_audit import refused, tree
from test_report import make_run

TASK = "lift-barrier"


@pytest.fixture
def run(tmp_path):
    return make_run(tmp_path, "gcmbc0", TASK, "gcmbc", 0, [0.5] * 5, 60)


def edit(path, change):
    data = json.loads(path.read_text())
    change(data)
    path.write_text(json.dumps(data))


@pytest.mark.parametrize("out,needle", [("a_file/report", "a_file is a file, not a folder"),
                                        ("/proc/mango-report", "cannot write in /proc"),
                                        ("", "--out is empty")])
def test_an_output_it_cannot_write_is_refused_before_the_runs_are_read(out, needle, run, tmp_path, capsys,
                                                                       monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "a_file").write_text("")
    monkeypatch.setattr(report_module, "load_entries", lambda *a: pytest.fail("the runs were read"))
    before = tree(tmp_path)
    refused(["report", run, "--out", out], capsys, "--out", needle)
    assert tree(tmp_path) == before  # no runs/report for --out ""


def _policy(name):
    return lambda data: data.update(policy=name)


def _final_eval_policy(name):
    return lambda data: data.update(final_eval={**data.get("final_eval", {}), "policy": name})


@pytest.mark.parametrize("file,change,needle", [
    ("goals.json", _policy("icrl"), "goals.json has policy 'icrl', but"),
    ("goals.json", lambda d: d.update(agent_conf="2x4"), "goals.json has agent_conf '2x4', but"),
    ("results.json", _final_eval_policy("icrl"), "results.json (final evaluation) has policy 'icrl', but"),
])
def test_a_run_folder_mixing_two_runs_files_is_refused(file, change, needle, run, tmp_path, capsys):
    edit(run / file, change)
    refused(["report", run, "--out", tmp_path / "report"], capsys, needle, "config.json says", "own run folder")
    assert not (tmp_path / "report").exists()


def test_a_checkpoint_from_another_run_is_refused_as_mango_eval_refuses_it(run, tmp_path, capsys):
    torch.save({"config": {"algo": "icrl", "task": TASK, "agent_conf": "2x1arm"}, "agent": {}, "step": 1000},
               run / "checkpoint.pt")
    for argv in (["report", run, "--out", tmp_path / "report"], ["eval", "--run", run, "--episodes", 1]):
        refused(argv, capsys, run / "checkpoint.pt", "does not belong to", "its algo is 'icrl'")
    assert not (tmp_path / "report").exists()


@pytest.mark.parametrize("file,change,needle", [
    ("goals.json", lambda d: d["per_goal"].update({"3": "abc"}), "goals.json: per_goal['3'] is 'abc', not a number"),
    ("goals.json", lambda d: d["per_goal"].update({"3": True}), "per_goal['3'] is True, not a number"),
    ("goals.json", lambda d: d["per_goal"].update({"3": 1.5}), "per_goal['3'] is 1.5, not a number in 0..1"),
    ("goals.json", lambda d: d["per_goal"].update({"x": 0.5}), "a per_goal key (goal number) is 'x'"),
    ("goals.json", lambda d: d.update(task_success="high"), "goals.json: task_success is 'high'"),
    ("goals.json", lambda d: d.update(episodes="fifty"), "goals.json: episodes is 'fifty', not an integer"),
    ("results.json", lambda d: d.update(train_wall_s="long"), "results.json: train_wall_s is 'long', not a number"),
    ("results.json", lambda d: d.update(step=10.5), "results.json: step is 10.5, not an integer"),
])
def test_a_value_that_is_not_a_number_names_the_file_and_the_key(file, change, needle, run, tmp_path, capsys):
    edit(run / file, change)
    err = refused(["report", run, "--out", tmp_path / "report"], capsys, needle, "rewrite the file or leave the run out")
    assert "could not convert" not in err and not (tmp_path / "report").exists()


def test_a_learning_curve_cell_that_is_not_a_number_names_the_file_and_row(run, tmp_path, capsys):
    (run / "eval.csv").write_text("step,mean\n500,0.25\n1000,n/a\n")
    refused(["report", run, "--out", tmp_path / "report"], capsys, run / "eval.csv", "row 3 mean is 'n/a'")


def test_a_dataset_given_by_relative_and_absolute_path_is_one_group(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "data").mkdir()
    (tmp_path / "data" / "lb.hdf5").write_bytes(b"")
    spellings = {0: "data/lb.hdf5", 1: str(tmp_path / "data" / "lb.hdf5"), 2: "./data/../data/lb.hdf5"}
    runs = []
    for seed, dataset in spellings.items():
        runs.append(make_run(tmp_path / "runs", f"s{seed}", TASK, "gcmbc", seed, [0.5] * 5, 60))
        edit(runs[-1] / "config.json", lambda d: d.update(dataset=dataset))
    other = make_run(tmp_path / "runs", "other", TASK, "gcmbc", 3, [0.5] * 5, 60)
    edit(other / "config.json", lambda d: d.update(dataset="data/other.hdf5"))  # another file: its own group
    (group, apart) = group_entries([load_entry(r) for r in runs]), group_entries([load_entry(r) for r in [*runs, other]])
    assert [len(g.entries) for g in group] == [3]
    assert sorted(len(g.entries) for g in apart) == [1, 3]
    # run from elsewhere, a relative path is found from the run folder's parents, where `mango train` ran
    monkeypatch.chdir(tmp_path / "runs")
    assert [len(g.entries) for g in group_entries([load_entry(r) for r in runs])] == [3]
