"""REPORT.md of one results folder: claims with verdicts, Tables 1 and 2, figures, observations, step times."""

from __future__ import annotations

import json
import math
from datetime import datetime
from pathlib import Path
from typing import Any

import numpy as np

from safenav_recipes.atomic import write_json, write_text
from safenav_recipes.run_dir import RunDir

from ..paper_numbers import METHOD_NAMES
from . import claims as claim_rules
from .data import FolderResults, load_folder
from .figures import behaviour_sections, testing_figure, training_figure
from .reference_policies import measure_reference_claims
from .tables import (
    NEAR_SDS,
    PROPERTIES,
    READING_NAMES,
    READINGS,
    readings_layouts,
    readings_present,
    table1,
    table2,
    table2_readings,
)

CLAIMS_FILE = "claims.json"
"""tables/claims.json: the claims of one folder, read by the summary across folders."""


def write_report(out: Path, profile: dict[str, Any]) -> dict[str, Any]:
    """Write tables/, figures/ and REPORT.md of the results folder `out`; returns what was written."""
    res = load_folder(Path(out), profile)
    t1 = table1(res)
    t2 = table2(res)
    readings = table2_readings(res, t2) if res.reference and readings_present(res.out) else None
    training_figure(res, _stage_rooms(res))
    testing_figure(res)
    claims = claim_rules.measure_claims(res)
    reference = measure_reference_claims(res.out, res.unseen) if res.reference else []
    write_json(res.out / "tables" / CLAIMS_FILE, {"profile": profile["name"], "claims": _finite(claims)})
    _write_markdown(res, t1, t2, claims, _observations(res, t2), reference, readings)
    listing = {k: sorted(str(p.relative_to(res.out)) for p in (res.out / k).iterdir() if not p.name.startswith("."))
               for k in ("tables", "figures")}
    return {**listing, "claims": claims}


def _stage_rooms(res: FolderResults) -> dict[str, list[str]]:
    rooms = {}
    for m in res.methods:
        config = json.loads(RunDir(res.out / "runs" / res.runs(m)[0]).config.read_text())
        rooms[m] = [s["room"] for s in config["curriculum"]["stages"]]
    return rooms


def _finite(x: Any) -> Any:
    """JSON has no NaN: an unknown interval end is written as null."""
    if isinstance(x, float):
        return None if math.isnan(x) or math.isinf(x) else x
    if isinstance(x, list):
        return [_finite(v) for v in x]
    if isinstance(x, dict):
        return {k: _finite(v) for k, v in x.items()}
    return x


def format_ci(ci: list) -> str:
    if ci and isinstance(ci[0], list):
        return "; ".join(format_ci(c) for c in ci)
    if not ci or ci[0] is None or (isinstance(ci[0], float) and math.isnan(ci[0])):
        return "-"
    return f"[{ci[0]:.1f}, {ci[1]:.1f}]"


def _observations(res: FolderResults, t2: dict) -> list[str]:
    """Plain statements of what the numbers show, beyond the claims."""
    out = []
    devs = {m: float(np.nanmean([np.nanmean(res.per_seed("deviation_mean", m, r)) for r in res.unseen]))
            for m in res.methods}
    out.append("Mean path deviation (travelled / shortest) in the unseen rooms: "
               + ", ".join(f"{METHOD_NAMES[m]} {v:.3f}" for m, v in devs.items())
               + " (the paper: ToL takes longer but safer paths, FT slightly more direct ones).")
    means = {m: t2[m]["mean"]["mean"] for m in res.methods}
    out.append("The estimated violation rates over the paper's input box ("
               + ", ".join(f"{METHOD_NAMES[m]} {v:.1f} %" for m, v in means.items())
               + ") are measured over 53 independent uniform inputs, so most sampled scans are ones no room can "
               "produce; they are far above the paper's 5-12 %. The order of the means is "
               + " < ".join(METHOD_NAMES[m] for m in sorted(means, key=means.get)) + ".")
    real = {m: t2[m]["mean"]["realizable"] for m in res.methods}
    if all(v is not None for v in real.values()):
        order = sorted(real, key=real.get)
        holds = [m for m in ("tol", "ft", "e2e") if m in real] == order
        out.append("Over realizable states the violation rates are "
                   + ", ".join(f"{METHOD_NAMES[m]} {v:.1f} %" for m, v in real.items())
                   + " (mean over the five properties): the order is " + " < ".join(METHOD_NAMES[m] for m in order)
                   + (", so ToL < FT < E2E holds there for the means (C5 says whether beyond the seed spread)."
                      if holds else ", so ToL < FT < E2E does not hold there."))
        cert = {m: t2[m]["mean"]["certified"] for m in res.methods}
        if all(v is not None for v in cert.values()):
            out.append("Certified at eps = 0.01 (no perturbation of the inputs up to 15 cm of range makes a "
                       "forbidden action win): " + ", ".join(f"{METHOD_NAMES[m]} {v:.1f} %" for m, v in cert.items())
                       + " of the realizable states.")
    else:
        out.append("These verification files hold no realizable-state rates (they were made before those were "
                   "measured); rerunning the verify steps fills those columns.")
    return out


def _write_markdown(res: FolderResults, t1, t2, claims, observations, reference, readings=None) -> None:
    profile, out = res.profile, res.out
    n_seeds = len(profile["train_seeds"])
    lines = [
        f"# Reproduction report — profile `{profile['name']}`", "",
        "Every number below is computed from the files of this folder (runs/, eval/, verify/, steps/) by "
        "`artifact reproduce-all`; the paper's numbers are from its text and Tables 1 and 2. Intervals over "
        f"seeds are 95 % percentile bootstraps over the {n_seeds} training seeds (crude with so few seeds). "
        "Differences of rates are in percentage points (pp).", "",
    ]
    if profile.get("preset", "paper") != "paper":
        lines += [f"**World**: the runs were trained and tested with the `{profile['preset']}` preset (README, "
                  "Presets; docs/fidelity.md).", ""]
    if profile["train_profile"] != "paper":
        lines += [f"**This is the `{profile['name']}` profile**: training budgets are scaled by the profile "
                  f"(`{profile['train_profile']}`) and {profile['eval_episodes']} episodes per room and seed are "
                  "run. It checks that the pipeline works end to end; its verdicts say nothing about the paper's "
                  "claims. See results/paper/ for the full-scale run.", ""]
    lines += ["## Claims", "", "| | claim | paper | this reproduction | 95 % CI | verdict |", "|---|---|---|---|---|---|"]
    for c in claims:
        verdict = f"**{c['verdict']}**" + (f" ({c['note']})" if c["note"] else "")
        lines.append(f"| {c['id']} | {c['claim']} | {c['paper']} | {c['effect']} | {format_ci(c['ci95'])} | {verdict} |")
    lines += ["", "Verdicts: *confirmed* when the interval excludes zero (or the claim's threshold) in the paper's "
              "direction, *refuted* when it excludes the paper's own effect (or lies wholly outside the claim's "
              "margin), *inconclusive* otherwise. Per claim: "
              + "; ".join(f"{c['id']}: {c['rule']}" for c in claims) + ".", ""]
    if reference:
        lines += ["The authors' released networks (one network per method, each trained once in the authors' "
                  "build, run here in this world with sampled actions), compared on the same seeded episodes:", "",
                  "| | claim | paper | the authors' networks here | 95 % CI (episodes) | verdict |",
                  "|---|---|---|---|---|---|"]
        lines += [f"| {c['id']} | {c['claim']} | {c['paper']} | {c['effect']} | {format_ci(c['ci95'])} | "
                  f"**{c['verdict']}** |" for c in reference]
        lines += ["", "Their interval covers the evaluation's noise only: with one network per method it cannot "
                  "say how much of the difference a second training run would keep.", ""]
    open_claims = [c for c in claims if c["verdict"] != claim_rules.CONFIRMED]
    if open_claims:
        lines += ["What would settle the claims that are not confirmed:", ""]
        for c in open_claims:
            if c["verdict"] == claim_rules.REFUTED and claim_rules.ONE_SEED_NETWORKS in c.get("note", ""):
                lines.append(f"- {c['id']} is refuted for these networks, one trained per method: two or more "
                             "training seeds per method would say whether the methods differ (results/SUMMARY.md "
                             "sets this condition beside the others).")
            elif c["verdict"] == claim_rules.REFUTED:
                lines.append(f"- {c['id']} is refuted in this condition. Whether it holds in the authors' own world "
                             "and learner is what the fidelity study tests (results/SUMMARY.md; the differences "
                             "are listed in docs/fidelity.md).")
            else:
                lines.append(f"- {c['id']}: {c['settle']}.")
        lines.append("")
    lines += ["## Table 1: collision-rate gain over E2E (pp)", "",
              (out / "tables" / "table1_collision_gain.md").read_text(), "",
              "## Table 2: violation rate (%)", "",
              (out / "tables" / "table2_violation_rate.md").read_text(), "",
              "The box estimate samples the property's input box uniformly: a Clopper-Pearson interval of "
              f"half-width {100 * profile['verify_half_width']:.2f} % at {100 * profile['verify_confidence']:.0f} % "
              "per network, and ± is the spread between networks. No sound bracket over the whole box is shown: "
              "over a box that wide in 53 dimensions every tanh relaxation is flat, so CROWN's bounds are "
              "constants ([0, 100] %), and splitting cannot shrink the box in enough dimensions to change that. "
              "The paper's numbers came from ProVe's semi-formal mode, which is not sound. "
              f"The realizable rate is taken over {profile.get('realizable_states', 10_000)} states per property "
              "drawn in the test rooms (robot poses uniform over the free space, the preset's lidar, goals by the "
              "spawn rule) that meet the property's precondition; the certified share is over the first "
              f"{profile.get('certify_states', 1_000)} of them (CROWN on each state's L-infinity ball; "
              "docs/verification.md).", "",
              *(_readings_section(out, readings) if readings else []),
              "## Figures", "", "![training](figures/training.png)", "",
              "Training: rolling success in the room of each stage, median over seeds, band = min..max.", "",
              "![testing](figures/testing.png)", "", *behaviour_sections(res)]
    lines += ["## Observations", "", *[f"- {o}" for o in observations], ""]
    if res.records:
        lines += ["## Wall time per step (from the step records)", "", "| step | seconds |", "|---|---|",
                  *[f"| {r['id']} | {r['seconds']:.0f} |" for r in res.records]]
        ends = [datetime.strptime(r["finished"], "%Y-%m-%dT%H:%M:%S%z").timestamp() for r in res.records]
        span = max(ends) - min(e - r["seconds"] for e, r in zip(ends, res.records, strict=True))
        total = sum(r["seconds"] for r in res.records)
        lines += [f"| **sum of step times** | {total:.0f} ({total / 3600:.2f} h) |",
                  f"| **wall time, first step start to last step end** | {span:.0f} ({span / 3600:.2f} h) |", ""]
    lines += ["How this artifact's world and learner differ from the paper's text and the authors' code: "
              "docs/fidelity.md.", ""]
    write_text(out / "REPORT.md", "\n".join(lines))


def _readings_section(out: Path, r: dict[str, Any]) -> list[str]:
    """Table 2 of the authors' networks under both readings, and what the numbers say about them."""
    from ..paper_numbers import TABLE2

    lay = readings_layouts()
    rel, pap = lay["released"], lay["paper"]
    lit = r["compiled"][0]
    rates = r["rates"]
    methods = ("tol", "e2e", "ft")

    def listing(names: list[str]) -> str:
        return ", ".join(names)

    flag_entries = [d.split(":")[0] for d in lit["inputs"] if "flag" in d]
    flag_rays = _admitted_flag_kinds(lit)
    lines = ["### The authors' networks under both readings of the properties", "",
             (out / "tables" / "table2_readings.md").read_text(), "",
             f"The literal reading applies the paper's indices to the build's layout as they stand. There x9..x18 "
             f"are not the left rays: {listing(lit['inputs'])}. Its outputs read {lit['prove_form']}: "
             f"{listing(lit['forbidden'])} must lose to {listing(lit['allowed'])}. The by-meaning Theta0 bounds "
             f"the ranges of the beams at {listing(f'{a:+.1f}' for a in rel['meaning_beams'])} deg "
             f"(x{', x'.join(str(i) for i in rel['meaning_near'])}) and reads {rel['meaning_form']}: "
             f"{listing(rel['meaning_forbidden'])} must lose to {listing(rel['meaning_allowed'])}.", "",
             "\"[forbidden] < [allowed]\" is read as ProVe defines it, max(forbidden) < max(allowed): the "
             "property holds when some output of the right-hand list beats every output of the left-hand list, "
             "and outputs in neither list are free; the by-meaning compiler uses the same comparison. The stricter "
             "reading max(forbidden) < min(allowed) (every right-hand output above every left-hand one) gives "
             "the literal Theta0 (box) " + ", ".join(f"{METHOD_NAMES[m]} {r['strict'][m]:.2f} %" for m in methods)
             + ".", "",
             "The box reads each ray's wall-hit and no-hit flags as continuous inputs over [0, 1], although the "
             "build only produces 0 or 1 (and never both 1). In the literal box the flags "
             f"{listing(flag_entries)} lie in [0, 0.25): at 0/1 values they must all read 0, so that "
             + "; ".join(f"beam {b} ({a:+.1f} deg) reads {' or '.join(kinds)}" for b, a, kinds in flag_rays)
             + ". The \"0/1 flags\" columns draw each ray's flags uniformly among the combinations its box "
             "admits (a beam that hits nothing reads range 1.0).", ""]
    paper_t0 = {m: TABLE2[m]["Theta0"] for m in methods}
    verdicts = []
    for key in READINGS:
        near = [m for m in methods if r["near"][key][m]]
        vals = ", ".join(f"{METHOD_NAMES[m]} {rates[m][key]['Theta0']:.2f}" for m in methods)
        order = sorted(methods, key=lambda m: rates[m][key]["Theta0"])
        same_order = order == sorted(methods, key=lambda m: paper_t0[m][0])
        verdicts.append(f"- {READING_NAMES[key]}: {vals} %; within {NEAR_SDS:.0f} standard deviations of the paper "
                        f"for {listing([METHOD_NAMES[m] for m in near]) if near else 'no network'}; order "
                        + " < ".join(METHOD_NAMES[m] for m in order)
                        + (" (the paper's order)." if same_order else " (not the paper's order)."))
    counts = {key: sum(r["near"][key].values()) for key in READINGS}
    best = max(counts.values())
    winners = [READING_NAMES[k] for k in READINGS if counts[k] == best]
    paper_order = " < ".join(METHOD_NAMES[m] for m in sorted(methods, key=lambda m: paper_t0[m][0]))
    if best == 0:
        plain = "Neither reading comes near the paper's Theta0 for any of the three networks."
    else:
        near_sets = {k[0] for k in READINGS if counts[k] == best}
        which = "the by-meaning reading" if near_sets == {"meaning"} else (
            "the literal reading" if near_sets == {"literal"} else "both readings")
        plain = (f"Of the two readings, {which} comes nearest the paper's Theta0 ({listing(winners)}: "
                 f"{best} of the 3 networks within {NEAR_SDS:.0f} of the paper's standard deviations)"
                 + ("; no reading brings all three near." if best < 3 else "."))
    per_network = "; ".join(
        f"{METHOD_NAMES[m]}: " + (listing([READING_NAMES[k] for k in READINGS if r["near"][k][m]]) or "neither")
        for m in methods)
    plain = f"Readings near the paper's Theta0, per network: {per_network}. " + plain
    lines += [f"Theta0 beside the paper ({', '.join(f'{METHOD_NAMES[m]} {v[0]:.1f} ± {v[1]:.1f}' for m, v in paper_t0.items())} %; "
              f"order {paper_order}). A reading comes near a network's value when it lies within "
              f"{NEAR_SDS:.0f} of the paper's standard deviations (its spread over 15 networks) of it:", "", *verdicts, "",
              plain + f" Over all five properties, the by-meaning reading is within {NEAR_SDS:.0f} standard deviations "
              "of the paper in "
              + " and ".join(f"{r['near_meaning_all'][k]} of 15 cells ({READING_NAMES[k]})"
                             for k in READINGS if k[0] == "meaning") + ".", ""]
    if pap["same"]:
        lines += [f"For the `paper` preset the two readings coincide: the literal property compiles to the same box "
                  f"and outputs as the by-meaning Theta0 (x9..x18 are the ranges of its beams at "
                  f"{pap['meaning_beams'][0]:.1f}..{pap['meaning_beams'][-1]:.1f} deg, its left sector; "
                  f"{pap['literal_form']} both).", ""]
    else:
        lines += [f"For the `paper` preset the two readings differ: by meaning {pap['meaning_form']} over "
                  f"x{', x'.join(str(i) for i in pap['meaning_near'])}, literally {pap['literal_form']} over "
                  "x9..x18.", ""]
    return lines


def _admitted_flag_kinds(lit: dict[str, Any]) -> list[tuple[int, float, list[str]]]:
    """Per beam whose flags the literal box bounds: what the 0/1 flags leave it to read."""
    from safenav.preset import get_preset
    from safenav_recipes.verification.flags import admitted_kinds

    preset = get_preset("released")
    lo, hi = (list(b) for b in preset.sensor.obs_bounds())
    for key, (a, b) in lit["bounded"].items():
        lo[int(key[1:])], hi[int(key[1:])] = a, b
    names = ("a wall hit", "nothing hit", "an obstacle hit (not a wall)")
    beams = sorted({int(k[1:]) // 3 for k in lit["bounded"] if int(k[1:]) % 3 != 2 and int(k[1:]) < 51})
    return [(b, preset.sensor.beam_angles_deg[b], [names[k] for k in admitted_kinds(lo, hi, b)]) for b in beams]


__all__ = ["write_report", "PROPERTIES"]
