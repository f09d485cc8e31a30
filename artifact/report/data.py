"""Reading one results folder: training curves, evaluation summaries, verification rows, step records."""

from __future__ import annotations

import csv
import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow.parquet as pq

from ..layout import REFERENCE_METHODS, ResultsDir, reference_run, run_name

CURVE_KEYS = ("step", "stage", "episodes", "rolling_success", "rolling_collision")


@dataclass(frozen=True)
class FolderResults:
    """Everything the report reads from one results folder, by run name."""

    out: Path
    """The results folder."""
    profile: dict[str, Any]
    """The profile the folder was made with (Profile.as_dict())."""
    curves: dict[str, dict[str, np.ndarray]]
    """runs/<run>/metrics.csv as columns (CURVE_KEYS)."""
    evals: dict[str, dict[str, dict[str, Any]]]
    """eval/<run>/summary.json rows, by room."""
    verify: dict[str, list[dict[str, Any]]]
    """verify/<run>.json rows (one per model and property)."""
    records: list[dict[str, Any]]
    """steps/**/*.json: the pipeline's step records (times)."""
    reference: dict[str, dict[str, Any]]
    """The authors' released networks, by method, where the folder holds them: {"evals", "verify"}."""

    @property
    def methods(self) -> list[str]:
        return list(self.profile["methods"])

    @property
    def rooms(self) -> list[str]:
        return list(self.profile["eval_rooms"])

    @property
    def unseen(self) -> list[str]:
        return [r for r in self.rooms if r != "finalEnv"]

    def runs(self, method: str) -> list[str]:
        return [run_name(method, s) for s in self.profile["train_seeds"]]

    def per_seed(self, key: str, method: str, room: str) -> np.ndarray:
        """One evaluation number per training seed, e.g. key="collision_rate"."""
        return np.array([self.evals[run][room][key] for run in self.runs(method)], float)

    def unseen_mean(self, key: str, method: str) -> np.ndarray:
        """Per seed: the mean of `key` over the unseen rooms."""
        return np.mean(np.stack([self.per_seed(key, method, r) for r in self.unseen]), axis=0)

    def difficulty(self, room: str) -> dict[str, Any]:
        return self.evals[next(iter(self.evals))][room]


def load_folder(out: Path, profile: dict[str, Any]) -> FolderResults:
    out = Path(out)
    layout = ResultsDir(out)
    runs = [run_name(m, s) for m in profile["methods"] for s in profile["train_seeds"]]
    return FolderResults(
        out=out, profile=profile,
        curves={run: read_metrics(layout.run(run).metrics) for run in runs},
        evals={run: read_eval_summary(out, run) for run in runs},
        verify={run: _verify_rows(out, run) for run in runs},
        records=[json.loads(p.read_text()) for p in layout.records()],
        reference=_reference(out),
    )


def read_eval_summary(out: Path, run: str) -> dict[str, dict[str, Any]]:
    """eval/<run>/summary.json's rows by room."""
    return {row["room"]: row for row in json.loads(ResultsDir(out).eval_summary(run).read_text())["summary"]}


def _verify_rows(out: Path, run: str) -> list[dict[str, Any]]:
    """verify/<run>.json rows, with the realizable-state rates of verify/<run>-states.json merged in."""
    layout = ResultsDir(out)
    rows = json.loads(layout.verify(run).read_text())["rows"]
    states = layout.states(run)
    if states.exists():
        extra = {(r["model"], r["property"]): r for r in json.loads(states.read_text())["rows"]}
        rows = [{**r, **{k: v for k, v in extra.get((r["model"], r["property"]), {}).items()
                         if k not in ("model", "property")}} for r in rows]
    return rows


def _reference(out: Path) -> dict[str, dict[str, Any]]:
    found = {}
    layout = ResultsDir(out)
    for m in REFERENCE_METHODS:
        summary, verify = layout.eval_summary(reference_run(m)), layout.verify(reference_run(m))
        if summary.exists() and verify.exists():
            found[m] = {"evals": {row["room"]: row for row in json.loads(summary.read_text())["summary"]},
                        "verify": _verify_rows(out, reference_run(m))}
    return found if len(found) == 3 else {}


def read_metrics(path: Path) -> dict[str, np.ndarray]:
    with open(path) as f:
        rows = list(csv.DictReader(f))
    return {key: np.array([float(r[key]) if r[key] not in ("", "nan") else math.nan for r in rows])
            for key in CURVE_KEYS}


def episode_collisions(out: Path, run: str, rooms: list[str]) -> np.ndarray:
    """eval/<run>/episodes.parquet as 0/1 collisions, ordered by (room, seed, episode) so that runs line up."""
    t = pq.read_table(ResultsDir(out).episodes(run),
                      columns=["room", "seed", "episode", "outcome"]).to_pylist()
    rows = sorted((r for r in t if r["room"] in rooms), key=lambda r: (rooms.index(r["room"]), r["seed"], r["episode"]))
    return np.array([r["outcome"] == "collision" for r in rows], float)
