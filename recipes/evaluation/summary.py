"""What the episodes say: the per-episode table and one summary row per (checkpoint, room).

- Rates (success, collision, timeout) come with 95% Clopper-Pearson intervals.
- Deviation is (path_length + final_goal_distance) / shortest_path, over successful episodes,
  with a 95% Student t interval of its mean. A successful episode without a finite positive
  shortest path has no deviation (NaN, never 0 or inf); its row counts it (`deviation_missing`)
  and the mean leaves it out.
- Rooms are ordered by obstacle area, as the paper orders them (`RoomSpec.difficulty`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
import pyarrow as pa
from scipy import stats

from safenav.room import RoomSpec, get_room
from safenav.world import OUTCOME_COLLISION, OUTCOME_NONE, OUTCOME_SUCCESS, OUTCOME_TIMEOUT

from ..intervals import clopper_pearson
from .config import EvalConfig
from .policies import PolicySource
from .rollout import COLUMNS

OUTCOMES = {OUTCOME_SUCCESS: "success", OUTCOME_COLLISION: "collision", OUTCOME_TIMEOUT: "timeout"}


def room_difficulty(room: RoomSpec | str) -> dict[str, float]:
    """The paper's two difficulty metrics of a room (a RoomSpec or a room name): `RoomSpec.difficulty`."""
    return (room if isinstance(room, RoomSpec) else get_room(room)).difficulty()


def episode_table(parts: Sequence[tuple[str, dict[str, np.ndarray]]], sources: Sequence[PolicySource],
                  room_order: list[str]) -> pa.Table:
    """One row per episode from the rollouts' (room, columns), sorted by (checkpoint, room, seed, episode)
    in the order given, with outcome names and the deviation of successful episodes."""
    cols: dict[str, list[np.ndarray]] = {c: [] for c in COLUMNS}
    room_idx = []
    for room, part in parts:
        for c in COLUMNS:
            cols[c].append(part[c])
        room_idx.append(np.full(len(part["policy"]), room_order.index(room), np.int64))
    data = {c: np.concatenate(v) for c, v in cols.items()}
    rix = np.concatenate(room_idx)
    order = np.lexsort((data["episode"], data["seed"], rix, data["policy"]))
    data = {c: v[order] for c, v in data.items()}
    rix = rix[order]
    deviation = episode_deviation(data["outcome"] == OUTCOME_SUCCESS, data["path_length"],
                                  data["final_goal_distance"], data["shortest_path"])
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
        "deviation": deviation,
        "episode_return": data["episode_return"],
        "start_x": data["start_x"], "start_y": data["start_y"], "start_yaw": data["start_yaw"],
        "goal_x": data["goal_x"], "goal_y": data["goal_y"],
        "final_x": data["final_x"], "final_y": data["final_y"], "final_yaw": data["final_yaw"],
    })


def episode_deviation(success: np.ndarray, path_length: np.ndarray, final_goal_distance: np.ndarray,
                      shortest_path: np.ndarray) -> np.ndarray:
    """(path_length + final_goal_distance) / shortest_path for successful episodes with a finite positive
    shortest path; NaN for every other episode (a missing path never turns into a deviation of 0)."""
    sp = np.asarray(shortest_path, np.float64)
    ok = np.asarray(success, bool) & np.isfinite(sp) & (sp > 0)
    out = np.full(len(sp), np.nan)
    out[ok] = (np.asarray(path_length)[ok] + np.asarray(final_goal_distance)[ok]) / sp[ok]
    return out


def rate_ci(k: int, n: int) -> tuple[float, float, float]:
    """Rate k/n and its 95% Clopper-Pearson interval (NaN when n = 0)."""
    if n == 0:
        return math.nan, math.nan, math.nan
    low, high = clopper_pearson(k, n, 0.95)
    return k / n, low, high


def mean_ci(x: np.ndarray) -> tuple[float, float, float]:
    """Mean and its 95% Student t interval (NaN bounds with fewer than two values); every value must be
    finite: the caller decides what a missing one means, so none is dropped here unseen."""
    x = np.asarray(x, np.float64)
    if not np.isfinite(x).all():
        raise ValueError(f"mean_ci: {int((~np.isfinite(x)).sum())} of {len(x)} values are not finite")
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


def deviation_stats(dev: np.ndarray) -> dict[str, Any]:
    """The summary's deviation fields from the deviations of one row's successful episodes (NaN: no path)."""
    dev = np.asarray(dev, np.float64)
    finite = np.isfinite(dev)
    m, lo, hi = mean_ci(dev[finite])
    return {"deviation_mean": m, "deviation_ci_low": lo, "deviation_ci_high": hi,
            "deviation_n": int(finite.sum()), "deviation_missing": int((~finite).sum())}


def summarize(episodes: pa.Table, sources: Sequence[PolicySource], rooms: Sequence[RoomSpec],
              config: EvalConfig) -> list[dict[str, Any]]:
    """One row per (checkpoint, room); rooms ordered by obstacle area, as the paper orders them."""
    ckpt = np.asarray(episodes["checkpoint"].to_pylist(), dtype=object)
    room_col = np.asarray(episodes["room"].to_pylist(), dtype=object)
    outcome = np.asarray(episodes["outcome"].to_pylist(), dtype=object)
    deviation = episodes["deviation"].to_numpy()
    steps = episodes["steps"].to_numpy()
    difficulty = {str(name): r.difficulty() for name, r in zip(config.rooms, rooms, strict=True)}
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
            row.update(deviation_stats(deviation[sel & (outcome == "success")]))
            row["mean_steps"] = float(steps[sel].mean()) if n else math.nan
            rows.append(row)
    return rows
