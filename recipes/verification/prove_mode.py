"""ProVe's semantics, for comparing with the paper's numbers. NOT SOUND in its default mode.

This follows the original tool (Corsi et al., UAI 2021; NetVer's CompleteProVe):

- the property is the "positive" output N(x) = max(allowed) - max(forbidden) (in general
  N = -max_k min_r (c_kr . y + d_kr)); a sub-box is *proved* when the lower bound of N is
  >= 0 and *violated* when its upper bound is < 0;
- bounds come from a point cloud (semi-formal mode, the one that handles tanh: min/max of
  N over `samples_per_box` uniform samples of the sub-box, an under-approximation of the
  true range) or from interval propagation (its formal mode, sound);
- every cycle rounds all sub-box bounds to `rounding` decimals (np.round: the initial
  [0, 0.25) becomes [0, 0.2]), then splits every undecided sub-box at the midpoint of one
  dimension, the widest of the first sub-box, with ProVe's +-10^-(rounding+1) offset, so the
  search ends on a 0.1 grid where sub-boxes collapse to points;
- a sub-box decided at depth t weighs 2^-t (rounding makes this bookkeeping, not volume);
  what is still undecided when the search stops (cycle limit, box limit, time budget) is
  counted as violated, as ProVe does on a timeout, and also reported as `unknown`.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import torch

from .bounds import spec_bounds
from .network import Network
from .spec import Problem, box_arrays, check_dimensions


@dataclass(frozen=True)
class ProveConfig:
    """ProVe's knobs (defaults: the tool's own defaults, rounding to one decimal)."""

    estimator: str = "sample"
    """"sample": ProVe's semi-formal point cloud (not sound); "interval": interval propagation."""
    samples_per_box: int = 100
    """Point-cloud size per sub-box (ProVe's semi_formal_precision)."""
    rounding: int | None = 1
    """Decimals the sub-box bounds are rounded to each cycle; None: no rounding."""
    max_cycles: int = 40
    """Maximum number of split cycles (ProVe's time_out_cycle)."""
    max_boxes: int = 1 << 16
    """Stop when a cycle would hold more sub-boxes than this."""
    time_budget: float = 60.0
    """Seconds after which the search stops."""
    seed: int = 0
    """Seed of the point clouds."""


@dataclass(frozen=True)
class ProveResult:
    """What ProVe's procedure says about one property."""

    violation_rate: float
    """ProVe's number: violated weight plus what was left undecided."""
    violated: float
    """Weight of sub-boxes found violated."""
    proved: float
    """Weight of sub-boxes found safe."""
    unknown: float
    """Weight left undecided when the search stopped (included in violation_rate)."""
    cycles: int
    """Split cycles run."""
    boxes: int
    """Sub-boxes examined."""
    seconds: float
    """Wall time spent."""
    exit_reason: str
    """"completed", "cycle_limit", "box_limit" or "time_budget"."""
    estimator: str
    """"sample" or "interval"."""


class _OutOfTime(Exception):
    pass


def _margin_bounds(net: Network, lo: np.ndarray, hi: np.ndarray, c: np.ndarray, d: np.ndarray,
                   config: ProveConfig, rng: np.random.Generator, deadline: float) -> tuple[np.ndarray, np.ndarray]:
    """Lower and upper estimate of N = -max_k min_r row over each sub-box."""
    k, m = d.shape
    if config.estimator == "interval":
        lb, ub, _ = spec_bounds(net, torch.as_tensor(lo, dtype=torch.float32), torch.as_tensor(hi, dtype=torch.float32),
                                torch.as_tensor(c.reshape(k * m, -1), dtype=torch.float32),
                                torch.as_tensor(d.reshape(-1), dtype=torch.float32), "interval")
        g_lo = lb.double().numpy().reshape(-1, k, m).min(2).max(1)
        g_hi = ub.double().numpy().reshape(-1, k, m).min(2).max(1)
        return -g_hi, -g_lo
    s = config.samples_per_box
    out_lo, out_hi = np.empty(len(lo)), np.empty(len(lo))
    step = max(1, (1 << 16) // s)
    cm = torch.as_tensor(c.reshape(k * m, -1), dtype=torch.float32)
    for i in range(0, len(lo), step):
        if time.perf_counter() > deadline:
            raise _OutOfTime
        a, b = lo[i : i + step], hi[i : i + step]
        x = a[:, None, :] + (b - a)[:, None, :] * rng.random((len(a), s, lo.shape[1]))
        y = net(torch.as_tensor(x.reshape(-1, lo.shape[1]), dtype=torch.float32))
        rows = (y @ cm.T).double().numpy() + d.reshape(-1)
        n_val = -rows.reshape(len(a), s, k, m).min(3).max(2)
        out_lo[i : i + step], out_hi[i : i + step] = n_val.min(1), n_val.max(1)
    return out_lo, out_hi


def prove_violation_rate(net: Network, problem: Problem, config: ProveConfig = ProveConfig()) -> ProveResult:
    """Run ProVe's iterative refinement on one property."""
    if config.estimator not in ("sample", "interval"):
        raise ValueError(f"unknown ProVe estimator {config.estimator!r}")
    check_dimensions(problem, net.n_in, net.n_out)
    t0 = time.perf_counter()
    rng = np.random.default_rng(config.seed)
    lo0, hi0 = box_arrays(problem)
    c, d = problem.unsafe_region().padded()
    lo, hi = lo0[None].copy(), hi0[None].copy()
    fix = 0.0 if config.rounding is None else 10.0 ** -(config.rounding + 1)
    violated = proved = 0.0
    boxes, exit_reason, cycle = 0, "cycle_limit", 0
    for cycle in range(config.max_cycles):
        if config.rounding is not None:
            lo, hi = np.round(lo, config.rounding), np.round(hi, config.rounding)
        try:
            n_lo, n_hi = _margin_bounds(net, lo, hi, c, d, config, rng, t0 + config.time_budget)
        except _OutOfTime:
            exit_reason = "time_budget"
            break
        boxes += len(lo)
        ok, bad = n_lo >= 0, n_hi < 0
        weight = 2.0 ** -cycle
        proved += weight * ok.sum()
        violated += weight * (bad & ~ok).sum()
        undecided = ~(ok | bad)
        lo, hi = lo[undecided], hi[undecided]
        if len(lo) == 0:
            exit_reason = "completed"
            break
        if cycle == config.max_cycles - 1:
            break  # exit_reason stays "cycle_limit"
        if 2 * len(lo) > config.max_boxes:
            exit_reason = "box_limit"
            break
        if time.perf_counter() - t0 > config.time_budget:
            exit_reason = "time_budget"
            break
        dim = int(np.argmax(hi[0] - lo[0]))  # ProVe: the widest dimension of the first sub-box
        left_hi, right_lo = hi.copy(), lo.copy()
        left_hi[:, dim] = 0.5 * lo[:, dim] + (0.5 - fix) * hi[:, dim]
        right_lo[:, dim] = 0.5 * lo[:, dim] + (0.5 + fix) * hi[:, dim]
        lo, hi = np.concatenate([lo, right_lo]), np.concatenate([left_hi, hi])
    unknown = len(lo) * 2.0 ** -cycle if exit_reason != "completed" else 0.0
    return ProveResult(
        violation_rate=float(violated + unknown), violated=float(violated), proved=float(proved), unknown=float(unknown),
        cycles=cycle + 1, boxes=boxes, seconds=time.perf_counter() - t0, exit_reason=exit_reason,
        estimator=config.estimator,
    )
