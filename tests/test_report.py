"""The report's verdict rules and the summary across conditions, on real results folders."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from safenav_artifact.report import claims as rules
from safenav_artifact.report import write_summary

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize(("lo", "hi", "verdict"), [(0.5, 12.0, "confirmed"), (-4.9, 4.0, "refuted"),
                                                   (-1.0, 11.0, "inconclusive"), (2.0, 5.0, "confirmed")])
def test_directional_verdicts(lo, hi, verdict):
    # The paper's effect is 10.8 pp: refuted when the interval excludes it, confirmed when it excludes 0.
    assert rules.directional(lo, hi, 10.8) == verdict


def test_equivalence_and_threshold_verdicts():
    assert rules.within(-2.0, 2.5, -3, 3) == "confirmed"
    assert rules.within(-2.0, 5.5, -3, 3) == "inconclusive"
    assert rules.within(3.5, 9.0, -3, 3) == "refuted"
    assert rules.above(99.0, 100.0, 80) == "confirmed" and rules.above(1.6, 7.5, 80) == "refuted"


def test_the_summary_reads_finished_and_running_conditions(tmp_path):
    # A finished condition (the committed quick folder standing in for `paper`) and one still running.
    shutil.copytree(ROOT / "results" / "quick" / "tables", tmp_path / "paper" / "tables")
    running = tmp_path / "released"
    run = running / "runs" / "e2e-s0"
    run.mkdir(parents=True)
    profile = json.loads((ROOT / "results" / "quick" / "manifest.json").read_text())["profile"]
    (running / "manifest.json").write_text(json.dumps({"profile": profile, "status": "incomplete"}))
    shutil.copy(ROOT / "results" / "paper" / "runs" / "e2e-s0" / "metrics.csv", run / "metrics.csv")
    (run / "done.json").write_text("{}")
    write_summary(tmp_path)
    text = (tmp_path / "SUMMARY.md").read_text()
    paper = {c["id"]: c for c in json.loads((tmp_path / "paper" / "tables" / "claims.json").read_text())["claims"]}
    c2 = next(line for line in text.splitlines() if line.startswith("| C2:"))
    assert paper["C2"]["effect"] in c2 and f"**{paper['C2']['verdict']}**" in c2 and "in progress" in c2
    c0 = next(line for line in text.splitlines() if line.startswith("| C0:"))
    assert "0.29M" in c0 and "E2E only, 1 of 3 seeds" in c0  # the committed paper run's seed 0 passes 80 % at 0.29M
    assert c0.count("not run") == 3 and (tmp_path / "summary.png").exists()
    # The plain-words section: each condition under its verdict, the unfinished ones as not yet measured.
    table1 = next(line for line in text.splitlines() if line.startswith("- Table 1's effect"))
    verdict = paper["C2"]["verdict"]
    listed = "reproduced (confirmed) by paper preset" if verdict == "confirmed" else f"{verdict} in paper preset"
    assert listed in table1 and paper["C2"]["effect"] in table1
    assert "not yet measured in" in table1 and "released preset (the build's world)" in table1.split("not yet")[1]


def test_one_seed_per_method_compares_networks_over_episodes_and_decides_nothing_else():
    # The committed quick folder read as if it held seed 0 only: C2 and C3 become paired comparisons
    # of the three seed-0 networks over the same evaluation episodes; the rest have no interval.
    from safenav_artifact.report.data import episode_collisions, load_folder

    out = ROOT / "results" / "quick"
    profile = json.loads((out / "manifest.json").read_text())["profile"] | {"train_seeds": [0]}
    res = load_folder(out, profile)
    claims = {c["id"]: c for c in rules.measure_claims(res)}
    e2e, tol = (episode_collisions(out, f"{m}-s0", res.unseen) for m in ("e2e", "tol"))
    assert len(e2e) == len(tol) == 5 * len(profile["eval_seeds"]) * profile["eval_episodes"]
    c2 = claims["C2"]
    assert c2["value"] == pytest.approx(100 * (e2e - tol).mean())
    assert c2["ci95"][0] < c2["value"] < c2["ci95"][1]  # episodes differ, so the interval has width
    assert "compares these trained networks" in c2["note"]
    for cid in ("C0", "C1", "C4"):
        assert claims[cid]["verdict"] == "inconclusive", cid
        assert "no interval over training runs" in claims[cid]["note"]
        assert "two or more training seeds" in claims[cid]["settle"]
    # With all three seeds the same folder keeps its bootstrap over seeds.
    full = {c["id"]: c for c in rules.measure_claims(load_folder(out, json.loads((out / "manifest.json").read_text())["profile"]))}
    assert "compares these trained networks" not in full["C2"]["note"]


def test_the_summary_shows_c2_of_a_running_one_seed_condition_once_e2e_and_tol_are_evaluated(tmp_path):
    # An `authors`-like folder (one seed per method) whose E2E and ToL have finished and been evaluated,
    # FT still training: C0 and C2 come from the finished steps, C3 and the verification claims wait.
    quick = ROOT / "results" / "quick"
    running = tmp_path / "authors"
    profile = json.loads((quick / "manifest.json").read_text())["profile"] | {"train_seeds": [0]}
    (running / "runs").mkdir(parents=True)
    (running / "manifest.json").write_text(json.dumps({"profile": profile, "status": "incomplete"}))
    for m in ("e2e", "tol"):
        shutil.copytree(quick / "runs" / f"{m}-s0", running / "runs" / f"{m}-s0")
        shutil.copytree(quick / "eval" / f"{m}-s0", running / "eval" / f"{m}-s0")
    write_summary(tmp_path)
    lines = (tmp_path / "SUMMARY.md").read_text().splitlines()
    c2 = next(line for line in lines if line.startswith("| C2:"))
    assert "evaluated; the other steps in progress" in c2
    c3 = next(line for line in lines if line.startswith("| C3:"))
    assert "evaluated" not in c3 and "in progress" in c3
    c0 = next(line for line in lines if line.startswith("| C0:"))
    assert "1 of 1 seeds" in c0 and "**inconclusive**" in c0.split("|")[-2]  # one run: no interval
