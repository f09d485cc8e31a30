"""The progress reward's unit: per metre (`paper`) or per normalised distance (`paper-normalised`, `released`)."""

import json
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from safenav.preset import PAPER, PAPER_NORMALISED, PRESETS, RELEASED, Reward, get_preset
from safenav.room import get_room
from safenav.spawn import Spawn
from safenav.world import NavWorld
from safenav_recipes.checkpoint import load_actor

# Free floor of baseEnv (its two boxes sit near (-9.7, -12.5) and (11.5, 11.1)).
_START, _GOAL = (-15.0, 5.0, 0.0), (15.0, 5.0)


def _forward_step(preset, start=_START, goal=_GOAL):
    """One forward step of a real NavWorld, facing the goal in free space: (reward, d_before, d_after, obs)."""
    world = NavWorld([get_room("baseEnv")], preset, shortest_paths=False)
    world.reset_slots(np.array([0]), spawns=[Spawn(robot=start, goal=goal)])
    before = float(world.goal_distance[0])
    result = world.step(np.array([preset.action_index("forward")]))
    assert not result.terminated[0] and not result.truncated[0]
    return float(result.reward[0]), before, float(world.goal_distance[0]), result.obs[0]


def test_the_presets_carry_their_unit():
    assert PAPER.reward.progress_unit == "metre" and PAPER.progress_per_metre == 10.0
    assert PAPER_NORMALISED.reward.progress_unit == "normalised"
    assert PAPER_NORMALISED.progress_per_metre == pytest.approx(10.0 / (48.0 * math.sqrt(2.0)))
    assert RELEASED.reward.progress_unit == "normalised"
    assert RELEASED.progress_per_metre == pytest.approx(0.4)  # 10 x change of distance / 25
    assert get_preset("paper-normalised") is PAPER_NORMALISED
    # paper-normalised is the paper preset but for the unit: same network, layout, actions, rewards.
    assert replace(PAPER_NORMALISED, name="paper", reward=PAPER.reward) == PAPER
    assert PAPER_NORMALISED.reward.crash == PAPER.reward.crash and PAPER_NORMALISED.reward.reach == PAPER.reward.reach


def test_an_unknown_unit_is_refused():
    with pytest.raises(ValueError, match="progress_unit"):
        Reward(crash=-1.0, reach=1.0, progress_scale=10.0, progress_unit="feet")


@pytest.mark.parametrize("name", sorted(PRESETS))
def test_a_forward_step_pays_the_closed_form(name):
    preset = PRESETS[name]
    reward, before, after, _ = _forward_step(preset)
    moved = before - after
    # The robot drives at the action's speed for one control period, straight at the goal.
    assert moved == pytest.approx(preset.actions[preset.action_index("forward")].forward * preset.control_period,
                                  abs=0.01)
    scale = preset.reward.progress_scale
    if preset.reward.progress_unit == "metre":
        assert reward == np.float32(scale * (before - after))  # bit for bit the per-metre formula
    else:
        assert reward == np.float32(scale * ((before - after) / preset.sensor.goal_distance_scale))
    assert reward == pytest.approx(preset.progress_per_metre * moved, rel=1e-5)


def test_released_progress_is_0_4_per_metre():
    reward, before, after, obs = _forward_step(RELEASED)
    assert reward / (before - after) == pytest.approx(0.4, rel=1e-5)
    assert reward == pytest.approx(0.16, abs=0.002)  # 0.4 m per 0.02 s step
    assert obs[RELEASED.sensor.goal_distance_index] == pytest.approx(after / 25.0, rel=1e-6)


def test_released_follows_the_build_beyond_25_metres():
    # 34 m to the goal: the build's distance input reads 1.36 (no clip) and the progress still pays 0.4/m.
    reward, before, after, obs = _forward_step(RELEASED, start=(-19.0, 5.0, 0.0), goal=(15.0, 5.0))
    assert before > 25.0
    assert obs[RELEASED.sensor.goal_distance_index] == pytest.approx(after / 25.0, rel=1e-6)
    assert obs[RELEASED.sensor.goal_distance_index] <= RELEASED.sensor.obs_bounds()[1][-1]
    assert reward / (before - after) == pytest.approx(0.4, rel=1e-5)
    # The paper's text keeps every input in [0, 1]; its scale (the room's diagonal) is never exceeded anyway.
    assert PAPER.sensor.obs_bounds()[1] == [1.0] * PAPER.sensor.obs_size


def test_paper_normalised_pays_a_68th_of_paper():
    r_paper, *_ = _forward_step(PAPER)
    r_norm, *_ = _forward_step(PAPER_NORMALISED)
    assert r_norm == pytest.approx(r_paper / (48.0 * math.sqrt(2.0)), rel=1e-5)
    # Same world otherwise: crash and goal rewards, and the same observation after the same step.
    assert _forward_step(PAPER)[3].tobytes() == _forward_step(PAPER_NORMALISED)[3].tobytes()


# -- the presets in the pipeline ------------------------------------------------


def test_the_profiles_carry_their_preset_and_keep_the_paper_keys():
    from safenav_artifact.pipeline import Pipeline
    from safenav_artifact.profiles import PAPER as PAPER_PROFILE
    from safenav_artifact.profiles import PROFILES, QUICK
    from safenav_artifact.steps import build_steps

    for name, preset in (("paper", "paper"), ("quick", "paper"), ("paper-normalised", "paper-normalised"),
                         ("released", "released")):
        assert PROFILES[name].preset == preset
    for name in ("paper-normalised", "released"):
        p = PROFILES[name]
        # The paper's protocol, only in another world (over the seeds its folder holds, verifying some of them).
        assert replace(p, name="paper", preset="paper", reference_policies=False,
                       train_seeds=PAPER_PROFILE.train_seeds, verify_seeds=PAPER_PROFILE.verify_seeds) == PAPER_PROFILE
        train = [s for s in build_steps(p) if s.id.startswith("train/")]
        assert len(train) == 3 * len(p.train_seeds) and all(s.config["preset"] == name and s.config["profile"] == "paper" for s in train)
    # The default preset stays out of the step configurations, so the committed records keep their keys.
    for profile, folder in ((QUICK, "quick"), (PAPER_PROFILE, "paper")):
        assert "preset" not in profile.as_dict()
        assert all("preset" not in s.config for s in build_steps(profile))
        committed = Path(__file__).resolve().parents[1] / "results" / folder
        # Only steps that did not exist when those results were made may be pending (and the report after them).
        pending = Pipeline(build_steps(profile), committed).pending()
        assert not [sid for sid in pending if sid.split("/")[0] in ("train", "evaluate", "verify")], pending


def test_a_tiny_released_pipeline_runs_end_to_end(tmp_path):
    from safenav_artifact.pipeline import Pipeline
    from safenav_artifact.profiles import RELEASED as RELEASED_PROFILE
    from safenav_artifact.steps import build_steps

    tiny = replace(RELEASED_PROFILE, name="tiny-released", train_profile="quick", train_seeds=(0,),
                   eval_rooms=("finalEnv", "envTest1"), eval_seeds=(0,), eval_episodes=3, verify_models=1,
                   verify_half_width=0.05, bracket_boxes=16, realizable_states=50, certify_states=5)
    records = Pipeline(build_steps(tiny), tmp_path).run(jobs=1)
    assert len(records) == 3 * 4 + 3 * 4 + 1  # the trained runs, the authors' three networks, the report
    readings = json.loads((tmp_path / "verify" / "authors-ft-readings.json").read_text())["rows"]
    assert len(readings) == 1 + 1 + 1 + 5  # the literal Theta0 (box, strict, 0/1 flags), Theta0..4 with 0/1 flags
    states = json.loads((tmp_path / "verify" / "authors-tol-states.json").read_text())["rows"]
    assert len(states) == 5 and all(r["realizable"]["states"] == 50 for r in states)
    for method in ("e2e", "tol", "ft"):
        run = tmp_path / "runs" / f"{method}-s0"
        assert json.loads((run / "config.json").read_text())["preset"] == "released"
        actor, meta = load_actor(run / "checkpoints" / "best-1.pt")
        assert meta["preset"] == "released" and meta["hidden"] == [64, 64] and meta["obs_size"] == 53
        summary = json.loads((tmp_path / "eval" / f"{method}-s0" / "summary.json").read_text())
        assert {r["preset"] for r in summary["summary"]} == {"released"}
        assert sum(r["episodes"] for r in summary["summary"]) == 6
        rows = json.loads((tmp_path / "verify" / f"{method}-s0.json").read_text())["rows"]
        assert len(rows) == 5  # Theta0..Theta4 compiled to the released layout
    report = (tmp_path / "REPORT.md").read_text()
    assert "`released` preset" in report
    # The authors' networks: their own rows in Table 1 and Table 2, and their claims beside the runs'.
    assert "ToL, the authors' network" in (tmp_path / "tables" / "table1_collision_gain.md").read_text()
    assert "FT, the authors' network" in (tmp_path / "tables" / "table2_violation_rate.md").read_text()
    ref = json.loads((tmp_path / "tables" / "authors_claims.json").read_text())["claims"]
    assert [c["id"] for c in ref] == ["C2", "C3"] and "the authors' networks here" in report
    # The evaluation ran the build's world: progress telescopes to 0.4 x (start - final distance), and the
    # last step pays -30 / +100 instead of its progress (at most 0.4 m of it), or nothing at the 1500-step cap.
    episodes = pq.read_table(tmp_path / "eval" / "e2e-s0" / "episodes.parquet").to_pylist()
    for e in episodes:
        assert e["steps"] <= 1500
        start = math.hypot(e["start_x"] - e["goal_x"], e["start_y"] - e["goal_y"])
        end = {"success": 100.0, "collision": -30.0, "timeout": 0.0}[e["outcome"]]
        assert abs(e["episode_return"] - end - 0.4 * (start - e["final_goal_distance"])) <= 0.17, e
