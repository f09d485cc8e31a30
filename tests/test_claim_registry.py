"""A claim and a Table 1 metric are each one record: one added in its one place shows in every output.

Each test registers its own record, writes the report of a copy of the committed quick folder (real
evaluation and verification files) and reads what came out: REPORT.md, tables/claims.json, the tables,
SUMMARY.md and `artifact compare`'s statistical verdict. The fixtures take the records out again.
"""

from __future__ import annotations

import csv
import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from safenav_artifact.report import claims as rules
from safenav_artifact.report import tables, write_report, write_summary
from safenav_artifact.report.data import load_folder, read_eval_summary
from safenav_artifact.statistical import compare_statistically

ROOT = Path(__file__).resolve().parents[1]


def _quick(tmp_path: Path) -> tuple[Path, dict]:
    out = tmp_path / "q"
    shutil.copytree(ROOT / "results" / "quick", out)
    return out, json.loads((out / "manifest.json").read_text())["profile"]


def unseen_timeouts(res, methods: tuple[str, ...]) -> rules.Samples:
    """Per seed: the timeout rate (%) in the unseen rooms of each method; the part is E2E's minus ToL's."""
    base, other = methods
    return rules.Samples({m: 100 * res.unseen_mean("timeout_rate", m) for m in methods},
                         ({base: 1.0, other: -1.0},), labels=("E2E - ToL timeouts (pp)",))


@pytest.fixture
def own_claims():
    """A claim on the evaluations the folder holds, and one about a method it does not train."""
    added = [
        rules.register_claim(rules.Claim(
            "C90", "ToL times out less often than E2E in the unseen rooms", ("e2e", "tol"), rules.EVALUATION,
            unseen_timeouts, rule=lambda iv, paper: rules.directional(iv[0][0], iv[0][1], 0.0),
            paper=lambda unseen: None, title="ToL times out less than E2E (E2E - ToL, pp)",
            rule_words="interval above 0: confirmed; below 0: refuted")),
        rules.register_claim(rules.Claim(
            "C91", "PPO-Lagrangian collides less than E2E", ("e2e", "ppo-lag"), rules.EVALUATION,
            rules.collision_samples, rules.gain_rule, paper=lambda unseen: None)),
    ]
    yield added
    for claim in added:
        rules.drop_claim(claim.id)


def test_a_claim_added_in_its_one_place_is_reported_summarised_and_compared(tmp_path, own_claims):
    out, profile = _quick(tmp_path)
    write_report(out, profile)

    doc = json.loads((out / "tables" / "claims.json").read_text())
    got = {c["id"]: c for c in doc["claims"]}
    assert list(got)[-1] == "C90" and list(got)[:6] == ["C0", "C1", "C2", "C3", "C4", "C5"]  # in registry order
    c90 = got["C90"]
    assert c90["claim"] == "ToL times out less often than E2E in the unseen rooms"
    assert c90["rule"] == "interval above 0: confirmed; below 0: refuted" and c90["paper"] == "-"
    # Its number is the folder's own: the mean over the seeds of E2E's unseen-room timeout rate minus ToL's.
    unseen = load_folder(out, profile).unseen
    rate = {m: np.mean([[read_eval_summary(out, f"{m}-s{s}")[r]["timeout_rate"] for r in unseen]
                        for s in profile["train_seeds"]]) for m in ("e2e", "tol")}
    assert c90["value"] == pytest.approx(100 * (rate["e2e"] - rate["tol"]))
    assert c90["verdict"] in (rules.CONFIRMED, rules.REFUTED, rules.INCONCLUSIVE)
    assert {"id": "C91", "reason": "the folder holds no ppo-lag"} in doc["not_measured"] and "C91" not in got

    report = (out / "REPORT.md").read_text()
    assert "| C90 | ToL times out less often than E2E in the unseen rooms | - | E2E - ToL timeouts (pp) = " in report
    assert "C90: interval above 0: confirmed; below 0: refuted" in report
    assert "C91 (the folder holds no ppo-lag)" in report

    write_summary(tmp_path, folders=[out])
    summary = (tmp_path / "SUMMARY.md").read_text()
    row = next(line for line in summary.splitlines() if line.startswith("| C90: "))
    assert "ToL times out less than E2E (E2E - ToL, pp)" in row and f"**{c90['verdict']}**" in row
    assert "- (the folder holds no ppo-lag)" in next(line for line in summary.splitlines()
                                                     if line.startswith("| C91: "))

    # `artifact compare`'s statistical verdict tests it like every other claim: a folder against itself passes.
    verdict = compare_statistically(out, out, profile, profile)
    assert verdict.ok, verdict.summary()
    assert [c.name for c in verdict.claims if c.name.startswith("C90")] == ["C90"]


@pytest.fixture
def timeout_gain():
    metric = tables.register_gain(tables.GainMetric("timeout_rate", "table1_timeout_gain", "Table 1b",
                                                    "timeout rate", "fewer timeouts"))
    yield metric
    tables.drop_gain(metric.key)


def test_a_table1_metric_added_as_one_entry_is_written_reported_and_compared(tmp_path, timeout_gain):
    out, profile = _quick(tmp_path)
    before = (ROOT / "results" / "quick" / "tables" / "table1_collision_gain.csv").read_text()
    write_report(out, profile)
    assert (out / "tables" / "table1_collision_gain.csv").read_text() == before  # Table 1 as it was

    assert all((out / "tables" / f"table1_timeout_gain.{x}").is_file() for x in ("csv", "md", "tex"))
    rows = list(csv.reader((out / "tables" / "table1_timeout_gain.csv").read_text().splitlines()))
    assert rows[0] == ["Method", *profile["eval_rooms"], "Tot avg gain"]
    assert [r[0] for r in rows[1:]] == ["ToL", "FT"]
    # No paper's values for it: plain numbers, E2E's timeout rate minus ToL's over the seeds, in pp.
    room = profile["eval_rooms"][0]
    rate = {m: np.mean([read_eval_summary(out, f"{m}-s{s}")[room]["timeout_rate"] for s in profile["train_seeds"]])
            for m in ("e2e", "tol")}
    assert rows[1][1] == f"{100 * (rate['e2e'] - rate['tol']):.1f}"
    md = (out / "tables" / "table1_timeout_gain.md").read_text()
    assert md.startswith("Table 1b: timeout-rate gain over E2E in percentage points (pp): E2E's timeout rate minus "
                         "the method's, averaged over the 3 training seeds; positive = fewer timeouts than E2E. ")
    assert "brackets" not in md.split("\n")[0]

    report = (out / "REPORT.md").read_text()
    assert "## Table 1b: timeout-rate gain over E2E (pp)" in report and md in report
    assert report.index("## Table 1: collision-rate gain over E2E (pp)") < report.index("## Table 1b") \
        < report.index("## Table 2")

    verdict = compare_statistically(out, out, profile, profile)
    assert verdict.ok, verdict.summary()
    names = [c.name for c in verdict.cells]
    assert "Table 1b, ToL, envTest1" in names and "Table 1, ToL, envTest1" in names
    assert any("Table 1 gains, Table 1b gains, Table 2 rates" in line for line in verdict.lines())
