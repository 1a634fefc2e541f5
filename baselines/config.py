"""Settings in one home: how a setting is declared (``setting``: default, range rule, help text), the train
section of a run (``TrainConfig``), the settings several algorithms share (mixins; each algorithm's own
config sits beside it, OGBench-style), goal mixtures, and parsing a dict of settings into a config
(``config_from_dict``: unknown keys, types, ranges).

Imports neither torch nor any other baselines module: the ``mango train`` command line builds its flags
from ``TrainConfig`` at start-up, and every algorithm file imports its mixins from here."""

from __future__ import annotations

import builtins
import dataclasses
import math
from dataclasses import dataclass

# --- range rules: a field's metadata["rule"]; values that would fail deep inside a network or train to nothing


@dataclass(frozen=True)
class AtLeast:
    """A count of at least ``low``."""

    low: int

    def check(self, key: str, value):
        if value < self.low:
            raise ValueError(f"setting {key} must be >= {self.low}, got {value}")


@dataclass(frozen=True)
class Amount:
    """A finite number >= 0 (> 0 when ``positive``), at most ``at_most``."""

    positive: bool = False
    at_most: float = math.inf

    def check(self, key: str, value):
        if not math.isfinite(value) or value < 0 or (self.positive and value == 0):
            raise ValueError(f"setting {key} must be a finite number {'> 0' if self.positive else '>= 0'}, got {value}")
        if value > self.at_most:
            raise ValueError(f"setting {key} must be in [0, {self.at_most:g}], got {value}")


@dataclass(frozen=True)
class OneOf:
    """One of a few names."""

    choices: tuple

    def check(self, key: str, value):
        if value not in self.choices:
            raise ValueError(f"unknown {key} {value!r}; choose {' or '.join(self.choices)}")


COUNT = AtLeast(1)
COUNT_OR_ZERO = AtLeast(0)  # 0 means "none", "off" or "torch's default"; seeds
AMOUNT = Amount()
POSITIVE = Amount(positive=True)
PROBABILITY = Amount(at_most=1.0)  # probabilities and rates
PRECISIONS = ("auto", "fp32", "bf16")


TRAIN_PRECISION = OneOf(PRECISIONS)
OBSERVATIONS = ("pixels", "state")


def setting(default, help: str, rule=None, type=None, **more):
    """A config field: its default, its help text (the CLI's and the docs'), its range rule (checked for each
    element of a tuple) and its type (the default's unless given: ``None`` defaults need one). A tuple's
    ``items=`` (int or float) is its elements' type, ``length=`` its number of elements, where fixed."""
    kind = type or builtins.type(default)
    return dataclasses.field(default=default, metadata={"help": help, "rule": rule, "type": kind, **more})


def check_precision(precision: str) -> str:
    TRAIN_PRECISION.check("precision", precision)
    return precision


@dataclass
class TrainConfig:
    """The train section of a run's config: what trains it and for how long, how it is logged, evaluated and
    saved. The defaults are Table 6's locomotion run; ``presets.py`` holds where a task or algorithm differs."""

    seed: int = setting(0, "seed of initialization, batch sampling and the evaluations' episodes", COUNT_OR_ZERO)
    obs: str | None = setting(None, "what the agents observe: pixels (each agent's 64x64 camera; manipulation's "
                              "default) or state (its proprioception and the objects' poses, the MLP encoder: "
                              "docs/manipulation.md); locomotion datasets are state", OneOf(OBSERVATIONS), type=str)
    device: str = setting("cpu", "cpu or cuda")
    log_every: int = setting(1000, "log the losses every N steps (metrics.csv, TensorBoard)", COUNT)
    eval_every: int = setting(0, "evaluate every N steps (0: only at the end)", COUNT_OR_ZERO)
    eval_episodes: int = setting(5, "episodes of the periodic evaluations (locomotion: per goal; manipulation: each "
                                 "runs the goals in order)", COUNT)
    final_eval_episodes: int = setting(50, "episodes of the final evaluation (locomotion: per goal; manipulation: each "
                                       "runs the goals in order; 0: none)", COUNT_OR_ZERO)
    save_every: int = setting(10000, "write the checkpoint every N steps", COUNT)
    threads: int = setting(0, "torch intra-op threads (0: torch's default)", COUNT_OR_ZERO)
    precision: str = setting("auto", "auto, fp32 or bf16: bfloat16 autocast of the hidden-layer matmuls (parameters, "
                             "optimizer and losses stay float32); auto picks bf16 where the GPU or CPU (AVX512-BF16 or "
                             "AMX) runs it natively, fp32 elsewhere, and the run records the choice", TRAIN_PRECISION)
    eval_max_steps: int | None = setting(None, "episode length of the trainer's evaluations (manipulation CPU runs: "
                                         "250)", COUNT, type=int)
    deterministic: bool = setting(False, "deterministic GPU kernels (cuDNN without autotuning, torch's deterministic "
                                  "algorithms, a fixed cuBLAS workspace): GPU runs repeat bit-exactly, at some cost in "
                                  "speed (see docs/baselines.md); CPU runs are deterministic without it")
    compile: bool = setting(False, "torch.compile the training step's losses, forward and backward (Adam stays eager; "
                            "DP trains eagerly). Losses equal eager ones to float32 rounding and a compiled run "
                            "resumes bit-exactly; the first step compiles (seconds to minutes). Whether it pays on "
                            "a machine: docs/results.md")
    steps: int = setting(1_000_000, "gradient steps (Table 6: 1M locomotion, 15000 lift-barrier, 38800 place-food)",
                         COUNT, preset_decides=True)
    batch_size: int = setting(1024, "samples per step (Table 6: 1024 locomotion, 256 manipulation; DP 64)", COUNT,
                              preset_decides=True)


# --- goal mixtures


@dataclass(frozen=True)
class GoalMixture:
    """Where a batch's relabeled goals come from: the current state, a later state of the same trajectory
    (a geometric offset when ``geom_sample``, else uniform), or a random dataset state. ``role`` names the
    settings it is read from ("value": ``value_p_curgoal`` ...), for the error messages."""

    p_curgoal: float
    p_trajgoal: float
    p_randomgoal: float
    geom_sample: bool
    role: str = dataclasses.field(default="", compare=False)

    PARTS = ("p_curgoal", "p_trajgoal", "p_randomgoal", "geom_sample")

    def __post_init__(self):
        shares = (self.p_curgoal, self.p_trajgoal, self.p_randomgoal)
        if abs(sum(shares) - 1.0) > 1e-6:
            names = [f"{self.role}_{part}" if self.role else part for part in self.PARTS[:3]]
            raise ValueError(f"{'settings' if self.role else 'goal probabilities'} {' + '.join(names)} must sum "
                             f"to 1, got {' + '.join(str(p) for p in shares)}")


GOAL_SETTING_HELP = {
    "p_curgoal": "share of goals that are the current state",
    "p_trajgoal": "share of goals that are a later state of the same trajectory",
    "p_randomgoal": "share of goals that are a random dataset state",
    "geom_sample": "same-trajectory goals at a geometric offset (success prob 1 - discount), else uniform",
}


def goal_settings(role: str, default: GoalMixture, parts: tuple = GoalMixture.PARTS) -> type:
    """A config mixin holding one goal mixture's settings ``{role}_{part}`` (``default``'s values), and the
    property ``{role}_goals`` that reads them as a ``GoalMixture``. With fewer ``parts`` the others keep the
    default's values, the trajectory share taking what the random one leaves (HIQL's high-level goals)."""
    fields = []
    for part in parts:
        value = getattr(default, part)
        rule = PROBABILITY if part.startswith("p_") else None
        fields.append((f"{role}_{part}", builtins.type(value),
                       setting(value, f"{role} goals: {GOAL_SETTING_HELP[part]}", rule, goal_mixture=role)))
    cls = dataclasses.make_dataclass(f"{role.title()}GoalSettings", fields, namespace={
        f"{role}_goals": property(lambda cfg: goal_mixture(cfg, role, default))})
    cls.__module__ = __name__  # make_dataclass would name the dataclasses module
    return cls


def goal_mixture(cfg, role: str, default: GoalMixture) -> GoalMixture:
    values = {part: getattr(cfg, f"{role}_{part}", getattr(default, part)) for part in GoalMixture.PARTS}
    if not hasattr(cfg, f"{role}_p_trajgoal"):
        values["p_trajgoal"] = 1.0 - values["p_curgoal"] - values["p_randomgoal"]
    return GoalMixture(**values, role=role)


def check_goal_mixtures(cfg):
    """Each goal mixture of a config sums to 1 (``GoalMixture`` says so when it does not)."""
    for role in {f.metadata.get("goal_mixture") for f in dataclasses.fields(cfg)} - {None}:
        getattr(cfg, f"{role}_goals")


# --- settings several algorithms share


@dataclass
class EncoderConfig:
    """The encoder seam every algorithm's config inherits (OGBench: ``encoder``, ``p_aug``)."""

    encoder: str = setting("mlp", "mlp: state vectors as they are; impala_small: the IMPALA CNN for 64x64 images")
    encoder_dim: int = setting(512, "width of the image encoder's dense output layer", COUNT)
    p_aug: float = setting(0.0, "probability that a batch gets random crops (pad 4; pixels only, Table 6: 0.5)",
                           PROBABILITY)
    # not in OGBench's impala_small; on in runs saved before the setting existed (checkpoints.LEGACY_SETTINGS)
    encoder_layer_norm: bool = setting(False, "a LayerNorm on the image encoder's output features")
    state_norm: bool = setting(False, "z-score every state-vector input by the training dataset's per-dimension "
                               "mean and std (floored at 0.01), kept in the checkpoint; the preset turns it on "
                               "for manipulation from state, where positions differ by centimetres")


@dataclass
class MLPConfig:
    """What the five Table 6 baselines (all but DP) share: Adam's rate, the MLPs' size, the discount."""

    lr: float = setting(3e-4, "Adam learning rate", POSITIVE)
    hidden: int = setting(512, "hidden width of every MLP", COUNT)
    layers: int = setting(3, "hidden layers per MLP", COUNT)
    discount: float = setting(0.99, "discount (Table 6: 0.99, 0.995 on antmaze-giant); also the geometric goal "
                              "offsets' success prob 1 - discount", PROBABILITY)


@dataclass
class ActorConfig:
    """The Gaussian actor's settings (OGBench's)."""

    const_std: bool = setting(True, "a fixed action std instead of a learned one")
    actor_layer_norm: bool = setting(False, "LayerNorm in the actor's MLP (OGBench actors have none)")


@dataclass
class TargetConfig:
    """Polyak-averaged target networks."""

    tau: float = setting(0.005, "target-network smoothing: target <- (1 - tau) target + tau online", PROBABILITY)


# OGBench HIQL's value goals (IHIQL, HIQL-CTDE, GCOMIGA, GCOMAR): current 0.2, same-trajectory geometric 0.5, random 0.3
ValueGoalConfig = goal_settings("value", GoalMixture(0.2, 0.5, 0.3, True))
# OGBench GCBC's actor goals (GCMBC, ICRL): same-trajectory future states at uniform offsets
ActorGoalConfig = goal_settings("actor", GoalMixture(0.0, 1.0, 0.0, False))


# --- parsing


def field_names(cls) -> set:
    return {f.name for f in dataclasses.fields(cls)}


def config_from_dict(cls, values: dict):
    """Build a config dataclass, rejecting unknown keys (with the list of valid ones), values of the wrong
    type for their field (``--set lr=abc``; int fields take integers, float fields any number, tuples a
    list), values outside the field's range rule and goal mixtures that do not sum to 1."""
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(values) - set(fields))
    if unknown:
        raise ValueError(f"unknown {cls.__name__} keys {unknown}; valid: {sorted(fields)}")
    out = {key: checked(fields[key], value) for key, value in values.items()}
    cfg = cls(**out)
    check_goal_mixtures(cfg)
    return cfg


def checked(f: dataclasses.Field, value):
    """``value`` as field ``f``'s type, checked against its range rule (each element of a tuple)."""
    value = _typed(f.name, value, f.metadata.get("type", type(f.default)), f.default, f.metadata)
    rule = f.metadata.get("rule")
    if rule is not None and value is not None:
        for v in value if isinstance(value, tuple) else (value,):
            if isinstance(v, bool) or not isinstance(v, (int, float, str)):
                continue
            rule.check(f.name, v)
    return value


def _typed(key, value, kind, default, metadata=None):
    def wrong(what):
        return ValueError(f"setting {key} must be {what}, got {value!r} (e.g. --set {key}={_example(default, kind)})")

    if value is None and default is None:
        return None
    if kind is bool:
        if not isinstance(value, bool):
            raise wrong("true or false")
    elif kind is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise wrong("an integer")
    elif kind is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)) or value != value:
            raise wrong("a number")
        value = float(value)
    elif kind is str:
        if not isinstance(value, str):
            raise wrong("a string")
    elif kind is tuple:
        if not isinstance(value, (list, tuple)) or any(isinstance(v, (list, tuple, dict)) for v in value):
            raise wrong("a list")
        items, length = (metadata or {}).get("items"), (metadata or {}).get("length")
        if items is not None or length is not None:
            what = f"a list of {length or ''} {'integers' if items is int else 'numbers'}".replace("  ", " ")
            if length is not None and len(value) != length:
                raise wrong(what)
            if items is not None and not all(_is_a(v, items) for v in value):
                raise wrong(what)
            value = [float(v) if items is float else v for v in value]
        value = tuple(value)
    return value


def _is_a(value, kind) -> bool:
    """An int (not a bool) for ``kind`` int; any number but NaN for float."""
    if isinstance(value, bool):
        return False
    return isinstance(value, int) if kind is int else isinstance(value, (int, float)) and value == value


def _example(default, kind):
    if default is None:
        return {int: 1, float: 1.0, bool: "true", str: "NAME"}.get(kind, default)
    if isinstance(default, bool):
        return str(default).lower()
    if isinstance(default, tuple):
        return "[" + ",".join(str(v) for v in default) + "]"
    return default
