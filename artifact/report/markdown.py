"""REPORT.md of one results folder: claims with verdicts, Tables 1 and 2, figures, observations, step times."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from datetime import datetime
from pathlib import Path
from typing import Any

import numpy as np

from safenav_recipes.atomic import write_json, write_text

from ..numerics import cpu_name, same_cpu_type
from ..paper_numbers import TABLE2, TABLE2_NETWORKS, method_name
from . import claims as claim_rules
from .alongside import alongside_lines, compare_checkpoints
from .claims import CLAIMS_FILE
from .data import FolderResults, load_folder
from .figures import behaviour_sections, testing_figure, training_figure
from .lottery import lottery_lines, seed_lottery
from .reference_policies import measure_reference_claims
from .statistics import METHOD_SENTENCE
from .tables import (
    NEAR_SDS,
    READING_NAMES,
    READINGS,
    gain_metrics,
    gain_table,
    paper_order,
    readings_layouts,
    readings_present,
    table2,
    table2_readings,
)
from .weights import weight_readings, weights_lines


@dataclass
class Report:
    """What REPORT.md is written from: the folder's results and everything computed from them."""

    res: FolderResults
    t1: dict[str, Any]
    """Each gain table's gains (tables.GainMetric), by its key: Table 1's is "collision_rate"."""
    t2: dict[str, Any]
    claims: list[dict[str, Any]]
    missing: list[dict[str, str]]
    """Claims the folder cannot measure, with the methods it lacks."""
    reference: list[dict[str, Any]]
    """The authors' networks' claims (paired over episodes)."""
    readings: dict[str, Any] | None
    lottery: dict[str, Any]
    observations: list[str] = field(default_factory=list)
    alongside: dict[str, Any] = field(default_factory=dict)
    """Further checkpoints (profile also_evaluate): their runs and the evaluation claims measured with them."""
    variants: list[dict[str, Any]] = field(default_factory=list)
    """ToL's claim measured again for each other recipe of ToL the profile trains (profile `variants`)."""
    weights: dict[str, Any] = field(default_factory=dict)
    """What the networks' weights say (report.weights)."""

    @property
    def out(self) -> Path:
        return self.res.out

    @property
    def profile(self) -> dict[str, Any]:
        return self.res.profile


def write_report(out: Path, profile: dict[str, Any]) -> dict[str, Any]:
    """Write tables/, figures/ and REPORT.md of the results folder `out`; returns what was written."""
    res = load_folder(Path(out), profile)
    t1 = {metric.key: gain_table(res, metric) for metric in gain_metrics()}
    t2 = table2(res)
    readings = table2_readings(res, t2) if readings_present(res.out, list(res.reference)) else None
    training_figure(res, res.stage_rooms)
    testing_figure(res)
    claims = claim_rules.measure_claims(res)
    missing = claim_rules.not_measured(res.methods)
    reference = measure_reference_claims(res.out, res.unseen, list(res.reference)) if res.reference else []
    lottery = seed_lottery(res)
    alongside = compare_checkpoints(res, claims)
    variants = claim_rules.variant_claims(res)
    weights = weight_readings(res)
    write_json(res.out / "tables" / CLAIMS_FILE, {"profile": profile["name"], "claims": _finite(claims),
                                                   "not_measured": missing, "interval": METHOD_SENTENCE,
                                                   **({"alongside": _finite(alongside)} if alongside else {}),
                                                   **({"variants": _finite(variants)} if variants else {})})
    report = Report(res, t1, t2, claims, missing, reference, readings, lottery, alongside=alongside,
                    variants=variants, weights=weights)
    report.observations = _observations(res, t2)
    write_text(res.out / "REPORT.md", "\n".join(line for section in SECTIONS for line in section(report)))
    listing = {k: sorted(str(p.relative_to(res.out)) for p in (res.out / k).iterdir() if not p.name.startswith("."))
               for k in ("tables", "figures")}
    return {**listing, "claims": claims}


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


def _seeds(n: int) -> str:
    return "One training seed" if n == 1 else f"{n} training seeds"


def _names(methods: list[str]) -> str:
    return ", ".join(method_name(m) for m in methods)


def _observations(res: FolderResults, t2: dict) -> list[str]:
    """Plain statements of what the numbers show, beyond the claims."""
    from safenav.preset import get_preset

    out = []
    n_props = len(res.properties)
    devs = {m: float(np.nanmean([np.nanmean(res.per_seed("deviation_mean", m, r)) for r in res.unseen]))
            for m in res.methods}
    out.append("Mean path deviation (travelled / shortest) in the unseen rooms: "
               + ", ".join(f"{method_name(m)} {v:.3f}" for m, v in devs.items())
               + " (the paper: ToL takes longer but safer paths, FT slightly more direct ones).")
    means = {m: t2[m]["mean"]["mean"] for m in res.methods}
    inputs = get_preset(res.profile.get("preset", "paper")).sensor.obs_size
    paper = [v[0] for m in TABLE2 for p, v in TABLE2[m].items() if p != "mean"]
    paper_props = len([p for p in next(iter(TABLE2.values())) if p != "mean"])
    if n_props != paper_props:
        out.append(f"Table 2's Mean rows average this study's {n_props} properties; the paper's means are over its "
                   f"{paper_props}, so the two Mean columns are not the same average.")
    out.append(f"The estimated violation rates over the paper's input box (mean over the {n_props} properties: "
               + ", ".join(f"{method_name(m)} {v:.1f} %" for m, v in means.items())
               + f") are measured over {inputs} independent uniform inputs, so most sampled scans are ones no room "
               f"can produce; the paper reports {min(paper):.1f}-{max(paper):.1f} %. The order of the means is "
               + " < ".join(method_name(m) for m in sorted(means, key=means.get)) + ".")
    real = {m: t2[m]["mean"]["realizable"] for m in res.methods}
    if all(v is not None for v in real.values()):
        order = sorted(real, key=real.get)
        claimed = [m for m in claim_rules.ORDER if m in real]
        holds = [m for m in order if m in claimed] == claimed
        named = " < ".join(method_name(m) for m in claimed)
        out.append("Over realizable states the violation rates are "
                   + ", ".join(f"{method_name(m)} {v:.1f} %" for m, v in real.items())
                   + f" (mean over the {n_props} properties): the order is "
                   + " < ".join(method_name(m) for m in order)
                   + (f", so {named} holds there for the means (C5 says whether beyond the seed spread)."
                      if holds else f", so {named} does not hold there."))
        cert = {m: t2[m]["mean"]["certified"] for m in res.methods}
        if all(v is not None for v in cert.values()):
            # The ranges are divided by the robot's own lidar range, so eps is a distance of that robot's.
            cm = 100 * 0.01 * res.robot.lidar_range
            out.append(f"Certified at eps = 0.01 (no perturbation of the inputs up to {cm:.0f} cm of range, 0.01 of "
                       f"{res.robot.name}'s {res.robot.lidar_range:g} m lidar, makes a forbidden action win): " + ", ".join(f"{method_name(m)} {v:.1f} %" for m, v in cert.items())
                       + " of the realizable states.")
    else:
        out.append("These verification files hold no realizable-state rates (they were made before those were "
                   "measured); rerunning the verify steps fills those columns.")
    return out


# -- sections of REPORT.md, in order: each takes the Report and returns its lines ------


def _header(r: Report) -> list[str]:
    profile = r.profile
    lines = [
        f"# Reproduction report — profile `{profile['name']}`", "",
        "Every number below is computed from the files of this folder (runs/, eval/, verify/, steps/) by "
        "`artifact reproduce-all`; the paper's numbers are from its text and Tables 1 and 2. "
        f"{METHOD_SENTENCE} {_seeds(len(profile['train_seeds']))} per method ({_names(r.res.methods)}). Differences of rates are in percentage points (pp).", "",
    ]
    if profile.get("preset", "paper") != "paper":
        lines += [f"**World**: the runs were trained and tested with the `{profile['preset']}` preset (docs/environments.md, "
                  "Presets; docs/fidelity.md).", ""]
    lines += [_made_on(r.res.records), ""]
    shared = sorted({(x["config"]["method"], x["config"]["prefix"]["run"].rsplit("-s", 1)[0],
                      x["config"]["prefix"]["stages"]) for x in r.res.records
                     if x["id"].startswith("train/") and "prefix" in x.get("config", {})})
    for method, source, stages in shared:
        rooms = ", ".join(r.res.stage_rooms.get(method, [])[:stages])
        lines += [f"**Shared prefix**: each {method_name(method)} run starts from the {method_name(source)} run of "
                  f"its seed at the end of {'its first stage' if stages == 1 else f'its first {stages} stages'} "
                  f"({rooms}), which their curricula share; it is "
                  f"the run trained from scratch, bit for bit (docs/fidelity.md, Shared prefixes). Its training "
                  "step's time covers its own stages only.", ""]
    if profile.get("robot") is not None:
        robot = r.res.robot
        lines += [f"**Robot**: `{robot.name}` ({robot.description or 'the profile names it'}): a "
                  f"{robot.length:.2f} x {robot.width:.2f} m footprint, its lidar at {robot.lidar_height:.2f} m with a "
                  f"{robot.lidar_range:g} m range; spawns, goal contact and shortest paths follow its footprint.", ""]
    if profile["train_profile"] != "paper":
        lines += [f"**This is the `{profile['name']}` profile**: training budgets are scaled by the profile "
                  f"(`{profile['train_profile']}`) and {profile['eval_episodes']} episodes per room and seed are "
                  "run. It checks that the pipeline works end to end; its verdicts say nothing about the paper's "
                  "claims. See results/paper/ for the full-scale run.", ""]
    return lines


def _made_on(records: list[dict[str, Any]]) -> str:
    """Which CPUs and numerics pins made the folder's steps (from their records), and what that means for a rerun."""
    # [cpu, pin, steps]: records of one CPU type and pin count together, named by the most detailed record
    # (records from before the design was recorded name the model and features only).
    groups: list[list[Any]] = []
    # The report step is left out: it computes the tables from the files, which round alike on every CPU
    # under the pin, and a report made again elsewhere says nothing of where the data were made.
    for rec in (r for r in records if r.get("id") != "report"):
        machine = rec.get("machine") or {}
        cpu = machine.get("cpu") or {}
        pin = (machine.get("numerics") or {}).get("pin")
        group = next((g for g in groups if g[1] == pin and same_cpu_type(g[0], cpu)), None)
        if group is None:
            groups.append([cpu, pin, 1])
            continue
        group[2] += 1
        if cpu.get("design") and not group[0].get("design"):
            group[0] = cpu
    parts = "; ".join(f"{cpu_name(cpu)}, {f'numerics pin `{pin}`' if pin else 'no numerics pin'} "
                      f"({n} step{'s' if n != 1 else ''})" for cpu, pin, n in groups)
    if len(groups) == 1 and groups[0][0] and groups[0][1]:
        return (f"**Made on**: {parts}. A rerun on the same CPU design under the same pin gives the same bits; "
                "elsewhere `artifact compare` gives a statistical verdict (docs/reproducing.md, Numerics).")
    return (f"**Made on**: {parts}. Not every step is known to come from one CPU design under one numerics "
            "pin, so a rerun can reproduce it only statistically (`artifact compare`; docs/reproducing.md, Numerics).")


def _claims(r: Report) -> list[str]:
    claims = r.claims
    lines = ["## Claims", "", "| | claim | paper | this reproduction | 95 % CI | verdict |", "|---|---|---|---|---|---|"]
    for c in claims:
        verdict = f"**{c['verdict']}**" + (f" ({c['note']})" if c["note"] else "")
        lines.append(f"| {c['id']} | {c['claim']} | {c['paper']} | {c['effect']} | {format_ci(c['ci95'])} | {verdict} |")
    lines += [""]
    if r.missing:
        lines += ["Not measured here: " + "; ".join(f"{x['id']} ({x['reason']})" for x in r.missing) + ".", ""]
    lines += ["Verdicts: *confirmed* when the interval excludes zero (or the claim's threshold) in the paper's "
              "direction, *refuted* when it excludes the paper's own effect (or lies wholly outside the claim's "
              "margin), *inconclusive* otherwise. Per claim: "
              + "; ".join(f"{c['id']}: {c['rule']}" for c in claims) + ".", ""]
    if r.reference:
        lines += ["The authors' released networks (one network per method, each trained once in the authors' "
                  "build, run here in this world with sampled actions), compared on the same seeded episodes:", "",
                  "| | claim | paper | the authors' networks here | 95 % CI (episodes) | verdict |",
                  "|---|---|---|---|---|---|"]
        lines += [f"| {c['id']} | {c['claim']} | {c['paper']} | {c['effect']} | {format_ci(c['ci95'])} | "
                  f"**{c['verdict']}** |" for c in r.reference]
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
    return lines


def _tables(r: Report) -> list[str]:
    profile, out = r.profile, r.out
    inputs = _obs_size(profile)
    gains = [line for metric in gain_metrics()
             for line in (f"## {metric.title} ({metric.unit})", "", (out / "tables" / f"{metric.file}.md").read_text(), "")]
    return [*gains,
            "## Table 2: violation rate (%)", "",
            *_verified_line(profile),
            (out / "tables" / "table2_violation_rate.md").read_text(), "",
            "The box estimate samples the property's input box uniformly: a Clopper-Pearson interval of "
            f"half-width {100 * profile['verify_half_width']:.2f} % at {100 * profile['verify_confidence']:.0f} % "
            "per network, and ± is the spread between networks. No sound bracket over the whole box is shown: "
            f"over a box that wide in {inputs} dimensions every tanh relaxation is flat, so CROWN's bounds are "
            "constants ([0, 100] %), and splitting cannot shrink the box in enough dimensions to change that. "
            "The paper's numbers came from ProVe's semi-formal mode, which is not sound. "
            f"The realizable rate is taken over {profile.get('realizable_states', 10_000)} states per property "
            "drawn in the test rooms (robot poses uniform over the free space, the preset's lidar, goals by the "
            "spawn rule) that meet the property's precondition; the certified share is over the first "
            f"{profile.get('certify_states', 1_000)} of them (CROWN on each state's L-infinity ball; "
            "docs/verification.md).", "",
            *(_readings_section(out, r.readings, r.res.properties) if r.readings else [])]


def _verified_line(profile: dict[str, Any]) -> list[str]:
    """Which runs Table 2, C4 and C5 cover, where the profile verifies only some training seeds."""
    seeds = profile.get("verify_seeds")
    if seeds is None:
        return []
    return [f"Verified: the runs of training seeds {', '.join(map(str, seeds))} of "
            f"{', '.join(map(str, profile['train_seeds']))} (Table 2, C4 and C5); the evaluations cover every seed.",
            ""]


def _obs_size(profile: dict[str, Any]) -> int:
    from safenav.preset import get_preset

    return get_preset(profile.get("preset", "paper")).sensor.obs_size


def _lottery(r: Report) -> list[str]:
    return lottery_lines(r.lottery, r.out)


def _variants(r: Report) -> list[str]:
    if not r.variants:
        return []
    lines = ["## Other recipes of ToL", "",
             f"ToL's claim ({', '.join(dict.fromkeys(c['id'] for c in r.variants))}) measured again with each other "
             "ToL recipe this folder trains in ToL's place, by the "
             "same rule and interval (the recipes' curricula: "
             + "; ".join(f"{method_name(m)}: {_curriculum_text(r, m)}" for m in [c["method"] for c in r.variants])
             + ").", "",
             "| recipe | claim | paper | this reproduction | 95 % CI | verdict |", "|---|---|---|---|---|---|"]
    for c in r.variants:
        verdict = f"**{c['verdict']}**" + (f" ({c['note']})" if c["note"] else "")
        lines.append(f"| {method_name(c['method'])} | {c['claim']} | {c['paper']} | {c['effect']} | "
                     f"{format_ci(c['ci95'])} | {verdict} |")
    return lines + [""]


def _curriculum_text(r: Report, method: str) -> str:
    """A method's curriculum, as its runs' config.json holds it: each stage's room and frozen layers."""
    import json

    from ..layout import ResultsDir

    config = ResultsDir(r.out).run(r.res.runs(method)[0]).config
    stages = json.loads(config.read_text())["curriculum"]["stages"]
    return ", ".join(f"{s['room']} " + (f"(layers {'-'.join(map(str, s['freeze']))} frozen"
                                        + (", critic too)" if s.get("freeze_critic") else ")") if s["freeze"]
                                        else "(nothing frozen)") for s in stages)


def _weights(r: Report) -> list[str]:
    return weights_lines(r.weights, r.out)


def _alongside(r: Report) -> list[str]:
    return alongside_lines(r.alongside, r.profile.get("eval_model", "best"))


FIGURES = [
    ("training", "Training: rolling success in the room of each stage, median over seeds, band = min..max."),
    ("testing", ""),
]
"""REPORT.md's figures, in order: (figures/<name>.png, the caption below it; "" for none)."""


def _figures(r: Report) -> list[str]:
    lines = ["## Figures", ""]
    for name, caption in FIGURES:
        if (r.out / "figures" / f"{name}.png").exists():
            lines += [f"![{name}](figures/{name}.png)", ""] + ([caption, ""] if caption else [])
    return lines + behaviour_sections(r.res)


def _observations_section(r: Report) -> list[str]:
    return ["## Observations", "", *[f"- {o}" for o in r.observations], ""]


def _wall_time(r: Report) -> list[str]:
    records = r.res.records
    if not records:
        return []
    lines = ["## Wall time per step (from the step records)", "", "| step | seconds |", "|---|---|",
             *[f"| {x['id']} | {x['seconds']:.0f} |" for x in records]]
    # The report step is left out of the span: a report made again later would stretch it to that day.
    timed = [x for x in records if x["id"] != "report"] or records
    ends = [datetime.strptime(x["finished"], "%Y-%m-%dT%H:%M:%S%z").timestamp() for x in timed]
    span = max(ends) - min(e - x["seconds"] for e, x in zip(ends, timed, strict=True))
    total = sum(x["seconds"] for x in records)
    return lines + [f"| **sum of step times** | {total:.0f} ({total / 3600:.2f} h) |",
                    f"| **wall time, first step start to last step end (the report aside)** | {span:.0f} "
                    f"({span / 3600:.2f} h) |", ""]


def _footer(r: Report) -> list[str]:
    return ["How this artifact's world and learner differ from the paper's text and the authors' code: "
            "docs/fidelity.md.", ""]


SECTIONS = [_header, _claims, _variants, _alongside, _tables, _lottery, _weights, _figures, _observations_section,
            _wall_time, _footer]
"""REPORT.md, section by section; a new section is one more function here."""


def _readings_section(out: Path, r: dict[str, Any], props: list[str]) -> list[str]:
    """Table 2 of the authors' networks under both readings, and what the numbers say about them."""
    from ..paper_numbers import paper_table2

    lay = readings_layouts()
    rel, pap = lay["released"], lay["paper"]
    lit = r["compiled"][0]
    rates = r["rates"]
    methods = paper_order(r["methods"])
    paper_t0 = {m: paper_table2(m, "Theta0") for m in methods if paper_table2(m, "Theta0") is not None}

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
             "the literal Theta0 (box) " + ", ".join(f"{method_name(m)} {r['strict'][m]:.2f} %" for m in methods)
             + ".", "",
             "The box reads each ray's wall-hit and no-hit flags as continuous inputs over [0, 1], although the "
             "build only produces 0 or 1 (and never both 1). In the literal box the flags "
             f"{listing(flag_entries)} lie in [0, 0.25): at 0/1 values they must all read 0, so that "
             + "; ".join(f"beam {b} ({a:+.1f} deg) reads {' or '.join(kinds)}" for b, a, kinds in flag_rays)
             + ". The \"0/1 flags\" columns draw each ray's flags uniformly among the combinations its box "
             "admits (a beam that hits nothing reads range 1.0).", ""]
    with_paper = list(paper_t0)
    n = len(with_paper)
    words = {1: "the one network", 2: "both networks", 3: "the three networks"}.get(n, f"the {n} networks")
    verdicts = []
    for key in READINGS:
        near = [m for m in with_paper if r["near"][key][m]]
        vals = ", ".join(f"{method_name(m)} {rates[m][key]['Theta0']:.2f}" for m in methods)
        order = sorted(with_paper, key=lambda m: rates[m][key]["Theta0"])
        same_order = order == sorted(with_paper, key=lambda m: paper_t0[m][0])
        verdicts.append(f"- {READING_NAMES[key]}: {vals} %; within {NEAR_SDS:.0f} standard deviations of the paper "
                        f"for {listing([method_name(m) for m in near]) if near else 'no network'}; order "
                        + " < ".join(method_name(m) for m in order)
                        + (" (the paper's order)." if same_order else " (not the paper's order)."))
    counts = {key: sum(r["near"][key][m] for m in with_paper) for key in READINGS}
    best = max(counts.values())
    winners = [READING_NAMES[k] for k in READINGS if counts[k] == best]
    order_s = " < ".join(method_name(m) for m in sorted(with_paper, key=lambda m: paper_t0[m][0]))
    if best == 0:
        plain = f"Neither reading comes near the paper's Theta0 for any of {words}."
    else:
        near_sets = {k[0] for k in READINGS if counts[k] == best}
        which = "the by-meaning reading" if near_sets == {"meaning"} else (
            "the literal reading" if near_sets == {"literal"} else "both readings")
        plain = (f"Of the two readings, {which} comes nearest the paper's Theta0 ({listing(winners)}: "
                 f"{best} of the {n} networks within {NEAR_SDS:.0f} of the paper's standard deviations)"
                 + (f"; no reading brings all {n} near." if best < n else "."))
    per_network = "; ".join(
        f"{method_name(m)}: " + (listing([READING_NAMES[k] for k in READINGS if r["near"][k][m]]) or "neither")
        for m in with_paper)
    plain = f"Readings near the paper's Theta0, per network: {per_network}. " + plain
    lines += [f"Theta0 beside the paper ({', '.join(f'{method_name(m)} {v[0]:.1f} ± {v[1]:.1f}' for m, v in paper_t0.items())} %; "
              f"order {order_s}). A reading comes near a network's value when it lies within "
              f"{NEAR_SDS:.0f} of the paper's standard deviations (its spread over {TABLE2_NETWORKS} networks) of it:",
              "", *verdicts, "",
              plain + f" Over all {len(props)} properties, the by-meaning reading is within {NEAR_SDS:.0f} standard "
              "deviations of the paper in "
              + " and ".join(f"{r['near_meaning_all'][k]} of {r['cells']} cells ({READING_NAMES[k]})"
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
    per, n_beams = preset.sensor.values_per_beam, preset.sensor.n_beams
    # The beams whose flag entries (not the distance, the last of each beam's values) the box bounds.
    beams = sorted({int(k[1:]) // per for k in lit["bounded"]
                    if int(k[1:]) % per != per - 1 and int(k[1:]) < per * n_beams})
    return [(b, preset.sensor.beam_angles_deg[b], [names[k] for k in admitted_kinds(lo, hi, b)]) for b in beams]


__all__ = ["write_report", "SECTIONS", "FIGURES"]
