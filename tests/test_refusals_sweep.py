"""`mango sweep` checks the whole spec before Ray starts, and so does --dry-run: every cell's settings go
through `mango train`'s checks (names, types, ranges, the task, its factorization, the device), and the CPUs a
cell asks for must fit the machine. A refusal is one line naming the spec and the cell, exit code 2, with Ray
never imported and no sweep folder made."""

import json

import pytest

import mangobench.sweep.driver as driver
from mangobench.cli import main
from test_refusals_audit import refused, tree

POINT = "pointmaze-medium-navigate-v0"


@pytest.fixture
def no_ray(monkeypatch):
    """Ray started (or even imported) fails the test: a refused spec must be refused before it."""
    def import_ray():
        raise AssertionError("Ray was started; the spec should have been refused before it")

    monkeypatch.setattr(driver, "import_ray", import_ray)


def spec(folder, grid="", settings="", dataset=POINT):
    path = folder / "s.toml"
    path.write_text(f'name = "t"\n[grid]\ndatasets = ["{dataset}"]\nalgos = ["gcmbc"]\nseeds = [0]\n{grid}\n'
                    f'[settings]\n{settings}\n')
    return path


@pytest.mark.parametrize("grid,settings,dataset,needles", [
    ("", 'lr = "abc"', POINT, ["setting lr must be a number, got 'abc'"]),
    ("", "bogus = 1", POINT, ["unknown setting 'bogus'"]),
    ("sets = [{lr = -1.0}]", "", POINT, ["cell pointmaze-medium-navigate-v0-gcmbc-lr=-1.0-s0", "lr must be a finite number > 0"]),
    ("", "", "pointmaze-nowhere-v0", ["unknown dataset 'pointmaze-nowhere-v0'"]),
    ('agent_confs = ["2x4"]', "", POINT, ["agent_conf '2x4' is not valid for pointmaze-medium-navigate-v0", "2x1"]),
    ("", "steps = 0", POINT, ["setting steps must be >= 1, got 0"]),
    ("", "steps = 10.5", POINT, ["setting steps must be an integer, got 10.5"]),
    ("", 'device = "mps"', POINT, ["'mps' is not a device torch can use here", "use cpu"]),
    ("", "encoder_dim = 64", POINT, ["encoder_dim=64 is read only by the impala_small image encoder", "mlp"]),
])
@pytest.mark.parametrize("dry_run", [[], ["--dry-run"]])
def test_a_bad_cell_is_refused_before_ray_starts(grid, settings, dataset, needles, dry_run, no_ray, tmp_path, capsys,
                                                 monkeypatch):
    monkeypatch.chdir(tmp_path)
    path = spec(tmp_path, grid, settings, dataset)
    refused(["sweep", path, *dry_run], capsys, f"{path}: cell ", *needles)
    assert tree(tmp_path) == ["s.toml"]  # no sweep folder


def test_cells_asking_for_more_cpus_than_the_machine_has_are_refused(no_ray, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(driver, "machine_cores", lambda: 2)
    path = spec(tmp_path)
    for extra in ([], ["--dry-run"]):
        refused(["sweep", path, "--cpus-per-cell", 3, *extra], capsys, "cells ask for 3 CPUs each", "this machine has 2",
                "--address")
    path.write_text(path.read_text() + "[resources]\ncpus = 4\n")
    refused(["sweep", path], capsys, "cells ask for 4 CPUs each", "[resources] cpus")
    assert tree(tmp_path) == ["s.toml"]


def test_a_good_spec_still_dry_runs(no_ray, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    path = spec(tmp_path, 'sets = [{}, {hidden = 16}]', "steps = 10")
    assert main(["sweep", str(path), "--dry-run"]) == 0
    assert "2 of 2 cells would run" in capsys.readouterr().out
    assert tree(tmp_path) == ["s.toml"]


def test_a_sweep_folder_given_as_the_spec_names_the_spec_and_the_report(no_ray, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    folder = tmp_path / "runs" / "sweeps" / "t"
    folder.mkdir(parents=True)
    (folder / "sweep.json").write_text(json.dumps({"spec": "/specs/t.toml"}))
    before = tree(tmp_path)
    err = refused(["sweep", folder], capsys, f"{folder} is a folder", f"mango sweep /specs/t.toml --out {folder}",
                  f"mango report {folder}")
    assert "does not exist" not in err
    refused(["sweep", tmp_path / "runs"], capsys, "is a folder", "SPEC.toml")  # no sweep.json: the spec's place
    assert tree(tmp_path) == before
