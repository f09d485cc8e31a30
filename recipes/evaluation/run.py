"""The evaluation end to end: check all input, split the work, run it, and assemble the table,
the summary and the record of how they were made."""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import pyarrow as pa

from safenav.robots import load_robot
from safenav.room import get_room

from .config import EvalConfig, check_request
from .files import SUMMARY_FORMAT
from .policies import PolicySource, check_policy
from .summary import episode_table, summarize
from .workers import plan_tasks, resolve_workers, run_tasks


@dataclass
class EvalResult:
    """Per-episode table, per-(checkpoint, room) summary rows, and what produced them."""

    episodes: pa.Table
    """One row per episode, sorted by (checkpoint, room, seed, episode) in the order given."""
    summary: list[dict[str, Any]]
    """One row per (checkpoint, room), rooms by obstacle area."""
    meta: dict[str, Any] = field(default_factory=dict)
    """What produced them: config, checkpoints with hashes, methods (written to summary.json)."""
    timing: dict[str, Any] = field(default_factory=dict)
    """Wall seconds, slot steps (idle slots included) and rollout CPU seconds of this run, and each task's
    rollout stats ("tasks": room, setup, steady and tail times; see `rollout`) (not written)."""


_DEFAULT_CONFIG = EvalConfig()  # frozen: one shared default is safe


def evaluate(checkpoints: Sequence[str | Path], config: EvalConfig = _DEFAULT_CONFIG,
             progress: Callable[[int], None] | None = None) -> EvalResult:
    """Evaluate every checkpoint in every room for every seed; all input is checked before any episode runs."""
    check_request(checkpoints, config)
    rooms = [get_room(r) for r in config.rooms]  # RoomFileError names an unknown room
    sources = [check_policy(p, config.onnx_preset) for p in checkpoints]

    workers = resolve_workers(config, len(sources) * len(rooms) * len(config.seeds) * config.episodes)
    tasks = plan_tasks(sources, config, workers)
    t0 = time.perf_counter()
    parts = run_tasks(tasks, workers, progress)
    seconds = time.perf_counter() - t0
    episodes = episode_table([(room, cols) for room, cols, _ in parts], sources, list(map(str, config.rooms)))
    summary = summarize(episodes, sources, rooms, config)
    # Timings vary between identical runs, so they stay out of the written summary.
    timing = {"seconds": seconds, "slot_steps": sum(st["slot_steps"] for _, _, st in parts),
              "rollout_cpu_s": sum(st["cpu_s"] for _, _, st in parts),
              "tasks": [{"room": room, **st} for room, _, st in parts]}
    return EvalResult(episodes, summary, _meta(config, sources, workers), timing)


def _meta(config: EvalConfig, sources: list[PolicySource], workers: int) -> dict[str, Any]:
    """How the results were made, as summary.json records it: the config, the checkpoints and the rules."""
    return {
        "format": SUMMARY_FORMAT,
        "action_selection": config.action_selection,
        "seeds": list(config.seeds),
        "episodes_per_seed": config.episodes,
        "rooms": list(map(str, config.rooms)),
        "checkpoints": [asdict(s) for s in sources],
        "spawn_rule": "episode e of (room, seed): draw_spawn(room, numpy.random.default_rng([seed, e]))",
        "action_draws": "softmax inverse CDF with numpy.random.default_rng([seed, e, 1]).random(max_steps)",
        "rate_ci": "95% Clopper-Pearson (scipy.stats.binomtest(...).proportion_ci(method='exact'))",
        "deviation": "(path_length + final_goal_distance) / shortest_path over successful episodes",
        "deviation_ci": "95% Student t interval of the mean (scipy.stats.t)",
        "run": {"num_envs": config.num_envs, "workers": workers},
        # Named, never a path: a study's robot folder is found again in its results folder's study/.
        **({} if config.robot is None else {"robot": load_robot(config.robot).name}),
    }
