"""Sound output bounds over a batch of input boxes: interval (IBP) and linear relaxation (CROWN).

All functions take boxes as (B, n_in) float32 tensors `lo`, `hi` and bound the rows of
a linear specification `C y + d` (C: (R, n_out)). Folding C into the last affine layer
bounds the differences y_a - y_f directly, which is much tighter than subtracting
separate bounds of y_a and y_f.

CROWN (Zhang et al., 2018) walks backwards from the specification: each activation
a = act(z) with z in [l, u] is replaced by lines al*z + bl <= act(z) <= au*z + bu, the
line being picked by the sign of the coefficient in front of it, until the bound is a
linear function of x whose minimum over the box is exact. Methods:

- "interval":  interval arithmetic through every layer;
- "crown-ibp": intermediate bounds by intervals, the specification by CROWN;
- "crown":     intermediate bounds by CROWN too (intersected with intervals).

Bounds are computed in float32; relaxation intercepts are widened by `_EPS` so the
rounding of tanh/sigmoid cannot make a line cross the function, and the callers
decide with a small tolerance. Sound up to that floating-point care.
"""

from __future__ import annotations

import torch

from .network import Network, apply_activation

METHODS = ("interval", "crown-ibp", "crown")
_EPS = 1e-6


def _dact_from_value(kind: str, f: torch.Tensor) -> torch.Tensor:
    """Derivative of tanh / sigmoid written with the function value (saves a second evaluation)."""
    return 1.0 - f * f if kind == "tanh" else f * (1.0 - f)


def relax(kind: str, lo: torch.Tensor, hi: torch.Tensor) -> tuple[torch.Tensor, ...]:
    """Lines (al, bl, au, bu) with al*z + bl <= act(z) <= au*z + bu for z in [lo, hi], elementwise."""
    if kind == "relu":
        pos, neg = lo >= 0, hi <= 0
        mixed = ~(pos | neg)
        au = torch.where(pos, 1.0, torch.where(neg, 0.0, hi / (hi - lo).clamp_min(1e-12)))
        bu = torch.where(mixed, -au * lo, 0.0)
        al = torch.where(pos | (mixed & (hi > -lo)), 1.0, 0.0)  # the adaptive lower line of CROWN
        return al, torch.zeros_like(lo), au, bu
    # tanh and sigmoid: increasing, convex below 0, concave above, derivative peaked at 0.
    f_lo, f_hi = apply_activation(kind, lo), apply_activation(kind, hi)
    mid = 0.5 * (lo + hi)
    f_mid = apply_activation(kind, mid)
    d_mid = _dact_from_value(kind, f_mid)
    width = hi - lo
    chord = torch.where(width > 1e-6, (f_hi - f_lo) / width.clamp_min(1e-12), d_mid)
    # Mixed sign: the smallest derivative on [lo, hi] is at an endpoint, so act(z) - k z is
    # increasing: parallel lines through the two endpoints enclose the function.
    k = torch.minimum(_dact_from_value(kind, f_lo), _dact_from_value(kind, f_hi))
    tan_b = f_mid - d_mid * mid
    pos, neg = lo >= 0, hi <= 0
    al = torch.where(pos, chord, torch.where(neg, d_mid, k))
    bl = torch.where(pos, f_lo - chord * lo, torch.where(neg, tan_b, f_lo - k * lo))
    au = torch.where(pos, d_mid, torch.where(neg, chord, k))
    bu = torch.where(pos, tan_b, torch.where(neg, f_hi - chord * hi, f_hi - k * hi))
    return al, bl - _EPS, au, bu + _EPS


def _affine_interval(w: torch.Tensor, b: torch.Tensor, lo: torch.Tensor, hi: torch.Tensor):
    c, r = 0.5 * (lo + hi), 0.5 * (hi - lo)
    zc = torch.addmm(b, c, w.T)
    zr = r @ w.abs().T
    return zc - zr, zc + zr


def _backward(net: Network, s_w: torch.Tensor, s_b: torch.Tensor, j: int, relaxations, lo, hi):
    """Lower bounds of rows of (s_w a_{j-1} + s_b), where s_w already includes W_j.

    Returns the bounds (B, R) and the final coefficients on x (B, R, n_in).
    """
    lam = s_w  # (R, n) shared by all boxes until the first relaxation
    bias = s_b.expand(lo.shape[0], -1)
    for i in range(j - 1, -1, -1):
        al, bl, au, bu = relaxations[i]
        # Positive coefficients take the lower line, negative ones the upper line.
        lp = lam.clamp(min=0)
        ln = lam - lp
        if lam.dim() == 2:  # shared rows: (R, n) against per-box lines (B, n)
            bias = bias + bl @ lp.T + bu @ ln.T
        else:
            bias = bias + torch.bmm(lp, bl[:, :, None]).squeeze(-1) + torch.bmm(ln, bu[:, :, None]).squeeze(-1)
        lam = lp * al[:, None, :] + ln * au[:, None, :]
        b_rows, r_rows = lam.shape[0], lam.shape[1]
        flat = lam.reshape(b_rows * r_rows, -1)  # one 2-D GEMM instead of a broadcast batch
        bias = bias + (flat @ net.biases[i]).view(b_rows, r_rows)
        lam = (flat @ net.weights[i]).view(b_rows, r_rows, -1)
    if lam.dim() == 2:  # no activation at all: a purely affine network
        lam = lam.expand(lo.shape[0], -1, -1)
    c, r = 0.5 * (lo + hi), 0.5 * (hi - lo)
    lb = bias + torch.bmm(lam, c[:, :, None]).squeeze(-1) - torch.bmm(lam.abs(), r[:, :, None]).squeeze(-1)
    return lb, lam


# CROWN works on (boxes, rows, width) coefficient tensors; small chunks keep them in cache
# (measured on one core: 128 boxes with a few specification rows, 256 for full CROWN).
_CHUNK = {"crown-ibp": 128, "crown": 256}


@torch.inference_mode()
def spec_bounds(
    net: Network, lo: torch.Tensor, hi: torch.Tensor, c: torch.Tensor, d: torch.Tensor, method: str = "crown"
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor | None]:
    """Lower and upper bounds (B, R) of C y + d over each box, and |coefficients| on x (B, n_in) or None."""
    if method not in METHODS:
        raise ValueError(f"unknown bound method {method!r}; known: {METHODS}")
    chunk = _CHUNK.get(method, lo.shape[0])
    if lo.shape[0] > chunk:
        parts = [_spec_bounds(net, lo[i : i + chunk], hi[i : i + chunk], c, d, method)
                 for i in range(0, lo.shape[0], chunk)]
        return tuple(torch.cat([p[k] for p in parts]) for k in range(3))
    return _spec_bounds(net, lo, hi, c, d, method)


def _spec_bounds(net, lo, hi, c, d, method):
    n_aff = len(net.weights)
    relaxations = []
    zl, zu = _affine_interval(net.weights[0], net.biases[0], lo, hi)  # exact for the first layer
    for j in range(n_aff - 1):
        if j > 0:
            act_prev = net.activations[j - 1]
            zl, zu = _affine_interval(net.weights[j], net.biases[j],
                                    apply_activation(act_prev, zl), apply_activation(act_prev, zu))
            if method == "crown":
                w, b = net.weights[j], net.biases[j]
                lb, _ = _backward(net, torch.cat([w, -w]), torch.cat([b, -b]), j, relaxations, lo, hi)
                n = w.shape[0]
                zl, zu = torch.maximum(zl, lb[:, :n]), torch.minimum(zu, -lb[:, n:])
        if method != "interval":
            relaxations.append(relax(net.activations[j], zl, zu))
    # The specification folded into the last affine layer.
    w = c @ net.weights[-1]
    b = c @ net.biases[-1] + d
    if method == "interval":
        if n_aff > 1:
            act = net.activations[-1]
            zl, zu = apply_activation(act, zl), apply_activation(act, zu)
        else:
            zl, zu = lo, hi
        lb, ub = _affine_interval(w, b, zl, zu)
        return lb, ub, None
    lb, lam = _backward(net, torch.cat([w, -w]), torch.cat([b, -b]), n_aff - 1, relaxations, lo, hi)
    r = c.shape[0]
    return lb[:, :r], -lb[:, r:], lam.abs().sum(1)


@torch.inference_mode()
def output_bounds(net: Network, lo: torch.Tensor, hi: torch.Tensor, method: str = "crown"):
    """Bounds (B, n_out) of every output over each box."""
    eye = torch.eye(net.n_out)
    lb, ub, _ = spec_bounds(net, lo, hi, eye, torch.zeros(net.n_out), method)
    return lb, ub
