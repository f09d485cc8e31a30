"""SUMMARY.md's "Which training made the released ToL": every ToL recipe a condition trains, its weights set
against the released ToL's (report.weights) and its C2 and seed lottery (report.claims, report.lottery).

A recipe is a curriculum: a folder's ToL method trains its profile's curriculum for "tol", and each of its
variants of ToL (profile `variants`) another one. Every number is read from the folders' tables/.
"""

from __future__ import annotations

import json
import tomllib
from pathlib import Path
from typing import Any

from .claims import CLAIMS_FILE, registered_claims
from .lottery import LOTTERY_FILE
from .weights import LAYERS, WEIGHTS_FILE


def recipes_claim_id() -> str:
    """The claim measured again for each recipe of ToL (Claim.variant_of, claims.py): C2."""
    return next(c.id for c in registered_claims() if c.variant_of == "tol")


def _recipe_methods(profile: dict[str, Any]) -> list[tuple[str, str]]:
    """(method, curriculum) of each ToL recipe the profile trains: ToL itself, then its variants."""
    curricula = dict(profile.get("curricula", ()))
    variants = [m for m, paper in profile.get("variants", ()) if paper == "tol"]
    methods = [m for m in ["tol", *variants] if m in profile["methods"]]
    return [(m, curricula.get(m, m)) for m in methods]


def _description(curriculum: str, folder: Path) -> str:
    """A curriculum's own one-line description (its file: the study's copy, else the shipped one)."""
    from safenav_recipes.curriculum import METHODS, curriculum_path

    own = folder / "study" / "curricula" / f"{curriculum}.toml"
    path = own if own.is_file() else curriculum_path(curriculum) if curriculum in METHODS else None
    if path is None:
        return ""
    return str(tomllib.loads(path.read_text()).get("description", ""))


def recipe_rows(folder: Path, short: str) -> list[dict[str, Any]]:
    """One row per ToL recipe of a finished folder: weights against the released ToL, C2, the lottery."""
    tables = folder / "tables"
    try:
        profile = json.loads((folder / "manifest.json").read_text())["profile"]
        claims = json.loads((tables / CLAIMS_FILE).read_text())
        weights = json.loads((tables / WEIGHTS_FILE).read_text())
    except (OSError, ValueError, KeyError):
        return []
    lottery = json.loads((tables / LOTTERY_FILE).read_text()) if (tables / LOTTERY_FILE).exists() else {}
    c2 = {"tol": next((c for c in claims["claims"] if c["id"] == recipes_claim_id()), None)}
    c2 |= {c["method"]: c for c in claims.get("variants", [])}
    rows = []
    for method, curriculum in _recipe_methods(profile):
        w = weights["methods"].get(method)
        if w is None:
            continue
        lot = (lottery.get("methods") or {}).get(method, {})
        rows.append({"condition": short, "method": method, "curriculum": curriculum,
                     "description": _description(curriculum, folder), "spread": w["spread"],
                     "released": w.get("released"), "compared": next(iter(w["runs"].values()))["compared"]["checkpoint"],
                     "c2": c2.get(method), "pairs": len(lot.get("pairs", [])),
                     "reach": sum(bool(p["reaches"]) for p in lot.get("pairs", []))})
    return rows


def recipes_section(folders: list[tuple[Path, str]], released_c2: dict[str, Any] | None) -> list[str]:
    """The section, from the finished folders that train ToL recipes beside ToL."""
    rows = [r for folder, short in folders for r in recipe_rows(folder, short)
            if len(_recipe_methods(json.loads((folder / "manifest.json").read_text())["profile"])) > 1]
    if not rows:
        return []
    released = next((r["released"]["norms"] for r in rows if r["released"]), None)
    from .markdown import format_ci

    header = ["condition", "recipe (curriculum)", *[f"{k} norm" for k in LAYERS], "released ToL within 3 sd",
              f"{recipes_claim_id()}: E2E - ToL (pp)", "pairs reaching the paper's gain"]
    body = []
    for r in rows:
        norms = [f"{r['spread'][k]['mean']:.2f} [{r['spread'][k]['min']:.2f}, {r['spread'][k]['max']:.2f}]"
                 for k in LAYERS]
        match = "-" if not r["released"] or r["released"]["matches"] is None else (
            ("**yes**" if r["released"]["matches"] else "no") + " (z " + ", ".join(
                f"{r['released']['z'][k]:+.1f}" for k in LAYERS) + ")")
        c2 = "-" if r["c2"] is None else f"{r['c2']['effect'].split(' = ')[-1]} {format_ci(r['c2']['ci95'])} " \
                                         f"**{r['c2']['verdict']}**"
        body.append([r["condition"], f"`{r['curriculum']}`: {r['description']}", *norms, match, c2,
                     f"{r['reach']} of {r['pairs']}"])
    if released is not None:
        ref = "-" if released_c2 is None else f"{released_c2['value']:.1f} pp {format_ci(released_c2['ci95'])}"
        body.append(["the authors' released ToL", "unknown", *[f"{released[k]:.2f}" for k in LAYERS], "-", ref, "-"])
    lines = ["## Which training made the released ToL", "",
             "Each ToL recipe trained beside E2E and FT, its hidden layers' weight norms (mean [min, max] over "
             "training seeds, of the network compared with the released ones: the one the authors' checkpoint "
             "rule saved last with their learner, each run's best with this artifact's) set against the released "
             f"ToL's, and what it does to Table 1's effect ({recipes_claim_id()}) and to the seed lottery. The "
             "released ToL matches a recipe when each of its four norms lies within 3 standard deviations over "
             "seeds of the recipe's mean (`artifact weights` reads any network the same way; docs/fidelity.md).", "",
             "| " + " | ".join(header) + " |", "|" + "---|" * len(header), *["| " + " | ".join(b) + " |" for b in body],
             ""]
    return [*lines, _answer(rows), ""]


def _answer(rows: list[dict[str, Any]]) -> str:
    matched = [r for r in rows if r["released"] and r["released"]["matches"]]
    if not matched:
        return ("Which training made the released ToL: no ToL recipe trained here matches its weights in all four "
                "hidden layers.")
    return ("Which training made the released ToL: its weights match " + "; ".join(
        f"`{r['curriculum']}` in {r['condition']}, whose ToL "
        + (f"collides {r['c2']['effect'].split(' = ')[-1]} less than E2E ({r['c2']['id']} {r['c2']['verdict']})"
           if r["c2"] else f"has no {recipes_claim_id()} measured") for r in matched) + ".")


def recipes_answer(folders: list[tuple[Path, str]]) -> str:
    """The section's one-sentence answer (README's Results block), or "" where no folder trains ToL recipes."""
    rows = [r for folder, short in folders for r in recipe_rows(folder, short)
            if len(_recipe_methods(json.loads((folder / "manifest.json").read_text())["profile"])) > 1]
    return _answer(rows) if rows else ""
