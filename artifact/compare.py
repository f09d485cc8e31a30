"""Compare two results folders of one profile: what `artifact compare` prints.

Every weight, episode table, verification result, table and figure of the reference is set
beside the candidate's, file by file (compare_files.py: byte-identical, equal once paths and times
are left out, numbers within a tolerance, or different with the file, row or key, column and both
values). Not compared: steps/ and manifest.json (times, machine, code version) and wandb's folders.

The verdict (verdict.py): REPRODUCED when every file matches. Same seeds give the same bits only
on the same CPU type (torch and PhysX choose their float kernels by the CPU's vector features), so
where the two manifests record different CPU types, or the reference records none, a run whose
tables all match is REPRODUCED IN ITS TABLES, its differing files listed. Where the tables differ
too (the trainings diverged), the claims decide (statistical.py): each claim's effect in the
candidate is tested against the reference's over the spread between training seeds, and the
candidate is REPRODUCED STATISTICALLY when every claim passes with the reference's verdict.
`exact` asks for every file. Otherwise NOT REPRODUCED.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from safenav_recipes.errors import InputError

from .compare_files import (
    EXTRA,
    INFORMATIONAL,
    KINDS,
    MISSING,
    Difference,
    Item,
    Tolerance,
    compare_file,
    inventory,
)
from .statistical import compare_statistically
from .verdict import Comparison, format_comparison


class CompareError(InputError):
    """A folder that cannot be compared (missing, not a results folder, another profile)."""


def check_results_folder(path: str | Path, role: str) -> dict[str, Any]:
    """The manifest of a results folder of `artifact reproduce-all`; CompareError names what is wrong."""
    p = Path(path)
    if not p.exists():
        raise CompareError(f"{role} {p}: no such folder")
    if not p.is_dir():
        raise CompareError(f"{role} {p}: not a folder")
    manifest = p / "manifest.json"
    try:
        doc = json.loads(manifest.read_text())
        name = doc["profile"]["name"]
    except FileNotFoundError:
        raise CompareError(f"{role} {p}: not a results folder of artifact reproduce-all (no manifest.json)") from None
    except (json.JSONDecodeError, KeyError, TypeError):
        raise CompareError(f"{role} {manifest}: not a manifest of artifact reproduce-all (no profile name)") from None
    if not isinstance(name, str):
        raise CompareError(f"{role} {manifest}: profile name is not text")
    return doc


def compare_folders(reference: str | Path, candidate: str | Path, tolerance: Tolerance | None = None,
                    progress: bool | None = None, exact: bool = False) -> Comparison:
    """Compare every file of two results folders of one profile.

    `progress`: a bar on stderr (None: only when stderr is a terminal). `exact`: reproduced only when every
    file matches, also where the folders were made on different CPU types.
    """
    ref, cand = Path(reference), Path(candidate)
    tolerance = tolerance or Tolerance()
    ref_doc = check_results_folder(ref, "reference")
    cand_doc = check_results_folder(cand, "candidate")
    name, other = ref_doc["profile"]["name"], cand_doc["profile"]["name"]
    if name != other:
        raise CompareError(f"reference {ref} holds profile {name!r} but candidate {cand} holds {other!r}; "
                           "compare folders of one profile")
    want, have = inventory(ref), inventory(cand)
    if not any(k not in INFORMATIONAL for k in want.values()):
        raise CompareError(f"reference {ref}: holds no weights, episodes, verification results or tables")
    order = {k: i for i, k in enumerate(KINDS)}
    files = sorted(set(want) | set(have), key=lambda f: (order[want.get(f) or have[f]], f))
    from tqdm import tqdm

    items = []
    for rel in tqdm(files, desc="compare", unit="file", disable=(None if progress is None else not progress),
                    leave=False):
        kind = want.get(rel) or have[rel]
        if rel not in have:
            items.append(Item(kind, rel, MISSING, kind not in INFORMATIONAL, note="not in the candidate"))
        elif rel not in want:
            items.append(Item(kind, rel, EXTRA, False, note="not in the reference"))
        else:
            items.append(compare_file(kind, ref / rel, cand / rel, tolerance, rel))
    machines = {"reference": ref_doc.get("machine"), "candidate": cand_doc.get("machine")}
    cmp = Comparison(str(ref), str(cand), name, tolerance, items, machines, _claim_verdicts(ref, cand), exact)
    if cmp.needs_statistics:
        cmp.statistical = compare_statistically(ref, cand, ref_doc["profile"], cand_doc["profile"])
    return cmp


def _claim_verdicts(ref: Path, cand: Path) -> dict[str, list[str | None]]:
    """Claim id -> [reference verdict, candidate verdict], for the claims of the reference's claims.json."""
    from .report.claims import CLAIMS_FILE

    found = []
    for folder in (ref, cand):
        try:
            doc = json.loads((folder / "tables" / CLAIMS_FILE).read_text())
            found.append({c["id"]: c.get("verdict") for c in doc["claims"]})
        except (OSError, ValueError, KeyError, TypeError):
            found.append(None)
    if found[0] is None:
        return {}
    return {cid: [v, (found[1] or {}).get(cid)] for cid, v in found[0].items()}


__all__ = ["CompareError", "Comparison", "Difference", "Item", "Tolerance", "check_results_folder", "compare_file",
           "compare_folders", "format_comparison"]
