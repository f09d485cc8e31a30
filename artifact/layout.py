"""A results folder of `artifact reproduce-all`: which file holds what, and the names of its runs.

    <out>/manifest.json                  the profile, machine, code versions, step keys and times
    <out>/REPORT.md                      the report
    <out>/steps/<kind>/<run>.json        one record per finished step (safenav_artifact.pipeline)
    <out>/runs/<run>/                    a training run (safenav_recipes.run_dir.RunDir)
    <out>/eval/<run>/summary.json        the run's evaluation: summary rows per room ...
    <out>/eval/<run>/summary.csv         ... the same as a table
    <out>/eval/<run>/episodes.parquet    ... and one row per episode
    <out>/eval-<model>/<run>/            the same for a further checkpoint of the run (profile also_evaluate)
    <out>/verify/<run>.json              box estimates and certified brackets per model and property
    <out>/verify/<run>-states.json       rates over realizable states and certificates
    <out>/verify/<run>-readings.json     the other readings of the properties (the authors' networks)
    <out>/tables/, <out>/figures/        what the report writes
    <out>/study/<kind>/<name>[.toml]     copies of the study's own files (curricula, rooms, robots, properties),
                                         so the folder's report, replays and videos find them

A run is "<method>-s<seed>" (a trained run) or "authors-<method>" (the authors' released network
for that method). The pipeline's steps and the report both go through `ResultsDir`, so the layout
lives here only. Importing this module imports neither torch nor the report.
"""

from __future__ import annotations

from pathlib import Path

from safenav_recipes.run_dir import RunDir

STUDY_FOLDERS = {"curriculum": "curricula", "room": "rooms", "robot": "robots", "properties": "properties"}
"""Where `study/` keeps each kind of a study's own file (a robot is a folder, the others TOML files)."""

REFERENCE_METHODS = ("e2e", "tol", "ft")
"""The authors' released networks, one per method: runs "authors-<method>", models "authors:<method>"."""
REFERENCE_PREFIX = "authors-"


def run_name(method: str, seed: int) -> str:
    """The name of one training run, e.g. "tol-s0"."""
    return f"{method}-s{seed}"


def reference_run(method: str) -> str:
    """The name under which the authors' network for `method` is evaluated and verified, e.g. "authors-tol"."""
    return f"{REFERENCE_PREFIX}{method}"


def reference_model(method: str) -> str:
    """The name `artifact evaluate` and `artifact verify --model` take, e.g. "authors:tol"."""
    return f"authors:{method}"


def parse_run_name(name: str) -> tuple[str, int]:
    """(method, seed) of a run name; a reference network ("authors-tol") is (its name, 0)."""
    if name.startswith(REFERENCE_PREFIX):
        return name, 0
    method, seed = name.rsplit("-s", 1)
    return method, int(seed)


class ResultsDir:
    """One results folder (see the module docstring for its files)."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self.manifest = self.path / "manifest.json"
        self.report = self.path / "REPORT.md"
        self.steps = self.path / "steps"
        self.tables = self.path / "tables"
        self.figures = self.path / "figures"

    def __repr__(self) -> str:
        return f"ResultsDir({str(self.path)!r})"

    def record(self, step_id: str) -> Path:
        """A step's record, e.g. "train/tol-s0" -> steps/train/tol-s0.json."""
        return self.steps / f"{step_id}.json"

    def records(self) -> list[Path]:
        """Every step record, in path order."""
        return sorted(self.steps.rglob("*.json"))

    def run(self, name: str) -> RunDir:
        return RunDir(self.path / "runs" / name)

    def eval_dir(self, run: str, model: str | None = None) -> Path:
        """The run's evaluation; `model`: of that further checkpoint (None: of the profile's eval_model)."""
        return self.path / ("eval" if model is None else f"eval-{model}") / run

    def eval_summary(self, run: str, model: str | None = None) -> Path:
        return self.eval_dir(run, model) / "summary.json"

    def episodes(self, run: str, model: str | None = None) -> Path:
        return self.eval_dir(run, model) / "episodes.parquet"

    def verify(self, run: str) -> Path:
        return self.path / "verify" / f"{run}.json"

    def states(self, run: str) -> Path:
        return self.path / "verify" / f"{run}-states.json"

    def readings(self, run: str) -> Path:
        return self.path / "verify" / f"{run}-readings.json"

    def table(self, name: str) -> Path:
        """A table's file, by name with its suffix, e.g. "claims.json"."""
        return self.tables / name

    def study_file(self, kind: str, name: str) -> Path:
        """Where the folder keeps its study's own file of that kind and name (a robot: its folder)."""
        sub = self.path / "study" / STUDY_FOLDERS[kind]
        return sub / name if kind == "robot" else sub / f"{name}.toml"

    def room_source(self, name: str) -> str:
        """What the room loader takes for a room of this folder: the study's own file, else the shipped name."""
        own = self.study_file("room", name)
        return str(own) if own.is_file() else name

    def robot_source(self, name: str | None) -> str | None:
        """What the robot loader takes: the study's own robot folder, else the name (None: the preset's robot)."""
        if name is None:
            return None
        own = self.study_file("robot", name)
        return str(own) if own.is_dir() else name

    def relative(self, path: str | Path) -> str:
        """`path` relative to the folder, as records name their files (no path of this machine)."""
        return Path(path).relative_to(self.path).as_posix()
