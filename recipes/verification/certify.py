"""Local certificates: the largest L-infinity ball around a state on which bound propagation proves the property.

For a state x (normalised observation) and a radius eps, the ball is

    B(x, eps) = {x' : |x' - x|_inf <= eps}  intersected with the property's input box,

so it never leaves the input domain nor the precondition (a near beam stays below the
threshold; the box's half-open bound is closed here, a superset, which keeps the proof
sound). The property is proven on a ball when, for every forbidden output f, some allowed
output a has y_a - y_f > 0 on the whole ball by CROWN's bounds (`spec_bounds`, the bracket's
test with its float32 margin `tol`).

`certify` first bounds every ball at the reported radii (and the point itself), so "certified
at eps" is a direct statement about the ball of radius eps, not a consequence of the search.
Then it bisects each state's radius between the largest proven and the smallest unproven
radius (geometrically once the lower end is positive) until they are within `rel_tol`; the
radius reported is the lower end, a ball that was proven. All balls of one step are bounded
in one batch. Provability is not guaranteed to be monotone in eps (relaxations can tighten
by luck), so the bisection finds a proven radius whose next step up was not proven.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import torch

from .bounds import METHODS, spec_bounds
from .estimate import clopper_pearson
from .network import Network
from .spec import Problem, box_arrays, check_dimensions


@dataclass(frozen=True)
class CertifyConfig:
    """How to search radii."""

    radii: tuple[float, ...] = (0.005, 0.01, 0.02)
    """Radii whose balls are always bounded (the fractions reported)."""
    max_radius: float = 0.25
    """Largest radius searched (normalised units; the threshold of "near")."""
    rel_tol: float = 0.05
    """Stop when the proven and the unproven radius differ by less than this share of the proven one."""
    abs_tol: float = 1e-4
    """... or by less than this (for radii below the first proven one)."""
    method: str = "crown"
    """Bound method (see bounds.py)."""
    tol: float = 1e-5
    """A row counts as proven when its upper bound is below -tol (float32 rounding)."""
    batch: int = 4096
    """Balls bounded per call."""


@dataclass(frozen=True)
class Certificates:
    """Certified radii of a set of states."""

    radius: np.ndarray
    """(n,) largest proven radius; 0.0 where not even the point is proven; NaN where the state violates."""
    proven_at: dict[float, np.ndarray]
    """Radius -> (n,) mask of the states whose ball of that radius was proven."""
    satisfied: np.ndarray
    """(n,) mask of the states at which the network satisfies the property."""
    boxes: int
    """Balls bounded."""
    seconds: float
    """Wall time."""


class BallProver:
    """Proves a property on batches of L-infinity balls with one network and bound method."""

    def __init__(self, net: Network, problem: Problem, method: str = "crown", tol: float = 1e-5, batch: int = 4096):
        if method not in METHODS:
            raise ValueError(f"unknown bound method {method!r}; known: {METHODS}")
        check_dimensions(problem, net.n_in, net.n_out)
        self.net, self.method, self.tol, self.batch = net, method, tol, batch
        lo, hi = box_arrays(problem)
        self.lo = torch.as_tensor(lo, dtype=torch.float32)
        self.hi = torch.as_tensor(hi, dtype=torch.float32)
        c, d = problem.unsafe_region().padded()
        self.k, self.m = d.shape
        self.c = torch.as_tensor(c.reshape(self.k * self.m, -1), dtype=torch.float32)
        self.d = torch.as_tensor(d.reshape(-1), dtype=torch.float32)
        self.boxes = 0

    def ball(self, x: torch.Tensor, eps: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The balls of radii eps (B,) around x (B, n_in), clipped to the property's box.

        Rounded outwards by one float32 step, so the box bounded holds the whole real ball."""
        e = eps.to(torch.float32)[:, None]
        lo = torch.nextafter(x - e, torch.tensor(-torch.inf))
        hi = torch.nextafter(x + e, torch.tensor(torch.inf))
        return torch.maximum(lo, self.lo), torch.minimum(hi, self.hi)

    def proven(self, x: torch.Tensor, eps: torch.Tensor) -> torch.Tensor:
        """(B,) mask: the property is proven on every ball."""
        out = torch.zeros(len(x), dtype=torch.bool)
        for i in range(0, len(x), self.batch):
            lo, hi = self.ball(x[i : i + self.batch], eps[i : i + self.batch])
            _, ub, _ = spec_bounds(self.net, lo, hi, self.c, self.d, self.method)
            out[i : i + self.batch] = (ub.view(-1, self.k, self.m) < -self.tol).any(2).all(1)
            self.boxes += len(lo)
        return out


@torch.inference_mode()
def certify(net: Network, problem: Problem, x: np.ndarray, config: CertifyConfig = CertifyConfig(),
            progress: Callable[[int, int], None] | None = None) -> Certificates:
    """Certified radius of every state x (n, n_in); states that violate the property get NaN."""
    t0 = time.perf_counter()
    prover = BallProver(net, problem, config.method, config.tol, config.batch)
    x_t = torch.as_tensor(np.asarray(x), dtype=torch.float32)
    n = len(x_t)
    radii = sorted(r for r in config.radii if 0 < r <= config.max_radius)
    # The property's own test at the states (the same as the estimate's).
    c, d = problem.unsafe_region().padded()
    y = net(x_t).double().numpy() if n else np.zeros((0, net.n_out))
    satisfied = ~((np.einsum("kmo,bo->bkm", c, y) + d >= 0).all(2).any(1))
    sat = torch.as_tensor(satisfied)
    lo_eps = torch.full((n,), math.nan, dtype=torch.float64)
    hi_eps = torch.full((n,), config.max_radius, dtype=torch.float64)
    proven_at = {r: np.zeros(n, bool) for r in radii}
    idx = torch.nonzero(sat).flatten()
    lo_eps[sat] = 0.0
    for r in radii:
        ok = prover.proven(x_t[idx], torch.full((len(idx),), r)) if len(idx) else torch.zeros(0, dtype=torch.bool)
        proven_at[r][idx.numpy()] = ok.numpy()
        # The search interval: the largest radius proven with all smaller ones, the first one not proven.
        grow = ok & (lo_eps[idx] < r) & (hi_eps[idx] > r)
        lo_eps[idx[grow]] = r
        stop = ~ok & (hi_eps[idx] > r)
        hi_eps[idx[stop]] = r
    # Only states not proven at the smallest radius need the point itself bounded: if even it fails, radius 0.
    low = idx[lo_eps[idx] == 0] if radii else idx
    if len(low):
        point = prover.proven(x_t[low], torch.zeros(len(low)))
        hi_eps[low[~point]] = 0.0
    if progress is not None:
        progress(len(radii), len(radii))
    while True:
        lo_s, hi_s = lo_eps[idx], hi_eps[idx]
        open_ = (hi_s - lo_s > torch.maximum(config.rel_tol * lo_s, torch.full_like(lo_s, config.abs_tol)))
        if not open_.any():
            break
        j = idx[open_]
        a, b = lo_eps[j], hi_eps[j]
        mid = torch.where(a > 0, torch.sqrt(a * b), 0.5 * (a + b))
        ok = prover.proven(x_t[j], mid)
        lo_eps[j[ok]] = mid[ok]
        hi_eps[j[~ok]] = mid[~ok]
    return Certificates(lo_eps.numpy(), {r: m for r, m in proven_at.items()}, satisfied, prover.boxes,
                        time.perf_counter() - t0)


def certificate_summary(cert: Certificates, confidence: float = 0.99) -> dict:
    """Counts, radius quantiles and the certified fraction at each radius, with exact intervals.

    Fractions are over all states given (the sample of states meeting the precondition): a state
    where the network violates the property is not certified at any radius.
    """
    n = len(cert.radius)
    sat = cert.satisfied
    r = cert.radius[sat]
    q = (0.0, 0.1, 0.25, 0.5, 0.75, 0.9, 1.0)
    out: dict = {
        "states": n, "satisfied": int(sat.sum()), "boxes": cert.boxes, "seconds": cert.seconds,
        "per_s": n / cert.seconds if cert.seconds > 0 else math.nan,
        "radius_mean": float(r.mean()) if len(r) else math.nan,
        "radius_quantiles": {f"{p:g}": float(np.quantile(r, p)) if len(r) else math.nan for p in q},
        "certified": {},
    }
    for eps, mask in cert.proven_at.items():
        k = int(mask.sum())
        low, high = clopper_pearson(k, n, confidence) if n else (math.nan, math.nan)
        out["certified"][f"{eps:g}"] = {"count": k, "fraction": k / n if n else math.nan, "low": low, "high": high,
                                        "of_satisfied": k / int(sat.sum()) if sat.any() else math.nan}
    return out
