"""The intervals over training seeds: their coverage by simulation, their agreement with scipy, the power rule.

Coverage: 20,000 seeded draws per case, so the simulated coverage has a standard error of 0.15 pp;
the nominal 95 % interval must cover the true difference within COVERAGE_MARGIN (2.5 pp) of 95 %.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from safenav_artifact.report.statistics import (
    CONFIDENCE,
    COVERAGE_MARGIN,
    contrast,
    contrast_arrays,
    contrast_test,
    seeds_to_decide,
)

DRAWS = 20_000


def _normal(rng, n, sd=1.0):
    return rng.normal(0.0, sd, (DRAWS, n)), 0.0


def _gamma(rng, n, scale=1.0):
    # Gamma with shape 2: skewness 1.41, a long right tail (e.g. steps to a success threshold).
    return rng.gamma(2.0, scale, (DRAWS, n)), 2.0 * scale


DIFFERENCES = {
    "normal, equal spread": (lambda r, n: _normal(r, n), lambda r, n: _normal(r, n)),
    "normal, spreads 1 and 3": (lambda r, n: _normal(r, n), lambda r, n: _normal(r, n, 3.0)),
    "skewed, both": (lambda r, n: _gamma(r, n), lambda r, n: _gamma(r, n, 2.0)),
    "skewed against normal": (lambda r, n: _gamma(r, n), lambda r, n: _normal(r, n)),
}


def _coverage(lo, hi, truth) -> float:
    return float(np.mean((lo <= truth) & (truth <= hi)))


@pytest.mark.parametrize("n", [3, 6])
@pytest.mark.parametrize("case", list(DIFFERENCES))
def test_the_welch_interval_of_a_difference_covers_at_its_level(n, case):
    rng = np.random.default_rng([7, n, list(DIFFERENCES).index(case)])
    (a, mu_a), (b, mu_b) = (make(rng, n) for make in DIFFERENCES[case])
    _, lo, hi, _, _ = contrast_arrays([a, b], [1.0, -1.0])
    cover = _coverage(lo, hi, mu_a - mu_b)
    assert abs(cover - CONFIDENCE) <= COVERAGE_MARGIN, f"{case}, {n} seeds a group: covers {cover:.3f}"


@pytest.mark.parametrize("n", [3, 6])
def test_the_one_sample_interval_covers_at_its_level_for_normal_seeds_and_near_it_for_skewed(n):
    rng = np.random.default_rng([11, n])
    a, mu = _normal(rng, n, 2.0)
    _, lo, hi, _, _ = contrast_arrays([a], [1.0])
    assert abs(_coverage(lo, hi, mu) - CONFIDENCE) <= COVERAGE_MARGIN
    # A one-group mean of a skewed quantity undercovers (the t interval is symmetric): stated as about 92 %.
    g, mu = _gamma(rng, n)
    _, lo, hi, _, _ = contrast_arrays([g], [1.0])
    assert 0.90 <= _coverage(lo, hi, mu) < CONFIDENCE - COVERAGE_MARGIN / 2


def test_the_coverage_check_catches_intervals_that_are_too_narrow_at_three_seeds():
    # The same check fails a normal-quantile interval and the percentile bootstrap, with 3 seeds a group.
    rng = np.random.default_rng(3)
    a, b = rng.normal(0, 1, (DRAWS, 3)), rng.normal(0, 1, (DRAWS, 3))
    eff, _, _, se, _ = contrast_arrays([a, b], [1.0, -1.0])
    z = stats.norm.ppf(0.5 + CONFIDENCE / 2)
    assert _coverage(eff - z * se, eff + z * se, 0.0) < CONFIDENCE - COVERAGE_MARGIN
    draws, resamples = 2000, 1000
    a, b = a[:draws], b[:draws]
    pick = rng.integers(0, 3, (2, draws, resamples, 3))
    boot = (np.take_along_axis(a[:, None, :], pick[0], 2).mean(-1)
            - np.take_along_axis(b[:, None, :], pick[1], 2).mean(-1))
    lo, hi = np.percentile(boot, [2.5, 97.5], axis=1)
    assert _coverage(lo, hi, 0.0) < 0.85  # about 81 %: close to the range of the seeds


def test_the_intervals_are_scipys_welch_and_one_sample_t_intervals():
    a, b = np.array([3.1, 7.4, 5.0]), np.array([1.0, 1.5, 0.2, 2.2])
    mine = contrast([a, b], [1.0, -1.0])
    ci = stats.ttest_ind(a, b, equal_var=False).confidence_interval(CONFIDENCE)
    assert (mine.low, mine.high) == pytest.approx((ci.low, ci.high), rel=1e-12)
    one = contrast([a], [1.0])
    ci = stats.ttest_1samp(a, 0.0).confidence_interval(CONFIDENCE)
    assert (one.low, one.high) == pytest.approx((ci.low, ci.high), rel=1e-12)
    test = contrast_test([a, b], [1.0, -1.0])
    assert test.p == pytest.approx(stats.ttest_ind(a, b, equal_var=False).pvalue, rel=1e-12)
    # Fewer than two values: no interval; no spread at all: the value itself.
    assert np.isnan(contrast([a[:1], b], [1.0, -1.0]).low)
    flat = contrast([np.full(3, 2.0), np.full(3, 1.0)], [1.0, -1.0])
    assert (flat.low, flat.effect, flat.high) == (1.0, 1.0, 1.0)


def test_seeds_to_decide_finds_the_textbook_sample_size():
    # A difference of one standard deviation: a two-sided 5 % t test needs 17 per group for 80 % power.
    groups = {"a": np.array([1.0, 2.0, 3.0]), "b": np.array([0.0, 1.0, 2.0])}  # sd 1 each, difference 1
    need = seeds_to_decide(groups, ({"a": 1.0, "b": -1.0},),
                           lambda iv: np.where(iv[0][0] > 0, "confirmed", "inconclusive"), start=4)
    assert need is not None and 16 <= need.seeds <= 19 and need.likely == "confirmed" and need.chance >= 0.8
    assert seeds_to_decide(groups, ({"a": 1.0, "b": -1.0},),
                           lambda iv: np.where(iv[0][0] > 0, "confirmed", "inconclusive"), start=4) == need
