"""results/SUMMARY.md and summary.png: each claim in each condition of the fidelity study, side by side.

A condition is one results folder (a world, a reward unit, a learner) or the paper itself.
Each cell comes from the folder's tables/claims.json, written by its report; a folder that
is missing shows "not run". Nothing here is typed by hand.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from safenav_recipes.atomic import write_text  # noqa: E402

from ..layout import ResultsDir  # noqa: E402
from ..paper_numbers import E2E_STEPS_TO_HIGH_SUCCESS, E2E_TRAINING_SUCCESS, TABLE1, TABLE2  # noqa: E402
from .claims import finalise, ft_claim, steps_claim, success_claim, tol_claim  # noqa: E402
from .data import FolderResults, read_eval_summary, read_metrics, run_name  # noqa: E402
from .figures import save_figure  # noqa: E402
from .markdown import CLAIMS_FILE, format_ci  # noqa: E402

UNSEEN = ("envTest1", "envTest2", "envTest3", "envTest4", "envTest5")


@dataclass(frozen=True)
class Condition:
    """One column of the summary."""

    title: str
    """Column heading."""
    folder: str
    """Results folder under the results root."""
    claims_file: str = CLAIMS_FILE
    """The claims file inside the folder's tables/."""


CONDITIONS = (
    Condition("the authors' networks, released world", "released", "authors_claims.json"),
    Condition("paper preset, progress per metre", "paper"),
    Condition("paper preset, progress per normalised distance", "paper-normalised"),
    Condition("released preset (the build's world)", "released"),
    Condition("the authors' learner, released preset, one seed per method", "authors"),
)

CLAIM_TITLES = {
    "C0": f"E2E needs about {E2E_STEPS_TO_HIGH_SUCCESS / 1e6:.0f}M steps to pass {100 * E2E_TRAINING_SUCCESS:.0f} % "
          "rolling success",
    "C1": "E2E reaches > 80 % rolling training success in finalEnv",
    "C2": "ToL collides less than E2E in the unseen rooms (E2E - ToL, pp)",
    "C3": "FT is about as safe as E2E in the unseen rooms (E2E - FT within 3 pp)",
    "C4": "Violation rate ToL < FT < E2E over the paper's input box (pp)",
    "C5": "Violation rate ToL < FT < E2E over realizable states (pp)",
}


def paper_values() -> dict[str, str]:
    """The paper's own number for each claim."""
    tol = sum(TABLE1["tol"][r] for r in UNSEEN) / len(UNSEEN)
    ft = sum(TABLE1["ft"][r] for r in UNSEEN) / len(UNSEEN)
    t2 = {m: TABLE2[m]["mean"][0] for m in ("tol", "ft", "e2e")}
    return {"C0": f"about {E2E_STEPS_TO_HIGH_SUCCESS / 1e6:.0f}M steps", "C1": "> 80 % within 6M steps",
            "C2": f"{tol:.1f} pp", "C3": f"{ft:.1f} pp",
            "C4": f"FT - ToL = {t2['ft'] - t2['tol']:.2f} pp, E2E - FT = {t2['e2e'] - t2['ft']:.2f} pp",
            "C5": "not measured"}


def _load(root: Path, cond: Condition) -> dict[str, dict[str, Any]] | None:
    path = ResultsDir(root / cond.folder).table(cond.claims_file)
    if path.exists():
        return {c["id"]: c for c in json.loads(path.read_text())["claims"]}
    if cond.claims_file == CLAIMS_FILE:
        return _in_progress(root / cond.folder)
    return None


def _in_progress(folder: Path) -> dict[str, dict[str, Any]] | None:
    """A folder whose pipeline has not finished: what its finished steps can say, marked as such.

    C0 and C1 from the E2E runs that have finished; C2 and C3 where E2E and ToL (or FT) are evaluated for every
    seed of the profile. None when the folder holds no pipeline.
    """
    manifest = folder / "manifest.json"
    if not manifest.exists():
        return None
    profile = json.loads(manifest.read_text())["profile"]
    seeds = [s for s in profile["train_seeds"] if ResultsDir(folder).run(run_name("e2e", s)).is_done()]
    if not seeds:
        return {}
    runs = [run_name("e2e", s) for s in seeds]
    res = FolderResults(out=folder, profile={**profile, "methods": ["e2e"], "train_seeds": seeds},
                        curves={r: read_metrics(ResultsDir(folder).run(r).metrics) for r in runs}, evals={}, verify={},
                        records=[], reference={})
    found = {}
    for measure in (steps_claim, success_claim):
        claim = finalise(measure(res), len(seeds))
        claim["effect"] += f" (E2E only, {len(seeds)} of {len(profile['train_seeds'])} seeds; the rest in progress)"
        found[claim["id"]] = claim
    evaluated = [m for m in ("e2e", "tol", "ft") if all(
        path.exists() for s in profile["train_seeds"]
        for path in (ResultsDir(folder).eval_summary(run_name(m, s)), ResultsDir(folder).episodes(run_name(m, s))))]
    if "e2e" in evaluated:
        res = FolderResults(out=folder, profile={**profile, "methods": evaluated}, curves={},
                            evals={run_name(m, s): read_eval_summary(folder, run_name(m, s))
                                   for m in evaluated for s in profile["train_seeds"]},
                            verify={}, records=[], reference={})
        for method, measure in (("tol", tol_claim), ("ft", ft_claim)):
            if method in evaluated:
                claim = finalise(measure(res), len(profile["train_seeds"]))
                claim["effect"] += " (evaluated; the other steps in progress)"
                found[claim["id"]] = claim
    return found


def write_summary(root: Path) -> dict[str, Any]:
    """Write root/SUMMARY.md and root/summary.{png,pdf}; returns the cells by condition."""
    root = Path(root)
    found = {c.title: _load(root, c) for c in CONDITIONS}
    paper = paper_values()
    header = ["claim", "the paper", *[c.title for c in CONDITIONS]]
    rows = []
    for cid, title in CLAIM_TITLES.items():
        cells = []
        for c in CONDITIONS:
            claims = found[c.title]
            if claims is None:
                cells.append("not run")
            elif cid not in claims:
                cells.append("in progress" if not ResultsDir(root / c.folder).table(c.claims_file).exists() else "-")
            else:
                x = claims[cid]
                cells.append(f"{x['effect']} {format_ci(x['ci95'])} **{x['verdict']}**")
        rows.append([f"{cid}: {title}", paper[cid], *cells])
    lines = ["# The fidelity study: each claim in each condition", "",
             "Generated by `artifact summarize` from the results folders' tables/claims.json. Each cell: this "
             "condition's effect, its 95 % interval and its verdict (*confirmed*: the interval excludes zero in "
             "the paper's direction; *refuted*: it excludes the paper's own effect; *inconclusive*: neither; the "
             "rule of each claim is in the folder's REPORT.md). \"not run\" marks a condition whose results "
             "folder is not there yet, \"in progress\" one whose pipeline has not finished.", "",
             "| " + " | ".join(header) + " |", "|" + "---|" * len(header),
             *["| " + " | ".join(r) + " |" for r in rows], "",
             "Conditions: " + "; ".join(f"*{c.title}*: results/{c.folder}/" for c in CONDITIONS) + ".", "",
             *reproduces(root, found), "",
             "![summary](summary.png)", ""]
    write_text(root / "SUMMARY.md", "\n".join(lines))
    _figure(root, found)
    return {k: v for k, v in found.items() if v is not None}


READS = {"C0": "the paper's learning curve (C0: E2E needs about 6M steps to pass 80 %)",
         "C2": "Table 1's effect (C2: ToL collides less than E2E in the unseen rooms)"}
"""The two claims that say whether a condition reproduces the paper at all: its learning speed and its result."""


def reproduces(root: Path, found: dict[str, dict | None]) -> list[str]:
    """Lines saying, for the learning curve and for Table 1's effect, which conditions reproduce it.

    A condition reproduces a claim when its verdict is confirmed; the others are listed by verdict, with
    their effect, so a reader sees at once where the paper holds and what is still open.
    """
    lines = ["## Which conditions reproduce the paper", ""]
    for cid, what in READS.items():
        by_verdict: dict[str, list[str]] = {"confirmed": [], "refuted": [], "inconclusive": [], "pending": []}
        for c in CONDITIONS:
            claims = found[c.title]
            finished = ResultsDir(root / c.folder).table(c.claims_file).exists()
            if claims is None or cid not in claims:
                if claims is None or not finished:
                    by_verdict["pending"].append(c.title)
                continue  # the claim does not apply to this condition (e.g. no training curve)
            x = claims[cid]
            by_verdict[x["verdict"]].append(f"{c.title} ({x['effect'].split(' (')[0]})")
        parts = [f"reproduced (confirmed) by {'; '.join(by_verdict['confirmed']) or 'no condition'}"]
        parts += [f"{v} in {'; '.join(by_verdict[v])}" for v in ("refuted", "inconclusive") if by_verdict[v]]
        if by_verdict["pending"]:
            parts.append(f"not yet measured in {'; '.join(by_verdict['pending'])}")
        lines.append(f"- {what[0].upper()}{what[1:]}: " + "; ".join(parts) + ".")
    return lines


def _figure(root: Path, found: dict[str, dict | None]) -> None:
    """One panel per numeric claim: each condition's effect with its interval, the paper's value dashed."""
    t2 = {m: TABLE2[m]["mean"][0] for m in ("tol", "ft", "e2e")}
    panels = [("C0", "E2E steps to 80 % (M)", E2E_STEPS_TO_HIGH_SUCCESS / 1e6, None),
              ("C2", "E2E - ToL collisions (pp)", sum(TABLE1["tol"][r] for r in UNSEEN) / len(UNSEEN), None),
              ("C3", "E2E - FT collisions (pp)", sum(TABLE1["ft"][r] for r in UNSEEN) / len(UNSEEN), None),
              ("C4", "FT - ToL violations (pp)", t2["ft"] - t2["tol"], 0),
              ("C4", "E2E - FT violations (pp)", t2["e2e"] - t2["ft"], 1)]
    titles = [c.title for c in CONDITIONS]
    fig, axes = plt.subplots(1, len(panels), figsize=(3.2 * len(panels), 0.5 * len(titles) + 1.6), sharey=True)
    for ax, (cid, label, paper, part) in zip(axes, panels, strict=True):
        for y, t in enumerate(titles):
            claim = (found[t] or {}).get(cid)
            if claim is None:
                continue
            ci = claim["ci95"][part] if part is not None else claim["ci95"]
            value = _value(claim, part)
            if value is None:
                continue
            if ci[0] is None:  # one run: a value without an interval, drawn hollow
                ax.plot([value], [y], "o", mfc="none", color="k")
                continue
            ax.errorbar([value], [y], xerr=[[value - ci[0]], [ci[1] - value]], fmt="o", color="k", capsize=3)
        ax.axvline(paper, color="#d62728", ls="--", lw=1, label="the paper")
        if cid in ("C2", "C3", "C4"):
            ax.axvline(0, color="0.6", lw=0.6)
        ax.set_xlabel(label, fontsize=8)
        ax.set_yticks(range(len(titles)), titles, fontsize=8)
        ax.invert_yaxis()
    axes[0].legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    save_figure(fig, root, "summary")


def _value(claim: dict[str, Any], part: int | None) -> float | None:
    value = claim.get("value")
    return value if part is None or value is None else value[part]
