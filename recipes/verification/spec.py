"""What is checked: an input box and an unsafe region over the network's outputs.

Every property, whether compiled from its meaning or read from VNN-LIB, ends up as
a `Problem`: the box lower <= x <= upper and an unsafe region in disjunctive normal
form over the outputs y,

    unsafe(y)  iff  for some term k, every row r:  coef[k][r] . y + const[k][r] >= 0.

The violation rate is the share of the box's volume whose output is unsafe.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from .errors import VerificationInputError


@dataclass(frozen=True, eq=False)
class UnsafeRegion:
    """A disjunction of conjunctions of linear constraints `c . y + d >= 0` on the outputs."""

    coef: tuple[np.ndarray, ...]
    """One (rows, n_out) matrix per disjunct (term)."""
    const: tuple[np.ndarray, ...]
    """One (rows,) vector per term."""
    n_out: int
    """Number of network outputs the constraints refer to."""

    def padded(self) -> tuple[np.ndarray, np.ndarray]:
        """(K, m, n_out) coefficients and (K, m) constants, short terms padded with `0 . y + 1 >= 0`.

        The padding row is always true, so it changes neither "all rows hold" nor any bound test.
        """
        k = len(self.coef)
        m = max(c.shape[0] for c in self.coef)
        c_pad = np.zeros((k, m, self.n_out))
        d_pad = np.ones((k, m))
        for i, (c, d) in enumerate(zip(self.coef, self.const, strict=True)):
            c_pad[i, : c.shape[0]] = c
            d_pad[i, : c.shape[0]] = d
        return c_pad, d_pad

    def equals(self, other: UnsafeRegion) -> bool:
        """Same terms with the same rows (order-sensitive)."""
        return (
            self.n_out == other.n_out
            and len(self.coef) == len(other.coef)
            and all(
                a.shape == b.shape and np.array_equal(a, b) and np.array_equal(c, d)
                for a, b, c, d in zip(self.coef, other.coef, self.const, other.const, strict=True)
            )
        )


class Problem(Protocol):
    """Anything that can be verified: a named input box with an unsafe region."""

    name: str
    lower: tuple[float, ...]
    upper: tuple[float, ...]

    def unsafe_region(self) -> UnsafeRegion: ...


def max_comparison_region(allowed: tuple[int, ...], forbidden: tuple[int, ...], n_out: int) -> UnsafeRegion:
    """ProVe's "[forbidden] < [allowed]" negated: some forbidden y_f >= every allowed y_a."""
    coef, const = [], []
    for f in forbidden:
        c = np.zeros((len(allowed), n_out))
        for r, a in enumerate(allowed):
            c[r, f] += 1.0
            c[r, a] -= 1.0
        coef.append(c)
        const.append(np.zeros(len(allowed)))
    return UnsafeRegion(tuple(coef), tuple(const), n_out)


@dataclass(frozen=True)
class CompiledProperty:
    """A behavioural property at index level: input box and ProVe's max-comparison on logits."""

    name: str
    """Property name, e.g. "Theta0"."""
    lower: tuple[float, ...]
    """Lower bound of every input."""
    upper: tuple[float, ...]
    """Upper bound of every input ("near" beams: the threshold, read as a half-open bound)."""
    allowed_idx: tuple[int, ...]
    """Outputs of which at least one must win: safe iff max(forbidden) < max(allowed)."""
    forbidden_idx: tuple[int, ...]
    """Outputs that must not win; outputs in neither list are free."""
    n_out: int
    """Number of network outputs (the action count)."""
    description: str = ""
    """The property in words."""

    def unsafe_region(self) -> UnsafeRegion:
        return max_comparison_region(self.allowed_idx, self.forbidden_idx, self.n_out)

    def prove_notation(self) -> str:
        """The paper's notation, e.g. "[y3,y4] < [y0,y1,y2]"."""
        f = ",".join(f"y{i}" for i in self.forbidden_idx)
        a = ",".join(f"y{i}" for i in self.allowed_idx)
        return f"[{f}] < [{a}]"


@dataclass(frozen=True)
class GeneralProperty:
    """A property read from VNN-LIB that is not a max-comparison: box plus any unsafe region."""

    name: str
    """Property name (the file stem)."""
    lower: tuple[float, ...]
    """Lower bound of every input."""
    upper: tuple[float, ...]
    """Upper bound of every input."""
    region: UnsafeRegion
    """The unsafe output region as stated in the file."""

    def unsafe_region(self) -> UnsafeRegion:
        return self.region


def box_arrays(problem: Problem) -> tuple[np.ndarray, np.ndarray]:
    """The box as float64 arrays, checked to be non-empty."""
    lo = np.asarray(problem.lower, dtype=np.float64)
    hi = np.asarray(problem.upper, dtype=np.float64)
    if lo.shape != hi.shape or np.any(hi < lo):
        raise VerificationInputError(f"{problem.name}: empty or malformed input box")
    return lo, hi


def check_dimensions(problem: Problem, n_in: int, n_out: int) -> None:
    """Raise a clear error when the property does not fit the network."""
    if len(problem.lower) != n_in:
        raise VerificationInputError(
            f"property {problem.name!r} has {len(problem.lower)} inputs but the network has {n_in}"
        )
    region = problem.unsafe_region()
    if region.n_out != n_out:
        raise VerificationInputError(
            f"property {problem.name!r} refers to {region.n_out} outputs but the network has {n_out}"
        )
