"""Export a checkpoint's actor to ONNX (observation in, logits out), checked against torch.

Uses the TorchScript-based exporter (`dynamo=False`), which needs no onnxscript.
The check runs onnxruntime and torch on the same random observations (inside the
observation bounds) and fails if any logit differs by more than `tol`.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from .atomic import atomic_path
from .checkpoint import load_actor

OPSET = 17  # well inside what onnxruntime 1.18+ runs


class ExportMismatch(RuntimeError):
    """The ONNX model's logits do not match the torch actor's."""


def export_onnx(checkpoint: str | Path, out: str | Path, *, samples: int = 1000, tol: float = 1e-5,
                seed: int = 0) -> dict:
    """Write the actor of `checkpoint` to `out` atomically; return the check's numbers."""
    import onnx
    import onnxruntime as ort

    actor, meta = load_actor(checkpoint)
    n_in = int(meta["obs_size"])
    example = torch.zeros(1, n_in)
    out = Path(out)
    with atomic_path(out) as tmp:
        torch.onnx.export(actor, (example,), str(tmp), input_names=["observation"], output_names=["logits"],
                          dynamic_axes={"observation": {0: "batch"}, "logits": {0: "batch"}},
                          opset_version=OPSET, dynamo=False)
        onnx.checker.check_model(str(tmp))
        x = torch.rand(samples, n_in, generator=torch.Generator().manual_seed(seed))
        if meta.get("preset") == "released":  # the signed goal angle lies in [-1, 1]
            x[:, n_in - 2] = x[:, n_in - 2] * 2 - 1
        with torch.no_grad():
            ref = actor(x).numpy()
        sess = ort.InferenceSession(str(tmp), providers=["CPUExecutionProvider"])
        got = sess.run(["logits"], {"observation": x.numpy()})[0]
        diff = float(np.max(np.abs(got - ref)))
        if not diff < tol:
            raise ExportMismatch(f"ONNX logits differ from torch by {diff:.3g} (> {tol:g}); {out} not written")
    return {"onnx": str(out), "checkpoint": str(checkpoint), "opset": OPSET, "inputs": n_in,
            "outputs": int(meta["n_actions"]), "samples": samples, "max_abs_diff": diff}
