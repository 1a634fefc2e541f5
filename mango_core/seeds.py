"""Every seed the benchmark derives, from one place: named streams of ``numpy.random.SeedSequence``.

A stream is the entropy ``[seed, stream id, *index]``: the datasets' ``train`` and ``val`` splits (index:
the episode or attempt), the manipulation evaluation's ``eval`` (index: the episode) and the locomotion
evaluation's ``loco_eval`` (index: goal, episode). Streams never share an id, so no evaluation episode
starts from a dataset episode's seed by construction, and a split is its own stream, not a continuation of
another. Each stream has a fixed index length: SeedSequence pads entropy shorter than four words with zeros,
so ``[s, 2, i]`` and ``[s, 2, i, 0]`` are the same sequence, and two index lengths in one stream could meet.

The ids are fixed for good: the shipped datasets and the reported evaluations were made with them.
"""

from __future__ import annotations

import numpy as np

STREAMS = {"train": 0, "val": 1, "eval": 2, "loco_eval": 3}  # name -> id (the second entropy word)
INDEX_WORDS = {"train": 1, "val": 1, "eval": 1, "loco_eval": 2}  # the index length of each stream


def stream(seed: int, name: str, *index: int) -> np.random.SeedSequence:
    """The SeedSequence of item ``index`` of stream ``name`` under the run's ``seed``."""
    if name not in STREAMS:
        raise ValueError(f"unknown seed stream {name!r}; the streams are {', '.join(STREAMS)}")
    if len(index) != INDEX_WORDS[name]:
        raise ValueError(f"seed stream {name!r} takes {INDEX_WORDS[name]} index word(s), got {index!r}")
    return np.random.SeedSequence([int(seed), STREAMS[name], *(int(i) for i in index)])


def episode_seed(seed: int, name: str, *index: int) -> int:
    """An env reset seed from stream ``name``: 31 bits, so it fits a signed 32-bit int and numpy's legacy seed."""
    return int(stream(seed, name, *index).generate_state(1)[0] >> 1)


def eval_seeds(episodes: int, seed: int, exclude=()) -> list[int]:
    """The manipulation evaluation's episode seeds: the first ``episodes`` of stream ``eval`` not in ``exclude``
    (a trained run's dataset seeds, which the streams already keep apart; the check makes it a guarantee)."""
    exclude, out, i = {int(s) for s in exclude}, [], 0
    while len(out) < episodes:
        s = episode_seed(seed, "eval", i)
        if s not in exclude:
            out.append(s)
        i += 1
    return out


def loco_eval_seed(seed: int, goal: int, episode: int) -> int:
    """The reset seed of episode ``episode`` of locomotion goal ``goal`` (1..5): stream ``loco_eval``."""
    return episode_seed(seed, "loco_eval", goal, episode)
