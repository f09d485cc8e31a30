"""The verdict of `artifact compare`: from the files' comparisons (compare_files.py) to one line.

- REPRODUCED: every weight, training, episode, evaluation, verification and table file matches
  (byte-identical, or equal once paths and times are left out, numbers within the tolerance).
- REPRODUCED IN ITS TABLES: the folders were made on different CPU types (or the reference records
  none), so floats round differently, but every table matches; the differing files are listed.
- REPRODUCED STATISTICALLY: on another CPU type (or an unrecorded one) the tables differ too (the
  trainings diverged), nothing is missing, and every claim's effect lies within the spread over
  training seeds with the reference's verdict (statistical.py).
- NOT REPRODUCED (exit 1) otherwise: a file is missing, a claim fails the statistical test or changes
  its verdict, the tables differ although the data they are computed from match, anything differs
  on the reference's CPU type (the same seeds give the same bits there), or, with `exact`, any file
  differs.
"""

from __future__ import annotations

from collections.abc import Iterable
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

    @property
    def identical(self) -> bool:
        """Every weight, training, episode, evaluation, verification and table file matches."""
        return not any(i.fatal for i in self.items)

    @property
    def tables_match(self) -> bool:
        """Every table matches and no file is missing: the results agree whatever the files' float noise."""
        return not any(i.fatal and (i.kind == "tables" or i.status == MISSING) for i in self.items)

    @property
    def same_cpu(self) -> bool | None:
        """Whether both folders were made on one CPU type (model and vector features) under one float-kernel pin
        (safenav_artifact.numerics; a folder made before the pin records none); None: a CPU not recorded."""
        records = [self.machines.get(k) or {} for k in ("reference", "candidate")]
        cpus = [r.get("cpu") for r in records]
        if None in cpus:
            return None
        return same_cpu_type(cpus[0], cpus[1]) and _pin(records[0]) == _pin(records[1])

    @property
    def in_tables(self) -> bool:
        """Not every file matches, but every table does, on another CPU type (float rounding differs)."""
        return not self.identical and not self.exact and self.tables_match and self.same_cpu is not True

    @property
    def missing(self) -> bool:
        return any(i.fatal and i.status == MISSING for i in self.items)

    @property
    def report_mismatch(self) -> bool:
        """The tables differ although every file they are computed from matches: other code made them, or an edit."""
        return not self.tables_match and not any(i.fatal for i in self.items if i.kind in DATA)

    @property
    def needs_statistics(self) -> bool:
        """On another CPU type (or an unrecorded one) the tables differ, no file is missing and their data differ:
        whether the candidate reproduces the reference within the spread over training seeds decides. On one
        CPU type the same seeds give the same bits, so there any difference is one."""
        return not (self.identical or self.in_tables or self.exact or self.missing or self.report_mismatch
                    or self.same_cpu is True)

    @property
    def ok(self) -> bool:
        """Reproduced: every file matches; or, unless `exact`, every table on another CPU type; or the
        statistical verdict passes."""
        return (self.identical or self.in_tables
                or (self.needs_statistics and self.statistical is not None and self.statistical.ok))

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

    def _claims_s(self) -> str:
        if not self.claims:
            return ""
        agree = sum(a == b for a, b in self.claims.values())
        return f"; claims: {agree} of {len(self.claims)} verdicts as in the reference"

    def verdict(self) -> str:
        """One line: reproduced or not, with the counts behind it."""
        compared = [i for i in self.items if i.status != EXTRA]
        core = [i for i in compared if i.kind not in INFORMATIONAL]
        info = [i for i in compared if i.kind in INFORMATIONAL]
        info_bad = [i for i in info if i.status not in (IDENTICAL, EQUAL)]
        info_s = (f"; figures and report: {len(info_bad)} of {len(info)} differ (reported, not counted)"
                  if info_bad else f"; figures and report: {len(info)} of {len(info)} match" if info else "")
        if self.identical:
            ident = sum(i.status == IDENTICAL for i in core)
            equal = [i for i in core if i.status == EQUAL]
            inexact = sum(i.tolerance not in ("", "exact") for i in equal)
            older = sum(i.older_format for i in equal)
            how = f"{ident} byte-identical"
            if len(equal) - inexact - older:
                how += f", {len(equal) - inexact - older} equal once paths and times are left out"
            if inexact:
                how += f", {inexact} equal within the tolerance"
            if older:
                how += f", {older} equal in what both hold (one side in an older file format)"
            return (f"verdict: REPRODUCED: all {len(core)} weight, training, episode, evaluation, verification "
                    f"and table files match the reference ({how}){info_s}")
        bad = [i for i in core if i.fatal]
        kinds = ", ".join(f"{k} {sum(i.kind == k for i in bad)}" for k in KINDS if any(i.kind == k for i in bad))
        first = bad[0]
        where = f" {first.differences[0]}" if first.differences else f" ({first.status})"
        if self.in_tables:
            tables = sum(i.kind == "tables" for i in core)
            return (f"verdict: REPRODUCED IN ITS TABLES: all {tables} table files match the reference{self._claims_s()}"
                    f"; {len(bad)} of {len(core)} files differ in their numbers ({kinds}; first: {first.file}{where}), "
                    f"as floats do on another CPU type{info_s}")
        differ = f"{len(bad)} of {len(core)} files differ from the reference beyond the tolerance ({kinds})"
        if self.needs_statistics and self.statistical is not None:
            if self.statistical.ok:
                return f"verdict: REPRODUCED STATISTICALLY: {differ}; {self.statistical.summary()}{info_s}"
            return f"verdict: NOT REPRODUCED: {differ}; {self.statistical.summary()}{info_s}"
        grown = sum(i.status == EXTRA and i.kind in DATA for i in self.items) if self.report_mismatch else 0
        why = ("; the tables differ although every data file both folders hold matches, and the candidate holds "
               f"{grown} data files the reference does not (more seeds or rooms), which its tables count" if grown
               else "; the tables differ although the files they are computed from match: the candidate's report "
               "was made by other code, or edited" if self.report_mismatch else "")
        return (f"verdict: NOT REPRODUCED: {differ}; first: {first.file}{where}{why}{self._claims_s()}{info_s}")

    def as_dict(self) -> dict[str, Any]:
        return {"reference": self.reference, "candidate": self.candidate, "profile": self.profile,
                "tolerance": {**asdict(self.tolerance), "rule": self.tolerance.describe()},
                "reproduced": self.ok, "identical": self.identical, "tables_match": self.tables_match,
                "same_cpu": self.same_cpu, "exact": self.exact, "machines": self.machines, "claims": self.claims,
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
