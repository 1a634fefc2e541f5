"""What `mango COMMAND --help` says: every option explained, defaults that are the real ones, the algorithm
list from the registry, and no measurement in a help text."""

import re

import pytest

from mangobench import cli
from mangobench.commands.datagen import format_stats


def _help(command: str) -> str:
    sub = next(a for a in cli.build_parser()._actions if a.dest == "command")
    return sub.choices[command].format_help()


def _options(command: str) -> dict:
    sub = next(a for a in cli.build_parser()._actions if a.dest == "command")
    return {a.option_strings[0]: a for a in sub.choices[command]._actions if a.option_strings}


@pytest.mark.parametrize("command", ["eval", "rollout", "train", "datagen", "stills", "report", "export"])
def test_every_option_has_a_help_text(command):
    missing = [flag for flag, a in _options(command).items() if flag not in ("-h", "--no-progress") and not a.help]
    assert not missing, (command, missing)


def test_train_help_leaves_steps_and_batch_to_the_preset_and_reports_no_measurement():
    text = " ".join(_help("train").split("options:", 1)[1].split())
    for flag in ("--steps STEPS", "--batch-size BATCH_SIZE"):
        part = text.split(flag, 1)[1].split(" --", 1)[0]
        assert "(default: the preset's)" in part and "1000000" not in part.split("(default")[1], part
    compile_help = text.split("--compile", 1)[1].split(" --", 1)[0]
    assert not re.search(r"\d+(\.\d+)?x|\d+ s\b", compile_help), compile_help  # figures live in docs/results.md
    final = text.split("--final-eval-episodes", 1)[1].split(" --", 1)[0]
    assert "manipulation" in final and "(default: 50)" in final
    from baselines.algos import algo_names

    algo = text.split("--algo ALGO", 1)[1].split(" --", 1)[0]
    assert all(name in algo for name in algo_names())
    assert "--precision {auto,fp32,bf16}" in text and "(default: auto)" in text


def test_eval_shows_its_defaults_and_stills_write_outside_the_committed_assets():
    assert "(default 50)" in _options("eval")["--episodes"].help
    assert _options("stills")["--out"].default == "runs/stills"
    datagen = " ".join(_help("datagen").split())
    assert "scripted expert for manipulation" in datagen and "locomotion only" in datagen


def test_a_one_episode_dataset_says_episode():
    stats = {"path": "x.hdf5", "episodes": 1, "steps": 9, "transitions": 8, "cells_visited": 1, "free_cells": 2,
             "cells_visited_share": 0.5}
    assert "1 episode, 9 steps" in format_stats(stats)
    assert "2 episodes," in format_stats({**stats, "episodes": 2})
