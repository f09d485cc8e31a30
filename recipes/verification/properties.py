"""Behavioural properties by meaning, and their compiler to index-level boxes.

A property says "if these sectors see an obstacle near, one of these action groups
must win over those". Sectors are angle ranges and groups are `Action.group` names,
so the same file compiles for any preset: the preset's sensor layout says which
observation entries are the ranges of which beams, its action table says which
outputs belong to which group. Nothing here knows beam indices.
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass
from importlib import resources
from importlib.resources.abc import Traversable
from pathlib import Path

from safenav.preset import Preset

from .errors import VerificationInputError
from .spec import CompiledProperty

DEFAULT_FILE: Traversable = resources.files(__package__) / "properties" / "theta.toml"
"""The paper's Theta0..Theta4, as package data."""
GROUPS = ("straight", "left", "right", "back")


@dataclass(frozen=True)
class Sector:
    """An angular sector of the robot frame (degrees, 0 = ahead, + = left)."""

    name: str
    """Sector name used by the properties, e.g. "left"."""
    min_deg: float
    """Smallest beam angle in the sector (inclusive, in [-180, 180))."""
    max_deg: float
    """Largest beam angle in the sector (inclusive)."""

    def beams(self, angles_deg: tuple[float, ...]) -> tuple[int, ...]:
        """Indices of the beams whose wrapped angle lies in the sector."""
        return tuple(i for i, a in enumerate(angles_deg) if self.min_deg <= _wrap(a) <= self.max_deg)


@dataclass(frozen=True)
class Property:
    """One behavioural property by meaning."""

    name: str
    """Property name, e.g. "Theta0"."""
    description: str
    """The property in words."""
    near: tuple[Sector, ...]
    """Sectors in which every beam reads an obstacle closer than the threshold."""
    allowed: tuple[str, ...]
    """Action groups of which one must win (max over them)."""
    forbidden: tuple[str, ...]
    """Action groups that must lose; groups in neither list are free."""
    threshold: float
    """Normalised range below which a beam reads "near"."""


def _wrap(deg: float) -> float:
    return (deg + 180.0) % 360.0 - 180.0


def _need(table: dict, key: str, kind: type, where: str):
    if key not in table:
        raise VerificationInputError(f"{where}: missing key {key!r}")
    value = table[key]
    if kind is float and isinstance(value, int) and not isinstance(value, bool):
        value = float(value)
    if not isinstance(value, kind):
        raise VerificationInputError(f"{where}: {key!r} must be {kind.__name__}, got {value!r}")
    return value


def _names(table: dict, key: str, known: tuple[str, ...], where: str) -> tuple[str, ...]:
    values = _need(table, key, list, where)
    if not values or not all(isinstance(v, str) for v in values):
        raise VerificationInputError(f"{where}: {key!r} must be a non-empty list of names")
    unknown = [v for v in values if v not in known]
    if unknown:
        raise VerificationInputError(f"{where}: unknown {key} {unknown}; known: {list(known)}")
    if len(set(values)) != len(values):
        raise VerificationInputError(f"{where}: {key!r} lists a name twice")
    return tuple(values)


def load_properties(path: str | Path | None = None) -> tuple[Property, ...]:
    """Read and validate a property file (default: the paper's Theta0..Theta4)."""
    path = Path(path) if path is not None else DEFAULT_FILE
    try:
        data = tomllib.loads(path.read_text())
    except (OSError, tomllib.TOMLDecodeError) as e:
        raise VerificationInputError(f"{path}: {e}") from None
    unknown = set(data) - {"threshold", "sectors", "property"}
    if unknown:
        raise VerificationInputError(f"{path}: unknown top-level keys {sorted(unknown)}")
    threshold = _need(data, "threshold", float, str(path))
    if not 0.0 < threshold <= 1.0:
        raise VerificationInputError(f"{path}: threshold must be in (0, 1], got {threshold}")
    sectors = {}
    for name, table in _need(data, "sectors", dict, str(path)).items():
        where = f"{path}: sector {name!r}"
        lo, hi = _need(table, "min_deg", float, where), _need(table, "max_deg", float, where)
        if not -180.0 <= lo <= hi < 180.0:
            raise VerificationInputError(f"{where}: need -180 <= min_deg <= max_deg < 180")
        sectors[name] = Sector(name, lo, hi)
    props, seen = [], set()
    for i, table in enumerate(_need(data, "property", list, str(path))):
        where = f"{path}: property #{i}"
        name = _need(table, "name", str, where)
        where = f"{path}: property {name!r}"
        if name in seen:
            raise VerificationInputError(f"{where}: defined twice")
        seen.add(name)
        extra = set(table) - {"name", "description", "near", "allowed", "forbidden"}
        if extra:
            raise VerificationInputError(f"{where}: unknown keys {sorted(extra)}")
        near = _names(table, "near", tuple(sectors), where)
        allowed = _names(table, "allowed", GROUPS, where)
        forbidden = _names(table, "forbidden", GROUPS, where)
        if set(allowed) & set(forbidden):
            raise VerificationInputError(f"{where}: a group is both allowed and forbidden")
        props.append(
            Property(name, str(table.get("description", "")), tuple(sectors[s] for s in near),
                     allowed, forbidden, threshold)
        )
    return tuple(props)


def compile_property(prop: Property, preset: Preset) -> CompiledProperty:
    """The property as an input box and output index lists for `preset`'s layout and actions.

    Near beams get their range entry in [obs_lo, threshold); every other entry keeps the
    layout's full domain (`obs_bounds`). In the released layout the two flags of a near
    ray stay in [0, 1], a superset of the inputs the simulator can produce.
    """
    sensor = preset.sensor
    lower, upper = (list(b) for b in sensor.obs_bounds())
    for sector in prop.near:
        beams = sector.beams(sensor.beam_angles_deg)
        if not beams:
            raise VerificationInputError(f"{prop.name}: sector {sector.name!r} holds no beam of preset {preset.name!r}")
        for b in beams:
            upper[sensor.range_index(b)] = prop.threshold
    groups = [a.group for a in preset.actions]
    allowed = tuple(i for i, g in enumerate(groups) if g in prop.allowed)
    forbidden = tuple(i for i, g in enumerate(groups) if g in prop.forbidden)
    if not allowed or not forbidden:
        raise VerificationInputError(f"{prop.name}: preset {preset.name!r} has no action in the allowed or forbidden groups")
    return CompiledProperty(prop.name, tuple(lower), tuple(upper), allowed, forbidden, preset.n_actions, prop.description)


def compile_properties(
    preset: Preset, names: list[str] | None = None, path: str | Path | None = None
) -> tuple[CompiledProperty, ...]:
    """Compile the named properties of a file (all of them when `names` is None)."""
    props = load_properties(path)
    by_name = {p.name: p for p in props}
    if names is None:
        names = list(by_name)
    missing = [n for n in names if n not in by_name]
    if missing:
        raise VerificationInputError(f"unknown properties {missing}; known: {list(by_name)}")
    return tuple(compile_property(by_name[n], preset) for n in names)
