"""The test protocol: outcomes, path deviation, reproducibility, pairing, room statistics, bad input."""

import json
import math

import numpy as np
import pyarrow.compute as pc
import pyarrow.parquet as pq
import pytest
import torch

from safenav.preset import PAPER
from safenav.room import RoomFileError, get_room
from safenav.spawn import Spawn
from safenav_artifact.cli import main as cli_main
from safenav_recipes.checkpoint import save_checkpoint
from safenav_recipes.evaluation import (
    EPISODES_FILE,
    SUMMARY_CSV,
    SUMMARY_JSON,
    EvalConfig,
    EvaluationError,
    evaluate,
    rate_ci,
    rollout,
    room_difficulty,
    select_actions,
    write_results,
)
from safenav_recipes.policy import mlp

SMALL = EvalConfig(rooms=("finalEnv",), seeds=(3,), episodes=12, num_envs=8, workers=1)
META = {"preset": "paper", "obs_size": PAPER.sensor.obs_size, "n_actions": PAPER.n_actions,
        "hidden": list(PAPER.hidden_layers)}


def _checkpoint(path, seed: int, obs_size: int = PAPER.sensor.obs_size):
    torch.manual_seed(seed)
    actor = mlp(obs_size, PAPER.hidden_layers, PAPER.n_actions)
    save_checkpoint(path, actor=actor, critic=None, meta={**META, "obs_size": obs_size})
    return str(path)


@pytest.fixture(scope="module")
def ckpts(tmp_path_factory):
    d = tmp_path_factory.mktemp("ckpt")
    return _checkpoint(d / "a.pt", 0), _checkpoint(d / "b.pt", 1)


@pytest.fixture(scope="module")
def small_result(ckpts):
    return evaluate(list(ckpts), SMALL)


# -- room statistics ----------------------------------------------------------

# shared/reference/README.md: footprint area (m2), min gap (m), gap between clusters (m). In envTest2..5 some
# obstacles touch (as in envTest1), so the smallest gap is 0 and the reference's 0.025 m is the gap between
# clusters. The gaps are quoted to the centimetre (0.025 to the millimetre): GAP_TOL is half a centimetre.
REFERENCE = {
    "baseEnv": (50.0, 24.67, 24.67), "intEnv": (173.3, 0.0, 7.23), "finalEnv": (181.4, 3.02, 3.02),
    "envTest1": (268.7, 0.0, 3.97), "envTest2": (252.3, 0.0, 0.025), "envTest3": (248.9, 0.0, 0.025),
    "envTest4": (240.5, 0.0, 0.025), "envTest5": (249.1, 0.0, 0.025),
}
GAP_TOL = 0.005


@pytest.mark.parametrize("room", list(REFERENCE))
def test_room_statistics_match_reference(room):
    area, gap, cluster_gap = REFERENCE[room]
    d = room_difficulty(room)
    assert d["obstacle_area_m2"] == pytest.approx(area, abs=0.5)
    assert d["obstacle_share"] == pytest.approx(area / 2304.0, abs=0.5 / 2304)
    assert d["min_gap_m"] == pytest.approx(gap, abs=GAP_TOL)
    assert d["min_cluster_gap_m"] == pytest.approx(cluster_gap, abs=GAP_TOL)


# -- outcomes and summaries ---------------------------------------------------


def test_outcomes_exhaustive_and_exclusive(small_result):
    t = small_result.episodes
    assert t.num_rows == 2 * 12
    outcome = np.array(t["outcome"].to_pylist())
    assert set(outcome) <= {"success", "collision", "timeout"}
    steps = t["steps"].to_numpy()
    assert (steps[outcome == "timeout"] == PAPER.max_steps).all()
    assert (steps[outcome != "timeout"] <= PAPER.max_steps).all() and (steps >= 1).all()
    for row in small_result.summary:
        assert row["episodes"] == 12
        assert row["successes"] + row["collisions"] + row["timeouts"] == 12
        assert row["success_rate"] + row["collision_rate"] + row["timeout_rate"] == pytest.approx(1.0)
        for o in ("success", "collision", "timeout"):
            assert row[f"{o}_ci_low"] <= row[f"{o}_rate"] <= row[f"{o}_ci_high"]
        assert row["action_selection"] == "sample"


def test_rate_interval_is_clopper_pearson():
    rate, lo, hi = rate_ci(0, 10)
    assert (rate, lo) == (0.0, 0.0) and hi == pytest.approx(1 - 0.025 ** (1 / 10))


def test_sampling_follows_the_softmax_and_greedy_takes_the_maximum():
    logits = np.log(np.array([[0.2, 0.5, 0.3]] * 4))
    u = np.array([0.0, 0.19, 0.21, 0.99])
    assert select_actions(logits, u).tolist() == [0, 0, 1, 2]
    assert select_actions(logits, None).tolist() == [1] * 4


# -- path deviation -----------------------------------------------------------


def test_straight_at_goal_has_deviation_one():
    room = get_room("baseEnv")
    forward = PAPER.action_index("forward")
    spawns = [Spawn((-15.0, 0.0, 0.0), (-5.0, 0.0)), Spawn((0.0, -5.0, math.pi / 2), (0.0, 5.0)),
              Spawn((5.0, 0.0, math.pi), (-5.0, 0.0))]

    def straight(obs):
        logits = np.zeros((len(obs), PAPER.n_actions))
        logits[:, forward] = 1.0
        return logits

    cols = rollout(room, PAPER, {0: straight}, [(0, 0, e) for e in range(3)], num_envs=3, greedy=True,
                   spawn_fn=lambda seed, e: spawns[e])
    assert (cols["outcome"] == 1).all()
    assert np.allclose(cols["shortest_path"], 10.0, atol=1e-4)
    assert cols["path_length"].max() < 10.0  # success when the collider touches the tile
    deviation = (cols["path_length"] + cols["final_goal_distance"]) / cols["shortest_path"]
    assert np.allclose(deviation, 1.0, atol=0.02)


# -- reproducibility and pairing ----------------------------------------------


def test_same_seed_gives_the_same_file(ckpts, small_result, tmp_path):
    write_results(small_result, tmp_path / "one")
    write_results(evaluate(list(ckpts), SMALL), tmp_path / "two")
    for name in (EPISODES_FILE, SUMMARY_CSV, SUMMARY_JSON):
        assert (tmp_path / "one" / name).read_bytes() == (tmp_path / "two" / name).read_bytes(), name
    doc = json.loads((tmp_path / "one" / SUMMARY_JSON).read_text())
    assert doc["action_selection"] == "sample" and doc["seeds"] == [3] and doc["episodes_per_seed"] == 12
    assert [c["path"] for c in doc["checkpoints"]] == list(ckpts)
    assert all(len(c["sha256"]) == 64 for c in doc["checkpoints"])


def test_slot_count_does_not_change_episodes(ckpts, small_result):
    """Same episodes, outcomes and lengths with 8 or 64 slots.

    Positions agree to ~1e-5 m only: PhysX resolves contacts with obstacles slightly
    differently in different batch compositions (docs/evaluation.md).
    """
    wide = evaluate(list(ckpts), EvalConfig(**{**SMALL.__dict__, "num_envs": 64})).episodes
    narrow = small_result.episodes
    for c in ("checkpoint", "room", "seed", "episode", "outcome", "steps", "start_x", "start_y", "start_yaw",
              "goal_x", "goal_y", "shortest_path"):
        assert narrow[c].equals(wide[c]), c
    for c in ("path_length", "final_goal_distance", "episode_return"):
        assert np.allclose(narrow[c].to_numpy(), wide[c].to_numpy(), rtol=1e-4, atol=1e-3), c


def test_two_checkpoints_face_the_same_episodes(small_result):
    t = small_result.episodes
    a, b = (t.filter(pc.equal(t["checkpoint"], name)) for name in sorted(set(t["checkpoint"].to_pylist())))
    for c in ("seed", "episode", "start_x", "start_y", "start_yaw", "goal_x", "goal_y", "shortest_path"):
        assert a[c].equals(b[c]), c
    assert not a["path_length"].equals(b["path_length"])  # different policies, different paths


def test_onnx_actor_matches_the_checkpoint(ckpts, tmp_path):
    onnx = pytest.importorskip("onnx")
    from onnx import TensorProto, helper, numpy_helper

    from safenav_recipes.checkpoint import load_actor

    actor, _ = load_actor(ckpts[0])
    linears = [m for m in actor if isinstance(m, torch.nn.Linear)]
    nodes, inits, x = [], [], "obs"
    for i, lin in enumerate(linears):
        inits += [numpy_helper.from_array(lin.weight.detach().numpy(), f"W{i}"),
                  numpy_helper.from_array(lin.bias.detach().numpy(), f"b{i}")]
        out = "logits" if i == len(linears) - 1 else f"h{i}"
        nodes.append(helper.make_node("Gemm", [x, f"W{i}", f"b{i}"], [out], transB=1))
        if out != "logits":
            nodes.append(helper.make_node("Tanh", [out], [f"t{i}"]))
            out = f"t{i}"
        x = out
    graph = helper.make_graph(nodes, "actor",
                              [helper.make_tensor_value_info("obs", TensorProto.FLOAT, ["batch", 53])],
                              [helper.make_tensor_value_info("logits", TensorProto.FLOAT, ["batch", 6])], inits)
    path = tmp_path / "a.onnx"
    onnx.save(helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)], ir_version=8), path)
    cfg = EvalConfig(rooms=("baseEnv",), seeds=(0,), episodes=4, greedy=True, num_envs=4, workers=1)
    via_onnx, via_torch = evaluate([str(path)], cfg), evaluate([ckpts[0]], cfg)
    assert via_onnx.summary[0]["action_selection"] == "greedy"
    assert via_onnx.episodes["outcome"].equals(via_torch.episodes["outcome"])
    assert via_onnx.episodes["steps"].equals(via_torch.episodes["steps"])


# -- bad input ----------------------------------------------------------------


def test_missing_checkpoint(tmp_path):
    with pytest.raises(EvaluationError, match="nope.pt: checkpoint not found"):
        evaluate([str(tmp_path / "nope.pt")], SMALL)


def test_unknown_room(ckpts):
    with pytest.raises(RoomFileError, match="unknown room 'kitchen'"):
        evaluate([ckpts[0]], EvalConfig(rooms=("kitchen",), episodes=1))


def test_observation_size_mismatch(tmp_path):
    bad = _checkpoint(tmp_path / "small.pt", 0, obs_size=10)
    with pytest.raises(EvaluationError, match=r"small.pt: actor takes 10 observations but preset 'paper' produces 53"):
        evaluate([bad], SMALL)


def test_cli_bad_input_exits_2_and_writes_nothing(ckpts, tmp_path, capsys):
    bad = _checkpoint(tmp_path / "small.pt", 0, obs_size=10)
    out = tmp_path / "out"
    for argv in ([ckpts[0], bad], [ckpts[0], str(tmp_path / "missing.pt")], [ckpts[0], "--rooms", "kitchen"]):
        assert cli_main(["evaluate", *argv, "--episodes", "1", "--out", str(out), "--no-progress"]) == 2
        assert "error:" in capsys.readouterr().err
    assert not out.exists() or not any(out.iterdir())


def test_cli_writes_the_three_files(ckpts, tmp_path, capsys):
    out = tmp_path / "out"
    argv = ["evaluate", ckpts[0], "--rooms", "baseEnv", "--seeds", "0", "--episodes", "2", "--num-envs", "2",
            "--greedy", "--out", str(out), "--json", "--no-progress"]
    assert cli_main(argv) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["action_selection"] == "greedy" and doc["summary"][0]["episodes"] == 2
    assert sorted(p.name for p in out.iterdir()) == sorted([EPISODES_FILE, SUMMARY_CSV, SUMMARY_JSON])
    assert pq.read_table(out / EPISODES_FILE).num_rows == 2


def test_bench_evaluate_reports_its_rates(ckpts, capsys):
    argv = ["bench", "evaluate", "--checkpoint", ckpts[0], "--episodes", "3", "--seeds", "0", "--num-envs", "2",
            "--workers", "1", "--json"]
    assert cli_main(argv) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["episodes"] == 6 * 3 and doc["rooms"] == 6 and doc["checkpoint"] == ckpts[0]
    assert doc["episodes_per_s"] > 0 and doc["steps_per_s"] > doc["episodes_per_s"]
    assert doc["projected_paper_minutes_from_rate"] == pytest.approx(162_000 / doc["episodes_per_s"] / 60)
    assert 0 < doc["slot_utilization"] <= 1
    # Steady rate and tail measured apart, in every room.
    assert doc["steady_steps_per_s"] > 0 and doc["tail_s_per_task"] > 0 and 0 < doc["tail_share"] < 1
    assert len(doc["per_room"]) == 6 and doc["projected_paper_minutes"] > 0


# -- deviation: a missing shortest path never becomes a number ------------------


def test_success_without_a_finite_shortest_path_has_no_deviation_and_is_counted(small_result):
    """A success whose shortest path is inf or NaN gets deviation NaN (not 0), the summary counts it as missing
    and its mean is over the others; a mean over a non-finite value is refused, not filtered."""
    import pyarrow as pa

    from safenav_recipes.evaluation import check_policy, mean_ci
    from safenav_recipes.evaluation.summary import episode_deviation, summarize

    success = np.array([True, True, True, False])
    dev = episode_deviation(success, np.array([10.0, 37.8, 5.0, 3.0]), np.array([1.0, 1.0, 1.0, 1.0]),
                            np.array([11.0, math.inf, math.nan, 4.0]))
    assert dev[0] == 1.0 and np.isnan(dev[1:]).all()
    with pytest.raises(ValueError, match="not finite"):
        mean_ci(np.array([1.0, math.nan]))

    # Untrained actors rarely succeed: call three episodes of the first checkpoint successes, one without a path.
    table = small_result.episodes
    outcome = np.asarray(table["outcome"].to_pylist(), dtype=object)
    outcome[:3] = "success"
    sp = table["shortest_path"].to_numpy().copy()
    sp[0] = math.inf
    dev = episode_deviation(outcome == "success", table["path_length"].to_numpy(),
                            table["final_goal_distance"].to_numpy(), sp)
    broken = table
    for name, values in (("outcome", pa.array(outcome.tolist(), pa.string())), ("shortest_path", pa.array(sp)),
                         ("deviation", pa.array(dev))):
        broken = broken.set_column(broken.schema.get_field_index(name), name, values)
    hit = table["checkpoint"][0].as_py()
    sources = [check_policy(c["path"]) for c in small_result.meta["checkpoints"]]
    rows = summarize(broken, sources, [get_room(r) for r in SMALL.rooms], SMALL)
    for r in rows:
        missing = 1 if r["checkpoint"] == hit else 0
        assert r["deviation_missing"] == missing
        assert r["deviation_n"] == r["successes"] - missing
    r = next(r for r in rows if r["checkpoint"] == hit)
    kept = dev[(np.asarray(broken["checkpoint"].to_pylist()) == hit) & np.isfinite(dev)]
    assert r["deviation_mean"] == pytest.approx(kept.mean(), rel=1e-12)
