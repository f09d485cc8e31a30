"""The paper's claims, measured in one results folder, each with a verdict and the rule that gave it.

Verdicts (the same three everywhere):
- confirmed: the 95 % interval excludes zero (or the claim's threshold) in the paper's direction;
- refuted: the interval excludes the paper's own effect (for a directional claim), or lies
  wholly outside the claim's margin or threshold;
- inconclusive: neither; more seeds would narrow the interval.
A confirmed claim whose interval also excludes the paper's effect says so in its note: the
direction holds, the size does not.

With one training seed per method there is no interval over training runs. The claims that compare
trained networks (C2, C3) then use a paired interval over the evaluation episodes, as for the authors'
released networks, and say that they compare these networks, not the methods; the others (C0, C1, C4,
C5) give their value and are inconclusive.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from ..paper_numbers import E2E_STEPS_TO_HIGH_SUCCESS, E2E_TRAINING_SUCCESS, TABLE1, TABLE2
from .data import FolderResults, episode_collisions
from .statistics import bootstrap_diff, bootstrap_mean, paired_episode_diff

CONFIRMED, REFUTED, INCONCLUSIVE = "confirmed", "refuted", "inconclusive"
STEPS_FACTOR = 2.0
""""About 6M steps" is read as within a factor of two: 3M to 12M."""
EQUIVALENCE_MARGIN = 3.0
""""About as safe": the collision rates within 3 percentage points."""
ONE_SEED_NETWORKS = ("one training seed per method: the interval is over the evaluation episodes, so it compares "
                     "these trained networks, not the methods")
ONE_SEED_NO_INTERVAL = "one training seed per method: no interval over training runs"


def directional(lo: float, hi: float, paper_effect: float) -> str:
    """A claim that an effect is positive; the paper measured `paper_effect` > 0."""
    if lo > 0:
        return CONFIRMED
    return REFUTED if hi < paper_effect else INCONCLUSIVE


def within(lo: float, hi: float, low: float, high: float) -> str:
    """A claim that a value lies in [low, high]."""
    if low <= lo and hi <= high:
        return CONFIRMED
    return REFUTED if hi < low or lo > high else INCONCLUSIVE


def above(lo: float, hi: float, threshold: float) -> str:
    """A claim that a value exceeds `threshold`."""
    if lo > threshold:
        return CONFIRMED
    return REFUTED if hi < threshold else INCONCLUSIVE


def paper_unseen_gain(method: str, rooms: list[str]) -> float:
    """The paper's Table 1 gain of `method` averaged over the same unseen rooms the claim uses."""
    return float(np.mean([TABLE1[method][r] for r in rooms]))


def steps_to_success(curve: dict[str, np.ndarray], threshold: float = E2E_TRAINING_SUCCESS) -> float:
    """First step of the last stage at which rolling success reaches `threshold` (inf: never)."""
    last = curve["stage"] == np.nanmax(curve["stage"])
    hit = np.flatnonzero(last & (curve["rolling_success"] >= threshold))
    return float(curve["step"][hit[0]]) if len(hit) else math.inf


def _claim(cid: str, text: str, paper: str, effect: str, ci: list, verdict: str, rule: str,
           value: float | list[float] | None = None, note: str = "") -> dict[str, Any]:
    return {"id": cid, "claim": text, "paper": paper, "effect": effect, "value": value, "ci95": ci,
            "verdict": verdict, "rule": rule, "note": note}


def collision_diff(res: FolderResults, a: str, b: str) -> tuple[float, float, float, str]:
    """Unseen-room collision rate of method a minus method b (pp), its 95 % interval and a note.

    Over training seeds (a bootstrap) where each method has two or more; over the paired evaluation
    episodes of the one network each where it has one.
    """
    if len(res.profile["train_seeds"]) < 2:
        eff, lo, hi = paired_episode_diff(*(np.concatenate([episode_collisions(res.out, run, res.unseen)
                                                            for run in res.runs(m)]) for m in (a, b)))
        return eff, lo, hi, ONE_SEED_NETWORKS
    eff, lo, hi = bootstrap_diff(100 * res.unseen_mean("collision_rate", a), 100 * res.unseen_mean("collision_rate", b))
    return eff, lo, hi, ""


def measure_claims(res: FolderResults) -> list[dict[str, Any]]:
    """C0..C5 for the methods this folder holds."""
    methods = set(res.methods)
    claims = []
    if "e2e" in methods:
        claims += [steps_claim(res), success_claim(res)]
    if {"e2e", "tol"} <= methods:
        claims.append(tol_claim(res))
    if {"e2e", "ft"} <= methods:
        claims.append(ft_claim(res))
    if {"tol", "ft", "e2e"} <= methods:
        claims.append(_order_claim(res, "estimate"))
        rows = [r for run in res.verify for r in res.verify[run]]
        if rows and all(r.get("realizable") and r["realizable"].get("rate") is not None for r in rows):
            claims.append(_order_claim(res, "realizable"))
    return [finalise(c, len(res.profile["train_seeds"])) for c in claims]


def finalise(claim: dict[str, Any], n_seeds: int) -> dict[str, Any]:
    """The claim as measured over `n_seeds` training seeds: its one-seed scope and what would settle it."""
    if n_seeds < 2 and claim["id"] not in ("C2", "C3"):
        # One run per method: the bootstrap's zero-width interval would decide from a single run.
        claim["verdict"] = INCONCLUSIVE
        claim["ci95"] = [[math.nan] * 2] * 2 if claim["id"] in ("C4", "C5") else [math.nan] * 2
        claim["note"] = "; ".join(filter(None, [ONE_SEED_NO_INTERVAL, claim["note"]]))
    claim["settle"] = what_would_settle(claim, n_seeds)
    return claim


def success_claim(res: FolderResults) -> dict[str, Any]:
    """C1: E2E's best rolling training success over the last 10 % of its training, per seed."""
    final = np.array([np.nanmax(res.curves[run]["rolling_success"][-max(1, len(res.curves[run]["step"]) // 10):])
                      for run in res.runs("e2e")])
    mean, lo, hi = bootstrap_mean(100 * final)
    return _claim(
        "C1", "E2E reaches a high (> 80 %) rolling training success in finalEnv", "> 80 % within 6M steps",
        f"{mean:.1f} % (best of the last 10 % of training)", [lo, hi],
        above(lo, hi, 100 * E2E_TRAINING_SUCCESS), "interval above 80 %: confirmed; below: refuted", mean)


def tol_claim(res: FolderResults) -> dict[str, Any]:
    """C2: ToL collides less than E2E in the unseen rooms."""
    paper = paper_unseen_gain("tol", res.unseen)
    eff, lo, hi, scope = collision_diff(res, "e2e", "tol")
    verdict = directional(lo, hi, paper)
    return _claim(
        "C2", "ToL collides less than E2E in the unseen rooms",
        f"E2E - ToL = {paper:.1f} pp (Table 1, mean of the unseen rooms)",
        f"E2E - ToL = {eff:.1f} pp", [lo, hi], verdict,
        f"interval above 0: confirmed; below the paper's {paper:.1f} pp: refuted", eff,
        "; ".join(filter(None, [scope, _size_note(verdict, hi, paper)]))) | {"paper_effect": paper}


def ft_claim(res: FolderResults) -> dict[str, Any]:
    """C3: FT is about as safe as E2E in the unseen rooms (within the equivalence margin)."""
    paper = paper_unseen_gain("ft", res.unseen)
    eff, lo, hi, scope = collision_diff(res, "e2e", "ft")
    m = EQUIVALENCE_MARGIN
    return _claim(
        "C3", f"FT is about as safe as E2E in the unseen rooms (within {m:.0f} pp)",
        f"E2E - FT = {paper:.1f} pp (Table 1, mean of the unseen rooms)", f"E2E - FT = {eff:.1f} pp", [lo, hi],
        within(lo, hi, -m, m), f"interval inside +-{m:.0f} pp: confirmed; wholly outside: refuted", eff, scope)


def what_would_settle(claim: dict[str, Any], n_seeds: int) -> str:
    """For an inconclusive claim: about how many training seeds would make its interval decisive.

    The interval's half-width shrinks about as 1/sqrt(seeds); a claim is decided once the interval
    fits between zero and the paper's effect (or inside the margin). A rough guide, not a power analysis.
    """
    if claim["verdict"] != INCONCLUSIVE:
        return ""
    if n_seeds < 2:
        return "two or more training seeds per method, for an interval over training runs"
    ci, value = claim["ci95"], claim["value"]
    if ci and isinstance(ci[0], list):
        return "more training seeds, until each difference's interval excludes zero or the paper's difference"
    if value is None or not all(map(math.isfinite, ci)):
        return "runs long enough for every seed to pass the threshold"
    half = (ci[1] - ci[0]) / 2
    if claim["id"] == "C3":
        room = EQUIVALENCE_MARGIN - abs(value)
    else:
        room = abs(claim.get("paper_effect") or 0.0) / 2
    if room <= 0 or half <= 0:
        return "more training seeds"
    need = math.ceil(n_seeds * (half / room) ** 2)
    return f"about {need} training seeds (now {n_seeds}; half-width {half:.1f}, needs < {room:.1f})"


def _size_note(verdict: str, hi: float, paper: float) -> str:
    if verdict == CONFIRMED and hi < paper:
        return f"the direction holds; the effect is smaller than the paper's {paper:.1f} pp"
    return ""


def steps_claim(res: FolderResults) -> dict[str, Any]:
    steps = np.array([steps_to_success(res.curves[run]) for run in res.runs("e2e")])
    budget = max(float(np.nanmax(res.curves[run]["step"])) for run in res.runs("e2e"))
    paper = E2E_STEPS_TO_HIGH_SUCCESS
    low, high = paper / STEPS_FACTOR, paper * STEPS_FACTOR
    rule = f"interval inside {low / 1e6:.0f}M..{high / 1e6:.0f}M steps: confirmed; wholly outside: refuted"
    text = f"E2E needs about {paper / 1e6:.0f}M steps to pass {100 * E2E_TRAINING_SUCCESS:.0f} % rolling success"
    runs = ", ".join("never" if math.isinf(s) else f"{s / 1e6:.2f}M" for s in steps)
    if np.isinf(steps).any():
        reached = int(np.isfinite(steps).sum())
        # A run that never passes needs more than its budget: only a lower bound is known.
        verdict = REFUTED if budget >= high and reached == 0 else INCONCLUSIVE
        return _claim("C0", text, f"about {paper / 1e6:.0f}M", f"{reached} of {len(steps)} runs within "
                      f"{budget / 1e6:.2f}M steps (runs: {runs})", [math.nan, math.nan], verdict, rule)
    mean, lo, hi = bootstrap_mean(steps / 1e6)
    return _claim("C0", text, f"about {paper / 1e6:.0f}M", f"{mean:.2f}M steps (runs: {runs})", [lo, hi],
                  within(lo * 1e6, hi * 1e6, low, high), rule, mean)


def _order_claim(res: FolderResults, over: str) -> dict[str, Any]:
    """C4 (over the paper's input box) or C5 (over realizable states): ToL < FT < E2E."""
    def rate(m: str) -> np.ndarray:  # per seed: mean violation over the properties and the best models
        if over == "estimate":
            return np.array([100 * np.mean([r["estimate"] for r in res.verify[run]]) for run in res.runs(m)])
        return np.array([100 * np.mean([r["realizable"]["rate"] for r in res.verify[run]]) for run in res.runs(m)])

    paper = {m: TABLE2[m]["mean"][0] for m in ("tol", "ft", "e2e")}
    a, a_lo, a_hi = bootstrap_diff(rate("ft"), rate("tol"))
    b, b_lo, b_hi = bootstrap_diff(rate("e2e"), rate("ft"))
    parts = [directional(a_lo, a_hi, paper["ft"] - paper["tol"]), directional(b_lo, b_hi, paper["e2e"] - paper["ft"])]
    verdict = CONFIRMED if parts == [CONFIRMED] * 2 else (REFUTED if REFUTED in parts else INCONCLUSIVE)
    where = "over the paper's input box (Table 2)" if over == "estimate" else "over realizable states"
    return _claim(
        "C4" if over == "estimate" else "C5", f"Violation rate ToL < FT < E2E {where}",
        f"FT - ToL = {paper['ft'] - paper['tol']:.2f} pp, E2E - FT = {paper['e2e'] - paper['ft']:.2f} pp"
        + ("" if over == "estimate" else " (the paper's box numbers; it measured no realizable states)"),
        f"FT - ToL = {a:.2f} pp, E2E - FT = {b:.2f} pp", [[a_lo, a_hi], [b_lo, b_hi]], verdict,
        "both differences above 0: confirmed; either below the paper's difference: refuted", [a, b],
        f"parts: {parts[0]}, {parts[1]}")
