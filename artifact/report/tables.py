"""Tables 1 and 2 of the paper, recomputed, written as CSV, Markdown and LaTeX (booktabs).

Table 1 is one entry of a registry of gain tables: a `GainMetric` names the per-room number of the
evaluation summaries (Table 1's: the collision rate), its table's file, its words and unit, and the
paper's values where the paper has them. Each registered metric gets its table, written like Table 1
(per method and room, E2E's value minus the method's, the authors' networks as rows of their own),
its section of REPORT.md and its cells in `artifact compare`. A new one is one more
`register_gain(GainMetric(...))` (here, or in a module imported before the report is written);
`drop_gain(key)` takes it out again (docs/extending.md, "A Table 1 metric").
"""

from __future__ import annotations

import csv
import io
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from safenav_recipes.atomic import write_text

from ..layout import ResultsDir
from ..paper_numbers import TABLE2, TABLE2_NETWORKS, method_name, paper_table1, paper_table2
from .data import FolderResults

UNIT_WORDS = {"pp": "percentage points (pp)"}
"""A unit as a caption spells it out (one not listed is shown as it is)."""


@dataclass(frozen=True)
class GainMetric:
    """One gain-over-E2E table: per method and test room, E2E's value of an evaluation number minus the method's."""

    key: str
    """The per-room number of the evaluation summaries it is the gain of (eval/<run>/summary.json's rows:
    "collision_rate", "timeout_rate", ...)."""
    file: str
    """Its table's file name, without suffix: tables/<file>.csv, .md and .tex."""
    label: str
    """How REPORT.md, its caption and `artifact compare` name it ("Table 1")."""
    quantity: str
    """The number in words ("collision rate": "E2E's collision rate minus the method's")."""
    fewer: str
    """What a positive gain means ("fewer collisions")."""
    unit: str = "pp"
    """The gain's unit (UNIT_WORDS spells it out)."""
    scale: float = 100.0
    """From the summaries' number to the unit (a rate in [0, 1] to percentage points: 100)."""
    paper: Callable[[str, str], float | None] | None = None
    """The paper's gain of a method in a room ("average": its total average; None where it has none); None: the
    paper has no such table, and no brackets are shown."""
    claims_read: bool = False
    """The claims read this number (in the unseen rooms only, which the caption says)."""

    @property
    def title(self) -> str:
        """"Table 1: collision-rate gain over E2E": REPORT.md's heading and the caption's start."""
        return f"{self.label}: {self.quantity.replace(' ', '-')} gain over E2E"


_GAINS: dict[str, GainMetric] = {}


def register_gain(metric: GainMetric) -> GainMetric:
    """Add a gain table after those registered before it; a key or file registered already is an error."""
    if metric.key in _GAINS or metric.file in {g.file for g in _GAINS.values()}:
        raise ValueError(f"a gain table of {metric.key} or in {metric.file} is registered already")
    _GAINS[metric.key] = metric
    return metric


def drop_gain(key: str) -> None:
    """Take a registered gain table out again (a test's own, once the test is done)."""
    del _GAINS[key]


def gain_metrics() -> tuple[GainMetric, ...]:
    """Every gain table, in the order of registration (Table 1 first)."""
    return tuple(_GAINS.values())


COLLISION_GAIN = register_gain(GainMetric("collision_rate", "table1_collision_gain", "Table 1", "collision rate",
                                          "fewer collisions", paper=paper_table1, claims_read=True))
"""The paper's Table 1: the collision-rate gain over E2E."""


def gain_caption(res: FolderResults, metric: GainMetric) -> str:
    """The caption of `metric`'s table: what a gain is, over which seeds and rooms (Table 1's as the paper's)."""
    n = len(res.profile["train_seeds"])
    seeds = f"averaged over the {n} training seeds" if n > 1 else "for the one training seed of each method"
    seen = [r for r in res.rooms if r not in res.unseen]
    unit = UNIT_WORDS.get(metric.unit, metric.unit)
    text = (f"{metric.title} in {unit}: E2E's {metric.quantity} minus the method's, {seeds}; positive = "
            f"{metric.fewer} than E2E.")
    # "Tot avg gain" averages every room, the seen ones too, as the paper's Table 1 does.
    also = f", {', '.join(seen)} included" if seen else ""
    if metric.paper is not None:
        methods = [m for m in [*res.methods, *res.reference] if m != "e2e"]
        dash = any(metric.paper(m, r) is None for m in methods for r in [*res.rooms, "average"])
        text += (" The paper's value in brackets" + (" (\"-\": the paper has none)" if dash else "") + ".")
        also += ("," if seen else "") + " as the paper's table does"
    text += f" \"Tot avg gain\" averages all {len(res.rooms)} rooms{also}"
    return text + (f"; the claims use the {len(res.unseen)} unseen rooms only." if metric.claims_read else ".")


TABLE2_CAPTION = ("Table 2: violation rate (%), mean ± standard deviation over the best models x training seeds "
                  "(n networks per cell): the statistical estimate over the property's input box (the paper's "
                  "measure, with the paper's ProVe value beside it), the rate over states the robot can meet in "
                  "the test rooms, and the share (%) of those states on whose L-infinity ball of radius 0.01 "
                  "(15 cm of range) the property is proven.")


def write_table(folder: Path, name: str, header: list[str], rows: list[list[str]], caption: str) -> None:
    """One table as name.csv, name.md (caption, blank line, table) and name.tex."""
    buf = io.StringIO()
    csv.writer(buf, lineterminator="\n").writerows([header, *rows])
    write_text(folder / f"{name}.csv", buf.getvalue())
    md = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    md += ["| " + " | ".join(r) + " |" for r in rows]
    write_text(folder / f"{name}.md", f"{caption}\n\n" + "\n".join(md) + "\n")
    esc = [[c.replace("%", r"\%").replace("±", r"$\pm$").replace("_", r"\_") for c in r] for r in [header, *rows]]
    tex = [r"\begin{table}[h]", r"\centering", r"\begin{tabular}{l" + "c" * (len(header) - 1) + "}", r"\toprule",
           " & ".join(esc[0]) + r" \\", r"\midrule", *[" & ".join(r) + r" \\" for r in esc[1:]], r"\bottomrule",
           r"\end{tabular}", rf"\caption{{{caption.replace('%', chr(92) + '%')}}}", r"\end{table}"]
    write_text(folder / f"{name}.tex", "\n".join(tex) + "\n")


def _paper(value: float | None, spec: str = ".1f") -> str:
    """The paper's number, or "-" where the paper has none (a method, room or property of its own)."""
    return "-" if value is None else format(value, spec)


def paper_order(methods: list[str]) -> list[str]:
    """`methods` in the paper's Table 2 order (ToL, E2E, FT), any other method after them in its own order."""
    return [m for m in TABLE2 if m in methods] + [m for m in methods if m not in TABLE2]


def gain_table(res: FolderResults, metric: GainMetric) -> dict[str, dict[str, float]]:
    """`metric`'s gain (its unit) per method (not E2E) and room, plus "average" over all rooms; writes the table."""
    gains: dict[str, dict[str, float]] = {}
    rows = []
    key, scale = metric.key, metric.scale

    def cell(value: float, m: str, room: str) -> str:
        return f"{value:.1f}" if metric.paper is None else f"{value:.1f} ({_paper(metric.paper(m, room))})"

    def row(label: str, m: str, g: dict[str, float]) -> list[str]:
        return [label] + [cell(g[r], m, r) for r in res.rooms] + [cell(g["average"], m, "average")]

    for m in [m for m in res.methods if m != "e2e"]:
        g = {r: float(scale * (res.per_seed(key, "e2e", r).mean() - res.per_seed(key, m, r).mean()))
             for r in res.rooms}
        g["average"] = float(np.mean([g[r] for r in res.rooms]))
        gains[m] = g
        rows.append(row(method_name(m), m, g))
    ref = res.reference
    # The authors' released networks, one each, in the folder's order of methods.
    order = list(dict.fromkeys([*(m for m in res.methods if m in ref), *ref]))
    for m in [m for m in order if m != "e2e" and "e2e" in ref]:
        g = {r: scale * (ref["e2e"]["evals"][r][key] - ref[m]["evals"][r][key]) for r in res.rooms}
        g["average"] = float(np.mean([g[r] for r in res.rooms]))
        gains[f"authors-{m}"] = g
        rows.append(row(f"{method_name(m)}, the authors' network", m, g))
    write_table(res.out / "tables", metric.file, ["Method", *res.rooms, "Tot avg gain"], rows,
                gain_caption(res, metric))
    return gains


def table1(res: FolderResults) -> dict[str, dict[str, float]]:
    """The paper's Table 1 (collision-rate gain in pp per method and room, plus "average"); writes the table."""
    return gain_table(res, COLLISION_GAIN)


def _realizable_cell(rows: list[dict[str, Any]]) -> dict[str, float | None]:
    """Mean and std (%) of the realizable-state rate and the mean certified share at 0.01 over `rows`
    (None where the verification files hold no realizable states: results made before they were measured)."""
    real = [r["realizable"]["rate"] for r in rows if r.get("realizable") and r["realizable"].get("rate") is not None]
    cert = [r["certified"]["0.01"] for r in rows if r.get("certified") and r["certified"].get("0.01") is not None]
    if not rows or len(real) != len(rows):
        return {"realizable": None, "realizable_std": None, "certified": None}
    real_a = 100 * np.array(real)
    return {"realizable": float(real_a.mean()), "realizable_std": float(real_a.std(ddof=1)) if len(real) > 1 else 0.0,
            "certified": float(100 * np.mean(cert)) if len(cert) == len(rows) else None}


def _mean_or_none(values: list[float | None]) -> float | None:
    return None if any(v is None for v in values) else float(np.mean(values))


def table2(res: FolderResults) -> dict[str, dict[str, Any]]:
    """Violation rate (%) per method and property over the best models x seeds; writes the table."""
    t2: dict[str, dict[str, Any]] = {}
    props = res.properties
    for m in res.methods:
        t2[m] = {}
        for p in props:
            rows = [r for run in res.verified_runs(m) for r in res.verify[run] if r["property"] == p]
            est = 100 * np.array([r["estimate"] for r in rows])
            t2[m][p] = {"mean": float(est.mean()), "std": float(est.std(ddof=1)) if len(est) > 1 else 0.0,
                        "n": len(est), **_realizable_cell(rows)}
        t2[m]["mean"] = {"mean": float(np.mean([t2[m][p]["mean"] for p in props])),
                         "realizable": _mean_or_none([t2[m][p]["realizable"] for p in props]),
                         "certified": _mean_or_none([t2[m][p]["certified"] for p in props])}
    shown = paper_order(res.methods)

    def fmt(x: float | None, spec: str) -> str:
        return "-" if x is None else format(x, spec)

    def paper(m: str, p: str) -> str:
        v = paper_table2(m, p)
        return "-" if v is None else f"{v[0]:.1f} ± {v[1]:.1f}"

    def paper_mean(m: str) -> str:
        v = paper_table2(m, "mean")
        return "-" if v is None else f"{v[0]:.2f}"

    rows = []
    for p in props:
        for m in shown:
            c = t2[m][p]
            real = "-" if c["realizable"] is None else f"{c['realizable']:.2f} ± {c['realizable_std']:.2f}"
            rows.append([p, method_name(m), f"{c['mean']:.2f} ± {c['std']:.2f}", paper(m, p), real,
                         fmt(c["certified"], ".1f")])
    for m in shown:
        c = t2[m]["mean"]
        rows.append(["Mean", method_name(m), f"{c['mean']:.2f}", paper_mean(m), fmt(c["realizable"], ".2f"),
                     fmt(c["certified"], ".1f")])
    for m in paper_order(list(res.reference)):  # one network each: no spread to show
        ref = {r["property"]: r for r in res.reference[m]["verify"]}
        t2[f"authors-{m}"] = {p: {"mean": 100 * ref[p]["estimate"], **_realizable_cell([ref[p]])}
                              for p in props if p in ref}
        for p in [p for p in props if p in ref]:
            c = t2[f"authors-{m}"][p]
            rows.append([p, f"{method_name(m)}, the authors' network", f"{c['mean']:.2f}", paper(m, p),
                         fmt(c["realizable"], ".2f"), fmt(c["certified"], ".1f")])
    n = t2[shown[0]][props[0]]["n"] if shown and props else 0
    write_table(res.out / "tables", "table2_violation_rate",
                ["Property", "Method", "Box estimate", "Paper (ProVe)", "Realizable states", "Certified at 0.01"],
                rows, TABLE2_CAPTION.replace("(n networks per cell)", f"({n} networks per cell)"))
    return t2


READINGS_CAPTION = ("Table 2 for the authors' released networks (one network each) under two readings of the "
                    "properties, violation rate (%): by meaning (theta.toml's sectors and action groups compiled "
                    "to the build's layout and action order) and the paper's Theta0 as printed (x9..x18 of the "
                    "build's observation in [0, 0.25), every other input over its whole range, [y3, y4] < "
                    "[y0, y1, y2] on the build's outputs; the paper gives only Theta0 in indices). \"box\": "
                    "uniform over the input box, the 0/1 hit and no-hit flags read as continuous [0, 1] inputs; "
                    "\"0/1 flags\": each ray's flags drawn among the valid combinations the box admits (wall hit, "
                    "nothing hit at range 1.0, obstacle hit). The paper's value (mean ± std over its "
                    f"{TABLE2_NETWORKS} networks) beside them.")

NEAR_SDS = 2.0
"""A reading comes near the paper's value when it lies within this many of the paper's standard deviations."""

READINGS = (("meaning", "box"), ("meaning", "flags"), ("literal", "box"), ("literal", "flags"))
READING_NAMES = {("meaning", "box"): "by meaning, box", ("meaning", "flags"): "by meaning, 0/1 flags",
                 ("literal", "box"): "literal indices, box", ("literal", "flags"): "literal indices, 0/1 flags"}


def readings_present(out: Path, methods: list[str]) -> bool:
    """Whether every one of the authors' networks `methods` was verified under both readings."""
    return bool(methods) and all(ResultsDir(out).readings(f"authors-{m}").exists() for m in methods)


def table2_readings(res: FolderResults, t2: dict[str, dict[str, Any]]) -> dict[str, Any]:
    """The authors' networks under both readings beside the paper's Table 2; writes the table.

    Returns per method {(reading, inputs): {property: rate %}}, the literal property as compiled
    (from the step files), the strict-comparison rates of the literal Theta0 and, per reading, which
    networks' Theta0 lies within NEAR_SDS paper standard deviations of the paper's value."""
    import json

    literal_name = None
    rates: dict[str, dict[tuple[str, str], dict[str, float]]] = {}
    strict: dict[str, float] = {}
    compiled: list[dict[str, Any]] = []
    methods = paper_order(list(res.reference))
    props = res.properties
    for m in methods:
        data = json.loads(ResultsDir(res.out).readings(f"authors-{m}").read_text())
        compiled = data["literal"]
        literal_name = compiled[0]["name"]
        r = {key: {} for key in READINGS}
        r[("meaning", "box")] = {p: t2[f"authors-{m}"][p]["mean"] for p in props if p in t2[f"authors-{m}"]}
        for row in data["rows"]:
            if row["comparison"] == "min":
                strict[m] = 100 * row["estimate"]
                continue
            # The literal property is the paper's Theta0: filed under Theta0 beside the by-meaning one.
            prop = "Theta0" if row["reading"] == "literal" else row["property"]
            r[(row["reading"], row["inputs"])][prop] = 100 * row["estimate"]
        rates[m] = r

    def cell(m: str, key: tuple[str, str], p: str) -> str:
        v = rates[m][key].get(p)
        return "-" if v is None else f"{v:.2f}"

    def paper(m: str, p: str) -> str:
        v = paper_table2(m, p)
        return "-" if v is None else f"{v[0]:.1f} ± {v[1]:.1f}" if v[1] is not None else f"{v[0]:.2f}"

    rows = []
    for m in methods:
        for p in props:
            rows.append([p, f"{method_name(m)}, the authors' network", paper(m, p),
                         *(cell(m, key, p) for key in READINGS)])
        means = [f"{np.mean([rates[m][key][p] for p in props]):.2f}" if key[0] == "meaning" else "-"
                 for key in READINGS]
        rows.append(["Mean", f"{method_name(m)}, the authors' network", paper(m, "mean"), *means])
    write_table(res.out / "tables", "table2_readings",
                ["Property", "Network", "Paper (ProVe)", *(READING_NAMES[k].capitalize() for k in READINGS)],
                rows, READINGS_CAPTION)

    def near_paper(m: str, key: tuple[str, str], p: str) -> bool:
        v = paper_table2(m, p)
        return v is not None and p in rates[m][key] and abs(rates[m][key][p] - v[0]) <= NEAR_SDS * v[1]

    near = {key: {m: near_paper(m, key, "Theta0") for m in rates} for key in READINGS}
    # Cells the paper has a value for: methods x properties of both.
    cells = [(m, p) for m in rates for p in props if paper_table2(m, p) is not None]
    near_meaning_all = {key: sum(near_paper(m, key, p) for m, p in cells) for key in READINGS if key[0] == "meaning"}
    return {"rates": rates, "strict": strict, "compiled": compiled, "literal_name": literal_name, "near": near,
            "near_meaning_all": near_meaning_all, "cells": len(cells), "methods": methods}


def readings_layouts() -> dict[str, Any]:
    """How the literal Theta0 and the by-meaning Theta0 compile for the `paper` and `released` presets."""
    from safenav.preset import get_preset
    from safenav_recipes.verification import compile_properties
    from safenav_recipes.verification.index_form import compile_index_property, load_index_properties

    out: dict[str, Any] = {}
    for name in ("paper", "released"):
        preset = get_preset(name)
        literal = compile_index_property(load_index_properties()[0], preset)
        meaning = compile_properties(preset, ["Theta0"])[0]
        domain = preset.sensor.obs_bounds()[1]
        near = [i for i, (u, d) in enumerate(zip(meaning.upper, domain, strict=True)) if u != d]
        out[name] = {
            "same": (literal.lower, literal.upper, literal.allowed_idx, literal.forbidden_idx)
                    == (meaning.lower, meaning.upper, meaning.allowed_idx, meaning.forbidden_idx),
            "meaning_form": meaning.prove_notation(), "literal_form": literal.prove_notation(),
            "meaning_near": near,
            "meaning_beams": [preset.sensor.beam_angles_deg[i // preset.sensor.values_per_beam] for i in near],
            "meaning_allowed": [preset.actions[j].name for j in meaning.allowed_idx],
            "meaning_forbidden": [preset.actions[j].name for j in meaning.forbidden_idx],
        }
    return out
