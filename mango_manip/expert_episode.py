"""One episode of the scripted expert on a raw task, with the goals it reaches in order.

The goal images of ``mango_manip.env`` and the success counts of ``mango expert-success`` both come from
here. (It sits outside ``expert.py`` because that file's checksum is the datasets' ``expert_sha256``.)
"""

from __future__ import annotations

import numpy as np

from .expert import make_expert


def run_expert_episode(task, seed, noise=0.0, jitter=0, frozen=None, max_steps=None, settle_steps=20,
                       on_reached=None):
    """Run the scripted expert on a raw task from ``seed``.

    Returns ``(first, ever, extra)``: the step at which each goal was first reached in order, whether each
    goal's predicate held at any step regardless of order, and task measurements (lift-barrier: the
    highest each bar end got above its rest height). ``on_reached(k)`` is called as goal ``k`` is first
    reached in order. The run stops when every goal is reached, or ``settle_steps`` after the script ran out
    (objects settle; None: at ``max_steps``, default the task's horizon).
    """
    task.task_rng = np.random.default_rng(seed)
    task.reset()
    expert = make_expert(task, seed=seed, noise=noise, jitter=jitter, frozen=frozen)
    n = len(task.goal_names)
    memo, first, ever, k, done_at = {}, [None] * n, [False] * n, 0, None
    rise = [0.0, 0.0]
    rest = [task.end_pos(i)[2] for i in (0, 1)] if hasattr(task, "end_pos") else None
    for step in range(max_steps or task.horizon):
        a = expert.act()
        task.control_step(np.concatenate([a["agent_0"], a["agent_1"]]))
        holds = task.goal_checks(memo)
        ever = [e or bool(h) for e, h in zip(ever, holds)]
        if rest is not None:
            rise = [max(r, task.end_pos(i)[2] - rest[i]) for i, r in enumerate(rise)]
        while k < n and holds[k]:
            first[k] = step + 1
            if on_reached is not None:
                on_reached(k)
            k += 1
        if done_at is None and expert.done:
            done_at = step
        if k == n or (settle_steps is not None and done_at is not None and step >= done_at + settle_steps):
            break
    return first, ever, {"end_rise": rise} if rest is not None else {}
