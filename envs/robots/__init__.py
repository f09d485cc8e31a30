"""Robots as data: one folder per robot (envs/robots/<name>/), a URDF and a `robot.toml`, validated on load.

A robot is a planar holonomic base: its URDF holds a fixed root, prismatic x, prismatic y and
continuous yaw joints in a chain, and the chassis as the last link with one box collider (collision
shapes only). That box is the robot's footprint for everything that needs one: the scene's collider,
the spawn rule, the goal contact, the shortest-path clearance, the realizable states. `robot.toml`
names the URDF and gives the lidar's mount height and range, the top speed and the drives:

    name = "my_base"
    urdf = "my_base.urdf"
    [lidar]
    height = 0.4        # m above the floor, above the collider
    range = 10.0        # m
    [drive]
    top_speed = 2.0     # m/s
    damping = 1e6
    force_limit = 1e12
    joint_friction = 0.0
    [paths]             # optional
    clearance = 0.25    # m kept from obstacles by shortest paths; default half the footprint's width

`load_robot(name_or_folder)` reads a shipped robot by name or any robot folder by path; every error
is a RobotFileError naming the file and the field.
"""

from __future__ import annotations

import math
import tomllib
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from functools import cache
from importlib import resources
from importlib.resources.abc import Traversable
from pathlib import Path

import numpy as np
from shapely.geometry import Polygon

from ..errors import InputError

ROBOTS_DIR: Traversable = resources.files(__package__)
"""The shipped robot folders, as package data."""
SPEC_FILE = "robot.toml"
"""A robot folder's data file."""


class RobotFileError(InputError):
    """A robot folder that cannot be used; the message names the file and the field."""


@dataclass(frozen=True)
class RobotSpec:
    """What the world needs to know about a robot: read from its folder, the footprint from its URDF."""

    name: str
    """Robot id; also the name of its articulation in the scene (slot k's is "slot{k}/{name}")."""
    folder: str
    """The robot's folder (a path, or a shipped robot's package-data folder)."""
    urdf: str
    """File name of the URDF inside the folder."""
    width: float
    """Collider extent across the heading, m (the URDF chassis box's y size)."""
    length: float
    """Collider extent along the heading, m (its x size)."""
    height: float
    """Collider extent along z, m (its z size)."""
    collider_z: float
    """Height of the collider's centre above the floor, m."""
    lidar_height: float
    """Height of the planar lidar's beams above the floor, m; above the collider, so no beam meets the
    robot itself."""
    lidar_range: float
    """Length of the lidar's beams, m; a beam that hits nothing within it reads this length."""
    top_speed: float
    """Fastest the real base drives, m/s: an upper limit for a preset's physical action speeds."""
    drive_damping: float
    """Damping of the joint velocity drives: stiff enough to track a target within one physics step."""
    drive_force_limit: float
    """Force limit of the joint velocity drives (high enough never to bind)."""
    joint_friction: float
    """Friction of the base joints (0: any friction makes yaw lag its target)."""
    clearance: float
    """Distance shortest paths keep from walls and obstacles, m: by default half the width, the
    narrowest the robot can pass."""
    description: str = ""
    """One line about the robot."""

    def urdf_file(self) -> Traversable | Path:
        """The URDF; `importlib.resources.as_file` gives a path to load it from."""
        return _folder(self.folder) / self.urdf

    @property
    def half_length(self) -> float:
        return self.length / 2

    @property
    def half_width(self) -> float:
        return self.width / 2

    @property
    def inradius(self) -> float:
        """Half the smaller side of the footprint: a point nearer the centre lies inside the collider."""
        return min(self.width, self.length) / 2

    def footprint(self, x: float, y: float, yaw: float) -> Polygon:
        """The collider's footprint at (x, y), its length along the heading `yaw` (rad)."""
        c, s = math.cos(yaw), math.sin(yaw)
        return Polygon([(x + c * px - s * py, y + s * px + c * py) for px, py in self._corners()])

    def footprints(self, pose: np.ndarray) -> np.ndarray:
        """The footprints at poses (n, 3) as shapely polygons, vertex for vertex `footprint`."""
        import shapely

        c, s = np.cos(pose[:, 2])[:, None], np.sin(pose[:, 2])[:, None]
        px, py = (np.array(v) for v in zip(*self._corners(), strict=True))
        x = pose[:, :1] + c * px - s * py
        y = pose[:, 1:2] + s * px + c * py
        return shapely.polygons(np.stack([x, y], -1))

    def _corners(self) -> tuple[tuple[float, float], ...]:
        hx, hy = self.half_length, self.half_width
        return ((hx, hy), (-hx, hy), (-hx, -hy), (hx, -hy))


def _folder(folder: str) -> Traversable | Path:
    if folder.startswith("package:"):
        return ROBOTS_DIR / folder.removeprefix("package:")
    return Path(folder)


def robot_folder(spec: RobotSpec) -> Traversable | Path:
    """The folder a robot was read from (a shipped robot's package-data folder, or the path given)."""
    return _folder(spec.folder)


def robot_names() -> list[str]:
    """The robots shipped with the project."""
    return sorted(f.name for f in ROBOTS_DIR.iterdir() if f.is_dir() and (f / SPEC_FILE).is_file())


def load_robot(robot: str | Path | RobotSpec) -> RobotSpec:
    """A robot by name (a shipped folder, e.g. "rb_kairos"), by the path of its folder, or as given."""
    if isinstance(robot, RobotSpec):
        return robot
    if not isinstance(robot, str | Path) or not str(robot):
        raise RobotFileError(f"a robot is a name or a folder, got {robot!r}")
    path = Path(robot)
    if path.suffix == ".toml":  # the robot file itself: its folder
        path = path.parent
    elif isinstance(robot, str) and len(path.parts) == 1 and robot in robot_names():
        return _load(f"package:{robot}")  # a shipped robot's name wins over a folder of that name here
    if isinstance(robot, Path) or len(path.parts) > 1 or path.is_dir():
        return _load(str(path.resolve()))
    raise RobotFileError(f"unknown robot {str(robot)!r}; known robots: {robot_names()} (or give a robot folder)")


@cache
def _load(folder: str) -> RobotSpec:
    root = _folder(folder)
    spec_file = root / SPEC_FILE
    if not spec_file.is_file():
        raise RobotFileError(f"{spec_file}: robot file not found (a robot folder holds {SPEC_FILE} and its URDF)")
    try:
        data = tomllib.loads(spec_file.read_text())
    except tomllib.TOMLDecodeError as e:
        raise RobotFileError(f"{spec_file}: not valid TOML: {e}") from None
    return parse_robot(data, spec_file, folder)


_SECTIONS = {"": {"name", "description", "urdf", "lidar", "drive", "paths"}, "lidar": {"height", "range"},
             "drive": {"top_speed", "damping", "force_limit", "joint_friction"}, "paths": {"clearance"}}


def parse_robot(data: dict, spec_file: Traversable | Path, folder: str) -> RobotSpec:
    """Validate a robot file's parsed contents, read its URDF's chassis and build its `RobotSpec`."""
    for section, known in _SECTIONS.items():
        table = data if not section else data.get(section, {})
        if not isinstance(table, dict):
            raise RobotFileError(f"{spec_file}: field {section} must be a table, got {table!r}")
        unknown = sorted(set(table) - known)
        if unknown:
            where = f"{section}." if section else ""
            raise RobotFileError(f"{spec_file}: unknown field {[where + u for u in unknown]}; known: "
                                 f"{sorted(where + k for k in known)}")

    def text(key: str) -> str:
        v = data.get(key)
        if not isinstance(v, str) or not v:
            raise RobotFileError(f"{spec_file}: field {key} must be a non-empty string, got {v!r}")
        return v

    def number(section: str, key: str, low: float = 0.0, strict: bool = True, default: float | None = None) -> float:
        table = data.get(section, {})
        if key not in table and default is not None:
            return default
        if key not in table:
            raise RobotFileError(f"{spec_file}: missing field {section}.{key}")
        v = table[key]
        if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v) or \
                (v <= low if strict else v < low):
            rule = f"> {low:g}" if strict else f">= {low:g}"
            raise RobotFileError(f"{spec_file}: field {section}.{key} must be a finite number {rule}, got {v!r}")
        return float(v)

    name = text("name")
    if "/" in name or name.strip() != name:
        raise RobotFileError(f"{spec_file}: field name must be a plain id (no '/', no spaces around), got {name!r}")
    urdf = text("urdf")
    length, width, height, collider_z = _chassis(_folder(folder) / urdf, spec_file)
    lidar_height = number("lidar", "height")
    top = collider_z + height / 2
    if lidar_height <= top:
        raise RobotFileError(f"{spec_file}: field lidar.height ({lidar_height:g} m) must lie above the collider, "
                             f"whose top is at {top:g} m: a beam would start inside the robot")
    return RobotSpec(
        name=name, folder=folder, urdf=urdf, width=width, length=length, height=height, collider_z=collider_z,
        lidar_height=lidar_height, lidar_range=number("lidar", "range"),
        top_speed=number("drive", "top_speed"), drive_damping=number("drive", "damping"),
        drive_force_limit=number("drive", "force_limit"),
        joint_friction=number("drive", "joint_friction", strict=False),
        clearance=number("paths", "clearance", default=width / 2),
        description=str(data.get("description", "")),
    )


_CHAIN = (("prismatic", (1.0, 0.0, 0.0)), ("prismatic", (0.0, 1.0, 0.0)), ("continuous", (0.0, 0.0, 1.0)))
"""The base's joints from the fixed root: x, y, yaw."""


def _chassis(urdf: Traversable | Path, spec_file) -> tuple[float, float, float, float]:
    """(length, width, height, centre z) of the URDF chassis's box collider, after checking the base's joints."""
    where = f"{spec_file}: field urdf ({urdf})"
    if not urdf.is_file():
        raise RobotFileError(f"{where}: file not found")
    try:
        root = ET.fromstring(urdf.read_text())
    except ET.ParseError as e:
        raise RobotFileError(f"{where}: not valid XML: {e}") from None
    if root.find(".//visual") is not None:
        raise RobotFileError(f"{where}: has a <visual>; robots here carry collision shapes only "
                             "(a visual needs a rendering device)")
    joints = root.findall("joint")
    if len(joints) != len(_CHAIN):
        raise RobotFileError(f"{where}: needs {len(_CHAIN)} joints (prismatic x, prismatic y, continuous yaw), "
                             f"has {len(joints)}")
    child = None
    for i, (joint, (kind, axis)) in enumerate(zip(joints, _CHAIN, strict=True)):
        parent = joint.find("parent")
        got_axis = joint.find("axis")
        got = tuple(float(v) for v in got_axis.get("xyz", "").split()) if got_axis is not None else ()
        if joint.get("type") != kind or got != axis or (i and (parent is None or parent.get("link") != child)):
            raise RobotFileError(f"{where}: joint {i} ({joint.get('name')!r}) must be {kind} along {axis}"
                                 + (f", child of link {child!r}" if i else ""))
        child = joint.find("child").get("link") if joint.find("child") is not None else None
    link = next((lk for lk in root.findall("link") if lk.get("name") == child), None)
    boxes = [] if link is None else link.findall("collision")
    if len(boxes) != 1 or boxes[0].find("geometry/box") is None:
        raise RobotFileError(f"{where}: the chassis link {child!r} needs exactly one box collision (the footprint)")
    try:
        size = tuple(float(v) for v in boxes[0].find("geometry/box").get("size", "").split())
        origin = boxes[0].find("origin")
        xyz = tuple(float(v) for v in (origin.get("xyz", "0 0 0") if origin is not None else "0 0 0").split())
        rpy = tuple(float(v) for v in (origin.get("rpy", "0 0 0") if origin is not None else "0 0 0").split())
    except ValueError:
        raise RobotFileError(f"{where}: the chassis box's size and origin must be numbers") from None
    if len(size) != 3 or not all(math.isfinite(v) and v > 0 for v in size):
        raise RobotFileError(f"{where}: the chassis box size must be three positive numbers, got {size}")
    if len(xyz) != 3 or xyz[:2] != (0.0, 0.0) or rpy != (0.0, 0.0, 0.0):
        raise RobotFileError(f"{where}: the chassis box must sit on the base's centre, unrotated "
                             f"(origin xyz = \"0 0 z\", no rpy), got xyz {xyz} rpy {rpy}")
    if xyz[2] - size[2] / 2 < -1e-9:
        raise RobotFileError(f"{where}: the chassis box reaches below the floor (z = {xyz[2]:g}, height {size[2]:g})")
    return size[0], size[1], size[2], xyz[2]
