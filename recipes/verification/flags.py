"""Violation rates with the build's hit flags at their 0/1 values, consistent with each ray's range.

In the `released` layout every ray gives (wall-hit flag, no-hit flag, range). The simulator only ever
produces three combinations: a wall hit (1, 0, r < 1), nothing hit (0, 1, 1.0) and an obstacle hit
(0, 0, r < 1) (spheres, being untagged, read as obstacles). A property's input box treats the flags
as continuous [0, 1] inputs, so most of its volume has flag values no room can produce. This
estimate draws, per ray independently, one of the combinations the box admits (its flag values
inside the box's flag bounds; "nothing hit" only where the range bound reaches 1.0), uniformly
among them, and the range uniformly over the box's range bounds for a hit; every other input is
uniform over its bounds. The interval is Clopper-Pearson, as for the box estimate.
"""

from __future__ import annotations

import time

import numpy as np
import torch

from safenav.preset import Preset

from .errors import VerificationInputError
from .estimate import Estimate, EstimateConfig, estimates, sample_count, sample_violations
from .network import Network
from .spec import Problem, box_arrays

KINDS = ((1.0, 0.0), (0.0, 1.0), (0.0, 0.0))
"""(wall-hit flag, no-hit flag) of a wall hit, nothing hit, an obstacle hit."""


def admitted_kinds(lower: np.ndarray, upper: np.ndarray, ray: int) -> list[int]:
    """Indices into KINDS of the flag combinations the box admits for `ray` (entries 3 ray .. 3 ray + 2)."""
    w, h, d = 3 * ray, 3 * ray + 1, 3 * ray + 2
    out = []
    for k, (fw, fh) in enumerate(KINDS):
        if not (lower[w] <= fw <= upper[w] and lower[h] <= fh <= upper[h]):
            continue
        if k == 1 and not lower[d] <= 1.0 <= upper[d]:  # nothing hit reads range 1.0
            continue
        if k != 1 and not lower[d] < 1.0:  # a hit reads a range below 1.0
            continue
        out.append(k)
    return out


def _fill(x: np.ndarray, kinds: list[list[int]], pick: np.ndarray) -> np.ndarray:
    """Set each ray's flags of the uniform box samples x to the kind `pick` selects (and 1.0 for no hit)."""
    flags = np.array(KINDS)
    for r, ks in enumerate(kinds):
        k = np.asarray(ks)[np.minimum((pick[:, r] * len(ks)).astype(np.int64), len(ks) - 1)]
        x[:, 3 * r: 3 * r + 2] = flags[k]
        x[k == 1, 3 * r + 2] = 1.0
    return x.astype(np.float32)


def flag_valid_samples(problem: Problem, preset: Preset, n: int, seed: int = 0) -> np.ndarray:
    """n inputs (n, obs_size) of `problem`'s box with valid 0/1 flags, drawn as `flag_valid_rates` draws them."""
    lo, hi = box_arrays(problem)
    kinds = _kinds(problem, preset, lo, hi)
    rng = np.random.default_rng(seed)
    u = rng.random((n, preset.sensor.obs_size))
    return _fill(lo + (hi - lo) * u, kinds, rng.random((n, preset.sensor.n_beams)))


def _kinds(problem: Problem, preset: Preset, lo: np.ndarray, hi: np.ndarray) -> list[list[int]]:
    if preset.sensor.values_per_beam != 3:
        raise VerificationInputError(f"preset {preset.name!r} has no hit flags (one value per beam)")
    per_ray = [admitted_kinds(lo, hi, r) for r in range(preset.sensor.n_beams)]
    empty = [r for r, ks in enumerate(per_ray) if not ks]
    if empty:
        raise VerificationInputError(f"{problem.name}: the box admits no valid flag combination for rays {empty}")
    return per_ray


def flag_valid_rates(net: Network, problems: list[Problem], preset: Preset,
                     config: EstimateConfig | None = None) -> list[Estimate]:
    """Per problem: the violation rate over its box with every ray's flags at a valid 0/1 combination."""
    config = config or EstimateConfig()
    sensor = preset.sensor
    n = config.samples or sample_count(config.half_width, config.confidence)
    n_rays = sensor.n_beams
    boxes = [box_arrays(p) for p in problems]
    kinds = [_kinds(p, preset, lo, hi) for p, (lo, hi) in zip(problems, boxes, strict=True)]
    rng = np.random.default_rng(config.seed)
    counts, seconds = [0] * len(problems), [0.0] * len(problems)
    done = 0
    chunk = max(config.chunk, 65_536)
    while done < n:
        b = min(chunk, n - done)
        u = rng.random((b, sensor.obs_size))  # shared by every problem, as in the box estimate
        pick = rng.random((b, n_rays))
        for i, (p, (lo, hi)) in enumerate(zip(problems, boxes, strict=True)):
            t0 = time.perf_counter()
            x = _fill(lo + (hi - lo) * u, kinds[i], pick)
            with torch.inference_mode():
                counts[i] += int(sample_violations(net, p, x).sum())
            seconds[i] += time.perf_counter() - t0
        done += b
    return estimates(counts, seconds, n, config.confidence)
