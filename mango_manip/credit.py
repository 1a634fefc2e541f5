"""The one rule by which a manipulation episode's goals are credited, shared by the env and the expert.

Goals are reached in order. At each control step, starting from the active goal, every goal whose predicate
holds now is credited, one after the other, until the first that does not: a state in which *dock* and
*grab* both hold credits both at that step, as a person watching that frame would. The env
(``BimanualEnv.step``) and the expert's goal images (``run_expert_episode``) both call ``credit``, so an
agent shown goal k's image is shown the state in which the expert was first credited with goal k.
"""

from __future__ import annotations


def credit(holds, active: int, sequential: bool = True) -> int:
    """The index of the first goal still to reach after this step's flags ``holds`` (one bool per goal, in
    order), given that goal ``active`` was the first still to reach before it. ``sequential=False`` (one
    goal given alone): only goal ``active`` can be credited. The goals ``active .. result - 1`` are the ones
    this step credits; ``result == len(holds)`` means the last goal has been reached."""
    n = len(holds)
    if not 0 <= active <= n:
        raise ValueError(f"active goal must be in 0..{n}, got {active!r}")
    if not sequential:
        return active + 1 if active < n and holds[active] else active
    while active < n and holds[active]:
        active += 1
    return active
