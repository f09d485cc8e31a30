"""Final poses and replays: the pose an evaluation records is where a re-run of the episode ends; older
files are filled in by rerunning them; a replay traces an episode exactly as the evaluation ran it."""

import math

import numpy as np
import pyarrow.parquet as pq
import pytest
import torch

from safenav.gym_env import SafeNavEnv
from safenav.preset import PAPER
from safenav.room import get_room
from safenav_recipes.checkpoint import save_checkpoint
from safenav_recipes.evaluation import EPISODES_FILE, EvalConfig, EvaluationError, evaluate, write_results
from safenav_recipes.evaluation.replay import (
    eval_folders,
    fill_final_poses,
    read_settings,
    recompute_shortest_paths,
    replay,
)
from safenav_recipes.evaluation.rollout import FINAL_POSE
from safenav_recipes.evaluation.seeding import episode_spawn
from safenav_recipes.policy import mlp

CONFIG = EvalConfig(rooms=("envTest3", "finalEnv"), seeds=(0, 1), episodes=6, num_envs=4, workers=1)


@pytest.fixture(scope="module")
def evaluated(tmp_path_factory):
    d = tmp_path_factory.mktemp("replay")
    paths = []
    for i in range(2):
        torch.manual_seed(10 + i)
        actor = mlp(PAPER.sensor.obs_size, PAPER.hidden_layers, PAPER.n_actions)
        meta = {"preset": "paper", "obs_size": PAPER.sensor.obs_size, "n_actions": PAPER.n_actions,
                "hidden": list(PAPER.hidden_layers)}
        save_checkpoint(d / f"c{i}.pt", actor=actor, critic=None, meta=meta)
        paths.append(str(d / f"c{i}.pt"))
    result = evaluate(paths, CONFIG)
    write_results(result, d / "eval")
    return paths, result, d / "eval"


def _wrap(a):
    return (a + math.pi) % (2 * math.pi) - math.pi


def test_recorded_final_pose_is_where_a_rerun_of_the_episode_ends(evaluated):
    paths, result, _ = evaluated
    rows = result.episodes.to_pylist()
    assert all(math.isfinite(r[c]) for r in rows for c in FINAL_POSE)
    assert all(-math.pi <= r["final_yaw"] < math.pi for r in rows)
    picked = [r for r in rows if r["room"] == "envTest3"][::5]
    assert {r["outcome"] for r in rows} >= {"collision"}  # untrained actors crash: contacts are part of it
    wanted = [(paths.index(r["checkpoint"]), r["seed"], r["episode"]) for r in picked]
    got = replay(paths, CONFIG, "envTest3", wanted)
    for r, job in zip(picked, wanted, strict=True):
        again = got[job]
        end = again.trace.poses[-1]
        assert (end[0], end[1], _wrap(end[2])) == (r["final_x"], r["final_y"], r["final_yaw"])
        for c in ("outcome", "steps", "path_length", "final_goal_distance", "episode_return", "start_x", "goal_x",
                  "final_x", "final_y", "final_yaw"):
            assert again.row[c] == r[c], c
        assert len(again.trace.poses) == len(again.trace.beams) == r["steps"] + 1
        assert len(again.trace.actions) == r["steps"]


def test_a_free_episode_replays_in_the_gymnasium_env_to_the_same_pose(evaluated):
    """Replayed actions in a one-room Gymnasium env reach the recorded final pose bit for bit where the episode
    never touched anything (a timeout or a success: free motion does not depend on the batch)."""
    paths, result, _ = evaluated
    rows = [r for r in result.episodes.to_pylist() if r["outcome"] != "collision"]
    if not rows:
        pytest.skip("every episode of these actors collided")
    r = rows[0]
    job = (paths.index(r["checkpoint"]), r["seed"], r["episode"])
    trace = replay(paths, CONFIG, r["room"], [job])[job].trace
    env = SafeNavEnv(r["room"])
    env.reset(options={"spawn": episode_spawn(get_room(r["room"]), r["seed"], r["episode"])})
    for a in trace.actions:
        env.step(a)
    pose = env.world.pose[0]
    assert (pose[0], pose[1], _wrap(pose[2])) == (r["final_x"], r["final_y"], r["final_yaw"])


def test_files_without_final_poses_are_filled_by_rerunning_them(evaluated, tmp_path):
    paths, result, _ = evaluated
    folder = tmp_path / "eval"
    old = result.episodes.drop_columns(list(FINAL_POSE))
    from dataclasses import replace

    write_results(replace(result, episodes=old), folder)
    assert read_settings(folder).config == CONFIG
    done = fill_final_poses(folder)
    assert done["filled"] and done["bit_identical"] == result.episodes.num_rows
    filled, want = pq.read_table(folder / EPISODES_FILE), result.episodes.select(old.column_names + list(FINAL_POSE))
    assert filled.column_names == want.column_names
    for c in want.column_names:
        a, b = filled[c].to_numpy(zero_copy_only=False), want[c].to_numpy(zero_copy_only=False)
        assert (((a == b) | (np.isnan(a) & np.isnan(b))) if a.dtype.kind == "f" else a == b).all(), c
    assert not fill_final_poses(folder)["filled"]  # resumable: a filled folder is left as it is
    # Recomputing the shortest paths of exact ones changes nothing.
    before = (folder / EPISODES_FILE).read_bytes()
    assert recompute_shortest_paths(folder)["paths_changed"] == 0
    assert (folder / EPISODES_FILE).read_bytes() == before
    assert eval_folders(folder) == [folder]


def test_replay_refuses_an_episode_the_evaluation_did_not_run(evaluated):
    paths, _, _ = evaluated
    with pytest.raises(EvaluationError, match="not an episode"):
        replay(paths, CONFIG, "envTest3", [(0, 0, 6)])
    with pytest.raises(EvaluationError, match="not one of the evaluation's rooms"):
        replay(paths, CONFIG, "envTest1", [(0, 0, 0)])
