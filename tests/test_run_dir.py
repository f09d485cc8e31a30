"""RunDir: the best-k rule, the clean-up after a kill and the stale-config check, on real files."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch

from safenav.preset import PAPER
from safenav_recipes.checkpoint import load_checkpoint
from safenav_recipes.policy import mlp
from safenav_recipes.run_dir import N_BEST, RunDir
from safenav_recipes.run_lock import FolderBusy


def _payload(step: int) -> dict:
    """A real checkpoint's contents: untrained networks, and the step in the meta to tell files apart."""
    torch.manual_seed(step)
    net = mlp(PAPER.sensor.obs_size, PAPER.hidden_layers, PAPER.n_actions)
    return {"meta": {"preset": PAPER.name, "obs_size": PAPER.sensor.obs_size, "n_actions": PAPER.n_actions,
                     "hidden": list(PAPER.hidden_layers), "step": step}, "actor": net, "critic": None}


def test_keep_best_keeps_the_top_k_earlier_wins_ties(tmp_path):
    run = RunDir(tmp_path / "r")
    best: list[dict] = []
    # step -> rolling success; 600 and 1200 tie at the bottom, 4200 ties 600 and must not replace it
    successes = {600: 0.1, 1200: 0.1, 1800: 0.5, 2400: 0.3, 3000: 0.4, 3600: 0.2, 4200: 0.1, 4800: 0.6}
    for step, s in successes.items():
        best = run.keep_best(best, step, s, _payload(step))
    assert [b["step"] for b in best] == [4800, 1800, 3000, 2400, 3600]
    assert json.loads(run.best_index.read_text()) == best
    files = run.best()
    assert len(files) == N_BEST and len(set(files)) == N_BEST
    # every file on disk holds the checkpoint best.json names for it
    assert [load_checkpoint(f)["meta"]["step"] for f in files] == [b["step"] for b in best]
    assert run.best(2) == files[:2]
    assert sorted(p.name for p in run.checkpoints.glob("best-*.pt")) == [f"best-{k}.pt" for k in range(1, 6)]


def test_best_of_a_run_that_kept_none_is_refused(tmp_path):
    run = RunDir(tmp_path / "r")
    run.checkpoints.mkdir(parents=True)
    run.best_index.write_text("[]\n")
    with pytest.raises(RuntimeError, match="kept no best checkpoints"):
        run.best()


def test_clean_after_kill_drops_newer_best_files_and_temp_files(tmp_path):
    run = RunDir(tmp_path / "r")
    best: list[dict] = []
    for step, s in ((600, 0.1), (1200, 0.2)):
        best = run.keep_best(best, step, s, _payload(step))
    at_checkpoint = list(best)
    best = run.keep_best(best, 1800, 0.3, _payload(1800))  # written after the checkpoint, then killed
    (run.checkpoints / ".last.pt.abc.tmp").write_bytes(b"half")
    run.clean_after_kill(at_checkpoint)
    assert json.loads(run.best_index.read_text()) == at_checkpoint
    assert sorted(p.name for p in run.checkpoints.iterdir()) == ["best-1.pt", "best-2.pt", "best.json"]


def test_discard_if_stale(tmp_path):
    run = RunDir(tmp_path / "r")
    assert not run.discard_if_stale("abc")  # nothing there yet
    run.write_config({"config_hash": "abc"})
    (run.checkpoints).mkdir()
    (run.last).write_bytes(b"x")
    assert not run.discard_if_stale("abc") and run.last.exists()
    assert run.discard_if_stale("def") and not run.path.exists()
    run.write_config({"seed": 0})  # a config.json of no known hash is another configuration too
    assert run.discard_if_stale("abc") and not run.path.exists()


def test_lock_refuses_a_second_writer(tmp_path):
    with RunDir(tmp_path / "r").lock() as run, pytest.raises(FolderBusy), RunDir(run.path).lock():
        pass


def test_layout(tmp_path):
    run = RunDir(Path("runs") / "tol-s0")
    assert (run.config, run.metrics, run.done) == tuple(Path("runs/tol-s0", f)
                                                       for f in ("config.json", "metrics.csv", "done.json"))
    assert run.last == Path("runs/tol-s0/checkpoints/last.pt")
    assert run.stage(2, "rooms/finalEnv.toml") == Path("runs/tol-s0/checkpoints/stage-2-finalEnv.pt")
    assert run.checkpoint("best-1") == Path("runs/tol-s0/checkpoints/best-1.pt")


def test_a_run_is_keyed_by_what_its_files_hold_not_where_they_are(tmp_path):
    """A study's curriculum, room and robot files: the same content elsewhere is the same run; an edit of
    the room or the robot is another run (so a pipeline never resumes a run made with the old file)."""
    import shutil
    from dataclasses import replace

    from safenav_recipes.curriculum import load_curriculum
    from safenav_recipes.run_dir import config_hash
    from safenav_recipes.train_config import TrainConfig

    root = Path(__file__).resolve().parents[1]

    def study(where: Path) -> TrainConfig:
        (where / "rooms").mkdir(parents=True)
        shutil.copy(root / "envs" / "rooms" / "baseEnv.toml", where / "rooms" / "mine.toml")
        (where / "mine.toml").write_text('name = "mine"\n[[stages]]\nroom = "rooms/mine.toml"\nsteps = 6000\n'
                                         'freeze = []\n')
        shutil.copytree(root / "envs" / "robots" / "compact_base", where / "robot")
        return replace(TrainConfig(), method=str(where / "mine.toml"), robot=str(where / "robot"))

    def key(cfg: TrainConfig) -> str:
        return config_hash(cfg, load_curriculum(cfg.method, profile="paper", frames_per_batch=cfg.frames_per_batch,
                                                n_hidden=2))

    a, b = study(tmp_path / "a"), study(tmp_path / "b")
    assert key(a) == key(b)
    room = tmp_path / "b" / "rooms" / "mine.toml"
    room.write_text(room.read_text().replace("height = 5.0", "height = 4.0", 1))
    assert key(a) != key(b)
    shutil.copy(tmp_path / "a" / "rooms" / "mine.toml", room)
    assert key(a) == key(b)
    spec = tmp_path / "b" / "robot" / "robot.toml"
    spec.write_text(spec.read_text().replace("height = 0.35", "height = 0.30"))
    assert key(a) != key(b)
    assert key(replace(a, robot=None)) != key(a)
