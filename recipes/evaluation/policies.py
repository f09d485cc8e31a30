"""Which actor is evaluated: a safenav checkpoint, an ONNX file, or one of the authors' named networks
(`authors:tol`), checked against its preset and hashed before any episode runs.

Torch actors run in float64 so that the batch composition (which rows share a matmul) cannot
round a logit differently enough to flip a sampled action.
"""

from __future__ import annotations

import hashlib
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from safenav.preset import get_preset

from ..checkpoint import CheckpointError, existing_model_file, load_actor
from .config import EvaluationError


@dataclass(frozen=True)
class PolicySource:
    """A checked actor file: what workers load (picklable, unlike the networks)."""

    path: str
    """File path or reference name (`authors:tol`) as given; also the `checkpoint` column of the results."""
    kind: str
    """"torch" (a safenav checkpoint or a reference network) or "onnx"."""
    preset: str
    """Preset the actor was trained for."""
    obs_size: int
    """Actor input size."""
    n_actions: int
    """Actor output size."""
    sha256: str
    """Hash of the file, so a summary names exactly what it measured."""


Policy = Callable[[np.ndarray], np.ndarray]
"""obs (n, obs_size) float32 -> logits (n, n_actions) float64."""


def file_sha256(path: str | Path) -> str:
    """Hex SHA-256 of a file's bytes."""
    with open(path, "rb") as f:
        return hashlib.file_digest(f, "sha256").hexdigest()


def _onnx_session(path: str):
    import onnxruntime as ort  # only ONNX evaluations pay for the import

    opts = ort.SessionOptions()
    opts.intra_op_num_threads = 1  # one process per core already
    opts.inter_op_num_threads = 1
    return ort.InferenceSession(path, sess_options=opts, providers=["CPUExecutionProvider"])


def _onnx_sizes(path: str | Path, file: Path) -> tuple[int, int]:
    """(obs_size, n_actions) of an ONNX actor; EvaluationError if it is no (batch, obs) -> (batch, actions) map."""
    try:
        sess = _onnx_session(str(file))
    except Exception as e:  # onnxruntime raises its own exception types
        raise EvaluationError(f"{path}: not a readable ONNX model ({type(e).__name__}: {e})") from None
    ins, outs = sess.get_inputs(), sess.get_outputs()
    if len(ins) != 1 or len(ins[0].shape) != 2 or len(outs[0].shape) != 2:
        raise EvaluationError(f"{path}: ONNX actor must map one (batch, obs) input to (batch, actions) logits")
    obs_size, n_actions = ins[0].shape[1], outs[0].shape[1]
    if not isinstance(obs_size, int) or not isinstance(n_actions, int):
        raise EvaluationError(f"{path}: ONNX actor has symbolic sizes {ins[0].shape} -> {outs[0].shape}")
    batch_in, batch_out = ins[0].shape[0], outs[0].shape[0]
    if isinstance(batch_in, int) and (batch_in < 1 or isinstance(batch_out, int) and batch_out != batch_in):
        raise EvaluationError(f"{path}: ONNX actor maps a batch of {batch_in} rows to {batch_out} rows of logits")
    return obs_size, n_actions


def check_policy(path: str | Path, onnx_preset: str = "paper") -> PolicySource:
    """Open an actor file (or a reference name such as `authors:tol`) and check that it fits its preset;
    raise EvaluationError naming what does not."""
    try:
        p = existing_model_file(path)
    except CheckpointError as e:
        raise EvaluationError(str(e)) from None
    if p.suffix == ".onnx":
        kind, preset_name = "onnx", onnx_preset
        obs_size, n_actions = _onnx_sizes(path, p)
    else:
        kind = "torch"
        try:
            _, meta = load_actor(path)
        except CheckpointError as e:
            raise EvaluationError(str(e)) from None
        preset_name, obs_size, n_actions = str(meta["preset"]), int(meta["obs_size"]), int(meta["n_actions"])
    try:
        preset = get_preset(preset_name)
    except ValueError as e:
        raise EvaluationError(f"{path}: {e}") from None
    if obs_size != preset.sensor.obs_size:
        raise EvaluationError(f"{path}: actor takes {obs_size} observations but preset {preset.name!r} "
                              f"produces {preset.sensor.obs_size}")
    if n_actions != preset.n_actions:
        raise EvaluationError(f"{path}: actor has {n_actions} action outputs but preset {preset.name!r} "
                              f"has {preset.n_actions} actions")
    return PolicySource(str(path), kind, preset.name, int(obs_size), int(n_actions), file_sha256(p))


def load_policy(source: PolicySource) -> Policy:
    """The actor of `source` as a batch function obs -> logits."""
    return _onnx_policy(source.path) if source.kind == "onnx" else _torch_policy(source.path)


def _onnx_policy(path: str) -> Policy:
    sess = _onnx_session(path)
    name = sess.get_inputs()[0].name
    dtype = np.float64 if sess.get_inputs()[0].type == "tensor(double)" else np.float32
    # A fixed batch dimension (commonly 1: the default export, VNN-COMP's networks) is honoured by
    # feeding the model that many rows at a time; a symbolic one takes the whole batch at once.
    batch = sess.get_inputs()[0].shape[0]
    fixed = batch if isinstance(batch, int) else 0

    def onnx_policy(obs: np.ndarray) -> np.ndarray:
        x = obs.astype(dtype, copy=False)
        if not fixed:
            return np.asarray(sess.run(None, {name: x})[0], np.float64)
        n = len(x)
        padded = np.zeros((-(-n // fixed) * fixed, x.shape[1]), dtype)  # whole chunks; pad rows are dropped
        padded[:n] = x
        chunks = [sess.run(None, {name: padded[i:i + fixed]})[0] for i in range(0, len(padded), fixed)]
        return np.concatenate(chunks).astype(np.float64)[:n]

    return onnx_policy


def _torch_policy(path: str) -> Policy:
    import torch

    actor, _ = load_actor(path)
    actor = actor.double()  # see the module docstring: float64 keeps draws batch-independent
    # load_actor builds policy.mlp (Linear/Tanh). Run it as the same kernels as nn.Linear / nn.Tanh
    # (bit for bit), without the module call overhead, which was half the cost of a 64-row forward.
    layers = [(m.weight.detach(), m.bias.detach()) if isinstance(m, torch.nn.Linear) else None for m in actor]
    linear, tanh = torch.nn.functional.linear, torch.tanh

    def torch_policy(obs: np.ndarray) -> np.ndarray:
        with torch.no_grad():
            x = torch.from_numpy(obs.astype(np.float64))
            for layer in layers:
                x = tanh(x) if layer is None else linear(x, *layer)
            return x.numpy()

    return torch_policy
