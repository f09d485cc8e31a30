"""Resume is bit-exact at every checkpoint: a quick ToL run stopped and resumed at each of its
checkpoints, a real SIGKILL of `artifact train`, an older-format checkpoint, and the world's own state."""

from __future__ import annotations

import csv
import os
import shutil
import signal
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch

os.environ["WANDB_MODE"] = "disabled"

from safenav.preset import get_preset  # noqa: E402
from safenav.room import get_room  # noqa: E402
from safenav.world import STATE_ARRAYS, NavWorld  # noqa: E402
from safenav_recipes.checkpoint import CheckpointError, load_checkpoint  # noqa: E402
from safenav_recipes.train import TrainConfig, train  # noqa: E402

# The quick ToL run (stages of 12k, 18k and 30k steps) with a checkpoint after every 6000-step batch:
# checkpoints at 6k..54k, stage ends at 12k and 30k, mid-stage ones right after a stage start (18k).
QUICK_TOL = dict(method="tol", seed=1, profile="quick", checkpoint_every=6000)
CHECKPOINTS = range(6000, 60_000, 6000)
TIMING = ("steps_per_s", "collect_s", "update_s")
ARTIFACT = str(Path(sys.executable).parent / "artifact")


def rows(run: Path) -> list[dict]:
    """metrics.csv without its timing columns."""
    with open(run / "metrics.csv", newline="") as f:
        return [{k: v for k, v in r.items() if k not in TIMING} for r in csv.DictReader(f)]


def assert_same_run(ref: Path, run: Path) -> None:
    """Same weights, optimizer, RNG and episodes, same metrics rows, same best list, byte for byte."""
    a, b = load_checkpoint(ref / "checkpoints" / "last.pt"), load_checkpoint(run / "checkpoints" / "last.pt")
    for net in ("actor", "critic"):
        for k in a[net]:
            assert torch.equal(a[net][k], b[net][k]), (net, k, float((a[net][k] - b[net][k]).abs().max()))
    assert rows(ref) == rows(run)
    files = sorted(p.name for p in (ref / "checkpoints").iterdir())
    assert files == sorted(p.name for p in (run / "checkpoints").iterdir())
    for name in files:  # last.pt and stage files hold the optimizer, both RNGs and the in-flight episodes too
        a, b = ref / "checkpoints" / name, run / "checkpoints" / name
        if name.startswith("best"):
            assert a.read_bytes() == b.read_bytes(), name
        else:  # same content bit for bit; the pickle's memo may share strings differently after a resume
            ca, cb = load_checkpoint(a), load_checkpoint(b)
            for c in (ca, cb):  # the run folders differ, by design (the rule's file names none)
                c.get("config", {}).pop("out", None)
            assert first_difference(ca, cb) is None, f"{name}: {first_difference(ca, cb)}"


def first_difference(a, b, at: str = "") -> str | None:
    """Where two loaded checkpoints differ (tensors bit for bit, NaN included, same dtype and layout)."""
    if isinstance(a, dict):
        if type(a) is not type(b) or a.keys() != b.keys():
            return f"{at}: keys"
        return next((d for k in a if (d := first_difference(a[k], b[k], f"{at}/{k}"))), None)
    if isinstance(a, (list, tuple)):
        if type(a) is not type(b) or len(a) != len(b):
            return f"{at}: length"
        return next((d for i, (x, y) in enumerate(zip(a, b, strict=True)) if (d := first_difference(x, y, f"{at}[{i}]"))),
                    None)
    if isinstance(a, torch.Tensor):
        same = (isinstance(b, torch.Tensor) and a.dtype == b.dtype and a.shape == b.shape and a.stride() == b.stride()
                and a.numpy().tobytes() == b.numpy().tobytes())
        return None if same else f"{at}: tensor"
    return None if a == b or (a != a and b != b) else f"{at}: {a!r} != {b!r}"


@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> Path:
    """One uninterrupted quick ToL run, shared by the tests below."""
    out = tmp_path_factory.mktemp("ref") / "run"
    train(TrainConfig(out=str(out), **QUICK_TOL), quiet=True)
    return out


def test_resume_at_every_checkpoint_is_bit_exact(tmp_path, reference):
    """Stopped at each of the nine checkpoints in turn and resumed from it: the same run as no stop."""
    cfg = TrainConfig(out=str(tmp_path / "run"), **QUICK_TOL)
    for k, step in enumerate(CHECKPOINTS):
        assert train(cfg, quiet=True, resume=k > 0, stop_after=step) == {"stopped_at": step}
        assert load_checkpoint(tmp_path / "run" / "checkpoints" / "last.pt")["step"] == step
        assert rows(tmp_path / "run") == rows(reference)[: k + 1]
    train(cfg, quiet=True, resume=True)
    assert_same_run(reference, tmp_path / "run")


def test_sigkill_after_first_checkpoint_then_resume(tmp_path, reference):
    """A real `artifact train` killed with SIGKILL once its first checkpoint exists, then `--resume`."""
    out = tmp_path / "run"
    args = [ARTIFACT, "train", "--method", "tol", "--seed", "1", "--profile", "quick",
            "--checkpoint-every", "6000", "--out", str(out), "--quiet"]
    proc = subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    last = out / "checkpoints" / "last.pt"
    deadline = time.monotonic() + 300
    while not last.exists() and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.005)
    assert proc.poll() is None, "the run ended before it could be killed"
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert not (out / "done.json").exists()
    killed_at = load_checkpoint(last)["step"]
    assert killed_at < 60_000
    done = subprocess.run([*args, "--resume"], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    assert not list((out / "checkpoints").glob(".*.tmp"))
    assert_same_run(reference, out)


def test_uninterrupted_run_does_not_depend_on_checkpoint_every(tmp_path, reference):
    """Taking a checkpoint leaves the run alone: checkpoints every 6000 steps or only at stage ends
    (60000) give the same weights, metrics rows and best networks, bit for bit."""
    out = tmp_path / "run"
    train(TrainConfig(out=str(out), **{**QUICK_TOL, "checkpoint_every": 60_000}), quiet=True)
    a, b = (load_checkpoint(r / "checkpoints" / "last.pt") for r in (reference, out))
    for net in ("actor", "critic"):
        assert a[net].keys() == b[net].keys()
        for k in a[net]:
            assert torch.equal(a[net][k], b[net][k]), (net, k, float((a[net][k] - b[net][k]).abs().max()))
    assert rows(reference) == rows(out)
    best = sorted(p.name for p in (reference / "checkpoints").glob("best-*.pt"))
    assert best and best == sorted(p.name for p in (out / "checkpoints").glob("best-*.pt"))
    for f in best:  # the same networks; the config hash in their meta covers checkpoint_every, by design
        ca, cb = (load_checkpoint(r / "checkpoints" / f) for r in (reference, out))
        assert ca["meta"].pop("config_hash") != cb["meta"].pop("config_hash")
        assert first_difference(ca, cb) is None, f"{f}: {first_difference(ca, cb)}"


# -- the world's state and older checkpoints ---------------------------------------

def _world(n: int = 8) -> NavWorld:
    return NavWorld([get_room("intEnv")] * n, get_preset("paper"), shortest_paths=False)


def _drive(world: NavWorld, steps: int, rng: np.random.Generator, reset_rngs: list) -> None:
    for _ in range(steps):
        world.step(rng.integers(0, world.preset.n_actions, world.n))
        done = np.flatnonzero(world.needs_reset)
        if len(done):
            world.reset_slots(done, [reset_rngs[k] for k in done])
            world.observe(done)


def test_world_state_dict_restores_a_world_bit_for_bit():
    """A fresh world loaded with a running world's state steps exactly as the running one (which reloads it).

    At eight save points of 30 robots; without the running world's reload, PhysX's drifting link
    poses make some robot part from its copy at one save point or another.
    """
    n = 30
    rngs = [np.random.default_rng([3, k]) for k in range(n)]
    actions = np.random.default_rng(0)
    a = _world(n)
    a.reset_slots(np.arange(n), rngs)
    a.observe()
    for _ in range(8):
        _drive(a, 40, actions, rngs)
        state = a.state_dict()
        assert set(state) == {*STATE_ARRAYS, "qpos", "qvel", "drive"}
        assert all(isinstance(v, torch.Tensor) for v in state.values())
        a.load_state_dict(state)
        b = _world(n)
        b.load_state_dict(state)
        assert all(np.array_equal(getattr(a, k), getattr(b, k), equal_nan=True) for k in STATE_ARRAYS)
        for _ in range(3):
            act = actions.integers(0, a.preset.n_actions, n)
            ra, rb = a.step(act), b.step(act)
            assert np.array_equal(ra.obs, rb.obs) and np.array_equal(ra.reward, rb.reward)
            assert np.array_equal(a.pose, b.pose) and np.array_equal(a.needs_reset, b.needs_reset)
            done = np.flatnonzero(a.needs_reset)
            a.reset_slots(done, [rngs[k] for k in done])
            a.observe(done)
    assert state["qpos"].dtype == torch.float32 and state["pose"].dtype == torch.float64
    with pytest.raises(ValueError, match="'pose' has shape"):
        _world(4).load_state_dict(state)
    with pytest.raises(ValueError, match=r"lacks \['obs'\]"):
        b.load_state_dict({k: v for k, v in state.items() if k != "obs"})


def _as_legacy(path: Path) -> None:
    """Rewrite a checkpoint in the older layout: episode arrays and statistics as numpy, robots as a list."""
    data = torch.load(path, weights_only=True)
    world = {k: v.numpy() for k, v in data["episodes"]["world"].items()}
    data["episodes"] = {
        "arrays": {k: world[k] for k in STATE_ARRAYS if k not in ("parked", "obs")},
        "robots": [{"qpos": world["qpos"][k], "qvel": world["qvel"][k], "drive": world["drive"][k].astype(np.float64)}
                   for k in range(len(world["pose"]))],
        "rng": data["episodes"]["rng"],
    }
    data["stats"] = {"running": data["stats"]["running"].numpy(), "window": data["stats"]["window"],
                     "totals": data["stats"]["totals"].numpy()}
    with open(path, "wb") as f:
        torch.save(data, f)


def test_older_checkpoint_resumes_like_a_new_one(tmp_path):
    """A mid-stage checkpoint in the older numpy layout resumes (through the safe loader) to the same run."""
    cur = tmp_path / "c.toml"
    cur.write_text('name = "c"\n[[stages]]\nroom = "intEnv"\nsteps = 1800\nfreeze = []\n')
    cfg = TrainConfig(method=str(cur), profile="paper", num_envs=20, frames_per_batch=600, minibatch=300,
                      epochs=1, checkpoint_every=600, out=str(tmp_path / "new"))
    train(cfg, quiet=True, stop_after=600)
    # Plain data that loads safely but does not fit: refused before any step, naming the file.
    last = tmp_path / "new" / "checkpoints" / "last.pt"
    good = torch.load(last, weights_only=True)
    bad_world = {**good, "episodes": {**good["episodes"], "world": {
        **good["episodes"]["world"], "pose": good["episodes"]["world"]["pose"][:5]}}}
    log = good["episodes"]["actions"].clone()
    assert log.dtype == torch.uint8 and log.shape == (600 // 20, 20)
    log[3, 7] = (log[3, 7] + 1) % get_preset("paper").n_actions  # another action than the run took
    bad_log = {**good, "episodes": {**good["episodes"], "actions": log}}
    for bad, match in ((bad_world, "episodes do not fit this run.*5 env slots, this run has 20"),
                       ({**good, "torch_rng": "seed"}, "wrong type"),
                       (bad_log, "replaying its 30 action steps does not reproduce world state 'pose'")):
        shutil.copytree(tmp_path / "new", tmp_path / "bad", dirs_exist_ok=True)
        with open(tmp_path / "bad" / "checkpoints" / "last.pt", "wb") as f:
            torch.save(bad, f)
        with pytest.raises(CheckpointError, match=f"last.pt: .*{match}"):
            train(replace(cfg, out=str(tmp_path / "bad")), quiet=True, resume=True)
    shutil.copytree(tmp_path / "new", tmp_path / "old")
    _as_legacy(tmp_path / "old" / "checkpoints" / "last.pt")
    with pytest.raises(Exception, match="Unsupported global"):  # the old layout really holds numpy
        torch.load(tmp_path / "old" / "checkpoints" / "last.pt", weights_only=True)
    train(cfg, quiet=True, resume=True)
    train(replace(cfg, out=str(tmp_path / "old")), quiet=True, resume=True)
    a, b = (load_checkpoint(tmp_path / r / "checkpoints" / "last.pt") for r in ("new", "old"))
    assert all(torch.equal(a["actor"][k], b["actor"][k]) for k in a["actor"])
    assert rows(tmp_path / "new") == rows(tmp_path / "old")
