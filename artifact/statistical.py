"""The statistical verdict of `artifact compare`: does a candidate reproduce the reference within run-to-run noise?

Where trainings diverge (float rounding on another CPU type grows over millions of steps into other
runs), the candidate's numbers differ from the reference's, and the question becomes whether they
differ by more than training seeds do. The rule, for each claim of the reference (C0..C5 of the
trained runs, C2 and C3 of the authors' released networks where the folder holds them):

- the difference between the two folders' effects (candidate minus reference) is tested against the
  spread over training seeds: Welch's t test over the per-seed values of both folders, the claim's own
  contrast in each (every method of each folder with its own variance, Welch-Satterthwaite degrees of
  freedom; the same method as the claims' intervals, statistics.py), two-sided. For networks compared
  over episodes (the authors' networks, or one training seed per method) it is the same test over the
  per-episode differences;
- the family-wise level is LEVEL (5 %) over all the claims' tests, Bonferroni: each of the k tests
  (one per part; C4 and C5 have two) is passed when p >= LEVEL / k, so a faithful rerun fails with a
  chance of at most 5 %;
- the claim's verdict (confirmed, refuted, inconclusive) must be the reference's.

Every claim passes: REPRODUCED STATISTICALLY; otherwise NOT REPRODUCED, naming the claims that fail.
A claim whose per-seed values are the same in both folders passes; one that differs but cannot be
tested fails (one training seed per method: no spread over seeds), except C0 where a run never
passes 80 %: its verdict alone is compared. The claims are the registered ones (report/claims.py).
The same test is run for every table cell (Table 1's gains and those of every other registered gain
table, report/tables.py; Table 2's box and realizable rates, per seed the mean over the verified
models), reported as standardised differences t = difference / standard error with the worst named;
cells beyond LEVEL / (number of cells) are named beside the verdict, the claims decide it.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

LEVEL = 0.05
"""Family-wise level of the claims' tests (and, separately, of the cells' tests), Bonferroni."""


@dataclass
class Check:
    """One test of a claim's part or of a table cell between the two folders."""

    name: str
    """The claim ("C2", "C2, the authors' networks") or the cell ("Table 1, ToL, envTest1")."""
    part: str
    """What is compared, with its unit."""
    reference: float
    candidate: float
    se: float
    """Standard error of the difference (nan: not testable)."""
    df: float
    t: float
    """Standardised difference: (candidate - reference) / se."""
    p: float
    """Two-sided p-value."""
    alpha: float = math.nan
    """The level this test is held to (LEVEL / the number of tests)."""
    over: str = "seeds"
    verdicts: list[str | None] | None = None
    """For a claim: [the reference's verdict, the candidate's]."""
    note: str = ""

    @property
    def testable(self) -> bool:
        return not math.isnan(self.p)

    @property
    def within(self) -> bool:
        """The difference lies within the spread over seeds (or episodes) at the test's level."""
        return self.testable and self.p >= self.alpha

    @property
    def same_verdict(self) -> bool:
        return self.verdicts is None or self.verdicts[0] == self.verdicts[1]

    @property
    def passed(self) -> bool:
        if not self.testable:
            return self.note.startswith(VERDICT_ONLY) and self.same_verdict
        return self.within and self.same_verdict

    def describe(self) -> str:
        values = f"{self.part}: {_num(self.reference)} (reference) vs {_num(self.candidate)} (candidate)"
        if not self.testable:
            test = self.note
        else:
            test = (f"t = {self.t:+.2f}, p = {self.p:.2g} {'>=' if self.within else '<'} {self.alpha:.2g}"
                    + (" (over episodes)" if self.over == "episodes" else ""))
        verdict = ""
        if self.verdicts is not None:
            a, b = self.verdicts
            verdict = f"; verdict {a}" + (" as in the reference" if a == b else f" (reference) vs {b} (candidate)")
        return f"{values}, {test}{verdict}"


VERDICT_ONLY = "not testable over seeds (a run never passes the threshold): its verdict is compared"


def _num(x: float) -> str:
    return "-" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.2f}"


@dataclass
class StatisticalVerdict:
    """Every claim's and cell's test between a reference and a candidate folder."""

    claims: list[Check]
    cells: list[Check] = field(default_factory=list)
    level: float = LEVEL
    error: str = ""
    """Why the comparison could not be made (then nothing passes)."""

    @property
    def failing(self) -> list[str]:
        """The claims that fail, in order."""
        return list(dict.fromkeys(c.name for c in self.claims if not c.passed))

    @property
    def ok(self) -> bool:
        return not self.error and bool(self.claims) and not self.failing

    @property
    def cells_beyond(self) -> list[Check]:
        return [c for c in self.cells if c.testable and not c.within]

    def worst_cell(self) -> Check | None:
        tested = [c for c in self.cells if c.testable]
        return max(tested, key=lambda c: abs(c.t)) if tested else None

    def rule(self) -> str:
        k = len([c for c in self.claims if c.testable])
        return (f"Welch's t over the per-seed values of both folders, two-sided, family-wise level "
                f"{100 * self.level:.0f} % (Bonferroni: each of the {k} claim tests at {self.level / max(k, 1):.2g}, "
                f"each of the {len(self.cells)} cells at {self.level / max(len(self.cells), 1):.2g}); a claim also "
                "needs the reference's verdict")

    def lines(self) -> list[str]:
        """The tests, one line each, for `format_comparison`."""
        if self.error:
            return [f"statistical comparison: not made: {self.error}"]
        out = [f"statistical comparison ({self.rule()}):"]
        out += [f"  {'pass' if c.passed else 'FAIL'}  {c.name}: {c.describe()}" for c in self.claims]
        worst = self.worst_cell()
        beyond = self.cells_beyond
        from .report.tables import gain_metrics

        tables = ", ".join([*(f"{g.label} gains" for g in gain_metrics()), "Table 2 rates"])
        out.append(f"  cells: {len(self.cells)} ({tables}), {len(beyond)} beyond the seed spread"
                   + (f"; largest |t|: {worst.name}, {worst.describe()}" if worst else ""))
        out += [f"    beyond: {c.name}, {c.describe()}" for c in beyond[:10]]
        return out

    def summary(self) -> str:
        """The verdict's words: why it passes, or which claims and cells fail, with both values."""
        if self.error:
            return f"the statistical comparison could not be made ({self.error})"
        beyond = self.cells_beyond
        cells = ""
        if beyond:
            cells = (f"; {len(beyond)} of {len(self.cells)} table cells beyond the seed spread: "
                     + "; ".join(f"{c.name} {_num(c.reference)} vs {_num(c.candidate)}" for c in beyond[:5])
                     + (" ..." if len(beyond) > 5 else ""))
        if self.ok:
            tested = [c for c in self.claims if c.testable]
            worst = max(tested, key=lambda c: abs(c.t)) if tested else None
            return (f"every claim's effect ({len(self.failing) or len(set(c.name for c in self.claims))} claims) "
                    f"lies within the spread over training seeds at the family-wise {100 * self.level:.0f} % level "
                    "and has the reference's verdict"
                    + (f" (largest |t|: {worst.name}, t = {worst.t:+.2f})" if worst else "") + cells)
        parts = []
        for name in self.failing:
            bad = [c for c in self.claims if c.name == name and not c.passed]
            parts.append(f"{name} (" + "; ".join(c.describe() for c in bad) + ")")
        return "claims beyond the spread over training seeds or with another verdict: " + ", ".join(parts) + cells

    def as_dict(self) -> dict[str, Any]:
        def one(c: Check) -> dict[str, Any]:
            return {**asdict(c), "passed": c.passed, "within": c.within}

        return {"level": self.level, "rule": self.rule(), "ok": self.ok, "error": self.error,
                "failing": self.failing, "claims": [one(c) for c in self.claims], "cells": [one(c) for c in self.cells]}


# -- the tests ----------------------------------------------------------------------------


def compare_statistically(reference: Path, candidate: Path, ref_profile: dict[str, Any],
                          cand_profile: dict[str, Any]) -> StatisticalVerdict:
    """The statistical verdict between two results folders (each read with its own profile)."""
    from safenav_recipes.errors import InputError

    from .report.claims import claim_samples, measure_claims
    from .report.data import load_folder
    from .report.reference_policies import reference_samples

    try:
        ref, cand = load_folder(Path(reference), ref_profile), load_folder(Path(candidate), cand_profile)
        samples = [claim_samples(ref), claim_samples(cand)]
        verdicts = [{c["id"]: c["verdict"] for c in measure_claims(r, settle=False, samples=s)}
                    for r, s in zip((ref, cand), samples, strict=True)]
        networks = [reference_samples(r.out, r.unseen, list(r.reference)) if r.reference else {} for r in (ref, cand)]
        stale = [x for r, role in ((ref, "reference"), (cand, "candidate")) for x in _tables_not_from_data(r, role)]
    except (InputError, OSError, KeyError, ValueError) as e:
        return StatisticalVerdict([], error=f"{type(e).__name__}: {e}")
    if stale:
        return StatisticalVerdict([], error="; ".join(stale))
    claims: list[Check] = []
    for cid, verdict in verdicts[0].items():
        claims += _claim_checks(cid, samples[0].get(cid), samples[1].get(cid), [verdict, verdicts[1].get(cid)],
                                cid in verdicts[1])
    for cid, s in networks[0].items():
        other = networks[1].get(cid)
        verdict = [s.decide([(iv.low, iv.high) for iv in s.intervals()]),
                   other.decide([(iv.low, iv.high) for iv in other.intervals()]) if other else None]
        claims += _claim_checks(f"{cid}, the authors' networks", s, other, verdict, other is not None)
    _hold(claims)
    cells = _cells(ref, cand)
    _hold(cells)
    return StatisticalVerdict(claims, cells)


def _tables_not_from_data(res, role: str) -> list[str]:
    """Where a folder's gain tables (Table 1, ...) or Table 2 (CSV) are not what its own evaluation and verification
    files give."""
    import csv
    import dataclasses
    import tempfile

    from .report.tables import gain_metrics, gain_table, table2

    out = []
    with tempfile.TemporaryDirectory() as tmp:
        fresh = dataclasses.replace(res, out=Path(tmp))
        for metric in gain_metrics():
            gain_table(fresh, metric)
        table2(fresh)
        for name in [*(f"{g.file}.csv" for g in gain_metrics()), "table2_violation_rate.csv"]:
            want = list(csv.reader((Path(tmp) / "tables" / name).read_text().splitlines()))
            path = res.out / "tables" / name
            have = list(csv.reader(path.read_text().splitlines())) if path.exists() else []
            bad = next((i for i, (a, b) in enumerate(zip(want, have, strict=False)) if a != b),
                       None if len(want) == len(have) else min(len(want), len(have)))
            if bad is not None:
                row = have[bad] if bad < len(have) else ["(no row)"]
                out.append(f"the {role}'s tables/{name} is not what its own data give (row {bad + 1}: "
                           f"{', '.join(row)}; from the data: {', '.join(want[bad]) if bad < len(want) else '(no row)'})")
    return out


def _hold(checks: list[Check]) -> None:
    """Bonferroni: every testable check at LEVEL / their number."""
    k = sum(c.testable for c in checks)
    for c in checks:
        c.alpha = LEVEL / max(k, 1)


def _claim_checks(name: str, ref, cand, verdicts: list[str | None], present: bool) -> list[Check]:
    """One check per part of a claim: candidate minus reference, over the per-seed values of both."""
    from .report.statistics import contrast

    if not present:
        return [Check(name, "the claim", math.nan, math.nan, math.nan, math.nan, math.nan, math.nan,
                      verdicts=verdicts, note="not measured in the candidate")]
    if ref is None or cand is None:  # C0 with a run that never passes: no per-seed values to test
        return [Check(name, "the claim", math.nan, math.nan, math.nan, math.nan, math.nan, math.nan,
                      verdicts=verdicts, note=VERDICT_ONLY)]
    out = []
    for i, part in enumerate(ref.parts):
        label = ref.labels[i] if i < len(ref.labels) else f"part {i + 1}"
        a = contrast([ref.groups[k] for k in part], list(part.values())).effect
        if set(part) - set(cand.groups):
            out.append(Check(name, label, a, math.nan, math.nan, math.nan, math.nan, math.nan, verdicts=verdicts,
                             note="the candidate lacks its methods"))
            continue
        b = contrast([cand.groups[k] for k in part], list(part.values())).effect
        out.append(_test(name, label, [ref.groups[k] for k in part], [cand.groups[k] for k in part],
                         list(part.values()), a, b, ref.over, verdicts))
    return out


def _test(name: str, label: str, ref_groups: list[np.ndarray], cand_groups: list[np.ndarray],
          weights: list[float], a: float, b: float, over: str, verdicts: list[str | None] | None = None) -> Check:
    from .report.statistics import contrast_test

    if all(np.array_equal(x, y) for x, y in zip(ref_groups, cand_groups, strict=True)):
        return Check(name, label, a, b, 0.0, math.inf, 0.0, 1.0, over=over, verdicts=verdicts,
                     note="the same values in both folders")
    if any(len(g) < 2 for g in [*ref_groups, *cand_groups]):
        note = ("one training seed per method: no spread over seeds to test a difference against"
                if over == "seeds" else "fewer than two episodes")
        return Check(name, label, a, b, math.nan, math.nan, math.nan, math.nan, over=over, verdicts=verdicts,
                     note=note)
    t = contrast_test([*cand_groups, *ref_groups], [*weights, *(-w for w in weights)])
    return Check(name, label, a, b, t.se, t.df, t.t, t.p, over=over, verdicts=verdicts)


def _cells(ref, cand) -> list[Check]:
    """The gain tables' gains (Table 1, ...) and Table 2's rates of the trained runs both folders hold, each tested
    like a claim."""
    from .paper_numbers import method_name
    from .report.tables import gain_metrics

    out = []
    both = [m for m in ref.methods if m in cand.methods]
    rooms = [r for r in ref.rooms if r in cand.rooms]
    if "e2e" in both:
        for metric in gain_metrics():
            for m in [m for m in both if m != "e2e"]:
                for room in [*rooms, "average"]:
                    groups = [[_per_seed(res, metric, x, room, rooms) for x in ("e2e", m)] for res in (ref, cand)]
                    a, b = (float(g[0].mean() - g[1].mean()) for g in groups)
                    out.append(_test(f"{metric.label}, {method_name(m)}, {room}", f"gain over E2E ({metric.unit})",
                                     *groups, [1.0, -1.0], a, b, "seeds"))
    props = [p for p in ref.properties if p in cand.properties]
    for m in both:
        for p in props:
            for key, label in (("estimate", "box estimate (%)"), ("realizable", "realizable rate (%)")):
                groups = [_rates(res, m, p, key) for res in (ref, cand)]
                if any(g is None for g in groups):
                    continue
                out.append(_test(f"Table 2, {method_name(m)}, {p}", label, [groups[0]], [groups[1]], [1.0],
                                 float(groups[0].mean()), float(groups[1].mean()), "seeds"))
    return out


def _per_seed(res, metric, method: str, room: str, rooms: list[str]) -> np.ndarray:
    """Per seed: a gain table's number in its unit (Table 1's: the collision rate, %) in `room`, or its mean over
    `rooms` for "average"."""
    if room == "average":
        return metric.scale * np.mean([res.per_seed(metric.key, method, r) for r in rooms], axis=0)
    return metric.scale * res.per_seed(metric.key, method, room)


def _rates(res, method: str, prop: str, key: str) -> np.ndarray | None:
    """Per verified seed (the profile's verify_seeds): the mean over the verified models of the property's box
    estimate or realizable rate (%)."""
    per_seed = []
    for run in res.verified_runs(method):
        rows = [r for r in res.verify[run] if r["property"] == prop]
        if key == "estimate":
            values = [r["estimate"] for r in rows]
        else:
            values = [(r.get("realizable") or {}).get("rate") for r in rows]
        if not values or any(v is None for v in values):
            return None
        per_seed.append(100 * float(np.mean(values)))
    return np.array(per_seed)
