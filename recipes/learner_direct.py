"""The authors' learner's engine (`engine = "direct"`): a plain collection loop and a hand-written update.

Per stage: the room's `ResumableEnv`, torch's fused Adam, `fast_ppo.DirectCollector` stepping the
world with the compiled `fast_ppo.FastPolicy`, and `fast_ppo.direct_update`: normalised Monte-Carlo
returns, then `epochs` full-batch gradient steps of `fast_ppo.MCUpdate`. The same algorithm as the
TorchRL learner with `returns = "mc"`, in other float rounding (recipes/fast_ppo.py says where).
See `learner.Learner` for the protocol.
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import TYPE_CHECKING

import torch
from torch import nn

from .fast_ppo import DirectCollector, FastPolicy, MCUpdate, Rollout, direct_update
from .learner import Batch, CheckpointedLearner
from .utils_ppo import ResumableEnv, make_optimizer

if TYPE_CHECKING:
    from .learner import Learner, StagePlan
    from .train_config import TrainConfig


class DirectPPO(CheckpointedLearner):
    """The authors' PPO on one stage without TorchRL's per-call machinery (a `learner.Learner`)."""

    def __init__(self, cfg: TrainConfig, plan: StagePlan, actor_net: nn.Sequential, critic_net: nn.Sequential,
                 previous: Learner | None = None) -> None:
        self.cfg, self.plan = cfg, plan
        self.env = ResumableEnv(plan.room, cfg.num_envs, preset=plan.preset, seed=plan.env_seed,
                                shortest_paths=False)
        self.optim = make_optimizer(actor_net, critic_net, plan.freeze, cfg, freeze_critic=plan.freeze_critic,
                                    previous=None if previous is None else previous.optim, fused=True)
        self.mc_update = MCUpdate(actor_net, critic_net, self.optim, cfg)
        self.policy = FastPolicy(actor_net)  # takes the actor's weights at every batch
        self.batches_left = plan.frames // cfg.frames_per_batch
        self._batches: Iterator[Rollout] | None = None
        self._torch_rng: torch.Tensor | None = None  # a checkpoint's, put back when collection starts

    def collect(self) -> Batch:
        """The next batch, [N rooms, T steps] (the first call starts the collection)."""
        if self._batches is None:
            self._start()
        rollout = next(self._batches)
        self.batches_left -= 1
        return Batch(rollout, rollout.reward, rollout.done, rollout.success, rollout.collision)

    def _start(self) -> None:
        """The collector (it resets the env at its first batch: new episodes, or those `load_state` put back),
        then torch's RNG, as for the TorchRL learner."""
        collector = DirectCollector(self.env, self.policy, frames_per_batch=self.cfg.frames_per_batch,
                                    total_frames=self.plan.frames)
        self._batches = iter(collector)
        if self._torch_rng is not None:
            torch.set_rng_state(self._torch_rng)
        else:
            torch.manual_seed(self.plan.torch_seed)

    def update(self, batch: Batch) -> dict[str, float]:
        """Normalised Monte-Carlo returns, then `cfg.epochs` full-batch gradient steps; the logged means."""
        return direct_update(batch.data, self.mc_update, self.optim, self.cfg)

    def close(self) -> None:
        """Nothing to release: the env goes with its stage."""
