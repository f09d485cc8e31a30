"""Curricula as data: a list of stages (room, budget of steps, hidden layers to freeze).

E2E, ToL and FT are recipes/curricula/{e2e,tol,ft}.toml; a user writes a fourth
in the same format and passes its path. File format:

    name = "mine"
    [[stages]]
    room = "baseEnv"      # a shipped room name or a room .toml path (relative to this file's folder)
    steps = 1_002_000     # budget at the paper profile; a multiple of frames_per_batch
    freeze = []           # 0-based hidden layers frozen during this stage
    freeze_critic = true  # optional: freeze the critic's same layers too (default: the run's freeze_critic)

A profile scales every budget: `paper` keeps the file's numbers (they must be
whole batches), `quick` takes 1/100 of them rounded to the nearest whole batch
(at least one), so that all methods x 3 seeds train in a few minutes.
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass
from importlib import resources
from importlib.resources.abc import Traversable
from pathlib import Path

from .errors import InputError

CURRICULA_DIR: Traversable = resources.files(__package__) / "curricula"
"""The shipped curricula (e2e, tol, ft, tol-authors), as package data."""
METHODS = ("e2e", "tol", "ft", "tol-authors", "tol-layer0")
PROFILES: dict[str, float] = {"paper": 1.0, "quick": 0.01}
"""Budget scale per profile."""


class CurriculumError(InputError):
    """A curriculum that cannot be trained; the message names the file and the stage."""


@dataclass(frozen=True)
class Stage:
    """One stage of a curriculum."""

    room: str
    """Room name (or room file path) trained on during the stage."""
    steps: int
    """Environment steps spent in the stage (a multiple of frames_per_batch)."""
    freeze: tuple[int, ...]
    """0-based hidden layers whose weights stay constant during the stage."""
    freeze_critic: bool | None = None
    """Whether `freeze` applies to the critic too; None = the run's `freeze_critic` setting."""


@dataclass(frozen=True)
class Curriculum:
    """A training method: its stages, resolved for one profile and batch size."""

    name: str
    """Method name, e.g. "tol"."""
    stages: tuple[Stage, ...]
    """The stages, in training order."""
    source: str
    """The file it was read from."""

    @property
    def total_steps(self) -> int:
        return sum(s.steps for s in self.stages)

    def stage_bounds(self) -> list[tuple[int, int]]:
        """(first step, end step) of every stage in the run's global step count."""
        bounds, start = [], 0
        for s in self.stages:
            bounds.append((start, start + s.steps))
            start += s.steps
        return bounds

    def as_dict(self) -> dict:
        # freeze_critic only where a stage sets it, so curricula without it keep their config hash
        return {"name": self.name, "stages": [{"room": s.room, "steps": s.steps, "freeze": list(s.freeze),
                                               **({} if s.freeze_critic is None else {"freeze_critic": s.freeze_critic})}
                                              for s in self.stages]}


def curriculum_path(method_or_path: str) -> Path | Traversable:
    """The file of a shipped method ("e2e", "tol", "ft") or a user's .toml path."""
    if method_or_path in METHODS:
        return CURRICULA_DIR / f"{method_or_path}.toml"
    p = Path(method_or_path)
    if p.suffix == ".toml":
        return p
    raise CurriculumError(f"unknown method {method_or_path!r}; known methods: {list(METHODS)} "
                          "(or a curriculum .toml file)")


def resolve_room(room: str, curriculum: Path | Traversable) -> str:
    """A stage's room as a name or a path to open: a relative room path names a file beside the curriculum.

    A path that does not exist there is taken as given (relative to the working folder, as before
    curricula could name rooms beside them)."""
    p = Path(room)
    if p.suffix != ".toml" or p.is_absolute() or not isinstance(curriculum, Path):
        return room
    beside = curriculum.parent / p
    return str(beside) if beside.is_file() else room


def _read(path: Path | Traversable) -> dict:
    try:
        raw = tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise CurriculumError(f"{path}: curriculum file not found") from None
    except tomllib.TOMLDecodeError as e:
        raise CurriculumError(f"{path}: not valid TOML: {e}") from None
    stages_raw = raw.get("stages")
    if not isinstance(stages_raw, list) or not stages_raw or not all(isinstance(s, dict) for s in stages_raw):
        raise CurriculumError(f"{path}: needs at least one [[stages]] table")
    return raw


def curriculum_name(method_or_path: str) -> str:
    """The name a curriculum gives itself (its file's stem where it names none), without loading its rooms."""
    path = curriculum_path(method_or_path)
    return str(_read(path).get("name", path.stem))


def curriculum_rooms(method_or_path: str) -> list[str]:
    """The rooms of a curriculum's stages, in order, as names or paths to open (see `resolve_room`)."""
    path = curriculum_path(method_or_path)
    return [resolve_room(s["room"], path) if isinstance(s.get("room"), str) else s.get("room")
            for s in _read(path)["stages"]]


def load_curriculum(method_or_path: str, *, profile: str, frames_per_batch: int, n_hidden: int) -> Curriculum:
    """Read, scale and check a curriculum; every error names the file and the stage."""
    # Imported here, not at module level: the train options' --help stays light.
    from safenav.room import RoomFileError, get_room

    if profile not in PROFILES:
        raise CurriculumError(f"unknown profile {profile!r}; known profiles: {list(PROFILES)}")
    path = curriculum_path(method_or_path)
    raw = _read(path)
    stages_raw = raw["stages"]
    stages = []
    for i, s in enumerate(stages_raw):
        where = f"{path}: stage {i}"
        unknown = set(s) - {"room", "steps", "freeze", "freeze_critic"}
        if unknown:
            raise CurriculumError(f"{where}: unknown field(s) {sorted(unknown)}; "
                                  "expected room, steps, freeze, freeze_critic")
        room, steps, frz = s.get("room"), s.get("steps"), s.get("freeze", [])
        if not isinstance(room, str):
            raise CurriculumError(f"{where}: 'room' must be a room name")
        room = resolve_room(room, path)
        try:
            get_room(room)
        except RoomFileError as e:
            raise CurriculumError(f"{where}: {e}") from None
        if not isinstance(steps, int) or isinstance(steps, bool) or steps <= 0:
            raise CurriculumError(f"{where} ({room}): 'steps' must be a positive integer, got {steps!r}")
        if not isinstance(frz, list) or not all(isinstance(k, int) and not isinstance(k, bool) for k in frz):
            raise CurriculumError(f"{where} ({room}): 'freeze' must be a list of hidden-layer indices")
        bad = [k for k in frz if not 0 <= k < n_hidden]
        if bad:
            raise CurriculumError(f"{where} ({room}): freeze {bad} out of range; the network has "
                                  f"{n_hidden} hidden layers (0..{n_hidden - 1})")
        fc = s.get("freeze_critic")
        if fc is not None and not isinstance(fc, bool):
            raise CurriculumError(f"{where} ({room}): 'freeze_critic' must be true or false, got {fc!r}")
        stages.append(Stage(room, _scale(steps, profile, frames_per_batch, where, room), tuple(sorted(set(frz))), fc))
    return Curriculum(str(raw.get("name", path.stem)), tuple(stages), str(path))


def _scale(steps: int, profile: str, frames_per_batch: int, where: str, room: str) -> int:
    if profile == "paper":
        if steps % frames_per_batch:
            lo = steps // frames_per_batch * frames_per_batch
            raise CurriculumError(
                f"{where} ({room}): budget {steps} is not a multiple of frames_per_batch={frames_per_batch} "
                f"(nearest: {lo} or {lo + frames_per_batch})")
        return steps
    return max(1, round(steps * PROFILES[profile] / frames_per_batch)) * frames_per_batch
