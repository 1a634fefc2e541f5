"""Seeding ogbench's envs: the one module of the project that touches numpy's global RNG.

ogbench draws part of its randomness from numpy's *global* RNG (``np.random.uniform`` / ``randint`` /
``randn``) rather than from the env's own generator: a maze reset's start and goal noise, a random task id,
teleporter exits, the ant-ball env's start, ball and goal, and the direction wrapper's commanded directions.
A maze reset also takes a few random settling steps from the action space's RNG. ``env.reset(seed=...)``
seeds only the env's generator, so a reproducible ogbench episode needs the global RNG (and, for the mazes,
the action space) seeded too, and numpy offers no way to hand ogbench a generator of its own. Callers
pass every seed explicitly; nothing is kept on the env.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class ResetSeeds:
    """A seed for each RNG an ogbench maze reset draws from."""

    global_numpy: int  # numpy's global RNG: start/goal noise, task ids, teleporter exits
    action_space: int  # the action space's RNG: the settling steps inside the reset
    env: int  # gymnasium's ``env.np_random``: the robot's initial joint noise

    @classmethod
    def same(cls, seed: int) -> "ResetSeeds":
        """One seed for all three (the env's ``reset(seed)``); datagen draws three from its SeedSequence."""
        return cls(seed, seed, seed)


def seed_global_numpy(seed: int) -> None:
    """Seed numpy's global RNG, which ogbench draws from (the module docstring says where)."""
    np.random.seed(seed)


def global_numpy_state() -> tuple:
    """numpy's global RNG state, for a checkpoint that must resume ogbench's draws where they stopped."""
    return np.random.get_state()


def set_global_numpy_state(state: tuple) -> None:
    np.random.set_state(state)


def seeded_reset(env, seeds: ResetSeeds | None, options=None):
    """``env.reset(options=options)`` with every RNG an ogbench maze reset draws from seeded first;
    ``seeds=None`` is an unseeded reset."""
    if seeds is None:
        return env.reset(seed=None, options=options)
    seed_global_numpy(seeds.global_numpy)
    env.unwrapped.action_space.seed(seeds.action_space)
    return env.reset(seed=seeds.env, options=options)
