"""The algorithms by name: ``--algo NAME`` -> its agent class (imported on first use). A new algorithm is one
line here and one in ``baselines/presets.py``'s ``PRESETS`` (docs/adding-an-algorithm.md)."""

from __future__ import annotations

import importlib

ALGO_CLASSES = {
    "gcmbc": ("baselines.gcmbc", "GCMBC"),
    "icrl": ("baselines.icrl", "ICRL"),
    "ihiql": ("baselines.ihiql", "IHIQL"),
    "hiql_ctde": ("baselines.hiql_ctde", "HIQLCTDE"),
    "gcomiga": ("baselines.gcomiga", "GCOMIGA"),
    "gcomar": ("baselines.gcomar", "GCOMAR"),
    "dp": ("baselines.dp", "DP"),
}
ALGOS = tuple(ALGO_CLASSES)  # the shipped ones (what scripts/loss_fingerprint.py and benchmarks cover)


def algo_names() -> tuple[str, ...]:
    """Every registered algorithm, the ones added since start-up included (help texts, checks, reports)."""
    return tuple(ALGO_CLASSES)


def agent_class(algo: str):
    if algo not in ALGO_CLASSES:
        raise ValueError(f"unknown algo {algo!r}; choose one of {', '.join(algo_names())}")
    module, name = ALGO_CLASSES[algo]
    return getattr(importlib.import_module(module), name)
