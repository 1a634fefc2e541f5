"""Table 6 hyperparameters per task and algorithm where they differ from the configs' defaults (every key is
overridable; ``train.resolve_config`` refuses a key the algorithm's config or ``TrainConfig`` lacks).

Locomotion: 1M steps, batch 1024, hidden 512, discount 0.99 (0.995 on antmaze-giant), subgoal k = 25,
IHIQL/HIQL-CTDE AWR alpha 3 (10 on antmaze-explore), ICRL DDPG+BC alpha 0.1 (antmaze navigate/stitch),
0.003 (antmaze-explore), 0.3 (antsoccer); GCOMIGA mixer 128, alpha 10; GCOMAR rectification 2 x 20 samples,
5 elites, actor coefficient / CQL alpha 0.5 / 5 (navigate), 0.7 / 1 (stitch), 1 / 1 (explore), 1 / 5
(antsoccer). Manipulation: batch 256, 15000 steps (lift-barrier) / 38800
(place-food), k = 10, ICRL with AWR alpha 3; every network reads the agents' 64x64 cameras through
OGBench's ``impala_small`` encoder, with random crops on half the batches (``p_aug = 0.5``), and IHIQL's low
actor trains the goal representation (OGBench's pixel HIQL). From state (``obs="state"``, not in Table 6) the
same budgets, the MLPs reading the state vectors as OGBench's state-based runs do. Pointmaze (our
cheap development task, not in Table 6) uses the locomotion values.

DP (not in Table 6) keeps Diffusion Policy's image defaults (``baselines.dp.DPConfig``: batch 64, AdamW 1e-4)
and trains on as many samples as the others: 4x their steps at a quarter of their batch (60 000 steps on
lift-barrier, 155 200 on place-food).
"""

from __future__ import annotations

from dataclasses import dataclass

from mango_core.task_names import split_loco_name

from .algos import ALGO_CLASSES, algo_names

MANIPULATION = {"lift-barrier": 15000, "place-food": 38800}


def task_kind(task: str) -> tuple[str, str, str]:
    """(family, maze, dataset type) for locomotion names, ('manip', name, '') for manipulation tasks."""
    base = task.split("/")[-1]
    for name in MANIPULATION:
        if base.startswith(name):
            return "manip", name, ""
    loco = split_loco_name(base)
    if loco is not None:
        return loco
    raise ValueError(f"no Table 6 preset for task {task!r}; expected an antmaze-/antsoccer-/pointmaze- name "
                     f"or one of {sorted(MANIPULATION)}")


PIXELS = {"encoder": "impala_small", "p_aug": 0.5}  # every network reads the 64x64 cameras
# Manipulation's state vectors are world-frame positions and quaternions whose spread in the data is 1-30 cm:
# raw, the centimetres a grasp turns on are hundredths of an input unit (docs/results.md: 0 % against 52 %).
MANIP_STATE = {"state_norm": True}


@dataclass(frozen=True)
class TaskKind:
    family: str  # "antmaze", "antsoccer", "pointmaze" or "manip"
    maze: str  # the maze's size, or the manipulation task's name
    dataset_type: str  # navigate, stitch, explore ("" for manipulation)
    pixels: bool = False  # the agents observe their cameras (manipulation's default)

    @property
    def manip(self) -> bool:
        return self.family == "manip"

    @property
    def antmaze_explore(self) -> bool:
        return self.family == "antmaze" and self.dataset_type == "explore"


def table6_train(kind: TaskKind) -> dict:
    """Steps and batch of the five Table 6 baselines (TrainConfig's defaults are locomotion's)."""
    return {"steps": MANIPULATION[kind.maze], "batch_size": 256} if kind.manip else {}


def table6_discount(kind: TaskKind) -> dict:
    return {"discount": 0.995} if kind.family == "antmaze" and kind.maze == "giant" else {}


def shared_preset(kind: TaskKind) -> tuple[dict, dict]:
    """GCMBC's and GCOMIGA's: Table 6 gives them nothing beyond what it gives every baseline."""
    return table6_train(kind), table6_discount(kind)


def icrl_preset(kind: TaskKind) -> tuple[dict, dict]:
    if kind.manip:
        actor = {"actor_loss": "awr", "alpha": 3.0}
    elif kind.family == "antsoccer":
        actor = {"alpha": 0.3}
    else:
        actor = {"alpha": 0.003} if kind.dataset_type == "explore" else {}  # navigate, stitch: the default 0.1
    return table6_train(kind), {**table6_discount(kind), **actor}


def hiql_ctde_preset(kind: TaskKind) -> tuple[dict, dict]:
    agent = table6_discount(kind)
    if kind.antmaze_explore:
        agent.update(low_alpha=10.0, high_alpha=10.0)
    if kind.manip:
        agent["subgoal_steps"] = 10
    return table6_train(kind), agent


def ihiql_preset(kind: TaskKind) -> tuple[dict, dict]:
    train, agent = hiql_ctde_preset(kind)
    if kind.pixels:  # OGBench's pixel HIQL recipe; HIQL-CTDE's local phi gets it already
        agent["low_actor_rep_grad"] = True
    return train, agent


def gcomar_preset(kind: TaskKind) -> tuple[dict, dict]:
    """Table 6 per dataset type; manipulation and pointmaze take the navigate values (the defaults)."""
    if kind.family == "antsoccer":
        by_type = {"beta": 1.0}
    else:
        by_type = {"stitch": {"beta": 0.7, "cql_alpha": 1.0}, "explore": {"beta": 1.0, "cql_alpha": 1.0}}.get(
            kind.dataset_type, {})
    return table6_train(kind), {**table6_discount(kind), **by_type}


def dp_preset(kind: TaskKind) -> tuple[dict, dict]:
    """DP trains on as many samples as the others: 4x their steps at a quarter of their batch."""
    train = {"steps": 4 * MANIPULATION[kind.maze], "batch_size": 64} if kind.manip else {"batch_size": 64}
    return train, {}


PRESETS = {"gcmbc": shared_preset, "icrl": icrl_preset, "ihiql": ihiql_preset, "hiql_ctde": hiql_ctde_preset,
           "gcomiga": shared_preset, "gcomar": gcomar_preset, "dp": dp_preset}


def observations(task: str, obs: str | None) -> str:
    """What a run's agents observe: ``obs`` checked against the task's family (None: pixels for manipulation,
    state for locomotion)."""
    manip = task_kind(task)[0] == "manip"
    if obs is None:
        return "pixels" if manip else "state"
    if obs == "pixels" and not manip:
        raise ValueError(f"--obs pixels: {task} is a locomotion task, whose datasets are state vectors; leave --obs out")
    return obs


def preset(task: str, algo: str, obs: str | None = None) -> dict:
    """{"train": {...}, "agent": {...}}: what Table 6 sets for ``task`` and ``algo`` beyond the defaults
    (``config.TrainConfig``, the algorithm's ``Config``); every key is one of theirs. Manipulation from pixels
    reads them with ``impala_small`` and random crops; from state (``obs="state"``) with the MLPs alone."""
    if algo not in PRESETS:
        if algo in ALGO_CLASSES:  # registered in algos.py, its preset forgotten: the developer's fix, not the user's
            raise ValueError(f"algo {algo!r} is registered in baselines/algos.py but has no preset; add "
                             f"\"{algo}\": shared_preset (or a preset of its own) to PRESETS in baselines/presets.py")
        raise ValueError(f"unknown algo {algo!r}; choose one of {', '.join(algo_names())}")
    kind = TaskKind(*task_kind(task), pixels=observations(task, obs) == "pixels")
    train, agent = PRESETS[algo](kind)
    by_obs = PIXELS if kind.pixels else MANIP_STATE if kind.manip else {}
    return {"train": train, "agent": {**by_obs, **agent}}
