"""Reading a network's training from its weights (safenav_artifact.forensics, `artifact weights`)."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from dataclasses import replace
from importlib import resources
from pathlib import Path

import pytest
import torch

from safenav_artifact import forensics as F
from safenav_recipes.checkpoint import load_checkpoint, save_checkpoint
from safenav_recipes.learners import learner_overrides
from safenav_recipes.train import TrainConfig, train

ROOT = Path(__file__).resolve().parents[1]
RELEASED_RUN = ROOT / "results" / "released" / "runs" / "e2e-s1"


def _tiny_tol_authors(tmp_path: Path) -> Path:
    """The shipped tol-authors curriculum cut to 800, 800 and 2000 steps (updates of 400 steps)."""
    text = (resources.files("safenav_recipes") / "curricula" / "tol-authors.toml").read_text()
    steps = iter((800, 800, 2000))
    path = tmp_path / "tol-authors-tiny.toml"
    path.write_text(re.sub(r"^steps = [0-9_]+", lambda m: f"steps = {next(steps)}", text, flags=re.M).replace(
        'name = "tol-authors"', 'name = "tiny"'))
    return path


@pytest.fixture(scope="module")
def tiny_tol_run(tmp_path_factory) -> Path:
    """ToL as the authors' code ran it, trained with their learner at a tiny scale."""
    tmp = tmp_path_factory.mktemp("tol")
    cfg = replace(replace(TrainConfig(), **learner_overrides("authors")), method=str(_tiny_tol_authors(tmp)),
                  profile="paper", preset="released", num_envs=4, frames_per_batch=400, minibatch=400, epochs=10,
                  checkpoint_every=400, out=str(tmp / "run"))
    train(cfg, quiet=True)
    return tmp / "run"


def _momentum_only(weight: torch.Tensor, state: dict, group: dict, steps: int) -> torch.Tensor:
    """Where Adam takes a weight whose gradient is zero for `steps` steps (torch 1.x `zero_grad()`)."""
    (b1, b2), lr, eps = group["betas"], group["lr"], group["eps"]
    p, m, v, t = weight.double().clone(), state["exp_avg"].double(), state["exp_avg_sq"].double(), int(state["step"])
    for k in range(t + 1, t + steps + 1):
        m, v = b1 * m, b2 * v
        p -= lr * (m / (1 - b1 ** k)) / ((v / (1 - b2 ** k)).sqrt() + eps)
    return p


def test_tol_as_the_authors_ran_it_freezes_the_actor_and_trains_the_critic(tiny_tol_run):
    """In finalEnv the actor's hidden layers move by the run-wide Adam's momentum alone; the critic trains."""
    ckpts = tiny_tol_run / "checkpoints"
    start, end = load_checkpoint(ckpts / "stage-1-intEnv.pt"), load_checkpoint(ckpts / "stage-2-finalEnv.pt")
    adam = start["optimizer"]
    steps = int(end["optimizer"]["state"][0]["step"] - adam["state"][0]["step"])
    assert steps == 5 * 10  # five updates of ten epochs
    for index, key in ((0, "0.weight"), (2, "2.weight")):  # the actor's hidden layers: params 0-3 of group 0
        drift = _momentum_only(start["actor"][key], adam["state"][index], adam["param_groups"][0], steps)
        torch.testing.assert_close(end["actor"][key].double(), drift, rtol=0, atol=1e-6)
        assert not torch.equal(end["actor"][key], start["actor"][key])  # it does drift
    nets = {n.name.split("/")[-1]: n for n in F.run_networks(tiny_tol_run)}
    moved = F.moved(nets["stage-1-intEnv"], nets["stage-2-finalEnv"])
    for k in ("actor.2", "critic.0", "critic.1", "critic.2"):  # trained: well beyond that drift
        assert moved[k] > 2 * max(moved["actor.0"], moved["actor.1"]), (k, moved)
    for key in ("0.weight", "2.weight"):  # and not the momentum-only path
        drift = _momentum_only(start["critic"][key], adam["state"][6 + int(key[0])], adam["param_groups"][1], steps)
        assert (end["critic"][key].double() - drift).abs().max() > 1e-3
    assert end["config"]["curriculum"]["stages"][2]["freeze_critic"] is False


def test_networks_trained_here_pass_the_duplicated_input_check(tiny_tol_run):
    pairs = F.duplicated_inputs("released")
    assert pairs == ((45, 48), (46, 49), (47, 50))  # the last two beams both look straight back
    assert F.duplicated_inputs("paper") == ()
    trained = [*F.run_networks(tiny_tol_run), *F.run_networks(RELEASED_RUN)]
    for net in trained:
        check = F.duplicate_check(net, pairs)
        assert check.consistent, (net.name, check)
        assert check.max_abs <= check.bound
    # the columns' difference is the one each seed's initialisation drew, whatever the training did
    first, last = F.run_networks(RELEASED_RUN)[0], F.run_networks(RELEASED_RUN)[-1]
    assert F.duplicate_check(first, pairs) == F.duplicate_check(last, pairs)
    for name in ("authors:e2e", "authors:tol", "authors:ft"):
        assert F.duplicate_check(F.load_network(name), pairs).consistent, name


def _edited(src: Path, dst: Path, edit) -> Path:
    data = load_checkpoint(src)
    actor = {k: v.clone() for k, v in data["actor"].items()}
    edit(actor["0.weight"])
    save_checkpoint(dst, actor=actor, critic=data["critic"], meta=data["meta"])
    return dst


def test_edited_columns_fail_the_check(tmp_path):
    src = RELEASED_RUN / "checkpoints" / "last.pt"
    pairs = F.duplicated_inputs("released")
    shifted = _edited(src, tmp_path / "shifted.pt", lambda w: w[:, 48].add_(0.3))
    copied = _edited(src, tmp_path / "copied.pt", lambda w: w[:, 48:51].copy_(w[:, 45:48]))
    assert F.duplicate_check(F.load_network(src), pairs).consistent
    for path in (shifted, copied):
        check = F.duplicate_check(F.load_network(path), pairs)
        assert not check.consistent, check
    # a uniformly re-drawn first layer (another initialisation scale) fails too
    wide = _edited(src, tmp_path / "wide.pt", lambda w: w.uniform_(-0.5, 0.5, generator=torch.Generator().manual_seed(0)))
    assert not F.duplicate_check(F.load_network(wide), pairs).consistent


def test_layer_norms_of_the_released_tol():
    norms = F.layer_norms(F.load_network("authors:tol"))
    assert [round(norms[k], 2) for k in ("actor.0", "actor.1", "critic.0", "critic.1")] == [6.50, 20.82, 42.61, 39.80]


def _cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "safenav_artifact.cli", "weights", *args],
                          capture_output=True, text=True, cwd=ROOT)


def test_weights_command(tmp_path):
    from safenav_recipes.export_onnx import export_onnx

    onnx_file = tmp_path / "actor.onnx"
    export_onnx(RELEASED_RUN / "checkpoints" / "best-1.pt", onnx_file, samples=10)
    ok = _cli("authors:tol", str(onnx_file), "--preset", "released", "--json")
    assert ok.returncode == 0, ok.stderr
    doc = json.loads(ok.stdout)
    tol, onnx_reading = doc["readings"]
    assert tol["duplicates"]["consistent"] and doc["failed"] == []
    pt = F.read(F.load_network(RELEASED_RUN / "checkpoints" / "best-1.pt"))
    assert set(onnx_reading["norms"]) == {"actor.0", "actor.1", "actor.2"}  # an ONNX actor holds no critic
    for k, v in onnx_reading["norms"].items():
        assert v == pytest.approx(pt["norms"][k], rel=1e-6)
    run = _cli(str(ROOT / "results" / "released" / "runs" / "tol-s1"))
    assert run.returncode == 0 and "stage-1-intEnv" in run.stdout and "moved in the stage" in run.stdout
    bad = _edited(RELEASED_RUN / "checkpoints" / "last.pt", tmp_path / "bad.pt", lambda w: w[:, 48].add_(0.3))
    failed = _cli(str(bad))
    assert failed.returncode == 1 and "not from default initialisation in its layout" in failed.stdout
    missing = _cli(str(tmp_path / "nothing.pt"))
    assert missing.returncode == 2 and "nothing.pt: no such file" in missing.stderr
    assert _cli(str(tmp_path)).returncode == 2  # a folder without checkpoints/
    assert _cli("authors:xyz").returncode == 2
    assert _cli("authors:tol", "--preset", "nope").returncode == 2
