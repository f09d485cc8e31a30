"""What an evaluation is asked to do, and the rule that all of it is checked before any episode runs."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..protocol import TEST_ROOMS


class EvaluationError(InputError):
    """Input the evaluation cannot use; the message names the file and what does not fit."""


@dataclass(frozen=True)
class EvalConfig:
    """What to evaluate and how."""

    rooms: tuple[str, ...] = TEST_ROOMS
    """Room names (or room file paths), in output order."""
    seeds: tuple[int, ...] = (0, 1, 2)
    """Evaluation seeds; each gives its own set of episodes."""
    episodes: int = 1000
    """Episodes per (room, seed)."""
    greedy: bool = False
    """Take the most likely action instead of sampling from the policy (the authors sampled)."""
    num_envs: int = 64
    """Room slots stepped together in one world."""
    workers: int = 0
    """Worker processes; 0 = automatic (2 cores when there is enough work, else in-process)."""
    onnx_preset: str = "paper"
    """Preset for ONNX actors, which carry no meta of their own."""
    robot: str | None = None
    """The robot: a shipped robot's name or a robot folder (safenav.robots); None = the preset's robot.
    Left out of what the evaluation records when None, so earlier results keep their records."""

    @property
    def action_selection(self) -> str:
        return "greedy" if self.greedy else "sample"


def check_request(checkpoints: Sequence[str | Path], config: EvalConfig) -> None:
    """Raise EvaluationError naming the first setting of `config`, or the checkpoint list, that cannot be used.

    The rooms and the checkpoint files themselves are checked when they are opened, still before
    any episode runs.
    """
    if config.episodes < 1:
        raise EvaluationError(f"episodes must be at least 1, got {config.episodes}")
    if not config.seeds:
        raise EvaluationError("no evaluation seeds given")
    bad = [s for s in config.seeds if isinstance(s, bool) or not isinstance(s, int | np.integer) or s < 0]
    if bad:
        raise EvaluationError(f"evaluation seeds must be integers >= 0, got {bad}")
    if len(set(config.seeds)) != len(config.seeds):  # a repeated seed repeats its episodes exactly
        raise EvaluationError(f"an evaluation seed is listed twice: {list(config.seeds)}")
    if not config.rooms:
        raise EvaluationError("no rooms given")
    if not checkpoints:
        raise EvaluationError("no checkpoints given")
    if len(set(map(str, checkpoints))) != len(checkpoints):
        raise EvaluationError("a checkpoint is listed twice")
    if len(set(map(str, config.rooms))) != len(config.rooms):
        raise EvaluationError("a room is listed twice")
    if config.num_envs < 1:
        raise EvaluationError(f"num_envs must be at least 1, got {config.num_envs}")
    if config.workers < 0:
        raise EvaluationError(f"workers must be at least 0 (0 = automatic), got {config.workers}")
