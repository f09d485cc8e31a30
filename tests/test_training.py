"""PPO training: curricula budgets, freezing, determinism, kill-and-resume, learning, bad input, ONNX."""

from __future__ import annotations

import os
from dataclasses import replace
from pathlib import Path

import pytest
import torch

os.environ["WANDB_MODE"] = "disabled"

from safenav_recipes.checkpoint import CheckpointError, load_checkpoint  # noqa: E402
from safenav_recipes.curriculum import CurriculumError, load_curriculum  # noqa: E402
from safenav_recipes.train import ConfigError, TrainConfig, train  # noqa: E402
from safenav_recipes.utils_ppo import TrainingError, rollout_return  # noqa: E402

# Tiny runs: 20 envs x 30 steps per batch, two minibatches, one or two epochs.
TINY = dict(profile="paper", num_envs=20, frames_per_batch=600, minibatch=300, epochs=2, checkpoint_every=600)


def write_curriculum(path: Path, stages: list[tuple[str, int, list[int]]]) -> str:
    text = 'name = "test"\n'
    for room, steps, freeze in stages:
        text += f'[[stages]]\nroom = "{room}"\nsteps = {steps}\nfreeze = {freeze}\n'
    path.write_text(text)
    return str(path)


def weights(ckpt: Path, net: str = "actor") -> dict[str, torch.Tensor]:
    return load_checkpoint(ckpt)[net]


def same(a: dict, b: dict) -> bool:
    return a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)


@pytest.fixture(scope="module")
def tol_run(tmp_path_factory) -> Path:
    """A three-stage ToL-shaped run: baseEnv, intEnv with layer 0 frozen, finalEnv with layers 0-1 frozen."""
    d = tmp_path_factory.mktemp("tol")
    cur = write_curriculum(d / "tol.toml", [("baseEnv", 600, []), ("intEnv", 1200, [0]), ("finalEnv", 1200, [0, 1])])
    train(TrainConfig(method=cur, out=str(d / "run"), **TINY), quiet=True)
    return d / "run"


# -- curricula ---------------------------------------------------------------

def test_paper_budgets():
    get = lambda m, p="paper": load_curriculum(m, profile=p, frames_per_batch=6000, n_hidden=3)  # noqa: E731
    e2e, tol, ft = get("e2e"), get("tol"), get("ft")
    assert [(s.room, s.steps, s.freeze) for s in e2e.stages] == [("finalEnv", 6_000_000, ())]
    # The paper's 1M / 2M / 3M in whole 6000-step updates (167 / 333 / 500): the total stays 6M.
    assert [(s.room, s.steps, s.freeze) for s in tol.stages] == [
        ("baseEnv", 1_002_000, ()), ("intEnv", 1_998_000, (0,)), ("finalEnv", 3_000_000, (0, 1))]
    assert [(s.room, s.steps, s.freeze) for s in ft.stages] == [
        ("baseEnv", 1_002_000, ()), ("intEnv", 1_998_000, ()), ("finalEnv", 3_000_000, ())]
    for c in (e2e, tol, ft):
        assert c.total_steps == 6_000_000
    for c, paper in ((tol, (1e6, 2e6, 3e6)), (ft, (1e6, 2e6, 3e6))):
        assert all(abs(s.steps - p) < 6000 for s, p in zip(c.stages, paper, strict=True))
    for m in ("e2e", "tol", "ft"):
        q = get(m, "quick")
        assert q.total_steps == 60_000 and all(s.steps % 6000 == 0 for s in q.stages)


def test_bad_curricula(tmp_path):
    def load(stages):
        return load_curriculum(write_curriculum(tmp_path / "c.toml", stages), profile="paper",
                               frames_per_batch=600, n_hidden=3)

    with pytest.raises(CurriculumError, match="unknown room 'nowhere'.*known rooms"):
        load([("nowhere", 600, [])])
    with pytest.raises(CurriculumError, match="not a multiple of frames_per_batch=600"):
        load([("baseEnv", 1000, [])])
    with pytest.raises(CurriculumError, match=r"freeze \[3\] out of range"):
        load([("baseEnv", 600, [3])])
    with pytest.raises(CurriculumError, match="unknown method"):
        load_curriculum("e3e", profile="paper", frames_per_batch=600, n_hidden=3)
    with pytest.raises(ConfigError, match="unknown method"):
        train(TrainConfig(method="e3e", out=str(tmp_path / "x")))
    with pytest.raises(ConfigError, match="num_envs=64 must divide frames_per_batch=6000"):
        train(TrainConfig(num_envs=64, out=str(tmp_path / "x")))


# -- freezing ------------------------------------------------------------------

def test_frozen_layers_bit_identical(tol_run):
    ck = tol_run / "checkpoints"
    s0, s1, s2 = (weights(ck / f) for f in ("stage-0-baseEnv.pt", "stage-1-intEnv.pt", "stage-2-finalEnv.pt"))
    layer = lambda w, k: {n: w[f"{2 * k}.{n}"] for n in ("weight", "bias")}  # noqa: E731
    # Stage 1 froze hidden layer 0; stage 2 froze layers 0 and 1; everything else trained.
    assert same(layer(s0, 0), layer(s1, 0)) and same(layer(s1, 0), layer(s2, 0))
    assert same(layer(s1, 1), layer(s2, 1))
    assert not same(layer(s0, 1), layer(s1, 1))
    assert not same(layer(s1, 2), layer(s2, 2)) and not torch.equal(s1["6.weight"], s2["6.weight"])
    # Actor only by default: the critic's first layer keeps learning.
    c0, c1 = weights(ck / "stage-0-baseEnv.pt", "critic"), weights(ck / "stage-1-intEnv.pt", "critic")
    assert not torch.equal(c0["0.weight"], c1["0.weight"])


def test_freeze_critic_option(tmp_path):
    cur = write_curriculum(tmp_path / "c.toml", [("baseEnv", 600, []), ("intEnv", 600, [0])])
    train(TrainConfig(method=cur, out=str(tmp_path / "r"), freeze_critic=True, **TINY), quiet=True)
    ck = tmp_path / "r" / "checkpoints"
    c0, c1 = weights(ck / "stage-0-baseEnv.pt", "critic"), weights(ck / "stage-1-intEnv.pt", "critic")
    assert torch.equal(c0["0.weight"], c1["0.weight"]) and torch.equal(c0["0.bias"], c1["0.bias"])
    assert not torch.equal(c0["2.weight"], c1["2.weight"])


# -- determinism and resume ----------------------------------------------------

def test_same_seed_same_weights(tmp_path, tol_run):
    cur = str(tol_run.parent / "tol.toml")  # the fixture's own curriculum file: the same config, hash included
    train(TrainConfig(method=cur, out=str(tmp_path / "again"), **TINY), quiet=True)
    a, b = tol_run / "checkpoints" / "last.pt", tmp_path / "again" / "checkpoints" / "last.pt"
    assert same(weights(a), weights(b)) and same(weights(a, "critic"), weights(b, "critic"))
    best_a, best_b = (r / "checkpoints" / "best-1.pt" for r in (tol_run, tmp_path / "again"))
    assert best_a.read_bytes() == best_b.read_bytes(), "same training, different checkpoint bytes"
    train(TrainConfig(method=cur, out=str(tmp_path / "seed1"), seed=1, **TINY), quiet=True)
    assert not same(weights(a), weights(tmp_path / "seed1" / "checkpoints" / "last.pt"))


def test_kill_and_resume_identical(tmp_path, tol_run):
    """Stopped mid-stage (episodes in flight) and at a stage end, resumed twice: same weights as no kill."""
    cur = write_curriculum(tmp_path / "tol.toml", [("baseEnv", 600, []), ("intEnv", 1200, [0]),
                                                   ("finalEnv", 1200, [0, 1])])
    cfg = TrainConfig(method=cur, out=str(tmp_path / "r"), **TINY)
    assert train(cfg, quiet=True, stop_after=1200) == {"stopped_at": 1200}  # inside intEnv
    assert train(cfg, quiet=True, resume=True, stop_after=1800) == {"stopped_at": 1800}  # intEnv's end
    train(cfg, quiet=True, resume=True)
    a, b = tol_run / "checkpoints" / "last.pt", tmp_path / "r" / "checkpoints" / "last.pt"
    assert same(weights(a), weights(b)) and same(weights(a, "critic"), weights(b, "critic"))
    drop_timing = lambda p: [r.split(",")[:-3] for r in p.read_text().splitlines()]  # noqa: E731
    assert drop_timing(tol_run / "metrics.csv") == drop_timing(tmp_path / "r" / "metrics.csv")
    assert (tol_run / "checkpoints" / "best.json").read_text() == (tmp_path / "r" / "checkpoints" / "best.json").read_text()
    assert (tmp_path / "r" / "done.json").exists()


def test_sigkill_and_resume_identical(tmp_path, tol_run):
    """A real kill (SIGKILL of a training process at an arbitrary point), then --resume: same weights."""
    import signal
    import subprocess
    import sys
    import time

    cur = write_curriculum(tmp_path / "tol.toml", [("baseEnv", 600, []), ("intEnv", 1200, [0]),
                                                   ("finalEnv", 1200, [0, 1])])
    out = tmp_path / "r"
    args = ["--curriculum", cur, "--out", str(out), "--quiet", "--profile", "paper", "--num-envs", "20",
            "--frames-per-batch", "600", "--minibatch", "300", "--epochs", "2", "--checkpoint-every", "600"]
    proc = subprocess.Popen([sys.executable, "-m", "safenav_recipes.train", *args],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    metrics = out / "metrics.csv"
    deadline = time.monotonic() + 60
    while proc.poll() is None and time.monotonic() < deadline:
        if metrics.exists() and len(metrics.read_text().splitlines()) >= 3:  # two updates done
            break
        time.sleep(0.01)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    from safenav_recipes.train import main as train_main

    assert train_main([*args, "--resume"]) == 0
    assert not list((out / "checkpoints").glob(".*.tmp"))  # a write cut by the kill leaves nothing behind
    a, b = tol_run / "checkpoints" / "last.pt", out / "checkpoints" / "last.pt"
    assert same(weights(a), weights(b)) and same(weights(a, "critic"), weights(b, "critic"))


def test_resume_refuses_other_config_and_damaged_checkpoint(tmp_path, tol_run):
    cur = write_curriculum(tmp_path / "tol.toml", [("baseEnv", 600, []), ("intEnv", 1200, [0]),
                                                   ("finalEnv", 1200, [0, 1])])
    cfg = TrainConfig(method=cur, out=str(tmp_path / "r"), **TINY)
    train(cfg, quiet=True, stop_after=600)
    last = tmp_path / "r" / "checkpoints" / "last.pt"
    before = last.read_bytes()
    with pytest.raises(CheckpointError, match=r"different configuration \(lr: checkpoint 0.0003 vs now 0.001\)"):
        train(replace(cfg, lr=1e-3), quiet=True, resume=True)
    with pytest.raises(CheckpointError, match="already holds a run"):
        train(cfg, quiet=True)
    assert last.read_bytes() == before
    last.write_bytes(before[: len(before) // 2])
    with pytest.raises(CheckpointError, match="not a readable checkpoint"):
        train(cfg, quiet=True, resume=True)


def test_nan_loss_stops_and_keeps_checkpoints(tmp_path):
    cur = write_curriculum(tmp_path / "c.toml", [("baseEnv", 1200, [])])
    cfg = TrainConfig(method=cur, out=str(tmp_path / "r"), **TINY)
    train(cfg, quiet=True, stop_after=600)
    last = tmp_path / "r" / "checkpoints" / "last.pt"
    data = torch.load(last, weights_only=True)  # a new checkpoint needs no allowlist
    data["critic"]["0.weight"][0, 0] = float("nan")  # a diverged critic: its loss is NaN
    torch.save(data, last)
    before = last.read_bytes()
    with pytest.raises(TrainingError, match=r"step 600, stage 0 \(baseEnv\): non-finite loss \(.*loss_critic"):
        train(cfg, quiet=True, resume=True)
    assert last.read_bytes() == before


# -- learning --------------------------------------------------------------------

def test_quick_baseenv_run_improves_policy(tmp_path):
    """Seeded: 30k steps on baseEnv raise the mean reward per step of a fixed rollout well above the untrained start."""
    cur = write_curriculum(tmp_path / "c.toml", [("baseEnv", 30_000, [])])
    cfg = TrainConfig(method=cur, out=str(tmp_path / "r"), profile="paper", num_envs=30, frames_per_batch=3000,
                      minibatch=750, epochs=10, checkpoint_every=30_000)
    train(cfg, quiet=True)
    from safenav_recipes.checkpoint import build_actor

    data = load_checkpoint(tmp_path / "r" / "checkpoints" / "last.pt")
    torch.manual_seed(cfg.seed)  # the untrained start is the seed's initialisation
    untrained = build_actor(data["meta"])
    trained = build_actor(data["meta"])
    trained.load_state_dict(data["actor"])
    before = rollout_return(untrained, "baseEnv", "paper")
    after = rollout_return(trained, "baseEnv", "paper")
    assert after > before + 0.2, (before, after)  # measured: -0.02 -> 0.32 (max is about 2)


# -- export and command line -----------------------------------------------------

def test_export_onnx_matches_torch(tmp_path, tol_run):
    from safenav_artifact.cli import main

    out = tmp_path / "actor.onnx"
    assert main(["export-onnx", str(tol_run / "checkpoints" / "best-1.pt"), str(out)]) == 0
    import numpy as np
    import onnxruntime as ort

    from safenav_recipes.checkpoint import load_actor

    actor, _ = load_actor(tol_run / "checkpoints" / "best-1.pt")
    x = torch.rand(64, 53)
    got = ort.InferenceSession(str(out)).run(["logits"], {"observation": x.numpy()})[0]
    assert np.max(np.abs(got - actor(x).detach().numpy())) < 1e-5
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"not a checkpoint")
    assert main(["export-onnx", str(bad), str(tmp_path / "x.onnx")]) == 2
    assert not (tmp_path / "x.onnx").exists()


def test_cli_train(tmp_path, capsys):
    from safenav_artifact.cli import main

    cur = write_curriculum(tmp_path / "c.toml", [("baseEnv", 600, [])])
    common = ["--profile", "paper", "--num-envs", "20", "--frames-per-batch", "600", "--minibatch", "300",
              "--epochs", "1", "--checkpoint-every", "600", "--quiet"]
    assert main(["train", "--curriculum", cur, "--out", str(tmp_path / "r"), *common]) == 0
    assert (tmp_path / "r" / "done.json").exists() and (tmp_path / "r" / "config.json").exists()
    assert main(["train", "--method", "e3e", "--out", str(tmp_path / "x"), *common]) == 2
    assert "unknown method 'e3e'" in capsys.readouterr().err


def test_wandb_used_when_importable_offline_by_default(tmp_path, monkeypatch):
    """With a (stub) wandb importable and WANDB_MODE unset: offline, grouped by method, one log per update."""
    import sys
    import types

    calls: dict = {"log": []}

    class Run:
        config = types.SimpleNamespace(update=lambda *a, **k: None)

        def log(self, row, step):
            calls["log"].append(step)

        def finish(self):
            calls["finished"] = True

    stub = types.ModuleType("wandb")
    stub.Settings = lambda **k: k
    stub.init = lambda **k: calls.update(init=k) or Run()
    monkeypatch.setitem(sys.modules, "wandb", stub)
    monkeypatch.delenv("WANDB_MODE")
    cur = write_curriculum(tmp_path / "my curriculum.toml", [("baseEnv", 1200, [])])
    train(TrainConfig(method=cur, out=str(tmp_path / "r"), **TINY), quiet=True)
    init = calls["init"]
    assert init["mode"] == "offline" and init["group"] == "test" and init["config"]["seed"] == 0
    assert calls["log"] == [600, 1200] and calls["finished"]
