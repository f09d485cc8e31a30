"""The seed lottery: how likely one trained network per method shows the paper's effect.

The paper compares one training run's networks per method at a time. With seeds, every
(method seed i, E2E seed j) pair of evaluated networks is one such draw: its collision-rate gap
E2E - method over the unseen rooms, paired over the same seeded evaluation episodes, with the
paired t interval over those episodes (the evaluation's noise, not the training's). The lottery
counts how many pairs reach the paper's claim: ToL's gap at least the paper's Table 1 gain, FT's
gap within the equivalence margin; and how many come within the evaluation's noise of it (their
episode interval reaches the gain, or meets the margin).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from safenav_recipes.atomic import write_json

from ..paper_numbers import method_name
from .claims import EQUIVALENCE_MARGIN, paper_unseen_gain
from .data import FolderResults, episode_collisions
from .statistics import paired_episode_diff
from .tables import write_table

LOTTERY_FILE = "seed_lottery.json"
"""tables/seed_lottery.json: every pair's gap, read by the summary across folders."""

CAPTION = ("Seed lottery: every (method seed i, E2E seed j) pair of evaluated networks, its collision-rate gap "
           "E2E - method in the unseen rooms (pp) over the same N paired episodes, with the paired 95 % t "
           "interval over those episodes. \"Reaches\": ToL's gap at least the paper's gain; FT's gap within "
           "+-M pp of E2E's. \"Within noise\": the interval does (its upper end reaches the gain; it meets the "
           "margin).")


def target(method: str, unseen: list[str]) -> dict[str, Any] | None:
    """What a pair must show to reach the paper's claim for `method`: ToL's gain or FT's margin."""
    if method == "tol":
        gain = paper_unseen_gain("tol", unseen)
        return None if gain is None else {"kind": "at least", "value": gain,
                                          "text": f"E2E - ToL >= {gain:.1f} pp (the paper's gain)"}
    if method == "ft":
        return {"kind": "within", "value": EQUIVALENCE_MARGIN,
                "text": f"|E2E - FT| <= {EQUIVALENCE_MARGIN:.0f} pp (the paper's 'about as safe')"}
    return None


def reaches(t: dict[str, Any] | None, gap: float, lo: float, hi: float) -> tuple[bool | None, bool | None]:
    """(the gap reaches the target, its episode interval does); None where there is no target."""
    if t is None:
        return None, None
    if t["kind"] == "at least":
        return gap >= t["value"], hi >= t["value"]
    return abs(gap) <= t["value"], lo <= t["value"] and hi >= -t["value"]


def seed_lottery(res: FolderResults) -> dict[str, Any]:
    """Every (method seed, E2E seed) pair's unseen-room gap, per method other than E2E; writes the table."""
    if "e2e" not in res.methods or not res.unseen:
        return {"methods": {}}
    episodes = {run: episode_collisions(res.out, run, res.unseen) for m in res.methods for run in res.runs(m)}
    out: dict[str, Any] = {"unseen": res.unseen, "methods": {}}
    rows = []
    n_episodes = 0
    for m in [m for m in res.methods if m != "e2e"]:
        t = target(dict(res.profile.get("variants", ())).get(m, m), res.unseen)  # a ToL recipe: ToL's target
        pairs = []
        for i, run in zip(res.profile["train_seeds"], res.runs(m), strict=True):
            for j, e2e in zip(res.profile["train_seeds"], res.runs("e2e"), strict=True):
                gap, lo, hi = paired_episode_diff(episodes[e2e], episodes[run])
                point, whole = reaches(t, gap, lo, hi)
                n_episodes = len(episodes[run])
                pairs.append({"seed": i, "e2e_seed": j, "gap": gap, "ci95": [lo, hi], "reaches": point,
                              "within_noise": whole})
                rows.append([method_name(m), str(i), str(j), f"{gap:.1f}", f"[{lo:.1f}, {hi:.1f}]",
                             "-" if point is None else ("yes" if point else "no"),
                             "-" if whole is None else ("yes" if whole else "no")])
        out["methods"][m] = {"target": t, "pairs": pairs, **_shares(pairs)}
    out["order"] = list(out["methods"])  # JSON objects are written with sorted keys
    out["episodes"] = n_episodes
    if rows:
        write_table(res.out / "tables", "seed_lottery",
                    ["Method", "Method seed", "E2E seed", "E2E - method (pp)", "95 % CI (episodes)", "Reaches",
                     "Within noise"], rows,
                    CAPTION.replace("N paired", f"{n_episodes} paired").replace("+-M", f"+-{EQUIVALENCE_MARGIN:.0f}"))
    write_json(res.out / "tables" / LOTTERY_FILE, out)
    return out


def _shares(pairs: list[dict[str, Any]]) -> dict[str, Any]:
    if not pairs or pairs[0]["reaches"] is None:
        return {"share": None, "noise_share": None}
    return {"share": float(np.mean([p["reaches"] for p in pairs])),
            "noise_share": float(np.mean([p["within_noise"] for p in pairs]))}


def lottery_lines(lottery: dict[str, Any], out: Path) -> list[str]:
    """REPORT.md's section: the shares, then the table of every pair."""
    methods = lottery.get("methods") or {}
    if not methods:
        return []
    lines = ["## The seed lottery: one network per method, as the paper compares them", ""]
    for m in lottery.get("order", list(methods)):
        x = methods[m]
        n = len(x["pairs"])
        gaps = [p["gap"] for p in x["pairs"]]
        if x["target"] is None:
            lines.append(f"- {method_name(m)}: {n} pairs, E2E - {method_name(m)} from {min(gaps):.1f} to "
                         f"{max(gaps):.1f} pp (the paper makes no claim for it).")
            continue
        lines.append(f"- {method_name(m)}: {round(x['share'] * n)} of {n} pairs reach {x['target']['text']} "
                     f"({100 * x['share']:.0f} %), {round(x['noise_share'] * n)} of {n} within the evaluation's "
                     f"noise of it (their episode interval); the gaps run from {min(gaps):.1f} to {max(gaps):.1f} pp.")
    return [*lines, "", (Path(out) / "tables" / "seed_lottery.md").read_text(), ""]
