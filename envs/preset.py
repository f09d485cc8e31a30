"""Presets: what the robot senses, what its actions do, how it is rewarded.

A preset is the single place where beam angles, observation order, the action
table, the reward, the episode cap, the spheres rule and the network size live. The
environment, the networks and the property compiler of the verification module all
read it; nothing re-derives them. Presets are data: one TOML file each in
`envs/presets/` (`paper.toml` documents every field), validated on load by
`load_preset`, whose errors name the file and the field. A file may start from
another (`base = "paper"`) and set only what differs.

Angle convention (everywhere in this project): robot frame, 0 = straight ahead,
positive = counter-clockwise seen from above, i.e. towards the robot's LEFT.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field, replace
from importlib import resources
from importlib.resources.abc import Traversable
from pathlib import Path
from typing import Any

from .errors import InputError
from .robots import RobotSpec, load_robot


@dataclass(frozen=True)
class Action:
    """One discrete action: a body-frame displacement applied over one control period."""

    name: str
    """Human-readable name, e.g. "forward", "strafe_left"."""
    forward: float = 0.0
    """Speed along the robot's heading in m/s (negative = backward)."""
    left: float = 0.0
    """Speed towards the robot's left in m/s (negative = strafe right)."""
    turn: float = 0.0
    """Yaw rate in rad/s (positive = turn left, counter-clockwise)."""

    @property
    def group(self) -> str:
        """What the action does, as the safety properties name it."""
        if self.turn > 0 or self.left > 0:
            return "left"
        if self.turn < 0 or self.left < 0:
            return "right"
        return "straight" if self.forward > 0 else "back"


@dataclass(frozen=True)
class SensorLayout:
    """How range readings and the goal become the observation vector."""

    beam_angles_deg: tuple[float, ...]
    """Beam directions in the robot frame (0 = ahead, + = left), in observation order."""
    max_range: float
    """Beam length in metres, the robot's lidar range; a beam that hits nothing reads max_range."""
    values_per_beam: int
    """1: normalised range only; 3: the build's (wall-hit flag, no-hit flag, range)."""
    goal_angle_encoding: str
    """"unit": (angle/180 + 1)/2 in [0, 1], 0.5 = ahead; "signed": angle/180 in [-1, 1]."""
    goal_distance_scale: float
    """Goal distance is divided by this (metres), then clipped to `goal_distance_max`."""
    goal_distance_max: float = 1.0
    """Upper limit of the normalised goal distance input: 1 keeps it in [0, 1] (the paper's text);
    the build does not clip, so `released` sets the room's free diagonal over the scale."""
    goal_first: str = "angle"
    """Which goal value comes first after the beams: "angle" or "distance"."""

    @property
    def n_beams(self) -> int:
        return len(self.beam_angles_deg)

    @property
    def obs_size(self) -> int:
        return self.n_beams * self.values_per_beam + 2

    def range_index(self, beam: int) -> int:
        """Observation index of the normalised range of `beam` (the "near" value)."""
        return beam * self.values_per_beam + self.values_per_beam - 1

    @property
    def goal_angle_index(self) -> int:
        base = self.n_beams * self.values_per_beam
        return base if self.goal_first == "angle" else base + 1

    @property
    def goal_distance_index(self) -> int:
        base = self.n_beams * self.values_per_beam
        return base + 1 if self.goal_first == "angle" else base

    def obs_bounds(self) -> tuple[list[float], list[float]]:
        """Lower and upper bound of every observation entry."""
        lo = [0.0] * self.obs_size
        hi = [1.0] * self.obs_size
        if self.goal_angle_encoding == "signed":
            lo[self.goal_angle_index] = -1.0
        hi[self.goal_distance_index] = self.goal_distance_max
        return lo, hi


PROGRESS_UNITS = ("metre", "normalised")
"""What the progress reward's psi multiplies (see `Reward.progress_unit`)."""


@dataclass(frozen=True)
class Reward:
    """The paper's reward: crash, reach, or psi (d_{t-1} - d_t), the progress towards the goal."""

    crash: float
    """Reward on a collision (ends the episode)."""
    reach: float
    """Reward on reaching the goal tile (ends the episode)."""
    progress_scale: float
    """psi: reward per unit (`progress_unit`) of decrease of the straight-line goal distance."""
    progress_unit: str = "metre"
    """The unit of d: "metre", or "normalised" = distance / the sensor's goal_distance_scale, the
    observation's distance input before clipping (the authors' training scripts: psi x 1/25 per metre)."""

    def __post_init__(self) -> None:
        if self.progress_unit not in PROGRESS_UNITS:
            raise ValueError(f"progress_unit must be one of {PROGRESS_UNITS}, got {self.progress_unit!r}")


@dataclass(frozen=True)
class Preset:
    """Everything about the agent that is not the room."""

    name: str
    """Preset id, e.g. "paper" or "released"."""
    sensor: SensorLayout
    """Observation layout."""
    actions: tuple[Action, ...]
    """The discrete action table, in network-output order."""
    reward: Reward
    """Reward function constants."""
    control_period: float
    """Seconds of simulated time per environment step."""
    physics_substeps: int
    """PhysX steps per environment step (timestep = control_period / substeps)."""
    max_steps: int
    """Episode step limit; reaching it truncates the episode."""
    spheres_end_episode: bool
    """Whether touching a sphere counts as a collision (paper: yes; build: no)."""
    hidden_layers: tuple[int, ...]
    """Hidden layer widths of the policy network used with this preset."""
    robot: RobotSpec
    """The robot: its collider, its lidar (the sensor's `max_range` is its range) and its drives."""
    notes: str = field(default="", compare=False)
    """Where the values come from."""

    def __post_init__(self) -> None:
        if self.sensor.max_range != self.robot.lidar_range:
            raise ValueError(f"preset {self.name!r}: the sensor's max_range {self.sensor.max_range:g} m is not "
                             f"robot {self.robot.name!r}'s lidar range {self.robot.lidar_range:g} m")

    def with_robot(self, robot: str | Path | RobotSpec) -> Preset:
        """This preset on another robot (a name, a robot folder or a spec): its beams reach that robot's range."""
        spec = load_robot(robot)
        if spec == self.robot:
            return self
        return replace(self, robot=spec, sensor=replace(self.sensor, max_range=spec.lidar_range))

    @property
    def n_actions(self) -> int:
        return len(self.actions)

    @property
    def progress_per_metre(self) -> float:
        """Progress reward for one metre closer to the goal (psi, or psi / goal_distance_scale)."""
        if self.reward.progress_unit == "metre":
            return self.reward.progress_scale
        return self.reward.progress_scale / self.sensor.goal_distance_scale

    def action_index(self, name: str) -> int:
        for i, a in enumerate(self.actions):
            if a.name == name:
                return i
        raise KeyError(f"preset {self.name!r} has no action {name!r}")


DEFAULT_ROBOT = "rb_kairos"
"""The robot the shipped presets name: the paper's RB-Kairos (envs/robots/rb_kairos/)."""

PRESETS_DIR: Traversable = resources.files(__package__) / "presets"
"""The shipped preset files, as package data."""


class PresetFileError(InputError):
    """A preset file that cannot be used; the message names the file and the field."""


_TOP = {"base", "name", "description", "robot", "control_period", "physics_substeps", "max_steps",
        "spheres_end_episode", "hidden_layers", "sensor", "actions", "reward"}
_SENSOR = {"beams", "values_per_beam", "goal_angle_encoding", "goal_first", "goal_distance_scale",
           "goal_distance_max"}
_ACTION = {"name", "forward", "left", "turn_deg"}
_REWARD = {"crash", "reach", "progress_scale", "progress_unit"}


def _merged(path: Path | Traversable, seen: tuple[str, ...] = ()) -> dict[str, Any]:
    """The file's table over its base's, table by table (`actions` replaced whole)."""
    try:
        data = tomllib.loads(path.read_text())
    except (OSError, tomllib.TOMLDecodeError, UnicodeDecodeError) as e:
        raise PresetFileError(f"{path}: cannot read the preset file: {e}") from None
    base = data.pop("base", None)
    if base is None:
        return data
    if not isinstance(base, str):
        raise PresetFileError(f"{path}: base must be a preset's name or file, got {base!r}")
    base_path = _preset_file(base, relative_to=path)
    if str(base_path) in seen:
        raise PresetFileError(f"{path}: base {base!r} leads back to itself")
    merged = _merged(base_path, (*seen, str(path)))
    for key, value in data.items():
        merged[key] = {**merged[key], **value} if key in ("sensor", "reward") and key in merged \
            and isinstance(value, dict) else value
    return merged


def parse_preset(data: dict[str, Any], path: Path | Traversable) -> Preset:
    """A preset from a preset file's (merged) table; every error names `path` and the field."""

    def fail(field_name: str, what: str) -> PresetFileError:
        return PresetFileError(f"{path}: {field_name}: {what}")

    def unknown(table: dict, known: set[str], where: str) -> None:
        extra = sorted(set(table) - known)
        if extra:
            raise fail(where + extra[0], f"unknown field; known fields: {sorted(known)}")

    def number(table: dict, key: str, where: str, default: float | None = None, positive: bool = False) -> float:
        value = table.get(key, default)
        if value is None:
            raise fail(where + key, "missing")
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) \
                or (positive and value <= 0):
            raise fail(where + key, f"must be a {'positive ' if positive else ''}number, got {value!r}")
        return float(value)

    def whole(key: str) -> int:
        value = data.get(key)
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise fail(key, f"must be a positive integer, got {value!r}")
        return value

    def choice(table: dict, key: str, where: str, options: tuple[str, ...], default: str | None = None) -> str:
        value = table.get(key, default)
        if value not in options:
            raise fail(where + key, f"must be one of {list(options)}, got {value!r}")
        return value

    def table(key: str) -> dict:
        value = data.get(key)
        if not isinstance(value, dict):
            raise fail(key, "missing table" if value is None else f"must be a table, got {value!r}")
        return value

    unknown(data, _TOP, "")
    name = data.get("name")
    if not isinstance(name, str) or not name:
        raise fail("name", f"must be a non-empty string, got {name!r}")
    robot_name = data.get("robot", DEFAULT_ROBOT)
    try:
        robot = load_robot(robot_name if not isinstance(path, Path) or "/" not in str(robot_name)
                           else path.parent / robot_name)
    except InputError as e:
        raise fail("robot", str(e)) from None

    sensor = table("sensor")
    unknown(sensor, _SENSOR, "sensor.")
    beams = sensor.get("beams")
    if isinstance(beams, int) and not isinstance(beams, bool) and beams >= 1:
        # Evenly over 360 deg, beam 0 straight ahead, counter-clockwise: beam i at i x 360/n deg.
        angles = tuple(i * 360.0 / beams for i in range(beams))
    elif isinstance(beams, list) and beams and all(isinstance(a, (int, float)) and not isinstance(a, bool)
                                                   and -180.0 <= a <= 180.0 for a in beams):
        angles = tuple(float(a) for a in beams)
    else:
        raise fail("sensor.beams", f"must be a beam count or a list of angles in [-180, 180] deg, got {beams!r}")
    values = sensor.get("values_per_beam")
    if values not in (1, 3):
        raise fail("sensor.values_per_beam", f"must be 1 (range) or 3 (wall-hit flag, no-hit flag, range), "
                                             f"got {values!r}")
    layout = SensorLayout(
        beam_angles_deg=angles, max_range=robot.lidar_range, values_per_beam=values,
        goal_angle_encoding=choice(sensor, "goal_angle_encoding", "sensor.", ("unit", "signed")),
        goal_distance_scale=number(sensor, "goal_distance_scale", "sensor.", positive=True),
        goal_distance_max=number(sensor, "goal_distance_max", "sensor.", 1.0, positive=True),
        goal_first=choice(sensor, "goal_first", "sensor.", ("angle", "distance"), "angle"))

    actions = data.get("actions")
    if not isinstance(actions, list) or not actions:
        raise fail("actions", "must be a list of [[actions]] tables, at least one")
    table_of_actions = []
    for i, a in enumerate(actions):
        where = f"actions[{i}]."
        if not isinstance(a, dict):
            raise fail(f"actions[{i}]", f"must be a table, got {a!r}")
        unknown(a, _ACTION, where)
        if not isinstance(a.get("name"), str) or not a["name"]:
            raise fail(where + "name", f"must be a non-empty string, got {a.get('name')!r}")
        table_of_actions.append(Action(a["name"], forward=number(a, "forward", where, 0.0),
                                       left=number(a, "left", where, 0.0),
                                       turn=math.radians(number(a, "turn_deg", where, 0.0))))
    names = [a.name for a in table_of_actions]
    if len(set(names)) != len(names):
        raise fail("actions", f"names must differ, got {names}")

    reward = table("reward")
    unknown(reward, _REWARD, "reward.")
    terms = Reward(crash=number(reward, "crash", "reward."), reach=number(reward, "reach", "reward."),
                   progress_scale=number(reward, "progress_scale", "reward."),
                   progress_unit=choice(reward, "progress_unit", "reward.", PROGRESS_UNITS, "metre"))

    spheres = data.get("spheres_end_episode")
    if not isinstance(spheres, bool):
        raise fail("spheres_end_episode", f"must be true or false, got {spheres!r}")
    hidden = data.get("hidden_layers")
    if not isinstance(hidden, list) or not hidden or not all(
            isinstance(h, int) and not isinstance(h, bool) and h >= 1 for h in hidden):
        raise fail("hidden_layers", f"must be a list of positive integers, got {hidden!r}")
    description = data.get("description", "")
    if not isinstance(description, str):
        raise fail("description", f"must be a string, got {description!r}")
    return Preset(name=name, sensor=layout, actions=tuple(table_of_actions), reward=terms,
                  control_period=number(data, "control_period", "", positive=True),
                  physics_substeps=whole("physics_substeps"), max_steps=whole("max_steps"),
                  spheres_end_episode=spheres, hidden_layers=tuple(hidden), robot=robot, notes=description)


def _preset_file(name: str, relative_to: Path | Traversable | None = None) -> Path | Traversable:
    """A shipped preset's file by name, or a preset file's path (relative to the file naming it)."""
    if name.endswith(".toml"):
        path = Path(name)
        if not path.is_absolute() and isinstance(relative_to, Path):
            path = relative_to.parent / path
        if not path.is_file():
            raise PresetFileError(f"{path}: no such preset file")
        return path
    shipped = PRESETS_DIR / f"{name}.toml"
    if not shipped.is_file():
        raise InputError(f"unknown preset {name!r}; known presets: {preset_names()}")
    return shipped


def preset_names() -> list[str]:
    """The shipped presets' names (their files in envs/presets/)."""
    return sorted(f.name[:-5] for f in PRESETS_DIR.iterdir() if f.name.endswith(".toml"))


def load_preset(preset: str | Path) -> Preset:
    """A shipped preset by name, or any preset file by path; a PresetFileError names the file and the field."""
    path = _preset_file(str(preset))
    spec = parse_preset(_merged(path), path)
    if isinstance(preset, str) and not preset.endswith(".toml") and spec.name != preset:
        raise PresetFileError(f"{path}: name: must be the file's name {preset!r}, got {spec.name!r}")
    return spec


PRESETS: dict[str, Preset] = {name: load_preset(name) for name in preset_names()}
"""The shipped presets by name."""
PAPER, PAPER_NORMALISED, RELEASED = PRESETS["paper"], PRESETS["paper-normalised"], PRESETS["released"]


def get_preset(name: str, robot: str | Path | RobotSpec | None = None) -> Preset:
    """The preset called `name` (a shipped preset, or a preset file's path), on its own robot or on `robot`
    (a name or a robot folder); an unknown name is an error that lists the shipped presets."""
    preset = PRESETS[name] if name in PRESETS else load_preset(name)
    return preset if robot is None else preset.with_robot(robot)
