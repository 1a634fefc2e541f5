"""Expert success per goal over many seeds, without rendering: ``mango expert-success TASK``.

A goal counts as reached when its predicate holds after every earlier goal was reached (the sequential
evaluation order); the whole task succeeds when the last goal is reached.
"""

from __future__ import annotations

import multiprocessing as mp

import numpy as np
from tqdm import tqdm

from mango_core.process_setup import quiet_third_party_logs

from .tasks import task_spec


_TASK = None


def _init(name):
    global _TASK
    quiet_third_party_logs()  # a spawned worker starts without its parent's logging set-up; before robosuite
    _TASK = task_spec(name).task_class()


def _worker(args):
    # imported here, not at the top: a spawned worker imports this module before ``_init`` runs, and
    # the expert imports robosuite, whose import-time advice must find the logs already quieted
    from .expert import run_expert_episode

    seed, noise, jitter, frozen = args
    return run_expert_episode(_TASK, seed, noise, jitter, frozen)


def expert_success(name, seeds=100, noise=0.0, jitter=0, frozen=None, workers=2, progress=True):
    """Fractions of seeds 0..seeds-1 on which the expert reached each goal in order, plus the per-seed steps."""
    if frozen is not None and (isinstance(frozen, bool) or frozen not in (0, 1)):  # else no arm is frozen, silently
        raise ValueError(f"frozen must be an arm, 0 or 1, or None; got {frozen!r}")
    names = task_spec(name).goal_names  # an unknown task fails here, not in every worker
    results = {}
    # one task per worker process (building one takes ~10 s), seeds handed out one at a time
    with mp.get_context("spawn").Pool(workers, initializer=_init, initargs=(name,)) as pool:
        it = pool.imap(_worker, [(s, noise, jitter, frozen) for s in range(seeds)])
        for s, r in enumerate(tqdm(it, total=seeds, desc=f"{name} expert", disable=not progress)):
            results[s] = r
    firsts = [results[s][0] for s in range(seeds)]
    evers = [results[s][1] for s in range(seeds)]
    rates = {g: float(np.mean([f[k] is not None for f in firsts])) for k, g in enumerate(names)}
    ever = {g: float(np.mean([e[k] for e in evers])) for k, g in enumerate(names)}
    out = {"task": name, "seeds": seeds, "noise": noise, "jitter": jitter, "frozen": frozen,
           "goal_success": rates, "task_success": rates[names[-1]], "ever_held": ever}
    extras = [results[s][2] for s in range(seeds)]
    if extras and "end_rise" in extras[0]:
        rise = np.array([x["end_rise"] for x in extras])
        out["end_rise_max_m"] = [round(float(v), 4) for v in rise.max(axis=0)]
        out["end_rise_mean_m"] = [round(float(v), 4) for v in rise.mean(axis=0)]
    steps = [f[-1] for f in firsts if f[-1] is not None]
    out["mean_steps_to_success"] = float(np.mean(steps)) if steps else None
    out["first_steps"] = firsts
    return out
