"""The authors' released networks as reference rows: their evaluation in this world, and their claims.

The authors released one network per method, each trained once in their build. Their claims here
compare those three networks on the same seeded episodes (a paired comparison): the interval is a
t interval over the episodes and covers the evaluation's noise only, not the spread between training
runs that the paper's claims are about. It says whether the released networks differ, not whether
the methods do.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from safenav_recipes.atomic import write_json

from ..layout import REFERENCE_METHODS as METHODS
from ..layout import ResultsDir
from ..layout import reference_model as policy_name  # noqa: F401 (the name this module gave it)
from ..layout import reference_run as run_name
from ..paper_numbers import method_name
from . import claims as rules
from .data import episode_collisions

CLAIMS_FILE = "authors_claims.json"


def present(out: Path) -> bool:
    return all(ResultsDir(out).episodes(run_name(m)).exists() for m in METHODS)


def reference_samples(out: Path, unseen: list[str], methods: list[str]) -> dict[str, rules.Samples]:
    """C2 and C3 of the authors' networks `methods` holds: per-episode differences E2E - ToL (FT), in pp."""
    coll = {m: episode_collisions(out, run_name(m), unseen) for m in methods}
    if len({len(v) for v in coll.values()}) > 1:
        raise ValueError(f"{out}: the authors' networks were not evaluated on the same episodes")
    paper = rules.paper_unseen_gain("tol", unseen)
    m = rules.EQUIVALENCE_MARGIN
    decide = {"tol": lambda iv: rules.directional(iv[0][0], iv[0][1], 0.0 if paper is None else paper),
              "ft": lambda iv: rules.within(iv[0][0], iv[0][1], -m, m)}
    return {cid: rules.Samples({"episodes": 100 * (coll["e2e"] - coll[x])}, ({"episodes": 1.0},), decide[x],
                               over="episodes", labels=(f"E2E - {method_name(x)} (pp)",))
            for cid, x in (("C2", "tol"), ("C3", "ft")) if {"e2e", x} <= set(methods)}


def measure_reference_claims(out: Path, unseen: list[str], methods: list[str] = METHODS) -> list[dict[str, Any]]:
    """C2 and C3 for the authors' networks (those of `methods` the folder holds), to tables/authors_claims.json."""
    samples = reference_samples(out, unseen, list(methods))
    claims = []
    if "C2" in samples:
        paper = rules.paper_unseen_gain("tol", unseen)
        iv = samples["C2"].intervals()[0]
        claims.append({"id": "C2", "claim": "ToL collides less than E2E in the unseen rooms (the released networks)",
                       "paper": f"E2E - ToL = {paper:.1f} pp", "effect": f"E2E - ToL = {iv.effect:.1f} pp",
                       "value": iv.effect, "ci95": [iv.low, iv.high],
                       "verdict": samples["C2"].decide([(iv.low, iv.high)]), "paper_effect": paper,
                       "rule": "paired t interval over episodes; interval above 0: confirmed; below the paper's "
                               "effect: refuted", "note": "one network per method: the interval is over episodes only"})
    if "C3" in samples:
        iv = samples["C3"].intervals()[0]
        m = rules.EQUIVALENCE_MARGIN
        claims.append({"id": "C3", "claim": "FT is about as safe as E2E in the unseen rooms (the released networks)",
                       "paper": f"E2E - FT = {rules.paper_unseen_gain('ft', unseen):.1f} pp",
                       "effect": f"E2E - FT = {iv.effect:.1f} pp", "value": iv.effect, "ci95": [iv.low, iv.high],
                       "verdict": samples["C3"].decide([(iv.low, iv.high)]),
                       "rule": f"paired t interval over episodes; interval inside +-{m:.0f} pp: confirmed",
                       "note": "one network per method: the interval is over episodes only"})
    for c in claims:
        c["settle"] = ""
    write_json(Path(out) / "tables" / CLAIMS_FILE, {"profile": "authors' networks", "claims": claims})
    return claims
