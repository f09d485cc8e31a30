"""A third learner is one class and one registry entry: trained through `artifact train`, resumed, and the
same networks as the learner it wraps. Real rooms, real TorchRL; nothing is mocked."""

from __future__ import annotations

import json
import os
from collections import Counter
from dataclasses import replace
from pathlib import Path
from typing import Any

import pytest
import torch

os.environ["WANDB_MODE"] = "disabled"

from safenav_recipes import learner as L  # noqa: E402
from safenav_recipes.checkpoint import load_checkpoint  # noqa: E402
from safenav_recipes.curriculum import load_curriculum  # noqa: E402
from safenav_recipes.learner_torchrl import TorchRLPPO  # noqa: E402
from safenav_recipes.run_dir import config_hash  # noqa: E402
from safenav_recipes.train import ConfigError, TrainConfig, train  # noqa: E402

CALLS: Counter = Counter()
"""How often each `CountingPPO` method ran (reset by the fixture)."""


class CountingPPO:
    """A learner that hands every call on to the TorchRL learner and counts it: the protocol between them."""

    def __init__(self, cfg: TrainConfig, plan: L.StagePlan, actor_net: torch.nn.Sequential,
                 critic_net: torch.nn.Sequential, previous: L.Learner | None = None) -> None:
        CALLS["made"] += 1
        CALLS[f"made for {plan.room}"] += 1
        inner_previous = None if previous is None else previous.inner
        self.inner = TorchRLPPO(cfg, plan, actor_net, critic_net, inner_previous)

    @property
    def optim(self) -> torch.optim.Optimizer:
        return self.inner.optim

    def load_state(self, state: dict[str, Any]) -> None:
        CALLS["load_state"] += 1
        self.inner.load_state(state)

    def collect(self) -> L.Batch:
        CALLS["collect"] += 1
        return self.inner.collect()

    def update(self, batch: L.Batch) -> dict[str, float]:
        CALLS["update"] += 1
        return self.inner.update(batch)

    def state(self) -> dict[str, Any]:
        CALLS["state"] += 1
        return self.inner.state()

    def close(self) -> None:
        CALLS["close"] += 1
        self.inner.close()


CURRICULUM = ('name = "two-rooms"\n[[stages]]\nroom = "baseEnv"\nsteps = 1200\nfreeze = []\n'
              '[[stages]]\nroom = "intEnv"\nsteps = 600\nfreeze = [0]\n')
# 20 rooms x 30 steps a batch, two minibatches, two epochs; a checkpoint after every batch.
TINY = dict(profile="paper", num_envs=20, frames_per_batch=600, minibatch=300, epochs=2, checkpoint_every=600)
FLAGS = ["--profile", "paper", "--num-envs", "20", "--frames-per-batch", "600", "--minibatch", "300",
         "--epochs", "2", "--checkpoint-every", "600", "--quiet"]


@pytest.fixture
def counting(monkeypatch, tmp_path) -> Path:
    """"counting" registered as an engine (for this test only); the curriculum file it trains."""
    monkeypatch.setitem(L.ENGINES, "counting", f"{__name__}:CountingPPO")
    CALLS.clear()
    cur = tmp_path / "two-rooms.toml"
    cur.write_text(CURRICULUM)
    return cur


def _weights(run: Path) -> dict[str, torch.Tensor]:
    data = load_checkpoint(run / "checkpoints" / "last.pt")
    return {f"{net}.{k}": v for net in ("actor", "critic") for k, v in data[net].items()}


def test_a_registered_learner_trains_a_curriculum_through_the_command_line(counting, tmp_path, capsys):
    from safenav_artifact.cli import main

    out = tmp_path / "run"
    args = ["train", "--curriculum", str(counting), "--engine", "counting", "--out", str(out), *FLAGS]
    assert main(args) == 0
    capsys.readouterr()
    # One learner per stage; every batch collected and updated by it; a checkpoint after each of 3 batches.
    assert CALLS == {"made": 2, "made for baseEnv": 1, "made for intEnv": 1, "collect": 3, "update": 3,
                     "state": 3, "close": 2}
    files = {p.name for p in (out / "checkpoints").iterdir()}
    assert {"last.pt", "stage-0-baseEnv.pt", "stage-1-intEnv.pt", "best.json", "best-1.pt"} <= files
    config = json.loads((out / "config.json").read_text())
    cfg = replace(TrainConfig(method=str(counting), engine="counting", **TINY), out=str(out))
    assert config["engine"] == "counting"
    assert config["config_hash"] == config_hash(cfg, load_curriculum(str(counting), profile="paper",
                                                                      frames_per_batch=600, n_hidden=3))
    assert len((out / "metrics.csv").read_text().splitlines()) == 1 + 3
    done = json.loads((out / "done.json").read_text())
    assert done["steps"] == 1800 and done["config_hash"] == config["config_hash"]
    last = load_checkpoint(out / "checkpoints" / "last.pt")
    assert last["step"] == 1800 and {"optimizer", "torch_rng", "episodes"} <= set(last)
    assert len(last["episodes"]["actions"]) == 0  # a stage's end: no run resumes into it

    # The engine is part of the run: the same settings with the TorchRL learner are another run (another
    # hash), trained to the same networks, since the counting learner only passes the calls on.
    plain = train(replace(cfg, engine="torchrl", out=str(tmp_path / "plain")), quiet=True)
    assert plain["config_hash"] != config["config_hash"]
    a, b = _weights(out), _weights(tmp_path / "plain")
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)


def test_a_registered_learner_resumes_through_its_load_state(counting, tmp_path):
    cfg = TrainConfig(method=str(counting), engine="counting", out=str(tmp_path / "cut"), **TINY)
    assert train(cfg, quiet=True, stop_after=600) == {"stopped_at": 600}  # inside baseEnv
    CALLS.clear()
    train(cfg, quiet=True, resume=True)
    assert CALLS["load_state"] == 1 and CALLS["made"] == 2 and CALLS["collect"] == 2
    train(replace(cfg, out=str(tmp_path / "whole")), quiet=True)
    a, b = _weights(tmp_path / "cut"), _weights(tmp_path / "whole")
    assert all(torch.equal(a[k], b[k]) for k in a)


def test_an_engine_needs_a_registered_learner(counting):
    assert TrainConfig(engine="counting").engine == "counting"
    known = r"\['torchrl', 'direct', 'counting'\]"
    with pytest.raises(ConfigError, match=rf"engine must be one of {known}, got 'nope'"):
        TrainConfig(engine="nope")
    assert L.learner_class("counting") is CountingPPO
    with pytest.raises(KeyError, match="no learner is registered for engine 'nope'"):
        L.learner_class("nope")
