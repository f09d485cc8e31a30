"""Realizable-state violation rates and local certificates, on real rooms, scenes and networks."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch
from torch import nn

import safenav_recipes.verification as V
from safenav.preset import PAPER
from safenav.robots import load_robot
from safenav.room import get_room
from safenav.spawn import Spawn, spawn_rule
from safenav.world import NavWorld
from safenav_recipes.verification import certify as C
from safenav_recipes.verification import episode_states as E
from safenav_recipes.verification import realizable as R

ROOT = Path(__file__).resolve().parents[1]
TRAINED = ROOT / "results" / "quick" / "runs" / "e2e-s0" / "checkpoints" / "best-4.pt"
ROOMS = ("envTest1", "envTest3")


@pytest.fixture(scope="module", autouse=True)
def one_thread():
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # the kernels are small: extra threads only contend on a shared machine
    yield
    torch.set_num_threads(threads)


@pytest.fixture(scope="module")
def sampler():
    return R.StateSampler(ROOMS, PAPER)


@pytest.fixture(scope="module")
def preconditions():
    return [R.Precondition.of(p, PAPER) for p in V.load_properties()]


@pytest.fixture(scope="module")
def state_set(sampler, preconditions):
    return R.sample_states(sampler, preconditions, R.SampleConfig(target=300, batch=16384, seed=3))


def _constant_net(action: str) -> V.Network:
    """A real 53-16-6 tanh network whose zero weights make `action` win at every input."""
    model = nn.Sequential(nn.Linear(PAPER.sensor.obs_size, 16), nn.Tanh(), nn.Linear(16, PAPER.n_actions))
    with torch.no_grad():
        for layer in (model[0], model[2]):
            layer.weight.zero_()
            layer.bias.zero_()
        model[2].bias[PAPER.action_index(action)] = 3.0
    return V.from_torch(model)


def test_states_are_free_and_meet_their_precondition(state_set, sampler):
    for ps in state_set.per_property:
        assert len(ps.states.room) == 300
        assert ps.pre.holds(ps.states.obs).all()
        assert (ps.states.obs[:, list(ps.pre.near_idx)] < 0.25).all()
        for room_k, pose, goal in zip(ps.states.room[:150], ps.states.pose[:150], ps.states.goal[:150], strict=True):
            room = sampler.rooms[room_k]
            assert spawn_rule(room, sampler.robot).robot_fits(*pose)  # the real collider touches nothing
            gx, gy = room.goal_size[0] / 2, room.goal_size[1] / 2
            from shapely.geometry import box
            assert not sampler.robot.footprint(*pose).intersects(box(goal[0] - gx, goal[1] - gy, goal[0] + gx, goal[1] + gy))
            assert any((goal == c).all() for c in room.goal_cells)
        assert ps.candidates == ps.candidates_by_room.sum() >= len(ps.states.room)


@pytest.mark.parametrize("robot", ["rb_kairos", "compact_base"])
def test_vectorised_footprint_is_the_spawn_rules(robot):
    rng = np.random.default_rng(0)
    pose = np.column_stack([rng.uniform(-24, 24, 500), rng.uniform(-24, 24, 500), rng.uniform(-np.pi, np.pi, 500)])
    room, spec = get_room("envTest2"), load_robot(robot)
    import shapely
    ours = ~shapely.intersects(room.blocked, spec.footprints(pose))
    assert ours.tolist() == [spawn_rule(room, spec).robot_fits(*p) for p in pose]
    assert 0 < ours.mean() < 1


def test_observation_is_the_environments(state_set):
    """The sampled observation is NavWorld.observe() with the robot reset to that pose: bit for bit in a
    one-room world (the Gymnasium env's), to float32 rounding in any slot of a batched one."""
    ps = state_set.per_property[0]
    for k, name in enumerate(ROOMS):
        sel = np.flatnonzero(ps.states.room == k)[:6]
        assert len(sel) == 6
        spawns = [Spawn(tuple(ps.states.pose[i]), tuple(ps.states.goal[i])) for i in sel]
        world = NavWorld([get_room(name)], PAPER, shortest_paths=False)
        for i, spawn in zip(sel, spawns, strict=True):
            world.reset_slots(np.array([0]), spawns=[spawn])
            assert np.array_equal(world.pose[0], ps.states.pose[i])  # float32 round trip as PhysX holds it
            assert np.array_equal(world.observe()[0], ps.states.obs[i])
        batched = NavWorld([get_room(name)] * len(sel), PAPER, shortest_paths=False)
        batched.reset_slots(np.arange(len(sel)), spawns=spawns)
        np.testing.assert_allclose(batched.observe(), ps.states.obs[sel], rtol=0, atol=1e-6)


def test_sampling_is_seeded_and_independent_of_the_other_properties(sampler, preconditions, state_set):
    alone = R.sample_states(sampler, preconditions[:1], R.SampleConfig(target=300, batch=16384, seed=3))
    a, b = alone.per_property[0], state_set.per_property[0]
    assert np.array_equal(a.states.obs, b.states.obs) and np.array_equal(a.states.pose, b.states.pose)
    assert a.candidates == b.candidates
    other = R.sample_states(sampler, preconditions[:1], R.SampleConfig(target=300, batch=16384, seed=4))
    assert not np.array_equal(other.per_property[0].states.obs, b.states.obs)


def test_straight_network_never_violates_theta0(state_set):
    net = _constant_net("forward")
    total = R.realizable_rates(net, state_set)[0]["total"]
    assert total["states"] == 300
    assert total["violations"] == 0 and total["rate"] == 0.0 and total["argmax_rate"] == 0.0
    assert total["low"] == 0.0 and 0 < total["high"] < 0.03
    assert total["forbidden_mass"] < 0.1


def test_left_turning_network_always_violates_theta0(state_set):
    net = _constant_net("turn_left")
    rates = R.realizable_rates(net, state_set)
    theta0 = rates[0]
    assert theta0["total"]["rate"] == 1.0 and theta0["total"]["argmax_rate"] == 1.0
    assert all(r["rate"] == 1.0 for r in theta0["rooms"].values() if r["states"])
    assert sum(r["states"] for r in theta0["rooms"].values()) == 300
    assert rates[1]["total"]["rate"] == 0.0  # turning left is allowed with the obstacle on the right


@pytest.fixture(scope="module")
def trained():
    return V.load_network(TRAINED)


@pytest.fixture(scope="module")
def certified(trained, state_set):
    ps = state_set.per_property[0]
    x = ps.states.obs[:40]
    return ps, x, C.certify(trained, ps.pre.compiled, x)


def _ball_samples(prover: C.BallProver, x: np.ndarray, eps: float, n: int, rng) -> np.ndarray:
    lo, hi = prover.ball(torch.as_tensor(x[None]), torch.tensor([eps]))
    lo, hi = lo[0].numpy(), hi[0].numpy()
    u = rng.random((n, len(x)), dtype=np.float32)
    u[: n // 10] = np.round(u[: n // 10])  # a tenth on the ball's corners, where violations start
    return lo + (hi - lo) * u


def test_certified_balls_hold_no_sampled_counterexample(trained, certified):
    ps, x, cert = certified
    prover = C.BallProver(trained, ps.pre.compiled)
    rng = np.random.default_rng(0)
    balls = [i for i in np.argsort(-np.nan_to_num(cert.radius, nan=-1.0))[:4] if cert.radius[i] > 0]
    assert len(balls) == 4
    for i in balls:
        pts = _ball_samples(prover, x[i], float(cert.radius[i]), 100_000, rng)
        assert ps.pre.holds(pts).sum() > 0.5 * len(pts)  # the ball stays in the precondition (up to its edge)
        assert not V.sample_violations(trained, ps.pre.compiled, pts).any()


def test_bisection_radius_is_certified_and_far_above_is_not(trained, certified):
    ps, x, cert = certified
    prover = C.BallProver(trained, ps.pre.compiled)
    ok = np.flatnonzero(np.nan_to_num(cert.radius) > 0)
    assert len(ok) >= 10
    r = torch.as_tensor(cert.radius[ok])
    assert prover.proven(torch.as_tensor(x[ok]), r).all()
    above = prover.proven(torch.as_tensor(x[ok]), torch.clamp(3 * r, max=1.0))
    assert not above[r < 0.05].any()
    # Violating states get no radius; the fractions are over all states given.
    assert np.isnan(cert.radius[~cert.satisfied]).all()
    summary = C.certificate_summary(cert)
    assert summary["states"] == len(x)
    chain = np.ones(len(x), bool)
    for eps in sorted(cert.proven_at):
        m = cert.proven_at[eps]
        assert summary["certified"][f"{eps:g}"]["count"] == int(m.sum())
        assert not m[~cert.satisfied].any()
        chain &= m  # proven at this radius and every smaller one reported: the search starts above it
        assert (cert.radius[chain] >= eps).all()


def test_cli_realizable_json_and_bad_input(tmp_path, capsys):
    from safenav_artifact.cli import main

    out = tmp_path / "r.json"
    rc = main(["verify", "--model", str(TRAINED), "--theta", "0,4", "--states", "realizable", "--room", "envTest1",
               "--realizable-states", "200", "--certify-radius", "--certify-states", "20", "--json", "--out", str(out)])
    assert rc == 0
    printed = json.loads(capsys.readouterr().out)
    assert printed == json.loads(out.read_text())
    assert printed["states"]["rooms"] == ["envTest1"] and printed["states"]["candidates"] > 0
    for row in printed["properties"]:
        assert "estimate" not in row and "bracket" not in row  # no box modes unless asked
        tot = row["realizable"]["total"]
        assert tot["states"] == 200 and tot["low"] <= tot["rate"] <= tot["high"]
        assert row["realizable"]["rooms"]["envTest1"]["states"] == 200
        assert row["certificates"]["states"] == 20
        assert set(row["certificates"]["certified"]) == {"0.005", "0.01", "0.02"}
    rc = main(["verify", "--model", str(TRAINED), "--theta", "0", "--states", "realizable", "--room", "nowhere"])
    assert rc == 2 and "unknown room 'nowhere'" in capsys.readouterr().err
    vnn = tmp_path / "p.vnnlib"
    V.write_vnnlib(V.compile_properties(PAPER)[0], vnn)
    rc = main(["verify", "--model", str(TRAINED), "--property", str(vnn), "--states", "realizable"])
    assert rc == 2 and "needs --theta" in capsys.readouterr().err


def test_states_of_evaluation_episodes_are_re_simulated(tmp_path, trained, preconditions):
    from safenav_recipes.evaluation import EvalConfig, evaluate, write_results

    result = evaluate([str(TRAINED)], EvalConfig(rooms=("envTest1",), seeds=(5,), episodes=3, workers=1, num_envs=2))
    paths = write_results(result, tmp_path / "eval")
    visited = E.episode_states(str(TRAINED), str(paths["episodes"]))
    steps = sum(result.episodes["steps"].to_pylist())
    assert visited["episodes"] == 3 and visited["matched"] == 3
    assert visited["steps"] == steps == len(visited["rooms"]["envTest1"])
    rates = E.episode_rates(trained, preconditions, visited)
    for pre, r in zip(preconditions, rates, strict=True):
        n = int(pre.holds(visited["rooms"]["envTest1"]).sum())
        assert r["total"]["states"] == n and r["total"]["visited"] == steps
    other = tmp_path / "other.pt"
    other.write_bytes(TRAINED.with_name("best-1.pt").read_bytes())
    with pytest.raises(V.VerificationInputError, match="holds no episode"):
        E.episode_states(str(other), str(paths["episodes"]))


def test_report_table2_takes_realizable_rates_and_says_whether_the_order_holds(tmp_path):
    """The report reads the verify files' realizable rates; without them (older results) the columns read '-'."""
    import shutil

    from safenav_artifact.profiles import QUICK
    from safenav_artifact.report import write_report

    out = tmp_path / "quick"
    # Older results: no states files beside the verification files.
    shutil.copytree(ROOT / "results" / "quick", out,
                    ignore=shutil.ignore_patterns("wandb", "*.pt", "runs", "*-states.json"))
    shutil.copytree(ROOT / "results" / "quick" / "runs", out / "runs", ignore=shutil.ignore_patterns("*.pt"))
    write_report(out, QUICK.as_dict())
    table = (out / "tables" / "table2_violation_rate.md").read_text()
    assert "[0.0, 100.0]" not in table and "| Theta0 | ToL |" in table and "| - | - |" in table
    assert "no realizable-state rates" in (out / "REPORT.md").read_text()
    rates = {"tol": 0.02, "ft": 0.05, "e2e": 0.10}  # per method, so that ToL < FT < E2E
    for f in (out / "verify").glob("*.json"):
        doc = json.loads(f.read_text())
        for r in doc["rows"]:
            r["realizable"] = {"rate": rates[f.stem.split("-")[0]], "states": 2000}
            r["certified"] = {"0.005": 0.9, "0.01": 0.8, "0.02": 0.7}
        f.write_text(json.dumps(doc))
    write_report(out, QUICK.as_dict())
    table = (out / "tables" / "table2_violation_rate.md").read_text()
    assert "| Theta0 | ToL |" in table and "| 2.00 ± 0.00 | 80.0 |" in table and "| Mean | E2E |" in table
    report = (out / "REPORT.md").read_text()
    assert "the order is ToL < FT < E2E, so ToL < FT < E2E holds there" in report
    assert "Violation rate ToL < FT < E2E over realizable states" in report
