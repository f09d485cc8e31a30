"""Where episodes run: the work split into tasks, run in-process or in worker processes.

Results do not depend on the split: every episode's spawn and action draws are its own (see
`.seeding`), and the episode table is sorted afterwards. Each worker process builds its own
SAPIEN scenes (they do not survive fork) and keeps one thread per core.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import queue
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

from safenav.preset import get_preset
from safenav.room import get_room

from .config import EvalConfig
from .policies import Policy, PolicySource, load_policy
from .rollout import Job, PathCache, rollout

_AUTO_WORKERS_MIN_EPISODES = 1000  # below this, starting worker processes costs more than it saves

Part = tuple[str, dict, dict[str, Any]]
"""What a task returns: (room, rollout columns, stats with "slot_steps" and "cpu_s")."""

_worker_progress: Any = None
_worker_policies: dict[PolicySource, Policy] = {}
_worker_paths: dict[tuple[str, str | None], PathCache] = {}


@dataclass(frozen=True)
class _Task:
    room: str
    preset: str
    sources: tuple[PolicySource, ...]
    policy_ids: tuple[int, ...]
    jobs: tuple[Job, ...]
    num_envs: int
    greedy: bool
    robot: str | None = None
    """The robot (a name or a folder); None = the preset's."""


def resolve_workers(config: EvalConfig, n_episodes: int) -> int:
    """The worker count `config` asks for; automatic (0): 1 for small work, else up to 2 cores."""
    if config.workers > 0:
        return config.workers
    if n_episodes < _AUTO_WORKERS_MIN_EPISODES:
        return 1
    return max(1, min(2, os.cpu_count() or 1))


def plan_tasks(sources: Sequence[PolicySource], config: EvalConfig, workers: int) -> list[_Task]:
    """One task per (room, preset, worker): every policy of that preset, every seed and episode."""
    tasks = []
    for room_name in config.rooms:
        for preset in sorted({s.preset for s in sources}):
            pids = tuple(i for i, s in enumerate(sources) if s.preset == preset)
            jobs = [(pid, seed, e) for pid in pids for seed in config.seeds for e in range(config.episodes)]
            # Interleaved shares keep the workers' loads alike; results do not depend on the split.
            for w in range(workers):
                share = tuple(jobs[w::workers])
                if share:
                    tasks.append(_Task(str(room_name), preset, tuple(sources[i] for i in pids), pids, share,
                                       config.num_envs, config.greedy, config.robot))
    return tasks


def _init_worker(progress_queue) -> None:
    global _worker_progress
    import torch

    torch.set_num_threads(1)  # one process per core
    _worker_progress = progress_queue


def _run_task(task: _Task, progress: Callable[[int], None] | None = None) -> Part:
    room = get_room(task.room)
    policies = {}
    for pid, src in zip(task.policy_ids, task.sources, strict=True):
        if src not in _worker_policies:
            _worker_policies[src] = load_policy(src)
        policies[pid] = _worker_policies[src]
    preset = get_preset(task.preset, robot=task.robot)
    if (task.room, task.robot) not in _worker_paths:
        _worker_paths[task.room, task.robot] = PathCache(room, preset.robot)
    if progress is None and _worker_progress is not None:
        progress = _worker_progress.put
    import torch

    # Torch's idle OpenMP threads spin and steal the core from PhysX and the lidar:
    # a 64-row forward took 8x longer with 2 threads than with 1.
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    stats: dict[str, Any] = {}
    cpu0 = time.process_time()
    try:
        cols = rollout(room, preset, policies, task.jobs, num_envs=task.num_envs, greedy=task.greedy,
                       paths=_worker_paths[task.room, task.robot], progress=progress, stats=stats)
    finally:
        torch.set_num_threads(threads)
    stats["cpu_s"] = time.process_time() - cpu0
    return task.room, cols, stats


def run_tasks(tasks: list[_Task], workers: int, progress: Callable[[int], None] | None) -> list[Part]:
    """Every task's part, in task order; `progress` hears of finished episodes from every worker."""
    if workers <= 1:
        return [_run_task(t, progress) for t in tasks]
    ctx = mp.get_context("spawn")  # SAPIEN scenes do not survive fork; each worker builds its own
    q = ctx.Queue()
    with ctx.Pool(workers, initializer=_init_worker, initargs=(q,)) as pool:
        pending = pool.map_async(_run_task, tasks, chunksize=1)
        while not pending.ready():
            try:
                n = q.get(timeout=0.2)
            except queue.Empty:
                continue
            if progress is not None:
                progress(n)
        parts = pending.get()
    while progress is not None:
        try:
            progress(q.get_nowait())
        except queue.Empty:
            break
    return parts
