"""Named learners: the PPO settings a training run starts from.

`--learner artifact` is `TrainConfig`'s defaults (GAE, 60 rooms, 5 epochs of
1500-sample minibatches; see docs/fidelity.md). `--learner authors` follows the
authors' PPO.py and training scripts. A learner only sets `TrainConfig` fields;
flags given on the command line after it still override single fields, and the
run's config (and its hash) records the resolved values.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

from .errors import InputError


@dataclass(frozen=True)
class ArtifactLearner:
    """This artifact's PPO: `TrainConfig`'s defaults, nothing overridden."""


@dataclass(frozen=True)
class AuthorsLearner:
    """The authors' PPO as `TrainConfig` overrides (their PPO.py and training scripts)."""

    num_envs: int = 4
    """Rooms stepped together. The authors ran ONE stream of 6000 steps per update; 4 rooms x 1500 steps
    keep a batch of whole 1500-step episodes' length per row and only 4 row ends instead of 1."""
    frames_per_batch: int = 6000
    """An update every 6000 steps (`update_timestep = 4 x 1500`)."""
    returns: str = "mc"
    """Monte-Carlo returns over the batch (gamma 0.99), restarted only at terminal steps (a timeout is not
    terminal), no bootstrapping at a row's end; normalised over the batch (mean 0, std 1, +1e-7); the critic
    regresses them; advantage = normalised return - V(s), V from the current critic at every epoch, detached,
    not normalised again."""
    epochs: int = 80
    """80 epochs, each ONE gradient step ..."""
    minibatch: int = 6000
    """... on the full batch (no minibatches)."""
    lr: float = 3e-4
    """Actor learning rate (first Adam parameter group)."""
    critic_lr: float = 1e-3
    """Critic learning rate (second group of the same Adam; default betas, no schedule)."""
    gamma: float = 0.99
    """Discount of the Monte-Carlo returns."""
    clip: float = 0.2
    """PPO clip epsilon (ratio clipped to [0.8, 1.2])."""
    entropy_coef: float = 0.01
    """Entropy bonus weight."""
    value_coef: float = 0.5
    """Weight of the critic's MSE."""
    max_grad_norm: float = 0.0
    """No gradient clipping."""
    reward_scale: float = 1.0
    """No reward scaling: the task's rewards as they are."""
    optimizer_scope: str = "run"
    """One Adam (networks and optimizer state) carried over all stages of a curriculum; frozen parameters stay
    in it with zero gradients (torch 1.x `zero_grad()`), so its momentum moves them for a few dozen steps."""


LEARNERS: dict[str, type] = {"artifact": ArtifactLearner, "authors": AuthorsLearner}
"""Learner name -> its settings."""


def learner_overrides(name: str) -> dict[str, Any]:
    """The `TrainConfig` fields learner `name` sets, `learner` itself included."""
    if name not in LEARNERS:
        raise InputError(f"unknown learner {name!r}; known learners: {list(LEARNERS)}")
    return {**asdict(LEARNERS[name]()), "learner": name}
