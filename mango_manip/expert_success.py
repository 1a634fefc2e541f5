"""Expert success per goal over many seeds, without rendering: ``mango expert-success TASK``.

A goal counts as reached when its predicate holds after every earlier goal was reached (the sequential
evaluation order); the whole task succeeds when the last goal is reached.
"""

from __future__ import annotations

import multiprocessing as mp

import numpy as np


def run_expert_episode(task, seed, noise=0.0, jitter=0, frozen=None, max_steps=None):
    """Run the scripted expert on a raw task from ``seed``.

    Returns ``(first, ever, extra)``: the step at which each goal was first reached in order, whether each
    goal's predicate held at any step regardless of order, and task measurements (lift-barrier: the
    highest each bar end got above its rest height).
    """
    from .expert import make_expert

    task.task_rng = np.random.default_rng(seed)
    task.reset()
    expert = make_expert(task, seed=seed, noise=noise, jitter=jitter, frozen=frozen)
    n = len(task.goal_names)
    memo, first, ever, k, done_at = {}, [None] * n, [False] * n, 0, None
    rise = [0.0, 0.0]
    rest = [task.end_pos(i)[2] for i in (0, 1)] if hasattr(task, "end_pos") else None
    for step in range(max_steps or task.horizon):
        a = expert.act()
        task.step(np.concatenate([a["agent_0"], a["agent_1"]]))
        holds = task.goal_checks(memo)
        ever = [e or bool(h) for e, h in zip(ever, holds)]
        if rest is not None:
            rise = [max(r, task.end_pos(i)[2] - rest[i]) for i, r in enumerate(rise)]
        while k < len(first) and holds[k]:
            first[k] = step + 1
            k += 1
        if done_at is None and expert.done:
            done_at = step
        # stop when every goal is reached, or a while after the script ran out (objects settle)
        if k == len(first) or (done_at is not None and step >= done_at + 20):
            break
    return first, ever, {"end_rise": rise} if rest is not None else {}


_TASK = None


def _init(name):
    global _TASK
    from .env import task_class

    _TASK = task_class(name)()


def _worker(args):
    seed, noise, jitter, frozen = args
    return run_expert_episode(_TASK, seed, noise, jitter, frozen)


def expert_success(name, seeds=100, noise=0.0, jitter=0, frozen=None, workers=2, progress=True):
    """Fractions of seeds 0..seeds-1 on which the expert reached each goal in order, plus the per-seed steps."""
    from tqdm import tqdm

    results = {}
    # one task per worker process (building one takes ~10 s), seeds handed out one at a time
    with mp.get_context("spawn").Pool(workers, initializer=_init, initargs=(name,)) as pool:
        it = pool.imap(_worker, [(s, noise, jitter, frozen) for s in range(seeds)])
        for s, r in enumerate(tqdm(it, total=seeds, desc=f"{name} expert", disable=not progress)):
            results[s] = r
    firsts = [results[s][0] for s in range(seeds)]
    evers = [results[s][1] for s in range(seeds)]
    from .env import task_class

    names = task_class(name).goal_names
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
