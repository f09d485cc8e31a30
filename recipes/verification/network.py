"""Networks as the verifier sees them: affine layers with elementwise activations between.

`Network` is the normal form every analysis here works on:

    z_1 = W_1 x + b_1,  a_1 = act_1(z_1),  ...,  y = W_L a_{L-1} + b_L

Torch `nn.Sequential` models (Linear / Tanh / ReLU / Sigmoid) and ONNX models
(Gemm, MatMul + Add, Tanh, Relu, Sigmoid, Flatten, Identity) are converted into
it; consecutive affine layers are merged, and an identity affine is put between
consecutive activations, so the form always alternates.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from torch import nn

from .errors import VerificationInputError

ACTIVATIONS = ("tanh", "relu", "sigmoid")
_TORCH_ACT = {nn.Tanh: "tanh", nn.ReLU: "relu", nn.Sigmoid: "sigmoid"}
_ONNX_ACT = {"Tanh": "tanh", "Relu": "relu", "Sigmoid": "sigmoid"}
_ONNX_PASS = ("Flatten", "Identity")


@dataclass(frozen=True, eq=False)
class Network:
    """Alternating affine layers and activations, weights in float32."""

    weights: tuple[torch.Tensor, ...]
    """W_k with shape (out, in)."""
    biases: tuple[torch.Tensor, ...]
    """b_k with shape (out,)."""
    activations: tuple[str, ...]
    """act_k after affine k; one fewer than the affine layers."""

    def __post_init__(self) -> None:
        assert len(self.weights) == len(self.biases) == len(self.activations) + 1
        assert all(a in ACTIVATIONS for a in self.activations)

    @property
    def n_in(self) -> int:
        return self.weights[0].shape[1]

    @property
    def n_out(self) -> int:
        return self.weights[-1].shape[0]

    def describe(self) -> str:
        sizes = [str(self.n_in)] + [str(w.shape[0]) for w in self.weights]
        acts = sorted(set(self.activations)) or ["linear"]
        return "-".join(sizes) + " " + "/".join(acts)

    @torch.inference_mode()
    def __call__(self, x: torch.Tensor) -> torch.Tensor:
        """Outputs for a batch of inputs x with shape (B, n_in)."""
        h = x.to(torch.float32)
        for k, (w, b) in enumerate(zip(self.weights, self.biases, strict=True)):
            h = torch.addmm(b, h, w.T)
            if k < len(self.activations):
                h = apply_activation(self.activations[k], h)
        return h


def apply_activation(kind: str, z: torch.Tensor) -> torch.Tensor:
    if kind == "tanh":
        return torch.tanh(z)
    if kind == "relu":
        return torch.relu(z)
    return torch.sigmoid(z)


def _normalise(layers: list[tuple[str, object]], source: str) -> Network:
    """Merge affine runs, put identities between activations: the alternating form."""
    weights: list[np.ndarray] = []
    biases: list[np.ndarray] = []
    acts: list[str] = []
    pending_affine = False  # whether the last element is an affine layer
    width: int | None = None
    for kind, value in layers:
        if kind == "affine":
            w, b = value
            if width is not None and w.shape[1] != width:
                raise VerificationInputError(f"{source}: layer expects {w.shape[1]} inputs but gets {width}")
            if pending_affine:  # (W2 (W1 x + b1) + b2) is one affine layer
                weights[-1], biases[-1] = w @ weights[-1], w @ biases[-1] + b
            else:
                weights.append(w)
                biases.append(b)
            pending_affine, width = True, w.shape[0]
        else:
            if width is None:
                raise VerificationInputError(f"{source}: the network must start with a linear layer")
            if not pending_affine:
                weights.append(np.eye(width))
                biases.append(np.zeros(width))
            acts.append(kind)
            pending_affine = False
    if not weights:
        raise VerificationInputError(f"{source}: no linear layer found")
    if not pending_affine:
        weights.append(np.eye(width))
        biases.append(np.zeros(width))
    return Network(
        tuple(torch.as_tensor(np.asarray(w), dtype=torch.float32).contiguous() for w in weights),
        tuple(torch.as_tensor(np.asarray(b), dtype=torch.float32).contiguous() for b in biases),
        tuple(acts),
    )


def from_torch(model: nn.Module) -> Network:
    """Convert an nn.Sequential (possibly nested) of Linear / Tanh / ReLU / Sigmoid / Flatten / Identity."""
    layers: list[tuple[str, object]] = []
    modules = list(model.modules())[1:] if isinstance(model, nn.Sequential) else [model]
    for m in modules:
        if isinstance(m, nn.Sequential):
            continue
        if isinstance(m, nn.Linear):
            w = m.weight.detach().double().numpy()
            b = m.bias.detach().double().numpy() if m.bias is not None else np.zeros(w.shape[0])
            layers.append(("affine", (w, b)))
        elif type(m) in _TORCH_ACT:
            layers.append((_TORCH_ACT[type(m)], None))
        elif isinstance(m, nn.Flatten | nn.Identity):
            continue
        else:
            raise VerificationInputError(f"unsupported torch module {type(m).__name__}; supported: Linear, Tanh, ReLU, Sigmoid")
    return _normalise(layers, "torch model")


def load_onnx(path: str | Path) -> Network:
    """Convert a single-input, single-output ONNX chain of supported operators."""
    import onnx
    from onnx import numpy_helper

    try:
        model = onnx.load(str(path))
    except Exception as e:  # onnx raises DecodeError, OSError, ...
        raise VerificationInputError(f"{path}: not a readable ONNX model ({e})") from None
    g = model.graph
    consts = {t.name: numpy_helper.to_array(t).astype(np.float64) for t in g.initializer}
    inputs = [i.name for i in g.input if i.name not in consts]
    if len(inputs) != 1 or len(g.output) != 1:
        raise VerificationInputError(f"{path}: need one input and one output, found {len(inputs)} and {len(g.output)}")
    current = inputs[0]
    layers: list[tuple[str, object]] = []

    def const(name: str, op: str) -> np.ndarray:
        if name not in consts:
            raise VerificationInputError(f"{path}: {op} operand {name!r} is not a constant")
        return consts[name]

    for node in g.node:
        op = node.op_type
        attrs = {a.name: onnx.helper.get_attribute_value(a) for a in node.attribute}
        if op == "Constant":
            consts[node.output[0]] = numpy_helper.to_array(attrs["value"]).astype(np.float64)
            continue
        data = [i for i in node.input if i and i not in consts]
        if op not in ("Gemm", "MatMul", "Add", *_ONNX_ACT, *_ONNX_PASS):
            raise VerificationInputError(
                f"{path}: unsupported ONNX operator {op!r} (node {node.name or node.output[0]!r}); "
                "supported: Gemm, MatMul, Add, Tanh, Relu, Sigmoid, Flatten, Identity"
            )
        if data != [current]:
            raise VerificationInputError(f"{path}: node {node.name or op!r} ({op}) does not continue a simple chain")
        if op == "Gemm":
            if attrs.get("transA", 0):
                raise VerificationInputError(f"{path}: Gemm with transA=1 is not supported")
            b = const(node.input[1], op)
            b_in_out = b.T if attrs.get("transB", 0) else b  # Y = alpha * X @ B' + beta * C
            w = float(attrs.get("alpha", 1.0)) * b_in_out.T  # (out, in)
            c = const(node.input[2], op) if len(node.input) > 2 and node.input[2] else np.zeros(w.shape[0])
            layers.append(("affine", (w, np.broadcast_to(c * float(attrs.get("beta", 1.0)), (w.shape[0],)).copy())))
        elif op == "MatMul":
            if node.input[0] != current:
                raise VerificationInputError(f"{path}: MatMul must multiply the data by a constant on the right")
            b = const(node.input[1], op)
            layers.append(("affine", (b.T.copy(), np.zeros(b.shape[1]))))
        elif op == "Add":
            other = node.input[1] if node.input[0] == current else node.input[0]
            c = const(other, op).reshape(-1)
            n = layers[-1][1][0].shape[0] if layers and layers[-1][0] == "affine" else c.shape[0]
            layers.append(("affine", (np.eye(n), np.broadcast_to(c, (n,)).copy())))
        elif op in _ONNX_ACT:
            layers.append((_ONNX_ACT[op], None))
        current = node.output[0]
    if current != g.output[0].name:
        raise VerificationInputError(f"{path}: the chain does not end at the graph output")
    return _normalise(layers, str(path))


def to_onnx(net: Network, path: str | Path) -> None:
    """Write the network as an ONNX chain of Gemm and activation nodes (input "X", output "Y")."""
    import onnx
    from onnx import TensorProto, helper, numpy_helper

    nodes, inits, cur = [], [], "X"
    for k, (w, b) in enumerate(zip(net.weights, net.biases, strict=True)):
        inits += [numpy_helper.from_array(w.numpy(), f"W{k}"), numpy_helper.from_array(b.numpy(), f"B{k}")]
        out = f"Z{k}" if k < len(net.activations) or k < len(net.weights) - 1 else "Y"
        nodes.append(helper.make_node("Gemm", [cur, f"W{k}", f"B{k}"], [out], transB=1))
        cur = out
        if k < len(net.activations):
            op = {v: k2 for k2, v in _ONNX_ACT.items()}[net.activations[k]]
            nodes.append(helper.make_node(op, [cur], [f"A{k}"]))
            cur = f"A{k}"
    graph = helper.make_graph(
        nodes, "safenav_actor", [helper.make_tensor_value_info("X", TensorProto.FLOAT, [None, net.n_in])],
        [helper.make_tensor_value_info("Y", TensorProto.FLOAT, [None, net.n_out])], inits,
    )
    # IR version 8 (onnx 1.10+) so that older onnxruntime builds load the file too.
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 13)], ir_version=8)
    onnx.checker.check_model(model)
    onnx.save(model, str(path))


def load_network(path: str | Path) -> Network:
    """A network from an .onnx file, or from a training checkpoint or a reference name (`authors:e2e`)
    via safenav_recipes.checkpoint."""
    from safenav_recipes.checkpoint import CheckpointError, existing_model_file, load_actor

    try:
        file = existing_model_file(path)
    except CheckpointError as e:
        raise VerificationInputError(str(e)) from None
    if file.suffix.lower() == ".onnx":
        return load_onnx(file)
    try:
        actor, _meta = load_actor(path)
    except CheckpointError as e:
        raise VerificationInputError(str(e)) from None
    return from_torch(actor)
