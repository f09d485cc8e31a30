"""The one rule that keeps records comparable as fields are added: a field at its default stays out.

Results are committed and their records (a profile in manifest.json, a step's configuration,
a training run's config hash) are keyed by hashes of what they hold. A field added later would
change every hash, and the committed results would count as stale. So each field added after the
first records is listed here once, with its default and the records that carry it; a record
leaves the field out while it holds that default, and a reader takes an absent field as the
default. Adding a field is one row here (with the next schema version where the records' format
changes), and `without_defaults` is all a writer calls.

Records:
    "profile"   a profile as manifest.json and the report step record it (Profile.as_dict)
    "train"     a train step's configuration
    "evaluate"  an evaluate step's configuration
    "verify"    a verify step's configuration (the box estimates)
    "states"    a states step's configuration (realizable states)
    "readings"  a readings step's configuration
    "run"       a training run's config, as its config hash covers it (run_dir.config_hash)
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

SCHEMA = 2
"""Version of the step records' format. 1 (records that name none): no input hashes; 2: each step
record holds the content hashes of the files the step read (`inputs`) and names its schema."""


@dataclass(frozen=True)
class AddedField:
    """A field that records leave out at its default."""

    name: str
    default: Any
    """The value the field had, in effect, before it existed."""
    records: tuple[str, ...]
    """The records that carry it (see the module docstring)."""
    schema: int
    """The schema version that added it (1: before versions were recorded)."""


FIELDS: tuple[AddedField, ...] = (
    AddedField("preset", "paper", ("profile", "train"), 1),
    AddedField("learner", "artifact", ("profile", "train", "run"), 1),
    AddedField("returns", "gae", ("run",), 1),
    AddedField("optimizer_scope", "stage", ("run",), 1),
    AddedField("reference_policies", False, ("profile",), 1),
    AddedField("curricula", (), ("profile",), 1),
    AddedField("curriculum", None, ("train",), 1),
    AddedField("robot", None, ("profile", "train", "evaluate", "states", "run"), 2),
    AddedField("properties", None, ("profile", "verify", "states", "readings"), 2),
    AddedField("engine", "torchrl", ("run",), 2),
    AddedField("rule_success_e2e", None, ("run",), 2),
    AddedField("rule_success_curriculum", None, ("run",), 2),
    AddedField("also_evaluate", (), ("profile",), 2),
    AddedField("shared_prefixes", False, ("profile",), 2),
    AddedField("verify_seeds", None, ("profile",), 2),
    AddedField("variants", (), ("profile",), 2),
)


def defaults(record: str) -> dict[str, Any]:
    """The added fields of one kind of record, with their defaults."""
    return {f.name: f.default for f in FIELDS if record in f.records}


def _plain(value: Any) -> Any:
    """As JSON holds it: tuples are lists, so a value read back from a file compares equal."""
    if isinstance(value, tuple | list):
        return [_plain(v) for v in value]
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    return value


def is_default(record: str, name: str, value: Any) -> bool:
    """Whether `name` is an added field of `record` that holds its default."""
    d = defaults(record)
    return name in d and _plain(value) == _plain(d[name])


def without_defaults(data: dict[str, Any], record: str) -> dict[str, Any]:
    """`data` without the added fields of `record` that hold their defaults."""
    return {k: v for k, v in data.items() if not is_default(record, k, v)}


def with_defaults(data: dict[str, Any], record: str) -> dict[str, Any]:
    """`data` with every added field of `record` it leaves out, at its default."""
    return {**defaults(record), **data}
