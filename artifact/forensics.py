"""What a network's weights say about how it was trained, with no training log.

Two readings, for a checkpoint, an ONNX actor or one of the authors' released networks:

- **Layer norms.** The Frobenius norm of every weight matrix of the actor and the critic. A frozen layer
  keeps the norm it had when it was frozen, while the layers that train on grow: over a run's stage
  checkpoints, the stage after which a layer's norm stops changing is the stage it was frozen at.
- **Duplicated inputs.** Where two beams of a layout point the same way (the `released` layout's last two
  beams both look straight back), their inputs are always equal. The first layer's columns for those inputs
  then get the same gradient at every step, and Adam moves them the same way, so their difference keeps its
  initial value for ever. Under PyTorch's default initialisation of `nn.Linear` (uniform on +-1/sqrt(fan_in))
  that difference follows the triangular law on +-2/sqrt(fan_in): a Kolmogorov-Smirnov test against it tells
  whether a network was trained from default initialisation in that layout. A network made in another
  layout, initialised otherwise or whose columns were edited fails it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from scipy import stats

ALPHA = 0.001
"""Significance level of the duplicated-input test: below it, the columns' difference is not the one default
initialisation leaves (a true default-initialised network fails it once in a thousand)."""


@dataclass(frozen=True)
class Network:
    """The weight matrices of one network, in layer order (numpy, float64)."""

    name: str
    """How the network was named (a path, `authors:tol`, or `<run>/<checkpoint>`)."""
    actor: tuple[np.ndarray, ...]
    """The actor's weight matrices (out x in), input layer first, output layer last."""
    critic: tuple[np.ndarray, ...] | None
    """The critic's, or None (an ONNX actor holds no critic)."""
    preset: str | None
    """The layout it was trained in, where the file says (a checkpoint's meta; the authors' networks)."""
    step: int | None = None
    """The training step it was saved at, where the file says."""
    meta: dict[str, Any] = field(default_factory=dict, compare=False)
    """The checkpoint's meta (empty for the others)."""


@dataclass(frozen=True)
class DuplicateCheck:
    """The duplicated-input test on one network's first layers."""

    pairs: tuple[tuple[int, int], ...]
    """The input indices that are always equal in the layout."""
    max_abs: float
    """Largest |W[:, i] - W[:, j]| over the pairs and the actor's and critic's first layers."""
    std: float
    """Standard deviation of those differences."""
    bound: float
    """2/sqrt(fan_in): the largest difference default initialisation can leave."""
    expected_std: float
    """The triangular law's standard deviation, sqrt(2/3)/sqrt(fan_in)."""
    p_value: float
    """Kolmogorov-Smirnov p-value of the differences against the triangular law."""

    @property
    def consistent(self) -> bool:
        """Whether the network's differences are those default initialisation leaves."""
        return self.max_abs <= self.bound and self.p_value >= ALPHA

    def as_dict(self) -> dict[str, Any]:
        return {"pairs": [list(p) for p in self.pairs], "max_abs": self.max_abs, "std": self.std,
                "bound": self.bound, "expected_std": self.expected_std, "p_value": self.p_value,
                "consistent": self.consistent}


def layer_norms(net: Network) -> dict[str, float]:
    """Frobenius norm of each weight matrix: "actor.0", "actor.1", ... in layer order, then the critic's."""
    out = {f"actor.{k}": float(np.linalg.norm(w)) for k, w in enumerate(net.actor)}
    for k, w in enumerate(net.critic or ()):
        out[f"critic.{k}"] = float(np.linalg.norm(w))
    return out


def duplicated_inputs(preset: str) -> tuple[tuple[int, int], ...]:
    """Pairs of observation indices that are equal in every observation of a layout: the inputs of two beams
    that point the same way (angles equal modulo 360 degrees)."""
    from safenav.preset import get_preset

    sensor = get_preset(preset).sensor
    seen: dict[float, int] = {}
    pairs = []
    for beam, angle in enumerate(sensor.beam_angles_deg):
        a = round(angle % 360.0, 9)
        if a in seen:
            first = seen[a]
            pairs += [(first * sensor.values_per_beam + v, beam * sensor.values_per_beam + v)
                      for v in range(sensor.values_per_beam)]
        else:
            seen[a] = beam
    return tuple(pairs)


def duplicate_check(net: Network, pairs: tuple[tuple[int, int], ...]) -> DuplicateCheck | None:
    """The test of the module docstring over the actor's (and critic's) first layer; None without pairs."""
    if not pairs:
        return None
    firsts = [net.actor[0]] + ([net.critic[0]] if net.critic else [])
    fan_in = firsts[0].shape[1]
    if max(j for _, j in pairs) >= fan_in:
        from .errors import BadInput

        raise BadInput(f"{net.name}: its first layer has {fan_in} inputs, fewer than the layout's")
    diffs = np.concatenate([w[:, i] - w[:, j] for w in firsts for i, j in pairs])
    b = 1.0 / math.sqrt(fan_in)
    law = stats.triang(c=0.5, loc=-2 * b, scale=4 * b)  # the difference of two independent U(-b, b)
    return DuplicateCheck(pairs=pairs, max_abs=float(np.abs(diffs).max()), std=float(diffs.std(ddof=1)),
                          bound=2 * b, expected_std=float(law.std()),
                          p_value=float(stats.kstest(diffs, law.cdf).pvalue))


# -- reading networks --------------------------------------------------------------------


def _linear_weights(state: dict[str, Any], prefix: str = "") -> tuple[np.ndarray, ...]:
    """The 2-D weights of a Sequential's state dict ("0.weight", "2.weight", ...), in layer order."""
    keys = sorted((k for k in state if k.startswith(prefix) and k.endswith(".weight")),
                  key=lambda k: int(k[len(prefix):].split(".")[0]))
    return tuple(np.asarray(state[k].detach().cpu().double().numpy() if hasattr(state[k], "detach") else state[k],
                            dtype=np.float64) for k in keys)


def load_network(source: str | Path) -> Network:
    """A checkpoint (.pt), an ONNX actor (.onnx) or an authors' network (`authors:e2e`, `:tol`, `:ft`)."""
    from safenav_recipes.authors import PRESET, is_authors_name, load_authors_state
    from safenav_recipes.checkpoint import CheckpointError, load_checkpoint

    from .errors import BadInput

    name = str(source)
    try:
        if is_authors_name(name):
            state = load_authors_state(name)
            return Network(name, _linear_weights(state, "actor."), _linear_weights(state, "critic."), PRESET)
        path = Path(name)
        if not path.is_file():
            raise BadInput(f"{name}: no such file (a checkpoint .pt, an ONNX actor .onnx, a run folder, or "
                           "authors:e2e, authors:tol, authors:ft)")
        if path.suffix.lower() == ".onnx":
            return _onnx_network(path)
        data = load_checkpoint(path)
    except CheckpointError as e:
        raise BadInput(str(e)) from None
    meta = dict(data.get("meta", {}))
    critic = data.get("critic")
    return Network(name, _linear_weights(data["actor"]), None if critic is None else _linear_weights(critic),
                   meta.get("preset"), meta.get("step", data.get("step")), meta)


def _onnx_network(path: Path) -> Network:
    """An exported actor: the weight of each Gemm (or MatMul) node, in graph order, as (out x in)."""
    import onnx
    from onnx import numpy_helper

    from .errors import BadInput

    try:
        model = onnx.load(str(path))
    except Exception as e:  # onnx raises DecodeError and others on a damaged file
        raise BadInput(f"{path}: not a readable ONNX model ({type(e).__name__})") from None
    inits = {t.name: numpy_helper.to_array(t) for t in model.graph.initializer}
    weights = []
    for node in model.graph.node:
        if node.op_type not in ("Gemm", "MatMul") or len(node.input) < 2 or node.input[1] not in inits:
            continue
        w = np.asarray(inits[node.input[1]], dtype=np.float64)
        trans_b = next((a.i for a in node.attribute if a.name == "transB"), 0)
        weights.append(w if node.op_type == "Gemm" and trans_b else w.T)
    if not weights:
        raise BadInput(f"{path}: no Gemm or MatMul weights: not an exported actor")
    return Network(str(path), tuple(weights), None, None)


def run_networks(run: str | Path) -> list[Network]:
    """A run folder's stage checkpoints in training order, then its other saved networks (best-k, the
    authors' rule's, last), each named `<run>/<checkpoint>`."""
    from safenav_recipes.run_dir import RunDir

    from .errors import BadInput

    folder = Path(run)
    ckpts = RunDir(folder).path / "checkpoints"
    if not ckpts.is_dir():
        raise BadInput(f"{folder}: not a run folder (no checkpoints/ inside)")
    stages = sorted(ckpts.glob("stage-*.pt"), key=lambda p: int(p.stem.split("-")[1]))
    others = sorted(p for p in ckpts.glob("*.pt") if p not in stages)
    out = []
    for p in [*stages, *others]:
        net = load_network(p)
        out.append(Network(f"{folder.name}/{p.stem}", net.actor, net.critic, net.preset, net.step, net.meta))
    return out


def read(net: Network, preset: str | None = None) -> dict[str, Any]:
    """One network's reading: its norms and its duplicated-input check (in its own layout, or `preset`)."""
    layout = preset or net.preset
    check = duplicate_check(net, duplicated_inputs(layout)) if layout else None
    return {"name": net.name, "preset": layout, "step": net.step, "norms": layer_norms(net),
            "duplicates": None if check is None else check.as_dict()}


def moved(before: Network, after: Network) -> dict[str, float]:
    """Relative change of each weight matrix, ||after - before|| / ||before||."""
    out = {f"actor.{k}": float(np.linalg.norm(b - a) / np.linalg.norm(a))
           for k, (a, b) in enumerate(zip(before.actor, after.actor, strict=True))}
    if before.critic and after.critic:
        out |= {f"critic.{k}": float(np.linalg.norm(b - a) / np.linalg.norm(a))
                for k, (a, b) in enumerate(zip(before.critic, after.critic, strict=True))}
    return out
