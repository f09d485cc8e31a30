"""The evaluation's per-phase profile (`artifact bench evaluate --phases`) and the bench's projection."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import sapien
import torch

from safenav.preset import PAPER
from safenav.room import get_room
from safenav.world import NavWorld
from safenav_artifact.benchmarks import evaluate as bench
from safenav_artifact.benchmarks.phases import Clock
from safenav_recipes.checkpoint import save_checkpoint
from safenav_recipes.evaluation import rollout as rollout_fn
from safenav_recipes.evaluation.policies import check_policy, load_policy
from safenav_recipes.policy import mlp

ROOT = Path(__file__).resolve().parents[1]
CLI = "import sys; from safenav_artifact.cli import main; sys.exit(main())"


def test_phases_subprocess_reports_every_phase_adding_up_to_the_total():
    proc = subprocess.run([sys.executable, "-c", CLI, "bench", "evaluate", "--phases", "--json", "--episodes", "24",
                           "--num-envs", "8", "--seeds", "0"], capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert proc.returncode == 0, proc.stderr[-2000:]
    doc = json.loads(proc.stdout)
    want = {p for f in bench.PHASES.values() for p in f.values() if p != bench.SETUP_PHASE} | {bench.POLICY_PHASE, bench.REST_PHASE}
    # Every phase ran (a tail with parked slots included: 24 episodes in 8 slots).
    assert set(doc["per_1000_steps"]) == want and set(doc["per_episode"]) == want
    assert doc["episodes"] == 24 and doc["env_steps"] > 0 and doc["slots"] == 8
    for unit in ("per_1000_steps", "per_episode"):
        for row in doc[unit].values():
            assert row["wall_ms"] >= 0 and row["cpu_ms"] >= 0
    # Each phase counts its own time only, so the phases and the set-up add up to the run's total.
    assert doc["phases_wall_ms"] == pytest.approx(doc["total_wall_ms"], rel=0.03)
    assert doc["phases_cpu_ms"] == pytest.approx(doc["total_cpu_ms"], rel=0.03)
    per_k = sum(r["wall_ms"] for r in doc["per_1000_steps"].values()) * doc["env_steps"] / 1000
    assert per_k + doc["setup"]["wall_ms"] == pytest.approx(doc["total_wall_ms"], rel=0.03)
    assert 0 < doc["steady_world_steps"] < doc["world_steps"] and doc["steady_s"] > 0 and doc["tail_s"] > 0


@pytest.mark.parametrize("greedy", [False, True])
def test_profiled_rollout_gives_the_same_episodes_and_unwraps(tmp_path, greedy):
    torch.manual_seed(5)
    path = tmp_path / "a.pt"
    save_checkpoint(path, actor=mlp(PAPER.sensor.obs_size, PAPER.hidden_layers, PAPER.n_actions), critic=None,
                    meta={"preset": "paper", "obs_size": PAPER.sensor.obs_size, "n_actions": PAPER.n_actions,
                          "hidden": list(PAPER.hidden_layers)})
    policy = load_policy(check_policy(str(path)))
    room = get_room("envTest1")
    jobs = [(0, 7, e) for e in range(10)]
    originals = (NavWorld.step, NavWorld.__init__, sapien.Scene.step)
    cols, clock, stats = bench.profile_rollout(room, PAPER, {0: policy}, jobs, num_envs=4, greedy=greedy)
    assert (NavWorld.step, NavWorld.__init__, sapien.Scene.step) == originals
    assert "step" not in vars(sapien.Scene) or vars(sapien.Scene)["step"] is originals[2]
    assert clock.calls["PhysX scene.step"] > 0 and stats["episodes"] == 10
    plain = rollout_fn(room, PAPER, {0: policy}, jobs, num_envs=4, greedy=greedy)
    assert set(cols) == set(plain)
    for c in plain:
        np.testing.assert_array_equal(cols[c], plain[c], err_msg=c)  # NaN == NaN, every bit otherwise


def test_clock_counts_nested_phases_once():
    clock = Clock()

    class Box:
        def inner(self):
            return sum(range(20_000))

        def outer(self):
            return self.inner() + self.inner()

    b = Box()
    clock.wrap(b, "inner", "inner")
    clock.wrap(Box, "outer", "outer")
    with clock.phase("all"):
        assert b.outer() == 2 * sum(range(20_000))
        b.inner()
    clock.restore()
    assert "inner" not in vars(b) and Box.outer.__name__ == "outer"
    assert clock.calls == {"inner": 3, "outer": 1, "all": 1}
    assert all(v >= 0 for v in clock.wall.values())


def test_projection_scales_steady_part_and_counts_setup_and_tail_once_a_task():
    # One room, two tasks of 100 episodes x 10 steps in 10 slots: 80 steady world steps in 1 s each,
    # a tail of 200 env steps in 0.5 s, 0.1 s of set-up.
    task = {"room": "r", "slots": 10, "steady_world_steps": 80, "env_steps": 1000, "episodes": 100,
            "setup_s": 0.1, "setup_cpu_s": 0.1, "steady_s": 1.0, "steady_cpu_s": 0.5, "tail_s": 0.5, "tail_cpu_s": 0.5}
    rooms = bench._per_room([task, dict(task)])
    assert rooms["r"]["steady_steps"] == 1600 and rooms["r"]["tail_steps"] == 200 and rooms["r"]["tail_s"] == 0.5
    # Paper task: 3000 episodes x 10 steps = 30,000 env steps, 29,800 of them steady at 800 steps/s.
    per_task = 0.1 + 29_800 / 800 + 0.5
    assert bench._checkpoint_seconds(rooms, cpu=False) == pytest.approx(per_task)
    assert bench._checkpoint_seconds(rooms, cpu=True) == pytest.approx(0.6 + 29_800 / 1600)
    # Nine checkpoints, two at a time: five rounds (the ninth evaluation runs alone), not 4.5.
    assert bench.PAPER_ROUNDS == 5
    assert bench._paper_minutes(rooms, cpu=False) == pytest.approx(5 * per_task / 60)


@pytest.mark.parametrize("extra", [[], ["--checkpoint", "x.pt"]])
def test_full_evaluation_needs_the_committed_paper_checkpoints(tmp_path, extra):
    # From a folder without results/paper (an installed package), or asked for another checkpoint:
    # --full cannot run what the projection predicts, and says so before measuring anything.
    if extra:
        (tmp_path / "results" / "paper" / "runs").mkdir(parents=True)
    proc = subprocess.run([sys.executable, "-c", CLI, "bench", "evaluate", "--full", *extra],
                          capture_output=True, text=True, timeout=60, cwd=tmp_path)
    assert proc.returncode == 2, proc.stderr[-2000:]
    assert ("results/paper/runs is not here" if not extra else "takes no --checkpoint") in proc.stderr
