"""What learns in a training run: a `Learner`, one per curriculum stage, picked by `TrainConfig.engine`.

`train._train` runs the curriculum: its stages, what each freezes, the logging, the checkpoint rules and
resume. The learning itself is a learner's, made for one stage and driven through five calls:

    learner = learner_class(cfg.engine)(cfg, plan, actor_net, critic_net, previous)
    learner.load_state(checkpoint)   # only when the stage goes on from a checkpoint
    batch = learner.collect()        # one batch of frames_per_batch steps in the stage's room ...
    losses = learner.update(batch)   # ... and PPO's update on it, until the stage's steps are done
    learner.state()                  # what a checkpoint holds of the learner
    learner.close()                  # the stage is over

A learner is one module with one class, registered in `ENGINES` under the name that `engine` takes:
"torchrl" (the artifact's learner, `learner_torchrl.py`) and "direct" (the authors' learner,
`learner_direct.py`). This module imports neither torch nor the simulator: the configuration checks
an engine name against `ENGINES` without loading any learner.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Protocol

if TYPE_CHECKING:
    import numpy as np
    import torch
    from torch import nn

    from safenav.preset import Preset

    from .train_config import TrainConfig

ENGINES: dict[str, str] = {
    "torchrl": "safenav_recipes.learner_torchrl:TorchRLPPO",
    "direct": "safenav_recipes.learner_direct:DirectPPO",
}
"""Engine name (`TrainConfig.engine`) -> "module:Class" of the learner that trains with it.

A new learner is one entry here (the module is imported only by a run that uses it); its name is then a
valid `engine`, and a run's config hash records it as it records every field."""


@dataclass(frozen=True)
class StagePlan:
    """What a learner is made for: one stage of the run, from the step where training goes on in it."""

    preset: Preset
    """The agent: sensor, actions, rewards, episode cap."""
    room: str
    """The stage's room (a shipped name or a room file)."""
    freeze: tuple[int, ...]
    """0-based hidden layers that stay constant during the stage."""
    freeze_critic: bool | None
    """Whether `freeze` applies to the critic too; None = `cfg.freeze_critic`."""
    env_seed: int
    """Seed of the stage's env (`train.stage_env_seed`)."""
    torch_seed: int
    """torch's global seed when the stage starts afresh (`train.stage_torch_seed`)."""
    frames: int
    """Steps the learner collects: the stage's, or what is left of a stage resumed mid-way."""


@dataclass(frozen=True)
class Batch:
    """One collected batch: the outcomes of its steps (the loop's statistics) and the learner's own data."""

    data: Any
    """The batch as the learner's `update` takes it (a TensorDict, a `fast_ppo.Rollout`, ...)."""
    reward: np.ndarray
    """(N rooms, T steps) float32: each step's reward, as the task gives it."""
    done: np.ndarray
    """(N, T) bool: the episode ended at this step (crash, goal or timeout)."""
    success: np.ndarray
    """(N, T) bool: it ended at the goal."""
    collision: np.ndarray
    """(N, T) bool: it ended in a crash."""

    @property
    def steps(self) -> int:
        """Environment steps in the batch (N x T)."""
        return self.reward.size


class Learner(Protocol):
    """PPO on one stage: the stage's env, its optimizer, collection and update.

    Made with `(cfg, plan, actor_net, critic_net, previous)`: the run's config, the `StagePlan`, the run's
    two networks (the loop owns them: it made them, put back a checkpoint's weights and saves them), and
    the previous stage's learner (None for the first stage this process trains), whose optimizer a
    run-wide Adam (`cfg.optimizer_scope == "run"`) carries on. Making it freezes the stage's layers.

    The first `collect()` starts the collection, so that it sees what `load_state` put back; once the
    collection is set up, torch's global RNG is set to the checkpoint's or to `plan.torch_seed`: the
    actions the policy samples and the minibatch order draw from it alone, so a run is the same run
    whether or not it was stopped and resumed.
    """

    optim: torch.optim.Optimizer
    """The stage's optimizer (a run-wide Adam is the same object in every stage)."""

    def __init__(self, cfg: TrainConfig, plan: StagePlan, actor_net: nn.Sequential, critic_net: nn.Sequential,
                 previous: Learner | None) -> None: ...

    def load_state(self, state: dict[str, Any]) -> None:
        """Put back a checkpoint's "optimizer", and its "episodes" and "torch_rng" where it holds them
        (a stage resumed mid-way; a run-wide Adam carried over a stage change comes alone). Before the
        first `collect`; `utils_ppo.TrainingError` when the episodes do not fit the stage's env."""
        ...

    def collect(self) -> Batch:
        """The next `cfg.frames_per_batch` steps in the stage's room, with the networks as they are now."""
        ...

    def update(self, batch: Batch) -> dict[str, float]:
        """PPO's update on `batch`; the logged means (train_logging.CSV_FIELDS' loss columns). A non-finite
        loss raises `utils_ppo.TrainingError` before any optimizer step."""
        ...

    def state(self) -> dict[str, Any]:
        """What a checkpoint holds of the learner, tensors and plain data only: {"optimizer": its
        state_dict, "torch_rng": torch's global RNG state, "episodes": the env's `episode_state()`, whose
        action log is left out once the stage's last batch is collected (no run resumes into it)}."""
        ...

    def close(self) -> None:
        """Release what collection holds (the stage is over, stopped, or its update failed)."""
        ...


class CheckpointedLearner:
    """What the shipped learners share: a stage env (`env`), one Adam (`optim`), the stage's batches still to
    collect (`batches_left`) and a checkpoint's torch RNG state, put back when collection starts; saved and
    restored alike (the keys `Learner.state` names)."""

    env: Any
    optim: Any
    batches_left: int
    _torch_rng: Any = None

    def load_state(self, state: dict[str, Any]) -> None:
        """The checkpoint's optimizer state, and its episodes and torch RNG where it holds them."""
        if "episodes" in state:
            self.env.restore_on_next_reset(state["episodes"])  # the collector's first reset keeps them
        self.optim.load_state_dict(state["optimizer"])
        self._torch_rng = state.get("torch_rng")

    def state(self) -> dict[str, Any]:
        """Adam's state, torch's RNG and the running episodes (see `Learner.state`)."""
        import torch  # here, not at the top: this module imports no torch (see above)

        return {"optimizer": self.optim.state_dict(), "torch_rng": torch.get_rng_state(),
                "episodes": self.env.episode_state(with_actions=self.batches_left > 0)}


def learner_class(engine: str) -> type[Learner]:
    """The learner registered under `engine` in `ENGINES`, its module imported."""
    if engine not in ENGINES:
        raise KeyError(f"no learner is registered for engine {engine!r}; known engines: {list(ENGINES)}")
    module, name = ENGINES[engine].split(":")
    return getattr(importlib.import_module(module), name)
