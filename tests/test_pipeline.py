"""The cached step graph of reproduce-all: skips, resumes, reruns only what changed, stops on failure."""

import json
import os

import pytest

from safenav_artifact.cli import main
from safenav_artifact.pipeline import Pipeline, Step, StepFailed
from safenav_artifact.profiles import PAPER, QUICK
from safenav_artifact.steps import build_steps


def _steps(a=1, b=2):
    return [
        Step("n/a", "pipeline_steps:make_number", {"value": a}),
        Step("n/b", "pipeline_steps:make_number", {"value": b}),
        Step("sum", "pipeline_steps:add_numbers", {"values": [a, b]}, deps=("n/a", "n/b")),
    ]


def _calls(out):
    return (out / "calls.log").read_text().split()


def test_steps_run_once_and_are_skipped_on_rerun(tmp_path):
    records = Pipeline(_steps(), tmp_path).run()
    assert records["sum"]["outputs"] == {"sum": 3}
    assert records["sum"]["code_version"] and records["sum"]["seconds"] >= 0
    assert sorted(_calls(tmp_path)) == ["number:1", "number:2", "sum"]
    Pipeline(_steps(), tmp_path).run()
    assert len(_calls(tmp_path)) == 3, "a finished step ran again"


def test_a_changed_configuration_reruns_only_what_depends_on_it(tmp_path):
    Pipeline(_steps(1, 2), tmp_path).run()
    Pipeline(_steps(1, 5), tmp_path).run()
    assert _calls(tmp_path)[3:] == ["number:5", "sum"]
    assert json.loads((tmp_path / "sum.json").read_text()) == 6


def test_an_interrupted_run_resumes_where_it_stopped(tmp_path):
    steps = _steps()
    # Only the first two steps finished before the "kill".
    Pipeline(steps[:2], tmp_path).run()
    p = Pipeline(steps, tmp_path)
    assert p.pending() == ["sum"]
    p.run()
    assert _calls(tmp_path)[-1] == "sum" and len(_calls(tmp_path)) == 3


def test_steps_that_others_wait_on_run_first(tmp_path):
    steps = [
        Step("n/a", "pipeline_steps:make_number", {"value": 1}),  # first in graph order, a leaf
        Step("n/b", "pipeline_steps:make_number", {"value": 2}),
        Step("sum", "pipeline_steps:add_numbers", {"values": [2]}, deps=("n/b",)),
    ]
    p = Pipeline(steps, tmp_path)
    assert p.dependents == {"n/a": 0, "n/b": 1, "sum": 0}
    p.run(jobs=1)
    assert _calls(tmp_path) == ["number:2", "number:1", "sum"]


def test_a_failing_step_stops_the_run_and_keeps_finished_steps(tmp_path):
    steps = _steps() + [Step("bad", "pipeline_steps:fail", {}, deps=("sum",))]
    with pytest.raises(StepFailed, match="bad.*fails on purpose"):
        Pipeline(steps, tmp_path).run()
    assert Pipeline(steps, tmp_path).pending() == ["bad"]
    assert not (tmp_path / "steps" / "bad.json").exists()


def test_two_jobs_run_in_parallel_processes(tmp_path):
    # Each number step waits until the other has started, so a run that is not parallel fails.
    steps = [Step(f"n/{v}", "pipeline_steps:make_number_together", {"value": v, "together": [3, 4]}) for v in (3, 4)]
    steps.append(Step("sum", "pipeline_steps:add_numbers", {"values": [3, 4]}, deps=("n/3", "n/4")))
    records = Pipeline(steps, tmp_path).run(jobs=2)
    assert records["sum"]["outputs"] == {"sum": 7}
    pids = {records[f"n/{v}"]["outputs"]["pid"] for v in (3, 4)}
    assert len(pids) == 2 and os.getpid() not in pids, f"the two steps ran in processes {pids}"


def test_every_step_runs_in_a_fresh_process_that_imports_the_code_as_it_is_then(tmp_path):
    """Four steps at two jobs run in four processes; a module edited in the middle of the run is read anew
    by a later step (a long-lived worker would hand it the module it imported for an earlier step)."""
    (tmp_path / "edited_module.py").write_text("VALUE = 1\n")
    first = [f"p/{i}" for i in range(4)]
    steps = [Step(sid, "pipeline_steps:report_process", {"i": i}) for i, sid in enumerate(first)]
    steps.append(Step("edit", "pipeline_steps:edit_module", {"value": 2}, deps=tuple(first)))
    steps.append(Step("p/after", "pipeline_steps:report_process", {"i": 4}, deps=("edit",)))
    records = Pipeline(steps, tmp_path).run(jobs=2)
    pids = {records[sid]["outputs"]["pid"] for sid in first}
    assert len(pids) == 4 and os.getpid() not in pids, f"four steps ran in processes {pids}"
    assert {records[sid]["outputs"]["value"] for sid in first} == {1}
    assert records["p/after"]["outputs"]["value"] == 2


def test_the_code_version_is_dirty_for_code_changes_only(tmp_path):
    """A real git checkout: a results folder growing in it, or an edited doc, leaves the version clean."""
    import subprocess

    from safenav_artifact.code_version import code_version

    def git(*args):
        return subprocess.run(["git", *args], cwd=tmp_path, check=True, capture_output=True, text=True).stdout

    (tmp_path / "artifact").mkdir()
    (tmp_path / "results").mkdir()
    for name in ("artifact/steps.py", "results/table.csv", "README.md"):
        (tmp_path / name).write_text("1\n")
    git("init", "-q")
    git("add", ".")
    git("-c", "user.name=t", "-c", "user.email=t@t", "commit", "-qm", "first")
    commit = git("rev-parse", "HEAD").strip()
    (tmp_path / "results" / "table.csv").write_text("2\n")
    (tmp_path / "README.md").write_text("2\n")
    assert code_version(tmp_path) == commit
    (tmp_path / "artifact" / "steps.py").write_text("2\n")
    assert code_version(tmp_path) == commit + "+dirty"


def test_the_paper_graph_has_every_run_evaluated_and_verified():
    ids = [s.id for s in build_steps(PAPER)]
    for m in ("e2e", "tol", "ft"):
        for seed in PAPER.train_seeds:
            for kind in ("train", "evaluate", "verify", "states"):
                assert f"{kind}/{m}-s{seed}" in ids
    assert ids[-1] == "report" and len(ids) == 3 * len(PAPER.train_seeds) * 4 + 1
    # The quick profile is the same graph at a smaller scale, over its own seeds.
    quick = [s.id for s in build_steps(QUICK)]
    assert quick == [i for i in ids if i == "report" or int(i.rsplit("-s", 1)[1]) in QUICK.train_seeds]


def test_reproduce_all_refuses_bad_input(tmp_path, capsys):
    assert main(["reproduce-all", "--profile", "huge", "--out", str(tmp_path / "x")]) == 2
    assert "unknown profile 'huge'" in capsys.readouterr().err
    other = tmp_path / "other"
    other.mkdir()
    (other / "manifest.json").write_text(json.dumps({"profile": {"name": "paper"}}))
    assert main(["reproduce-all", "--profile", "quick", "--out", str(other)]) == 2
    assert "holds results of profile 'paper'" in capsys.readouterr().err
    stray = tmp_path / "stray"
    stray.mkdir()
    (stray / "notes.txt").write_text("mine")
    assert main(["reproduce-all", "--profile", "quick", "--out", str(stray)]) == 2


def test_the_ray_executor_runs_remote_steps_on_a_local_instance(tmp_path):
    ray = pytest.importorskip("ray")
    steps = [Step("n/a", "pipeline_steps:make_number", {"value": 5}, kind="remote"),
             Step("n/b", "pipeline_steps:make_number", {"value": 6}, kind="remote"),
             Step("sum", "pipeline_steps:add_numbers", {"values": [5, 6]}, deps=("n/a", "n/b"))]
    try:
        records = Pipeline(steps, tmp_path).run(jobs=2, executor="ray")
    finally:
        ray.shutdown()
    assert records["sum"]["outputs"] == {"sum": 11}
    assert sorted(_calls(tmp_path)) == ["number:5", "number:6", "sum"]


def test_the_report_of_the_committed_quick_results_is_reproducible(tmp_path):
    """Tables and figures are a function of the results alone: rewritten from results/quick, twice."""
    import shutil
    from pathlib import Path

    from safenav_artifact.report import write_report

    committed = Path(__file__).resolve().parents[1] / "results" / "quick"
    out = tmp_path / "quick"
    shutil.copytree(committed, out, ignore=shutil.ignore_patterns("wandb"))  # the weight readings read the .pt files
    files = {}
    for _ in range(2):
        write_report(out, QUICK.as_dict())
        files[len(files)] = {p.relative_to(out): p.read_bytes() for d in ("tables", "figures")
                             for p in sorted((out / d).iterdir())}
    assert files[0] == files[1], "the same results gave different report files"
    for rel, data in files[0].items():
        assert data == (committed / rel).read_bytes(), f"{rel} differs from the committed one"


def test_the_authors_profile_trains_with_their_learner_and_curriculum(tmp_path):
    """Profile `authors`: the released world, the authors' learner, ToL as their code ran it."""
    import json

    from safenav_artifact.profiles import AUTHORS
    from safenav_artifact.steps import build_steps, train_step

    train = {s.id: s.config for s in build_steps(AUTHORS) if s.id.startswith("train/")}
    assert sorted(train) == sorted(f"train/{m}-s{s}" for m in AUTHORS.methods for s in AUTHORS.train_seeds)
    assert {"e2e", "tol", "ft"} <= set(AUTHORS.methods)
    assert all(c["learner"] == "authors" and c["preset"] == "released" for c in train.values())
    assert train["train/tol-s0"]["curriculum"] == "tol-authors" and "curriculum" not in train["train/e2e-s0"]
    # A short run of the same step: the authors' settings reach the run's config.
    cur = tmp_path / "two-stages.toml"
    cur.write_text('name = "tiny"\n[[stages]]\nroom = "baseEnv"\nsteps = 6000\nfreeze = []\n'
                   '[[stages]]\nroom = "finalEnv"\nsteps = 6000\nfreeze = [0, 1]\nfreeze_critic = true\n')
    out = tmp_path / "authors"
    train_step({**train["train/tol-s0"], "curriculum": str(cur)}, out)
    config = json.loads((out / "runs" / "tol-s0" / "config.json").read_text())
    assert (config["learner"], config["returns"], config["epochs"], config["minibatch"], config["num_envs"],
            config["optimizer_scope"], config["max_grad_norm"]) == ("authors", "mc", 80, 6000, 4, "run", 0.0)
    assert config["curriculum"]["stages"][1]["freeze_critic"] is True


def test_a_dependency_cycle_is_refused_when_the_pipeline_is_built(tmp_path):
    from safenav_artifact.pipeline import Pipeline, Step

    steps = [Step("a", "tests.pipeline_steps:noop", {}, deps=("c",)), Step("b", "tests.pipeline_steps:noop", {}, deps=("a",)),
             Step("c", "tests.pipeline_steps:noop", {}, deps=("b",))]
    with pytest.raises(ValueError, match=r"dependency cycle: (a|b|c) -> (a|b|c) -> (a|b|c) -> (a|b|c)"):
        Pipeline(steps, tmp_path)


def test_reproduce_all_help_lists_every_profile_with_its_description():
    import argparse

    from safenav_artifact.cli import build_parser
    from safenav_artifact.profiles import AUTHORS, PAPER_NORMALISED, PROFILES, RELEASED

    sub = next(a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction))
    text = " ".join(sub.choices["reproduce-all"].format_help().split())
    for name, profile in PROFILES.items():  # the shipped ones, and any a test registered
        assert "description" not in profile.as_dict()
        assert (f"{name} ({profile.description})" if profile.description else f"; {name}") in text
    for profile in (PAPER, QUICK, PAPER_NORMALISED, RELEASED, AUTHORS):
        assert profile.description, profile.name
