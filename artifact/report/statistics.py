"""Intervals: percentile bootstraps over training seeds (scipy.stats, seeded so reports are reproducible),
and a paired t interval over evaluation episodes for comparing fixed networks."""

from __future__ import annotations

import numpy as np
from scipy import stats

N_RESAMPLES = 10_000
CONFIDENCE = 0.95


def bootstrap_diff(a: np.ndarray, b: np.ndarray, seed: int = 0) -> tuple[float, float, float]:
    """mean(a) - mean(b) with a 95 % percentile bootstrap interval, seeds resampled within each group."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    effect = float(a.mean() - b.mean())
    if len(a) < 2 or len(b) < 2 or (np.ptp(a) == 0 and np.ptp(b) == 0):
        return effect, effect, effect
    res = stats.bootstrap((a, b), lambda x, y, axis=-1: x.mean(axis) - y.mean(axis), method="percentile",
                          n_resamples=N_RESAMPLES, confidence_level=CONFIDENCE, rng=np.random.default_rng(seed))
    return effect, float(res.confidence_interval.low), float(res.confidence_interval.high)


def bootstrap_mean(a: np.ndarray, seed: int = 0) -> tuple[float, float, float]:
    """mean(a) with a 95 % percentile bootstrap interval."""
    a = np.asarray(a, float)
    if len(a) < 2 or np.ptp(a) == 0:
        return float(a.mean()), float(a.mean()), float(a.mean())
    res = stats.bootstrap((a,), np.mean, method="percentile", n_resamples=N_RESAMPLES,
                          confidence_level=CONFIDENCE, rng=np.random.default_rng(seed))
    return float(a.mean()), float(res.confidence_interval.low), float(res.confidence_interval.high)


def paired_episode_diff(a: np.ndarray, b: np.ndarray) -> tuple[float, float, float]:
    """mean(a - b) over paired 0/1 episode outcomes, in pp, with a 95 % t interval.

    The episodes are the same seeded ones for both networks, so the interval covers the
    evaluation's noise only (thousands of episodes: the CLT holds), not a spread between training runs.
    """
    d = 100 * (np.asarray(a, float) - np.asarray(b, float))
    if np.ptp(d) == 0:
        return float(d.mean()), float(d.mean()), float(d.mean())
    ci = stats.ttest_1samp(d, 0.0).confidence_interval(CONFIDENCE)
    return float(d.mean()), float(ci.low), float(ci.high)
