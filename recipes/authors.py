"""The authors' released networks as reference policies: `authors:e2e`, `authors:tol`, `authors:ft`.

The files live in `authors_nets/` beside this module, as package data (README and MIT licence there). Each is a plain
torch state dict of the authors' ActorCritic; only the actor is used here, as a `policy.mlp` network
in the `released` layout whose outputs are the logits of the authors' softmax.
"""

from __future__ import annotations

import hashlib
from importlib import resources
from pathlib import Path
from typing import Any

import torch
from torch import nn

from .checkpoint import CheckpointError
from .policy import mlp

PREFIX = "authors:"
# setuptools installs this package as plain files, so the folder importlib.resources finds is a
# pathlib.Path: model_file hands the networks to code that opens paths (and onnx checks suffixes).
DATA_DIR: Path = resources.files(__package__) / "authors_nets"
PRESET = "released"
"""The layout the networks were trained in: the build's observation and action order."""

NETWORKS: dict[str, tuple[str, str]] = {
    "authors:e2e": ("PPO_E2E.pth", "a5620d7466ceab86d8ac65a8574f5d6b4b0e7a6bc38c0193a23682964932c320"),
    "authors:tol": ("PPO_TransferLearning.pth", "af6f4b247ded02637e97212f2cde9112abfc0b2c1b0533f5afed2f50ebffa4b2"),
    "authors:ft": ("PPO_FineTuning.pth", "34ebd87d6a41289c90ebac7134c9211469af9952bd841f15c557fb59dda11e6e"),
}
"""Name -> (file in authors_nets/, its sha256)."""


class AuthorsNetError(CheckpointError):
    """An unknown name, or a vendored file that is missing or not what was released."""


def is_authors_name(model: str | Path) -> bool:
    """Whether a model argument names one of the authors' networks (`authors:...`) rather than a file."""
    return str(model).startswith(PREFIX)


def authors_file(name: str | Path) -> Path:
    """The vendored file of `name`; an unknown name gets an error listing the known ones."""
    name = str(name)
    if name not in NETWORKS:
        raise AuthorsNetError(f"unknown reference network {name!r}; known: {', '.join(NETWORKS)}")
    return DATA_DIR / NETWORKS[name][0]


def load_authors_state(name: str | Path) -> dict[str, torch.Tensor]:
    """The raw state dict of `name` (actor and critic), after checking the file's sha256."""
    path, name = authors_file(name), str(name)
    if not path.is_file():
        raise AuthorsNetError(f"{name}: {path} is missing from the installation")
    digest = hashlib.sha256(path.read_bytes()).hexdigest()
    if digest != NETWORKS[name][1]:
        raise AuthorsNetError(f"{name}: {path} has sha256 {digest}, not the released {NETWORKS[name][1]}")
    # weights_only: tensors and containers only, never code from the pickle.
    state = torch.load(path, map_location="cpu", weights_only=True)
    if not isinstance(state, dict):
        raise AuthorsNetError(f"{name}: {path} is not a state dict")
    return state


def load_authors_actor(name: str | Path) -> tuple[nn.Sequential, dict[str, Any]]:
    """The actor of `name` (logits out, eval mode) and a checkpoint-like meta for the `released` preset."""
    from safenav.preset import get_preset

    preset = get_preset(PRESET)
    state, name = load_authors_state(name), str(name)
    actor = mlp(preset.sensor.obs_size, preset.hidden_layers, preset.n_actions)
    weights = {k.removeprefix("actor."): v for k, v in state.items() if k.startswith("actor.")}
    try:
        # The authors' actor is Linear, Tanh, Linear, Tanh, Linear, Softmax: the same module indices
        # as policy.mlp up to the softmax, which the logits leave to the action sampler.
        actor.load_state_dict(weights)
    except RuntimeError as e:
        raise AuthorsNetError(f"{name}: actor weights do not fit the {PRESET} layout: {e}") from None
    meta = {"preset": preset.name, "obs_size": preset.sensor.obs_size, "n_actions": preset.n_actions,
            "hidden": list(preset.hidden_layers), "method": name.removeprefix(PREFIX),
            "source": f"the authors' released network PPO_preTrained/{NETWORKS[name][0]}",
            "sha256": NETWORKS[name][1]}
    return actor.eval(), meta
