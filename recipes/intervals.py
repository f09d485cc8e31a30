"""The exact binomial (Clopper-Pearson) interval, shared by the evaluation's rates and the verifiers'."""

from __future__ import annotations

from scipy import stats


def clopper_pearson(k: int, n: int, confidence: float) -> tuple[float, float]:
    """Exact binomial confidence interval for k successes in n trials (n > 0)."""
    ci = stats.binomtest(int(k), int(n)).proportion_ci(confidence_level=confidence, method="exact")
    return float(ci.low), float(ci.high)
