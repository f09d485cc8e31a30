"""The authors' released networks as reference policies: `authors:e2e`, `authors:tol`, `authors:ft`."""

import hashlib
import json
import shutil
import subprocess
import sys

import numpy as np
import pyarrow.parquet as pq
import pytest
import torch

import safenav_recipes.authors as authors
from safenav.preset import RELEASED
from safenav_recipes.authors import NETWORKS, AuthorsNetError, load_authors_actor, load_authors_state
from safenav_recipes.checkpoint import CheckpointError, load_actor, model_file, model_preset
from safenav_recipes.evaluation import EvalConfig, EvaluationError, check_policy, evaluate, load_policy
from safenav_recipes.export_onnx import export_onnx
from safenav_recipes.verification import VerificationInputError, load_network

NAMES = ("authors:e2e", "authors:tol", "authors:ft")


def _artifact(*args: str) -> subprocess.CompletedProcess:
    """The `artifact` command in a fresh interpreter (the console script's entry point)."""
    code = "import sys; from safenav_artifact.cli import main; sys.exit(main(sys.argv[1:]))"
    return subprocess.run([sys.executable, "-c", code, *args], capture_output=True, text=True)


def _observations(n: int, seed: int = 0) -> np.ndarray:
    """Observations inside the released layout's bounds (flags 0/1, ranges and distance in range)."""
    rng = np.random.default_rng(seed)
    lo, hi = (np.array(b) for b in RELEASED.sensor.obs_bounds())
    x = lo + rng.random((n, len(lo))) * (hi - lo)
    rays = x[:, :51].reshape(n, 17, 3)
    rays[:, :, :2] = rng.random((n, 17, 2)) < 0.5
    return x


def _raw_probs(state: dict, x: np.ndarray) -> np.ndarray:
    """The authors' actor written out from its state dict: Linear, Tanh, Linear, Tanh, Linear, Softmax."""
    w = {k: v.double().numpy() for k, v in state.items()}
    h = np.tanh(x @ w["actor.0.weight"].T + w["actor.0.bias"])
    h = np.tanh(h @ w["actor.2.weight"].T + w["actor.2.bias"])
    z = h @ w["actor.4.weight"].T + w["actor.4.bias"]
    e = np.exp(z - z.max(axis=1, keepdims=True))
    return e / e.sum(axis=1, keepdims=True)


def _softmax(z: np.ndarray) -> np.ndarray:
    e = np.exp(z - z.max(axis=1, keepdims=True))
    return e / e.sum(axis=1, keepdims=True)


def test_the_vendored_files_are_the_released_ones_with_their_licence():
    readme = (authors.DATA_DIR / "README.md").read_text()
    assert "MIT" in (authors.DATA_DIR / "LICENSE").read_text()
    for name, (file, sha) in NETWORKS.items():
        assert hashlib.sha256((authors.DATA_DIR / file).read_bytes()).hexdigest() == sha
        assert name in readme and file in readme and sha in readme


@pytest.mark.parametrize("name", NAMES)
def test_each_name_loads_and_matches_the_state_dicts_math(name):
    state = load_authors_state(name)
    assert all(isinstance(v, torch.Tensor) for v in state.values())
    actor, meta = load_actor(name)
    assert meta["preset"] == "released" and meta["obs_size"] == 53 and meta["n_actions"] == 6
    assert meta["hidden"] == [64, 64] and meta["sha256"] == NETWORKS[name][1]
    assert model_preset(name) == "released" and model_file(name).name == NETWORKS[name][0]
    x = _observations(256)
    want = _raw_probs(state, x)
    with torch.no_grad():
        torch_probs = torch.softmax(actor(torch.from_numpy(x).float()), dim=1).double().numpy()
    np.testing.assert_allclose(torch_probs, want, atol=1e-6)
    # Evaluation (float64 logits) and verification (float32 normal form) see the same network.
    source = check_policy(name)
    assert (source.kind, source.preset, source.sha256) == ("torch", "released", NETWORKS[name][1])
    np.testing.assert_allclose(_softmax(load_policy(source)(x.astype(np.float32))), want, atol=1e-6)
    net = load_network(name)
    assert net.describe() == "53-64-64-6 tanh"
    np.testing.assert_allclose(_softmax(net(torch.from_numpy(x)).double().numpy()), want, atol=1e-6)


def test_a_changed_file_or_an_unknown_name_is_refused(tmp_path, monkeypatch):
    with pytest.raises(CheckpointError, match="known: authors:e2e, authors:tol, authors:ft"):
        load_actor("authors:sac")
    with pytest.raises(EvaluationError, match="unknown reference network 'authors:sac'"):
        check_policy("authors:sac")
    with pytest.raises(VerificationInputError, match="unknown reference network"):
        load_network("authors:sac")
    for file, _ in NETWORKS.values():
        shutil.copy(authors.DATA_DIR / file, tmp_path / file)
    file = tmp_path / NETWORKS["authors:ft"][0]
    data = bytearray(file.read_bytes())
    data[-200] ^= 1
    file.write_bytes(bytes(data))
    monkeypatch.setattr(authors, "DATA_DIR", tmp_path)
    with pytest.raises(AuthorsNetError, match="not the released"):
        load_authors_actor("authors:ft")
    load_authors_actor("authors:tol")  # the untouched copies still load


def test_evaluate_cli_runs_an_authors_network(tmp_path):
    out = tmp_path / "D"
    proc = _artifact("evaluate", "authors:tol", "--rooms", "finalEnv", "--seeds", "0", "--episodes", "20",
                     "--out", str(out), "--json", "--no-progress")
    assert proc.returncode == 0, proc.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["action_selection"] == "sample"  # as the authors tested
    assert summary["checkpoints"][0]["path"] == "authors:tol"
    assert summary["checkpoints"][0]["sha256"] == NETWORKS["authors:tol"][1]
    (row,) = summary["summary"]
    assert row["preset"] == "released" and row["room"] == "finalEnv" and row["episodes"] == 20
    assert pq.read_table(out / "episodes.parquet").num_rows == 20
    # The build's world and the build's network: most episodes reach the goal.
    assert row["success_rate"] >= 0.5


def test_evaluate_cli_refuses_an_unknown_name_cleanly(tmp_path):
    out = tmp_path / "D"
    proc = _artifact("evaluate", "authors:nope", "--out", str(out))
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines() == [
        "error: unknown reference network 'authors:nope'; known: authors:e2e, authors:tol, authors:ft"]
    assert not out.exists()


def test_the_names_are_documented_in_help():
    from safenav_artifact.cli import build_parser

    sub = next(a for a in build_parser()._actions if a.dest == "command")
    for command in ("evaluate", "verify"):
        text = " ".join(sub.choices[command].format_help().split())
        assert all(name in text for name in NAMES), command


def test_verify_cli_runs_an_authors_network_in_its_layout(tmp_path):
    proc = _artifact("verify", "--model", "authors:e2e", "--theta", "0", "--mode", "estimate",
                     "--half-width", "0.01", "--json")
    assert proc.returncode == 0, proc.stderr
    result = json.loads(proc.stdout)
    assert result["preset"] == "released" and result["network"] == "53-64-64-6 tanh"
    (prop,) = result["properties"]
    assert prop["name"] == "Theta0" and 0.0 <= prop["estimate"]["rate"] <= 1.0
    # The property compiled to the build's action order: outputs 3 and 5 are strafe-left and turn-left.
    assert prop["prove_form"] == "[y3,y5] < [y0,y2,y4]"


def test_an_authors_network_exports_to_onnx(tmp_path):
    check = export_onnx("authors:ft", tmp_path / "ft.onnx")
    assert check["inputs"] == 53 and check["outputs"] == 6 and check["max_abs_diff"] < 1e-5
    cfg = EvalConfig(rooms=("finalEnv",), seeds=(1,), episodes=6, num_envs=6, workers=1, greedy=True,
                     onnx_preset="released")
    via_onnx, via_name = evaluate([str(tmp_path / "ft.onnx")], cfg), evaluate(["authors:ft"], cfg)
    assert via_onnx.episodes["outcome"].equals(via_name.episodes["outcome"])
    assert via_onnx.episodes["steps"].equals(via_name.episodes["steps"])
