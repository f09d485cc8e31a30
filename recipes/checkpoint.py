"""Checkpoints: actor, critic and what they were trained for, written atomically.

A checkpoint is a torch file holding a dict with the keys
  "format": CHECKPOINT_FORMAT,
  "meta": {"preset", "obs_size", "n_actions", "hidden", ...training facts},
  "actor", "critic": state dicts of `safenav_recipes.policy.mlp` networks,
  and whatever else the trainer needs to resume ("optimizer", "rng", ...).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import torch
from torch import nn

from .atomic import atomic_path
from .policy import mlp

CHECKPOINT_FORMAT = "safenav-checkpoint-v1"


class CheckpointError(ValueError):
    """A checkpoint file that is missing, corrupted or does not fit."""


def save_checkpoint(path: str | Path, *, actor: nn.Module, critic: nn.Module | None,
                    meta: dict[str, Any], **extra: Any) -> None:
    """Write a checkpoint atomically (an interrupted write leaves the old file intact)."""
    for key in ("preset", "obs_size", "n_actions", "hidden"):
        if key not in meta:
            raise ValueError(f"checkpoint meta needs {key!r}")
    payload = {"format": CHECKPOINT_FORMAT, "meta": dict(meta), "actor": actor.state_dict(),
               "critic": None if critic is None else critic.state_dict(), **extra}
    with atomic_path(path) as tmp, open(tmp, "wb") as f:
        # Through a file object, not a path: torch then names the zip's root "archive" instead of
        # after the (random) temporary file, so the same weights give the same bytes and hash.
        torch.save(payload, f)


def load_checkpoint(path: str | Path) -> dict[str, Any]:
    """Read and check a checkpoint file."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"{path}: checkpoint not found")
    try:
        data = torch.load(path, map_location="cpu", weights_only=False)
    except Exception as e:  # torch raises many kinds on a damaged file
        raise CheckpointError(f"{path}: not a readable checkpoint ({type(e).__name__}: {e})") from None
    if not isinstance(data, dict) or data.get("format") != CHECKPOINT_FORMAT:
        raise CheckpointError(f"{path}: not a {CHECKPOINT_FORMAT} file")
    return data


def build_actor(meta: dict[str, Any]) -> nn.Sequential:
    return mlp(int(meta["obs_size"]), tuple(meta["hidden"]), int(meta["n_actions"]))


def model_file(model: str | Path) -> Path:
    """The file behind a model argument: the vendored file of a reference name (`authors:e2e`,
    `authors:tol`, `authors:ft`; see safenav_recipes.authors), else the path as given.

    Evaluation and verification both resolve their model arguments here and load torch actors with
    `load_actor`, so a reference name works wherever a checkpoint does.
    """
    from .authors import authors_file, is_authors_name

    return authors_file(model) if is_authors_name(model) else Path(model)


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
