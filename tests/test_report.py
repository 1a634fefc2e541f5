"""`mango report`: aggregation of hand-made run folders into Table 7 / Table 8 shapes, and its plots."""

import json

import imageio.v3 as iio
import pytest

from eval.report import build_report, group_entries, load_entry, table7, table8
from mangobench.cli import main

MACHINE = "Test CPU (2 cores)"


def make_run(root, name, task, algo, seed, per_goal, wall_s, steps=1000, batch=64, family="manip", agent_conf="2x1arm",
             machine=MACHINE, goal_conditioned=True, eval_task=None, curve=None):
    run = root / name
    run.mkdir(parents=True)
    config = {"task": task, "algo": algo, "seed": seed, "agent_conf": agent_conf, "batch_size": batch,
              "agent": {"goal_conditioned": goal_conditioned} if algo == "dp" else {}}
    (run / "config.json").write_text(json.dumps(config))
    (run / "results.json").write_text(json.dumps({"step": steps, "batch_size": batch, "train_wall_s": wall_s,
                                                  "machine": machine}))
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
