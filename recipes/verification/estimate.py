"""Statistical estimate of the violation rate: uniform samples of the box, exact binomial interval.

The sample count for a requested half-width h at confidence c is the worst case of the
normal approximation, n = ceil(z^2 / (4 h^2)) (p = 1/2), so it does not depend on the
network. The reported interval is the exact Clopper-Pearson one for the observed count.

Speed: all properties of one call share the same uniform draws U in [0, 1)^n (each
property maps them to its box, x = lo + (hi - lo) U, by folding that affine map into the
first layer). Each property's samples are still i.i.d. uniform on its own box, so each
interval is valid; estimates of different properties are correlated, which no single
interval depends on. The network runs feature-major ((features, batch) matrices), and
the unsafe test is folded into the last layer, so one sample costs one forward pass.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np
import torch
from scipy import stats

from ..intervals import clopper_pearson
from .errors import VerificationInputError
from .network import Network, apply_activation
from .spec import Problem, box_arrays, check_dimensions


@dataclass(frozen=True)
class EstimateConfig:
    """How to estimate."""

    half_width: float = 0.001
    """Requested half-width of the confidence interval (0.001 = +-0.1 %)."""
    confidence: float = 0.99
    """Confidence level of the interval."""
    seed: int = 0
    """Seed of the sample stream: same seed, same numbers."""
    chunk: int = 2048
    """Samples per forward pass (small enough to stay in cache)."""
    samples: int | None = None
    """Fixed sample count, overriding the one derived from the half-width."""


@dataclass(frozen=True)
class Estimate:
    """Monte-Carlo violation rate of one property."""

    rate: float
    """Share of samples that violate the property."""
    low: float
    """Clopper-Pearson lower end."""
    high: float
    """Clopper-Pearson upper end."""
    violations: int
    """Number of violating samples."""
    samples: int
    """Number of samples."""
    confidence: float
    """Confidence level of [low, high]."""
    seconds: float
    """Time spent on this property's forward passes (shared sampling time excluded)."""


def sample_count(half_width: float, confidence: float) -> int:
    """Worst-case (p = 1/2) sample count for the requested half-width."""
    if not (0 < half_width < 0.5 and 0 < confidence < 1):
        raise VerificationInputError("need 0 < half_width < 0.5 and 0 < confidence < 1")
    z = stats.norm.ppf(0.5 + confidence / 2)
    return math.ceil(z * z / (4 * half_width * half_width))


def _folded(net: Network, problem: Problem):
    """The network's affine layers with the box folded into the first, the unsafe rows into the last."""
    lo, hi = box_arrays(problem)
    ws = [w.double() for w in net.weights]
    bs = [b.double() for b in net.biases]
    bs[0] = bs[0] + ws[0] @ torch.as_tensor(lo)  # x = lo + (hi - lo) * u
    ws[0] = ws[0] * torch.as_tensor(hi - lo)
    c, d = problem.unsafe_region().padded()
    k, m = d.shape
    c = torch.as_tensor(c.reshape(k * m, -1))
    ws[-1], bs[-1] = c @ ws[-1], c @ bs[-1] + torch.as_tensor(d.reshape(-1))
    layers = [(w.float().contiguous(), b.float()[:, None].contiguous()) for w, b in zip(ws, bs, strict=True)]
    return layers, k, m


def _count(net: Network, folded, u: torch.Tensor) -> int:
    """Number of unsafe columns of u (features, batch)."""
    layers, k, m = folded
    h = u
    for i, (w, b) in enumerate(layers):
        if i > 0:
            h = apply_activation(net.activations[i - 1], h)
        h = torch.addmm(b, w, h)
    unsafe = (h.view(k, m, -1).amin(1) >= 0).any(0)
    return int(unsafe.sum())


@torch.inference_mode()
def violation_rates(net: Network, problems: list[Problem], config: EstimateConfig = EstimateConfig()) -> list[Estimate]:
    """Estimate the violation rate of every problem (all on the same network)."""
    for p in problems:
        check_dimensions(p, net.n_in, net.n_out)
    n = config.samples or sample_count(config.half_width, config.confidence)
    folded = [_folded(net, p) for p in problems]
    gen = torch.Generator().manual_seed(config.seed)
    counts = [0] * len(problems)
    seconds = [0.0] * len(problems)
    u = torch.empty(net.n_in, config.chunk)
    done = 0
    while done < n:
        b = min(config.chunk, n - done)
        ub = u[:, :b] if b < config.chunk else u
        ub.uniform_(generator=gen)
        for i, f in enumerate(folded):
            t0 = time.perf_counter()
            counts[i] += _count(net, f, ub)
            seconds[i] += time.perf_counter() - t0
        done += b
    return estimates(counts, seconds, n, config.confidence)


def estimates(counts: list[int], seconds: list[float], n: int, confidence: float) -> list[Estimate]:
    """One Estimate per property from its violation count out of n samples (exact Clopper-Pearson interval)."""
    out = []
    for k, s in zip(counts, seconds, strict=True):
        low, high = clopper_pearson(k, n, confidence)
        out.append(Estimate(k / n, low, high, k, n, confidence, s))
    return out


def violation_rate(net: Network, problem: Problem, config: EstimateConfig = EstimateConfig()) -> Estimate:
    """Estimate the violation rate of one problem."""
    return violation_rates(net, [problem], config)[0]


def sample_violations(net: Network, problem: Problem, x: np.ndarray | torch.Tensor) -> np.ndarray:
    """Boolean mask of the points x (B, n_in) whose outputs are in the unsafe region."""
    c, d = problem.unsafe_region().padded()
    y = net(torch.as_tensor(x, dtype=torch.float32)).double().numpy()
    z = np.einsum("kmo,bo->bkm", c, y) + d
    return (z >= 0).all(2).any(1)
