"""A run started from another run's shared curriculum prefix is the run trained from scratch, bit for bit."""

from __future__ import annotations

import json
import os
from dataclasses import asdict, replace
from importlib import resources
from pathlib import Path

import pytest

os.environ["WANDB_MODE"] = "disabled"

from safenav_recipes.curriculum import load_curriculum  # noqa: E402
from safenav_recipes.learners import learner_overrides  # noqa: E402
from safenav_recipes.run_dir import RunDir, config_hash  # noqa: E402
from safenav_recipes.shared_prefix import PrefixError, shared_stages, start_from_prefix  # noqa: E402
from safenav_recipes.train import TrainConfig, train  # noqa: E402
from tests.test_resume import assert_same_run  # noqa: E402

STAGES = ('[[stages]]\nroom = "baseEnv"\nsteps = 2000\nfreeze = []\n'
          '[[stages]]\nroom = "intEnv"\nsteps = 2000\nfreeze = []\n')
TOL = 'name = "tol-like"\n' + STAGES + '[[stages]]\nroom = "finalEnv"\nsteps = 3000\nfreeze = [0, 1]\nfreeze_critic = true\n'
FT = 'name = "ft-like"\n' + STAGES + '[[stages]]\nroom = "finalEnv"\nsteps = 3000\nfreeze = []\n'
TIMES = ("collect_s", "update_s", "wall_s", "steps_per_s")


def _config(tmp_path: Path, learner: str, text: str, run: str) -> TrainConfig:
    cur = tmp_path / f"{run}.toml"
    cur.write_text(text)
    base = replace(TrainConfig(), **learner_overrides(learner), preset="released")
    small = dict(num_envs=4, frames_per_batch=1000, minibatch=1000, epochs=2, checkpoint_every=1000)
    if learner == "authors":
        small["rule_success_curriculum"] = 0.0  # the rule saves in the last stage, so its file is compared too
    return replace(base, method=str(cur), profile="paper", seed=3, out=str(tmp_path / run), **small)


def _curriculum(cfg: TrainConfig):
    return load_curriculum(cfg.method, profile=cfg.profile, frames_per_batch=cfg.frames_per_batch, n_hidden=2)


@pytest.mark.parametrize("learner", ["authors", "artifact"])
def test_a_run_from_the_shared_prefix_is_the_run_from_scratch(tmp_path, learner):
    """ToL-like and FT-like curricula that share two stages (as ToL ran in the authors' code and FT): FT started
    from ToL's checkpoint at the end of intEnv ends as FT trained alone, weights, optimizer, RNGs, episodes,
    best and rule files and metrics rows included."""
    tol, ft = _config(tmp_path, learner, TOL, "tol"), _config(tmp_path, learner, FT, "ft")
    assert shared_stages(_curriculum(tol), _curriculum(ft), ft) == 2
    train(tol, quiet=True)
    alone = train(ft, quiet=True)

    branched = replace(ft, out=str(tmp_path / "branched"))
    cur = _curriculum(branched)
    run_info = {**asdict(branched), "config_hash": config_hash(branched, cur), "curriculum": cur.as_dict()}
    assert start_from_prefix(RunDir(tmp_path / "tol"), RunDir(tmp_path / "branched"), 2, run_info, cur) == 4000
    summary = train(branched, quiet=True, resume=True)
    assert_same_run(tmp_path / "ft", tmp_path / "branched")
    assert {k: v for k, v in summary.items() if k not in TIMES} == {k: v for k, v in alone.items() if k not in TIMES}
    done = json.loads((tmp_path / "branched" / "done.json").read_text())
    assert done["config_hash"] == alone["config_hash"] and done["method"] == "ft-like"


def test_a_prefix_is_shared_only_by_runs_of_the_same_settings(tmp_path):
    tol, ft = _config(tmp_path, "authors", TOL, "tol"), _config(tmp_path, "authors", FT, "ft")
    train(replace(tol, seed=4), quiet=True, stop_after=4000)  # another seed: its prefix is another run's
    cur = _curriculum(ft)
    info = {**asdict(ft), "config_hash": config_hash(ft, cur), "curriculum": cur.as_dict()}
    with pytest.raises(PrefixError, match="its run differs in seed; only the curricula may differ"):
        start_from_prefix(RunDir(tmp_path / "tol"), RunDir(tmp_path / "ft"), 2, info, cur)
    assert not (tmp_path / "ft").exists(), "nothing written for a refused prefix"


def test_the_shipped_curricula_share_what_the_authors_code_shares():
    """tol-authors and FT share baseEnv and intEnv; the paper's ToL freezes layer 0 in intEnv, so it shares
    baseEnv only; E2E shares nothing."""
    cfg = replace(TrainConfig(), **learner_overrides("authors"))
    cur = {m: load_curriculum(m, profile="paper", frames_per_batch=cfg.frames_per_batch, n_hidden=2)
           for m in ("e2e", "tol", "ft", "tol-authors")}
    assert shared_stages(cur["tol-authors"], cur["ft"], cfg) == 2
    assert shared_stages(cur["tol"], cur["ft"], cfg) == 1
    assert shared_stages(cur["e2e"], cur["ft"], cfg) == 0


def test_the_pipeline_branches_ft_from_tol_where_the_profile_asks(tmp_path):
    from safenav_artifact.profiles import AUTHORS, load_profile
    from safenav_artifact.steps import build_steps

    path = tmp_path / "shared.toml"
    path.write_text('base = "authors"\ntrain_seeds = [0, 1]\nshared_prefixes = true\n')
    steps = {s.id: s for s in build_steps(load_profile(path))}
    # ordered after ToL's training, not keyed on it: its prefix stages are fixed by its own configuration
    assert steps["train/ft-s1"].after == ("train/tol-s1",) and steps["train/ft-s1"].deps == ()
    assert steps["train/ft-s1"].config["prefix"] == {"run": "tol-s1", "stages": 2}
    # the paper's ToL shares baseEnv with ToL as the authors ran it; tol-layer0 shares intEnv too with it
    assert steps["train/tol-paper-s0"].config["prefix"] == {"run": "tol-s0", "stages": 1}
    assert steps["train/tol-layer0-s0"].config["prefix"] == {"run": "tol-paper-s0", "stages": 2}
    assert steps["train/tol-s1"].after == () and "prefix" not in steps["train/e2e-s0"].config
    assert AUTHORS.shared_prefixes and {s.id: s for s in build_steps(AUTHORS)}["train/ft-s0"].after == ("train/tol-s0",)
    path.write_text('base = "authors"\ntrain_seeds = [0, 1]\nshared_prefixes = false\n')
    plain = {s.id: s for s in build_steps(load_profile(path))}
    assert plain["train/ft-s0"].after == () and "prefix" not in plain["train/ft-s0"].config


def test_a_list_of_methods_shares_prefixes_for_those_only(tmp_path):
    from safenav_artifact.profiles import RELEASED, ProfileError, load_profile
    from safenav_artifact.steps import build_steps

    study = tmp_path / "recipes.toml"  # the released world with two more ToL recipes, which alone share prefixes
    study.write_text('base = "released"\nmethods = ["e2e", "tol", "ft", "tol-authors", "tol-layer0"]\n'
                     'shared_prefixes = ["tol-authors", "tol-layer0"]\n')
    steps = {s.id: s for s in build_steps(load_profile(study))}
    assert not RELEASED.shared_prefixes
    assert "prefix" not in steps["train/ft-s0"].config and "prefix" not in steps["train/tol-s0"].config
    assert steps["train/tol-authors-s3"].config["prefix"] == {"run": "ft-s3", "stages": 2}
    assert steps["train/tol-layer0-s3"].config["prefix"] == {"run": "tol-s3", "stages": 2}
    path = tmp_path / "bad.toml"
    path.write_text(f'base = "{study}"\nshared_prefixes = ["tol-authors", "e3e"]\n')
    with pytest.raises(ProfileError, match=r"bad.toml: field 'shared_prefixes': 'e3e' is not one of the methods"):
        load_profile(path)


def test_retraining_the_prefix_source_keeps_the_runs_that_started_from_it(tmp_path):
    """A run's later stages change (its curriculum file edited): runs that took its prefix keep their keys."""
    from safenav_artifact.pipeline import Pipeline
    from safenav_artifact.profiles import load_profile
    from safenav_artifact.steps import build_steps

    cur = tmp_path / "tol-x.toml"
    text = (resources.files("safenav_recipes") / "curricula" / "tol-authors.toml").read_text()
    cur.write_text(text.replace('name = "tol-authors"', 'name = "tol-x"'))
    prof = tmp_path / "p.toml"
    prof.write_text('base = "authors"\nmethods = ["tol", "ft"]\ntrain_seeds = [0]\n[curricula]\ntol = "tol-x.toml"\n')
    before = Pipeline(build_steps(load_profile(prof)), tmp_path / "out")
    cur.write_text(text.replace('name = "tol-authors"', 'name = "tol-x"').replace("freeze = [0, 1]", "freeze = [0]"))
    after = Pipeline(build_steps(load_profile(prof)), tmp_path / "out")
    assert before.keys["train/tol-s0"] != after.keys["train/tol-s0"]
    assert before.keys["train/ft-s0"] == after.keys["train/ft-s0"]
    assert before.keys["evaluate/ft-s0"] == after.keys["evaluate/ft-s0"]


def test_the_report_says_which_runs_started_from_a_shared_prefix(tmp_path):
    """A copy of results/quick whose FT training records name ToL's prefix (as the pipeline writes them)."""
    import shutil

    from safenav_artifact.report import write_report

    root = Path(__file__).resolve().parents[1]
    out = tmp_path / "quick"
    shutil.copytree(root / "results" / "quick", out, ignore=shutil.ignore_patterns("*.pt", "*.png", "*.pdf"))
    profile = json.loads((out / "manifest.json").read_text())["profile"]
    for s in profile["train_seeds"]:
        path = out / "steps" / "train" / f"ft-s{s}.json"
        record = json.loads(path.read_text())
        record["config"]["prefix"] = {"run": f"tol-s{s}", "stages": 1}
        path.write_text(json.dumps(record))
    write_report(out, profile)
    assert ("**Shared prefix**: each FT run starts from the ToL run of its seed at the end of its first stage "
            "(baseEnv)") in (out / "REPORT.md").read_text()
