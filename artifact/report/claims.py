"""The paper's claims: one record each, measured in one results folder with a verdict and the rule that gave it.

Verdicts (the same three everywhere):
- confirmed: the 95 % interval excludes zero (or the claim's threshold) in the paper's direction;
- refuted: the interval excludes the paper's own effect (for a directional claim), or lies
  wholly outside the claim's margin or threshold;
- inconclusive: neither; more seeds would narrow the interval.
A confirmed claim whose interval also excludes the paper's effect says so in its note: the
direction holds, the size does not.

Every interval over training seeds is a Welch t interval over the per-seed values
(statistics.py). With one training seed per method there is no interval over training runs. The
claims that compare trained networks' evaluations (C2, C3) then use the paired interval over the
evaluation episodes, as for the authors' released networks, and say that they compare these
networks, not the methods; the others (C0, C1, C4, C5) give their value and are inconclusive.

Each claim is measured where the folder holds the methods it is about (E2E for C0 and C1, E2E and
ToL for C2, E2E and FT for C3, all three for C4 and C5); `not_measured` says which are left out and why.

Where a claim lives. A claim is one `Claim` record, registered with `register_claim(Claim(...))` in its
own section of this module, beside the functions the record names: how its samples are drawn, its
decision rule, the paper's value and its row. The record is all that REPORT.md, tables/claims.json,
tables/authors_claims.json, SUMMARY.md and `artifact compare` know of the claim: they go through
`registered_claims()` (in the order of registration) and `get_claim(id)`, and no other module lists claim
ids or their words. A new claim is one more registration (here, or in a module imported before the report
is written); `drop_claim(id)` takes it out again (docs/extending.md, "A claim").
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from ..paper_numbers import E2E_STEPS_TO_HIGH_SUCCESS, E2E_TRAINING_SUCCESS, TABLE1, TABLE2, method_name
from .data import FolderResults, episode_collisions, verified_seeds
from .statistics import CONFIDENCE, MAX_SEEDS, POWER, contrast, seeds_to_decide

CLAIMS_FILE = "claims.json"
"""tables/claims.json: the claims of one folder, read by the summary across folders and by `artifact compare`."""
CONFIRMED, REFUTED, INCONCLUSIVE = "confirmed", "refuted", "inconclusive"
TRAINING, EVALUATION, VERIFICATION = "training", "evaluation", "verification"
"""What a claim reads: the runs' training curves, the test rooms' evaluations, or the verified networks."""
STEPS_FACTOR = 2.0
""""About 6M steps" is read as within a factor of two: 3M to 12M."""
EQUIVALENCE_MARGIN = 3.0
""""About as safe": the collision rates within 3 percentage points."""
ONE_SEED_NETWORKS = ("one training seed per method: the interval is over the evaluation episodes, so it compares "
                     "these trained networks, not the methods")
ONE_SEED_NO_INTERVAL = "one training seed per method: no interval over training runs"
ORDER = ("tol", "ft", "e2e")
"""C4 and C5: the paper's order of violation rates, lowest first (its Table 2 means)."""

Intervals = list[tuple[Any, Any]]
"""Each part's (low, high) of a claim's interval: scalars, or arrays of simulated intervals (seeds_to_decide)."""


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
    over: str = "seeds"
    """"seeds" (training seeds) or "episodes" (one network per method, paired episodes)."""
    labels: tuple[str, ...] = ()
    """What each part measures, with its unit (C2: "E2E - ToL (pp)")."""
    decide: Callable[[Intervals], Any] | None = field(default=None, compare=False)
    """Each part's (low, high) -> the verdict (scalars or arrays): the claim's rule at the paper's value, set by
    the claim that draws the samples (Claim.draw)."""

    def intervals(self) -> list[Any]:
        return [contrast([self.groups[k] for k in part], list(part.values())) for part in self.parts]

    @property
    def n(self) -> int:
        return min(len(g) for g in self.groups.values())


def _always(res: FolderResults) -> bool:
    return True


@dataclass(frozen=True)
class Claim:
    """One claim of the paper: what it says, what it is measured from, how it is decided, where it shows."""

    id: str
    """How every file names it ("C2")."""
    text: str
    """The claim in words: REPORT.md's and claims.json's "claim"."""
    methods: tuple[str, ...]
    """The methods it is about; a folder that lacks one does not measure it (claims.json's "not_measured")."""
    reads: str
    """TRAINING, EVALUATION or VERIFICATION: which seeds it counts (VERIFICATION: the verified ones), whether one
    training seed per method still gives an interval (EVALUATION: over the paired episodes), whether it is
    measured again for a further checkpoint (EVALUATION) and what a folder still in progress can say of it."""
    samples: Callable[[FolderResults, tuple[str, ...]], Samples | None]
    """Its values for these methods (`methods`, or a variant's in its paper method's place); None: measured,
    but there are no per-seed values (a run that never passes the threshold)."""
    rule: Callable[[Intervals, Any], Any]
    """The decision: each part's (low, high) and the paper's value -> confirmed, refuted or inconclusive."""
    paper: Callable[[list[str]], Any]
    """The paper's value in the samples' unit (per part where there are several), for a folder with these unseen
    rooms (Table 1's claims average the paper's gains over them); None: the paper has none."""
    title: str = ""
    """SUMMARY.md's row, with what its number measures ("": the text)."""
    row: Callable[[Claim, FolderResults, Samples | None, tuple[str, ...]], dict[str, Any]] | None = None
    """Its row of REPORT.md and claims.json from its samples (words, the paper's value, effect, interval, verdict,
    the rule in words, note); None: `plain_row`, from `rule_words` and the samples' labels."""
    rule_words: str = ""
    """The rule in words, for `plain_row` (a `row` of the claim's own words says it there)."""
    released: Callable[[Claim, Samples, list[str]], dict[str, Any]] | None = None
    """Its row for the authors' released networks, one per method, over the same episodes (tables/
    authors_claims.json); None: not measured for them. Such a claim compares E2E's collisions with its other
    method's (reference_policies.py)."""
    measurable: Callable[[FolderResults], bool] = _always
    """Whether the folder's files hold what it reads beyond its methods (C5: realizable-state rates)."""
    variant_of: str | None = None
    """A paper method whose other recipes (profile `variants`) it is measured again for, each in its place."""
    reproduces: str = ""
    """What its verdict says of the paper as a whole, for SUMMARY.md's "Which conditions reproduce the paper"
    ("": not listed there)."""
    panels: tuple[str, ...] = ()
    """SUMMARY's figure: one panel per part, by its axis label (none: no panel)."""
    difference: bool = False
    """Its effect is a difference between methods: the figure marks zero."""
    in_paper: bool = True
    """Whether the paper measured it (SUMMARY's column of the paper says "not measured" where not)."""

    @property
    def summary_title(self) -> str:
        return self.title or self.text

    def decider(self, unseen: list[str]) -> Callable[[Intervals], Any]:
        """The rule at the paper's value for a folder with these unseen rooms."""
        paper = self.paper(unseen)
        return lambda intervals: self.rule(intervals, paper)

    def draw(self, res: FolderResults, methods: tuple[str, ...] | None = None) -> Samples | None:
        """Its samples in `res`, with the rule that decides them."""
        s = self.samples(res, methods or self.methods)
        return None if s is None else replace(s, decide=self.decider(res.unseen))

    def measure(self, res: FolderResults, samples: Samples | None = None, methods: tuple[str, ...] | None = None
                ) -> dict[str, Any]:
        """Its row in `res` (from `samples` where given, drawn otherwise)."""
        return (self.row or plain_row)(self, res, samples, methods or self.methods)

    def measure_released(self, samples: Samples, unseen: list[str]) -> dict[str, Any]:
        """Its row for the authors' released networks."""
        return {**self.released(self, samples, unseen), "settle": ""}


# -- the registry ---------------------------------------------------------------------------

_REGISTRY: dict[str, Claim] = {}


def register_claim(claim: Claim) -> Claim:
    """Add `claim` after those registered before it; an id registered already is an error."""
    if claim.id in _REGISTRY:
        raise ValueError(f"claim {claim.id} is registered already")
    _REGISTRY[claim.id] = claim
    return claim


def drop_claim(cid: str) -> None:
    """Take a registered claim out again (a test's own claim, once the test is done)."""
    del _REGISTRY[cid]


def registered_claims(reads: str | None = None) -> tuple[Claim, ...]:
    """Every claim, in the order of registration (`reads`: only those that read it)."""
    return tuple(c for c in _REGISTRY.values() if reads is None or c.reads == reads)


def get_claim(cid: str) -> Claim:
    return _REGISTRY[cid]


def collision_claims() -> dict[str, str]:
    """The claims that set a method's collisions against E2E's for the released networks too, by that method
    (ToL: C2, FT: C3)."""
    return {c.methods[1]: c.id for c in registered_claims() if c.released is not None}


# -- shared parts of the rows ---------------------------------------------------------------


def _claim(cid: str, text: str, paper: str, effect: str, ci: list, verdict: str, rule: str,
           value: float | list[float] | None = None, note: str = "") -> dict[str, Any]:
    return {"id": cid, "claim": text, "paper": paper, "effect": effect, "value": value, "ci95": ci,
            "verdict": verdict, "rule": rule, "note": note}


def plain_row(claim: Claim, res: FolderResults, samples: Samples | None, methods: tuple[str, ...]
              ) -> dict[str, Any]:
    """A claim's row without words of its own: each part's effect by its label, the paper's value as it is."""
    s = samples or claim.draw(res, methods)
    paper = claim.paper(res.unseen)
    paper_s = "-" if paper is None else ", ".join(f"{p:.2f}" for p in np.atleast_1d(paper))
    if s is None:
        return _claim(claim.id, claim.text, paper_s, "no per-seed values", [math.nan, math.nan], INCONCLUSIVE,
                      claim.rule_words)
    ivs = s.intervals()
    labels = [s.labels[i] if i < len(s.labels) else f"part {i + 1}" for i in range(len(ivs))]
    effect = ", ".join(f"{label} = {iv.effect:.2f}" for label, iv in zip(labels, ivs, strict=True))
    one = len(ivs) == 1
    return _claim(claim.id, claim.text, paper_s, effect,
                  [ivs[0].low, ivs[0].high] if one else [[iv.low, iv.high] for iv in ivs],
                  s.decide([(iv.low, iv.high) for iv in ivs]), claim.rule_words,
                  ivs[0].effect if one else [iv.effect for iv in ivs])


def _released_text(claim: Claim) -> str:
    """The claim's words without their parenthesis, for the released networks."""
    return f"{claim.text.split(' (')[0]} (the released networks)"


def paper_unseen_gain(method: str, rooms: list[str]) -> float | None:
    """The paper's Table 1 gain of `method` averaged over those of `rooms` it reports (None: none)."""
    known = [TABLE1[method][r] for r in rooms if r in TABLE1.get(method, {})]
    return float(np.mean(known)) if known else None


def paper_order_gaps() -> tuple[float, float]:
    """The paper's Table 2 mean differences FT - ToL and E2E - FT (pp)."""
    t2 = {m: TABLE2[m]["mean"][0] for m in ORDER}
    return t2["ft"] - t2["tol"], t2["e2e"] - t2["ft"]


def _size_note(verdict: str, hi: float, paper: float | None) -> str:
    if paper is not None and verdict == CONFIRMED and hi < paper:
        return f"the direction holds; the effect is smaller than the paper's {paper:.1f} pp"
    return ""


# -- C0: E2E's steps to a high success ---------------------------------------------------------


def steps_to_success(curve: dict[str, np.ndarray], threshold: float = E2E_TRAINING_SUCCESS) -> float:
    """First step of the last stage at which rolling success reaches `threshold` (inf: never)."""
    last = curve["stage"] == np.nanmax(curve["stage"])
    hit = np.flatnonzero(last & (curve["rolling_success"] >= threshold))
    return float(curve["step"][hit[0]]) if len(hit) else math.inf


def steps_samples(res: FolderResults, methods: tuple[str, ...]) -> Samples | None:
    """C0: E2E's steps (M) to pass 80 % rolling success, per seed; None when a run never passes."""
    (method,) = methods
    steps = np.array([steps_to_success(res.curves[run]) for run in res.runs(method)]) / 1e6
    if not np.isfinite(steps).all():
        return None
    return Samples({method: steps}, ({method: 1.0},),
                   labels=(f"{method_name(method)} steps to {100 * E2E_TRAINING_SUCCESS:.0f} % (M)",))


def steps_rule(iv: Intervals, paper: float) -> Any:
    """Within a factor STEPS_FACTOR of the paper's steps (M); a number of steps is at least 0."""
    return within(np.maximum(iv[0][0], 0.0), iv[0][1], paper / STEPS_FACTOR, paper * STEPS_FACTOR)


def steps_row(claim: Claim, res: FolderResults, samples: Samples | None, methods: tuple[str, ...]
              ) -> dict[str, Any]:
    (method,) = methods
    steps = np.array([steps_to_success(res.curves[run]) for run in res.runs(method)])
    budget = max(float(np.nanmax(res.curves[run]["step"])) for run in res.runs(method))
    paper = E2E_STEPS_TO_HIGH_SUCCESS
    low, high = paper / STEPS_FACTOR, paper * STEPS_FACTOR
    rule = f"interval inside {low / 1e6:.0f}M..{high / 1e6:.0f}M steps: confirmed; wholly outside: refuted"
    runs = ", ".join("never" if math.isinf(s) else f"{s / 1e6:.2f}M" for s in steps)
    if np.isinf(steps).any():
        reached = int(np.isfinite(steps).sum())
        # A run that never passes needs more than its budget: only a lower bound is known.
        verdict = REFUTED if budget >= high and reached == 0 else INCONCLUSIVE
        return _claim(claim.id, claim.text, f"about {paper / 1e6:.0f}M", f"{reached} of {len(steps)} runs within "
                      f"{budget / 1e6:.2f}M steps (runs: {runs})", [math.nan, math.nan], verdict, rule)
    s = samples or claim.draw(res, methods)
    iv = s.intervals()[0]
    return _claim(claim.id, claim.text, f"about {paper / 1e6:.0f}M", f"{iv.effect:.2f}M steps (runs: {runs})",
                  [max(iv.low, 0.0), iv.high], s.decide([(iv.low, iv.high)]), rule, iv.effect)  # steps are >= 0


register_claim(Claim(
    "C0", f"E2E needs about {E2E_STEPS_TO_HIGH_SUCCESS / 1e6:.0f}M steps to pass {100 * E2E_TRAINING_SUCCESS:.0f} % "
          "rolling success", ("e2e",), TRAINING, steps_samples, steps_rule,
    paper=lambda unseen: E2E_STEPS_TO_HIGH_SUCCESS / 1e6, row=steps_row,
    reproduces="the paper's learning curve (C0: E2E needs about 6M steps to pass 80 %)",
    panels=(f"E2E steps to {100 * E2E_TRAINING_SUCCESS:.0f} % (M)",)))


# -- C1: E2E's training success ----------------------------------------------------------------


def success_samples(res: FolderResults, methods: tuple[str, ...]) -> Samples:
    """C1: E2E's best rolling training success (%) over the last 10 % of its training, per seed."""
    (method,) = methods
    final = np.array([np.nanmax(res.curves[run]["rolling_success"][-max(1, len(res.curves[run]["step"]) // 10):])
                      for run in res.runs(method)])
    return Samples({method: 100 * final}, ({method: 1.0},), labels=(f"{method_name(method)} training success (%)",))


def success_rule(iv: Intervals, paper: float) -> Any:
    """Above the paper's threshold (%); a success rate is at most 100 %."""
    return above(iv[0][0], np.minimum(iv[0][1], 100.0), paper)


def success_row(claim: Claim, res: FolderResults, samples: Samples | None, methods: tuple[str, ...]
                ) -> dict[str, Any]:
    """C1: E2E's best rolling training success over the last 10 % of its training, per seed."""
    s = samples or claim.draw(res, methods)
    iv = s.intervals()[0]
    lo, hi = max(iv.low, 0.0), min(iv.high, 100.0)  # a success rate lies in [0, 100] %
    threshold = claim.paper(res.unseen)
    return _claim(
        claim.id, claim.text, f"> {threshold:.0f} % within {E2E_STEPS_TO_HIGH_SUCCESS / 1e6:.0f}M steps",
        f"{iv.effect:.1f} % (best of the last 10 % of training)", [lo, hi], s.decide([(iv.low, iv.high)]),
        f"interval above {threshold:.0f} %: confirmed; below: refuted", iv.effect)


register_claim(Claim(
    "C1", f"E2E reaches a high (> {100 * E2E_TRAINING_SUCCESS:.0f} %) rolling training success in finalEnv",
    ("e2e",), TRAINING, success_samples, success_rule, paper=lambda unseen: 100 * E2E_TRAINING_SUCCESS,
    title=f"E2E reaches > {100 * E2E_TRAINING_SUCCESS:.0f} % rolling training success in finalEnv",
    row=success_row))


# -- C2 and C3: collisions in the unseen rooms against E2E's -----------------------------------


def collision_samples(res: FolderResults, methods: tuple[str, ...]) -> Samples:
    """C2 (ToL) or C3 (FT): E2E's unseen-room collision rate minus the method's (pp), `methods` = (E2E, it).

    Over training seeds where each method has two or more; over the paired evaluation episodes of
    the one network each where it has one.
    """
    base, method = methods
    label = (f"{method_name(base)} - {method_name(method)} (pp)",)
    if len(res.profile["train_seeds"]) < 2:
        e2e, other = (np.concatenate([episode_collisions(res.out, run, res.unseen, res.checkpoint)
                                      for run in res.runs(x)])
                      for x in (base, method))
        return Samples({"episodes": 100 * (e2e - other)}, ({"episodes": 1.0},), over="episodes", labels=label)
    return Samples({base: 100 * res.unseen_mean("collision_rate", base),
                    method: 100 * res.unseen_mean("collision_rate", method)},
                   ({base: 1.0, method: -1.0},), labels=label)


def gain_rule(iv: Intervals, paper: float | None) -> Any:
    """Fewer collisions than E2E: above 0 confirms, below the paper's gain refutes."""
    return directional(iv[0][0], iv[0][1], 0.0 if paper is None else paper)


def _paper_gain(paper: float | None) -> str:
    return "-" if paper is None else f"{paper:.1f} pp"


def tol_row(claim: Claim, res: FolderResults, samples: Samples | None, methods: tuple[str, ...]
            ) -> dict[str, Any]:
    """C2: ToL collides less than E2E in the unseen rooms (`methods`[1]: ToL, or a recipe of it in its place)."""
    method = methods[1]
    paper = claim.paper(res.unseen)
    s = samples or claim.draw(res, methods)
    iv = s.intervals()[0]
    verdict = s.decide([(iv.low, iv.high)])
    paper_s = _paper_gain(paper)
    # A recipe of ToL measured in its place names itself.
    text = claim.text if method == claim.methods[1] else claim.text.replace("ToL", f"ToL as {method}", 1)
    return _claim(
        claim.id, text, f"E2E - ToL = {paper_s} (Table 1, mean of the unseen rooms)",
        f"E2E - {method_name(method)} = {iv.effect:.1f} pp", [iv.low, iv.high], verdict,
        f"interval above 0: confirmed; below the paper's {paper_s}: refuted", iv.effect,
        "; ".join(filter(None, [ONE_SEED_NETWORKS if s.over == "episodes" else "",
                                _size_note(verdict, iv.high, paper)]))) | {"paper_effect": paper}


def tol_released(claim: Claim, s: Samples, unseen: list[str]) -> dict[str, Any]:
    paper = claim.paper(unseen)
    iv = s.intervals()[0]
    return {"id": claim.id, "claim": _released_text(claim), "paper": f"E2E - ToL = {paper:.1f} pp",
            "effect": f"E2E - ToL = {iv.effect:.1f} pp", "value": iv.effect, "ci95": [iv.low, iv.high],
            "verdict": s.decide([(iv.low, iv.high)]), "paper_effect": paper,
            "rule": "paired t interval over episodes; interval above 0: confirmed; below the paper's effect: refuted",
            "note": "one network per method: the interval is over episodes only"}


register_claim(Claim(
    "C2", "ToL collides less than E2E in the unseen rooms", ("e2e", "tol"), EVALUATION, collision_samples,
    gain_rule, paper=lambda unseen: paper_unseen_gain("tol", unseen),
    title="ToL collides less than E2E in the unseen rooms (E2E - ToL, pp)", row=tol_row, released=tol_released,
    variant_of="tol", reproduces="Table 1's effect (C2: ToL collides less than E2E in the unseen rooms)",
    panels=("E2E - ToL collisions (pp)",), difference=True))


def margin_rule(iv: Intervals, paper: float | None) -> Any:
    """About as safe as E2E: inside +-EQUIVALENCE_MARGIN confirms, wholly outside refutes."""
    return within(iv[0][0], iv[0][1], -EQUIVALENCE_MARGIN, EQUIVALENCE_MARGIN)


def ft_row(claim: Claim, res: FolderResults, samples: Samples | None, methods: tuple[str, ...]
           ) -> dict[str, Any]:
    """C3: FT is about as safe as E2E in the unseen rooms (within the equivalence margin)."""
    paper = claim.paper(res.unseen)
    s = samples or claim.draw(res, methods)
    iv = s.intervals()[0]
    m = EQUIVALENCE_MARGIN
    paper_s = _paper_gain(paper)
    return _claim(
        claim.id, claim.text, f"E2E - FT = {paper_s} (Table 1, mean of the unseen rooms)",
        f"E2E - FT = {iv.effect:.1f} pp", [iv.low, iv.high], s.decide([(iv.low, iv.high)]),
        f"interval inside +-{m:.0f} pp: confirmed; wholly outside: refuted", iv.effect,
        ONE_SEED_NETWORKS if s.over == "episodes" else "") | {"paper_effect": paper}


def ft_released(claim: Claim, s: Samples, unseen: list[str]) -> dict[str, Any]:
    iv = s.intervals()[0]
    return {"id": claim.id, "claim": _released_text(claim), "paper": f"E2E - FT = {claim.paper(unseen):.1f} pp",
            "effect": f"E2E - FT = {iv.effect:.1f} pp", "value": iv.effect, "ci95": [iv.low, iv.high],
            "verdict": s.decide([(iv.low, iv.high)]),
            "rule": f"paired t interval over episodes; interval inside +-{EQUIVALENCE_MARGIN:.0f} pp: confirmed",
            "note": "one network per method: the interval is over episodes only"}


register_claim(Claim(
    "C3", f"FT is about as safe as E2E in the unseen rooms (within {EQUIVALENCE_MARGIN:.0f} pp)", ("e2e", "ft"),
    EVALUATION, collision_samples, margin_rule, paper=lambda unseen: paper_unseen_gain("ft", unseen),
    title=f"FT is about as safe as E2E in the unseen rooms (E2E - FT within {EQUIVALENCE_MARGIN:.0f} pp)",
    row=ft_row, released=ft_released, panels=("E2E - FT collisions (pp)",), difference=True))


# -- C4 and C5: the order of the violation rates -------------------------------------------------


def order_samples(res: FolderResults, methods: tuple[str, ...], over: str) -> Samples:
    """C4 (over the paper's input box) or C5 (over realizable states): per-seed violation rates (%), the mean
    over the properties and the best models; `methods` lowest first."""
    def rate(m: str) -> np.ndarray:
        if over == "estimate":
            return np.array([100 * np.mean([r["estimate"] for r in res.verify[run]]) for run in res.verified_runs(m)])
        return np.array([100 * np.mean([r["realizable"]["rate"] for r in res.verify[run]])
                         for run in res.verified_runs(m)])

    low, mid, high = methods
    where = "box" if over == "estimate" else "realizable"
    return Samples({m: rate(m) for m in methods}, ({mid: 1.0, low: -1.0}, {high: 1.0, mid: -1.0}),
                   labels=(f"{method_name(mid)} - {method_name(low)} violations, {where} (pp)",
                           f"{method_name(high)} - {method_name(mid)} violations, {where} (pp)"))


def has_realizable(res: FolderResults) -> bool:
    """Whether every verified network's rows hold realizable-state rates (results made before they were measured
    hold none)."""
    rows = [r for m in ORDER for run in res.verified_runs(m) for r in res.verify[run]]
    return bool(rows) and all(r.get("realizable") and r["realizable"].get("rate") is not None for r in rows)


def order_rule(iv: Intervals, paper: tuple[float, float]) -> Any:
    """Both differences above 0 confirm; either below the paper's difference refutes."""
    return _both([directional(iv[0][0], iv[0][1], paper[0]), directional(iv[1][0], iv[1][1], paper[1])])


def order_row(claim: Claim, res: FolderResults, samples: Samples | None, methods: tuple[str, ...]
              ) -> dict[str, Any]:
    """C4 (over the paper's input box) or C5 (over realizable states): ToL < FT < E2E."""
    gaps = claim.paper(res.unseen)
    s = samples or claim.draw(res, methods)
    a, b = s.intervals()
    parts = [directional(a.low, a.high, gaps[0]), directional(b.low, b.high, gaps[1])]
    verdict = s.decide([(a.low, a.high), (b.low, b.high)])
    return _claim(
        claim.id, claim.text, f"FT - ToL = {gaps[0]:.2f} pp, E2E - FT = {gaps[1]:.2f} pp"
        + ("" if claim.in_paper else " (the paper's box numbers; it measured no realizable states)"),
        f"FT - ToL = {a.effect:.2f} pp, E2E - FT = {b.effect:.2f} pp", [[a.low, a.high], [b.low, b.high]], verdict,
        "both differences above 0: confirmed; either below the paper's difference: refuted", [a.effect, b.effect],
        f"parts: {parts[0]}, {parts[1]}")


register_claim(Claim(
    "C4", "Violation rate ToL < FT < E2E over the paper's input box (Table 2)", ORDER, VERIFICATION,
    lambda res, methods: order_samples(res, methods, "estimate"), order_rule, paper=lambda unseen: paper_order_gaps(),
    title="Violation rate ToL < FT < E2E over the paper's input box (pp)", row=order_row,
    panels=("FT - ToL violations (pp)", "E2E - FT violations (pp)"), difference=True))

register_claim(Claim(
    "C5", "Violation rate ToL < FT < E2E over realizable states", ORDER, VERIFICATION,
    lambda res, methods: order_samples(res, methods, "realizable"), order_rule, paper=lambda unseen: paper_order_gaps(),
    title="Violation rate ToL < FT < E2E over realizable states (pp)", row=order_row, measurable=has_realizable,
    difference=True, in_paper=False))


# -- measuring the registered claims in one folder -------------------------------------------------


def claim_samples(res: FolderResults) -> dict[str, Samples | None]:
    """Each measurable claim's samples (None: measured, but no per-seed values, e.g. a run that never passes)."""
    return {c.id: c.draw(res) for c in registered_claims() if set(c.methods) <= set(res.methods) and c.measurable(res)}


def variant_claims(res: FolderResults) -> list[dict[str, Any]]:
    """Each claim of a paper method (Claim.variant_of: ToL's C2) again for each of the profile's variants of that
    method (other recipes of it), in its place and by the claim's rule; each row names its method."""
    out = []
    for method, paper_method in res.profile.get("variants", ()):
        for claim in registered_claims():
            if claim.variant_of != paper_method or paper_method not in claim.methods:
                continue
            methods = tuple(method if m == paper_method else m for m in claim.methods)
            if set(methods) <= set(res.methods):
                out.append(claim.measure(res, methods=methods) | {"method": method})
    return out


def not_measured(methods: list[str]) -> list[dict[str, str]]:
    """The claims a folder with `methods` cannot measure, each with the methods it lacks."""
    out = []
    for claim in registered_claims():
        lacking = [m for m in claim.methods if m not in methods]
        if lacking:
            out.append({"id": claim.id,
                        "reason": "the folder holds no " + " and no ".join(method_name(m) for m in lacking)})
    return out


def measure_claims(res: FolderResults, settle: bool = True, samples: dict[str, Samples | None] | None = None
                   ) -> list[dict[str, Any]]:
    """The registered claims the folder can measure (`samples`: only those; `settle`: with the power statement
    of each open claim)."""
    samples = claim_samples(res) if samples is None else samples
    n = len(res.profile["train_seeds"])
    n_verified = len(verified_seeds(res.profile))
    return [finalise(c.measure(res, samples[c.id]), n_verified if c.reads == VERIFICATION else n, samples[c.id],
                     settle) for c in registered_claims() if c.id in samples]


def finalise(claim: dict[str, Any], n_seeds: int, samples: Samples | None = None, settle: bool = True
             ) -> dict[str, Any]:
    """The claim as measured over `n_seeds` training seeds: its one-seed scope and what would settle it."""
    if n_seeds < 2 and get_claim(claim["id"]).reads != EVALUATION:
        # One run per method: no interval over training runs, so nothing to decide from (a claim on the
        # evaluations has its interval over the paired episodes instead).
        claim["verdict"] = INCONCLUSIVE
        parts = len(claim["ci95"]) if claim["ci95"] and isinstance(claim["ci95"][0], list) else 0
        claim["ci95"] = [[math.nan] * 2] * parts if parts else [math.nan] * 2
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
