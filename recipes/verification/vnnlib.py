"""VNN-LIB (the VNN-COMP property format) reading and writing.

A VNN-LIB file states the UNSAFE region: inputs X_i in a box and outputs Y_j meeting
the assertions. For ProVe's "[y_f...] < [y_a...]" the unsafe region is "some forbidden
output >= every allowed output":

    (assert (or (and (>= Y_3 Y_0) (>= Y_3 Y_1) (>= Y_3 Y_2))
                (and (>= Y_4 Y_0) (>= Y_4 Y_1) (>= Y_4 Y_2))))

Accepted: `(declare-const X_i Real)`, `(declare-const Y_j Real)`; input assertions
`(<= X_i c)`, `(>= X_i c)` (either order, possibly inside `and`); output assertions built
from `and`, `or` and comparisons `<=`, `>=`, `<`, `>` between linear expressions of the
Y_j (`+`, `-`, `*` by a constant). Several assertions are a conjunction. Strict and
non-strict comparisons are read alike (they differ on a set of volume zero). Anything
else, including disjunctions over inputs, is rejected with its line number.
"""

from __future__ import annotations

import itertools
import re
from pathlib import Path

import numpy as np

from ..atomic import write_text
from .errors import VerificationInputError
from .spec import CompiledProperty, GeneralProperty, UnsafeRegion

_TOKEN = re.compile(r"\(|\)|[^\s()]+")
_VAR = re.compile(r"^([XY])_(\d+)$")
_MAX_TERMS = 10_000


def _fmt(v: float) -> str:
    return repr(float(v))


def write_vnnlib(prop: CompiledProperty | GeneralProperty, path: str | Path | None = None) -> str:
    """The property as VNN-LIB text; also written to `path` when given."""
    region = prop.unsafe_region()
    lines = [f"; {prop.name}: unsafe region (the property is violated where these hold)"]
    if isinstance(prop, CompiledProperty):
        lines.append(f"; ProVe form: {prop.prove_notation()} on logits. {prop.description}".rstrip())
        lines.append("; Near bounds are half-open in the paper ([0, t)); VNN-LIB writes <= (a volume-zero difference).")
    lines += [f"(declare-const X_{i} Real)" for i in range(len(prop.lower))]
    lines += [f"(declare-const Y_{j} Real)" for j in range(region.n_out)]
    for i, (lo, hi) in enumerate(zip(prop.lower, prop.upper, strict=True)):
        lines += [f"(assert (>= X_{i} {_fmt(lo)}))", f"(assert (<= X_{i} {_fmt(hi)}))"]
    terms = []
    for c, d in zip(region.coef, region.const, strict=True):
        atoms = [_atom(row, const) for row, const in zip(c, d, strict=True)]
        terms.append("(and " + " ".join(atoms) + ")")
    lines.append("(assert (or\n    " + "\n    ".join(terms) + "\n))")
    text = "\n".join(lines) + "\n"
    if path is not None:
        write_text(path, text)  # atomically: a reader never sees half a property
    return text


def _atom(row: np.ndarray, const: float) -> str:
    """`row . y + const >= 0` in the plainest VNN-LIB spelling."""
    pos = [j for j in np.flatnonzero(row) if row[j] == 1.0]
    neg = [j for j in np.flatnonzero(row) if row[j] == -1.0]
    if len(pos) == 1 and len(neg) == 1 and len(np.flatnonzero(row)) == 2 and const == 0:
        return f"(>= Y_{pos[0]} Y_{neg[0]})"
    parts = [f"(* {_fmt(row[j])} Y_{j})" for j in np.flatnonzero(row)]
    return f"(>= (+ {' '.join(parts)} {_fmt(const)}) 0.0)"


# --- reading ---------------------------------------------------------------------------


def _parse(text: str, source: str) -> list:
    """S-expressions as nested lists of (token, line) leaves."""
    stack: list[list] = [[]]
    opened: list[int] = []
    for lineno, line in enumerate(text.splitlines(), start=1):
        line = line.split(";", 1)[0]
        for tok in _TOKEN.findall(line):
            if tok == "(":
                stack.append([])
                opened.append(lineno)
            elif tok == ")":
                if len(stack) == 1:
                    raise VerificationInputError(f"{source}:{lineno}: unexpected ')'")
                done = stack.pop()
                opened.pop()
                stack[-1].append((done, lineno))
            else:
                stack[-1].append((tok, lineno))
    if len(stack) > 1:
        raise VerificationInputError(f"{source}:{opened[-1]}: '(' is never closed")
    return stack[0]


def _line(node) -> int:
    return node[1]


class _Reader:
    def __init__(self, source: str):
        self.source = source
        self.n_x: int | None = None
        self.n_y: int | None = None
        self.declared: set[str] = set()
        self.lower: dict[int, float] = {}
        self.upper: dict[int, float] = {}
        self.output_dnf: list[list[tuple[np.ndarray, float]]] | None = None  # None: no output assertion

    def fail(self, line: int, msg: str) -> VerificationInputError:
        return VerificationInputError(f"{self.source}:{line}: {msg}")

    def var(self, tok: str, line: int) -> tuple[str, int] | None:
        m = _VAR.match(tok)
        if not m:
            return None
        if tok not in self.declared:
            raise self.fail(line, f"{tok} is used but not declared")
        return m.group(1), int(m.group(2))

    def number(self, tok: str) -> float | None:
        try:
            return float(tok)
        except ValueError:
            return None

    def command(self, node) -> None:
        items, line = node
        if not isinstance(items, list) or not items or not isinstance(items[0][0], str):
            raise self.fail(line, "expected a command such as (declare-const ...) or (assert ...)")
        head = items[0][0]
        if head == "declare-const":
            if len(items) != 3 or not all(isinstance(i[0], str) for i in items[1:]) or items[2][0] != "Real":
                raise self.fail(line, "expected (declare-const X_i Real) or (declare-const Y_j Real)")
            name = items[1][0]
            if not _VAR.match(name):
                raise self.fail(line, f"variable {name!r} must be named X_<i> or Y_<j>")
            self.declared.add(name)
        elif head == "assert":
            if len(items) != 2:
                raise self.fail(line, "assert takes one formula")
            self.assertion(items[1])
        else:
            raise self.fail(line, f"unsupported command {head!r}")

    def kinds(self, node) -> set[str]:
        """Which variable kinds (X / Y) a formula mentions."""
        items, line = node
        if isinstance(items, str):
            v = self.var(items, line)
            return {v[0]} if v else set()
        out: set[str] = set()
        for i in items:
            out |= self.kinds(i)
        return out

    def assertion(self, node) -> None:
        kinds = self.kinds(node)
        if kinds == {"X"}:
            self.input_bounds(node)
        elif kinds == {"Y"}:
            dnf = self.dnf(node)
            if self.output_dnf is None:
                self.output_dnf = dnf
            else:  # conjunction of two DNFs: all pairs of terms
                if len(self.output_dnf) * len(dnf) > _MAX_TERMS:
                    raise self.fail(_line(node), "output constraints expand to too many terms")
                self.output_dnf = [a + b for a, b in itertools.product(self.output_dnf, dnf)]
        elif kinds == {"X", "Y"}:
            raise self.fail(_line(node), "constraints mixing inputs and outputs are not supported")
        else:
            raise self.fail(_line(node), "assertion mentions no variable")

    def input_bounds(self, node) -> None:
        items, line = node
        if not isinstance(items, list) or not items:
            raise self.fail(line, "expected an input bound such as (<= X_0 1.0)")
        op = items[0][0]
        if op == "and":
            for i in items[1:]:
                self.input_bounds(i)
            return
        if op == "or":
            raise self.fail(line, "disjunctions over inputs (several boxes) are not supported")
        if op not in ("<=", ">=", "<", ">") or len(items) != 3 or not all(isinstance(i[0], str) for i in items[1:]):
            raise self.fail(line, "expected an input bound (<= X_i c) or (>= X_i c)")
        a, b = items[1][0], items[2][0]
        va, nb = self.var(a, line), self.number(b)
        if va is None:  # (<= c X_i): flip
            va, nb = self.var(b, line), self.number(a)
            op = {"<=": ">=", ">=": "<=", "<": ">", ">": "<"}[op]
        if va is None or nb is None:
            raise self.fail(line, "input bounds must compare one X_i with a number")
        table = self.upper if op in ("<=", "<") else self.lower
        i = va[1]
        table[i] = min(table.get(i, nb), nb) if table is self.upper else max(table.get(i, nb), nb)

    def linear(self, node) -> tuple[dict[int, float], float]:
        """A linear expression of the Y_j: ({j: coefficient}, constant)."""
        items, line = node
        if isinstance(items, str):
            v = self.var(items, line)
            if v is not None:
                return {v[1]: 1.0}, 0.0
            n = self.number(items)
            if n is None:
                raise self.fail(line, f"unknown symbol {items!r}")
            return {}, n
        if not items or not isinstance(items[0][0], str):
            raise self.fail(line, "malformed expression")
        op, args = items[0][0], [self.linear(a) for a in items[1:]]
        if op == "+" and args:
            return _add(args, [1.0] * len(args))
        if op == "-" and len(args) == 1:
            return _add(args, [-1.0])
        if op == "-" and args:
            return _add(args, [1.0] + [-1.0] * (len(args) - 1))
        if op == "*" and len(args) == 2:
            (ca, ka), (cb, kb) = args
            if not ca:
                return {j: ka * v for j, v in cb.items()}, ka * kb
            if not cb:
                return {j: kb * v for j, v in ca.items()}, ka * kb
            raise self.fail(line, "products of outputs are not linear")
        raise self.fail(line, f"unsupported expression operator {op!r}")

    def dnf(self, node) -> list[list[tuple[np.ndarray, float]]]:
        """Formula over the Y_j as a list of terms, each a list of (coefficients, constant) >= 0."""
        items, line = node
        if not isinstance(items, list) or not items or not isinstance(items[0][0], str):
            raise self.fail(line, "expected a formula such as (>= Y_0 Y_1)")
        op = items[0][0]
        if op == "or":
            return [t for i in items[1:] for t in self.dnf(i)]
        if op == "and":
            out: list[list] = [[]]
            for i in items[1:]:
                sub = self.dnf(i)
                if len(out) * len(sub) > _MAX_TERMS:
                    raise self.fail(line, "output constraints expand to too many terms")
                out = [a + b for a, b in itertools.product(out, sub)]
            return out
        if op in ("<=", ">=", "<", ">") and len(items) == 3:
            (ca, ka), (cb, kb) = self.linear(items[1]), self.linear(items[2])
            sign = 1.0 if op in (">=", ">") else -1.0  # a >= b  <=>  a - b >= 0
            coef = {j: sign * (ca.get(j, 0.0) - cb.get(j, 0.0)) for j in set(ca) | set(cb)}
            return [[(coef, sign * (ka - kb))]]
        raise self.fail(line, f"unsupported formula operator {op!r}")


def _add(args, signs):
    coef: dict[int, float] = {}
    const = 0.0
    for (c, k), s in zip(args, signs, strict=True):
        for j, v in c.items():
            coef[j] = coef.get(j, 0.0) + s * v
        const += s * k
    return coef, const


def read_vnnlib(source: str | Path, text: str | None = None, name: str | None = None):
    """Read a VNN-LIB property; a ProVe max-comparison comes back as a CompiledProperty.

    `source` is a path (read unless `text` is given) used in error messages.
    """
    source = str(source)
    if text is None:
        try:
            text = Path(source).read_text()
        except OSError as e:
            raise VerificationInputError(f"{source}: {e}") from None
    r = _Reader(source)
    for node in _parse(text, source):
        if not isinstance(node[0], list):
            raise r.fail(node[1], f"unexpected token {node[0]!r} outside a command")
        r.command(node)
    xs = sorted(int(v[2:]) for v in r.declared if v.startswith("X_"))
    ys = sorted(int(v[2:]) for v in r.declared if v.startswith("Y_"))
    if not xs or xs != list(range(len(xs))) or not ys or ys != list(range(len(ys))):
        raise VerificationInputError(f"{source}: inputs X_0..X_n and outputs Y_0..Y_m must be declared without gaps")
    missing = [i for i in xs if i not in r.lower or i not in r.upper]
    if missing:
        raise VerificationInputError(f"{source}: inputs without both bounds: {[f'X_{i}' for i in missing]}")
    if r.output_dnf is None:
        raise VerificationInputError(f"{source}: no assertion on the outputs Y_j")
    n_out = len(ys)
    coef, const = [], []
    for term in r.output_dnf:
        c = np.zeros((len(term), n_out))
        for row, (cd, _k) in enumerate(term):
            for j, v in cd.items():
                c[row, j] = v
        coef.append(c)
        const.append(np.array([k for _c, k in term], dtype=np.float64))
    region = UnsafeRegion(tuple(coef), tuple(const), n_out)
    lower = tuple(r.lower[i] for i in xs)
    upper = tuple(r.upper[i] for i in xs)
    name = name or Path(source).stem
    prove = _as_max_comparison(region)
    if prove is not None:
        return CompiledProperty(name, lower, upper, prove[0], prove[1], n_out)
    return GeneralProperty(name, lower, upper, region)


def _as_max_comparison(region: UnsafeRegion) -> tuple[tuple[int, ...], tuple[int, ...]] | None:
    """(allowed, forbidden) when every term reads "Y_f >= each allowed Y_a" with the same allowed set."""
    allowed_sets, forbidden = [], []
    for c, d in zip(region.coef, region.const, strict=True):
        if np.any(d != 0):
            return None
        fs = {int(np.flatnonzero(row == 1.0)[0]) for row in c if np.sum(row == 1.0) == 1}
        if len(fs) != 1 or any(np.count_nonzero(row) != 2 or np.sum(row == -1.0) != 1 for row in c):
            return None
        f = fs.pop()
        if any(row[f] != 1.0 for row in c):
            return None
        allowed_sets.append(tuple(sorted(int(np.flatnonzero(row == -1.0)[0]) for row in c)))
        forbidden.append(f)
    if len(set(allowed_sets)) != 1 or len(set(forbidden)) != len(forbidden):
        return None
    allowed = allowed_sets[0]
    if set(allowed) & set(forbidden):
        return None
    return allowed, tuple(forbidden)
