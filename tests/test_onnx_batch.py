"""ONNX actors whose batch dimension is fixed (the default export, VNN-COMP's networks) evaluate as any other."""

import numpy as np
import onnxruntime as ort
import pytest
import torch

from safenav.preset import PAPER
from safenav_recipes.checkpoint import save_checkpoint
from safenav_recipes.evaluation import EvalConfig, check_policy, evaluate, load_policy
from safenav_recipes.policy import mlp

META = {"preset": "paper", "obs_size": PAPER.sensor.obs_size, "n_actions": PAPER.n_actions,
        "hidden": list(PAPER.hidden_layers)}


@pytest.fixture(scope="module")
def actor_files(tmp_path_factory):
    """A checkpoint and its actor exported with a fixed batch of 1 and of 4 (no dynamic axes)."""
    d = tmp_path_factory.mktemp("onnx")
    torch.manual_seed(3)
    actor = mlp(PAPER.sensor.obs_size, PAPER.hidden_layers, PAPER.n_actions).eval()
    save_checkpoint(d / "a.pt", actor=actor, critic=None, meta=META)
    files = {"pt": str(d / "a.pt")}
    for batch in (1, 4):
        path = d / f"fixed{batch}.onnx"
        torch.onnx.export(actor, (torch.zeros(batch, PAPER.sensor.obs_size),), str(path), input_names=["obs"],
                          output_names=["logits"], opset_version=17, dynamo=False)
        files[batch] = str(path)
    return actor, files


def test_the_exported_files_really_have_a_fixed_batch(actor_files):
    _, files = actor_files
    sess = ort.InferenceSession(files[1], providers=["CPUExecutionProvider"])
    assert sess.get_inputs()[0].shape == [1, PAPER.sensor.obs_size]
    with pytest.raises(Exception, match="(?i)invalid dimensions"):
        sess.run(None, {"obs": np.zeros((8, PAPER.sensor.obs_size), np.float32)})


@pytest.mark.parametrize("batch", [1, 4])
def test_a_fixed_batch_actor_gives_the_torch_logits_for_any_row_count(actor_files, batch):
    actor, files = actor_files
    policy = load_policy(check_policy(files[batch]))
    x = np.random.default_rng(0).random((7, PAPER.sensor.obs_size)).astype(np.float32)
    with torch.no_grad():
        want = actor(torch.from_numpy(x)).numpy()
    for rows in (1, 4, 7):
        got = policy(x[:rows])
        assert got.shape == (rows, PAPER.n_actions)
        np.testing.assert_allclose(got, want[:rows], atol=1e-5)


def test_evaluate_runs_a_fixed_batch_actor_like_its_checkpoint(actor_files):
    _, files = actor_files
    cfg = EvalConfig(rooms=("finalEnv",), seeds=(2,), episodes=8, num_envs=8, workers=1, greedy=True)
    via_onnx, via_torch = evaluate([files[1]], cfg), evaluate([files["pt"]], cfg)
    assert via_onnx.episodes["outcome"].equals(via_torch.episodes["outcome"])
    assert via_onnx.episodes["steps"].equals(via_torch.episodes["steps"])
