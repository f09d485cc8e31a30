"""The report's verdict rules and the summary across conditions, on real results folders."""

from __future__ import annotations

import copy
import csv
import json
import shutil
from pathlib import Path

import numpy as np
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
    shutil.copy(ROOT / "results" / "quick" / "manifest.json", tmp_path / "paper" / "manifest.json")
    running = tmp_path / "released"
    run = running / "runs" / "e2e-s0"
    run.mkdir(parents=True)
    profile = json.loads((ROOT / "results" / "quick" / "manifest.json").read_text())["profile"]
    (running / "manifest.json").write_text(json.dumps({"profile": profile, "status": "incomplete"}))
    shutil.copy(ROOT / "results" / "paper" / "runs" / "e2e-s0" / "metrics.csv", run / "metrics.csv")
    (run / "done.json").write_text("{}")
    shutil.copy(ROOT / "results" / "quick" / "runs" / "e2e-s0" / "config.json", run / "config.json")
    write_summary(tmp_path, [tmp_path / "paper", running])
    text = (tmp_path / "SUMMARY.md").read_text()
    paper = {c["id"]: c for c in json.loads((tmp_path / "paper" / "tables" / "claims.json").read_text())["claims"]}
    c2 = next(line for line in text.splitlines() if line.startswith("| C2:"))
    assert paper["C2"]["effect"] in c2 and f"**{paper['C2']['verdict']}**" in c2 and "in progress" in c2
    c0 = next(line for line in text.splitlines() if line.startswith("| C0:"))
    # The committed paper run's seed 0: the first update whose rolling success reaches 80 %.
    rows = list(csv.DictReader((run / "metrics.csv").open()))
    first = next(int(r["step"]) for r in rows if float(r["rolling_success"]) >= 0.8)
    assert f"{first / 1e6:.2f}M" in c0 and "E2E only, 1 of 3 seeds" in c0
    assert c0.count("|") == 5 and (tmp_path / "summary.png").exists()  # claim, paper, the two folders given
    # The plain-words section: each condition under its verdict, the unfinished ones as not yet measured.
    table1 = next(line for line in text.splitlines() if line.startswith("- Table 1's effect"))
    verdict = paper["C2"]["verdict"]
    listed = "reproduced (confirmed) by `quick`" if verdict == "confirmed" else f"{verdict} in `quick`"
    assert listed in table1 and paper["C2"]["effect"] in table1
    assert "not yet measured in" in table1 and "`quick`" in table1.split("not yet")[1]  # the running copy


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
    # With all three seeds the same folder keeps its interval over seeds.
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
    write_summary(tmp_path, [running])
    lines = (tmp_path / "SUMMARY.md").read_text().splitlines()
    c2 = next(line for line in lines if line.startswith("| C2:"))
    assert "evaluated; the other steps in progress" in c2
    c3 = next(line for line in lines if line.startswith("| C3:"))
    assert "evaluated" not in c3 and "in progress" in c3
    c0 = next(line for line in lines if line.startswith("| C0:"))
    assert "1 of 1 seeds" in c0 and "**inconclusive**" in c0.split("|")[-2]  # one run: no interval


# -- a fourth method and a sixth property: the report iterates over what the folder holds ---------------


def _with_fourth_method_and_sixth_property(tmp_path: Path) -> tuple[Path, dict]:
    """A copy of results/quick with a method `tol2` (ToL's files under a new name, its collisions changed)
    and a property `Theta5` (Theta4's rows, other rates) in every verification file."""
    out = tmp_path / "quick"
    shutil.copytree(ROOT / "results" / "quick", out, ignore=shutil.ignore_patterns("*.pt"))  # not read by reports
    profile = json.loads((out / "manifest.json").read_text())["profile"]
    for s in profile["train_seeds"]:
        shutil.copytree(out / "runs" / f"tol-s{s}", out / "runs" / f"tol2-s{s}")
        shutil.copytree(out / "eval" / f"tol-s{s}", out / "eval" / f"tol2-s{s}")
        summary = out / "eval" / f"tol2-s{s}" / "summary.json"
        doc = json.loads(summary.read_text())
        for row in doc["summary"]:
            row["collision_rate"] = row["collision_rate"] / 2
        summary.write_text(json.dumps(doc))
        for suffix in ("", "-states"):
            doc = json.loads((out / "verify" / f"tol-s{s}{suffix}.json").read_text())
            (out / "verify" / f"tol2-s{s}{suffix}.json").write_text(json.dumps({**doc, "run": f"tol2-s{s}"}))
    for path in sorted((out / "verify").glob("*.json")):
        doc = json.loads(path.read_text())
        extra = [{**r, "property": "Theta5"} for r in doc["rows"] if r["property"] == "Theta4"]
        for r in extra:
            if "estimate" in r:
                r["estimate"] /= 2
            if r.get("realizable"):
                r["realizable"] = {**r["realizable"], "rate": r["realizable"]["rate"] / 2}
        path.write_text(json.dumps({**doc, "rows": doc["rows"] + extra}))
    profile["methods"] = [*profile["methods"], "tol2"]
    (out / "manifest.json").write_text(json.dumps({**json.loads((out / "manifest.json").read_text()),
                                                   "profile": profile}))
    return out, profile


def _md_rows(path: Path) -> list[list[str]]:
    return [[c.strip() for c in line.strip("|").split("|")] for line in path.read_text().splitlines()
            if line.startswith("| ")]


def test_a_fourth_method_and_a_sixth_property_are_in_every_table_report_and_summary(tmp_path):
    from safenav_artifact.report import write_report
    from safenav_artifact.report.data import ReportError

    out, profile = _with_fourth_method_and_sixth_property(tmp_path)
    written = write_report(out, profile)
    t1 = {r[0]: r for r in _md_rows(out / "tables" / "table1_collision_gain.md")}
    assert set(t1) == {"Method", "ToL", "FT", "tol2"}
    assert all(cell.endswith("(-)") for cell in t1["tol2"][1:])  # no paper value for a method of one's own
    assert all(not cell.endswith("(-)") for cell in t1["ToL"][1:])
    t2 = _md_rows(out / "tables" / "table2_violation_rate.md")
    cells = {(r[0], r[1]): r for r in t2}
    props = [f"Theta{k}" for k in range(6)]
    for p in props:
        for m in ("ToL", "E2E", "FT", "tol2"):
            assert (p, m) in cells, (p, m)
    assert cells[("Theta5", "ToL")][3] == "-" and cells[("Theta0", "tol2")][3] == "-"
    assert cells[("Theta0", "ToL")][3] == "5.7 ± 0.3"
    # Table 2's means and C4 average the same six properties.
    mean = {m: float(cells[("Mean", m)][2]) for m in ("ToL", "FT", "E2E")}
    c4 = next(c for c in written["claims"] if c["id"] == "C4")
    assert c4["value"][0] == pytest.approx(mean["FT"] - mean["ToL"], abs=0.01)
    report = (out / "REPORT.md").read_text()
    assert "tol2" in report and "Theta5" in report and "mean over the 6 properties" in report
    assert "five" not in report and "15 cells" not in report
    lottery = json.loads((out / "tables" / "seed_lottery.json").read_text())
    assert set(lottery["methods"]) == {"tol", "ft", "tol2"} and lottery["methods"]["tol2"]["target"] is None
    assert len(lottery["methods"]["tol2"]["pairs"]) == 9
    summary_root = tmp_path / "summary"
    summary_root.mkdir()
    write_summary(summary_root, [out])
    text = (summary_root / "SUMMARY.md").read_text()
    assert "| `quick` | 0 | 1 |" in text and "tol2" in text.split("## The seed lottery")[1]
    assert (summary_root / "seed_lottery.png").exists()

    # Without FT: the claims about FT are not measured, and the report says why.
    written = write_report(out, {**profile, "methods": ["e2e", "tol", "tol2"]})
    assert {c["id"] for c in written["claims"]} == {"C0", "C1", "C2"}
    missing = json.loads((out / "tables" / "claims.json").read_text())["not_measured"]
    assert [x["id"] for x in missing] == ["C3", "C4", "C5"] and all("no FT" in x["reason"] for x in missing)
    assert "Not measured here: C3 (the folder holds no FT)" in (out / "REPORT.md").read_text()

    # A run verified against other properties than the rest: a clear error, not a table that drops them.
    path = out / "verify" / "e2e-s1.json"
    doc = json.loads(path.read_text())
    path.write_text(json.dumps({**doc, "rows": [r for r in doc["rows"] if r["property"] != "Theta5"]}))
    with pytest.raises(ReportError, match="e2e-s1.json verifies"):
        write_report(out, profile)


def test_each_lottery_pair_is_the_paired_difference_of_its_two_networks(tmp_path):
    # The committed quick folder's lottery, recomputed from the episode files of one pair.
    from safenav_artifact.report.data import episode_collisions, load_folder
    from safenav_artifact.report.lottery import seed_lottery

    out = tmp_path / "quick"
    shutil.copytree(ROOT / "results" / "quick", out, ignore=shutil.ignore_patterns("*.pt", "*.png", "*.pdf"))
    profile = json.loads((out / "manifest.json").read_text())["profile"]
    res = load_folder(out, profile)
    lottery = seed_lottery(res)
    e2e, tol = (episode_collisions(out, run, res.unseen) for run in ("e2e-s1", "tol-s2"))
    pair = next(p for p in lottery["methods"]["tol"]["pairs"] if (p["seed"], p["e2e_seed"]) == (2, 1))
    assert pair["gap"] == pytest.approx(100 * (e2e - tol).mean())
    assert pair["ci95"][0] < pair["gap"] < pair["ci95"][1]
    assert pair["reaches"] == (pair["gap"] >= rules.paper_unseen_gain("tol", res.unseen))
    share = np.mean([p["reaches"] for p in lottery["methods"]["tol"]["pairs"]])
    assert lottery["methods"]["tol"]["share"] == pytest.approx(share)


def test_summarize_takes_the_folders_it_is_given_and_refuses_one_that_is_not_a_results_folder(tmp_path, capsys):
    from safenav_artifact.cli import main

    folder = tmp_path / "paper-normalised"
    folder.mkdir()
    shutil.copy(ROOT / "results" / "paper-normalised" / "manifest.json", folder / "manifest.json")
    shutil.copytree(ROOT / "results" / "paper-normalised" / "tables", folder / "tables")
    assert main(["summarize", "--results", str(tmp_path), str(folder)]) == 0
    text = (tmp_path / "SUMMARY.md").read_text()
    assert "`paper-normalised`: paper-normalised preset, this artifact's learner, 6 seeds per method" in text
    assert "Welch t intervals" in text and "## How many seeds would settle the open claims" in text
    assert "| `paper-normalised` | 36 | 2 (6 %) |" in text  # the lottery's ToL pairs reaching 10.8 pp
    assert "`paper`:" not in text  # only the folder given
    capsys.readouterr()
    assert main(["summarize", "--results", str(tmp_path), str(tmp_path / "tables")]) == 2
    assert "not a results folder of artifact reproduce-all" in capsys.readouterr().err


def test_a_report_names_the_cpus_and_pins_its_steps_were_made_with():
    """One CPU design under one pin: the same bits on a rerun there; anything else: a statistical verdict only."""
    from safenav_artifact.report.markdown import _made_on

    records = [json.loads(p.read_text()) for p in (ROOT / "results" / "paper" / "steps").rglob("*.json")]
    one = _made_on(records)
    records = [r for r in records if r["id"] != "report"]  # the report step is not counted
    assert f"AMD EPYC (avx2 fma), numerics pin `x86-64-avx2-compatible-1` ({len(records)} steps)" in one
    assert "same bits" in one
    old = [json.loads(p.read_text()) for p in (ROOT / "results" / "paper-normalised" / "steps").rglob("*.json")]
    old = [r for r in old if not (r.get("machine") or {}).get("cpu") and r["id"] != "report"]
    mixed = _made_on(records[:3] + old[:2])
    assert "a CPU it does not record, no numerics pin (2 steps)" in mixed and "only statistically" in mixed
    # One model name, two designs (two generations of one product line): two CPU types.
    zen3, zen5 = (copy.deepcopy(records[0]) for _ in range(2))
    zen3["machine"]["cpu"]["design"] = {"vendor": "AuthenticAMD", "family": "25", "model": "1", "stepping": "1"}
    zen5["machine"]["cpu"]["design"] = {"vendor": "AuthenticAMD", "family": "26", "model": "2", "stepping": "1"}
    two = _made_on([zen3, zen5])
    assert "AuthenticAMD family 25 model 1" in two and "family 26 model 2" in two and "only statistically" in two
    # A record from before designs were recorded is judged by model name and features, and counted with
    # the records of its type under the most detailed name.
    merged = _made_on([zen3, records[1]])
    assert "same bits" in merged and "AMD EPYC (avx2 fma; AuthenticAMD family 25 model 1), numerics pin" in merged
    assert "(2 steps)" in merged


def test_a_profile_may_verify_some_of_its_seeds_and_the_report_says_which(tmp_path):
    """verify_seeds: the plan verifies only those runs, and the report's Table 2, C4 and C5 read only them
    (a copy of results/quick whose third seed's verification files are gone)."""
    from safenav_artifact.profiles import ProfileError, load_profile
    from safenav_artifact.report import write_report
    from safenav_artifact.steps import build_steps

    path = tmp_path / "p.toml"
    path.write_text('base = "paper"\ntrain_seeds = [0, 1, 2, 3]\nverify_seeds = [0, 2]\n')
    ids = {s.id for s in build_steps(load_profile(path))}
    assert {f"verify/tol-s{s}" for s in range(4)} & ids == {"verify/tol-s0", "verify/tol-s2"}
    assert "states/ft-s3" not in ids and "evaluate/ft-s3" in ids
    path.write_text('base = "paper"\ntrain_seeds = [0, 1, 2]\nverify_seeds = [0, 4]\n')
    with pytest.raises(ProfileError, match=r"verify_seeds.*seed 4 is not one of the train_seeds \[0, 1, 2\]"):
        load_profile(path)

    out = tmp_path / "quick"
    shutil.copytree(ROOT / "results" / "quick", out, ignore=shutil.ignore_patterns("*.pt", "*.png", "*.pdf"))
    manifest = json.loads((out / "manifest.json").read_text())
    profile = {**manifest["profile"], "verify_seeds": [0, 1]}
    for m in profile["methods"]:
        for suffix in ("", "-states"):
            (out / "verify" / f"{m}-s2{suffix}.json").unlink()
    write_report(out, profile)
    report = (out / "REPORT.md").read_text()
    assert "Verified: the runs of training seeds 0, 1 of 0, 1, 2 (Table 2, C4 and C5)" in report
    claims = {c["id"]: c for c in json.loads((out / "tables" / "claims.json").read_text())["claims"]}

    def rate(m: str) -> float:  # per-run mean violation rate (%), averaged over the verified runs
        return float(np.mean([100 * np.mean([r["estimate"] for r in json.loads(
            (out / "verify" / f"{m}-s{s}.json").read_text())["rows"]]) for s in (0, 1)]))

    assert claims["C4"]["value"] == pytest.approx([rate("ft") - rate("tol"), rate("e2e") - rate("ft")])
    assert "C2" in claims, "the evaluation claims still read every seed"


def test_the_wall_time_span_leaves_out_a_report_made_again_later():
    """results/quick's records with its report step made again ten days later: the span is the computing steps'."""
    from types import SimpleNamespace

    from safenav_artifact.report.markdown import _wall_time

    records = [json.loads(p.read_text()) for p in sorted((ROOT / "results" / "quick" / "steps").rglob("*.json"))]
    steps = [r for r in records if r["id"] != "report"]
    later = {"id": "report", "seconds": 20.0, "finished": "2099-01-01T00:00:00+0000"}

    def span(recs):
        line = next(x for x in _wall_time(SimpleNamespace(res=SimpleNamespace(records=recs))) if "wall time" in x)
        return float(line.split("|")[2].split()[0])

    assert span(steps + [later]) == span(steps) < 24 * 3600
