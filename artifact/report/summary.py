"""results/SUMMARY.md and its figures: each claim in each condition of the fidelity study, side by side.

A condition is one results folder (a world, a reward unit, a learner), or the authors' released
networks where a folder holds them. The conditions are the folders given, or, by default, every
results folder under the results root made at the paper's budgets (a pipeline check such as
`quick` says nothing about the paper). Each cell comes from the folder's tables/claims.json (and
tables/authors_claims.json, tables/seed_lottery.json), written by its report; a folder whose
pipeline has not finished shows what its finished steps can say. Nothing here is typed by hand.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from safenav_recipes.atomic import write_text  # noqa: E402
from safenav_recipes.errors import InputError  # noqa: E402

from ..layout import ResultsDir, run_name  # noqa: E402
from ..paper_numbers import method_name  # noqa: E402
from .alongside import summary_lines as alongside_summary  # noqa: E402
from .claims import (  # noqa: E402
    CLAIMS_FILE,
    EQUIVALENCE_MARGIN,
    EVALUATION,
    TRAINING,
    Claim,
    collision_claims,
    finalise,
    registered_claims,
)
from .data import FolderResults, read_eval_summary, read_metrics, read_stage_rooms  # noqa: E402
from .figures import save_figure  # noqa: E402
from .lottery import LOTTERY_FILE, reaches  # noqa: E402
from .markdown import format_ci  # noqa: E402
from .recipes_summary import recipes_answer, recipes_claim_id, recipes_section  # noqa: E402
from .reference_policies import CLAIMS_FILE as REFERENCE_CLAIMS_FILE  # noqa: E402
from .statistics import METHOD_SENTENCE  # noqa: E402
from .summary_crashes import crash_section  # noqa: E402


@dataclass(frozen=True)
class Condition:
    """One column of the summary."""

    title: str
    """Column heading."""
    folder: Path
    """The results folder."""
    claims_file: str = CLAIMS_FILE
    """The claims file inside the folder's tables/."""
    description: str = ""
    """What the folder's profile runs (the built-in profile's description, where it is one)."""
    short: str = ""
    """A short name for lists and figures (the profile's name)."""

    @property
    def finished(self) -> bool:
        return (self.folder / "tables" / self.claims_file).exists()

    @property
    def reference(self) -> bool:
        """The authors' released networks, not trained runs."""
        return self.claims_file == REFERENCE_CLAIMS_FILE


def _profile(folder: Path) -> dict[str, Any] | None:
    try:
        return json.loads((folder / "manifest.json").read_text())["profile"]
    except (OSError, ValueError, KeyError, TypeError):
        return None


def discover(root: Path) -> list[Path]:
    """The results folders under `root` made at the paper's budgets, by name (hidden folders, such as a
    pipeline's work in progress, left out)."""
    return [p for p in sorted(Path(root).iterdir()) if p.is_dir() and not p.name.startswith(".")
            and (_profile(p) or {}).get("train_profile") == "paper"]


def conditions(folders: list[Path]) -> list[Condition]:
    """The authors' released networks first (where a folder holds them), then each folder's trained runs."""
    from ..profiles import get_profile

    reference, trained = [], []
    for folder in folders:
        profile = _profile(folder) or {"name": folder.name}
        preset = profile.get("preset", "paper")
        if (folder / "tables" / REFERENCE_CLAIMS_FILE).exists():
            reference.append(Condition(f"the authors' networks, {preset} world", folder, REFERENCE_CLAIMS_FILE,
                                       "the networks released with the paper, run in this world",
                                       f"the authors' networks ({preset})"))
        learner = profile.get("learner", "artifact")
        learner_s = {"artifact": "this artifact's learner", "authors": "the authors' learner"}.get(learner,
                                                                                                  f"learner {learner}")
        n = len(profile.get("train_seeds", []))
        seeds = "one seed per method" if n == 1 else f"{n} seeds per method"
        try:
            known = get_profile(profile["name"])
        except InputError:
            known = None
        # The built-in profile's words, where the folder was made with that very profile.
        same = known is not None and json.loads(json.dumps(known.as_dict())) == profile
        described = known.description if same else ""
        trained.append(Condition(f"`{profile['name']}`: {preset} preset, {learner_s}, {seeds}", folder,
                                 description=described, short=f"`{profile['name']}`"))
    return reference + trained


def _load(cond: Condition) -> dict[str, dict[str, Any]] | None:
    path = cond.folder / "tables" / cond.claims_file
    if path.exists():
        return {c["id"]: c for c in json.loads(path.read_text())["claims"]}
    if not cond.reference:
        return _in_progress(cond.folder)
    return None


def _not_measured(cond: Condition) -> dict[str, str]:
    path = cond.folder / "tables" / cond.claims_file
    if not path.exists():
        return {}
    return {x["id"]: x["reason"] for x in json.loads(path.read_text()).get("not_measured", [])}


def _in_progress(folder: Path) -> dict[str, dict[str, Any]] | None:
    """A folder whose pipeline has not finished: what its finished steps can say, marked as such.

    The claims on the training curves (C0, C1) from the seeds whose runs of the claim's methods have finished;
    those on the evaluations (C2, C3) where each of the claim's methods is evaluated for every seed of the
    profile. None when the folder holds no pipeline.
    """
    profile = _profile(folder)
    if profile is None:
        return None
    layout = ResultsDir(folder)
    stage_rooms = read_stage_rooms(folder, profile)
    n = len(profile["train_seeds"])
    found = {}
    for claim in registered_claims(TRAINING):
        seeds = [s for s in profile["train_seeds"]
                 if all(layout.run(run_name(m, s)).is_done() for m in claim.methods)]
        if not seeds:
            continue
        runs = [run_name(m, s) for m in claim.methods for s in seeds]
        res = FolderResults(out=folder, profile={**profile, "methods": list(claim.methods), "train_seeds": seeds},
                            curves={r: read_metrics(layout.run(r).metrics) for r in runs}, evals={}, verify={},
                            records=[], reference={}, stage_rooms=stage_rooms)
        row = finalise(claim.measure(res), len(seeds))
        names = ", ".join(method_name(m) for m in claim.methods)
        row["effect"] += f" ({names} only, {len(seeds)} of {n} seeds; the rest in progress)"
        found[claim.id] = row
    evaluated = [m for m in profile["methods"] if all(
        p.exists() for s in profile["train_seeds"]
        for p in (layout.eval_summary(run_name(m, s)), layout.episodes(run_name(m, s))))]
    ready = [c for c in registered_claims(EVALUATION) if set(c.methods) <= set(evaluated)]
    if ready:
        res = FolderResults(out=folder, profile={**profile, "methods": evaluated}, curves={},
                            evals={run_name(m, s): read_eval_summary(folder, run_name(m, s))
                                   for m in evaluated for s in profile["train_seeds"]},
                            verify={}, records=[], reference={}, stage_rooms=stage_rooms)
        for claim in ready:
            row = finalise(claim.measure(res), n)
            row["effect"] += " (evaluated; the other steps in progress)"
            found[claim.id] = row
    return found


def _where(folder: Path, root: Path) -> str:
    try:
        return f"results/{folder.resolve().relative_to(root.resolve()).as_posix()}/"
    except ValueError:
        return f"{folder.as_posix()}/"


def write_summary(root: Path, folders: list[Path] | None = None) -> dict[str, Any]:
    """Write root/SUMMARY.md, root/summary.{png,pdf} and root/seed_lottery.{png,pdf}; returns the cells by condition.

    `folders`: the conditions' results folders (default: `discover(root)`).
    """
    root = Path(root)
    conds = conditions([Path(f) for f in folders] if folders is not None else discover(root))
    found = {c: _load(c) for c in conds}
    header = ["claim", "the paper", *[c.title for c in conds]]
    rows = []
    for claim in registered_claims():
        cid = claim.id
        cells = []
        for c in conds:
            claims = found[c]
            if claims is None:
                cells.append("not run")
            elif cid not in claims:
                reason = _not_measured(c).get(cid)
                cells.append("in progress" if not c.finished else f"- ({reason})" if reason else "-")
            else:
                x = claims[cid]
                cells.append(f"{x['effect']} {format_ci(x['ci95'])} **{x['verdict']}**")
        rows.append([f"{cid}: {claim.summary_title}", _paper_value(claim, found), *cells])
    lines = ["# The fidelity study: each claim in each condition", "",
             "Generated by `artifact summarize` from the results folders' tables/claims.json. Each cell: this "
             "condition's effect, its 95 % interval and its verdict (*confirmed*: the interval excludes zero in "
             "the paper's direction; *refuted*: it excludes the paper's own effect; *inconclusive*: neither; the "
             "rule of each claim is in the folder's REPORT.md). \"in progress\" marks a condition whose pipeline "
             "has not finished, \"-\" a claim the condition does not measure.", "",
             f"{METHOD_SENTENCE} The authors' networks, one per method, are compared over the same seeded "
             "evaluation episodes with a paired t interval, which covers the evaluation's noise only.", "",
             "| " + " | ".join(header) + " |", "|" + "---|" * len(header),
             *["| " + " | ".join(r) + " |" for r in rows], "",
             "Conditions: " + "; ".join(f"*{c.title}*: {_where(c.folder, root)}"
                                        + (f" ({c.description})" if c.description else "") for c in conds) + ".", "",
             *reproduces(conds, found),
             *[f"- {a}" for a in [recipes_answer([(c.folder, c.short) for c in conds if c.finished and not c.reference])] if a],
             "",
             *_settle_lines(conds, found),
             "![summary](summary.png)", "",
             "Each claim's effect with its 95 % interval, one row per condition; the paper's value dashed "
             "(hollow: a value without an interval).", "",
             *_lottery_section(root, conds),
             *recipes_section([(c.folder, c.short) for c in conds if c.finished and not c.reference],
                              _reference_claims(conds).get(recipes_claim_id())),
             *alongside_summary([(c.short, json.loads((c.folder / "tables" / c.claims_file).read_text()))
                                 for c in conds if c.finished and not c.reference]),
             *crash_section(root, list(dict.fromkeys(c.folder for c in conds)))]
    write_text(root / "SUMMARY.md", "\n".join(lines))
    _figure(root, conds, found)
    return {c.title: v for c, v in found.items() if v is not None}


README_START = "<!-- results: generated by `artifact summarize`; edits here are overwritten -->"
README_END = "<!-- end of results -->"
"""The markers around README's Results block, which `artifact summarize` rewrites."""


def glance(root: Path, folders: list[Path] | None = None) -> list[str]:
    """The findings at a glance: which conditions reproduce the paper's learning curve and Table 1's effect,
    and which recipe made the released ToL, from the same files as SUMMARY.md (README's Results block)."""
    root = Path(root)
    conds = conditions([Path(f) for f in folders] if folders is not None else discover(root))
    found = {c: _load(c) for c in conds}
    lines = reproduces(conds, found)[2:]
    answer = recipes_answer([(c.folder, c.short) for c in conds if c.finished and not c.reference])
    return [*lines, *([f"- {answer}"] if answer else [])]


def write_readme_block(readme: Path, lines: list[str]) -> bool:
    """Replace the text between README_START and README_END in `readme` with `lines`; False where the
    file holds no such block (it is then left as it is)."""
    text = readme.read_text()
    start, end = text.find(README_START), text.find(README_END)
    if start < 0 or end < start:
        return False
    head = text[:start + len(README_START)]
    new = head + "\n" + "\n".join(lines) + "\n" + text[end:]
    if new != text:
        write_text(readme, new)
    return True


def readme_block(readme: Path) -> list[str] | None:
    """The lines README's Results block holds now (None: no block)."""
    text = readme.read_text()
    start, end = text.find(README_START), text.find(README_END)
    if start < 0 or end < start:
        return None
    return text[start + len(README_START):end].strip("\n").split("\n")


def _paper_value(claim: Claim, found: dict[Condition, dict | None]) -> str:
    """The paper's number for a claim, as the conditions' claims state it."""
    for claims in found.values():
        if claims and claim.id in claims:
            return claims[claim.id]["paper"].split(" (")[0] if claim.in_paper else "not measured"
    return "-"


def reproduces(conds: list[Condition], found: dict[Condition, dict | None]) -> list[str]:
    """Lines saying, for each claim with words for what it reproduces (Claim.reproduces: the learning curve,
    Table 1's effect), which conditions reproduce it.

    A condition reproduces a claim when its verdict is confirmed; the others are listed by verdict, with
    their effect, so a reader sees at once where the paper holds and what is still open.
    """
    lines = ["## Which conditions reproduce the paper", ""]
    # The claims that say whether a condition reproduces the paper at all (its learning speed and its result).
    for cid, what in ((c.id, c.reproduces) for c in registered_claims() if c.reproduces):
        by_verdict: dict[str, list[str]] = {"confirmed": [], "refuted": [], "inconclusive": [], "pending": []}
        for c in conds:
            claims = found[c]
            if claims is None or cid not in claims:
                if claims is None or not c.finished:
                    by_verdict["pending"].append(c.short)
                continue  # the claim does not apply to this condition (e.g. no training curve)
            x = claims[cid]
            by_verdict[x["verdict"]].append(f"{c.short} ({x['effect'].split(' (')[0]})")
        parts = [f"reproduced (confirmed) by {'; '.join(by_verdict['confirmed']) or 'no condition'}"]
        parts += [f"{v} in {'; '.join(by_verdict[v])}" for v in ("refuted", "inconclusive") if by_verdict[v]]
        if by_verdict["pending"]:
            parts.append(f"not yet measured in {'; '.join(by_verdict['pending'])}")
        lines.append(f"- {what[0].upper()}{what[1:]}: " + "; ".join(parts) + ".")
    return lines


def _settle_lines(conds: list[Condition], found: dict[Condition, dict | None]) -> list[str]:
    """Per condition, how many seeds would decide each inconclusive claim (a power statement)."""
    items = [f"- {c.short}, {cid}: {x['settle']}." for c in conds for cid, x in (found[c] or {}).items()
             if x.get("verdict") == "inconclusive" and x.get("settle")]
    if not items:
        return []
    return ["## How many seeds would settle the open claims", "",
            "For each inconclusive claim, the number of training seeds per method at which its own 95 % interval "
            "would decide (exclude zero or the paper's effect, or lie inside or wholly outside the margin) with the "
            "stated chance, under the stated assumptions:", "", *items, ""]


# -- the seed lottery ---------------------------------------------------------------------


def _lotteries(conds: list[Condition]) -> list[tuple[Condition, dict[str, Any]]]:
    out = []
    for c in conds:
        path = c.folder / "tables" / LOTTERY_FILE
        if not c.reference and path.exists():
            doc = json.loads(path.read_text())
            if doc.get("methods"):
                out.append((c, doc))
    return out


def _reference_claims(conds: list[Condition]) -> dict[str, dict[str, Any]]:
    """The authors' networks' C2 and C3 (the first condition that holds them)."""
    for c in conds:
        if c.reference and c.finished:
            return {x["id"]: x for x in json.loads((c.folder / "tables" / c.claims_file).read_text())["claims"]}
    return {}


def _lottery_section(root: Path, conds: list[Condition]) -> list[str]:
    lots = _lotteries(conds)
    if not lots:
        return []
    ref = _reference_claims(conds)
    methods = _lottery_methods(lots)
    targets = {m: next(doc["methods"][m]["target"] for _, doc in lots if m in doc["methods"]) for m in methods}
    claim_of = collision_claims()
    lines = ["## The seed lottery: how likely one network per method shows the paper's effect", "",
             "The paper compares one trained network per method. Every (method seed i, E2E seed j) pair of "
             "evaluated networks is one such draw: its collision-rate gap in the unseen rooms over the same seeded "
             "episodes, with the paired 95 % t interval over those episodes (the evaluation's noise, not the "
             "training's). A pair reaches the paper when its gap does, and comes within episode noise of it "
             "when its interval does: "
             + "; ".join(f"{method_name(m)}: {targets[m]['text']}" for m in methods if targets[m]) + ".", ""]
    header = ["condition"]
    for m in methods:
        header += [f"{method_name(m)} pairs", "reach (gap)", "within episode noise", "gaps (pp)"]
    rows = []
    for c, doc in lots:
        row = [c.short]
        for m in methods:
            x = doc["methods"].get(m)
            if x is None:
                row += ["-"] * 4
                continue
            n, gaps = len(x["pairs"]), [p["gap"] for p in x["pairs"]]
            row += [str(n), _share(x["share"], n), _share(x["noise_share"], n), f"{min(gaps):.1f} .. {max(gaps):.1f}"]
        rows.append(row)
    if ref:
        row = [next(c.short for c in conds if c.reference) + ", one network per method"]
        for m in methods:
            x = ref.get(claim_of.get(m, ""))
            if x is None:
                row += ["-"] * 4
                continue
            point, whole = reaches(targets[m], x["value"], *x["ci95"])
            row += ["1", _share(None if point is None else float(point), 1),
                    _share(None if whole is None else float(whole), 1), f"{x['value']:.1f} {format_ci(x['ci95'])}"]
        rows.append(row)
    lines += ["| " + " | ".join(header) + " |", "|" + "---|" * len(header),
              *["| " + " | ".join(r) + " |" for r in rows], ""]
    if ref:
        lines += ["The authors' networks' gaps, for comparison: " + "; ".join(
            f"E2E - {method_name(m)} = {ref[claim_of[m]]['value']:.1f} pp {format_ci(ref[claim_of[m]]['ci95'])}"
            for m in methods if claim_of.get(m) in ref) + " (paired over the episodes of "
            + ", ".join(_where(c.folder, root) for c in conds if c.reference) + ").", ""]
    lines += ["![seed lottery](seed_lottery.png)", "", _lottery_caption(lots), "",
              "Every pair, E2E - method in the unseen rooms (pp) with its 95 % interval over the episodes:", "",
              "| condition | method seed | E2E seed | " + " | ".join(f"E2E - {method_name(m)}" for m in methods) + " |",
              "|---|---|---|" + "---|" * len(methods)]
    for c, doc in lots:
        keys = sorted({(p["seed"], p["e2e_seed"]) for m in methods if m in doc["methods"]
                       for p in doc["methods"][m]["pairs"]})
        for i, j in keys:
            cells = []
            for m in methods:
                p = next((p for p in (doc["methods"].get(m) or {}).get("pairs", [])
                          if (p["seed"], p["e2e_seed"]) == (i, j)), None)
                cells.append("-" if p is None else f"{p['gap']:.1f} {format_ci(p['ci95'])}")
            lines.append(f"| {c.short} | {i} | {j} | " + " | ".join(cells) + " |")
    return [*lines, ""]


def _lottery_methods(lots: list[tuple[Condition, dict[str, Any]]]) -> list[str]:
    """Every method with pairs in some condition, in order of first appearance, but a condition's variants of a
    paper method (its other ToL recipes: they are in "Which training made the released ToL")."""
    variants = {m for c, _ in lots for m, _paper in (_profile(c.folder) or {}).get("variants", ())}
    return list(dict.fromkeys(m for _, doc in lots for m in doc.get("order", doc["methods"]) if m not in variants))


def _share(share: float | None, n: int) -> str:
    return "-" if share is None else f"{round(share * n)} ({100 * share:.0f} %)"


def _lottery_caption(lots: list[tuple[Condition, dict[str, Any]]]) -> str:
    episodes = "; ".join(f"{c.short}: {doc['episodes']:,} episodes per network in {len(doc['unseen'])} unseen rooms"
                         for c, doc in lots)
    return ("Seed lottery. Each dot is one pair of trained networks (method seed i, E2E seed j) of a condition: "
            "E2E's collision rate minus the method's in the unseen rooms, in percentage points, over the same "
            f"paired evaluation episodes ({episodes}); the bar is its paired 95 % t interval over those episodes. "
            "Dashed red: the paper's value (ToL: its Table 1 gain; FT: the +-"
            f"{EQUIVALENCE_MARGIN:.0f} pp band of 'about as safe', shaded). Green: the authors' released networks "
            "with their interval.")


def _lottery_figure(root: Path, conds: list[Condition]) -> None:
    lots = _lotteries(conds)
    if not lots:
        return
    ref = _reference_claims(conds)
    methods = _lottery_methods(lots)
    claim_of = collision_claims()
    fig, axes = plt.subplots(1, len(methods), figsize=(5.6 * len(methods), 1.0 * len(lots) + 2.4), sharey=True,
                             squeeze=False)
    n_pairs = [max(len(x["pairs"]) for x in doc["methods"].values()) for _, doc in lots]
    titles = [f"{c.short.strip('`')}\n{n} pair{'s' if n > 1 else ''}" for (c, _), n in zip(lots, n_pairs, strict=True)]
    for ax, m in zip(axes[0], methods, strict=True):
        for y, (_, doc) in enumerate(lots):
            x = doc["methods"].get(m)
            if x is None:
                continue
            pairs = x["pairs"]
            offsets = np.linspace(-0.3, 0.3, len(pairs)) if len(pairs) > 1 else np.zeros(1)
            for dy, p in zip(offsets, pairs, strict=True):
                color = "#1f77b4" if p["reaches"] else "0.35"
                ax.errorbar([p["gap"]], [y + dy], xerr=[[p["gap"] - p["ci95"][0]], [p["ci95"][1] - p["gap"]]],
                            fmt="o", ms=3.5, color=color, lw=0.8, capsize=1.5)
        target = next(doc["methods"][m]["target"] for _, doc in lots if m in doc["methods"])
        if target and target["kind"] == "at least":
            ax.axvline(target["value"], color="#d62728", ls="--", lw=1.2,
                       label=f"the paper: {target['value']:.1f} pp")
        elif target:
            ax.axvspan(-target["value"], target["value"], color="#d62728", alpha=0.08, lw=0)
            for v in (-target["value"], target["value"]):
                ax.axvline(v, color="#d62728", ls="--", lw=1.0)
            ax.plot([], [], color="#d62728", ls="--", label=f"the paper's margin: ±{target['value']:.0f} pp")
        r = ref.get(claim_of.get(m, ""))
        if r is not None:
            ax.axvspan(r["ci95"][0], r["ci95"][1], color="#2ca02c", alpha=0.25, lw=0)
            ax.axvline(r["value"], color="#2ca02c", lw=1.5, label=f"the authors' networks: {r['value']:.1f} pp")
        ax.axvline(0, color="0.6", lw=0.6)
        ax.set_xlabel(f"E2E - {method_name(m)} collision rate in the unseen rooms (pp)")
        ax.set_title(f"{method_name(m)} seed i vs E2E seed j: every pair")
        ax.set_yticks(range(len(titles)), titles, fontsize=9)
        ax.set_ylim(len(titles) - 0.5, -0.5)
        ax.grid(axis="x", lw=0.3, alpha=0.5)
        ax.errorbar([], [], xerr=[], fmt="o", ms=3.5, color="#1f77b4", lw=0.8, label="a pair that reaches the paper")
        ax.errorbar([], [], xerr=[], fmt="o", ms=3.5, color="0.35", lw=0.8, label="a pair that does not")
    axes[0][0].set_ylabel("condition (one dot per pair of networks)")
    handles, labels = [], []
    for ax in axes[0]:
        for h, label in zip(*ax.get_legend_handles_labels(), strict=True):
            if label not in labels:
                handles.append(h)
                labels.append(label)
    fig.legend(handles, labels, loc="lower center", ncol=3, fontsize=8, frameon=False, bbox_to_anchor=(0.5, -0.02))
    fig.tight_layout(rect=(0, 0.08, 1, 1))
    save_figure(fig, root, "seed_lottery")


# -- the claims figure ---------------------------------------------------------------------


def _figure(root: Path, conds: list[Condition], found: dict[Condition, dict | None]) -> None:
    """One panel per part of each claim with panels (Claim.panels): each condition's effect with its interval, the
    paper's value dashed."""
    def paper_value(claim: Claim, part: int | None) -> float | None:
        # The paper's value as the conditions' claims recorded it (Table 1's depends on their unseen rooms),
        # else the claim's own.
        recorded = next((c[claim.id]["paper_effect"] for c in found.values() if c and claim.id in c
                         and c[claim.id].get("paper_effect") is not None), None)
        value = recorded if recorded is not None else claim.paper([])
        return value if part is None or value is None else value[part]

    panels = [(claim, label, None if len(claim.panels) == 1 else part)
              for claim in registered_claims() for part, label in enumerate(claim.panels)]
    fig, axes = plt.subplots(1, len(panels), figsize=(3.2 * len(panels), 0.5 * len(conds) + 1.6), sharey=True,
                             squeeze=False)
    axes = axes[0]
    for ax, (spec, label, part) in zip(axes, panels, strict=True):
        cid, paper = spec.id, paper_value(spec, part)
        for y, c in enumerate(conds):
            claim = (found[c] or {}).get(cid)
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
        if paper is not None:
            ax.axvline(paper, color="#d62728", ls="--", lw=1, label="the paper")
        if spec.difference:
            ax.axvline(0, color="0.6", lw=0.6)
        ax.set_xlabel(label, fontsize=8)
        ax.set_yticks(range(len(conds)), [c.short.strip("`") for c in conds], fontsize=8)
        ax.set_ylim(len(conds) - 0.5, -0.5)
    axes[0].legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    save_figure(fig, root, "summary")
    _lottery_figure(root, conds)


def _value(claim: dict[str, Any], part: int | None) -> float | None:
    value = claim.get("value")
    return value if part is None or value is None else value[part]
