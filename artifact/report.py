"""Tables, figures and REPORT.md from the pipeline's files (never from wandb).

Reads runs/<run>/metrics.csv (training), eval/<run>/summary.json (testing) and
verify/<run>.json (verification) under one results folder and writes tables/
(CSV, Markdown, LaTeX booktabs), figures/ (PNG, PDF) and REPORT.md, each atomically.
"""

from __future__ import annotations

import csv
import io
import json
import math
from datetime import datetime
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from scipy import stats  # noqa: E402

from safenav_recipes.atomic import atomic_path, write_text  # noqa: E402

from .paper_numbers import E2E_TRAINING_SUCCESS, METHOD_NAMES, TABLE1, TABLE2  # noqa: E402

PROPERTIES = ("Theta0", "Theta1", "Theta2", "Theta3", "Theta4")
COLORS = {"e2e": "#d62728", "tol": "#1f77b4", "ft": "#2ca02c"}


# -- reading ----------------------------------------------------------------------


def _runs(profile: dict) -> list[tuple[str, int, str]]:
    return [(m, s, f"{m}-s{s}") for m in profile["methods"] for s in profile["train_seeds"]]


def _metrics(out: Path, run: str) -> dict[str, np.ndarray]:
    with open(out / "runs" / run / "metrics.csv") as f:
        rows = list(csv.DictReader(f))
    cols: dict[str, np.ndarray] = {}
    for key in ("step", "stage", "rolling_success", "rolling_collision"):
        cols[key] = np.array([float(r[key]) if r[key] not in ("", "nan") else math.nan for r in rows])
    return cols


def _eval(out: Path, run: str) -> dict[str, dict[str, Any]]:
    doc = json.loads((out / "eval" / run / "summary.json").read_text())
    # null = no value (e.g. no successful episode to measure deviation on): NaN for the statistics
    return {row["room"]: {k: math.nan if v is None else v for k, v in row.items()} for row in doc["summary"]}


def _verify(out: Path, run: str) -> list[dict[str, Any]]:
    return json.loads((out / "verify" / f"{run}.json").read_text())["rows"]


# -- statistics -------------------------------------------------------------------


def bootstrap_diff(a: np.ndarray, b: np.ndarray, seed: int = 0) -> tuple[float, float, float]:
    """mean(a) - mean(b) with a 95 % percentile bootstrap interval, seeds resampled within each group."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    effect = float(a.mean() - b.mean())
    if len(a) < 2 or len(b) < 2 or (np.ptp(a) == 0 and np.ptp(b) == 0):
        return effect, effect, effect
    res = stats.bootstrap((a, b), lambda x, y, axis=-1: x.mean(axis) - y.mean(axis), method="percentile",
                          n_resamples=10_000, confidence_level=0.95, rng=np.random.default_rng(seed))
    return effect, float(res.confidence_interval.low), float(res.confidence_interval.high)


def bootstrap_mean(a: np.ndarray, seed: int = 0) -> tuple[float, float, float]:
    a = np.asarray(a, float)
    if len(a) < 2 or np.ptp(a) == 0:
        return float(a.mean()), float(a.mean()), float(a.mean())
    res = stats.bootstrap((a,), np.mean, method="percentile", n_resamples=10_000, confidence_level=0.95,
                          rng=np.random.default_rng(seed))
    return float(a.mean()), float(res.confidence_interval.low), float(res.confidence_interval.high)


# -- table writing ------------------------------------------------------------------


def _write_table(folder: Path, name: str, header: list[str], rows: list[list[str]], caption: str) -> None:
    buf = io.StringIO()
    csv.writer(buf, lineterminator="\n").writerows([header, *rows])
    write_text(folder / f"{name}.csv", buf.getvalue())
    md = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    md += ["| " + " | ".join(r) + " |" for r in rows]
    write_text(folder / f"{name}.md", f"{caption}\n\n" + "\n".join(md) + "\n")
    esc = [[c.replace("%", r"\%").replace("±", r"$\pm$").replace("_", r"\_") for c in r] for r in [header, *rows]]
    tex = [r"\begin{table}[h]", r"\centering", r"\begin{tabular}{l" + "c" * (len(header) - 1) + "}", r"\toprule",
           " & ".join(esc[0]) + r" \\", r"\midrule", *[" & ".join(r) + r" \\" for r in esc[1:]], r"\bottomrule",
           r"\end{tabular}", rf"\caption{{{caption}}}", r"\end{table}"]
    write_text(folder / f"{name}.tex", "\n".join(tex) + "\n")


def _save_figure(fig, folder: Path, name: str) -> None:
    for ext in ("png", "pdf"):
        with atomic_path(folder / f"{name}.{ext}") as tmp:
            # No creation date in the PDF: the same results give the same file.
            fig.savefig(tmp, format=ext, dpi=150, bbox_inches="tight",
                        metadata={"CreationDate": None} if ext == "pdf" else None)
    plt.close(fig)


# -- the report ---------------------------------------------------------------------


def write_report(out: Path, profile: dict) -> dict[str, Any]:
    out = Path(out)
    runs = _runs(profile)
    methods = profile["methods"]
    rooms = list(profile["eval_rooms"])
    tables, figures = out / "tables", out / "figures"

    # Testing: collision / success / deviation per (method, seed, room).
    ev = {run: _eval(out, run) for _, _, run in runs}
    coll = {m: {r: np.array([ev[run][r]["collision_rate"] for mm, _, run in runs if mm == m]) for r in rooms}
            for m in methods}
    succ = {m: {r: np.array([ev[run][r]["success_rate"] for mm, _, run in runs if mm == m]) for r in rooms}
            for m in methods}
    dev = {m: {r: np.array([ev[run][r]["deviation_mean"] for mm, _, run in runs if mm == m]) for r in rooms}
           for m in methods}
    difficulty = {r: ev[runs[0][2]][r] for r in rooms}
    order = sorted(rooms, key=lambda r: difficulty[r]["obstacle_area_m2"])

    # Table 1: collision-rate gain over E2E (percentage points).
    t1_rows, t1 = [], {}
    for m in [m for m in methods if m != "e2e"]:
        gains = {r: 100 * (coll["e2e"][r].mean() - coll[m][r].mean()) for r in rooms}
        gains["average"] = float(np.mean([gains[r] for r in rooms]))
        t1[m] = gains
        t1_rows.append([METHOD_NAMES[m]] + [f"{gains[r]:.1f} % (paper {TABLE1[m][r]:.1f} %)" for r in rooms]
                       + [f"{gains['average']:.1f} % (paper {TABLE1[m]['average']:.1f} %)"])
    _write_table(tables, "table1_collision_gain", ["Method", *rooms, "Tot avg gain"], t1_rows,
                 "Table 1: collision-rate gain over E2E (percentage points; positive = fewer collisions), "
                 "this reproduction (the paper's value in brackets).")

    # Table 2: violation rates, mean +- std over the best models x seeds.
    ver = {run: _verify(out, run) for _, _, run in runs}
    t2: dict[str, dict[str, dict[str, float]]] = {}
    for m in methods:
        t2[m] = {}
        for p in PROPERTIES:
            rows = [r for mm, _, run in runs if mm == m for r in ver[run] if r["property"] == p]
            est = 100 * np.array([r["estimate"] for r in rows])
            lo = 100 * np.array([r["bracket_lower"] for r in rows])
            hi = 100 * np.array([r["bracket_upper"] for r in rows])
            t2[m][p] = {"mean": float(est.mean()), "std": float(est.std(ddof=1)) if len(est) > 1 else 0.0,
                        "bracket_lower": float(lo.mean()), "bracket_upper": float(hi.mean()), "n": len(rows)}
        t2[m]["mean"] = {"mean": float(np.mean([t2[m][p]["mean"] for p in PROPERTIES]))}
    t2_methods = [m for m in ("tol", "e2e", "ft") if m in methods]
    t2_rows = []
    for p in PROPERTIES:
        t2_rows.append([p] + [
            f"{t2[m][p]['mean']:.2f} ± {t2[m][p]['std']:.2f} [{t2[m][p]['bracket_lower']:.1f}, "
            f"{t2[m][p]['bracket_upper']:.1f}] (paper {TABLE2[m][p][0]:.1f} ± {TABLE2[m][p][1]:.1f})"
            for m in t2_methods])
    t2_rows.append(["Mean"] + [f"{t2[m]['mean']['mean']:.2f} (paper {TABLE2[m]['mean'][0]:.2f})" for m in t2_methods])
    _write_table(tables, "table2_violation_rate", ["Property", *[METHOD_NAMES[m] for m in t2_methods]], t2_rows,
                 "Table 2: violation rate (%), statistical estimate mean ± std over the best models x seeds, "
                 "the certified bracket [lower, upper] averaged over the same models, and the paper's value.")

    # Figure: training curves (median over seeds, band = min..max).
    curves = {run: _metrics(out, run) for _, _, run in runs}
    fig, axes = plt.subplots(1, 3, figsize=(15, 3.8))
    panels = [("(a) E2E", ["e2e"]), ("(b) ToL vs FT", ["tol", "ft"]), ("(c) E2E vs ToL", ["e2e", "tol"])]
    for ax, (title, ms) in zip(axes, panels, strict=True):
        for m in [m for m in ms if m in methods]:
            series = [curves[run] for mm, _, run in runs if mm == m]
            n = min(len(c["step"]) for c in series)
            steps = series[0]["step"][:n] / 1e6
            ys = np.stack([c["rolling_success"][:n] for c in series])
            ax.plot(steps, np.nanmedian(ys, 0), color=COLORS[m], label=METHOD_NAMES[m])
            ax.fill_between(steps, np.nanmin(ys, 0), np.nanmax(ys, 0), color=COLORS[m], alpha=0.2)
            for b in np.flatnonzero(np.diff(series[0]["stage"][:n]) != 0):
                ax.axvline(steps[b], color=COLORS[m], ls=":", lw=0.8)
        ax.axhline(E2E_TRAINING_SUCCESS, color="grey", lw=0.6, ls="--")
        ax.set(title=title, xlabel="environment steps (M)", ylabel="rolling success (100 episodes)", ylim=(0, 1))
        ax.legend(loc="lower right")
    _save_figure(fig, figures, "training")

    # Figure: testing, rooms ordered by obstacle area.
    fig, axes = plt.subplots(1, 3, figsize=(15, 4))
    width = 0.8 / len(methods)
    x = np.arange(len(order))
    labels = [f"{r}\n{difficulty[r]['obstacle_area_m2']:.0f} m²\ngap {difficulty[r]['min_cluster_gap_m']:.2f} m"
              for r in order]
    for ax, (title, data) in zip(axes, [("success rate", succ), ("collision rate", coll),
                                         ("path deviation (travelled / shortest)", dev)], strict=True):
        for i, m in enumerate(methods):
            vals = np.array([np.nanmean(data[m][r]) for r in order])
            err = np.array([np.nanstd(data[m][r]) for r in order])
            ax.bar(x + (i - (len(methods) - 1) / 2) * width, vals, width, yerr=err, color=COLORS[m],
                   label=METHOD_NAMES[m], capsize=2)
        ax.set_xticks(x, labels, fontsize=7)
        ax.set_title(title)
        ax.legend(fontsize=8)
    _save_figure(fig, figures, "testing")

    claims = _claims(methods, rooms, coll, curves, runs, ver)
    findings = _findings(methods, rooms, dev, curves, runs, t2)
    _write_markdown(out, profile, t1, t2, t2_methods, claims, findings)
    return {"tables": sorted(str(p.relative_to(out)) for p in tables.iterdir() if not p.name.startswith(".")),
            "figures": sorted(str(p.relative_to(out)) for p in figures.iterdir() if not p.name.startswith(".")),
            "claims": claims}


def _findings(methods, rooms, dev, curves, runs, t2) -> list[str]:
    """Plain statements of what the numbers show, beyond the paper's claims."""
    out = []
    first = []
    for m, _, run in runs:
        c = curves[run]
        last_stage = c["stage"] == c["stage"].max()
        hit = np.flatnonzero(last_stage & (c["rolling_success"] >= E2E_TRAINING_SUCCESS))
        if m == "e2e" and len(hit):
            first.append(c["step"][hit[0]] / 1e6)
    if first:
        out.append(f"E2E first passes {100 * E2E_TRAINING_SUCCESS:.0f} % rolling training success in finalEnv at "
                   f"{np.median(first):.2f}M steps (median over seeds; runs: {', '.join(f'{x:.2f}M' for x in first)}); "
                   "the paper reports about 6M.")
    unseen = [r for r in rooms if r != "finalEnv"]
    devs = {m: float(np.nanmean([np.nanmean(dev[m][r]) for r in unseen])) for m in methods}
    out.append("Mean path deviation (travelled / shortest) in the unseen rooms: "
               + ", ".join(f"{METHOD_NAMES[m]} {v:.3f}" for m, v in devs.items())
               + " (the paper: ToL takes longer but safer paths, FT slightly more direct ones).")
    widths = [t2[m][p]["bracket_upper"] - t2[m][p]["bracket_lower"] for m in methods for p in PROPERTIES]
    out.append(f"The certified brackets are {np.mean(widths):.1f} percentage points wide on average: in 53 input "
               "dimensions sound bounds with this budget prove almost nothing either way, so only the statistical "
               "estimate can be set beside the paper's (unsound) ProVe numbers.")
    means = {m: t2[m]["mean"]["mean"] for m in methods}
    out.append("The estimated violation rates (" + ", ".join(f"{METHOD_NAMES[m]} {v:.1f} %" for m, v in means.items())
               + ") are measured over the whole input box, physically inconsistent scans included; they are far "
               "above the paper's 5-12 %. The order of the means is "
               + " < ".join(METHOD_NAMES[m] for m in sorted(means, key=means.get)) + ".")
    return out


def _verdict(low: float, high: float, want_positive: bool = True) -> str:
    if want_positive:
        return "confirmed" if low > 0 else ("contradicted" if high < 0 else "not confirmed (interval includes 0)")
    return "contradicted" if low > 0 else ("confirmed" if high < 0 else "not confirmed (interval includes 0)")


def _claims(methods, rooms, coll, curves, runs, ver) -> list[dict[str, Any]]:
    claims = []
    unseen = [r for r in rooms if r != "finalEnv"]

    def seed_means(m, table):  # one value per seed: mean over unseen rooms
        return np.mean(np.stack([table[m][r] for r in unseen]), axis=0)

    final = np.array([np.nanmax(curves[run]["rolling_success"][-max(1, len(curves[run]["step"]) // 10):])
                      for m, _, run in runs if m == "e2e"])
    mean, lo, hi = bootstrap_mean(final)
    claims.append({"claim": "E2E reaches a high (> 80 %) rolling training success rate in finalEnv",
                   "paper": "> 80 % within 6M steps", "effect": f"{100 * mean:.1f} % (best of the last 10 % of training)",
                   "ci95": [100 * lo, 100 * hi], "verdict": "confirmed" if lo > E2E_TRAINING_SUCCESS else
                   ("contradicted" if hi < E2E_TRAINING_SUCCESS else "not confirmed")})
    if "tol" in methods:
        eff, lo, hi = bootstrap_diff(100 * seed_means("e2e", coll), 100 * seed_means("tol", coll))
        claims.append({"claim": "ToL collides less than E2E in the unseen rooms",
                       "paper": "about 10 pp fewer collisions (Table 1)",
                       "effect": f"{eff:.1f} pp fewer collisions", "ci95": [lo, hi], "verdict": _verdict(lo, hi)})
    if "ft" in methods:
        eff, lo, hi = bootstrap_diff(100 * seed_means("e2e", coll), 100 * seed_means("ft", coll))
        about = lo > -3.0 and hi < 3.0
        claims.append({"claim": "FT is about as safe as E2E in the unseen rooms (within 3 pp)",
                       "paper": "-0.8 pp (Table 1)", "effect": f"{eff:.1f} pp fewer collisions", "ci95": [lo, hi],
                       "verdict": "confirmed" if about else ("contradicted" if lo > 3 or hi < -3 else
                                                            "not confirmed (interval wider than +-3 pp)")})
    if {"tol", "ft", "e2e"} <= set(methods):
        def vr(m):  # per seed: mean violation over the 5 properties and the best models
            return np.array([100 * np.mean([r["estimate"] for r in ver[run]]) for mm, _, run in runs if mm == m])
        a, b1, b2 = bootstrap_diff(vr("ft"), vr("tol"))
        c, d1, d2 = bootstrap_diff(vr("e2e"), vr("ft"))
        ok = b1 > 0 and d1 > 0
        claims.append({"claim": "Violation rate ToL < FT < E2E (Table 2)", "paper": "6.86 < 9.42 < 10.44 %",
                       "effect": f"FT - ToL = {a:.2f} pp, E2E - FT = {c:.2f} pp",
                       "ci95": [[b1, b2], [d1, d2]],
                       "verdict": "confirmed" if ok else ("contradicted" if b2 < 0 or d2 < 0 else "not confirmed")})
    return claims


def _write_markdown(out: Path, profile: dict, t1, t2, t2_methods, claims, findings) -> None:
    fidelity = Path(__file__).resolve().parents[1] / "docs" / "fidelity.md"
    records = [json.loads(p.read_text()) for p in sorted((out / "steps").rglob("*.json"))]
    wall = "\n".join(f"| {r['id']} | {r['seconds']:.0f} |" for r in records)
    if records:
        ends = [datetime.strptime(r["finished"], "%Y-%m-%dT%H:%M:%S%z").timestamp() for r in records]
        span = max(ends) - min(e - r["seconds"] for e, r in zip(ends, records, strict=True))
        total = sum(r["seconds"] for r in records)
        wall += (f"\n| **sum of step times** | {total:.0f} ({total / 3600:.2f} h) |"
                 f"\n| **wall time, first step start to last step end** | {span:.0f} ({span / 3600:.2f} h) |")
    lines = [
        f"# Reproduction report — profile `{profile['name']}`", "",
        "Every number below is computed from the files of this folder (runs/, eval/, verify/); "
        "the paper's numbers are from its Tables 1 and 2. Intervals over seeds are 95 % percentile "
        f"bootstraps over the {len(profile['train_seeds'])} training seeds (crude with so few seeds).", "",
        *([f"**This is the `{profile['name']}` profile**: training budgets are scaled by the profile "
           f"(`{profile['train_profile']}`) and {profile['eval_episodes']} episodes per room and seed are run. "
           "It checks that the pipeline works end to end; its verdicts say nothing about the paper's claims. "
           "See results/paper/ for the full-scale run.", ""] if profile["name"] != "paper" else []),
        "## Claims", "", "| claim | paper | this reproduction | 95 % CI | verdict |", "|---|---|---|---|---|",
    ]
    for c in claims:
        ci = c["ci95"]
        ci_s = "; ".join(f"[{x[0]:.1f}, {x[1]:.1f}]" for x in ci) if isinstance(ci[0], list) else \
            f"[{ci[0]:.1f}, {ci[1]:.1f}]"
        lines.append(f"| {c['claim']} | {c['paper']} | {c['effect']} | {ci_s} | **{c['verdict']}** |")
    lines += ["", "## Table 1: collision-rate gain over E2E", "",
              (out / "tables" / "table1_collision_gain.md").read_text().split("\n\n", 1)[1], "",
              "## Table 2: violation rate (%)", "",
              (out / "tables" / "table2_violation_rate.md").read_text().split("\n\n", 1)[1], "",
              "The statistical estimate samples the property's input box uniformly (Clopper-Pearson interval "
              f"half-width {100 * profile['verify_half_width']:.2f} % at {100 * profile['verify_confidence']:.0f} %); "
              "the bracket [lower, upper] is sound (CROWN bounds with branch and bound, "
              f"{profile['bracket_boxes']} sub-boxes a property). The paper's numbers came from ProVe's semi-formal "
              "mode, which is not sound.", "",
              "## Figures", "", "![training](figures/training.png)", "", "![testing](figures/testing.png)", ""]
    lines += ["## Observations", "", *[f"- {f}" for f in findings], ""]
    if wall:
        lines += ["## Wall time per step (this machine)", "", "| step | seconds |", "|---|---|", wall, ""]
    if fidelity.exists():
        lines += ["## Fidelity: paper vs authors' code vs this artifact", "",
                  fidelity.read_text().split("\n", 1)[1].strip(), ""]
    write_text(out / "REPORT.md", "\n".join(lines) + "\n")
