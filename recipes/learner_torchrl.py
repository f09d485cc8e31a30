"""The artifact's learner (`engine = "torchrl"`): TorchRL's `Collector` and `ClipPPOLoss`.

Per stage: the room's `ResumableEnv`, the stage's Adam (foreach: the arithmetic its results were made
with), TorchRL's `Collector` driving the one-call collection policy, and `utils_ppo.ppo_update`: GAE
once per batch and `epochs` passes of minibatches, or (`returns = "mc"`) the authors' normalised
Monte-Carlo returns and full-batch steps. See `learner.Learner` for the protocol.
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import TYPE_CHECKING

import torch
from tensordict import TensorDictBase
from torch import nn
from torchrl.collectors import Collector

from .learner import Batch, CheckpointedLearner
from .utils_ppo import (
    ResumableEnv,
    collection_policy,
    make_loss,
    make_optimizer,
    ppo_update,
    tensordict_modules,
)

if TYPE_CHECKING:
    from .learner import Learner, StagePlan
    from .train_config import TrainConfig


class TorchRLPPO(CheckpointedLearner):
    """PPO on one stage with TorchRL's collector and loss (a `learner.Learner`)."""

    def __init__(self, cfg: TrainConfig, plan: StagePlan, actor_net: nn.Sequential, critic_net: nn.Sequential,
                 previous: Learner | None = None) -> None:
        self.cfg, self.plan = cfg, plan
        self.env = ResumableEnv(plan.room, cfg.num_envs, preset=plan.preset, seed=plan.env_seed,
                                shortest_paths=False)
        self.optim = make_optimizer(actor_net, critic_net, plan.freeze, cfg, freeze_critic=plan.freeze_critic,
                                    previous=None if previous is None else previous.optim)
        actor, critic = tensordict_modules(actor_net, critic_net)
        self.adv, self.loss = make_loss(actor, critic, cfg)  # the loss keeps the ProbabilisticActor
        self.policy = collection_policy(actor_net)
        self.batches_left = plan.frames // cfg.frames_per_batch
        self.collector: Collector | None = None
        self._batches: Iterator[TensorDictBase] | None = None
        self._torch_rng: torch.Tensor | None = None  # a checkpoint's, put back when collection starts

    def collect(self) -> Batch:
        """The next batch, [N rooms, T steps] (the first call starts the collection)."""
        if self._batches is None:
            self._start()
        data = next(self._batches)
        self.batches_left -= 1
        shape = data.shape  # [N rooms, T steps]
        reward, done, success, collision = (data["next", key].reshape(shape).numpy()
                                            for key in ("reward", "done", "success", "collision"))
        return Batch(data, reward, done, success, collision)

    def _start(self) -> None:
        """The collector (its first reset: new episodes, or those `load_state` put back), then torch's RNG:
        building the collector runs the policy once, which draws from that RNG."""
        self.collector = Collector(self.env, self.policy, frames_per_batch=self.cfg.frames_per_batch,
                                   total_frames=self.plan.frames, auto_register_policy_transforms=False)
        self._batches = iter(self.collector)
        if self._torch_rng is not None:
            torch.set_rng_state(self._torch_rng)
        else:
            torch.manual_seed(self.plan.torch_seed)

    def update(self, batch: Batch) -> dict[str, float]:
        """`cfg.epochs` passes of PPO over the batch; the logged means."""
        return ppo_update(batch.data, self.adv, self.loss, self.optim, self.cfg)

    def close(self) -> None:
        """Shut the collector down (the env stays with the learner until the stage is dropped)."""
        if self.collector is not None:
            self.collector.shutdown()
