"""Further checkpoints of every run (profile `also_evaluate`), set beside the profile's `eval_model`.

Each run of such a folder is evaluated twice on the same seeded episodes: its eval_model (eval/<run>/)
and each further checkpoint (eval-<model>/<run>/). The claims that read the evaluations (claims.py's
EVALUATION claims: C2 and C3) are measured again with the further checkpoint's numbers, by the same
rules and intervals, and the report says whether the choice of checkpoint moves a verdict. For
"authors-rule" that is the question whether the artifact's own checkpoint choice, rather than the network,
makes a difference to the paper's claims.
"""

from __future__ import annotations

import dataclasses
import json
from typing import Any

import numpy as np

from ..layout import ResultsDir
from . import claims as claim_rules
from .data import FolderResults

DESCRIPTIONS = {
    "authors-rule": "the network the authors' checkpoint rule saved last: their code saves the network whenever the "
                    "success over the last 100 ended episodes (timeouts left out, checked every 100 episodes) is "
                    "at least 0.70 for E2E or 0.75 in a curriculum's last stage and at least the best so far; "
                    "their released networks are such networks",
    "last": "the network at the end of training",
}
"""What a further checkpoint is, for the report (a stem not listed is named as it is)."""


def read_alongside(res: FolderResults) -> dict[str, dict[str, dict[str, dict[str, Any]] | None]]:
    """model -> run -> its evaluation rows by room (None: the run saved no such network)."""
    layout = ResultsDir(res.out)
    found: dict[str, dict[str, dict[str, dict[str, Any]] | None]] = {}
    for model in res.profile.get("also_evaluate", ()):
        runs = {}
        for m in res.methods:
            for run in res.runs(m):
                doc = json.loads(layout.eval_summary(run, model).read_text())
                runs[run] = None if doc.get("saved") is False else {row["room"]: row for row in doc["summary"]}
        found[model] = runs
    return found


def _saved_at(res: FolderResults, run: str, model: str) -> dict[str, Any] | None:
    """Where in training the network was saved (step and rolling success), from the run's done.json."""
    done = json.loads(ResultsDir(res.out).run(run).done.read_text())
    if model == "authors-rule":
        return (done.get("authors_rule") or {}).get("saved")
    if model == "last":
        return {"step": done.get("steps"), "rolling_success": done.get("final", {}).get("rolling_success")}
    return None


def _best_at(res: FolderResults, run: str) -> dict[str, Any] | None:
    """The eval_model's step and rolling success, where it is the best checkpoint (best-1)."""
    if res.profile.get("eval_model", "best") != "best":
        return None
    best = json.loads(ResultsDir(res.out).run(run).done.read_text()).get("best") or []
    return next(({"step": b["step"], "rolling_success": b["rolling_success"]} for b in best
                 if b["file"] == "best-1.pt"), None)


def compare_checkpoints(res: FolderResults, claims: list[dict[str, Any]]) -> dict[str, dict[str, Any]]:
    """Per further checkpoint: its runs (where saved, unseen-room collisions beside the eval_model's) and the
    evaluation claims measured with it, each beside the folder's own verdict (`claims`)."""
    own = {c["id"]: c for c in claims}
    out = {}
    for model, evals in read_alongside(res).items():
        runs = []
        for m in res.methods:
            for run in res.runs(m):
                rows = evals[run]
                runs.append({"run": run, "method": m, "eval_model": _best_at(res, run),
                             "saved": _saved_at(res, run, model),
                             "unseen_collision": {
                                 "eval_model": 100 * float(np.mean([res.evals[run][r]["collision_rate"]
                                                                    for r in res.unseen])),
                                 model: None if rows is None else
                                 100 * float(np.mean([rows[r]["collision_rate"] for r in res.unseen]))}})
        missing = [r["run"] for r in runs if evals[r["run"]] is None]
        measured = []
        if not missing:
            other = dataclasses.replace(res, evals=evals, checkpoint=model)
            # Only the claims read from the test-room evaluations change with the checkpoint evaluated.
            evaluated = {c.id for c in claim_rules.registered_claims(claim_rules.EVALUATION)}
            samples = {cid: s for cid, s in claim_rules.claim_samples(other).items() if cid in evaluated}
            for c in claim_rules.measure_claims(other, settle=False, samples=samples):
                mine = own.get(c["id"])
                measured.append({**c, "eval_model_verdict": None if mine is None else mine["verdict"],
                                 "moved": mine is not None and mine["verdict"] != c["verdict"]})
        out[model] = {"runs": runs, "missing": missing, "claims": measured}
    return out


def _fmt(x: dict[str, Any] | None) -> str:
    if not x or x.get("step") is None:
        return "-"
    success = x.get("rolling_success")
    return f"{x['step'] / 1e6:.2f}M" + ("" if success is None else f" ({100 * success:.0f} %)")


def alongside_lines(found: dict[str, dict[str, Any]], eval_model: str) -> list[str]:
    """REPORT.md's section on the further checkpoints (none: no lines)."""
    from .markdown import format_ci

    lines: list[str] = []
    for model, got in found.items():
        what = DESCRIPTIONS.get(model, f"checkpoint `{model}`")
        lines += [f"## Another checkpoint: `{model}`", "",
                  f"Each run is also evaluated with {what}, on the same seeded episodes as `{eval_model}`.", "",
                  f"| run | `{eval_model}` saved at | `{model}` saved at | unseen collisions, `{eval_model}` (%) "
                  f"| unseen collisions, `{model}` (%) |", "|---|---|---|---|---|"]
        for r in got["runs"]:
            c = r["unseen_collision"]
            other = "no network saved" if c[model] is None else f"{c[model]:.1f}"
            lines.append(f"| {r['run']} | {_fmt(r['eval_model'])} | {_fmt(r['saved'])} | {c['eval_model']:.1f} "
                         f"| {other} |")
        lines += ["", "Saved at: the training step, with the rolling success the rule saw then.", ""]
        if got["missing"]:
            lines += [f"The claims cannot be measured with `{model}`: {', '.join(got['missing'])} saved no such "
                      "network.", ""]
            continue
        lines += [f"| | claim | with `{eval_model}` | with `{model}` | 95 % CI | verdict |", "|---|---|---|---|---|---|"]
        for c in got["claims"]:
            lines.append(f"| {c['id']} | {c['claim']} | {c['eval_model_verdict'] or '-'} | {c['effect']} | "
                         f"{format_ci(c['ci95'])} | **{c['verdict']}** |")
        moved = [c for c in got["claims"] if c["moved"]]
        lines += ["", (f"The choice of checkpoint moves no claim: {', '.join(c['id'] for c in got['claims'])} keep "
                       "their verdicts." if not moved else
                       "The choice of checkpoint moves " + "; ".join(
                           f"{c['id']} from {c['eval_model_verdict']} to {c['verdict']}" for c in moved) + "."), ""]
    return lines



def summary_lines(folders: list[tuple[str, dict[str, Any]]]) -> list[str]:
    """SUMMARY.md's section: per folder (its short name, its claims.json) that evaluated further checkpoints,
    the evaluation claims under the eval_model and under each further checkpoint."""
    rows = []
    for name, doc in folders:
        own = {c["id"]: c for c in doc["claims"]}
        for model, got in doc.get("alongside", {}).items():
            if got["missing"]:
                rows.append(f"| {name} | `{model}` | - | not measured: {', '.join(got['missing'])} saved no such "
                            "network | |")
                continue
            for c in got["claims"]:
                mine = own[c["id"]]
                rows.append(f"| {name} | `{model}` | {c['id']}: {mine['effect']} **{mine['verdict']}** | "
                            f"{c['effect']} **{c['verdict']}** | {'yes' if c['moved'] else 'no'} |")
    if not rows:
        return []
    return ["## Which checkpoint is tested", "",
            "The artifact tests each run's `best` network (the highest rolling success in the last stage). Where "
            "a condition also evaluated another checkpoint of every run on the same episodes (for the authors' "
            f"learner: {DESCRIPTIONS['authors-rule']}), the claims read from the evaluations, measured with each:", "",
            "| condition | checkpoint | with `best` | with the other checkpoint | verdict moved |",
            "|---|---|---|---|---|", *rows, ""]
