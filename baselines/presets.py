"""Table 6 hyperparameters per task and algorithm (the defaults of ``mango train``; every key is overridable).

Locomotion: 1M steps, batch 1024, hidden 512, discount 0.99 (0.995 on antmaze-giant), subgoal k = 25,
IHIQL/HIQL-CTDE AWR alpha 3 (10 on antmaze-explore), ICRL DDPG+BC alpha 0.1 (antmaze navigate/stitch),
0.003 (antmaze-explore), 0.3 (antsoccer); GCOMIGA mixer 128, alpha 10; GCOMAR rectification 2 x 20 samples,
5 elites, actor coefficient / CQL alpha 0.5 / 5 (navigate), 0.7 / 1 (stitch), 1 / 1 (explore), 1 / 5
(antsoccer). Manipulation: batch 256, 15000 steps (lift-barrier) / 38800
(place-food), k = 10, ICRL with AWR alpha 3; every network reads the agents' 64x64 cameras through
OGBench's ``impala_small`` encoder, with random crops on half the batches (``p_aug = 0.5``). Pointmaze (our
cheap development task, not in Table 6) uses the locomotion values.

DP (not in Table 6) keeps Diffusion Policy's image defaults (``baselines.dp.DPConfig``: batch 64, AdamW 1e-4)
and trains on as many samples as the others: 4x their steps at a quarter of their batch (60 000 steps on
lift-barrier, 155 200 on place-food).
"""

from __future__ import annotations

from mango_core.task_names import split_loco_name

from .algos import ALGOS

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


def preset(task: str, algo: str) -> dict:
    """{"train": {...}, "agent": {...}} for ``task`` and ``algo``."""
    if algo not in ALGOS:
        raise ValueError(f"unknown algo {algo!r}; choose one of {', '.join(ALGOS)}")
    family, maze, dtype = task_kind(task)
    manip = family == "manip"
    pixels = {"encoder": "impala_small", "encoder_dim": 512, "p_aug": 0.5} if manip else {}
    if algo == "dp":
        steps = 4 * MANIPULATION[maze] if manip else 1_000_000
        return {"train": {"steps": steps, "batch_size": 64}, "agent": pixels}
    train = {"steps": MANIPULATION[maze] if manip else 1_000_000, "batch_size": 256 if manip else 1024}
    agent = {"hidden": 512, "lr": 3e-4, "discount": 0.995 if (family == "antmaze" and maze == "giant") else 0.99}
    agent.update(pixels)
    if algo in ("ihiql", "hiql_ctde"):
        alpha = 10.0 if (family == "antmaze" and dtype == "explore") else 3.0
        agent.update(expectile=0.7, tau=0.005, subgoal_steps=10 if manip else 25, rep_dim=10,
                     low_alpha=alpha, high_alpha=alpha)
        if manip and algo == "ihiql":  # OGBench's pixel HIQL recipe; HIQL-CTDE's local phi gets it already
            agent["low_actor_rep_grad"] = True
    elif algo == "gcomiga":
        agent.update(alpha=10.0, mix_hidden=128, tau=0.005)
    elif algo == "gcomar":  # Table 6 per dataset type; manipulation and pointmaze take the navigate values
        beta, cql = {"stitch": (0.7, 1.0), "explore": (1.0, 1.0)}.get(dtype, (0.5, 5.0))
        if family == "antsoccer":
            beta, cql = 1.0, 5.0
        agent.update(beta=beta, cql_alpha=cql, rect_iters=2, rect_samples=20, rect_elites=5, tau=0.005)
    elif algo == "icrl":
        if manip:
            agent.update(actor_loss="awr", alpha=3.0)
        else:
            alpha = {"explore": 0.003}.get(dtype, 0.1) if family != "antsoccer" else 0.3
            agent.update(actor_loss="ddpgbc", alpha=alpha)
        agent["latent_dim"] = 512
    return {"train": train, "agent": agent}
