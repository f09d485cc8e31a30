"""Certified bracket [L, U] on the violation rate by batched branch and bound.

L = share of the box's volume proven violated, U = 1 - share proven safe. A sub-box is
proven safe when, for every term of the unsafe region, some row has an upper bound
below zero; proven violated when some term has all its rows' lower bounds at or above
zero. Everything else is bisected along the dimension with the largest influence
(|linear coefficient| x width from CROWN; relative width with intervals) and queued.
Boxes are processed breadth-first in batches, so the bracket only ever tightens and can
be read whenever the time budget runs out.
"""

from __future__ import annotations

import time
from collections import deque
from dataclasses import dataclass

import torch

from .bounds import METHODS, spec_bounds
from .network import Network
from .spec import Problem, box_arrays, check_dimensions


@dataclass(frozen=True)
class BracketConfig:
    """How to search."""

    time_budget: float = 10.0
    """Seconds after which the search stops and reports what it proved (anytime)."""
    max_boxes: int | None = None
    """Stop after bounding this many sub-boxes: a budget that, unlike seconds, gives the same bracket on any
    machine (None = time budget only)."""
    method: str = "crown"
    """Bound method: "interval", "crown-ibp" or "crown" (see bounds.py)."""
    batch: int = 1024
    """Sub-boxes bounded per step."""
    max_open: int = 4_000_000
    """Stop when this many sub-boxes wait in the queue (memory guard)."""
    max_depth: int = 400
    """Sub-boxes split this often are left undecided."""
    tol: float = 1e-5
    """Decisions need bounds this far on the right side of zero (float32 rounding)."""
    record: bool = False
    """Keep the decided sub-boxes in the result (for tests and plots; costs memory)."""


@dataclass(frozen=True)
class Bracket:
    """What branch and bound proved."""

    lower: float
    """L: share of the volume proven violated."""
    upper: float
    """U: 1 - share of the volume proven safe."""
    boxes: int
    """Sub-boxes bounded."""
    open_boxes: int
    """Sub-boxes still undecided at the end."""
    seconds: float
    """Wall time spent."""
    complete: bool
    """True when no undecided sub-box was left (then U - L = 0)."""
    method: str
    """Bound method used."""
    safe_boxes: tuple | None = None
    """With `record`: (lo, hi) tensors of the sub-boxes proven safe."""
    violated_boxes: tuple | None = None
    """With `record`: (lo, hi) tensors of the sub-boxes proven violated."""


@torch.inference_mode()
def certified_bracket(net: Network, problem: Problem, config: BracketConfig = BracketConfig()) -> Bracket:
    """Branch and bound on one problem until decided, out of time or out of queue."""
    if config.method not in METHODS:
        raise ValueError(f"unknown bound method {config.method!r}; known: {METHODS}")
    check_dimensions(problem, net.n_in, net.n_out)
    t0 = time.perf_counter()
    lo0, hi0 = box_arrays(problem)
    scale = torch.as_tensor(hi0 - lo0)
    live = scale > 0  # zero-width inputs are fixed: never split, left out of volumes
    scale_live = scale[live]
    c, d = problem.unsafe_region().padded()
    k, m = d.shape
    c_t = torch.as_tensor(c.reshape(k * m, -1), dtype=torch.float32)
    d_t = torch.as_tensor(d.reshape(-1), dtype=torch.float32)

    def volume(lo: torch.Tensor, hi: torch.Tensor) -> float:
        w = (hi.double() - lo.double())[:, live] / scale_live
        return float(w.prod(1).sum())

    queue: deque[tuple[torch.Tensor, torch.Tensor, torch.Tensor]] = deque()
    queue.append((torch.as_tensor(lo0, dtype=torch.float32)[None], torch.as_tensor(hi0, dtype=torch.float32)[None],
                  torch.zeros(1, dtype=torch.int64)))
    n_open, boxes, safe_vol, viol_vol, dropped = 1, 0, 0.0, 0.0, 0
    kept: dict[str, list] = {"safe": [], "violated": []}
    while (queue and time.perf_counter() - t0 < config.time_budget and n_open <= config.max_open
           and (config.max_boxes is None or boxes < config.max_boxes)):
        lo, hi, depth = queue.popleft()
        if lo.shape[0] > config.batch:
            b = config.batch
            queue.appendleft((lo[b:], hi[b:], depth[b:]))
            lo, hi, depth = lo[:b], hi[:b], depth[:b]
        n_open -= lo.shape[0]
        boxes += lo.shape[0]
        lb, ub, influence = spec_bounds(net, lo, hi, c_t, d_t, config.method)
        violated = (lb.view(-1, k, m) >= config.tol).all(2).any(1)
        safe = (ub.view(-1, k, m) < -config.tol).any(2).all(1) & ~violated
        viol_vol += volume(lo[violated], hi[violated])
        safe_vol += volume(lo[safe], hi[safe])
        if config.record:
            kept["safe"].append((lo[safe], hi[safe]))
            kept["violated"].append((lo[violated], hi[violated]))
        keep = ~(violated | safe) & (depth < config.max_depth)
        dropped += int((~(violated | safe) & ~keep).sum())
        if not keep.any():
            continue
        lo, hi, depth = lo[keep], hi[keep], depth[keep]
        width = (hi - lo).double()
        score = width * influence[keep].double() if influence is not None else width / scale
        score[:, ~live] = -1.0
        dim = score.argmax(1)
        rows = torch.arange(lo.shape[0])
        mid = 0.5 * (lo[rows, dim] + hi[rows, dim])
        hi_left, lo_right = hi.clone(), lo.clone()
        hi_left[rows, dim] = mid  # both children share `mid`: they tile the parent exactly
        lo_right[rows, dim] = mid
        queue.append((torch.cat([lo, lo_right]), torch.cat([hi_left, hi]), torch.cat([depth, depth]) + 1))
        n_open += 2 * lo.shape[0]
    open_boxes = n_open + dropped
    return Bracket(
        lower=min(viol_vol, 1.0),
        upper=max(1.0 - safe_vol, 0.0),
        boxes=boxes,
        open_boxes=open_boxes,
        seconds=time.perf_counter() - t0,
        complete=open_boxes == 0,
        method=config.method,
        safe_boxes=_stack(kept["safe"]) if config.record else None,
        violated_boxes=_stack(kept["violated"]) if config.record else None,
    )


def _stack(parts: list) -> tuple[torch.Tensor, torch.Tensor] | None:
    if not parts:
        return None
    return torch.cat([p[0] for p in parts]), torch.cat([p[1] for p in parts])
