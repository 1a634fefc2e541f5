"""Config in one home (baselines/config.py): each setting declared once with its default, range rule and help;
the `mango train` flags are TrainConfig's fields; presets hold only differences and refuse unknown keys."""

import argparse
import dataclasses

import pytest

from baselines import presets
from baselines import train as training
from baselines.algos import ALGOS, agent_class
from baselines.config import (
    AtLeast, GoalMixture, OneOf, TrainConfig, config_from_dict, field_names, goal_settings,
)
from mangobench.commands import train as train_command

CONFIGS = [TrainConfig] + [agent_class(a).Config for a in ALGOS]
TASKS = ["antmaze-medium-navigate-v0", "antmaze-giant-stitch-v0", "antmaze-large-explore-v0",
         "antsoccer-arena-navigate-v0", "antsoccer-arena-stitch-v0", "pointmaze-medium-navigate-v0",
         "lift-barrier", "place-food"]


@pytest.mark.parametrize("cls", CONFIGS, ids=lambda c: c.__name__)
def test_every_setting_has_help_a_type_and_numbers_a_rule(cls):
    for f in dataclasses.fields(cls):
        assert f.metadata.get("help"), f"{cls.__name__}.{f.name} has no help: declare it with config.setting"
        kind = f.metadata["type"]
        if kind in (int, float, tuple):
            assert f.metadata["rule"] is not None, f"{cls.__name__}.{f.name}: a number needs a range rule"


@pytest.mark.parametrize("cls", CONFIGS, ids=lambda c: c.__name__)
def test_no_setting_is_declared_twice_along_a_config_s_bases(cls):
    for f in dataclasses.fields(cls):
        owners = [base.__name__ for base in cls.__mro__ if f.name in base.__dict__.get("__annotations__", {})]
        assert len(owners) == 1, f"{cls.__name__}.{f.name} is declared in {owners}"


def test_train_and_algorithm_settings_never_share_a_name():
    """``--set KEY=VALUE`` and the presets route a key by name: one name is never both."""
    for algo in ALGOS:
        assert not field_names(TrainConfig) & field_names(agent_class(algo).Config), algo


def _train_parser():
    parser = argparse.ArgumentParser()
    train_command.add_arguments(parser)
    return {a.dest: a for a in parser._actions}


def test_the_train_flags_are_train_config_s_fields():
    actions = _train_parser()
    not_settings = {"help", "dataset", "agent_conf", "algo", "out", "resume", "set", "no_progress"}
    flagged = set(actions) - not_settings
    assert flagged == field_names(TrainConfig) | set(train_command.AGENT_FLAGS)
    for f in train_command.setting_fields():
        action = actions[f.name]
        assert action.default is None and action.help.startswith(f.metadata["help"].replace("%", "%%")), f.name
        if isinstance(f.metadata["rule"], OneOf):
            assert action.choices == list(f.metadata["rule"].choices)
        if isinstance(f.metadata["rule"], AtLeast):
            with pytest.raises(argparse.ArgumentTypeError):
                action.type(str(f.metadata["rule"].low - 1))


def test_a_parsed_command_line_gives_train_config_values():
    parser = argparse.ArgumentParser()
    train_command.add_arguments(parser)
    args = parser.parse_args(["--steps", "7", "--precision", "bf16", "--deterministic", "--eval-max-steps", "9"])
    train = {f.name: getattr(args, f.name) for f in dataclasses.fields(TrainConfig)}
    cfg = config_from_dict(TrainConfig, {k: v for k, v in train.items() if v is not None})
    assert (cfg.steps, cfg.precision, cfg.deterministic, cfg.eval_max_steps, cfg.seed) == (7, "bf16", True, 9, 0)


@pytest.mark.parametrize("task", TASKS)
def test_presets_hold_only_differences_from_the_defaults(task):
    for algo in ALGOS:
        p = presets.preset(task, algo)
        for section, cls in (("train", TrainConfig), ("agent", agent_class(algo).Config)):
            defaults = dataclasses.asdict(cls())
            for key, value in p[section].items():
                assert key in defaults, f"{task} {algo}: {key} is no {cls.__name__} setting"
                assert value != defaults[key], f"{task} {algo}: {key} = {value} is {cls.__name__}'s default"


def test_every_algorithm_has_a_preset():
    assert set(presets.PRESETS) == set(ALGOS)


@pytest.mark.parametrize("section,key", [("agent", "hidden"), ("agent", "alhpa"), ("train", "stpes")])
def test_a_preset_key_the_algorithm_lacks_is_refused(monkeypatch, section, key):
    """DP has no ``hidden``: a preset entry meant for another algorithm is an error, as is a typo."""
    real = presets.preset

    def with_stray(task, algo, obs=None):
        p = real(task, algo, obs)
        p[section] = {**p[section], key: 1}
        return p

    monkeypatch.setattr(training, "preset", with_stray)
    with pytest.raises(ValueError, match=rf"the lift-barrier preset for dp sets \['{key}'\].*fix baselines/presets.py"):
        training.resolve_config("lift-barrier", "2x1arm", "dp", "lift-barrier")


def test_train_settings_are_typed_and_range_checked():
    for over, needle in [({"steps": "abc"}, "setting steps must be an integer"),
                         ({"eval_every": -1}, "setting eval_every must be >= 0, got -1"),
                         ({"eval_max_steps": 0}, "setting eval_max_steps must be >= 1, got 0"),
                         ({"deterministic": 1}, "setting deterministic must be true or false"),
                         ({"precision": "fp16"}, "unknown precision 'fp16'")]:
        with pytest.raises(ValueError, match=needle):
            training.resolve_config("d", "2x1", "gcmbc", "pointmaze-medium-navigate-v0", over)


def test_goal_mixtures_sum_to_one():
    assert GoalMixture(0.2, 0.5, 0.3, True).p_trajgoal == 0.5
    with pytest.raises(ValueError, match=r"goal probabilities p_curgoal \+ p_trajgoal \+ p_randomgoal must sum to 1"):
        GoalMixture(0.5, 0.5, 0.5, True)
    with pytest.raises(ValueError, match=r"settings actor_p_curgoal \+ actor_p_trajgoal \+ actor_p_randomgoal"):
        config_from_dict(agent_class("gcmbc").Config, {"actor_p_curgoal": 0.5})


def test_a_config_reads_its_goal_mixtures():
    ihiql = agent_class("ihiql").Config(actor_p_randomgoal=0.25)
    assert ihiql.value_goals == GoalMixture(0.2, 0.5, 0.3, True)
    assert ihiql.actor_goals == GoalMixture(0.0, 0.75, 0.25, False)  # HIQL's high-level goals: future or random
    icrl = agent_class("icrl").Config()
    assert icrl.value_goals == GoalMixture(0.0, 1.0, 0.0, True)
    assert icrl.actor_goals == GoalMixture(0.0, 1.0, 0.0, False)
    mixin = goal_settings("x", GoalMixture(1.0, 0.0, 0.0, False))
    assert field_names(mixin) == {"x_p_curgoal", "x_p_trajgoal", "x_p_randomgoal", "x_geom_sample"}
