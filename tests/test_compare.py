"""`artifact compare` and the comparison at the end of `artifact reproduce-all`, on real results folders.

The folders are the committed results/quick (or copies of it with one thing changed)
and two real runs of a tiny pipeline (one training of two PPO updates, four
episodes, one verified model) in subprocesses.
"""

import dataclasses
import hashlib
import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
import torch

from safenav_artifact.cli import main
from safenav_artifact.compare import Tolerance, compare_file, compare_folders
from safenav_artifact.verdict import Facts, decide
from safenav_recipes.checkpoint import load_checkpoint

ROOT = Path(__file__).resolve().parents[1]
QUICK = ROOT / "results" / "quick"
ENV = {**os.environ, "WANDB_MODE": "disabled", "PYTHONUNBUFFERED": "1"}

# The real CLI with one more, tiny profile (profiles are code; a test adds its own).
TINY_DRIVER = '''
import sys
from safenav_artifact import profiles
from safenav_recipes import curriculum
curriculum.PROFILES["tiny"] = 0.002  # 12,000 training steps: two PPO updates
profiles.PROFILES["tiny"] = profiles.Profile(
    name="tiny", train_profile="tiny", methods=("e2e",), train_seeds=(0,), eval_rooms=("finalEnv", "envTest1"),
    eval_seeds=(0,), eval_episodes=2, eval_model="best", verify_models=1, verify_half_width=0.05,
    verify_confidence=0.9, bracket_boxes=8)
from safenav_artifact.cli import main
sys.exit(main(sys.argv[1:]))
'''


def _artifact(*args, cwd=None):
    """The `artifact` command line in a subprocess (this checkout's code, as the console script runs it)."""
    code = "import sys; from safenav_artifact.cli import main; sys.exit(main(sys.argv[1:]))"
    return subprocess.run([sys.executable, "-c", code, *map(str, args)], cwd=cwd, env=ENV,
                          capture_output=True, text=True, timeout=600)


def _snapshot(folder: Path) -> dict[str, str]:
    return {p.relative_to(folder).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file()}


@pytest.fixture(scope="module")
def quick_copy(tmp_path_factory):
    """A pristine copy of results/quick (tests copy it again before changing anything)."""
    out = tmp_path_factory.mktemp("copies") / "quick"
    shutil.copytree(QUICK, out)
    return out


def _copy(src: Path, dst: Path) -> Path:
    shutil.copytree(src, dst)
    return dst


# -- artifact compare -------------------------------------------------------------


def test_a_folder_compared_with_itself_is_byte_identical():
    r = _artifact("compare", QUICK, QUICK)
    assert r.returncode == 0, r.stderr
    lines = r.stdout.strip().splitlines()
    assert lines[-1].startswith("verdict: REPRODUCED"), lines[-1]
    assert re.search(r"all (\d+) .* \(\1 byte-identical\)", lines[-1]), lines[-1]
    for kind in ("weights", "training", "episodes", "evaluation", "verification", "tables", "figures"):
        row = next(x for x in lines if x.startswith(kind + " "))
        files, identical, *rest = map(int, row.split()[1:7])
        assert files > 0 and files == identical and not any(rest), row


def test_a_changed_episode_row_is_different_and_named(quick_copy, tmp_path, capsys):
    cand = _copy(quick_copy, tmp_path / "cand")
    episodes = cand / "eval" / "ft-s1" / "episodes.parquet"
    table = pq.read_table(episodes)
    steps = table["steps"].to_numpy().copy()
    row = 57
    steps[row] += 1
    pq.write_table(table.set_column(table.schema.get_field_index("steps"), "steps", pa.array(steps)), episodes)
    room, seed, ep = (table[c][row].as_py() for c in ("room", "seed", "episode"))

    r = _artifact("compare", quick_copy, cand, "--exact")
    assert r.returncode == 1, r.stdout + r.stderr
    want = (f"row {row} (room={room}, seed={seed}, episode={ep}) steps: {steps[row] - 1} (reference) "
            f"vs {steps[row]} (candidate)")
    assert "different  eval/ft-s1/episodes.parquet" in r.stdout
    assert want in r.stdout
    verdict = r.stdout.strip().splitlines()[-1]
    assert verdict.startswith("verdict: NOT REPRODUCED: 1 of ") and "eval/ft-s1/episodes.parquet" in verdict

    assert main(["compare", str(quick_copy), str(cand), "--json", "--exact"]) == 1
    doc = json.loads(capsys.readouterr().out)
    assert doc["reproduced"] is False and doc["counts"]["episodes"]["different"] == 1
    assert doc["tier"] == "exact"  # checked before the CPU types: --exact asks for every file on any CPU
    item = next(i for i in doc["items"] if i["status"] == "different")
    assert item["file"] == "eval/ft-s1/episodes.parquet" and item["fatal"] and item["n_differences"] == 1
    assert item["differences"] == [{"where": f"row {row} (room={room}, seed={seed}, episode={ep})",
                                     "column": "steps", "reference": int(steps[row] - 1),
                                     "candidate": int(steps[row])}]


def _set_cpu(folder: Path, cpu: dict | None) -> None:
    manifest = folder / "manifest.json"
    doc = json.loads(manifest.read_text())
    doc["machine"] = {k: v for k, v in doc["machine"].items() if k != "cpu"} | ({"cpu": cpu} if cpu else {})
    manifest.write_text(json.dumps(doc))


def _set_numerics(folder: Path, numerics: dict | None) -> None:
    manifest = folder / "manifest.json"
    doc = json.loads(manifest.read_text())
    doc["machine"] = {k: v for k, v in doc["machine"].items() if k != "numerics"} | (
        {"numerics": numerics} if numerics else {})
    manifest.write_text(json.dumps(doc))


def test_on_another_cpu_type_matching_tables_reproduce_and_a_changed_table_does_not(quick_copy, tmp_path):
    # The episode rows differ as floats do between CPU types; the tables are the reference's.
    cand = _copy(quick_copy, tmp_path / "cand")
    episodes = cand / "eval" / "e2e-s0" / "episodes.parquet"
    table = pq.read_table(episodes)
    length = table["path_length"].to_numpy().copy()
    length[0] *= 1 + 1e-7
    pq.write_table(table.set_column(table.schema.get_field_index("path_length"), "path_length",
                                    pa.array(length)), episodes)
    here, there = {"model": "CPU A", "isa": ["avx2", "fma"]}, {"model": "CPU B", "isa": ["avx512f", "avx2", "fma"]}
    ref = _copy(quick_copy, tmp_path / "ref")
    _set_cpu(ref, there)
    _set_cpu(cand, here)
    _set_numerics(ref, None)  # two folders made without the numerics pin
    _set_numerics(cand, None)
    r = _artifact("compare", ref, cand)
    assert r.returncode == 0, r.stdout + r.stderr
    lines = r.stdout.strip().splitlines()
    tables = sum(f.suffix in (".csv", ".md", ".tex") for f in (quick_copy / "tables").iterdir())
    assert lines[-1].startswith(f"verdict: REPRODUCED IN ITS TABLES: all {tables} table files match the reference")
    assert "claims: 6 of 6 verdicts as in the reference" in lines[-1] and "eval/e2e-s0/episodes.parquet" in lines[-1]
    assert lines[-2] == ("machines: the reference was made on CPU B (avx512f avx2 fma), no numerics pin, the "
                         "candidate on CPU A (avx2 fma), no numerics pin; weights and episodes are bit-identical only "
                         "on one CPU type under one numerics pin (PhysX's contacts round by CPU design)")
    assert _artifact("compare", ref, cand, "--exact").returncode == 1
    # The same difference on one CPU type is a real one.
    _set_cpu(ref, here)
    same = _artifact("compare", ref, cand)
    assert same.returncode == 1 and same.stdout.strip().splitlines()[-1].startswith("verdict: NOT REPRODUCED: 1 of ")
    assert "machines: both made on CPU A (avx2 fma), no numerics pin" in same.stdout
    assert compare_folders(ref, cand).tier.name == "same-cpu"
    # One model name and feature set, two designs (two generations sold under one name): two CPU types.
    _set_cpu(ref, {**here, "design": {"vendor": "AuthenticAMD", "family": "25", "model": "1", "stepping": "1"}})
    _set_cpu(cand, {**here, "design": {"vendor": "AuthenticAMD", "family": "26", "model": "2", "stepping": "1"}})
    designs = _artifact("compare", ref, cand)
    assert designs.returncode == 0 and "REPRODUCED IN ITS TABLES" in designs.stdout.strip().splitlines()[-1]
    assert "reference was made on CPU A (avx2 fma; AuthenticAMD family 25 model 1)" in designs.stdout
    _set_cpu(ref, here)  # a record without the design: judged by model name and features, one type
    assert _artifact("compare", ref, cand).returncode == 1
    _set_cpu(cand, here)
    # On one CPU type, a folder made under the numerics pin and one made before it differ by the pin's rounding.
    _set_numerics(cand, {"pin": "x86-64-avx2-compatible-1", "env": {"MKL_CBWR": "COMPATIBLE"}})
    pinned = _artifact("compare", ref, cand)
    assert pinned.returncode == 0 and "REPRODUCED IN ITS TABLES" in pinned.stdout.strip().splitlines()[-1]
    assert "candidate on CPU A (avx2 fma), numerics pin x86-64-avx2-compatible-1" in pinned.stdout
    _set_numerics(ref, {"pin": "x86-64-avx2-compatible-1", "env": {"MKL_CBWR": "COMPATIBLE"}})
    assert _artifact("compare", ref, cand).returncode == 1  # both pinned on one CPU type: bits must agree
    _set_numerics(cand, None)
    # A reference that records no CPU counts as another CPU type; a changed table fails on any CPU.
    _set_cpu(ref, None)
    assert _artifact("compare", ref, cand).returncode == 0
    csv_table = cand / "tables" / "table1_collision_gain.csv"
    rows = csv_table.read_text().splitlines()
    rows[1] = rows[1] + "0"  # one more digit in the last cell of the first row
    csv_table.write_text("\n".join(rows) + "\n")
    changed = _artifact("compare", ref, cand, "--json")
    doc = json.loads(changed.stdout)
    assert changed.returncode == 1 and not doc["tables_match"] and doc["same_cpu"] is None
    assert doc["verdict"].startswith("verdict: NOT REPRODUCED: 2 of ")
    # The tables and their data differ on another CPU type: the claims decide, and a table that is not what
    # the candidate's own data give stops the statistical comparison.
    assert doc["tier"] == "claims-fail" and "is not what its own data give" in doc["statistical"]["error"]


def test_a_resaved_checkpoint_is_equal_and_a_changed_figure_is_reported_but_not_fatal(quick_copy, tmp_path):
    cand = _copy(quick_copy, tmp_path / "cand")
    ckpt = cand / "runs" / "tol-s2" / "checkpoints" / "last.pt"
    payload = load_checkpoint(ckpt)
    payload["config"]["out"] = "/elsewhere/runs/tol-s2"  # another machine's folder, same run
    torch.save(payload, ckpt)  # saved through a path: the zip's records are named after the file
    assert ckpt.read_bytes() != (quick_copy / ckpt.relative_to(cand)).read_bytes()
    figure = cand / "figures" / "training.png"
    figure.write_bytes(figure.read_bytes() + b"\0")

    r = _artifact("compare", quick_copy, cand, "--json")
    assert r.returncode == 0, r.stdout + r.stderr
    doc = json.loads(r.stdout)
    items = {i["file"]: i for i in doc["items"]}
    assert items["runs/tol-s2/checkpoints/last.pt"]["status"] == "equal"
    assert items["runs/tol-s2/checkpoints/last.pt"]["tolerance"] == "exact"
    assert items["figures/training.png"]["status"] == "different"
    assert not items["figures/training.png"]["fatal"]
    assert doc["reproduced"] is True and doc["verdict"].startswith("verdict: REPRODUCED")
    shown = len(list((quick_copy / "figures").iterdir())) + 1  # the figures and REPORT.md
    assert f"figures and report: 1 of {shown} differ" in doc["verdict"]
    assert {i["status"] for f, i in items.items()
            if f not in ("runs/tol-s2/checkpoints/last.pt", "figures/training.png")} == {"byte-identical"}


def test_a_changed_weight_is_different_at_its_element(quick_copy, tmp_path):
    cand = _copy(quick_copy, tmp_path / "cand")
    ckpt = cand / "runs" / "e2e-s0" / "checkpoints" / "best-1.pt"
    payload = load_checkpoint(ckpt)
    name = next(iter(payload["actor"]))
    before = float(payload["actor"][name].flatten()[3])
    payload["actor"][name].view(-1)[3] += 1e-3
    torch.save(payload, ckpt)
    item = compare_file("weights", quick_copy / ckpt.relative_to(cand), ckpt, Tolerance())
    assert item.status == "different" and item.fatal and item.n_differences == 1
    d = item.differences[0]
    assert d.where.startswith(f"actor.{name}[") and d.reference == pytest.approx(before)
    assert d.candidate == pytest.approx(before + 1e-3, abs=1e-6)


def _older_format(payload: dict) -> dict:
    """A checkpoint as the trainer wrote it before checkpoints held the stage's action log: no `actions`,
    the episode state in another layout, no learner/returns/optimizer_scope in its config, foreach unset."""
    old = {**payload, "config": {k: v for k, v in payload["config"].items()
                                 if k not in ("learner", "returns", "optimizer_scope")}}
    old["episodes"] = {"arrays": {k: v for k, v in payload["episodes"].items() if torch.is_tensor(v)}}
    old["optimizer"] = {**payload["optimizer"], "param_groups": [
        {**g, "foreach": None} for g in payload["optimizer"]["param_groups"]]}
    return old


def test_an_older_checkpoint_format_compares_by_what_both_hold_and_still_catches_a_changed_weight(tmp_path):
    new = QUICK / "runs" / "tol-s0" / "checkpoints" / "last.pt"
    payload = load_checkpoint(new)
    assert "actions" in payload["episodes"]  # what the current format holds and the older one lacks
    torch.save(_older_format(payload), tmp_path / "old.pt")
    item = compare_file("weights", tmp_path / "old.pt", new, Tolerance())
    assert item.status == "equal" and item.older_format and not item.fatal
    assert "learner, optimizer_scope, returns" in item.note and "resume state" in item.note

    changed = _older_format(load_checkpoint(new))
    name = next(iter(changed["actor"]))
    changed["actor"][name].view(-1)[0] += 1e-3
    torch.save(changed, tmp_path / "changed.pt")
    item = compare_file("weights", tmp_path / "changed.pt", new, Tolerance())
    assert item.status == "different" and item.fatal and item.differences[0].where.startswith(f"actor.{name}[")

    # A field that is absent on one side but not at its default on the other is a real difference.
    other = load_checkpoint(new)
    other["config"]["learner"] = "authors"
    torch.save(other, tmp_path / "other.pt")
    item = compare_file("weights", tmp_path / "old.pt", tmp_path / "other.pt", Tolerance())
    assert item.status == "different" and any(d.column == "learner" for d in item.differences)


def test_an_older_config_lacks_the_default_fields_only(tmp_path):
    new = QUICK / "runs" / "e2e-s0" / "config.json"
    doc = json.loads(new.read_text())
    old = {k: v for k, v in doc.items() if k not in ("learner", "returns", "optimizer_scope")}
    (tmp_path / "config.json").write_text(json.dumps(old))
    item = compare_file("training", tmp_path / "config.json", new, Tolerance())
    assert item.status == "equal" and item.older_format
    (tmp_path / "b").mkdir()
    (tmp_path / "b" / "config.json").write_text(json.dumps({**doc, "returns": "monte-carlo"}))
    item = compare_file("training", tmp_path / "config.json", tmp_path / "b" / "config.json", Tolerance())
    assert item.status == "different" and [d.column for d in item.differences] == ["returns"]


def test_numbers_within_the_tolerance_are_equal_and_named_with_it(quick_copy, tmp_path):
    ref = quick_copy / "verify" / "e2e-s1.json"
    doc = json.loads(ref.read_text())
    doc["rows"][2]["estimate"] *= 1 + 1e-12
    cand = tmp_path / "e2e-s1.json"
    cand.write_text(json.dumps(doc))
    item = compare_file("verification", ref, cand, Tolerance())
    assert item.status == "equal" and item.tolerance == Tolerance().describe()
    doc["rows"][2]["estimate"] *= 1.01
    cand.write_text(json.dumps(doc))
    item = compare_file("verification", ref, cand, Tolerance())
    assert item.status == "different"
    model, prop = doc["rows"][2]["model"], doc["rows"][2]["property"]
    assert item.differences[0].where == f"rows[2] (property={prop}, model={model}, step={doc['rows'][2]['step']})"
    assert item.differences[0].column == "estimate"
    # The same change passes a looser tolerance, which the item then names.
    loose = Tolerance(rtol=0.02)
    assert compare_file("verification", ref, cand, loose).tolerance == loose.describe()


def test_a_changed_table_number_is_different_in_its_cell(quick_copy, tmp_path):
    ref = quick_copy / "tables" / "table2_violation_rate.md"
    cand = tmp_path / ref.name
    lines = ref.read_text().split("\n")
    i = next(k for k, line in enumerate(lines) if line.startswith("| Theta3"))
    cells = lines[i].split(" | ")
    cells[2] = re.sub(r"^\d+\.\d+", lambda m: f"{float(m.group()) + 0.01:.2f}", cells[2])
    lines[i] = " | ".join(cells)
    cand.write_text("\n".join(lines))
    item = compare_file("tables", ref, cand, Tolerance())
    assert item.status == "different" and item.n_differences == 1
    d = item.differences[0]
    assert d.where == f"line {i + 1} (Theta3)" and d.column == "Box estimate" and d.candidate == cells[2]


def test_missing_files_fail_and_extra_files_are_listed(quick_copy, tmp_path):
    cand = _copy(quick_copy, tmp_path / "cand")
    (cand / "verify" / "tol-s0.json").unlink()
    (cand / "tables" / "notes.csv").write_text("a\n1\n")
    cmp = compare_folders(quick_copy, cand)
    status = {i.file: i.status for i in cmp.items if i.status != "byte-identical"}
    assert status == {"verify/tol-s0.json": "missing", "tables/notes.csv": "extra"}
    assert not cmp.ok and cmp.tier.name == "file-missing"
    assert "first: verify/tol-s0.json (missing)" in cmp.verdict()
    # A missing checkpoint leaves every table and data file matching: the verdict names the file, not the tables.
    weights = _copy(quick_copy, tmp_path / "weights")
    (weights / "runs" / "e2e-s0" / "checkpoints" / "last.pt").unlink()
    cmp = compare_folders(quick_copy, weights)
    assert not cmp.ok and cmp.tier.name == "file-missing" and "tables differ" not in cmp.verdict()
    assert "first: runs/e2e-s0/checkpoints/last.pt (missing)" in cmp.verdict()


def test_a_folder_grown_by_a_seed_is_told_from_an_edited_report(quick_copy, tmp_path):
    """A reference without the candidate's third seed (its tables count two): every shared data file matches,
    the tables differ, and the verdict says the candidate holds more data rather than blaming its report."""
    ref = _copy(quick_copy, tmp_path / "ref")
    for m in ("e2e", "tol", "ft"):
        shutil.rmtree(ref / "eval" / f"{m}-s2")
        for f in (ref / "verify").glob(f"{m}-s2*"):
            f.unlink()
    table = ref / "tables" / "table1_collision_gain.csv"
    rows = table.read_text().splitlines()
    rows[1] = rows[1] + "0"  # what a two-seed table would differ in
    table.write_text("\n".join(rows) + "\n")
    cmp = compare_folders(ref, quick_copy)
    assert not cmp.ok and cmp.tier.name == "tables-not-from-data"
    assert "the candidate holds 15 data files the reference does not (more seeds or rooms)" in cmp.verdict()
    # The same table difference with every seed in both folders points at the report.
    edited = _copy(quick_copy, tmp_path / "edited")
    (edited / "tables" / table.name).write_bytes(table.read_bytes())
    edited_cmp = compare_folders(edited, quick_copy)
    assert edited_cmp.tier.name == "tables-not-from-data"
    assert "report was made by other code, or edited" in edited_cmp.verdict()


def test_the_first_rule_that_holds_decides_the_verdict():
    """The rules' precedence, on the facts alone (the tests above reach each rule on real folders)."""
    diverged = Facts(files_differ=3, files_missing=0, tables_differ=True, data_differ=True, exact=False,
                     same_cpu=False, claims_within_spread=True)

    def rule(**changed) -> str:
        return decide(dataclasses.replace(diverged, **changed)).name

    assert rule() == "claims-within-spread" and rule(same_cpu=None) == "claims-within-spread"
    assert rule(claims_within_spread=False) == "claims-fail" and rule(claims_within_spread=None) == "not-tested"
    assert rule(tables_differ=False) == "tables-match"
    # Matching tables do not suffice on one CPU type and pin, nor with --exact, nor with a file missing.
    assert rule(tables_differ=False, same_cpu=True) == "same-cpu"
    assert rule(tables_differ=False, same_cpu=True, exact=True) == "exact"
    assert rule(tables_differ=False, same_cpu=True, exact=True, files_missing=1) == "file-missing"
    # Tables that their matching data cannot give are named before anything else that fails.
    assert rule(data_differ=False, same_cpu=True, exact=True, files_missing=1) == "tables-not-from-data"
    assert rule(files_differ=0, tables_differ=False, data_differ=False, exact=True, same_cpu=True) == "all-files-match"


def test_where_the_files_do_not_decide_and_no_statistical_test_was_made_nothing_is_reproduced(quick_copy, tmp_path):
    # On another CPU type an episode row and a table cell differ: the files do not decide, the claims would.
    cand = _copy(quick_copy, tmp_path / "cand")
    _set_cpu(cand, OTHER_CPU)
    episodes = cand / "eval" / "e2e-s0" / "episodes.parquet"
    table = pq.read_table(episodes)
    length = table["path_length"].to_numpy().copy()
    length[0] += 0.25
    pq.write_table(table.set_column(table.schema.get_field_index("path_length"), "path_length",
                                    pa.array(length)), episodes)
    csv_table = cand / "tables" / "table1_collision_gain.csv"
    rows = csv_table.read_text().splitlines()
    rows[1] = rows[1] + "0"
    csv_table.write_text("\n".join(rows) + "\n")
    cmp = compare_folders(quick_copy, cand)
    assert cmp.needs_statistics and cmp.statistical is not None and cmp.tier.name == "claims-fail"
    # A comparison made without the test (compare_folders always makes it) names its first difference instead.
    untested = dataclasses.replace(cmp, statistical=None)
    assert untested.tier.name == "not-tested" and not untested.ok and untested.needs_statistics
    assert untested.verdict().startswith("verdict: NOT REPRODUCED: 2 of ")
    assert "first: eval/e2e-s0/episodes.parquet row 0" in untested.verdict()


def test_bad_input_is_one_line_and_exit_2(quick_copy, tmp_path, capsys):
    r = _artifact("compare", QUICK, tmp_path / "nowhere")
    assert r.returncode == 2 and r.stdout == ""
    assert r.stderr.strip().splitlines() == [f"error: candidate {tmp_path / 'nowhere'}: no such folder"]
    (tmp_path / "plain").mkdir()
    assert main(["compare", str(tmp_path / "plain"), str(QUICK)]) == 2
    assert capsys.readouterr().err == (f"error: reference {tmp_path / 'plain'}: not a results folder of "
                                       "artifact reproduce-all (no manifest.json)\n")
    other = _copy(quick_copy, tmp_path / "other")
    manifest = json.loads((other / "manifest.json").read_text())
    manifest["profile"]["name"] = "paper"
    (other / "manifest.json").write_text(json.dumps(manifest))
    assert main(["compare", str(QUICK), str(other)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "holds profile 'quick'" in err[0] and "'paper'" in err[0]
    assert main(["compare", str(QUICK), str(QUICK), "--rtol", "-1"]) == 2


# -- committed results and the pipeline's paths -------------------------------------


def _absolute_paths(folder: Path, needle: str) -> list[str]:
    """Files under `folder` (wandb's own logs aside) whose text or Parquet strings hold `needle`."""
    hits = []
    for p in sorted(folder.rglob("*")):
        if not p.is_file() or {"wandb", "wandb-runs"} & set(p.relative_to(folder).parts):
            continue
        if p.suffix == ".parquet":
            t = pq.read_table(p)
            strings = [v for f in t.schema if pa.types.is_string(f.type) for v in t[f.name].to_pylist()]
            found = any(needle in s for s in strings if s)
        elif p.suffix == ".pt":
            found = needle.encode() in p.read_bytes()  # the pickled config of a training checkpoint
        else:
            found = p.suffix not in (".png", ".pdf") and needle in p.read_text(errors="replace")
        if found:
            hits.append(str(p))
    return hits


@pytest.mark.parametrize("profile", ["quick", "paper"])
def test_committed_results_name_checkpoints_relative_to_their_folder(profile):
    folder = ROOT / "results" / profile
    for needle in ("/work/", "/home/", "/tmp/", "/root/", f"results/{profile}/runs"):
        assert _absolute_paths(folder, needle) == [], needle
    summary = json.loads((folder / "eval" / "tol-s0" / "summary.json").read_text())
    assert summary["checkpoints"][0]["path"].startswith("runs/tol-s0/checkpoints/best-")
    assert json.loads((folder / "runs" / "tol-s0" / "config.json").read_text())["out"] == "runs/tol-s0"


def test_a_copy_of_the_committed_quick_results_has_every_step_cached(quick_copy, tmp_path, capsys):
    cand = _copy(quick_copy, tmp_path / "cand")
    assert main(["reproduce-all", "--profile", "quick", "--out", str(cand), "--dry-run"]) == 0
    lines = capsys.readouterr().out.split("\n")
    from safenav_artifact.profiles import QUICK
    from safenav_artifact.steps import build_steps

    every = len(build_steps(QUICK))
    assert len([x for x in lines if x.startswith("skip")]) == every and not any(x.startswith("run") for x in lines)


# -- reproduce-all: a work folder, the reference untouched, the verdict ------------------


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    """A tiny pipeline run twice: once into results/tiny (the reference), once into its default work folder."""
    home = tmp_path_factory.mktemp("tiny")
    (home / "driver.py").write_text(TINY_DRIVER)

    def reproduce(*args):
        return subprocess.run([sys.executable, "driver.py", "reproduce-all", "--profile", "tiny", "--jobs", "1",
                               *args], cwd=home, env=ENV, capture_output=True, text=True, timeout=600)

    first = reproduce("--out", "results/tiny")
    assert first.returncode == 0, first.stderr[-3000:]
    before = _snapshot(home / "results" / "tiny")
    second = reproduce()
    return home, first, second, before


def test_reproduce_all_computes_in_its_work_folder_and_compares(tiny):
    home, first, second, before = tiny
    assert "not compared: the output folder results/tiny is the reference" in first.stdout
    assert second.returncode == 0, second.stdout + second.stderr[-3000:]
    assert "5 of 5 steps to run under runs/reproduce/tiny" in second.stderr
    work = home / "runs" / "reproduce" / "tiny"
    assert (work / "REPORT.md").exists() and (work / "eval" / "e2e-s0" / "episodes.parquet").exists()
    assert _snapshot(home / "results" / "tiny") == before, "the reference changed"
    out = second.stdout.strip().splitlines()
    assert any(x.startswith("reference results/tiny, candidate runs/reproduce/tiny") for x in out)
    assert out[-1].startswith("verdict: REPRODUCED: all ")
    # Same seeds, same code: the weights, episodes and verification are the reference's bytes.
    for rel in ("runs/e2e-s0/checkpoints/best-1.pt", "runs/e2e-s0/checkpoints/last.pt",
                "eval/e2e-s0/episodes.parquet", "eval/e2e-s0/summary.json", "verify/e2e-s0.json"):
        assert (work / rel).read_bytes() == (home / "results" / "tiny" / rel).read_bytes(), rel


def test_a_pipeline_run_holds_no_absolute_path_of_its_machine(tiny):
    home = tiny[0]
    for folder in (home / "results" / "tiny", home / "runs" / "reproduce" / "tiny"):
        assert _absolute_paths(folder, str(home)) == []
        assert _absolute_paths(folder, str(home.resolve())) == []
        episodes = pq.read_table(folder / "eval" / "e2e-s0" / "episodes.parquet")
        assert set(episodes["checkpoint"].to_pylist()) == {"runs/e2e-s0/checkpoints/best-1.pt"}


def test_reproduce_all_fails_when_the_outputs_differ_from_the_reference(tiny, tmp_path):
    home = tiny[0]
    ref = _copy(home / "results" / "tiny", tmp_path / "ref")
    episodes = ref / "eval" / "e2e-s0" / "episodes.parquet"
    table = pq.read_table(episodes)
    length = table["path_length"].to_numpy().copy()
    length[1] += 0.25
    pq.write_table(table.set_column(table.schema.get_field_index("path_length"), "path_length",
                                    pa.array(length)), episodes)
    # Every step is cached in the work folder: only the comparison runs.
    r = subprocess.run([sys.executable, "driver.py", "reproduce-all", "--profile", "tiny", "--jobs", "1",
                        "--reference", str(ref)], cwd=home, env=ENV, capture_output=True, text=True, timeout=600)
    assert r.returncode == 1, r.stdout + r.stderr[-2000:]
    assert "every step is already done in runs/reproduce/tiny" in r.stderr
    assert "eval/e2e-s0/episodes.parquet" in r.stdout and "path_length" in r.stdout
    assert r.stdout.strip().splitlines()[-1].startswith("verdict: NOT REPRODUCED: 1 of ")
    bad = subprocess.run([sys.executable, "driver.py", "reproduce-all", "--profile", "tiny", "--reference",
                          str(tmp_path / "none")], cwd=home, env=ENV, capture_output=True, text=True, timeout=600)
    assert bad.returncode == 2 and bad.stderr.strip().splitlines() == [
        f"error: reference {tmp_path / 'none'}: no such folder"]


# -- the statistical verdict ------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def normalised(tmp_path_factory):
    """results/paper-normalised without its weights and figure images (the statistical verdict reads neither; the
    report reads the path figures' traced episodes, figures/paths.json)."""
    out = tmp_path_factory.mktemp("stat") / "reference"
    shutil.copytree(ROOT / "results" / "paper-normalised", out, ignore=shutil.ignore_patterns("*.pt", "*.png", "*.pdf"))
    return out


def _shift_collisions(folder: Path, method: str, by: float) -> None:
    """Add `by` to the method's collision rate in every unseen room of every seed's evaluation, and
    rewrite the folder's report, as a rerun whose trainings went elsewhere would have it."""
    from safenav_artifact.report import write_report

    profile = json.loads((folder / "manifest.json").read_text())["profile"]
    for s in profile["train_seeds"]:
        path = folder / "eval" / f"{method}-s{s}" / "summary.json"
        doc = json.loads(path.read_text())
        for row in doc["summary"]:
            if row["room"] != "finalEnv":
                row["collision_rate"] += by
        path.write_text(json.dumps(doc))
    write_report(folder, profile)


# A rerun's CPU of another type than the reference's (a folder made on one CPU type must match bit for bit).
OTHER_CPU = {"model": "CPU B", "isa": ["avx2", "fma"], "design": {"vendor": "GenuineIntel", "family": "6", "model": "85"}}


def _tol_seed_spread(folder: Path) -> float:
    """ToL's standard deviation over training seeds of its unseen-room collision rate (pp)."""
    from safenav_artifact.report.data import load_folder

    res = load_folder(folder, json.loads((folder / "manifest.json").read_text())["profile"])
    return float(np.std(100 * res.unseen_mean("collision_rate", "tol"), ddof=1))


def test_a_candidate_whose_tol_effect_moved_beyond_the_seed_spread_is_not_reproduced(normalised, tmp_path):
    spread = _tol_seed_spread(normalised)
    cand = _copy(normalised, tmp_path / "cand")
    _set_cpu(cand, OTHER_CPU)
    _shift_collisions(cand, "tol", 6 * spread / 100)  # ToL collides 6 seed standard deviations more
    r = _artifact("compare", normalised, cand)
    assert r.returncode == 1, r.stdout[-3000:] + r.stderr[-2000:]
    verdict = r.stdout.strip().splitlines()[-1]
    assert verdict.startswith("verdict: NOT REPRODUCED: ") and "claims beyond the spread over training seeds" in verdict
    c2 = re.search(r"C2 \(E2E - ToL \(pp\): (-?\d+\.\d+) \(reference\) vs (-?\d+\.\d+) \(candidate\)", verdict)
    assert c2, verdict
    assert float(c2.group(2)) == pytest.approx(float(c2.group(1)) - 6 * spread, abs=0.02)
    assert "C0 (" not in verdict and "C3 (" not in verdict  # E2E and FT did not move
    assert "FAIL  C2:" in r.stdout and "pass  C3:" in r.stdout
    # The cells are tested the same way; the worst is named with both values.
    assert re.search(r"largest \|t\|: Table 1, ToL, envTest\d", r.stdout)
    doc = json.loads(_artifact("compare", normalised, cand, "--json").stdout)
    assert doc["reproduced"] is False and doc["statistical"]["failing"] == ["C2"]
    assert doc["tier"] == "claims-fail"
    assert doc["statistical"]["level"] == 0.05


def test_a_candidate_within_the_seed_spread_is_reproduced_statistically(normalised, tmp_path):
    spread = _tol_seed_spread(normalised)
    cand = _copy(normalised, tmp_path / "cand")
    _set_cpu(cand, OTHER_CPU)
    # Small enough to keep C2's verdict: its interval's upper end lies 7.2 pp below the paper's 10.8.
    _shift_collisions(cand, "tol", 0.1 * spread / 100)
    _shift_collisions(cand, "e2e", -0.1 * spread / 100)
    r = _artifact("compare", normalised, cand)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-2000:]
    verdict = r.stdout.strip().splitlines()[-1]
    seeds = json.loads((normalised / "manifest.json").read_text())["profile"]["train_seeds"]
    shifted = 2 * len(seeds)  # ToL's and E2E's evaluation summaries, one a seed
    assert verdict.startswith("verdict: REPRODUCED STATISTICALLY: ") and f"evaluation {shifted}" in verdict
    assert "has the reference's verdict" in verdict
    assert "FAIL" not in r.stdout and "pass  C2:" in r.stdout
    # --exact asks for the files themselves.
    assert _artifact("compare", normalised, cand, "--exact").returncode == 1


def test_one_training_seed_per_method_cannot_be_reproduced_statistically(tmp_path):
    # The committed authors folder cut to its first seed per method (its tables made from that seed's files),
    # and a copy whose E2E run's training curve is 5 points lower.
    import csv

    from safenav_artifact.report.data import load_folder
    from safenav_artifact.report.tables import table1, table2
    from safenav_artifact.statistical import compare_statistically

    ref = tmp_path / "ref"
    shutil.copytree(ROOT / "results" / "authors", ref,
                    ignore=shutil.ignore_patterns("*-s[1-9]", "*-s[1-9].json", "*-s[1-9]-states.json", "*.png", "*.pdf"))
    profile = json.loads((ref / "manifest.json").read_text())["profile"] | {"train_seeds": [0]}
    folder = load_folder(ref, profile)
    table1(folder)
    table2(folder)
    cand = _copy(ref, tmp_path / "cand")
    path = cand / "runs" / "e2e-s0" / "metrics.csv"
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    for row in rows:
        if row["rolling_success"] not in ("", "nan"):
            row["rolling_success"] = str(float(row["rolling_success"]) - 0.05)
    with open(path, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    verdict = compare_statistically(ref, cand, profile, profile)
    checks = {c.name: c for c in verdict.claims}
    assert not verdict.ok and "C1" in verdict.failing
    assert "one training seed per method" in checks["C1"].note
    assert checks["C2"].passed and checks["C2"].note == "the same values in both folders"


def test_an_episode_table_without_final_poses_compares_by_what_both_hold(quick_copy, tmp_path):
    import pyarrow.parquet as pq

    cand = _copy(quick_copy, tmp_path / "cand")
    path = cand / "eval" / "tol-s1" / "episodes.parquet"
    pq.write_table(pq.read_table(path).drop_columns(["final_x", "final_y", "final_yaw"]), path)
    r = _artifact("compare", quick_copy, cand, "--json")
    assert r.returncode == 0, r.stdout + r.stderr
    item = {i["file"]: i for i in json.loads(r.stdout)["items"]}["eval/tol-s1/episodes.parquet"]
    assert item["status"] == "equal" and item["older_format"] and "final_x" in item["note"]
