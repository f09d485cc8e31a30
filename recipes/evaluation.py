"""The paper's test protocol: seeded episodes in each room, batched rollouts, per-episode rows, summaries.

Reproducibility rules (docs/evaluation.md explains them):
- Episode e of (room, seed) starts from `draw_spawn(room, default_rng([seed, e]))`: the same
  start and goal for every checkpoint (a paired comparison), whatever the slot or worker.
- Sampled actions use episode e's own uniforms, `default_rng([seed, e, 1])`, one per step,
  mapped through the softmax's inverse CDF: batching does not change which action is drawn.
- Torch actors run in float64 so that the batch composition (which rows share a matmul) cannot
  round a logit differently enough to flip a sampled action.
"""

from __future__ import annotations

import hashlib
import math
import multiprocessing as mp
import os
import queue
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
from scipy import stats

from safenav.preset import Preset, get_preset
from safenav.room import RoomSpec, get_room
from safenav.spawn import Spawn, draw_spawn
from safenav.world import OUTCOME_COLLISION, OUTCOME_NONE, OUTCOME_SUCCESS, OUTCOME_TIMEOUT

from .atomic import atomic_path, write_json, write_text
from .checkpoint import CheckpointError, load_actor, model_file
from .intervals import clopper_pearson
from .protocol import TEST_ROOMS

OUTCOMES = {OUTCOME_SUCCESS: "success", OUTCOME_COLLISION: "collision", OUTCOME_TIMEOUT: "timeout"}
EPISODES_FILE, SUMMARY_CSV, SUMMARY_JSON = "episodes.parquet", "summary.csv", "summary.json"
SUMMARY_FORMAT = "safenav-evaluation-v1"
_AUTO_WORKERS_MIN_EPISODES = 1000  # below this, starting worker processes costs more than it saves


class EvaluationError(ValueError):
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

    @property
    def action_selection(self) -> str:
        return "greedy" if self.greedy else "sample"


# -- room difficulty ----------------------------------------------------------


def room_difficulty(room: RoomSpec | str) -> dict[str, float]:
    """The paper's two difficulty metrics of a room, from its geometry (shapely, via RoomSpec)."""
    return (room if isinstance(room, RoomSpec) else get_room(room)).difficulty()


# -- episodes -----------------------------------------------------------------


def episode_spawn(room: RoomSpec, seed: int, episode: int) -> Spawn:
    """Start and goal of episode `episode` of (room, seed): a function of those alone."""
    return draw_spawn(room, np.random.default_rng([seed, episode]))


def action_uniforms(seed: int, episode: int, n: int) -> np.ndarray:
    """The uniforms episode `episode` of `seed` uses to sample its actions, one per step."""
    return np.random.default_rng([seed, episode, 1]).random(n)


# -- policies -----------------------------------------------------------------


@dataclass(frozen=True)
class PolicySource:
    """A checked actor file: what workers load (picklable, unlike the networks)."""

    path: str
    """File path or reference name (`authors:tol`) as given; also the `checkpoint` column of the results."""
    kind: str
    """"torch" (a safenav checkpoint or a reference network) or "onnx"."""
    preset: str
    """Preset the actor was trained for."""
    obs_size: int
    """Actor input size."""
    n_actions: int
    """Actor output size."""
    sha256: str
    """Hash of the file, so a summary names exactly what it measured."""


Policy = Callable[[np.ndarray], np.ndarray]
"""obs (n, obs_size) float32 -> logits (n, n_actions) float64."""


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _onnx_session(path: str):
    import onnxruntime as ort  # only ONNX evaluations pay for the import

    opts = ort.SessionOptions()
    opts.intra_op_num_threads = 1  # one process per core already
    opts.inter_op_num_threads = 1
    return ort.InferenceSession(path, sess_options=opts, providers=["CPUExecutionProvider"])


def check_policy(path: str | Path, onnx_preset: str = "paper") -> PolicySource:
    """Open an actor file (or a reference name such as `authors:tol`) and check that it fits its preset;
    raise EvaluationError naming what does not."""
    try:
        p = model_file(path)
    except CheckpointError as e:
        raise EvaluationError(str(e)) from None
    if not p.is_file():
        raise EvaluationError(f"{path}: checkpoint not found")
    if p.suffix == ".onnx":
        kind, preset_name = "onnx", onnx_preset
        try:
            sess = _onnx_session(str(p))
        except Exception as e:  # onnxruntime raises its own exception types
            raise EvaluationError(f"{path}: not a readable ONNX model ({type(e).__name__}: {e})") from None
        ins, outs = sess.get_inputs(), sess.get_outputs()
        if len(ins) != 1 or len(ins[0].shape) != 2 or len(outs[0].shape) != 2:
            raise EvaluationError(f"{path}: ONNX actor must map one (batch, obs) input to (batch, actions) logits")
        obs_size, n_actions = ins[0].shape[1], outs[0].shape[1]
        if not isinstance(obs_size, int) or not isinstance(n_actions, int):
            raise EvaluationError(f"{path}: ONNX actor has symbolic sizes {ins[0].shape} -> {outs[0].shape}")
        batch_in, batch_out = ins[0].shape[0], outs[0].shape[0]
        if isinstance(batch_in, int) and (batch_in < 1 or isinstance(batch_out, int) and batch_out != batch_in):
            raise EvaluationError(f"{path}: ONNX actor maps a batch of {batch_in} rows to {batch_out} rows of logits")
    else:
        kind = "torch"
        try:
            _, meta = load_actor(path)
        except CheckpointError as e:
            raise EvaluationError(str(e)) from None
        preset_name, obs_size, n_actions = str(meta["preset"]), int(meta["obs_size"]), int(meta["n_actions"])
    try:
        preset = get_preset(preset_name)
    except ValueError as e:
        raise EvaluationError(f"{path}: {e}") from None
    if obs_size != preset.sensor.obs_size:
        raise EvaluationError(f"{path}: actor takes {obs_size} observations but preset {preset.name!r} "
                              f"produces {preset.sensor.obs_size}")
    if n_actions != preset.n_actions:
        raise EvaluationError(f"{path}: actor has {n_actions} action outputs but preset {preset.name!r} "
                              f"has {preset.n_actions} actions")
    return PolicySource(str(path), kind, preset.name, int(obs_size), int(n_actions), _sha256(p))


def load_policy(source: PolicySource) -> Policy:
    """The actor of `source` as a batch function obs -> logits."""
    if source.kind == "onnx":
        sess = _onnx_session(source.path)
        name = sess.get_inputs()[0].name
        dtype = np.float64 if sess.get_inputs()[0].type == "tensor(double)" else np.float32
        # A fixed batch dimension (commonly 1: the default export, VNN-COMP's networks) is honoured by
        # feeding the model that many rows at a time; a symbolic one takes the whole batch at once.
        batch = sess.get_inputs()[0].shape[0]
        fixed = batch if isinstance(batch, int) else 0

        def onnx_policy(obs: np.ndarray) -> np.ndarray:
            x = obs.astype(dtype, copy=False)
            if not fixed:
                return np.asarray(sess.run(None, {name: x})[0], np.float64)
            n = len(x)
            padded = np.zeros((-(-n // fixed) * fixed, x.shape[1]), dtype)  # whole chunks; pad rows are dropped
            padded[:n] = x
            chunks = [sess.run(None, {name: padded[i:i + fixed]})[0] for i in range(0, len(padded), fixed)]
            return np.concatenate(chunks).astype(np.float64)[:n]

        return onnx_policy

    import torch

    actor, _ = load_actor(source.path)
    actor = actor.double()  # see the module docstring: float64 keeps draws batch-independent
    # load_actor builds policy.mlp (Linear/Tanh). Run it as the same kernels as nn.Linear / nn.Tanh
    # (bit for bit), without the module call overhead, which was half the cost of a 64-row forward.
    layers = [(m.weight.detach(), m.bias.detach()) if isinstance(m, torch.nn.Linear) else None for m in actor]
    linear, tanh = torch.nn.functional.linear, torch.tanh

    def torch_policy(obs: np.ndarray) -> np.ndarray:
        with torch.no_grad():
            x = torch.from_numpy(obs.astype(np.float64))
            for layer in layers:
                x = tanh(x) if layer is None else linear(x, *layer)
            return x.numpy()

    return torch_policy


def select_actions(logits: np.ndarray, uniforms: np.ndarray | None) -> np.ndarray:
    """Greedy (uniforms None: first maximum) or a draw from softmax(logits) by inverse CDF."""
    if uniforms is None:
        return np.argmax(logits, axis=1)
    z = np.exp(logits - logits.max(axis=1, keepdims=True))
    cdf = np.cumsum(z, axis=1)
    cdf /= cdf[:, -1:]
    return np.minimum((uniforms[:, None] >= cdf).sum(axis=1), logits.shape[1] - 1)


# -- batched rollout ----------------------------------------------------------

Job = tuple[int, int, int]
"""(policy id, seed, episode index)."""

_COLUMNS = ("policy", "seed", "episode", "outcome", "steps", "path_length", "shortest_path",
            "final_goal_distance", "episode_return", "start_x", "start_y", "start_yaw", "goal_x", "goal_y")


class _PathCache:
    """Shortest start-goal lengths of one room; the same spawns recur for every checkpoint."""

    def __init__(self, room: RoomSpec):
        from safenav.shortest_path import ShortestPaths

        self.paths = ShortestPaths(room)
        self.cache: dict[tuple[float, ...], float] = {}

    def length(self, start: np.ndarray, goal: np.ndarray) -> float:
        key = (float(start[0]), float(start[1]), float(goal[0]), float(goal[1]))
        if key not in self.cache:
            self.cache[key] = self.paths.length(start, goal)
        return self.cache[key]


def rollout(room: RoomSpec, preset: Preset, policies: dict[int, Policy], jobs: Sequence[Job], *,
            num_envs: int = 64, greedy: bool = False,
            spawn_fn: Callable[[int, int], Spawn] | None = None,
            paths: _PathCache | None = None,
            progress: Callable[[int], None] | None = None,
            stats: dict[str, int] | None = None) -> dict[str, np.ndarray]:
    """Run `jobs` in one batched world of `room`; one row (column arrays) per job, in finishing order.

    Slots are refilled with the next job as episodes end; once the queue is empty a finished slot
    is parked (NavWorld.park: it stands still and costs almost nothing) until the last episode
    ends. `stats`, if given, gains "slot_steps": slots x world steps, parked slots included.
    """
    from safenav.world import NavWorld

    jobs = list(jobs)
    if not jobs:
        return {c: np.zeros(0) for c in _COLUMNS}
    spawn_fn = spawn_fn or (lambda seed, e: episode_spawn(room, seed, e))
    paths = paths or _PathCache(room)
    n = max(1, min(int(num_envs), len(jobs)))
    world = NavWorld([room] * n, preset, lidar="fast", shortest_paths=False)
    max_steps = preset.max_steps
    slot_job = np.full(n, -1, np.int64)
    slot_policy = np.full(n, -1, np.int64)
    uniforms = np.zeros((n, max_steps))
    returns = np.zeros(n)
    rows: dict[str, list] = {c: [] for c in _COLUMNS}
    next_job = 0

    def fill(slots: np.ndarray) -> np.ndarray:
        """Start the next jobs in `slots`, park the rest once the queue is empty; returns the started slots."""
        nonlocal next_job
        start = slots[: max(0, len(jobs) - next_job)]
        spawns = []
        for k in start:
            pid, seed, e = jobs[next_job]
            slot_job[k], slot_policy[k] = next_job, pid
            spawns.append(spawn_fn(seed, e))
            if not greedy:
                uniforms[k] = action_uniforms(seed, e, max_steps)
            next_job += 1
        if len(start):
            world.reset_slots(start, spawns=spawns)
            returns[start] = 0.0
        idle = slots[len(start):]
        if len(idle):
            slot_job[idle], slot_policy[idle] = -1, -1
            world.park(idle)
        return start

    def record(k: int) -> None:
        pid, seed, e = jobs[slot_job[k]]
        start, goal = world.start[k], world.goal[k]
        for c, v in (("policy", pid), ("seed", seed), ("episode", e), ("outcome", int(world.outcome[k])),
                     ("steps", int(world.steps[k])), ("path_length", float(world.path_length[k])),
                     ("shortest_path", paths.length(start[:2], goal)),
                     ("final_goal_distance", float(world.goal_distance[k])),
                     ("episode_return", float(returns[k])), ("start_x", float(start[0])),
                     ("start_y", float(start[1])), ("start_yaw", float(start[2])),
                     ("goal_x", float(goal[0])), ("goal_y", float(goal[1]))):
            rows[c].append(v)

    fill(np.arange(n))
    obs = world.observe()
    logits = np.zeros((n, preset.n_actions))
    rows_of_slot = np.arange(n)
    world_steps = 0
    while (active := slot_job >= 0).any():
        world_steps += 1
        for pid in np.unique(slot_policy[active]):
            mask = slot_policy == pid
            logits[mask] = policies[int(pid)](obs[mask])
        # Parked slots (logits left stale) get an action too; NavWorld ignores it.
        u = None if greedy else uniforms[rows_of_slot, np.minimum(world.steps, max_steps - 1)]
        result = world.step(select_actions(logits, u).astype(np.int64))
        returns += result.reward
        done = np.flatnonzero(world.needs_reset & active)
        if len(done):
            for k in done:
                record(k)
            if progress is not None:
                progress(len(done))
            obs = world.observe(fill(done))  # rescan only the slots that were restarted
        else:
            obs = result.obs
    if stats is not None:
        stats["slot_steps"] = stats.get("slot_steps", 0) + world_steps * n
    dtypes = {"policy": np.int32, "seed": np.int64, "episode": np.int64, "outcome": np.int8, "steps": np.int64}
    return {c: np.asarray(v, dtypes.get(c, np.float64)) for c, v in rows.items()}


# -- workers ------------------------------------------------------------------

_worker_progress: Any = None
_worker_policies: dict[PolicySource, Policy] = {}
_worker_paths: dict[str, _PathCache] = {}


def _init_worker(progress_queue) -> None:
    global _worker_progress
    import torch

    torch.set_num_threads(1)  # one process per core
    _worker_progress = progress_queue


@dataclass(frozen=True)
class _Task:
    room: str
    preset: str
    sources: tuple[PolicySource, ...]
    policy_ids: tuple[int, ...]
    jobs: tuple[Job, ...]
    num_envs: int
    greedy: bool


def _run_task(task: _Task, progress: Callable[[int], None] | None = None) -> tuple[str, dict, dict[str, Any]]:
    room = get_room(task.room)
    policies = {}
    for pid, src in zip(task.policy_ids, task.sources, strict=True):
        if src not in _worker_policies:
            _worker_policies[src] = load_policy(src)
        policies[pid] = _worker_policies[src]
    if task.room not in _worker_paths:
        _worker_paths[task.room] = _PathCache(room)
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
        cols = rollout(room, get_preset(task.preset), policies, task.jobs, num_envs=task.num_envs,
                       greedy=task.greedy, paths=_worker_paths[task.room], progress=progress, stats=stats)
    finally:
        torch.set_num_threads(threads)
    stats["cpu_s"] = time.process_time() - cpu0
    return task.room, cols, stats


# -- evaluation ---------------------------------------------------------------


@dataclass
class EvalResult:
    """Per-episode table, per-(checkpoint, room) summary rows, and what produced them."""

    episodes: pa.Table
    """One row per episode, sorted by (checkpoint, room, seed, episode) in the order given."""
    summary: list[dict[str, Any]]
    """One row per (checkpoint, room), rooms by obstacle area."""
    meta: dict[str, Any] = field(default_factory=dict)
    """What produced them: config, checkpoints with hashes, methods (written to summary.json)."""
    timing: dict[str, float] = field(default_factory=dict)
    """Wall seconds, slot steps (idle slots included) and rollout CPU seconds of this run (not written)."""


def resolve_workers(config: EvalConfig, n_episodes: int) -> int:
    if config.workers > 0:
        return config.workers
    if n_episodes < _AUTO_WORKERS_MIN_EPISODES:
        return 1
    return max(1, min(2, os.cpu_count() or 1))


def evaluate(checkpoints: Sequence[str | Path], config: EvalConfig = EvalConfig(),
             progress: Callable[[int], None] | None = None) -> EvalResult:
    """Evaluate every checkpoint in every room for every seed; all input is checked before any episode runs."""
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
    rooms = [get_room(r) for r in config.rooms]  # RoomFileError names an unknown room
    sources = [check_policy(p, config.onnx_preset) for p in checkpoints]

    workers = resolve_workers(config, len(sources) * len(rooms) * len(config.seeds) * config.episodes)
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
                                       config.num_envs, config.greedy))

    t0 = time.perf_counter()
    parts = _run_tasks(tasks, workers, progress)
    seconds = time.perf_counter() - t0
    episodes = _episode_table([(room, cols) for room, cols, _ in parts], sources, list(map(str, config.rooms)))
    summary = summarize(episodes, sources, rooms, config)
    meta = {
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
    }
    # Timings vary between identical runs, so they stay out of the written summary.
    timing = {"seconds": seconds, "slot_steps": sum(st["slot_steps"] for _, _, st in parts),
              "rollout_cpu_s": sum(st["cpu_s"] for _, _, st in parts)}
    return EvalResult(episodes, summary, meta, timing)


def _run_tasks(tasks: list[_Task], workers: int, progress) -> list[tuple[str, dict, dict[str, Any]]]:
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


def _episode_table(parts, sources: list[PolicySource], room_order: list[str]) -> pa.Table:
    cols: dict[str, list[np.ndarray]] = {c: [] for c in _COLUMNS}
    room_idx = []
    for room, part in parts:
        for c in _COLUMNS:
            cols[c].append(part[c])
        room_idx.append(np.full(len(part["policy"]), room_order.index(room), np.int64))
    data = {c: np.concatenate(v) for c, v in cols.items()}
    rix = np.concatenate(room_idx)
    order = np.lexsort((data["episode"], data["seed"], rix, data["policy"]))
    data = {c: v[order] for c, v in data.items()}
    rix = rix[order]
    success = data["outcome"] == OUTCOME_SUCCESS
    with np.errstate(divide="ignore", invalid="ignore"):
        deviation = (data["path_length"] + data["final_goal_distance"]) / data["shortest_path"]
    names = np.array([s.path for s in sources], dtype=object)
    name_of = {OUTCOME_NONE: "none", **OUTCOMES}
    outcome_names = np.array([name_of[code] for code in range(len(name_of))], dtype=object)  # index: the code
    return pa.table({
        "checkpoint": pa.array(names[data["policy"]], pa.string()),
        "room": pa.array(np.array(room_order, dtype=object)[rix], pa.string()),
        "seed": data["seed"],
        "episode": data["episode"],
        "outcome": pa.array(outcome_names[data["outcome"]], pa.string()),
        "steps": data["steps"],
        "path_length": data["path_length"],
        "shortest_path": data["shortest_path"],
        "final_goal_distance": data["final_goal_distance"],
        "deviation": np.where(success, deviation, np.nan),
        "episode_return": data["episode_return"],
        "start_x": data["start_x"], "start_y": data["start_y"], "start_yaw": data["start_yaw"],
        "goal_x": data["goal_x"], "goal_y": data["goal_y"],
    })


# -- summaries ----------------------------------------------------------------


def rate_ci(k: int, n: int) -> tuple[float, float, float]:
    """Rate k/n and its 95% Clopper-Pearson interval (NaN when n = 0)."""
    if n == 0:
        return math.nan, math.nan, math.nan
    low, high = clopper_pearson(k, n, 0.95)
    return k / n, low, high


def mean_ci(x: np.ndarray) -> tuple[float, float, float]:
    """Mean and its 95% Student t interval (NaN bounds with fewer than two values)."""
    x = np.asarray(x, np.float64)
    x = x[np.isfinite(x)]
    if len(x) == 0:
        return math.nan, math.nan, math.nan
    m = float(x.mean())
    if len(x) < 2:
        return m, math.nan, math.nan
    sem = float(x.std(ddof=1)) / math.sqrt(len(x))
    if sem == 0.0:
        return m, m, m
    lo, hi = stats.t.interval(0.95, len(x) - 1, loc=m, scale=sem)
    return m, float(lo), float(hi)


def summarize(episodes: pa.Table, sources: Sequence[PolicySource], rooms: Sequence[RoomSpec],
              config: EvalConfig) -> list[dict[str, Any]]:
    """One row per (checkpoint, room); rooms ordered by obstacle area, as the paper orders them."""
    ckpt = np.asarray(episodes["checkpoint"].to_pylist(), dtype=object)
    room_col = np.asarray(episodes["room"].to_pylist(), dtype=object)
    outcome = np.asarray(episodes["outcome"].to_pylist(), dtype=object)
    deviation = episodes["deviation"].to_numpy()
    steps = episodes["steps"].to_numpy()
    difficulty = {str(name): room_difficulty(r) for name, r in zip(config.rooms, rooms, strict=True)}
    room_order = sorted(difficulty, key=lambda r: (difficulty[r]["obstacle_area_m2"], r))
    rows = []
    for src in sources:
        for room in room_order:
            sel = (ckpt == src.path) & (room_col == room)
            n = int(sel.sum())
            counts = {o: int((outcome[sel] == o).sum()) for o in ("success", "collision", "timeout")}
            row: dict[str, Any] = {
                "checkpoint": src.path, "checkpoint_sha256": src.sha256, "preset": src.preset,
                "room": room, **difficulty[room],
                "action_selection": config.action_selection,
                "seeds": " ".join(map(str, config.seeds)), "episodes": n,
            }
            for o, k in counts.items():
                rate, lo, hi = rate_ci(k, n)
                row.update({f"{o}es" if o == "success" else f"{o}s": k, f"{o}_rate": rate,
                            f"{o}_ci_low": lo, f"{o}_ci_high": hi})
            dev = deviation[sel & (outcome == "success")]
            m, lo, hi = mean_ci(dev)
            row.update({"deviation_mean": m, "deviation_ci_low": lo, "deviation_ci_high": hi,
                        "deviation_n": int(np.isfinite(dev).sum()),
                        "mean_steps": float(steps[sel].mean()) if n else math.nan})
            rows.append(row)
    return rows


def relabel(result: EvalResult, names: dict[str, str]) -> EvalResult:
    """The same result with each checkpoint (path as given -> new name) renamed in every table.

    A results folder names its checkpoints relative to itself, so its files hold no path of
    the machine that made them and are the same bytes wherever the folder was.
    """
    def name(path: str) -> str:
        return names.get(path, path)

    col = result.episodes.schema.get_field_index("checkpoint")
    renamed = pa.array([name(p) for p in result.episodes.column(col).to_pylist()], pa.string())
    meta = {**result.meta, "checkpoints": [{**c, "path": name(c["path"])} for c in result.meta.get("checkpoints", [])]}
    return EvalResult(result.episodes.set_column(col, "checkpoint", renamed),
                      [{**r, "checkpoint": name(r["checkpoint"])} for r in result.summary], meta, result.timing)


# -- output -------------------------------------------------------------------


def _csv(rows: list[dict[str, Any]]) -> str:
    import csv
    import io

    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=list(rows[0]), lineterminator="\n")
    writer.writeheader()
    for r in rows:
        writer.writerow({k: (repr(v) if isinstance(v, float) else v) for k, v in r.items()})
    return buf.getvalue()


def _json_safe(v):
    if isinstance(v, float) and not math.isfinite(v):
        return None
    if isinstance(v, dict):
        return {k: _json_safe(x) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [_json_safe(x) for x in v]
    return v


def summary_document(result: EvalResult, episodes_sha256: str | None = None) -> dict[str, Any]:
    """The summary as one JSON-ready dict (non-finite numbers become null)."""
    doc = {**result.meta, "summary": result.summary}
    if episodes_sha256 is not None:
        doc["episodes_file"], doc["episodes_sha256"] = EPISODES_FILE, episodes_sha256
    return _json_safe(doc)


def write_results(result: EvalResult, out_dir: str | Path) -> dict[str, Path]:
    """Write episodes.parquet, summary.csv and summary.json into `out_dir`, each atomically."""
    out = Path(out_dir)
    paths = {"episodes": out / EPISODES_FILE, "summary_csv": out / SUMMARY_CSV, "summary_json": out / SUMMARY_JSON}
    with atomic_path(paths["episodes"]) as tmp:
        pq.write_table(result.episodes, tmp)
        digest = _sha256(tmp)
    write_text(paths["summary_csv"], _csv(result.summary))
    # Written last: a summary.json names the episode file (by hash) that it summarises.
    write_json(paths["summary_json"], summary_document(result, digest))
    umask = os.umask(0)
    os.umask(umask)
    for p in paths.values():  # the temporary files were private (mkstemp); results are for reading
        p.chmod(0o666 & ~umask)
    return paths
