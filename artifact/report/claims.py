"""The paper's claims, measured in one results folder, each with a verdict and the rule that gave it.

Verdicts (the same three everywhere):
- confirmed: the 95 % interval excludes zero (or the claim's threshold) in the paper's direction;
- refuted: the interval excludes the paper's own effect (for a directional claim), or lies
  wholly outside the claim's margin or threshold;
- inconclusive: neither; more seeds would narrow the interval.
A confirmed claim whose interval also excludes the paper's effect says so in its note: the
direction holds, the size does not.

Every interval over training seeds is a Welch t interval over the per-seed values
(statistics.py). With one training seed per method there is no interval over training runs. The
claims that compare trained networks (C2, C3) then use the paired interval over the evaluation
episodes, as for the authors' released networks, and say that they compare these networks, not the
methods; the others (C0, C1, C4, C5) give their value and are inconclusive.

Each claim is measured where the folder holds the methods it is about (E2E for C0 and C1, E2E and
ToL for C2, E2E and FT for C3, all three for C4 and C5); `not_measured` says which are left out and why.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..paper_numbers import E2E_STEPS_TO_HIGH_SUCCESS, E2E_TRAINING_SUCCESS, TABLE1, TABLE2, method_name
from .data import FolderResults, episode_collisions, verified_seeds
from .statistics import CONFIDENCE, MAX_SEEDS, POWER, contrast, seeds_to_decide

CONFIRMED, REFUTED, INCONCLUSIVE = "confirmed", "refuted", "inconclusive"
STEPS_FACTOR = 2.0
""""About 6M steps" is read as within a factor of two: 3M to 12M."""
EQUIVALENCE_MARGIN = 3.0
""""About as safe": the collision rates within 3 percentage points."""
ONE_SEED_NETWORKS = ("one training seed per method: the interval is over the evaluation episodes, so it compares "
                     "these trained networks, not the methods")
ONE_SEED_NO_INTERVAL = "one training seed per method: no interval over training runs"
ORDER = ("tol", "ft", "e2e")
"""C4 and C5: the paper's order of violation rates, lowest first (its Table 2 means)."""
REQUIRES = {"C0": ("e2e",), "C1": ("e2e",), "C2": ("e2e", "tol"), "C3": ("e2e", "ft"), "C4": ORDER, "C5": ORDER}
"""The methods each claim is about."""
COLLISION_CLAIM = {needs[1]: cid for cid, needs in REQUIRES.items() if len(needs) == 2}
"""The claim about a method's collisions against E2E's: ToL's is C2, FT's C3."""


def directional(lo: Any, hi: Any, paper_effect: float) -> Any:
    """A claim that an effect is positive; the paper measured `paper_effect` > 0 (scalars or arrays)."""
    return _pick(np.where(np.asarray(lo) > 0, CONFIRMED, np.where(np.asarray(hi) < paper_effect, REFUTED,
                                                                  INCONCLUSIVE)))


def within(lo: Any, hi: Any, low: float, high: float) -> Any:
    """A claim that a value lies in [low, high]."""
    lo, hi = np.asarray(lo), np.asarray(hi)
    return _pick(np.where((low <= lo) & (hi <= high), CONFIRMED,
                          np.where((hi < low) | (lo > high), REFUTED, INCONCLUSIVE)))


def above(lo: Any, hi: Any, threshold: float) -> Any:
    """A claim that a value exceeds `threshold`."""
    return _pick(np.where(np.asarray(lo) > threshold, CONFIRMED,
                          np.where(np.asarray(hi) < threshold, REFUTED, INCONCLUSIVE)))


def _both(parts: list[Any]) -> Any:
    """Two directional parts: confirmed when both are, refuted when either is."""
    a, b = (np.asarray(p) for p in parts)
    return _pick(np.where((a == CONFIRMED) & (b == CONFIRMED), CONFIRMED,
                          np.where((a == REFUTED) | (b == REFUTED), REFUTED, INCONCLUSIVE)))


def _pick(v: np.ndarray) -> Any:
    return str(v) if v.ndim == 0 else v


@dataclass(frozen=True)
class Samples:
    """What a claim's interval is computed from: per-group values and the contrasts of their means."""

    groups: dict[str, np.ndarray]
    """Per-seed values by method (or, for fixed networks, "episodes": the per-episode differences)."""
    parts: tuple[dict[str, float], ...]
    """Each part's contrast: weight per group (C2: {"e2e": 1, "tol": -1})."""
    decide: Callable[[list[tuple[Any, Any]]], Any] = field(compare=False)
    """Each part's (low, high) -> the verdict (scalars or arrays)."""
    over: str = "seeds"
    """"seeds" (training seeds) or "episodes" (one network per method, paired episodes)."""
    labels: tuple[str, ...] = ()
    """What each part measures, with its unit (C2: "E2E - ToL (pp)")."""

    def intervals(self) -> list[Any]:
        return [contrast([self.groups[k] for k in part], list(part.values())) for part in self.parts]

    @property
    def n(self) -> int:
        return min(len(g) for g in self.groups.values())


def paper_unseen_gain(method: str, rooms: list[str]) -> float | None:
    """The paper's Table 1 gain of `method` averaged over those of `rooms` it reports (None: none)."""
    known = [TABLE1[method][r] for r in rooms if r in TABLE1.get(method, {})]
    return float(np.mean(known)) if known else None


def paper_order_gaps() -> tuple[float, float]:
    """The paper's Table 2 mean differences FT - ToL and E2E - FT (pp)."""
    t2 = {m: TABLE2[m]["mean"][0] for m in ORDER}
    return t2["ft"] - t2["tol"], t2["e2e"] - t2["ft"]


def steps_to_success(curve: dict[str, np.ndarray], threshold: float = E2E_TRAINING_SUCCESS) -> float:
    """First step of the last stage at which rolling success reaches `threshold` (inf: never)."""
    last = curve["stage"] == np.nanmax(curve["stage"])
    hit = np.flatnonzero(last & (curve["rolling_success"] >= threshold))
    return float(curve["step"][hit[0]]) if len(hit) else math.inf


def _claim(cid: str, text: str, paper: str, effect: str, ci: list, verdict: str, rule: str,
           value: float | list[float] | None = None, note: str = "") -> dict[str, Any]:
    return {"id": cid, "claim": text, "paper": paper, "effect": effect, "value": value, "ci95": ci,
            "verdict": verdict, "rule": rule, "note": note}


# -- what each claim is computed from -------------------------------------------------


def steps_samples(res: FolderResults) -> Samples | None:
    """C0: E2E's steps (M) to pass 80 % rolling success, per seed; None when a run never passes."""
    steps = np.array([steps_to_success(res.curves[run]) for run in res.runs("e2e")]) / 1e6
    if not np.isfinite(steps).all():
        return None
    low, high = E2E_STEPS_TO_HIGH_SUCCESS / STEPS_FACTOR / 1e6, E2E_STEPS_TO_HIGH_SUCCESS * STEPS_FACTOR / 1e6
    return Samples({"e2e": steps}, ({"e2e": 1.0},), lambda iv: within(np.maximum(iv[0][0], 0.0), iv[0][1], low, high),
                   labels=(f"E2E steps to {100 * E2E_TRAINING_SUCCESS:.0f} % (M)",))


def success_samples(res: FolderResults) -> Samples:
    """C1: E2E's best rolling training success (%) over the last 10 % of its training, per seed."""
    final = np.array([np.nanmax(res.curves[run]["rolling_success"][-max(1, len(res.curves[run]["step"]) // 10):])
                      for run in res.runs("e2e")])
    return Samples({"e2e": 100 * final}, ({"e2e": 1.0},),
                   lambda iv: above(iv[0][0], np.minimum(iv[0][1], 100.0), 100 * E2E_TRAINING_SUCCESS),
                   labels=("E2E training success (%)",))


def collision_samples(res: FolderResults, method: str, rule: str | None = None) -> Samples:
    """C2 (ToL) or C3 (FT): E2E's unseen-room collision rate minus the method's (pp).

    Over training seeds where each method has two or more; over the paired evaluation episodes of
    the one network each where it has one. `rule`: the paper method whose claim is decided (default the
    method itself; a variant of ToL is decided by C2's rule).
    """
    if (rule or method) == "tol":
        paper = paper_unseen_gain("tol", res.unseen)
        decide = lambda iv: directional(iv[0][0], iv[0][1], 0.0 if paper is None else paper)  # noqa: E731
    else:
        m = EQUIVALENCE_MARGIN
        decide = lambda iv: within(iv[0][0], iv[0][1], -m, m)  # noqa: E731
    label = (f"E2E - {method_name(method)} (pp)",)
    if len(res.profile["train_seeds"]) < 2:
        e2e, other = (np.concatenate([episode_collisions(res.out, run, res.unseen, res.checkpoint)
                                      for run in res.runs(x)])
                      for x in ("e2e", method))
        return Samples({"episodes": 100 * (e2e - other)}, ({"episodes": 1.0},), decide, over="episodes", labels=label)
    return Samples({"e2e": 100 * res.unseen_mean("collision_rate", "e2e"),
                    method: 100 * res.unseen_mean("collision_rate", method)},
                   ({"e2e": 1.0, method: -1.0},), decide, labels=label)


def order_samples(res: FolderResults, over: str) -> Samples | None:
    """C4 (over the paper's input box) or C5 (over realizable states): per-seed violation rates (%),
    the mean over the properties and the best models; None where the files hold no realizable rates."""
    def rate(m: str) -> np.ndarray:
        if over == "estimate":
            return np.array([100 * np.mean([r["estimate"] for r in res.verify[run]]) for run in res.verified_runs(m)])
        return np.array([100 * np.mean([r["realizable"]["rate"] for r in res.verify[run]])
                         for run in res.verified_runs(m)])

    if over == "realizable":
        rows = [r for m in ORDER for run in res.verified_runs(m) for r in res.verify[run]]
        if not rows or not all(r.get("realizable") and r["realizable"].get("rate") is not None for r in rows):
            return None
    gaps = paper_order_gaps()
    where = "box" if over == "estimate" else "realizable"
    return Samples({m: rate(m) for m in ORDER}, ({"ft": 1.0, "tol": -1.0}, {"e2e": 1.0, "ft": -1.0}),
                   lambda iv: _both([directional(iv[0][0], iv[0][1], gaps[0]), directional(iv[1][0], iv[1][1], gaps[1])]),
                   labels=(f"FT - ToL violations, {where} (pp)", f"E2E - FT violations, {where} (pp)"))


def claim_samples(res: FolderResults) -> dict[str, Samples | None]:
    """Each measurable claim's samples (None: measured, but no per-seed values, e.g. a run that never passes)."""
    methods = set(res.methods)
    out: dict[str, Samples | None] = {}
    if "e2e" in methods:
        out["C0"] = steps_samples(res)
        out["C1"] = success_samples(res)
    if {"e2e", "tol"} <= methods:
        out["C2"] = collision_samples(res, "tol")
    if {"e2e", "ft"} <= methods:
        out["C3"] = collision_samples(res, "ft")
    if set(ORDER) <= methods:
        out["C4"] = order_samples(res, "estimate")
        realizable = order_samples(res, "realizable")
        if realizable is not None:
            out["C5"] = realizable
    return out


def variant_claims(res: FolderResults) -> list[dict[str, Any]]:
    """ToL's claim (C2) again for each of the profile's variants of ToL (other recipes of it), by C2's rule;
    each claim names its method."""
    out = []
    for method, paper_method in res.profile.get("variants", ()):
        if paper_method == "tol" and {"e2e", method} <= set(res.methods):
            claim = tol_claim(res, collision_samples(res, method, rule="tol"), method=method)
            out.append(claim | {"method": method})
    return out


def not_measured(methods: list[str]) -> list[dict[str, str]]:
    """The claims a folder with `methods` cannot measure, each with the methods it lacks."""
    out = []
    for cid, needs in REQUIRES.items():
        lacking = [m for m in needs if m not in methods]
        if lacking:
            out.append({"id": cid, "reason": "the folder holds no " + " and no ".join(method_name(m) for m in lacking)})
    return out


# -- the claims -------------------------------------------------------------------------


def measure_claims(res: FolderResults, settle: bool = True, samples: dict[str, Samples | None] | None = None
                   ) -> list[dict[str, Any]]:
    """C0..C5 for the methods this folder holds (`settle`: with the power statement of each open claim)."""
    samples = claim_samples(res) if samples is None else samples
    claims = []
    if "C0" in samples:
        claims += [steps_claim(res, samples["C0"]), success_claim(res, samples["C1"])]
    if "C2" in samples:
        claims.append(tol_claim(res, samples["C2"]))
    if "C3" in samples:
        claims.append(ft_claim(res, samples["C3"]))
    for cid in ("C4", "C5"):
        if cid in samples:
            claims.append(_order_claim(samples[cid], "estimate" if cid == "C4" else "realizable"))
    n = len(res.profile["train_seeds"])
    n_verified = len(verified_seeds(res.profile))
    return [finalise(c, n_verified if c["id"] in ("C4", "C5") else n, samples.get(c["id"]), settle) for c in claims]


def finalise(claim: dict[str, Any], n_seeds: int, samples: Samples | None = None, settle: bool = True
             ) -> dict[str, Any]:
    """The claim as measured over `n_seeds` training seeds: its one-seed scope and what would settle it."""
    if n_seeds < 2 and claim["id"] not in ("C2", "C3"):
        # One run per method: no interval over training runs, so nothing to decide from.
        claim["verdict"] = INCONCLUSIVE
        claim["ci95"] = [[math.nan] * 2] * 2 if claim["id"] in ("C4", "C5") else [math.nan] * 2
        claim["note"] = "; ".join(filter(None, [ONE_SEED_NO_INTERVAL, claim["note"]]))
    claim["settle"] = what_would_settle(claim, n_seeds, samples) if settle else ""
    return claim


def what_would_settle(claim: dict[str, Any], n_seeds: int, samples: Samples | None = None) -> str:
    """For an inconclusive claim: how many training seeds per method would make its interval decide.

    A power statement (statistics.seeds_to_decide): at the observed means and spreads, with normal seed
    effects and the same number of seeds for every method, the fewest seeds at which the claim's own 95 %
    Welch interval decides with a POWER chance.
    """
    if claim["verdict"] != INCONCLUSIVE:
        return ""
    if n_seeds < 2:
        return "two or more training seeds per method, for an interval over training runs"
    if samples is None:
        return "runs long enough for every seed to pass the threshold"
    need = seeds_to_decide(samples.groups, samples.parts, samples.decide, start=samples.n + 1)
    spread = ", ".join(f"{method_name(k)} {np.std(v, ddof=1):.2f}" for k, v in samples.groups.items())
    assume = (f"assuming normal seed effects with the observed means and standard deviations over seeds ({spread}), "
              f"the same number of seeds for every method and this claim's {100 * CONFIDENCE:.0f} % Welch interval; "
              "simulated")
    if need is None:
        return "more training seeds (no spread over seeds to extrapolate from)"
    if need.seeds is None:
        return (f"more than {MAX_SEEDS} seeds per method (now {n_seeds}): at the observed effect, even {MAX_SEEDS} "
                f"seeds leave the interval undecided {100 * (1 - need.chance):.0f} % of the time ({assume})")
    return (f"about {need.seeds} seeds per method (now {n_seeds}) would decide it with {_a(100 * POWER)} % chance, "
            f"most likely as {need.likely} ({assume})")


def _a(percent: float) -> str:
    """"an 80", "a 90": the article before a percentage."""
    return f"{'an' if f'{percent:.0f}'.startswith(('8', '11', '18')) else 'a'} {percent:.0f}"


def success_claim(res: FolderResults, samples: Samples | None = None) -> dict[str, Any]:
    """C1: E2E's best rolling training success over the last 10 % of its training, per seed."""
    s = samples or success_samples(res)
    iv = s.intervals()[0]
    lo, hi = max(iv.low, 0.0), min(iv.high, 100.0)  # a success rate lies in [0, 100] %
    return _claim(
        "C1", "E2E reaches a high (> 80 %) rolling training success in finalEnv", "> 80 % within 6M steps",
        f"{iv.effect:.1f} % (best of the last 10 % of training)", [lo, hi], s.decide([(iv.low, iv.high)]),
        "interval above 80 %: confirmed; below: refuted", iv.effect)


def tol_claim(res: FolderResults, samples: Samples | None = None, method: str = "tol") -> dict[str, Any]:
    """C2: ToL collides less than E2E in the unseen rooms (`method`: ToL's recipe measured, default the folder's
    ToL)."""
    paper = paper_unseen_gain("tol", res.unseen)
    s = samples or collision_samples(res, "tol")
    iv = s.intervals()[0]
    verdict = s.decide([(iv.low, iv.high)])
    paper_s = "-" if paper is None else f"{paper:.1f} pp"
    name = "ToL" if method == "tol" else f"ToL as {method}"
    return _claim(
        "C2", f"{name} collides less than E2E in the unseen rooms",
        f"E2E - ToL = {paper_s} (Table 1, mean of the unseen rooms)",
        f"E2E - {method_name(method)} = {iv.effect:.1f} pp", [iv.low, iv.high], verdict,
        f"interval above 0: confirmed; below the paper's {paper_s}: refuted", iv.effect,
        "; ".join(filter(None, [ONE_SEED_NETWORKS if s.over == "episodes" else "",
                                _size_note(verdict, iv.high, paper)]))) | {"paper_effect": paper}


def ft_claim(res: FolderResults, samples: Samples | None = None) -> dict[str, Any]:
    """C3: FT is about as safe as E2E in the unseen rooms (within the equivalence margin)."""
    paper = paper_unseen_gain("ft", res.unseen)
    s = samples or collision_samples(res, "ft")
    iv = s.intervals()[0]
    m = EQUIVALENCE_MARGIN
    paper_s = "-" if paper is None else f"{paper:.1f} pp"
    return _claim(
        "C3", f"FT is about as safe as E2E in the unseen rooms (within {m:.0f} pp)",
        f"E2E - FT = {paper_s} (Table 1, mean of the unseen rooms)", f"E2E - FT = {iv.effect:.1f} pp",
        [iv.low, iv.high], s.decide([(iv.low, iv.high)]),
        f"interval inside +-{m:.0f} pp: confirmed; wholly outside: refuted", iv.effect,
        ONE_SEED_NETWORKS if s.over == "episodes" else "") | {"paper_effect": paper}


def _size_note(verdict: str, hi: float, paper: float | None) -> str:
    if paper is not None and verdict == CONFIRMED and hi < paper:
        return f"the direction holds; the effect is smaller than the paper's {paper:.1f} pp"
    return ""


def steps_claim(res: FolderResults, samples: Samples | None = None) -> dict[str, Any]:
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
    s = samples or steps_samples(res)
    iv = s.intervals()[0]
    return _claim("C0", text, f"about {paper / 1e6:.0f}M", f"{iv.effect:.2f}M steps (runs: {runs})",
                  [max(iv.low, 0.0), iv.high], s.decide([(iv.low, iv.high)]), rule, iv.effect)  # steps are >= 0


def _order_claim(s: Samples, over: str) -> dict[str, Any]:
    """C4 (over the paper's input box) or C5 (over realizable states): ToL < FT < E2E."""
    gaps = paper_order_gaps()
    a, b = s.intervals()
    parts = [directional(a.low, a.high, gaps[0]), directional(b.low, b.high, gaps[1])]
    verdict = s.decide([(a.low, a.high), (b.low, b.high)])
    where = "over the paper's input box (Table 2)" if over == "estimate" else "over realizable states"
    return _claim(
        "C4" if over == "estimate" else "C5", f"Violation rate ToL < FT < E2E {where}",
        f"FT - ToL = {gaps[0]:.2f} pp, E2E - FT = {gaps[1]:.2f} pp"
        + ("" if over == "estimate" else " (the paper's box numbers; it measured no realizable states)"),
        f"FT - ToL = {a.effect:.2f} pp, E2E - FT = {b.effect:.2f} pp", [[a.low, a.high], [b.low, b.high]], verdict,
        "both differences above 0: confirmed; either below the paper's difference: refuted", [a.effect, b.effect],
        f"parts: {parts[0]}, {parts[1]}")
