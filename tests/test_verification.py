"""Tests of safenav_recipes.verification: compilation, VNN-LIB, network loading, soundness, exactness."""

from __future__ import annotations

import json

import numpy as np
import onnx
import pytest
import torch
from onnx import TensorProto, helper, numpy_helper
from torch import nn

import safenav_recipes.verification as V
from safenav.preset import PAPER, RELEASED
from safenav_recipes.policy import mlp
from safenav_recipes.verification.spec import UnsafeRegion


def _net(sizes, act=nn.Tanh, seed=0, scale=1.0):
    torch.manual_seed(seed)
    layers = []
    for a, b in zip(sizes[:-1], sizes[1:], strict=True):
        layers += [nn.Linear(a, b), act()]
    model = nn.Sequential(*layers[:-1])
    with torch.no_grad():
        for m in model:
            if isinstance(m, nn.Linear):
                m.weight.mul_(scale)
    return V.from_torch(model)


def _box_problem(n_in, n_out, seed, allowed=(0,), forbidden=None):
    rng = np.random.default_rng(seed)
    lo = rng.uniform(-1, 0.5, n_in)
    hi = lo + rng.uniform(0.1, 1.0, n_in)
    forbidden = forbidden or tuple(range(1, n_out))
    return V.CompiledProperty("rand", tuple(lo), tuple(hi), allowed, forbidden, n_out)


# --- properties ------------------------------------------------------------------------


def test_compiled_theta0_is_the_papers():
    theta0 = V.compile_properties(PAPER, ["Theta0"])[0]
    assert theta0.prove_notation() == "[y3,y4] < [y0,y1,y2]"
    assert theta0.lower == (0.0,) * 53
    expect = [0.25 if 9 <= i <= 18 else 1.0 for i in range(53)]
    assert list(theta0.upper) == expect


def test_released_layout_uses_range_entries_of_left_rays():
    theta0 = V.compile_properties(RELEASED, ["Theta0"])[0]
    left_rays = [r for r, a in enumerate(RELEASED.sensor.beam_angles_deg) if 60 <= a <= 130]
    assert left_rays == [6, 8, 10]
    near = [i for i, u in enumerate(theta0.upper) if u < 1.0]
    assert near == [3 * r + 2 for r in left_rays]
    assert theta0.lower[RELEASED.sensor.goal_angle_index] == -1.0
    groups = [a.group for a in RELEASED.actions]
    assert {groups[i] for i in theta0.forbidden_idx} == {"left"}
    assert {groups[i] for i in theta0.allowed_idx} == {"straight", "right"}


def test_all_properties_compile_for_both_presets():
    for preset in (PAPER, RELEASED):
        props = V.compile_properties(preset)
        assert [p.name for p in props] == [f"Theta{i}" for i in range(5)]
        for p in props:
            assert not set(p.allowed_idx) & set(p.forbidden_idx)


def test_property_file_validation(tmp_path):
    bad = V.DEFAULT_FILE.read_text().replace('forbidden = ["left"]', 'forbidden = ["sideways"]', 1)
    f = tmp_path / "bad.toml"
    f.write_text(bad)
    with pytest.raises(V.VerificationInputError, match="sideways"):
        V.load_properties(f)


# --- VNN-LIB -----------------------------------------------------------------------------


def test_vnnlib_round_trip(tmp_path):
    for p in V.compile_properties(RELEASED):
        path = tmp_path / f"{p.name}.vnnlib"
        V.write_vnnlib(p, path)
        q = V.read_vnnlib(path)
        assert isinstance(q, V.CompiledProperty)
        assert (q.lower, q.upper, q.allowed_idx, q.forbidden_idx, q.n_out) == (
            p.lower, p.upper, p.allowed_idx, p.forbidden_idx, p.n_out)


def test_vnnlib_general_region_round_trip():
    region = UnsafeRegion((np.array([[2.0, -0.5, 0.0]]), np.array([[0.0, 1.0, 0.0], [1.0, 0.0, -1.0]])),
                          (np.array([0.25]), np.array([-1.0, 0.0])), 3)
    p = V.GeneralProperty("g", (0.0, -1.0), (1.0, 2.0), region)
    q = V.read_vnnlib("g.vnnlib", text=V.write_vnnlib(p))
    assert isinstance(q, V.GeneralProperty)
    assert q.lower == p.lower and q.upper == p.upper and q.region.equals(region)


def test_vnnlib_reads_hand_written_forms():
    text = """; a comment
(declare-const X_0 Real)
(declare-const X_1 Real)
(declare-const Y_0 Real)
(declare-const Y_1 Real)
(assert (and (<= X_0 1) (>= X_0 0)))
(assert (<= -1 X_1))
(assert (>= 2.5 X_1))
(assert (<= Y_0 Y_1))
"""
    q = V.read_vnnlib("h.vnnlib", text=text)
    assert q.lower == (0.0, -1.0) and q.upper == (1.0, 2.5)
    assert q.allowed_idx == (0,) and q.forbidden_idx == (1,)


@pytest.mark.parametrize(
    ("line", "needle"),
    [("(assert (<= X_0 X_1))", "number"), ("(assert (foo Y_0 Y_1))", "foo"), ("(assert (>= Y_7 Y_0))", "Y_7"),
     ("(check-sat)", "check-sat")],
)
def test_malformed_vnnlib_names_the_line(line, needle):
    text = "(declare-const X_0 Real)\n(declare-const X_1 Real)\n(declare-const Y_0 Real)\n" \
           "(declare-const Y_1 Real)\n" + line + "\n"
    with pytest.raises(V.VerificationInputError, match=r"bad\.vnnlib:5:.*") as e:
        V.read_vnnlib("bad.vnnlib", text=text)
    assert needle in str(e.value)


def test_unbalanced_parenthesis_names_the_line():
    with pytest.raises(V.VerificationInputError, match=r"x:2:"):
        V.read_vnnlib("x", text="(declare-const X_0 Real)\n(assert (<= X_0 1.0)\n")


# --- networks ---------------------------------------------------------------------------


def test_onnx_round_trip_matches_torch_and_onnxruntime(tmp_path):
    import onnxruntime as ort

    net = V.from_torch(mlp(53, (64, 64), 6))
    V.to_onnx(net, tmp_path / "a.onnx")
    back = V.load_network(tmp_path / "a.onnx")
    x = torch.rand(32, 53)
    ref = ort.InferenceSession(str(tmp_path / "a.onnx")).run(None, {"X": x.numpy()})[0]
    assert np.allclose(back(x).numpy(), ref, atol=1e-5)
    assert np.allclose(net(x).numpy(), ref, atol=1e-5)


def _save(tmp_path, nodes, inits, n_in, n_out, name="m.onnx"):
    graph = helper.make_graph(nodes, "g", [helper.make_tensor_value_info("X", TensorProto.FLOAT, [None, n_in])],
                              [helper.make_tensor_value_info("Y", TensorProto.FLOAT, [None, n_out])], inits)
    path = tmp_path / name
    onnx.save(helper.make_model(graph, opset_imports=[helper.make_opsetid("", 13)], ir_version=8), str(path))
    return path


def test_onnx_matmul_add_and_gemm_variants(tmp_path):
    rng = np.random.default_rng(0)
    w1, b1 = rng.normal(size=(3, 4)).astype(np.float32), rng.normal(size=4).astype(np.float32)
    w2, b2 = rng.normal(size=(2, 4)).astype(np.float32), rng.normal(size=2).astype(np.float32)
    nodes = [helper.make_node("MatMul", ["X", "W1"], ["a"]), helper.make_node("Add", ["a", "B1"], ["b"]),
             helper.make_node("Sigmoid", ["b"], ["c"]), helper.make_node("Identity", ["c"], ["d"]),
             helper.make_node("Gemm", ["d", "W2", "B2"], ["Y"], transB=1, alpha=0.5, beta=2.0)]
    inits = [numpy_helper.from_array(a, n) for a, n in ((w1, "W1"), (b1, "B1"), (w2, "W2"), (b2, "B2"))]
    net = V.load_network(_save(tmp_path, nodes, inits, 3, 2))
    x = rng.normal(size=(5, 3)).astype(np.float32)
    h = 1 / (1 + np.exp(-(x @ w1 + b1)))
    assert np.allclose(net(torch.as_tensor(x)).numpy(), 0.5 * h @ w2.T + 2.0 * b2, atol=1e-5)


def test_unsupported_onnx_operator_is_named(tmp_path):
    w = numpy_helper.from_array(np.ones((3, 2), np.float32), "W")
    nodes = [helper.make_node("MatMul", ["X", "W"], ["a"]), helper.make_node("Softplus", ["a"], ["Y"], name="sp")]
    with pytest.raises(V.VerificationInputError, match="Softplus"):
        V.load_network(_save(tmp_path, nodes, [w], 3, 2))


def test_checkpoint_without_loader_gives_clear_error(tmp_path):
    f = tmp_path / "actor.pt"
    f.write_bytes(b"x")
    try:
        import safenav_recipes.checkpoint  # noqa: F401
    except ModuleNotFoundError:
        with pytest.raises(V.VerificationInputError, match="checkpoint"):
            V.load_network(f)


def test_dimension_mismatch_is_named():
    net = _net([10, 8, 6])
    theta0 = V.compile_properties(PAPER, ["Theta0"])[0]
    with pytest.raises(V.VerificationInputError, match="53 inputs but the network has 10"):
        V.violation_rate(net, theta0)
    net = _net([53, 8, 4])
    with pytest.raises(V.VerificationInputError, match="6 outputs but the network has 4"):
        V.certified_bracket(net, theta0)


# --- soundness --------------------------------------------------------------------------


@pytest.mark.parametrize("act", [nn.Tanh, nn.ReLU, nn.Sigmoid])
@pytest.mark.parametrize("method", V.METHODS)
def test_sampled_outputs_lie_inside_bounds(act, method):
    for seed in range(3):
        net = _net([5, 16, 16, 4], act, seed=seed, scale=2.0)
        g = torch.Generator().manual_seed(seed)
        c = torch.rand(64, 5, generator=g) * 2 - 1
        r = torch.rand(64, 5, generator=g) * 0.6
        lo, hi = c - r, c + r
        lb, ub = V.output_bounds(net, lo, hi, method)
        x = lo[:, None] + (hi - lo)[:, None] * torch.rand(64, 300, 5, generator=g)
        y = net(x.reshape(-1, 5)).reshape(64, 300, 4)
        assert (y >= lb[:, None] - 1e-5).all() and (y <= ub[:, None] + 1e-5).all()
        # the specification rows (differences) too, and they are no looser than subtracting bounds
        spec = torch.tensor([[1.0, -1.0, 0.0, 0.0], [0.0, 1.0, 0.0, -1.0]])
        slb, sub, _ = V.spec_bounds(net, lo, hi, spec, torch.zeros(2), method)
        z = y @ spec.T
        assert (z >= slb[:, None] - 1e-5).all() and (z <= sub[:, None] + 1e-5).all()
    if method == "crown":  # bounding the difference directly is tighter than subtracting bounds
        assert slb[:, 0].mean() > (lb[:, 0] - ub[:, 1]).mean()


def test_certified_boxes_agree_with_samples():
    net = _net([3, 12, 12, 3], nn.Tanh, seed=1, scale=1.5)
    prob = _box_problem(3, 3, seed=1)
    br = V.certified_bracket(net, prob, V.BracketConfig(time_budget=3.0, method="crown", record=True))
    assert br.safe_boxes is not None and br.violated_boxes is not None
    for boxes, expect in ((br.safe_boxes, False), (br.violated_boxes, True)):
        lo, hi = boxes
        x = lo[:, None] + (hi - lo)[:, None] * torch.rand(lo.shape[0], 20, 3)
        mask = V.sample_violations(net, prob, x.reshape(-1, 3))
        assert (mask == expect).all()
    est = V.violation_rate(net, prob, V.EstimateConfig(half_width=0.005, seed=3))
    assert br.lower <= est.high and est.low <= br.upper  # estimate inside the bracket, up to its confidence
    assert br.upper - br.lower < 0.2


def test_estimate_is_seeded_and_matches_direct_sampling():
    net = V.from_torch(mlp(53, (64, 64, 64), 6))
    props = list(V.compile_properties(PAPER, ["Theta0", "Theta3"]))
    cfg = V.EstimateConfig(samples=50_000, seed=7)
    a, b = V.violation_rates(net, props, cfg), V.violation_rates(net, props, cfg)
    assert [e.violations for e in a] == [e.violations for e in b]
    rng = np.random.default_rng(0)
    for p, e in zip(props, a, strict=True):
        lo, hi = np.array(p.lower), np.array(p.upper)
        direct = V.sample_violations(net, p, lo + (hi - lo) * rng.random((50_000, 53))).mean()
        assert abs(direct - e.rate) < 0.02
        assert e.low <= e.rate <= e.high


def test_sample_count_follows_half_width():
    n = V.sample_count(0.001, 0.99)
    assert 1_650_000 < n < 1_670_000
    low, high = V.clopper_pearson(n // 2, n, 0.99)
    assert high - low < 2 * 0.00101


# --- exactness --------------------------------------------------------------------------


def _clip(poly: np.ndarray, a: np.ndarray, b: float) -> np.ndarray:
    """Sutherland-Hodgman: the part of a convex polygon where a . x + b >= 0."""
    out = []
    n = len(poly)
    for i in range(n):
        p, q = poly[i], poly[(i + 1) % n]
        fp, fq = a @ p + b, a @ q + b
        if fp >= 0:
            out.append(p)
        if (fp >= 0) != (fq >= 0):
            out.append(p + (q - p) * (fp / (fp - fq)))
    return np.array(out) if len(out) >= 3 else np.zeros((0, 2))


def _exact_violation_area(w1, b1, w2, b2, allowed, forbidden, lo, hi) -> float:
    """Area where max(forbidden) >= max(allowed) for y = W2 relu(W1 x + b1) + b2, by polygon geometry."""
    from shapely.geometry import Polygon
    from shapely.ops import unary_union

    box = np.array([[lo[0], lo[1]], [hi[0], lo[1]], [hi[0], hi[1]], [lo[0], hi[1]]])
    cells = [(box, [])]
    for j in range(len(b1)):  # split the box by every neuron's line: the net is affine on each cell
        nxt = []
        for poly, pattern in cells:
            for on, sign in ((1, 1.0), (0, -1.0)):
                part = _clip(poly, sign * w1[j], sign * b1[j])
                if len(part):
                    nxt.append((part, pattern + [on]))
        cells = nxt
    area = 0.0
    for poly, pattern in cells:  # cells are disjoint: sum over cells, union only inside one
        d = np.array(pattern, dtype=float)
        a_lin = w2 @ (d[:, None] * w1)  # y = a_lin x + c_lin on this cell
        c_lin = w2 @ (d * b1) + b2
        pieces = []
        for f in forbidden:
            part = poly
            for a in allowed:
                part = _clip(part, a_lin[f] - a_lin[a], c_lin[f] - c_lin[a]) if len(part) else part
            if len(part):
                pieces.append(Polygon(part))
        area += unary_union(pieces).area if pieces else 0.0
    return area / ((hi[0] - lo[0]) * (hi[1] - lo[1]))


def test_violation_rate_matches_exact_area():
    torch.manual_seed(5)
    model = nn.Sequential(nn.Linear(2, 8), nn.ReLU(), nn.Linear(8, 3))
    net = V.from_torch(model)
    w1, b1 = model[0].weight.detach().double().numpy(), model[0].bias.detach().double().numpy()
    w2, b2 = model[2].weight.detach().double().numpy(), model[2].bias.detach().double().numpy()
    lo, hi = (-2.0, -1.0), (1.5, 2.0)
    prob = V.CompiledProperty("2d", lo, hi, (0,), (1, 2), 3)
    exact = _exact_violation_area(w1, b1, w2, b2, (0,), (1, 2), lo, hi)
    assert 0.05 < exact < 0.95  # a non-trivial region
    est = V.violation_rate(net, prob, V.EstimateConfig(half_width=0.003, confidence=0.999, seed=1))
    assert est.low <= exact <= est.high
    br = V.certified_bracket(net, prob, V.BracketConfig(time_budget=5.0, method="crown"))
    assert br.lower <= exact <= br.upper
    assert br.upper - br.lower < 0.01
    ibp = V.certified_bracket(net, prob, V.BracketConfig(time_budget=2.0, method="interval"))
    assert ibp.lower <= exact <= ibp.upper


def test_prove_mode_runs_and_is_plausible():
    torch.manual_seed(3)
    model = nn.Sequential(nn.Linear(2, 8), nn.Tanh(), nn.Linear(8, 3))
    net = V.from_torch(model)
    prob = V.CompiledProperty("2d", (0.0, 0.0), (1.0, 1.0), (0,), (1, 2), 3)
    est = V.violation_rate(net, prob, V.EstimateConfig(half_width=0.005))
    for estimator in ("sample", "interval"):
        r = V.prove_violation_rate(net, prob, V.ProveConfig(estimator=estimator, time_budget=5.0))
        assert 0.0 <= r.violation_rate <= 1.0 + 1e-12
        # Every sub-box of depth t weighs 2^-t and is proved, violated or left unknown: the weights sum to 1.
        assert r.violated + r.proved + r.unknown == pytest.approx(1.0, abs=1e-12)
    r = V.prove_violation_rate(net, prob, V.ProveConfig(rounding=None, max_cycles=24, time_budget=5.0))
    assert abs(r.violation_rate - est.rate) < 0.1


# --- command line -----------------------------------------------------------------------


def test_cli_verify_json(tmp_path, capsys):
    from safenav_artifact.cli import main

    net = V.from_torch(mlp(53, (16, 16), 6))
    V.to_onnx(net, tmp_path / "a.onnx")
    out = tmp_path / "r" / "res.json"
    rc = main(["verify", "--model", str(tmp_path / "a.onnx"), "--theta", "0,4", "--mode", "estimate,bracket,prove",
               "--half-width", "0.02", "--time-budget", "0.3", "--json", "--out", str(out)])
    assert rc == 0
    printed = json.loads(capsys.readouterr().out)
    saved = json.loads(out.read_text())
    assert printed == saved
    assert [p["name"] for p in saved["properties"]] == ["Theta0", "Theta4"]
    row = saved["properties"][0]
    assert row["prove_form"] == "[y3,y4] < [y0,y1,y2]"
    assert row["estimate"]["low"] <= row["estimate"]["rate"] <= row["estimate"]["high"]
    assert row["bracket"]["lower"] <= row["bracket"]["upper"] and row["bracket"]["boxes"] >= 1
    assert "violation_rate" in row["prove"]


def test_cli_bad_input_exits_2(tmp_path, capsys):
    from safenav_artifact.cli import main

    V.to_onnx(V.from_torch(mlp(10, (8,), 6)), tmp_path / "small.onnx")
    rc = main(["verify", "--model", str(tmp_path / "small.onnx"), "--theta", "all", "--mode", "estimate"])
    assert rc == 2
    assert "53 inputs but the network has 10" in capsys.readouterr().err


def test_general_vnnlib_region_is_bracketed_and_estimated():
    net = _net([2, 10, 3], nn.Tanh, seed=2, scale=2.0)
    text = "\n".join(["(declare-const X_0 Real)", "(declare-const X_1 Real)"]
                     + [f"(declare-const Y_{j} Real)" for j in range(3)]
                     + ["(assert (and (>= X_0 -1) (<= X_0 1) (>= X_1 -1) (<= X_1 1)))",
                        "(assert (or (>= (- Y_0 (* 0.5 Y_1)) 0.1) (and (<= Y_2 0) (>= Y_1 -0.2))))"])
    prob = V.read_vnnlib("g.vnnlib", text=text)
    assert isinstance(prob, V.GeneralProperty)
    est = V.violation_rate(net, prob, V.EstimateConfig(half_width=0.005, seed=0))
    br = V.certified_bracket(net, prob, V.BracketConfig(time_budget=2.0))
    assert br.lower <= est.high and est.low <= br.upper
    assert br.upper - br.lower < 0.05


def test_a_box_budget_gives_the_same_bracket_twice():
    import torch

    from safenav.preset import PAPER
    from safenav_recipes.policy import mlp
    from safenav_recipes.verification import BracketConfig, certified_bracket, compile_properties, from_torch

    torch.manual_seed(3)
    net = from_torch(mlp(53, (64, 64, 64), 6))
    prop = compile_properties(PAPER)[0]
    cfg = BracketConfig(time_budget=float("inf"), max_boxes=3000)
    a, b = certified_bracket(net, prop, cfg), certified_bracket(net, prop, cfg)
    assert (a.lower, a.upper, a.boxes) == (b.lower, b.upper, b.boxes)
    assert 3000 <= a.boxes < 3000 + cfg.batch
