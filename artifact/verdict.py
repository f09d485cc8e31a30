"""The verdict of `artifact compare`: from the files' comparisons (compare_files.py) to one line.

The comparison's measured facts (`Facts`) go through `TIERS`, an ordered list of named rules; the
first rule whose condition holds decides the verdict and says its sentence. The file rules come
first: where none of them decides, the folders were made on another CPU type (or one the reference
does not record) and the trainings diverged, and the claims' statistical test (statistical.py)
decides. docs/reproducing.md, "How the verdict is decided", lists the same rules.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import asdict, dataclass, field
from typing import Any

from .compare_files import (
    DATA,
    EQUAL,
    EXTRA,
    IDENTICAL,
    INFORMATIONAL,
    KINDS,
    MISSING,
    STATUSES,
    Item,
    Tolerance,
    json_safe,
)
from .numerics import cpu_name, same_cpu_type
from .statistical import StatisticalVerdict

REPRODUCED, IN_TABLES, STATISTICALLY, NOT_REPRODUCED = (
    "REPRODUCED", "REPRODUCED IN ITS TABLES", "REPRODUCED STATISTICALLY", "NOT REPRODUCED")


@dataclass(frozen=True)
class Facts:
    """What a comparison measured: everything the verdict is decided from."""

    files_differ: int
    """Weight, training, episode, evaluation, verification and table files that differ or are missing."""
    files_missing: int
    """Of those, the files the candidate lacks."""
    tables_differ: bool
    """A table file differs or is missing."""
    data_differ: bool
    """A file the tables are computed from (training, episodes, evaluation, verification) differs or is missing."""
    exact: bool
    """`--exact`: every file must match, on any CPU type."""
    same_cpu: bool | None
    """Both folders made on one CPU type under one numerics pin; None: a folder records no CPU."""
    claims_within_spread: bool | None
    """Every claim within the spread over training seeds, with the reference's verdict; None: not tested."""


@dataclass(frozen=True)
class Tier:
    """One rule of the verdict: its name, the verdict it gives, its condition (in words and as code) and its
    sentence (the verdict line's words after the verdict, from the comparison)."""

    name: str
    verdict: str
    condition: str
    holds: Callable[[Facts], bool]
    says: Callable[[Comparison], str]

    @property
    def reproduced(self) -> bool:
        return self.verdict != NOT_REPRODUCED


# -- the sentences: what each rule says after the verdict, with the counts behind it ------------


def _all_match(c: Comparison) -> str:
    core = c.core_items()
    equal = [i for i in core if i.status == EQUAL]
    inexact = sum(i.tolerance not in ("", "exact") for i in equal)
    older = sum(i.older_format for i in equal)
    how = f"{sum(i.status == IDENTICAL for i in core)} byte-identical"
    if len(equal) - inexact - older:
        how += f", {len(equal) - inexact - older} equal once paths and times are left out"
    if inexact:
        how += f", {inexact} equal within the tolerance"
    if older:
        how += f", {older} equal in what both hold (one side in an older file format)"
    return (f"all {len(core)} weight, training, episode, evaluation, verification and table files match the "
            f"reference ({how})")


def _tables_match(c: Comparison) -> str:
    core, bad = c.core_items(), c.failing_items()
    tables = sum(i.kind == "tables" for i in core)
    return (f"all {tables} table files match the reference{_claims_agree(c)}; {len(bad)} of {len(core)} files "
            f"differ in their numbers ({_kinds(bad)}; first: {_first(bad)}), as floats do on another CPU type")


def _first_difference(c: Comparison, why: str = "") -> str:
    return f"{_beyond(c)}; first: {_first(c.failing_items())}{why}{_claims_agree(c)}"


def _tables_not_from_data(c: Comparison) -> str:
    # A candidate with more seeds or rooms than the reference has other tables from matching files: say so
    # rather than blame its report.
    grown = sum(i.status == EXTRA and i.kind in DATA for i in c.items)
    return _first_difference(c, (
        "; the tables differ although every data file both folders hold matches, and the candidate holds "
        f"{grown} data files the reference does not (more seeds or rooms), which its tables count" if grown
        else "; the tables differ although the files they are computed from match: the candidate's report "
        "was made by other code, or edited"))


def _claims(c: Comparison) -> str:
    assert c.statistical is not None  # the claim rules come after "not-tested"
    return f"{_beyond(c)}; {c.statistical.summary()}"


def _beyond(c: Comparison) -> str:
    bad = c.failing_items()
    return f"{len(bad)} of {len(c.core_items())} files differ from the reference beyond the tolerance ({_kinds(bad)})"


def _kinds(bad: list[Item]) -> str:
    return ", ".join(f"{k} {sum(i.kind == k for i in bad)}" for k in KINDS if any(i.kind == k for i in bad))


def _first(bad: list[Item]) -> str:
    first = bad[0]
    return first.file + (f" {first.differences[0]}" if first.differences else f" ({first.status})")


def _claims_agree(c: Comparison) -> str:
    if not c.claims:
        return ""
    agree = sum(a == b for a, b in c.claims.values())
    return f"; claims: {agree} of {len(c.claims)} verdicts as in the reference"


# -- the rules, in order: the first that holds decides -------------------------------------------

FILE_TIERS = (
    Tier("all-files-match", REPRODUCED,
         "no weight, training, episode, evaluation, verification or table file differs or is missing",
         lambda f: f.files_differ == 0, _all_match),
    Tier("tables-not-from-data", NOT_REPRODUCED,
         "a table differs although every file it is computed from matches: other code made the candidate's "
         "report, or an edit, or the candidate holds more seeds or rooms",
         lambda f: f.tables_differ and not f.data_differ, _tables_not_from_data),
    Tier("file-missing", NOT_REPRODUCED, "a file of the reference is missing from the candidate",
         lambda f: f.files_missing > 0, _first_difference),
    Tier("exact", NOT_REPRODUCED, "`--exact` asks for every file, and one differs",
         lambda f: f.exact, _first_difference),
    Tier("same-cpu", NOT_REPRODUCED,
         "both folders were made on one CPU type under one numerics pin, where the same seeds give the same "
         "bits, and a file differs",
         lambda f: f.same_cpu is True, _first_difference),
    Tier("tables-match", IN_TABLES,
         "on another CPU type or pin (or a CPU not recorded) every table matches; other files differ in their "
         "numbers",
         lambda f: not f.tables_differ, _tables_match),
)
"""Decided by the files alone. Where none holds, the tables and the data they are computed from differ on
another CPU type: the trainings diverged, and the claims' statistical test decides."""

CLAIM_TIERS = (
    Tier("not-tested", NOT_REPRODUCED,
         "the tables and their data differ, and the statistical test was not made (`artifact compare` always "
         "makes it)",
         lambda f: f.claims_within_spread is None, _first_difference),
    Tier("claims-within-spread", STATISTICALLY,
         "every claim's effect lies within the spread over training seeds, with the reference's verdict",
         lambda f: f.claims_within_spread is True, _claims),
    Tier("claims-fail", NOT_REPRODUCED,
         "otherwise: a claim lies beyond the spread or changes its verdict, or the test could not be made",
         lambda f: True, _claims),
)

TIERS = FILE_TIERS + CLAIM_TIERS


def decide(facts: Facts) -> Tier:
    """The first rule of TIERS whose condition holds (the last always does)."""
    return next(t for t in TIERS if t.holds(facts))


@dataclass
class Comparison:
    """Every file of a reference folder set beside a candidate folder."""

    reference: str
    candidate: str
    profile: str
    tolerance: Tolerance
    items: list[Item]
    machines: dict[str, Any] = field(default_factory=dict)
    """The two manifests' `machine` records, {"reference": ..., "candidate": ...}."""
    claims: dict[str, list[str | None]] = field(default_factory=dict)
    """Claim id -> [the reference's verdict, the candidate's], from each folder's tables/claims.json."""
    exact: bool = False
    """Require every file to match (also on another CPU type)."""
    statistical: StatisticalVerdict | None = None
    """The claims tested against the spread over training seeds, where `needs_statistics`."""

    def core_items(self) -> list[Item]:
        """The files of both folders that decide: weights, training, episodes, evaluation, verification, tables."""
        return [i for i in self.items if i.status != EXTRA and i.kind not in INFORMATIONAL]

    def failing_items(self) -> list[Item]:
        """The files that differ beyond the tolerance or are missing (figures and the report never fail)."""
        return [i for i in self.items if i.fatal]

    @property
    def facts(self) -> Facts:
        bad = self.failing_items()
        return Facts(files_differ=len(bad), files_missing=sum(i.status == MISSING for i in bad),
                     tables_differ=any(i.kind == "tables" for i in bad), data_differ=any(i.kind in DATA for i in bad),
                     exact=self.exact, same_cpu=self.same_cpu,
                     claims_within_spread=None if self.statistical is None else self.statistical.ok)

    @property
    def tier(self) -> Tier:
        """The rule that decides this comparison's verdict."""
        return decide(self.facts)

    @property
    def ok(self) -> bool:
        """Reproduced: REPRODUCED, REPRODUCED IN ITS TABLES or REPRODUCED STATISTICALLY."""
        return self.tier.reproduced

    @property
    def needs_statistics(self) -> bool:
        """The files do not decide: the claims' statistical test does (compare_folders then runs it)."""
        return self.tier in CLAIM_TIERS

    @property
    def identical(self) -> bool:
        """Every weight, training, episode, evaluation, verification and table file matches."""
        return self.facts.files_differ == 0

    @property
    def tables_match(self) -> bool:
        """Every table matches and no file is missing: the results agree whatever the files' float noise."""
        return not (self.facts.tables_differ or self.facts.files_missing)

    @property
    def same_cpu(self) -> bool | None:
        """Whether both folders were made on one CPU type (model and vector features) under one float-kernel pin
        (safenav_artifact.numerics; a folder made before the pin records none); None: a CPU not recorded."""
        records = [self.machines.get(k) or {} for k in ("reference", "candidate")]
        cpus = [r.get("cpu") for r in records]
        if None in cpus:
            return None
        return same_cpu_type(cpus[0], cpus[1]) and _pin(records[0]) == _pin(records[1])

    def counts(self) -> dict[str, dict[str, int]]:
        out = {k: dict.fromkeys(STATUSES, 0) for k in KINDS}
        for i in self.items:
            out[i.kind][i.status] += 1
        return {k: v for k, v in out.items() if any(v.values())}

    def machines_line(self) -> str:
        """Where each folder was made, and what that means for bit-identity."""
        def cpu(key: str) -> str:
            record = self.machines.get(key) or {}
            where = cpu_name(record.get("cpu"))
            pin = _pin(record)[0]
            return f"{where}, {'numerics pin ' + pin if pin else 'no numerics pin'}"

        ref, cand = cpu("reference"), cpu("candidate")
        if self.same_cpu:
            return f"machines: both made on {ref}: bit-identical files are expected"
        return (f"machines: the reference was made on {ref}, the candidate on {cand}; weights and episodes are "
                "bit-identical only on one CPU type under one numerics pin (PhysX's contacts round by CPU design)")

    def verdict(self) -> str:
        """One line: the deciding rule's verdict and sentence, then how the figures and the report compare."""
        tier = self.tier
        return f"verdict: {tier.verdict}: {tier.says(self)}{self._informational()}"

    def _informational(self) -> str:
        # Figures' bytes depend on the renderer and the report holds step times: reported, never deciding.
        info = [i for i in self.items if i.status != EXTRA and i.kind in INFORMATIONAL]
        bad = [i for i in info if i.status not in (IDENTICAL, EQUAL)]
        if bad:
            return f"; figures and report: {len(bad)} of {len(info)} differ (reported, not counted)"
        return f"; figures and report: {len(info)} of {len(info)} match" if info else ""

    def as_dict(self) -> dict[str, Any]:
        return {"reference": self.reference, "candidate": self.candidate, "profile": self.profile,
                "tolerance": {**asdict(self.tolerance), "rule": self.tolerance.describe()},
                "reproduced": self.ok, "identical": self.identical, "tables_match": self.tables_match,
                "same_cpu": self.same_cpu, "exact": self.exact, "machines": self.machines, "claims": self.claims,
                "facts": asdict(self.facts), "tier": self.tier.name,
                "verdict": self.verdict(), "counts": self.counts(),
                "statistical": json_safe(self.statistical.as_dict()) if self.statistical else None,
                "items": [json_safe(asdict(i)) for i in self.items]}


# -- text -------------------------------------------------------------------------


def format_comparison(cmp: Comparison, listed: int = 10) -> str:
    """The per-kind summary, the files that are not byte-identical (up to `listed` a kind) and the verdict."""
    counts = cmp.counts()
    lines = [f"reference {cmp.reference}, candidate {cmp.candidate} (profile {cmp.profile}); "
             f"numbers equal when {cmp.tolerance.describe()}", "",
             f"{'kind':<13}{'files':>6}" + "".join(f"{s:>16}" for s in STATUSES)]
    for kind, n in counts.items():
        tag = "  (reported, not counted)" if kind in INFORMATIONAL else ""
        lines.append(f"{kind:<13}{sum(n.values()):>6}" + "".join(f"{n[s]:>16}" for s in STATUSES) + tag)
    shown = [i for i in cmp.items if i.status != IDENTICAL]
    if shown:
        lines.append("")
    for kind in KINDS:
        of_kind = [i for i in shown if i.kind == kind]
        of_kind.sort(key=lambda i: (not i.fatal, i.status == EQUAL))  # failures first
        for i in of_kind[:listed]:
            lines.extend(_item_lines(i))
        if len(of_kind) > listed:
            lines.append(f"  ... and {len(of_kind) - listed} more {kind} file(s) not byte-identical (--all lists them)")
    if cmp.statistical is not None:
        lines += ["", *cmp.statistical.lines()]
    lines += ["", cmp.machines_line(), cmp.verdict()]
    return "\n".join(lines)


def _item_lines(i: Item, per_item: int = 5) -> Iterable[str]:
    how = f" ({i.tolerance})" if i.status == EQUAL and i.tolerance else ""
    yield f"  {i.status:<10} {i.file}{how}" + (f": {i.note}" if i.note else "")
    for d in i.differences[:per_item]:
        yield f"      {d}"
    if i.n_differences > min(per_item, len(i.differences)):
        yield f"      ... {i.n_differences - min(per_item, len(i.differences))} more"


def _pin(machine: dict[str, Any]) -> tuple[str | None, tuple]:
    """A manifest's float-kernel pin: its name and variables (None, () for a folder made without one)."""
    numerics = machine.get("numerics") or {}
    return numerics.get("pin"), tuple(sorted((numerics.get("env") or {}).items()))
