"""The paper's networks: an MLP actor (logits over the discrete actions) and a separate critic."""

from __future__ import annotations

from torch import nn


def mlp(n_in: int, hidden: tuple[int, ...], n_out: int) -> nn.Sequential:
    """Linear/Tanh layers: n_in -> hidden[0] -> ... -> n_out (no activation at the end).

    Hidden layer k (0-based) is the pair of modules at indices 2k (Linear) and 2k+1 (Tanh),
    so "freeze the first two hidden layers" means freezing modules 0 and 2.
    """
    layers: list[nn.Module] = []
    width = n_in
    for h in hidden:
        layers += [nn.Linear(width, h), nn.Tanh()]
        width = h
    layers.append(nn.Linear(width, n_out))
    return nn.Sequential(*layers)


def hidden_linear(net: nn.Sequential, k: int) -> nn.Linear:
    """The Linear module of hidden layer k (0-based)."""
    layer = net[2 * k]
    assert isinstance(layer, nn.Linear)
    return layer
