"""Named learners: the PPO settings a training run starts from.

`--learner artifact` is `TrainConfig`'s defaults (GAE, 60 rooms, 5 epochs of
1500-sample minibatches; see docs/fidelity.md). `--learner authors` follows the
authors' PPO.py and training scripts. A learner only sets `TrainConfig` fields;
flags given on the command line after it still override single fields, and the
run's config (and its hash) records the resolved values.
"""

from __future__ import annotations

from typing import Any

from .errors import InputError

AUTHORS: dict[str, Any] = {
    # Rooms stepped together. The authors ran ONE stream of 6000 steps per update; 4 rooms x 1500 steps
    # keep a batch of whole 1500-step episodes' length per row and only 4 row ends instead of 1.
    "num_envs": 4,
    # An update every 6000 steps (`update_timestep = 4 x 1500`).
    "frames_per_batch": 6000,
    # Monte-Carlo returns over the batch (gamma 0.99), restarted only at terminal steps (a timeout is not
    # terminal), no bootstrapping at a row's end; normalised over the batch (mean 0, std 1, +1e-7); the critic
    # regresses them; advantage = normalised return - V(s), V from the current critic at every epoch, detached,
    # not normalised again.
    "returns": "mc",
    # 80 epochs, each ONE gradient step on the full batch (no minibatches).
    "epochs": 80, "minibatch": 6000,
    # Actor and critic learning rates: the two parameter groups of one Adam (default betas, no schedule).
    "lr": 3e-4, "critic_lr": 1e-3,
    # Discount of the Monte-Carlo returns; PPO clip epsilon (ratio clipped to [0.8, 1.2]).
    "gamma": 0.99, "clip": 0.2,
    # Entropy bonus weight; weight of the critic's MSE.
    "entropy_coef": 0.01, "value_coef": 0.5,
    # No gradient clipping; no reward scaling: the task's rewards as they are.
    "max_grad_norm": 0.0, "reward_scale": 1.0,
    # One Adam (networks and optimizer state) carried over all stages of a curriculum; frozen parameters stay
    # in it with zero gradients (torch 1.x `zero_grad()`), so its momentum moves them for a few dozen steps.
    "optimizer_scope": "run",
    # The same algorithm without TorchRL's per-call costs: a plain collection loop, a hand-written update.
    "engine": "direct",
    # Their checkpoint rule (train_e2e.py, train_CL.py): save the networks when the success over the last 100 ended
    # episodes (timeouts left out), checked every 100 episodes, is >= 0.70 (E2E) or >= 0.75 (a curriculum) and >= the
    # best so far; the released network is the last one saved (in a curriculum, in its last room).
    "rule_success_e2e": 0.70, "rule_success_curriculum": 0.75,
}
"""The authors' PPO as `TrainConfig` overrides (their PPO.py and training scripts)."""

LEARNERS: dict[str, dict[str, Any]] = {"artifact": {}, "authors": AUTHORS}
"""Learner name -> the `TrainConfig` fields it sets ("artifact": `TrainConfig`'s defaults, nothing overridden)."""


def learner_overrides(name: str) -> dict[str, Any]:
    """The `TrainConfig` fields learner `name` sets, `learner` itself included."""
    if name not in LEARNERS:
        raise InputError(f"unknown learner {name!r}; known learners: {list(LEARNERS)}")
    return {**LEARNERS[name], "learner": name}
