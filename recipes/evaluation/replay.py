"""Episodes again, exactly as an evaluation ran them: its settings read back, one episode traced step by step,
and the files of an earlier evaluation brought up to date (exact shortest paths, final poses).

An episode is a function of (room, seed, episode) and of the batched world it ran in: in free motion
the slot and its neighbours change nothing, but PhysX resolves contacts a little differently in
another batch composition (docs/evaluation.md). So a replay rebuilds the evaluation's own task (the
same jobs, slot count and worker split, from its summary.json) and runs it until the traced episodes
have ended: every step until then is the one the evaluation ran.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from safenav.preset import DEFAULT_ROBOT, get_preset
from safenav.robots import load_robot
from safenav.room import get_room

from .config import EvalConfig, EvaluationError
from .files import EPISODES_FILE, SUMMARY_CSV, SUMMARY_JSON, rewrite_results
from .policies import PolicySource, check_policy, file_sha256, load_policy
from .rollout import FINAL_POSE, PathCache, Trace, rollout
from .summary import OUTCOMES, deviation_stats, episode_deviation
from .workers import plan_tasks, resolve_workers


@dataclass(frozen=True)
class EvalSettings:
    """What an evaluation ran: its checkpoints (as named in its files and as found here) and its config."""

    names: tuple[str, ...]
    """The checkpoints as the evaluation's files name them."""
    paths: tuple[str, ...]
    """The same checkpoints as files (or reference names) that can be opened from here."""
    config: EvalConfig


def read_settings(eval_dir: str | Path, study: str | Path | None = None) -> EvalSettings:
    """The settings of the evaluation in `eval_dir` (its summary.json), its checkpoints found and their hashes
    checked; EvaluationError names what does not fit. Rooms and a robot that the results folder `study` (by
    default the one holding eval/<run>/) keeps copies of in its study/ are taken from there."""
    from safenav_artifact.layout import ResultsDir

    eval_dir = Path(eval_dir)
    held = ResultsDir(eval_dir.parent.parent if study is None else study)
    doc = _summary(eval_dir)
    names, paths = [], []
    for c in doc["checkpoints"]:
        found = _find_checkpoint(c["path"], eval_dir)
        if not c["path"].startswith("authors:") and file_sha256(found) != c["sha256"]:
            raise EvaluationError(f"{eval_dir / SUMMARY_JSON}: {found} is not the checkpoint it evaluated "
                                  f"(SHA-256 differs)")
        names.append(c["path"])
        paths.append(str(found))
    onnx = {c["preset"] for c in doc["checkpoints"] if c["kind"] == "onnx"}
    run = doc.get("run", {})
    config = EvalConfig(rooms=tuple(held.room_source(r) for r in doc["rooms"]), seeds=tuple(doc["seeds"]),
                        episodes=int(doc["episodes_per_seed"]), greedy=doc["action_selection"] == "greedy",
                        num_envs=int(run.get("num_envs", 64)), workers=int(run.get("workers", 1)),
                        onnx_preset=onnx.pop() if onnx else "paper", robot=held.robot_source(doc.get("robot")))
    return EvalSettings(tuple(names), tuple(paths), config)


def _summary(eval_dir: Path) -> dict[str, Any]:
    try:
        return json.loads((eval_dir / SUMMARY_JSON).read_text())
    except FileNotFoundError:
        raise EvaluationError(f"{eval_dir}: no {SUMMARY_JSON} (not the folder of an evaluation)") from None
    except json.JSONDecodeError as e:
        raise EvaluationError(f"{eval_dir / SUMMARY_JSON}: not JSON ({e})") from None


def _rows(doc: dict[str, Any], eval_dir: Path) -> list[dict[str, Any]]:
    """summary.json's rows with its nulls back as NaN (JSON has no NaN; summary.csv writes nan) and their keys
    in summary.csv's column order (summary.json sorts them)."""
    try:
        order = (eval_dir / SUMMARY_CSV).read_text().split("\n", 1)[0].split(",")
    except FileNotFoundError:
        order = []
    rank = {k: i for i, k in enumerate(order)}
    return [{k: math.nan if row[k] is None else row[k] for k in sorted(row, key=lambda k: rank.get(k, len(rank)))}
            for row in doc["summary"]]


def _cpu_model() -> str:
    """The CPU's model name (/proc/cpuinfo), or the platform's word for it."""
    import platform

    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor()


def _find_checkpoint(name: str, eval_dir: Path) -> Path | str:
    """A checkpoint named in an evaluation's files: a reference name as it is; a path as given, or relative to
    the results folder that holds eval/<run>/ (how the pipeline names them), or to the evaluation folder."""
    if name.startswith("authors:"):
        return name
    for base in (Path.cwd(), eval_dir.parent.parent, eval_dir):
        if (base / name).is_file():
            return base / name
    raise EvaluationError(f"{eval_dir / SUMMARY_JSON}: checkpoint {name} not found (looked beside the results "
                          f"folder {eval_dir.parent.parent} and in {eval_dir})")


@dataclass
class Replayed:
    """One traced episode: its row (as the evaluation's episode table has it) and every step."""

    row: dict[str, Any]
    trace: Trace


def replay(paths: list[str], config: EvalConfig, room: str, wanted: list[tuple[int, int, int]],
           ) -> dict[tuple[int, int, int], Replayed]:
    """Trace the episodes `wanted` ((checkpoint index, seed, episode)) of `room` as `evaluate(paths, config)`
    runs them: each in its own task of that evaluation, run until the traced episodes have ended."""
    import torch

    # A room by its name or as the config gives it (a shipped name or a room file).
    given = {**{get_room(str(r)).name: str(r) for r in config.rooms}, **{str(r): str(r) for r in config.rooms}}
    if room not in given:
        raise EvaluationError(f"room {room!r} is not one of the evaluation's rooms {list(config.rooms)}")
    room = given[room]
    for _, seed, e in wanted:
        if seed not in config.seeds or not 0 <= e < config.episodes:
            raise EvaluationError(f"seed {seed}, episode {e} is not an episode of the evaluation (seeds "
                                  f"{list(config.seeds)}, episodes 0..{config.episodes - 1})")
    sources = [check_policy(p, config.onnx_preset) for p in paths]
    workers = resolve_workers(config, len(sources) * len(config.rooms) * len(config.seeds) * config.episodes)
    tasks = [t for t in plan_tasks(sources, config, workers) if t.room == room]
    spec = get_room(room)
    out: dict[tuple[int, int, int], Replayed] = {}
    policies: dict[PolicySource, Any] = {}
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # as the evaluation's tasks run
    try:
        for task in tasks:
            mine = [j for j in wanted if j in task.jobs and j not in out]
            if not mine:
                continue
            index = {job: i for i, job in enumerate(task.jobs)}
            traces = {index[j]: Trace() for j in mine}
            for src in task.sources:
                policies.setdefault(src, load_policy(src))
            preset = get_preset(task.preset, robot=task.robot)
            cols = rollout(spec, preset,
                           {pid: policies[src] for pid, src in zip(task.policy_ids, task.sources, strict=True)},
                           task.jobs, num_envs=task.num_envs, greedy=task.greedy, paths=PathCache(spec, preset.robot),
                           traces=traces)
            for j in mine:
                at = np.flatnonzero((cols["policy"] == j[0]) & (cols["seed"] == j[1]) & (cols["episode"] == j[2]))[0]
                row = {c: v[at].item() for c, v in cols.items()}
                row["outcome"] = OUTCOMES[row["outcome"]]
                out[j] = Replayed(row, traces[index[j]])
    finally:
        torch.set_num_threads(threads)
    return out


# -- bringing earlier evaluation files up to date ---------------------------------------------


def eval_folders(folder: str | Path) -> list[Path]:
    """The evaluation folders in `folder`: itself when it holds episodes.parquet, else every eval/*/ of a results
    folder; EvaluationError if there is none."""
    folder = Path(folder)
    if (folder / EPISODES_FILE).is_file():
        return [folder]
    found = sorted(p.parent for p in (folder / "eval").glob(f"*/{EPISODES_FILE}"))
    if not found:
        raise EvaluationError(f"{folder}: no {EPISODES_FILE} here or in {folder / 'eval'}/*/")
    return found


def recompute_shortest_paths(eval_dir: str | Path) -> dict[str, Any]:
    """Recompute the shortest path of every episode of `eval_dir` from its stored start and goal (no simulation),
    and with them each deviation and the summary's deviation fields; everything else is kept as it is.

    Returns what changed: episodes whose shortest path changed (and by how much), rows whose deviation mean
    moved, and the successes that had no finite shortest path before.
    """
    eval_dir = Path(eval_dir)
    table = pq.read_table(eval_dir / EPISODES_FILE)
    doc = _summary(eval_dir)
    rooms = np.asarray(table["room"].to_pylist(), dtype=object)
    sx, sy, gx, gy = (table[c].to_numpy() for c in ("start_x", "start_y", "goal_x", "goal_y"))
    new = np.empty(len(rooms))
    from safenav_artifact.layout import ResultsDir

    held = ResultsDir(eval_dir.parent.parent)
    robot = load_robot(held.robot_source(doc.get("robot")) or DEFAULT_ROBOT)
    for room in np.unique(rooms):
        cache = PathCache(get_room(held.room_source(str(room))), robot)
        for i in np.flatnonzero(rooms == room):
            new[i] = cache.length(np.array([sx[i], sy[i]]), np.array([gx[i], gy[i]]))
    old = table["shortest_path"].to_numpy()
    outcome = np.asarray(table["outcome"].to_pylist(), dtype=object)
    success = outcome == "success"
    old_dev = table["deviation"].to_numpy()
    dev = episode_deviation(success, table["path_length"].to_numpy(), table["final_goal_distance"].to_numpy(), new)
    for name, values in (("shortest_path", new), ("deviation", dev)):
        table = table.set_column(table.schema.get_field_index(name), name, pa.array(values, pa.float64()))
    ckpt = np.asarray(table["checkpoint"].to_pylist(), dtype=object)
    rows, moved = [], []
    for row in _rows(doc, eval_dir):
        sel = (ckpt == row["checkpoint"]) & (rooms == row["room"]) & success
        stats = deviation_stats(dev[sel])
        before = {k: row.get(k) for k in stats}
        # The field order a new evaluation writes: the deviation fields, then mean_steps.
        rest = {k: v for k, v in row.items() if k not in stats and k != "mean_steps"}
        rows.append({**rest, **stats, "mean_steps": row["mean_steps"]})
        if not (before["deviation_mean"] == stats["deviation_mean"]
                or (math.isnan(before["deviation_mean"]) and math.isnan(stats["deviation_mean"]))):
            moved.append({"checkpoint": row["checkpoint"], "room": row["room"], "before": before["deviation_mean"],
                          "after": stats["deviation_mean"], "n_before": before["deviation_n"],
                          "n_after": stats["deviation_n"]})
    changed = ~((old == new) | (np.isnan(old) & np.isnan(new)))
    finite = np.isfinite(old) & np.isfinite(new)
    rewrite_results(eval_dir, table, rows, {k: v for k, v in doc.items() if k not in ("summary", "episodes_sha256")})
    return {"folder": str(eval_dir), "episodes": len(new), "paths_changed": int(changed.sum()),
            "infinite_before": int((~np.isfinite(old)).sum()), "infinite_after": int((~np.isfinite(new)).sum()),
            "successes_without_path_before": int((success & ~np.isfinite(old)).sum()),
            "successes_with_zero_deviation_before": int((success & (old_dev == 0.0)).sum()),
            "largest_shortening_m": float(np.max(old[finite] - new[finite], initial=0.0)),
            "mean_relative_shortening": float(np.mean((old[finite] - new[finite]) / old[finite])) if finite.any()
            else 0.0,
            "rows_moved": moved}


class FillError(EvaluationError):
    """A rerun of an evaluation did not meet its recorded episodes, so its final poses are not written."""


SAME_EPISODE_M = 0.01
"""A rerun episode is the recorded one when its outcome and step count are equal and its path length is
within this many metres (another CPU type rounds PhysX's contacts differently: ~1e-6..1e-3 m)."""
_KEYS = ("checkpoint", "room", "seed", "episode", "start_x", "start_y", "start_yaw", "goal_x", "goal_y")


def fill_final_poses(eval_dir: str | Path, progress=None) -> dict[str, Any]:
    """Add the final pose of every episode to the evaluation in `eval_dir` by running it again with its own
    settings (checkpoints, rooms, seeds, slot count, worker split).

    Each rerun episode must start where the recorded one did (FillError otherwise, and nothing is
    written). Its final pose is written where it is the recorded episode: bit for bit on the CPU type
    that made the evaluation; elsewhere, the same outcome and step count and a path length within
    SAME_EPISODE_M. An episode that went another way in the rerun gets no final pose (NaN). summary.json
    records how many of each (key `final_poses`). A folder that has final poses is left as it is, so an
    interrupted fill of many folders resumes where it stopped.
    """
    from .run import evaluate

    eval_dir = Path(eval_dir)
    table = pq.read_table(eval_dir / EPISODES_FILE)
    if all(c in table.column_names for c in FINAL_POSE):
        return {"folder": str(eval_dir), "filled": False, "episodes": table.num_rows}
    settings = read_settings(eval_dir)
    result = evaluate(list(settings.paths), settings.config, progress=progress)
    names = dict(zip(settings.paths, settings.names, strict=True))
    again = result.episodes.set_column(0, "checkpoint", pa.array(
        [names[p] for p in result.episodes["checkpoint"].to_pylist()], pa.string()))
    if table.num_rows != again.num_rows:
        raise FillError(f"{eval_dir}: {table.num_rows} recorded episodes, {again.num_rows} in the rerun")
    for col in _KEYS:
        a, b = table[col].to_numpy(zero_copy_only=False), again[col].to_numpy(zero_copy_only=False)
        bad = np.flatnonzero(a != b)
        if len(bad):
            raise FillError(f"{eval_dir}: row {bad[0]} of the rerun is another episode ({col}: recorded "
                            f"{a[bad[0]]!r}, rerun {b[bad[0]]!r}); no final poses written")
    exact = np.ones(table.num_rows, bool)
    for col in table.column_names:
        if col in again.column_names:
            a, b = table[col].to_numpy(zero_copy_only=False), again[col].to_numpy(zero_copy_only=False)
            exact &= ((a == b) | (np.isnan(a) & np.isnan(b))) if a.dtype.kind == "f" else a == b
    same = ((table["outcome"].to_numpy(zero_copy_only=False) == again["outcome"].to_numpy(zero_copy_only=False))
            & (table["steps"].to_numpy() == again["steps"].to_numpy())
            & (np.abs(table["path_length"].to_numpy() - again["path_length"].to_numpy()) <= SAME_EPISODE_M))
    same |= exact
    for c in FINAL_POSE:
        table = table.append_column(c, pa.array(np.where(same, again[c].to_numpy(), np.nan), pa.float64()))
    doc = _summary(eval_dir)
    record = {"source": "a rerun of this evaluation's episodes with its settings", "cpu": _cpu_model(),
              "episodes": table.num_rows, "bit_identical": int(exact.sum()), "same_episode": int((same & ~exact).sum()),
              "diverged_without_pose": int((~same).sum()),
              "same_episode_rule": f"outcome and steps equal, path length within {SAME_EPISODE_M} m"}
    meta = {k: v for k, v in doc.items() if k not in ("summary", "episodes_sha256")}
    rewrite_results(eval_dir, table, _rows(doc, eval_dir), {**meta, "final_poses": record})
    return {"folder": str(eval_dir), "filled": True, **record, "seconds": result.timing["seconds"]}


def final_pose_columns_missing(eval_dir: str | Path) -> bool:
    """Whether the evaluation in `eval_dir` was recorded without final poses."""
    names = pq.read_schema(Path(eval_dir) / EPISODES_FILE).names
    return not all(c in names for c in FINAL_POSE)


__all__ = ["EvalSettings", "FillError", "Replayed", "eval_folders", "fill_final_poses", "final_pose_columns_missing",
           "read_settings", "recompute_shortest_paths", "replay"]
