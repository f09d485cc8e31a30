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
from . import claims as rules
from .data import episode_collisions
from .statistics import paired_episode_diff

CLAIMS_FILE = "authors_claims.json"


def present(out: Path) -> bool:
    return all(ResultsDir(out).episodes(run_name(m)).exists() for m in METHODS)


def measure_reference_claims(out: Path, unseen: list[str]) -> list[dict[str, Any]]:
    """C2 and C3 for the authors' three networks, written to tables/authors_claims.json."""
    coll = {m: episode_collisions(out, run_name(m), unseen) for m in METHODS}
    if len({len(v) for v in coll.values()}) != 1:
        raise ValueError(f"{out}: the authors' networks were not evaluated on the same episodes")
    claims = []
    paper = rules.paper_unseen_gain("tol", unseen)
    eff, lo, hi = paired_episode_diff(coll["e2e"], coll["tol"])
    verdict = rules.directional(lo, hi, paper)
    claims.append({"id": "C2", "claim": "ToL collides less than E2E in the unseen rooms (the released networks)",
                   "paper": f"E2E - ToL = {paper:.1f} pp", "effect": f"E2E - ToL = {eff:.1f} pp", "value": eff,
                   "ci95": [lo, hi], "verdict": verdict, "paper_effect": paper,
                   "rule": "paired t interval over episodes; interval above 0: confirmed; below the paper's effect: "
                           "refuted", "note": "one network per method: the interval is over episodes only"})
    eff, lo, hi = paired_episode_diff(coll["e2e"], coll["ft"])
    m = rules.EQUIVALENCE_MARGIN
    claims.append({"id": "C3", "claim": "FT is about as safe as E2E in the unseen rooms (the released networks)",
                   "paper": f"E2E - FT = {rules.paper_unseen_gain('ft', unseen):.1f} pp",
                   "effect": f"E2E - FT = {eff:.1f} pp", "value": eff, "ci95": [lo, hi],
                   "verdict": rules.within(lo, hi, -m, m),
                   "rule": f"paired t interval over episodes; interval inside +-{m:.0f} pp: confirmed",
                   "note": "one network per method: the interval is over episodes only"})
    for c in claims:
        c["settle"] = ""
    write_json(Path(out) / "tables" / CLAIMS_FILE, {"profile": "authors' networks", "claims": claims})
    return claims
