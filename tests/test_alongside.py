"""A further checkpoint of every run (profile `also_evaluate`, e.g. the authors' checkpoint rule): the profile
field's checks, the pipeline's steps, the real evaluation step, and the report's comparison of the verdicts."""

from __future__ import annotations

import json
import shutil
from dataclasses import replace
from pathlib import Path

import pyarrow.parquet as pq
import pytest

from safenav_artifact.cli import main
from safenav_artifact.profiles import ProfileError, load_profile
from safenav_artifact.steps import build_steps, evaluate_alongside_step, evaluate_step

ROOT = Path(__file__).resolve().parents[1]


def _profile(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "study.toml"
    path.write_text(text)
    return path


def test_the_authors_rule_needs_a_learner_with_the_rule(tmp_path, capsys):
    bad = _profile(tmp_path, 'base = "paper"\nalso_evaluate = ["authors-rule"]\n')
    with pytest.raises(ProfileError, match=r"also_evaluate.*'authors-rule'.*learner 'artifact' has no checkpoint rule"):
        load_profile(bad)
    assert main(["reproduce-all", "--profile", str(bad), "--out", str(tmp_path / "out"), "--dry-run"]) == 2
    assert "also_evaluate" in capsys.readouterr().err
    with pytest.raises(ProfileError, match="is the eval_model"):
        load_profile(_profile(tmp_path, 'base = "paper"\nalso_evaluate = ["best"]\n'))
    with pytest.raises(ProfileError, match="not a folder name"):
        load_profile(_profile(tmp_path, 'base = "paper"\nalso_evaluate = ["../x"]\n'))


def test_each_run_gets_one_more_evaluation_step_per_checkpoint(tmp_path):
    profile = load_profile(_profile(tmp_path, 'base = "authors"\ntrain_seeds = [0, 1]\nalso_evaluate = ["authors-rule"]\n'))
    steps = {s.id: s for s in build_steps(profile)}
    extra = sorted(k for k in steps if k.startswith("evaluate-authors-rule/"))
    assert extra == sorted(f"evaluate-authors-rule/{m}-s{s}" for m in profile.methods for s in (0, 1))
    step, main_eval = steps["evaluate-authors-rule/tol-s1"], steps["evaluate/tol-s1"]
    assert step.deps == ("train/tol-s1",) and step.config["model"] == "authors-rule"
    assert {k: v for k, v in step.config.items() if k != "model"} == {
        k: v for k, v in main_eval.config.items() if k != "model"}, "the same rooms, seeds and episodes"
    assert set(steps["report"].deps) >= set(extra)
    # Without the field the plan is what it was: no step of another checkpoint, and the same profile record.
    plain = load_profile(_profile(tmp_path, 'base = "paper"\nlearner = "authors"\ntrain_seeds = [0, 1]\n'))
    assert not any(s.id.startswith("evaluate-") for s in build_steps(plain))
    assert "also_evaluate" not in plain.as_dict() and profile.as_dict()["also_evaluate"] == ("authors-rule",)


def test_the_rule_network_is_evaluated_as_the_main_checkpoint_would_be(tmp_path):
    """A real short training with the authors' learner whose rule saves (threshold 0), then the real step:
    the same episodes as the main evaluation step gives for the same checkpoint, in eval-authors-rule/; a
    run whose rule saved nothing gets a summary that says so."""
    from safenav_recipes.learners import learner_overrides
    from safenav_recipes.train import TrainConfig, train

    out = tmp_path / "folder"
    cur = tmp_path / "one-room.toml"
    cur.write_text('name = "one-room"\n[[stages]]\nroom = "finalEnv"\nsteps = 4000\nfreeze = []\n')
    authors = replace(TrainConfig(), **learner_overrides("authors"), preset="released")
    cfg = replace(authors, method=str(cur), profile="paper", num_envs=4, frames_per_batch=2000, minibatch=2000,
                  epochs=1, checkpoint_every=2000, rule_success_e2e=0.0, out=str(out / "runs" / "e2e-s0"))
    summary = train(cfg, quiet=True)
    assert summary["authors_rule"]["file"] == "authors-rule.pt"
    config = {"run": "e2e-s0", "model": "authors-rule", "rooms": ["envTest1"], "eval_seeds": [0], "episodes": 3}
    got = evaluate_alongside_step(config, out)
    assert got["saved"] is True
    evaluate_step(config, out)  # the same checkpoint through the main step, into eval/
    a, b = (pq.read_table(out / d / "e2e-s0" / "episodes.parquet") for d in ("eval-authors-rule", "eval"))
    assert a.num_rows == 3 and a.schema == b.schema
    assert json.dumps(a.to_pylist()) == json.dumps(b.to_pylist())  # NaN (no shortest path asked for) as NaN
    doc = json.loads((out / "eval-authors-rule" / "e2e-s0" / "summary.json").read_text())
    assert str(out) not in json.dumps(doc), "the summary names the checkpoint relative to the folder"

    (out / "runs" / "e2e-s0" / "checkpoints" / "authors-rule.pt").unlink()
    assert evaluate_alongside_step({**config, "run": "e2e-s0"}, out)["saved"] is False
    doc = json.loads((out / "eval-authors-rule" / "e2e-s0" / "summary.json").read_text())
    assert doc == {"model": "authors-rule", "saved": False, "summary": []}


def _quick_with_last(tmp_path: Path) -> tuple[Path, dict]:
    """A copy of results/quick whose profile also evaluates `last`, each eval-last/<run>/ a copy of eval/<run>/."""
    out = tmp_path / "quick"
    shutil.copytree(ROOT / "results" / "quick", out, ignore=shutil.ignore_patterns("*.pt", "*.png", "*.pdf"))
    manifest = json.loads((out / "manifest.json").read_text())
    profile = {**manifest["profile"], "also_evaluate": ["last"]}
    (out / "manifest.json").write_text(json.dumps({**manifest, "profile": profile}))
    for run in sorted(p.name for p in (out / "eval").iterdir()):
        shutil.copytree(out / "eval" / run, out / "eval-last" / run)
    return out, profile


def _set_collisions(out: Path, run: str, rate: float) -> None:
    path = out / "eval-last" / run / "summary.json"
    doc = json.loads(path.read_text())
    for row in doc["summary"]:
        row["collision_rate"] = rate
    path.write_text(json.dumps(doc))


def test_the_report_sets_the_other_checkpoints_verdicts_beside_its_own(tmp_path):
    from safenav_artifact.report import write_report

    out, profile = _quick_with_last(tmp_path)
    seeds = profile["train_seeds"]
    written = write_report(out, profile)
    own = {c["id"]: c for c in written["claims"]}
    got = json.loads((out / "tables" / "claims.json").read_text())["alongside"]["last"]
    assert [c["id"] for c in got["claims"]] == ["C2", "C3"]
    for c in got["claims"]:  # the same evaluations: the same numbers and verdicts
        assert c["ci95"] == pytest.approx(own[c["id"]]["ci95"]) and c["verdict"] == own[c["id"]]["verdict"]
        assert c["moved"] is False
    report = (out / "REPORT.md").read_text()
    assert "## Another checkpoint: `last`" in report and "moves no claim: C2, C3 keep their verdicts" in report

    # ToL's last networks never crash, E2E's always: C2 becomes a 100 pp gap, confirmed, and it moved.
    for s in seeds:
        _set_collisions(out, f"tol-s{s}", 0.0)
        _set_collisions(out, f"e2e-s{s}", 1.0)
    write_report(out, profile)
    c2 = json.loads((out / "tables" / "claims.json").read_text())["alongside"]["last"]["claims"][0]
    assert (c2["id"], c2["value"], c2["verdict"], c2["moved"]) == ("C2", pytest.approx(100.0), "confirmed",
                                                                  own["C2"]["verdict"] != "confirmed")
    assert f"moves C2 from {own['C2']['verdict']} to confirmed" in (out / "REPORT.md").read_text()
    from safenav_artifact.report import write_summary

    write_summary(tmp_path, [out])
    summary = (tmp_path / "SUMMARY.md").read_text()
    assert "## Which checkpoint is tested" in summary
    assert f"| `quick` | `last` | C2: {own['C2']['effect']} **{own['C2']['verdict']}** | E2E - ToL = 100.0 pp " \
           "**confirmed** | yes |" in summary

    # A run that saved no such network: its row says so, and the claims are not measured with that checkpoint.
    (out / "eval-last" / "ft-s1" / "summary.json").write_text(json.dumps({"model": "last", "saved": False,
                                                                         "summary": []}))
    write_report(out, profile)
    report = (out / "REPORT.md").read_text()
    assert "| ft-s1 |" in report and "no network saved" in report
    assert "cannot be measured with `last`: ft-s1 saved no such network" in report
