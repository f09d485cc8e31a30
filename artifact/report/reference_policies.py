"""The authors' released networks as reference rows: their evaluation in this world, and their claims.

The authors released one network per method, each trained once in their build. Their claims here
compare those three networks on the same seeded episodes (a paired comparison): the interval is a
t interval over the episodes and covers the evaluation's noise only, not the spread between training
runs that the paper's claims are about. It says whether the released networks differ, not whether
the methods do. The claims measured for them are those whose record says how (Claim.released,
claims.py).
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
    """The released-network claims (Claim.released) of the authors' networks `methods` holds: per-episode
    differences E2E - the claim's other method's collisions, in pp."""
    coll = {m: episode_collisions(out, run_name(m), unseen) for m in methods}
    if len({len(v) for v in coll.values()}) > 1:
        raise ValueError(f"{out}: the authors' networks were not evaluated on the same episodes")
    claims = [c for c in rules.registered_claims() if c.released is not None and set(c.methods) <= set(methods)]
    return {c.id: rules.Samples({"episodes": 100 * (coll[base] - coll[x])}, ({"episodes": 1.0},), over="episodes",
                                labels=(f"{method_name(base)} - {method_name(x)} (pp)",), decide=c.decider(unseen))
            for c in claims for base, x in [c.methods]}


def measure_reference_claims(out: Path, unseen: list[str], methods: list[str] = METHODS) -> list[dict[str, Any]]:
    """The released-network claims for the authors' networks (those of `methods` the folder holds), to
    tables/authors_claims.json."""
    samples = reference_samples(out, unseen, list(methods))
    claims = [rules.get_claim(cid).measure_released(s, unseen) for cid, s in samples.items()]
    write_json(Path(out) / "tables" / CLAIMS_FILE, {"profile": "authors' networks", "claims": claims})
    return claims
