"""PPO-Lagrangian: this artifact's PPO with the per-step cost as a constraint, for safe-RL studies.

The constrained problem is: maximise the return while the mean cost per step (1 for a step with a contact,
0 otherwise; `SafeNavBatchEnv`'s "cost") stays at or under `cost_limit`. Its Lagrangian relaxation trains
PPO on the penalised reward r - lambda * cost and moves the multiplier by projected dual ascent after each
batch, lambda <- max(0, lambda + lambda_lr * (mean cost - cost_limit)) (Ray, Achiam and Amodei, 2019,
"Benchmarking Safe Exploration in Deep RL"). Everything else is `utils_ppo`'s: networks, GAE, the clipped
loss and the update.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import torch
from torchrl.collectors import Collector

from safenav.preset import get_preset
from safenav.torchrl_env import SafeNavBatchEnv

from .train_config import TrainConfig
from .utils_ppo import make_loss, make_models, make_optimizer, ppo_update


@dataclass(frozen=True)
class LagrangianConfig:
    """The constraint and its multiplier."""

    cost_limit: float = 0.0
    """The budget: the mean cost per step the policy may keep (0: no contact at all)."""
    lambda_lr: float = 1.0
    """Step size of the multiplier's dual ascent, per unit of cost above the budget."""
    lambda_init: float = 0.0
    """The multiplier before the first batch."""


def train_lagrangian(room: str, cfg: TrainConfig, lag: LagrangianConfig, batches: int) -> list[dict[str, Any]]:
    """`batches` PPO updates in `room` on the penalised reward; per batch: the multiplier it was trained with,
    the batch's mean cost and return per step, the multiplier after it, and the update's losses."""
    torch.manual_seed(cfg.seed)
    preset = get_preset(cfg.preset)
    actor_net, critic_net, actor, critic = make_models(preset.sensor.obs_size, preset.hidden_layers,
                                                       preset.n_actions)
    adv, loss = make_loss(actor, critic, cfg)
    optim = make_optimizer(actor_net, critic_net, (), cfg)
    env = SafeNavBatchEnv(room, cfg.num_envs, preset=preset, seed=cfg.seed, shortest_paths=False)
    collector = Collector(env, actor, frames_per_batch=cfg.frames_per_batch,
                          total_frames=batches * cfg.frames_per_batch)
    lam, log = lag.lambda_init, []
    for data in collector:
        reward, cost = data["next", "reward"], data["next", "cost"]
        mean_cost = float(cost.mean())
        data["next", "reward"] = reward - lam * cost  # the Lagrangian's reward
        losses = ppo_update(data, adv, loss, optim, cfg)
        log.append({"lambda": lam, "mean_cost": mean_cost, "mean_reward": float(reward.mean()), **losses})
        lam = max(0.0, lam + lag.lambda_lr * (mean_cost - lag.cost_limit))
        log[-1]["lambda_next"] = lam
    collector.shutdown()
    return log
