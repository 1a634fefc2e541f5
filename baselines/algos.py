"""The algorithms by name: ``--algo NAME`` -> its agent class (imported on first use)."""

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
ALGOS = tuple(ALGO_CLASSES)


def agent_class(algo: str):
    if algo not in ALGO_CLASSES:
        raise ValueError(f"unknown algo {algo!r}; choose one of {', '.join(ALGOS)}")
    module, name = ALGO_CLASSES[algo]
    return getattr(importlib.import_module(module), name)
