"""Checkpoints: actor, critic and what they were trained for, written atomically.

A checkpoint is a torch file holding a dict with the keys
  "format": CHECKPOINT_FORMAT,
  "meta": {"preset", "obs_size", "n_actions", "hidden", ...training facts},
  "actor", "critic": state dicts of `safenav_recipes.policy.mlp` networks,
  and whatever else the trainer needs to resume ("optimizer", "torch_rng", "episodes", ...).

Opening a checkpoint never runs code: files are read with `torch.load(weights_only=True)`,
whose unpickler builds only tensors, plain numbers, strings, lists, tuples and dicts and
refuses every other global. What a checkpoint holds besides weights is stored as exactly
that (numpy arrays as tensors of the same dtype, generator states as dicts of ints), and
`save_checkpoint` refuses anything else, so a new file needs no allowlist at all.

Checkpoints written before that change hold the in-flight episode arrays and episode
statistics as numpy arrays. For them, and only while reading, a narrow allowlist is
registered (`LEGACY_NUMPY_GLOBALS`): numpy's array reconstructor, `ndarray`, `dtype` and
the dtype classes of the five numeric dtypes those files hold (float64, float32, int64,
int8, bool). These only allocate an array and fill it with raw bytes; no object dtype,
no callable beyond them. Old files therefore load through the same safe path, tensor for
tensor identical to what they held.
"""

from __future__ import annotations

import re
import zipfile
from collections import OrderedDict
from pathlib import Path
from pickle import UnpicklingError  # the error class only: nothing here unpickles
from typing import Any

import numpy as np
import torch
from torch import nn

from .atomic import atomic_path
from .errors import InputError
from .policy import mlp

CHECKPOINT_FORMAT = "safenav-checkpoint-v1"


LEGACY_NUMPY_GLOBALS: list = [
    np._core.multiarray._reconstruct, np.ndarray, np.dtype,
    np.dtypes.Float64DType, np.dtypes.Float32DType, np.dtypes.Int64DType, np.dtypes.Int8DType,
    np.dtypes.BoolDType,
]
"""What checkpoints written before the all-tensor format need beyond torch's own allowlist (see above)."""


class CheckpointError(InputError):
    """A checkpoint file that is missing, corrupted or does not fit."""


_PLAIN = (str, int, float, bool, type(None))


def check_plain(obj: Any, where: str = "checkpoint") -> None:
    """Raise TypeError unless `obj` is tensors, plain numbers, strings, lists, tuples and dicts only."""
    if isinstance(obj, (*_PLAIN, torch.Tensor)):
        return
    if isinstance(obj, dict):
        for k, v in obj.items():
            if not isinstance(k, _PLAIN):
                raise TypeError(f"{where}: key {k!r} of type {type(k).__name__} is not plain data")
            check_plain(v, f"{where}[{k!r}]")
        return
    if isinstance(obj, (list, tuple)):
        for i, v in enumerate(obj):
            check_plain(v, f"{where}[{i}]")
        return
    raise TypeError(f"{where}: {type(obj).__module__}.{type(obj).__qualname__} is not a tensor or plain data; "
                    "checkpoints hold nothing that needs code to load")


def save_checkpoint(path: str | Path, *, actor: nn.Module | dict, critic: nn.Module | dict | None,
                    meta: dict[str, Any], **extra: Any) -> None:
    """Write a checkpoint atomically (an interrupted write leaves the old file intact).

    `actor` and `critic` are networks or their state dicts (a network kept from earlier in a run).
    """
    for key in ("preset", "obs_size", "n_actions", "hidden"):
        if key not in meta:
            raise ValueError(f"checkpoint meta needs {key!r}")

    def weights(net):
        # A state dict read back from a checkpoint (an OrderedDict) is written as it was read.
        return net.state_dict() if isinstance(net, nn.Module) else net if isinstance(net, OrderedDict) else dict(net)

    payload = {"format": CHECKPOINT_FORMAT, "meta": dict(meta), "actor": weights(actor),
               "critic": None if critic is None else weights(critic), **extra}
    check_plain(payload)  # what loads with weights_only=True and no allowlist, nothing else
    with atomic_path(path) as tmp, open(tmp, "wb") as f:
        # Through a file object, not a path: torch then names the zip's root "archive" instead of
        # after the (random) temporary file, so the same weights give the same bytes and hash.
        torch.save(payload, f)


def load_checkpoint(path: str | Path) -> dict[str, Any]:
    """Read and check a checkpoint file; never runs code from it (module docstring)."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"{path}: checkpoint not found")
    if not zipfile.is_zipfile(path):  # torch.save writes a zip archive; anything else is not ours
        raise CheckpointError(f"{path}: not a readable checkpoint (not a torch.save zip archive)")
    try:
        with torch.serialization.safe_globals(LEGACY_NUMPY_GLOBALS):
            data = torch.load(path, map_location="cpu", weights_only=True)
    except UnpicklingError as e:
        raise CheckpointError(f"{path}: refused: {_refused_what(str(e))}; a {CHECKPOINT_FORMAT} file holds "
                              "only tensors and plain data, and loading never runs code from a file") from None
    except Exception as e:  # torch raises many kinds on a damaged file
        raise CheckpointError(f"{path}: not a readable checkpoint ({type(e).__name__}: {_first_line(e)})") from None
    if not isinstance(data, dict) or data.get("format") != CHECKPOINT_FORMAT:
        raise CheckpointError(f"{path}: not a {CHECKPOINT_FORMAT} file")
    return data


def build_actor(meta: dict[str, Any]) -> nn.Sequential:
    return mlp(int(meta["obs_size"]), tuple(meta["hidden"]), int(meta["n_actions"]))


def model_file(model: str | Path) -> Path:
    """The file behind a model argument: the vendored file of a reference name (`authors:e2e`,
    `authors:tol`, `authors:ft`; see safenav_recipes.authors), else the path as given.

    Evaluation and verification both resolve their model arguments here (through
    `existing_model_file`) and load torch actors with `load_actor`, so a reference name works
    wherever a checkpoint does.
    """
    from .authors import authors_file, is_authors_name

    return authors_file(model) if is_authors_name(model) else Path(model)


def existing_model_file(model: str | Path) -> Path:
    """`model_file(model)`, which must be a file: CheckpointError names the argument otherwise
    (an unknown reference name, a missing path)."""
    file = model_file(model)
    if not file.is_file():
        raise CheckpointError(f"{model}: checkpoint not found")
    return file


def load_actor(path: str | Path) -> tuple[nn.Sequential, dict[str, Any]]:
    """The actor network (logits out) of a checkpoint or a reference name, in eval mode, and its meta."""
    from .authors import is_authors_name, load_authors_actor

    if is_authors_name(path):
        return load_authors_actor(path)
    data = load_checkpoint(path)
    actor = build_actor(data["meta"])
    try:
        actor.load_state_dict(data["actor"])
    except RuntimeError as e:
        raise CheckpointError(f"{path}: actor weights do not fit its meta: {e}") from None
    return actor.eval(), data["meta"]


def model_preset(model: str | Path) -> str | None:
    """The preset a checkpoint or reference network was trained for; None for an ONNX file (no meta)."""
    if model_file(model).suffix.lower() == ".onnx":
        return None
    return str(load_actor(model)[1]["preset"])


def _first_line(e: BaseException) -> str:
    lines = [ln.strip() for ln in str(e).splitlines() if ln.strip()]
    return lines[0] if lines else type(e).__name__


def _refused_what(message: str) -> str:
    """What torch's restricted unpickler refused, in a few words (its own message spans many lines)."""
    m = re.search(r"GLOBAL ([\w.]+)", message)
    if m:
        return f"its pickle asks for {m.group(1)}"
    m = re.search(r"(Unsupported operand \S+|got <class '[^']+'>|Can only \S+ [^,.]+)", message)
    if m:
        return f"its pickle needs more than plain data ({m.group(1)})"
    return "its pickle needs more than plain data"
