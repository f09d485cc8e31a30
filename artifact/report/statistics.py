"""Intervals and tests over training seeds that hold their level with few seeds, and over episodes.

One rule everywhere: a claim's effect is a contrast of group means, sum_i w_i mean(g_i) (one group
for C0 and C1, E2E minus another method for C2 and C3, two such differences for C4 and C5, and the
difference between two folders' effects in `artifact compare`). Its interval is Welch's t interval:
the standard error sqrt(sum_i w_i^2 s_i^2 / n_i) with each group's own variance, and Student's t
quantile at the Welch-Satterthwaite degrees of freedom. For two groups this is Welch's two-sample
interval (scipy.stats.ttest_ind(equal_var=False)), for one group the one-sample t interval
(scipy.stats.ttest_1samp); Colas et al. (2019), whom the paper cites for its statistics, recommend
Welch's test for comparing RL algorithms over seeds. A percentile bootstrap over 3 seeds a group
covers the true difference about 81 % of the time at a nominal 95 %; the t quantile's heavy tails
at 2-4 degrees of freedom are what keeps the level.

For fixed networks compared on the same seeded episodes the group is the per-episode difference,
thousands of values: the same formula is then the paired t interval over episodes.

Coverage, simulated in tests/test_statistics.py (20,000 draws per case, seeded): the nominal 95 %
interval covers within COVERAGE_MARGIN of 95 % for differences at 3 and 6 seeds per group, normal
and skewed (gamma, skewness 1.4) seed effects, equal and unequal spreads; a one-group mean (C0, C1)
covers within the margin for normal seed effects and undercovers for skewed ones (about 92 %).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy import stats

CONFIDENCE = 0.95
METHOD = "Welch's t interval (Welch-Satterthwaite degrees of freedom)"
METHOD_SENTENCE = (f"Intervals over training seeds are {100 * CONFIDENCE:.0f} % Welch t intervals: each method's "
                   "own variance over its seeds and Student's t at the Welch-Satterthwaite degrees of freedom "
                   "(a one-sample t interval for a single method's mean), which keep their level with 3 seeds "
                   "a method (tests/test_statistics.py simulates their coverage).")
COVERAGE_MARGIN = 0.025
"""Simulated coverage of a nominal 95 % interval lies in [95 % - margin, 95 % + margin] (see the module doc)."""


@dataclass(frozen=True)
class Interval:
    """A contrast's value, its interval and what it rests on."""

    effect: float
    low: float
    high: float
    se: float
    """Standard error (nan: a group with fewer than two values)."""
    df: float
    """Welch-Satterthwaite degrees of freedom (inf when the spread is zero)."""

    def as_tuple(self) -> tuple[float, float, float]:
        return self.effect, self.low, self.high


def contrast(groups: Sequence[np.ndarray], weights: Sequence[float], confidence: float = CONFIDENCE) -> Interval:
    """sum_i w_i mean(g_i) with Welch's t interval (module doc). Vectorised for 1-D groups only."""
    eff, lo, hi, se, df = contrast_arrays([np.asarray(g, float) for g in groups], weights, confidence)
    return Interval(float(eff), float(lo), float(hi), float(se), float(df))


def contrast_arrays(groups: Sequence[np.ndarray], weights: Sequence[float], confidence: float = CONFIDENCE
                    ) -> tuple[np.ndarray, ...]:
    """The same over the last axis of each group: (effect, low, high, se, df), each of the leading shape.

    A group of fewer than two values leaves the interval unknown (nan); zero spread in every group
    leaves it at the effect itself (nothing varies, so nothing is uncertain at these seeds).
    """
    if len(groups) != len(weights) or not groups:
        raise ValueError("one weight per group, at least one group")
    means = [g.mean(axis=-1) for g in groups]
    if any(g.shape[-1] < 2 for g in groups):
        effect = sum(w * m for w, m in zip(weights, means, strict=True))
        nan = np.full_like(effect, np.nan, dtype=float)
        return effect, nan, nan, nan, nan
    return contrast_from_moments(means, [g.var(axis=-1, ddof=1) for g in groups], [g.shape[-1] for g in groups],
                                 weights, confidence)


def contrast_from_moments(means: Sequence[Any], variances: Sequence[Any], sizes: Sequence[int],
                          weights: Sequence[float], confidence: float = CONFIDENCE) -> tuple[np.ndarray, ...]:
    """Welch's interval from each group's mean, variance (ddof=1) and size (each at least 2)."""
    effect = sum(w * m for w, m in zip(weights, means, strict=True))
    parts = [w * w * v / n for w, v, n in zip(weights, variances, sizes, strict=True)]
    var = sum(parts)
    se = np.sqrt(var)
    with np.errstate(divide="ignore", invalid="ignore"):
        denom = sum(p * p / (n - 1) for p, n in zip(parts, sizes, strict=True))
        df = np.where(denom > 0, var * var / np.where(denom > 0, denom, 1.0), np.inf)
    q = stats.t.ppf(0.5 + confidence / 2, df)
    half = np.where(se > 0, q * se, 0.0)
    return effect, effect - half, effect + half, se, df


def welch_diff(a: np.ndarray, b: np.ndarray, confidence: float = CONFIDENCE) -> tuple[float, float, float]:
    """mean(a) - mean(b) with Welch's t interval."""
    return contrast([a, b], [1.0, -1.0], confidence).as_tuple()


def t_mean(a: np.ndarray, confidence: float = CONFIDENCE) -> tuple[float, float, float]:
    """mean(a) with the one-sample t interval."""
    return contrast([a], [1.0], confidence).as_tuple()


def paired_episode_diff(a: np.ndarray, b: np.ndarray) -> tuple[float, float, float]:
    """mean(a - b) over paired 0/1 episode outcomes, in pp, with a 95 % paired t interval.

    The episodes are the same seeded ones for both networks, so the interval covers the
    evaluation's noise only (thousands of episodes: the CLT holds), not a spread between training runs.
    """
    return t_mean(100 * (np.asarray(a, float) - np.asarray(b, float)))


@dataclass(frozen=True)
class Test:
    """A two-sided t test of a contrast against zero."""

    difference: float
    se: float
    df: float
    t: float
    """The standardised difference: difference / se."""
    p: float


def contrast_test(groups: Sequence[np.ndarray], weights: Sequence[float]) -> Test:
    """Two-sided Welch test that sum_i w_i mean(g_i) = 0 (p = 1 when nothing varies and it is 0)."""
    eff, _, _, se, df = (float(x) for x in contrast_arrays([np.asarray(g, float) for g in groups], weights))
    if math.isnan(se):
        return Test(eff, se, df, math.nan, math.nan)
    if se == 0:
        return Test(eff, 0.0, df, 0.0 if eff == 0 else math.copysign(math.inf, eff), 1.0 if eff == 0 else 0.0)
    t = eff / se
    return Test(eff, se, df, t, float(2 * stats.t.sf(abs(t), df)))


# -- how many seeds would decide ------------------------------------------------------

POWER = 0.8
"""The chance of a decisive interval that `seeds_to_decide` asks for."""
POWER_DRAWS = 4000
MAX_SEEDS = 200


@dataclass(frozen=True)
class SeedsNeeded:
    """How many seeds per method would give the claim's interval a POWER chance to decide."""

    seeds: int | None
    """Seeds per method (None: more than MAX_SEEDS)."""
    likely: str
    """The verdict that n seeds would most likely give."""
    chance: float
    """The simulated chance that n seeds decide."""


def seeds_to_decide(groups: Mapping[str, np.ndarray], parts: Sequence[Mapping[str, float]],
                    decide: Callable[[list[tuple[np.ndarray, np.ndarray]]], np.ndarray], start: int,
                    seed: int = 0) -> SeedsNeeded | None:
    """The fewest seeds per method (from `start`) at which the claim's interval decides with chance POWER.

    Assumptions: each method's per-seed values are normal with the observed mean and standard deviation
    (so the true effect is the observed one), every method gets the same number of seeds, and the interval
    is the claim's own 95 % Welch interval. `decide` maps each part's (low, high) arrays to verdict strings.
    Simulated with POWER_DRAWS seeded draws per seed count (each group's sample mean and variance drawn from
    their exact normal-theory laws), searched by doubling, then bisection (the chance grows with the seeds).
    None when no group has a spread to simulate.
    """
    names = list(groups)
    mean = {k: float(np.mean(groups[k])) for k in names}
    sd = {k: float(np.std(groups[k], ddof=1)) if len(groups[k]) > 1 else math.nan for k in names}
    if any(math.isnan(s) for s in sd.values()) or not any(s > 0 for s in sd.values()):
        return None

    def verdicts(n: int) -> np.ndarray:
        rng = np.random.default_rng([seed, n])
        m = {k: mean[k] + sd[k] / math.sqrt(n) * rng.standard_normal(POWER_DRAWS) for k in names}
        v = {k: sd[k] ** 2 * rng.chisquare(n - 1, POWER_DRAWS) / (n - 1) for k in names}
        intervals = []
        for part in parts:
            keys = list(part)
            _, lo, hi, _, _ = contrast_from_moments([m[k] for k in keys], [v[k] for k in keys], [n] * len(keys),
                                                    [part[k] for k in keys])
            intervals.append((lo, hi))
        return np.asarray(decide(intervals))

    def chance(n: int) -> float:
        return float((verdicts(n) != "inconclusive").mean())

    low, n = max(2, start) - 1, max(2, start)
    while chance(n) < POWER:  # doubling: the first n that decides often enough
        if n >= MAX_SEEDS:
            return SeedsNeeded(None, "", chance(MAX_SEEDS))
        low, n = n, min(2 * n, MAX_SEEDS)
    while n - low > 1:  # bisection between the last that does not and the first that does
        mid = (low + n) // 2
        low, n = (low, mid) if chance(mid) >= POWER else (mid, n)
    v = verdicts(n)
    decided = v[v != "inconclusive"]
    values, counts = np.unique(decided, return_counts=True)
    return SeedsNeeded(n, str(values[np.argmax(counts)]), float(len(decided) / len(v)))
