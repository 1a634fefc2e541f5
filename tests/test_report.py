"""`mango report`: aggregation of hand-made run folders into Table 7 / Table 8 shapes, and its plots."""

import csv
import json

import imageio.v3 as iio
import pytest

from mangobench.report import build_report, group_entries, load_entry, table7, table8
from mangobench.cli import main

MACHINE = "Test CPU (2 cores)"


def make_run(root, name, task, algo, seed, per_goal, wall_s, steps=1000, batch=64, family="manip", agent_conf="2x1arm",
             machine=MACHINE, goal_conditioned=True, eval_task=None, curve=None, obs=None, code=None):
    run = root / name
    run.mkdir(parents=True)
    config = {"task": task, "algo": algo, "seed": seed, "agent_conf": agent_conf, "batch_size": batch,
              "agent": {"goal_conditioned": goal_conditioned} if algo == "dp" else {}}
    if obs is not None:
        config["obs"] = obs
    (run / "config.json").write_text(json.dumps(config))
    (run / "results.json").write_text(json.dumps({"step": steps, "batch_size": batch, "train_wall_s": wall_s,
                                                  "machine": machine, **({"code": code} if code else {})}))
    ev = {"policy": algo, "task": eval_task or task, "agent_conf": agent_conf, "family": family, "episodes": 50,
          "max_steps": 250, "per_goal": {str(k + 1): v for k, v in enumerate(per_goal)},
          "goal_names": {str(k + 1): f"g{k + 1}" for k in range(len(per_goal))},
          "mean": sum(per_goal) / len(per_goal)}
    if family == "manip":
        ev["task_success"] = per_goal[-1]
    (run / "goals.json").write_text(json.dumps(ev))
    if curve:
        (run / "eval.csv").write_text("step,mean\n" + "".join(f"{s},{m}\n" for s, m in curve))
    return run


def test_table7_averages_seeds_keeps_budgets_apart_and_times_against_dp(tmp_path):
    runs = [make_run(tmp_path, "ihiql0", "lift-barrier", "ihiql", 0, [1.0, 0.8, 0.6, 0.6, 0.5], 600, curve=[(500, 0.2), (1000, 0.6)]),
            make_run(tmp_path, "ihiql1", "lift-barrier", "ihiql", 1, [1.0, 0.6, 0.4, 0.4, 0.3], 660),
            make_run(tmp_path, "ihiql-long", "lift-barrier", "ihiql", 0, [1.0, 1.0, 1.0, 1.0, 0.9], 1200, steps=2000),
            make_run(tmp_path, "dp", "lift-barrier", "dp", 0, [0.9, 0.5, 0.2, 0.2, 0.1], 6300),
            make_run(tmp_path, "dp-plain", "lift-barrier", "dp", 0, [0.5, 0.1, 0.0, 0.0, 0.0], 6000, goal_conditioned=False)]
    groups = group_entries([load_entry(r) for r in runs])
    rows = {(r["method"], r["budget"]): r for r in table7(groups)}
    assert set(rows) == {("ihiql", "1000 x 64"), ("ihiql", "2000 x 64"), ("dp", "1000 x 64"), ("dp-plain", "1000 x 64")}
    two = rows[("ihiql", "1000 x 64")]
    assert two["runs"] == 2
    assert two["whole task %"] == "40.0 ± 14.1"  # mean and sample std of 50% and 30%
    assert two["goal 2 g2"] == "70.0 ± 14.1"
    assert two["train min"] == "10.5" and two["% of DP time"] == "10.0"  # 630 s of DP's 6300 s
    assert rows[("ihiql", "2000 x 64")]["whole task %"] == "90.0"
    assert rows[("dp-plain", "1000 x 64")]["% of DP time"] == "95.2"
    assert two["paper % / min"] == "82 / 14"

    text, files = build_report(runs, tmp_path / "report")
    assert "## Manipulation (Table 7's shape)" in text and "ihiql1 (goals.json, 50 episodes)" in text
    for png in [f for f in files if f.suffix == ".png"]:
        image = iio.imread(png)
        assert image.ndim == 3 and image.shape[0] > 100 and image.shape[1] > 100
    assert {f.name for f in files} >= {"report.md", "table7.csv", "goals_lift-barrier.png", "curves_lift-barrier.png"}
    assert "40.0 ± 14.1" in (tmp_path / "report" / "table7.csv").read_text()


def test_state_and_pixel_runs_of_a_method_are_rows_of_their_own_and_a_per_stage_evaluation_is_no_row(tmp_path, capsys):
    pixels = [make_run(tmp_path, f"px{s}", "place-food", "gcmbc", s, [0.8, 0.4, 0.3, 0.2, 0.1], 600) for s in (0, 1)]
    state = make_run(tmp_path, "st0", "place-food", "gcmbc", 0, [0.6, 0.0, 0.0, 0.0, 0.0], 40, obs="state")
    stage = json.loads((state / "goals.json").read_text())
    stage.update(episodes=500, stage_start=3, per_goal={"3": 1.0, "4": 1.0, "5": 1.0})  # more episodes, not the task
    (state / "stage3.json").write_text(json.dumps(stage))
    rows = {r["obs"]: r for r in table7(group_entries([load_entry(r) for r in [*pixels, state]]))}
    assert set(rows) == {"pixels", "state"} and rows["pixels"]["runs"] == 2 and rows["state"]["runs"] == 1
    assert rows["state"]["goal 1 g1"] == "60.0" and rows["state"]["whole task %"] == "0.0"  # goals.json, not stage3
    assert main(["report", str(state / "stage3.json"), "--out", str(tmp_path / "r")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "stage3.json: episodes from goal 3's stage" in err, err


def test_how_a_step_was_executed_does_not_split_seeds_into_groups(tmp_path):
    runs = [make_run(tmp_path, f"ihiql{s}", "lift-barrier", "ihiql", s, [1.0, 0.8, 0.6, 0.6, 0.5 - 0.2 * s], 600)
            for s in (0, 1, 2)]
    for run, extra in zip(runs, ({}, {"compile": False, "threads": 1}, {"compile": True, "deterministic": True})):
        config = json.loads((run / "config.json").read_text())
        (run / "config.json").write_text(json.dumps({**config, **extra}))  # seed 0: from before the options
    (row,) = table7(group_entries([load_entry(r) for r in runs]))
    assert row["runs"] == 3 and row["whole task %"] == "30.0 ± 20.0"


def test_table8_bolds_values_within_95_percent_of_the_row_best(tmp_path):
    task = "antmaze-medium-navigate-v0"
    runs = [make_run(tmp_path, f"{algo}{seed}", task, algo, seed, [v] * 5, 100, family="loco", agent_conf="2x4")
            for algo, vals in {"ihiql": (0.96, 0.94), "icrl": (0.92, 0.90), "gcmbc": (0.2, 0.3)}.items()
            for seed, v in enumerate(vals)]
    (row,) = table8(group_entries([load_entry(r) for r in runs]))
    assert row["dataset"] == task and row["agent_conf"] == "2x4"
    assert row["ihiql"] == "**95.0 ± 1.4**"
    assert row["icrl"] == "**91.0 ± 1.4**"  # 91 >= 0.95 * 95 = 90.25
    assert row["gcmbc"] == "25.0 ± 7.1"


def test_report_bad_input_is_one_clear_line(tmp_path, capsys):
    good = make_run(tmp_path, "good", "lift-barrier", "gcmbc", 0, [0.5] * 5, 60)
    unfinished = make_run(tmp_path, "unfinished", "lift-barrier", "gcmbc", 0, [0.5] * 5, 60)
    (unfinished / "results.json").unlink()
    with pytest.raises(ValueError, match="has no results.json.*--resume"):
        load_entry(unfinished)
    mixed = make_run(tmp_path, "mixed", "lift-barrier", "gcmbc", 0, [0.5] * 5, 60, eval_task="place-food")
    with pytest.raises(ValueError, match="evaluates place-food but .* trained on lift-barrier"):
        load_entry(mixed)
    odd = make_run(tmp_path, "odd", "lift-barrier", "bc-rnn", 0, [0.5] * 5, 60)
    with pytest.raises(ValueError, match="unknown method 'bc-rnn'"):
        load_entry(odd)
    noeval = make_run(tmp_path, "noeval", "lift-barrier", "gcmbc", 0, [0.5] * 5, 60)
    (noeval / "goals.json").unlink()
    with pytest.raises(ValueError, match="no evaluation found; run `python eval/run_goals.py --run"):
        load_entry(noeval)
    assert main(["report", str(good), str(unfinished), "--out", str(tmp_path / "r")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("mango report: error:") and "\n" not in err
    assert not (tmp_path / "r" / "report.md").exists()


def test_report_command_writes_table8_csv_and_the_markdown(tmp_path, capsys):
    """`mango report` as a user runs it, on locomotion runs of two factorizations and a scripted policy's
    run_goals.py JSON: exit 0, the files it names, and Table 8's CSV cell by cell (counted by hand)."""
    task = "antmaze-medium-navigate-v0"
    runs = [make_run(tmp_path, f"{algo}{seed}", task, algo, seed, [v] * 5, 100, family="loco", agent_conf="2x4")
            for algo, vals in {"ihiql": (0.96, 0.94), "gcmbc": (0.2, 0.3)}.items() for seed, v in enumerate(vals)]
    runs.append(make_run(tmp_path, "ihiql-4x2", task, "ihiql", 0, [0.2, 0.4, 0.6, 0.8, 0.5], 100, family="loco",
                         agent_conf="4x2"))
    oracle = tmp_path / "oracle.json"  # what `run_goals.py --policy oracle --out` writes: no run folder
    oracle.write_text(json.dumps({"policy": "oracle", "task": task, "agent_conf": "2x4", "family": "loco", "episodes": 20,
                                  "per_goal": {str(k): 1.0 for k in range(1, 6)}, "mean": 1.0, "seed": 0}))
    out = tmp_path / "report"
    assert main(["report", *map(str, runs), str(oracle), "--out", str(out)]) == 0
    said = capsys.readouterr()
    assert said.err == "" and "## Locomotion (Table 8's shape)" in said.out
    wrote = said.out.strip().splitlines()[-1]
    assert wrote.startswith("wrote ") and str(out / "table8.csv") in wrote and str(out / "report.md") in wrote
    assert not (out / "table7.csv").exists() and str(out / "table7.csv") not in wrote  # no manipulation entry
    assert (out / "report.md").read_text() in said.out  # the markdown printed is the file's
    with open(out / "table8.csv") as f:
        rows = list(csv.DictReader(f))
    assert list(rows[0]) == ["dataset", "agent_conf", "gcmbc", "ihiql", "oracle"]  # methods in the paper's order
    assert rows == [
        {"dataset": task, "agent_conf": "2x4", "gcmbc": "25.0 ± 7.1", "ihiql": "95.0 ± 1.4", "oracle": "100.0"},
        {"dataset": task, "agent_conf": "4x2", "gcmbc": "-", "ihiql": "50.0", "oracle": "-"},
    ]
    assert "| antmaze-medium-navigate-v0 | 2x4 | 25.0 ± 7.1 | **95.0 ± 1.4** | **100.0** |" in said.out  # bold >= 95%
    png = iio.imread(out / f"goals_{task}.png")
    assert png.ndim == 3 and png.shape[0] > 100


def test_seed_statistics_match_a_hand_computation(tmp_path):
    """Three seeds x two goals: the mean, std, IQM and 95% stratified-bootstrap CIs of the report (stats.csv and the
    markdown) against numbers worked out by hand, and the CIs against the exact bootstrap distribution."""
    import itertools

    import numpy as np
    from scipy import stats as scipy_stats

    task = "antmaze-medium-navigate-v0"
    goal_1, goal_2 = [0.9, 0.5, 0.2], [0.6, 0.1, 0.0]  # per seed
    runs = [make_run(tmp_path, f"ihiql{s}", task, "ihiql", s, [goal_1[s], goal_2[s]], 100, family="loco", agent_conf="2x4")
            for s in range(3)]
    (group,) = group_entries([load_entry(r) for r in runs])
    st = group.stats
    assert st.runs == 3
    assert st.mean == pytest.approx((0.75 + 0.30 + 0.10) / 3)  # the seeds' means over their goals
    m = (0.75 + 0.30 + 0.10) / 3
    assert st.std == pytest.approx((((0.75 - m) ** 2 + (0.30 - m) ** 2 + (0.10 - m) ** 2) / 2) ** 0.5)
    assert st.iqm == pytest.approx((0.1 + 0.2 + 0.5 + 0.6) / 4)  # 0.0 0.1 0.2 0.5 0.6 0.9: drop one at each end

    # the same call of scipy's bootstrap: the goals as separate (stratified) samples, percentile, seed 0
    pooled_mean = lambda *s, axis: np.mean(np.concatenate(s, axis=axis), axis=axis)  # noqa: E731
    direct = scipy_stats.bootstrap((goal_1, goal_2), pooled_mean, n_resamples=9999, method="percentile",
                                   rng=np.random.default_rng(0), vectorized=True, axis=-1).confidence_interval
    assert st.mean_ci == (direct.low, direct.high)

    # the exact stratified-bootstrap distribution: every resample of each goal's three runs, 27 x 27 of them
    def exact(statistic):
        resamples = itertools.product(itertools.product(goal_1, repeat=3), itertools.product(goal_2, repeat=3))
        return np.percentile([statistic(np.array(a + b)) for a, b in resamples], [2.5, 97.5])

    assert st.mean_ci == pytest.approx(exact(np.mean), abs=0.02)  # [0.167, 0.600]
    assert st.iqm_ci == pytest.approx(exact(lambda x: scipy_stats.trim_mean(x, 0.25)), abs=0.02)  # [0.125, 0.650]

    build_report(runs, tmp_path / "report")
    with open(tmp_path / "report" / "stats.csv") as f:
        (row,) = list(csv.DictReader(f))
    assert (row["method"], row["runs"]) == ("ihiql", "3")
    assert float(row["mean"]) == pytest.approx(st.mean) and float(row["iqm"]) == pytest.approx(0.35)
    assert (float(row["mean_ci_low"]), float(row["mean_ci_high"])) == pytest.approx(st.mean_ci)
    assert (float(row["iqm_ci_low"]), float(row["iqm_ci_high"])) == pytest.approx(st.iqm_ci)
    text = (tmp_path / "report" / "report.md").read_text()
    assert f"| {task} | 2x4 | ihiql | 3 | 38.3 ± 33.3 | [{100 * st.mean_ci[0]:.1f}, {100 * st.mean_ci[1]:.1f}] | 35.0 |" in text

    one = make_run(tmp_path, "one", task, "gcmbc", 0, [0.5, 0.5], 100, family="loco", agent_conf="2x4")
    alone = group_entries([load_entry(one)])[0].stats
    assert alone.std == 0.0 and alone.mean_ci is None and alone.iqm_ci is None  # one run: no interval


def make_cell(sweep, name, task, algo, seed, per_goal, code, settings, machine=MACHINE, state="done", error=None):
    """A `mango sweep` cell by hand: a run folder with its settings in config.json and a sweep_cell.json."""
    run = make_run(sweep, name, task, algo, seed, per_goal, 100, family="loco", agent_conf="2x4", machine=machine)
    config = json.loads((run / "config.json").read_text())
    config["agent"] = settings
    (run / "config.json").write_text(json.dumps(config))
    (run / "sweep_cell.json").write_text(json.dumps({"cell": name, "state": state, "error": error,
                                                     "attempts": [{"code": f"{code} (git 1234567)"}]}))
    if state != "done":
        (run / "goals.json").unlink()
    return {"name": name, "run": name, "state": state}


def test_a_sweep_folder_is_grouped_by_all_but_the_seed_never_across_code_versions_or_machines(tmp_path, capsys):
    task = "antmaze-medium-navigate-v0"
    sweep = tmp_path / "sweep"
    sweep.mkdir()
    cells = [make_cell(sweep, f"a3-s{s}", task, "ihiql", s, [0.8 + 0.1 * s] * 5, "aaa", {"low_alpha": 3.0}) for s in (0, 1)]
    cells += [make_cell(sweep, f"a10-s{s}", task, "ihiql", s, [0.2 + 0.1 * s] * 5, "aaa", {"low_alpha": 10.0}) for s in (0, 1)]
    cells.append(make_cell(sweep, "a3-s2", task, "ihiql", 2, [0.1] * 5, "bbb", {"low_alpha": 3.0}))  # other code
    cells.append(make_cell(sweep, "a3-s3", task, "ihiql", 3, [0.3] * 5, "aaa", {"low_alpha": 3.0}, machine="GPU X"))
    cells.append(make_cell(sweep, "a3-s4", task, "ihiql", 4, [0.5] * 5, "aaa", {"low_alpha": 3.0}, state="failed",
                           error="ValueError: boom"))
    (sweep / "sweep.json").write_text(json.dumps({"format": "mangobench-sweep-v1", "name": "hand", "cells": cells}))

    assert main(["report", str(sweep)]) == 0  # default --out: SWEEP/report
    out = capsys.readouterr().out
    groups = group_entries([e for c in cells if c["state"] == "done" for e in [load_entry(sweep / c["name"])]])
    assert sorted(g.runs for g in groups) == [1, 1, 2, 2]
    with open(sweep / "report" / "table8.csv") as f:
        (row,) = list(csv.DictReader(f))
    assert row["ihiql (on Test CPU (2 cores), code aaa, low_alpha=3.0)"] == "85.0 ± 7.1"  # seeds 0 and 1 only
    assert row["ihiql (on Test CPU (2 cores), code aaa, low_alpha=10.0)"] == "25.0 ± 7.1"
    assert row["ihiql (on Test CPU (2 cores), code bbb, low_alpha=3.0)"] == "10.0"
    assert row["ihiql (on GPU X, code aaa, low_alpha=3.0)"] == "30.0"
    assert "## Sweep cells left out (not finished)" in out and "hand / a3-s4 (failed: ValueError: boom)" in out
    for c in cells[:-1]:
        assert str(sweep / c["name"]) in out  # what each group combined
    assert "code aaa, seeds 0, 1:" in out


def test_trained_runs_are_grouped_by_the_code_of_all_their_legs(tmp_path, capsys):
    runs = [make_run(tmp_path, f"s{s}", "lift-barrier", "gcmbc", s, [1, .8, .6, .6, .2 * s], 60, code=["aaa (git 1)"])
            for s in (0, 1)]
    runs.append(make_run(tmp_path, "s2", "lift-barrier", "gcmbc", 2, [1, 1, 1, 1, 1], 60, code=["aaa (git 1)", "bbb"]))
    runs.append(make_run(tmp_path, "s3", "lift-barrier", "gcmbc", 3, [0, 0, 0, 0, 0], 60))  # from before the record
    groups = group_entries([load_entry(r) for r in runs])
    assert sorted((g.first.code, g.runs) for g in groups) == [("-", 1), ("aaa", 2), ("aaa+bbb", 1)]
    assert main(["report", *map(str, runs), "--out", str(tmp_path / "report")]) == 0
    out = capsys.readouterr().out
    assert "code aaa, seeds 0, 1:" in out and "code aaa+bbb, seeds 2:" in out

    (merged,) = group_entries([load_entry(r) for r in runs], any_code=True)  # the user vouches for the changes
    assert merged.runs == 4 and merged.code == "aaa / aaa+bbb / -"
    assert main(["report", *map(str, runs), "--any-code", "--out", str(tmp_path / "merged")]) == 0
    out = capsys.readouterr().out
    assert "across code versions (--any-code)" in out and "code aaa / aaa+bbb / -, seeds 0, 1, 2, 3:" in out


def _with(run, **settings):
    config = json.loads((run / "config.json").read_text())
    config["agent"].update(settings)
    (run / "config.json").write_text(json.dumps(config))
    return run


def test_the_variant_column_names_only_the_settings_whose_values_differ(tmp_path):
    """Groups of one method on one task: a setting recorded by one group only (a run from before it existed)
    tells nothing; a setting both record with different values is what sets them apart."""
    older = {f"setting_{i}": i for i in range(25)}  # recorded by the newer runs only
    runs = [_with(make_run(tmp_path, f"a{s}", "lift-barrier", "ihiql", s, [1, .8, .6, .6, .5], 600), alpha=3.0, **older)
            for s in (0, 1)]
    runs += [_with(make_run(tmp_path, "b", "lift-barrier", "ihiql", 0, [1, .9, .7, .7, .6], 600), alpha=10.0)]
    rows = table7(group_entries([load_entry(r) for r in runs]))
    assert sorted(r["variant"] for r in rows) == ["alpha=10.0", "alpha=3.0"]
    same = table7(group_entries([load_entry(r) for r in runs[:2]]))
    assert len(same) == 1 and "variant" not in same[0]  # nothing differs: no column


def test_plots_name_the_goals_keep_the_legend_inside_and_draw_a_run_evaluated_once_as_a_point(tmp_path, monkeypatch):
    import warnings

    import mangobench.report as report

    figures = {}
    real_save = report._save

    def save(fig, path):
        fig.canvas.draw()
        figures[path.name] = (fig, fig.get_window_extent(), [leg.get_window_extent() for leg in fig.legends])
        return real_save(fig, path)

    monkeypatch.setattr(report, "_save", save)
    long_name = "a-setting-with-a-long-name"
    runs = [_with(make_run(tmp_path, f"ihiql{s}", "lift-barrier", "ihiql", s, [1, .8, .6, .6, .5], 600,
                           curve=[(500, .3), (1000, .6)]), **{long_name: "x" * 40}) for s in (0, 1)]
    runs += [_with(make_run(tmp_path, "ihiql-b", "lift-barrier", "ihiql", 0, [1, .8, .6, .6, .5], 600,
                            machine="Another CPU with a rather long model name (2 cores)"), **{long_name: "y" * 40})]
    runs += [make_run(tmp_path, "gcmbc", "lift-barrier", "gcmbc", 0, [.9, .6, .5, .5, .4], 300)]  # no eval.csv
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # matplotlib's "Tight layout not applied" and the like
        build_report(runs, tmp_path / "report")
    bars, fig_box, legends = figures["goals_lift-barrier.png"]
    (ax,) = bars.axes
    assert [t.get_text() for t in ax.get_xticklabels()] == ["g1", "g2", "g3", "g4", "g5"]  # the goals' names
    assert ax.get_xlabel() and ax.get_ylabel()
    for name in ("goals_lift-barrier.png", "curves_lift-barrier.png"):
        fig, fig_box, legends = figures[name]
        assert len(legends) == 1
        box = legends[0]
        assert fig_box.x0 <= box.x0 and box.x1 <= fig_box.x1 and fig_box.y0 <= box.y0, name  # not clipped
        texts = [t.get_text() for t in fig.legends[0].get_texts()]
        assert any("\n" in t for t in texts), texts  # the long labels wrapped
    curves, _, _ = figures["curves_lift-barrier.png"]
    (ax,) = curves.axes
    drawn = {line.get_label(): line for line in ax.get_lines() if not line.get_label().startswith("_")}
    assert len(drawn) == 1 and len(next(iter(drawn.values())).get_xdata()) == 2  # ihiql's two evaluations: a curve
    points = [c for c in ax.containers if "evaluated once" in c.get_label()]
    assert len(points) == 2  # the other ihiql group and gcmbc: a marker each
    for c in points:
        line = c.lines[0]
        assert len(line.get_xdata()) == 1 and line.get_linestyle() == "None" and line.get_marker() == "o"
