"""The opt-in compiled training step (train setting ``compile``, ``mango train --compile``).

``compiled_update(agent)`` returns a drop-in for ``agent.update``: the same step (``Agent.gradient_step``: losses,
backward, Adam, target update) with ``agent.losses`` run through ``torch.compile``; inductor fuses the
elementwise work around the matmuls into generated C++ loops, forward and backward, and leaves the matmuls
to MKL. On the 2-core CPU this measured no faster than eager (docs/results.md, "Compiled training step"):
at one thread the eager per-op overhead is a few percent of the step. It is kept opt-in for machines where
launch overhead weighs more.

Compiled losses agree with eager ones to float32 rounding (inductor reorders sums), not bit for bit; a
compiled run is still a deterministic function of its config, so it resumes bit-exactly as a compiled run.
"""

from __future__ import annotations

import torch

from .common import Agent


def compiles(agent) -> bool:
    """Whether ``compiled_update`` covers this agent: only agents that keep ``Agent.update`` as their step.
    An agent with its own ``update`` (DP: learning-rate warm-up, EMA weights) trains eagerly."""
    return type(agent).update is Agent.update


def compiled_update(agent):
    """``agent.update``'s step with the losses compiled, forward and backward (built lazily: the first call
    compiles, tens of seconds to minutes on CPU). Adam stays eager: torch's fused Adam is one kernel already,
    and dynamo does not trace it."""
    losses = torch.compile(agent.losses, dynamic=False)
    return lambda batch: agent.gradient_step(losses, batch)


def use_compiled_update(agent, asked: bool) -> bool:
    """``train.build``'s hook for the ``compile`` setting: give ``agent`` the compiled step and return True, or,
    for an agent ``compiled_update`` does not cover, say so in one line and keep the eager step."""
    if not asked:
        return False
    if not compiles(agent):
        print(f"note: compile: {type(agent).__name__} has its own update step (not compiled); training eagerly")
        return False
    agent.update = compiled_update(agent)  # an instance attribute: the class's eager update stays as it is
    return True
