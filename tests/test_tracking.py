"""wandb logging of evaluation and verification steps: offline runs on disk, nothing when disabled."""

import pytest

from safenav_artifact.tracking import log_step_summary


def test_an_offline_wandb_run_is_written_per_step(tmp_path, monkeypatch):
    pytest.importorskip("wandb")
    monkeypatch.setenv("WANDB_MODE", "offline")
    monkeypatch.delenv("WANDB_DISABLED", raising=False)
    assert log_step_summary(tmp_path, "evaluate", "tol", 1, {"episodes": 10}, {"envTest1/collision_rate": 0.1})
    runs = list((tmp_path / "wandb-runs" / "wandb").glob("offline-run-*"))
    assert len(runs) == 1 and any(runs[0].rglob("*.wandb"))


def test_disabled_wandb_logs_nothing(tmp_path, monkeypatch):
    monkeypatch.setenv("WANDB_MODE", "disabled")
    assert not log_step_summary(tmp_path, "verify", "e2e", 0, {}, {"Theta0/violation_rate": 0.5})
    assert not (tmp_path / "wandb-runs").exists()
