"""Properties in index form: input ranges and output lists taken as they stand, for any layout.

theta.toml states the paper's properties by meaning (sectors, action groups) and compiles them to a
preset's layout. The paper also prints Theta0 in indices (x9..x18 in [0, 0.25) => [y3, y4] <
[y0, y1, y2]); a file in index form keeps such a statement literally, so it can be checked on a
network of another layout (the authors' build) exactly as printed. Inputs a property does not name
keep the layout's full range (`SensorLayout.obs_bounds`).

    [[property]]
    name = "Theta0-literal"
    forbidden = [3, 4]
    allowed = [0, 1, 2]
    [[property.inputs]]
    first = 9
    last = 18
    lower = 0.0
    upper = 0.25
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from safenav.preset import Preset

from .errors import VerificationInputError
from .spec import CompiledProperty, GeneralProperty, UnsafeRegion

LITERAL_FILE = Path(__file__).with_name("properties") / "theta0-literal.toml"
"""The paper's Theta0 as printed, in index form."""


@dataclass(frozen=True)
class InputRange:
    """Inputs x_first..x_last (inclusive) bounded to [lower, upper]."""

    first: int
    last: int
    lower: float
    upper: float


@dataclass(frozen=True)
class IndexProperty:
    """A property by indices: input ranges and ProVe's "[forbidden] < [allowed]" on the outputs."""

    name: str
    """Property name, e.g. "Theta0-literal"."""
    description: str
    """The property in words."""
    inputs: tuple[InputRange, ...]
    """Bounded input ranges; every other input keeps the layout's full range."""
    allowed: tuple[int, ...]
    """Output indices of which one must win: safe iff max(forbidden) < max(allowed)."""
    forbidden: tuple[int, ...]
    """Output indices that must not win; outputs in neither list are free."""

    def as_dict(self) -> dict[str, Any]:
        """The property as plain data (what a pipeline step records and hashes)."""
        return {"name": self.name, "description": self.description, "allowed": list(self.allowed),
                "forbidden": list(self.forbidden),
                "inputs": [[r.first, r.last, r.lower, r.upper] for r in self.inputs]}


def is_index_form(path: str | Path) -> bool:
    """Whether a property file is in index form (its properties list `inputs`, not `near` sectors)."""
    try:
        data = tomllib.loads(Path(path).read_text())
    except (OSError, tomllib.TOMLDecodeError):
        return False  # the by-meaning loader reports the file's own error
    props = data.get("property")
    return isinstance(props, list) and bool(props) and all(isinstance(p, dict) and "inputs" in p for p in props)


def _int_list(table: dict, key: str, where: str) -> tuple[int, ...]:
    values = table.get(key)
    if not isinstance(values, list) or not values or not all(isinstance(v, int) and not isinstance(v, bool)
                                                             and v >= 0 for v in values):
        raise VerificationInputError(f"{where}: {key!r} must be a non-empty list of output indices (integers >= 0)")
    if len(set(values)) != len(values):
        raise VerificationInputError(f"{where}: {key!r} lists an index twice")
    return tuple(values)


def _number(table: dict, key: str, where: str) -> float:
    v = table.get(key)
    if isinstance(v, bool) or not isinstance(v, int | float):
        raise VerificationInputError(f"{where}: {key!r} must be a number, got {v!r}")
    return float(v)


def _ranges(table: dict, where: str) -> tuple[InputRange, ...]:
    items = table.get("inputs")
    if not isinstance(items, list) or not items:
        raise VerificationInputError(f"{where}: 'inputs' must be a non-empty list of ranges")
    out = []
    for k, r in enumerate(items):
        at = f"{where}: inputs #{k}"
        if not isinstance(r, dict) or set(r) != {"first", "last", "lower", "upper"}:
            raise VerificationInputError(f"{at}: needs exactly the keys first, last, lower, upper")
        first, last = r["first"], r["last"]
        if not all(isinstance(v, int) and not isinstance(v, bool) for v in (first, last)) or not 0 <= first <= last:
            raise VerificationInputError(f"{at}: need integers 0 <= first <= last, got {first!r}, {last!r}")
        lower, upper = _number(r, "lower", at), _number(r, "upper", at)
        if not lower < upper:
            raise VerificationInputError(f"{at}: need lower < upper, got [{lower}, {upper}]")
        out.append(InputRange(first, last, lower, upper))
    covered = [i for r in out for i in range(r.first, r.last + 1)]
    if len(set(covered)) != len(covered):
        raise VerificationInputError(f"{where}: input ranges overlap")
    return tuple(out)


def load_index_properties(path: str | Path | None = None) -> tuple[IndexProperty, ...]:
    """Read and validate a property file in index form (default: the paper's Theta0 as printed)."""
    path = Path(path) if path is not None else LITERAL_FILE
    try:
        data = tomllib.loads(path.read_text())
    except (OSError, tomllib.TOMLDecodeError) as e:
        raise VerificationInputError(f"{path}: {e}") from None
    if set(data) != {"property"} or not isinstance(data["property"], list) or not data["property"]:
        raise VerificationInputError(f"{path}: an index-form file holds only [[property]] tables")
    props, seen = [], set()
    for i, table in enumerate(data["property"]):
        name = table.get("name")
        if not isinstance(name, str) or not name:
            raise VerificationInputError(f"{path}: property #{i}: missing key 'name'")
        where = f"{path}: property {name!r}"
        if name in seen:
            raise VerificationInputError(f"{where}: defined twice")
        seen.add(name)
        extra = set(table) - {"name", "description", "inputs", "allowed", "forbidden"}
        if extra:
            raise VerificationInputError(f"{where}: unknown keys {sorted(extra)}")
        allowed, forbidden = _int_list(table, "allowed", where), _int_list(table, "forbidden", where)
        if set(allowed) & set(forbidden):
            raise VerificationInputError(f"{where}: an output is both allowed and forbidden")
        props.append(IndexProperty(name, str(table.get("description", "")), _ranges(table, where), allowed, forbidden))
    return tuple(props)


def compile_index_property(prop: IndexProperty, preset: Preset) -> CompiledProperty:
    """The property on `preset`'s layout: its ranges as stated, every other input over the layout's domain.

    A stated range must lie inside the layout's domain of each input it names (the paper's [0, 1] for a
    beam value is the whole domain of every beam entry of both presets).
    """
    lower, upper = (list(b) for b in preset.sensor.obs_bounds())
    n_in = len(lower)
    for r in prop.inputs:
        if r.last >= n_in:
            raise VerificationInputError(
                f"{prop.name}: input x{r.last} beyond the {n_in} inputs of preset {preset.name!r}")
        for i in range(r.first, r.last + 1):
            if r.lower < lower[i] or r.upper > upper[i]:
                raise VerificationInputError(
                    f"{prop.name}: x{i} in [{r.lower}, {r.upper}] leaves the layout's range "
                    f"[{lower[i]}, {upper[i]}] of preset {preset.name!r}")
            lower[i], upper[i] = r.lower, r.upper
    bad = [j for j in (*prop.allowed, *prop.forbidden) if j >= preset.n_actions]
    if bad:
        raise VerificationInputError(f"{prop.name}: outputs {bad} beyond the {preset.n_actions} actions of preset "
                                     f"{preset.name!r}")
    return CompiledProperty(prop.name, tuple(lower), tuple(upper), prop.allowed, prop.forbidden, preset.n_actions,
                            prop.description)


def every_allowed_above(prop: CompiledProperty) -> GeneralProperty:
    """The stricter reading of "[forbidden] < [allowed]": max(forbidden) < min(allowed), every allowed
    output above every forbidden one. Unsafe when some forbidden y_f >= some allowed y_a."""
    coef, const = [], []
    for f in prop.forbidden_idx:
        for a in prop.allowed_idx:
            c = np.zeros((1, prop.n_out))
            c[0, f], c[0, a] = 1.0, -1.0
            coef.append(c)
            const.append(np.zeros(1))
    region = UnsafeRegion(tuple(coef), tuple(const), prop.n_out)
    return GeneralProperty(f"{prop.name} (every allowed above every forbidden)", prop.lower, prop.upper, region)


def describe_inputs(preset: Preset, indices: range | list[int]) -> list[str]:
    """What each observation index is in `preset`'s layout, e.g. "x9: wall-hit flag of ray 3 (-45 deg)"."""
    s = preset.sensor
    names = {0: "wall-hit flag", 1: "no-hit flag", 2: "range"} if s.values_per_beam == 3 else {0: "range"}
    out = []
    for i in indices:
        if i == s.goal_angle_index:
            out.append(f"x{i}: goal angle")
        elif i == s.goal_distance_index:
            out.append(f"x{i}: goal distance")
        else:
            beam, k = divmod(i, s.values_per_beam)
            out.append(f"x{i}: {names[k]} of beam {beam} ({s.beam_angles_deg[beam]:+.1f} deg)")
    return out
