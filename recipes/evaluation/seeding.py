"""Which episode is which, and which action it takes: the seeding and action-selection rule.

- Episode e of (room, seed) starts from `draw_spawn(room, default_rng([seed, e]))`: the same
  start and goal for every checkpoint (a paired comparison), whatever the slot or worker.
- Sampled actions use episode e's own uniforms, `default_rng([seed, e, 1])`, one per step,
  mapped through the softmax's inverse CDF: batching does not change which action is drawn.
- Greedy selection takes the first most likely action.
"""

from __future__ import annotations

import numpy as np

from safenav.robots import RobotSpec
from safenav.room import RoomSpec
from safenav.spawn import Spawn, draw_spawn


def episode_spawn(room: RoomSpec, seed: int, episode: int, robot: RobotSpec | None = None) -> Spawn:
    """Start and goal of episode `episode` of (room, seed) for `robot` (None: the presets' robot): a function
    of those alone."""
    return draw_spawn(room, np.random.default_rng([seed, episode]), robot)


def action_uniforms(seed: int, episode: int, n: int) -> np.ndarray:
    """The uniforms episode `episode` of `seed` uses to sample its actions, one per step."""
    return np.random.default_rng([seed, episode, 1]).random(n)


def select_actions(logits: np.ndarray, uniforms: np.ndarray | None) -> np.ndarray:
    """Greedy (uniforms None: first maximum) or a draw from softmax(logits) by inverse CDF."""
    if uniforms is None:
        return np.argmax(logits, axis=1)
    z = np.exp(logits - logits.max(axis=1, keepdims=True))
    cdf = np.cumsum(z, axis=1)
    cdf /= cdf[:, -1:]
    return np.minimum((uniforms[:, None] >= cdf).sum(axis=1), logits.shape[1] - 1)
