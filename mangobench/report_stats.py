"""Seed statistics of the report: mean ± std over runs, the interquartile mean, and 95 % stratified-bootstrap
confidence intervals of both (Agarwal et al., 2021, "Deep Reinforcement Learning at the Edge of the
Statistical Precipice"; rliable's recipe), computed by ``scipy.stats.bootstrap``.

Scores are a matrix of runs (seeds) × strata: the five evaluation goals of one dataset, or every (dataset,
goal) pair of an aggregate. Stratified: each stratum's runs are resampled on their own, as rliable does for
tasks, so a resample keeps every goal. The IQM is the mean of the middle 50 % of all scores
(``scipy.stats.trim_mean(·, 0.25)``, rliable's definition). Intervals are percentile intervals (rliable's
default; BCa breaks down on the all-equal scores small grids often give). The generator has a fixed seed, so
a report is a deterministic function of its runs.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

# scipy.stats (4.3-5.0 s to import, measured on a loaded 2-core machine) inside the two functions that use it:
# `mango report` refuses a wrong folder, and reads and checks every run, before any statistic is computed

CONFIDENCE = 0.95
RESAMPLES = 9999  # scipy's default
SEED = 0


def iqm(scores, axis=None) -> np.ndarray:
    from scipy.stats import trim_mean

    return trim_mean(scores, 0.25, axis=axis)


def _pooled(statistic):
    """A statistic of all strata together, in scipy's vectorized form (resamples on the leading axes)."""
    def pooled(*strata, axis=-1):
        return statistic(np.concatenate(strata, axis=axis), axis=axis)

    return pooled


def _mean(scores, axis=None):
    return np.mean(scores, axis=axis)


STATISTICS = {"mean": _mean, "iqm": iqm}


def stratified_ci(strata, statistic: str = "mean", seed: int = SEED, resamples: int = RESAMPLES):
    """(low, high) of the 95 % stratified-bootstrap interval of ``statistic`` ("mean" or "iqm") over the pooled
    strata; None where a stratum has fewer than two runs (one run has no spread to resample)."""
    from scipy.stats import bootstrap

    strata = [np.asarray(s, dtype=float) for s in strata]
    if not strata or min(len(s) for s in strata) < 2:
        return None
    res = bootstrap(strata, _pooled(STATISTICS[statistic]), n_resamples=resamples, confidence_level=CONFIDENCE,
                    method="percentile", vectorized=True, axis=-1, rng=np.random.default_rng(seed))
    return float(res.confidence_interval.low), float(res.confidence_interval.high)


@dataclass
class SeedStats:
    runs: int
    mean: float
    std: float  # over the runs' means, ddof 1 (0 for one run)
    iqm: float
    mean_ci: tuple | None
    iqm_ci: tuple | None


def seed_stats(scores) -> SeedStats:
    """Statistics of a runs × strata score matrix (a list of equal-length rows), strata being its columns."""
    scores = np.asarray(scores, dtype=float)
    if scores.ndim != 2 or not scores.size:
        raise ValueError(f"seed statistics need a runs x strata matrix, got shape {scores.shape}")
    per_run = scores.mean(axis=1)
    strata = list(scores.T)
    return SeedStats(runs=len(scores), mean=float(per_run.mean()),
                     std=float(per_run.std(ddof=1)) if len(per_run) > 1 else 0.0, iqm=float(iqm(scores.ravel())),
                     mean_ci=stratified_ci(strata, "mean"), iqm_ci=stratified_ci(strata, "iqm"))


def pooled_stats(strata) -> SeedStats:
    """Statistics of strata of different run counts (an aggregate over datasets): each stratum is one
    (dataset, goal) column of its group's runs."""
    strata = [np.asarray(s, dtype=float) for s in strata]
    pooled = np.concatenate(strata)
    return SeedStats(runs=min(len(s) for s in strata), mean=float(pooled.mean()), std=float("nan"),
                     iqm=float(iqm(pooled)), mean_ci=stratified_ci(strata, "mean"), iqm_ci=stratified_ci(strata, "iqm"))
