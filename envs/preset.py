"""Presets: what the robot senses, what its actions do, how it is rewarded.

A preset is the single place where beam angles, observation order, the action
table and the reward live. The environment, the network sizes and the property
compiler of the verification module all read it; nothing re-derives them.

Angle convention (everywhere in this project): robot frame, 0 = straight ahead,
positive = counter-clockwise seen from above, i.e. towards the robot's LEFT.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path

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


def _paper_beams() -> tuple[float, ...]:
    # 51 beams evenly over 360 deg, beam 0 straight ahead, counter-clockwise.
    # Beam i points at i * 360/51 deg, so beams 9..18 span 63.5..127.1 deg:
    # the robot's left, which makes the paper's Theta0 indices x9..x18 "left".
    return tuple(i * 360.0 / 51 for i in range(51))


def _released_beams() -> tuple[float, ...]:
    # The build's ML-Agents ordering: front, then right/left pairs 22.5 deg apart,
    # the last two both straight back.
    angles = [0.0]
    for k in range(1, 9):
        angles += [-22.5 * k, 22.5 * k]
    angles[-2] = -180.0
    angles[-1] = 180.0
    return tuple(angles)


DEFAULT_ROBOT = "rb_kairos"
"""The robot the shipped presets name: the paper's RB-Kairos (envs/robots/rb_kairos/)."""


def _lidar(robot: RobotSpec, beam_angles_deg: tuple[float, ...], **readout) -> SensorLayout:
    """`robot`'s planar lidar (its beam length), read out with these beams and `readout`'s encoding."""
    return SensorLayout(beam_angles_deg=beam_angles_deg, max_range=robot.lidar_range, **readout)


_ROBOT = load_robot(DEFAULT_ROBOT)


FREE_DIAGONAL = 48.0 * math.sqrt(2.0)
"""Diagonal (m) of the rooms' free 48 x 48 m floor inside the walls: the longest robot-goal distance."""

# The paper gives no speeds: ours are a brisk indoor speed, under the robot's top speed (3 m/s).
_LINEAR = 2.0  # m/s
_ANGULAR = math.radians(90.0)  # rad/s

PAPER = Preset(
    name="paper",
    # Goal distance over the room's free diagonal.
    sensor=_lidar(_ROBOT, _paper_beams(), values_per_beam=1, goal_angle_encoding="unit",
                  goal_distance_scale=FREE_DIAGONAL),
    # Order chosen so the paper's Theta0 "[y3,y4] < [y0,y1,y2]" reads: when an
    # obstacle is on the left, strafe-left and turn-left lose to forward,
    # strafe-right and turn-right. Backward is output 5, free in every property.
    actions=(
        Action("forward", forward=_LINEAR),
        Action("strafe_right", left=-_LINEAR),
        Action("turn_right", turn=-_ANGULAR),
        Action("strafe_left", left=_LINEAR),
        Action("turn_left", turn=_ANGULAR),
        Action("backward", forward=-_LINEAR),
    ),
    reward=Reward(crash=-100.0, reach=300.0, progress_scale=10.0),
    control_period=0.1,
    physics_substeps=2,
    max_steps=1000,
    spheres_end_episode=True,
    hidden_layers=(64, 64, 64),
    robot=_ROBOT,
    notes="Paper text: 51 beams/360 deg, 53 inputs in [0,1], 3x64 tanh, -100/+300/10 per metre.",
)
# The paper's psi (d_{t-1} - d_t), psi = 10, names no unit for d. `paper` reads it per metre (the
# default: the committed results/paper and results/quick were trained with it); `paper-normalised`
# reads d as the normalised distance input, as the authors' code does. Nothing else differs.
PAPER_NORMALISED = replace(
    PAPER,
    name="paper-normalised",
    reward=replace(PAPER.reward, progress_unit="normalised"),
    notes="The paper preset with psi x the change of distance / 67.9 m (its normalised input): 0.147 per metre.",
)

RELEASED = Preset(
    name="released",
    # The build does not clip distance / 25 (Vector2.Distance of the scaled positions): its upper
    # limit is the free 48 x 48 m room's diagonal, which no robot-goal pair reaches.
    sensor=_lidar(_ROBOT, _released_beams(), values_per_beam=3, goal_angle_encoding="signed",
                  goal_distance_scale=25.0, goal_distance_max=FREE_DIAGONAL / 25.0),
    # The build teleports 0.4 m or 1.2 deg per 0.02 s step.
    actions=(
        Action("forward", forward=20.0),
        Action("backward", forward=-20.0),
        Action("strafe_right", left=-20.0),
        Action("strafe_left", left=20.0),
        Action("turn_right", turn=-math.radians(60.0)),
        Action("turn_left", turn=math.radians(60.0)),
    ),
    # The training scripts: 10 x (previous - new observation's distance / 25) = 0.4 per metre.
    reward=Reward(crash=-30.0, reach=100.0, progress_scale=10.0, progress_unit="normalised"),
    control_period=0.02,
    physics_substeps=1,
    max_steps=1500,
    spheres_end_episode=False,
    hidden_layers=(64, 64),
    robot=_ROBOT,
    notes="Authors' Unity build and training scripts (see shared/reference).",
)

PRESETS: dict[str, Preset] = {p.name: p for p in (PAPER, PAPER_NORMALISED, RELEASED)}


def get_preset(name: str, robot: str | Path | RobotSpec | None = None) -> Preset:
    """The preset called `name`, on its own robot or on `robot` (a name or a robot folder); a clear error
    names the known presets."""
    try:
        preset = PRESETS[name]
    except KeyError:
        raise InputError(f"unknown preset {name!r}; known presets: {sorted(PRESETS)}") from None
    return preset if robot is None else preset.with_robot(robot)
