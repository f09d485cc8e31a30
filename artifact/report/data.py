"""Reading one results folder: training curves, evaluation summaries, verification rows, step records."""

from __future__ import annotations

import csv
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow.parquet as pq

from safenav_recipes.errors import InputError

from ..layout import ResultsDir, run_name

REFERENCE_PREFIX = "authors-"
"""eval/ and verify/ names of the authors' released networks: "authors-<method>"."""


class ReportError(InputError):
    """A results folder whose files do not fit together (e.g. runs verified against different properties)."""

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
    stage_rooms: dict[str, list[str]] = field(default_factory=dict)
    """Per method, the room of each curriculum stage (from its runs' config.json)."""
    checkpoint: str | None = None
    """Which checkpoint `evals` are of: None = the profile's eval_model (eval/), else a further one (eval-<name>/)."""

    @property
    def methods(self) -> list[str]:
        return list(self.profile["methods"])

    @property
    def rooms(self) -> list[str]:
        return list(self.profile["eval_rooms"])

    def room_spec(self, name: str):
        """A test room of the folder (a RoomSpec): the study's own copy (study/rooms/) or the shipped room."""
        from safenav.room import get_room

        return get_room(ResultsDir(self.out).room_source(name))

    @property
    def robot(self):
        """The robot the folder's runs drove (a RobotSpec): the profile's (the study's own copy where it has one),
        else its preset's."""
        from safenav.preset import get_preset

        robot = ResultsDir(self.out).robot_source(self.profile.get("robot"))
        return get_preset(self.profile.get("preset", "paper"), robot=robot).robot

    @property
    def unseen(self) -> list[str]:
        """The test rooms no method trained in."""
        trained = {room for rooms in self.stage_rooms.values() for room in rooms}
        return [r for r in self.rooms if r not in trained]

    @property
    def properties(self) -> list[str]:
        """The verified properties, in the order of the verification files (every run verified against each)."""
        return verified_properties({run: rows for run, rows in self.verify.items()
                                    if any(run in self.verified_runs(m) for m in self.methods)}, self.out)

    def runs(self, method: str) -> list[str]:
        return [run_name(method, s) for s in self.profile["train_seeds"]]

    def verified_runs(self, method: str) -> list[str]:
        """The runs of `method` that were verified (profile verify_seeds; default every training seed)."""
        return [run_name(method, s) for s in verified_seeds(self.profile)]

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
        verify={run_name(m, s): _verify_rows(out, run_name(m, s)) for m in profile["methods"]
                for s in verified_seeds(profile)},
        records=[json.loads(p.read_text()) for p in layout.records()],
        reference=_reference(out),
        stage_rooms=read_stage_rooms(out, profile),
    )


def verified_seeds(profile: dict[str, Any]) -> list[int]:
    """The training seeds whose runs a folder's profile verified (all of them unless it names verify_seeds)."""
    seeds = profile.get("verify_seeds")
    return list(profile["train_seeds"] if seeds is None else seeds)


def read_stage_rooms(out: Path, profile: dict[str, Any]) -> dict[str, list[str]]:
    """Per method, the rooms of its curriculum's stages, from the first of its runs that holds a config.json."""
    rooms = {}
    for m in profile["methods"]:
        for s in profile["train_seeds"]:
            config = ResultsDir(out).run(run_name(m, s)).config
            if config.exists():
                rooms[m] = [stage["room"] for stage in json.loads(config.read_text())["curriculum"]["stages"]]
                break
    return rooms


def verified_properties(verify: dict[str, list[dict[str, Any]]], out: Path) -> list[str]:
    """The properties of the verification rows, in order of appearance; ReportError when runs disagree."""
    found: dict[str, list[str]] = {run: list(dict.fromkeys(r["property"] for r in rows)) for run, rows in verify.items()}
    if not found:
        return []
    first, props = next(iter(found.items()))
    for run, other in found.items():
        if set(other) != set(props):
            raise ReportError(f"{Path(out) / 'verify'}: {run}.json verifies {other} but {first}.json verifies "
                              f"{props}; verify every run against the same properties")
    return props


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
    """The authors' networks the folder holds evaluated and verified, by method (sorted by name)."""
    found = {}
    layout = ResultsDir(out)
    for summary in sorted((out / "eval").glob(f"{REFERENCE_PREFIX}*/summary.json")):
        name = summary.parent.name
        if layout.verify(name).exists():
            found[name.removeprefix(REFERENCE_PREFIX)] = {
                "evals": {row["room"]: row for row in json.loads(summary.read_text())["summary"]},
                "verify": _verify_rows(out, name)}
    return found


def read_metrics(path: Path) -> dict[str, np.ndarray]:
    with open(path) as f:
        rows = list(csv.DictReader(f))
    return {key: np.array([float(r[key]) if r[key] not in ("", "nan") else math.nan for r in rows])
            for key in CURVE_KEYS}


def episode_collisions(out: Path, run: str, rooms: list[str], checkpoint: str | None = None) -> np.ndarray:
    """eval/<run>/episodes.parquet (eval-<checkpoint>/ for a further checkpoint) as 0/1 collisions, ordered by
    (room, seed, episode) so that runs line up."""
    t = pq.read_table(ResultsDir(out).episodes(run, checkpoint),
                      columns=["room", "seed", "episode", "outcome"]).to_pylist()
    rows = sorted((r for r in t if r["room"] in rooms), key=lambda r: (rooms.index(r["room"]), r["seed"], r["episode"]))
    return np.array([r["outcome"] == "collision" for r in rows], float)
