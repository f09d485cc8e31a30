"""wandb: offline runs on disk by default, holding what was logged; nothing when disabled."""

from __future__ import annotations

from pathlib import Path

from safenav_artifact.tracking import log_step_summary, offline_runs, read_offline_run, sync_hint


def _read_when_flushed(run_dir: Path, timeout: float = 20.0) -> dict:
    """wandb's service process may still be writing the run file when finish() returns: read until the run's
    header and exit records are in (or the timeout passes)."""
    import time

    end = time.monotonic() + timeout
    while True:
        run = read_offline_run(run_dir)
        if run["group"] is not None and run["exited"] or time.monotonic() > end:
            return run
        time.sleep(0.2)


def _machine_paths(run_dir: Path, root: Path) -> list[str]:
    """The run's files that name `root` absolutely, and its links (wandb links its cache)."""
    return [str(p) for p in run_dir.rglob("*") if p.is_symlink()
            or p.is_file() and str(root.resolve()).encode() in p.read_bytes()]


def test_a_step_summary_is_an_offline_run_holding_its_keys(tmp_path, monkeypatch):
    monkeypatch.delenv("WANDB_MODE", raising=False)  # the default is offline
    monkeypatch.delenv("WANDB_DISABLED", raising=False)
    assert log_step_summary(tmp_path, "evaluate", "tol", 1, {"episodes": 10}, {"envTest1/collision_rate": 0.1},
                            group="quick/tol")
    runs = offline_runs(tmp_path)
    assert len(runs) == 1
    run = _read_when_flushed(runs[0])
    assert run["group"] == "quick/tol" and run["job_type"] == "evaluate"
    assert run["config"]["episodes"] == 10 and run["config"]["method"] == "tol"
    assert run["summary"]["envTest1/collision_rate"] == 0.1
    assert "wandb sync" in sync_hint(tmp_path)
    assert _machine_paths(runs[0], tmp_path) == []


def test_a_training_run_logs_every_update_offline(tmp_path, monkeypatch):
    monkeypatch.setenv("WANDB_MODE", "offline")
    monkeypatch.delenv("WANDB_DISABLED", raising=False)
    from safenav_recipes.train import TrainConfig, train

    cur = tmp_path / "c.toml"
    cur.write_text('name = "tiny"\n[[stages]]\nroom = "baseEnv"\nsteps = 1200\nfreeze = []\n')
    out = tmp_path / "run"
    train(TrainConfig(method=str(cur), profile="paper", num_envs=20, frames_per_batch=600, minibatch=300,
                      epochs=1, checkpoint_every=600, out=str(out)), quiet=True)
    runs = offline_runs(out)
    assert len(runs) == 1
    run = _read_when_flushed(runs[0])
    assert run["job_type"] == "train" and run["config"]["seed"] == 0
    assert run["config"]["curriculum"]["name"] == "tiny"
    steps = [h["step"] for h in run["history"] if "step" in h]
    assert steps == [600, 1200]  # one point per PPO update
    for key in ("rolling_success", "loss_objective", "loss_critic", "kl", "steps_per_s"):
        assert all(key in h for h in run["history"] if "step" in h), key
    assert _machine_paths(runs[0], tmp_path) == []


def test_disabled_wandb_logs_nothing(tmp_path, monkeypatch):
    monkeypatch.setenv("WANDB_MODE", "disabled")
    assert not log_step_summary(tmp_path, "verify", "e2e", 0, {}, {"Theta0/violation_rate": 0.5})
    assert not (tmp_path / "wandb-runs").exists()
    assert sync_hint(Path(tmp_path)) is None


def test_pipeline_runs_are_grouped_by_profile_and_method(tmp_path):
    import json

    from safenav_artifact.tracking import pipeline_group

    (tmp_path / "manifest.json").write_text(json.dumps({"profile": {"name": "released"}}))
    assert pipeline_group(tmp_path, "tol") == "released/tol"
    assert pipeline_group(tmp_path / "elsewhere", "e2e") == "elsewhere/e2e"  # no manifest: the folder's name
