"""Rooms as data: `RoomSpec` is one room file (envs/rooms/*.toml, package data), validated on load.

Every consumer of a room's geometry (the SAPIEN scene, the fast lidar, the spawn
rule, the shortest-path grid, the difficulty statistics) reads it from here. A room
knows nothing of the robot: what depends on both (where a robot fits) is the spawn
rule's (safenav.spawn), made for one room and one robot.
Frame: right-handed, z up, metres; yaw in degrees, counter-clockwise from above.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, fields
from functools import cached_property
from importlib import resources
from importlib.resources.abc import Traversable
from pathlib import Path

import numpy as np
import shapely
from shapely.geometry import Point, Polygon, box
from shapely.ops import unary_union

from .errors import InputError

ROOMS_DIR: Traversable = resources.files(__package__) / "rooms"
"""The shipped room files, as package data."""


class RoomFileError(InputError):
    """A room file that cannot be used; the message names the file and the field."""


@dataclass(frozen=True)
class Box:
    """An upright box obstacle."""

    name: str
    """Label, as in the build's scene."""
    center: tuple[float, float]
    """Centre of the footprint (x, y)."""
    size: tuple[float, float]
    """Extent along the box's own x and y axes (before yaw)."""
    yaw_deg: float
    """Rotation about z, counter-clockwise."""
    height: float
    """Extent along z, from the floor up."""

    def footprint(self) -> Polygon:
        return _rect(self.center, self.size, math.radians(self.yaw_deg))


@dataclass(frozen=True)
class Sphere:
    """A sphere obstacle (the test rooms have two)."""

    name: str
    """Label, as in the build's scene."""
    center: tuple[float, float, float]
    """Centre (x, y, z above the floor)."""
    radius: float
    """Collider radius."""

    def footprint(self) -> Polygon:
        return Point(self.center[:2]).buffer(self.radius, quad_segs=64)


@dataclass(frozen=True)
class RoomSpec:
    """One room: border walls, obstacles, the goal tile and the spawn grid."""

    name: str
    """Room id, e.g. "finalEnv"."""
    role: str
    """"train" or "test"."""
    interior: tuple[float, float]
    """Free interior inside the border walls (x, y), centred at the origin."""
    wall_thickness: float
    """Thickness of the four border walls."""
    wall_height: float
    """Height of the border walls."""
    spawn_grid: tuple[int, int]
    """Robot and goal centres are drawn from the integers lo..hi on both axes."""
    goal_size: tuple[float, float]
    """Goal tile extent (x, y)."""
    boxes: tuple[Box, ...]
    """Box obstacles."""
    spheres: tuple[Sphere, ...]
    """Sphere obstacles."""
    source: str = ""
    """File the room was read from."""

    # Pickles and copies carry the fields only; the cached geometry is rebuilt where it is needed.
    def __getstate__(self) -> dict:
        return {f.name: getattr(self, f.name) for f in fields(self)}

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)  # frozen: no __setattr__

    # -- geometry -------------------------------------------------------------

    @property
    def walls(self) -> tuple[Box, ...]:
        """The four border walls as boxes."""
        hx, hy = self.interior[0] / 2, self.interior[1] / 2
        t, h = self.wall_thickness, self.wall_height
        outer_x, outer_y = 2 * (hx + t), 2 * (hy + t)
        return (
            Box("wall +x", (hx + t / 2, 0.0), (t, outer_y), 0.0, h),
            Box("wall -x", (-hx - t / 2, 0.0), (t, outer_y), 0.0, h),
            Box("wall +y", (0.0, hy + t / 2), (outer_x, t), 0.0, h),
            Box("wall -y", (0.0, -hy - t / 2), (outer_x, t), 0.0, h),
        )

    def obstacle_footprints(self, include_spheres: bool = True) -> list[Polygon]:
        """Footprints of the obstacles inside the room (walls excluded)."""
        shapes = [b.footprint() for b in self.boxes]
        if include_spheres:
            shapes += [s.footprint() for s in self.spheres]
        return shapes

    @cached_property
    def blocked(self):
        """Union of everything the robot must not touch: walls and obstacles."""
        return unary_union([w.footprint() for w in self.walls] + self.obstacle_footprints())

    @cached_property
    def _blocked_prepared(self):
        geom = self.blocked
        shapely.prepare(geom)
        return geom

    @property
    def floor_area(self) -> float:
        return self.interior[0] * self.interior[1]

    # -- difficulty (the paper's two metrics) ---------------------------------

    def obstacle_area(self) -> float:
        """Floor area the obstacles cover, m2 (union, clipped to the free interior)."""
        hx, hy = self.interior[0] / 2, self.interior[1] / 2
        return unary_union(self.obstacle_footprints()).intersection(box(-hx, -hy, hx, hy)).area

    def min_obstacle_gap(self) -> float:
        """Smallest distance between two obstacles (0 where two touch)."""
        shapes = self.obstacle_footprints()
        gaps = [a.distance(b) for i, a in enumerate(shapes) for b in shapes[i + 1 :]]
        return min(gaps) if gaps else math.inf

    def min_cluster_gap(self) -> float:
        """Smallest distance between two groups of touching obstacles."""
        union = unary_union(self.obstacle_footprints())
        parts = list(getattr(union, "geoms", [union]))
        gaps = [a.distance(b) for i, a in enumerate(parts) for b in parts[i + 1 :]]
        return min(gaps) if gaps else math.inf

    def difficulty(self) -> dict[str, float]:
        """The paper's two difficulty metrics: obstacle area (m2 and share of the free floor), smallest
        gap between two obstacles and between two groups of touching obstacles (m)."""
        area = self.obstacle_area()
        return {
            "obstacle_area_m2": area,
            "obstacle_share": area / self.floor_area,
            "min_gap_m": self.min_obstacle_gap(),
            "min_cluster_gap_m": self.min_cluster_gap(),
        }

    # -- spawn rule (the room's part: where the goal tile fits) ----------------

    def goal_fits(self, x: float, y: float) -> bool:
        """True when the goal tile at (x, y) touches no wall or obstacle."""
        gx, gy = self.goal_size
        return not self._blocked_prepared.intersects(box(x - gx / 2, y - gy / 2, x + gx / 2, y + gy / 2))

    @cached_property
    def goal_cells(self) -> np.ndarray:
        """Grid cells where the goal tile fits."""
        lo, hi = self.spawn_grid
        cells = [(x, y) for x in range(lo, hi + 1) for y in range(lo, hi + 1) if self.goal_fits(x, y)]
        return np.asarray(cells, dtype=np.float64).reshape(-1, 2)

    def disc_fits(self, x: float, y: float, radius: float) -> bool:
        """True when a disc of `radius` at (x, y) touches nothing (a robot of that half-width could stand there)."""
        return not self._blocked_prepared.intersects(Point(x, y).buffer(radius, quad_segs=16))

    def shape_fits(self, shape) -> bool:
        """True when the shapely `shape` (a robot's footprint, say) touches no wall or obstacle."""
        return not self._blocked_prepared.intersects(shape)


def _rect(center, size, yaw: float) -> Polygon:
    c, s = math.cos(yaw), math.sin(yaw)
    hx, hy = size[0] / 2, size[1] / 2
    pts = [(center[0] + c * px - s * py, center[1] + s * px + c * py) for px, py in
           ((hx, hy), (-hx, hy), (-hx, -hy), (hx, -hy))]
    return Polygon(pts)


# -- loading ------------------------------------------------------------------


def _field(data: dict, key: str, where: str, path: Path):
    if key not in data:
        raise RoomFileError(f"{path}: missing field {where}{key}")
    return data[key]


def _numbers(value, n: int, field: str, path: Path, positive: bool = False) -> tuple[float, ...]:
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        value = [value]
    if not isinstance(value, list) or len(value) != n or not all(
        isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in value
    ):
        raise RoomFileError(f"{path}: field {field} must be {n} finite number(s), got {value!r}")
    if positive and any(v <= 0 for v in value):
        raise RoomFileError(f"{path}: field {field} must be positive, got {value!r}")
    return tuple(float(v) for v in value)


def _required(data: dict, key: str, n: int, where: str, path: Path, positive: bool = False) -> tuple[float, ...]:
    """The `n` numbers of the required field `where` + `key`."""
    return _numbers(_field(data, key, where, path), n, where + key, path, positive)


def _entries(data: dict, kind: str):
    """(name, field prefix, table) of each [[box]] or [[sphere]] of a room file; unnamed ones are numbered."""
    for i, entry in enumerate(data.get(kind, [])):
        yield str(entry.get("name", f"{kind} {i}")), f"{kind}[{i}].", entry


_KNOWN_KEYS = {"name", "role", "walls", "spawn", "goal", "box", "sphere"}


def parse_room(data: dict, path: Path | Traversable) -> RoomSpec:
    """Validate a room file's parsed contents and build its `RoomSpec`."""
    unknown = set(data) - _KNOWN_KEYS
    if unknown:
        raise RoomFileError(
            f"{path}: unknown field or shape {sorted(unknown)}; known: box, sphere, walls, spawn, goal, name, role"
        )
    name = _field(data, "name", "", path)
    role = data.get("role", "test")
    if role not in ("train", "test"):
        raise RoomFileError(f"{path}: field role must be 'train' or 'test', got {role!r}")
    walls = _field(data, "walls", "", path)
    interior = _required(walls, "interior", 2, "walls.", path, positive=True)
    thickness = _required(walls, "thickness", 1, "walls.", path, positive=True)[0]
    height = _required(walls, "height", 1, "walls.", path, positive=True)[0]
    spawn = _field(data, "spawn", "", path)
    grid = _field(spawn, "grid", "spawn.", path)
    if not (isinstance(grid, list) and len(grid) == 2 and all(isinstance(g, int) for g in grid) and grid[0] <= grid[1]):
        raise RoomFileError(f"{path}: field spawn.grid must be two integers [lo, hi] with lo <= hi, got {grid!r}")
    # The robot and goal cells are tested against the walls and obstacles only; a grid reaching past
    # the walls would place episodes outside the room, so the whole grid must lie in the interior.
    hx, hy = interior[0] / 2, interior[1] / 2
    if not (-hx < grid[0] and grid[1] < hx and -hy < grid[0] and grid[1] < hy):
        raise RoomFileError(
            f"{path}: field spawn.grid {grid!r} reaches outside the walls: with walls.interior = "
            f"[{interior[0]:g}, {interior[1]:g}] every cell must lie strictly inside "
            f"{-hx:g} < x < {hx:g} and {-hy:g} < y < {hy:g}"
        )
    goal = _field(data, "goal", "", path)
    goal_size = _required(goal, "size", 2, "goal.", path, positive=True)

    boxes = [Box(
        name=name,
        center=_required(b, "center", 2, where, path),
        size=_required(b, "size", 2, where, path, positive=True),
        yaw_deg=_numbers(b.get("yaw_deg", 0.0), 1, where + "yaw_deg", path)[0],
        height=_required(b, "height", 1, where, path, positive=True)[0],
    ) for name, where, b in _entries(data, "box")]
    spheres = [Sphere(
        name=name,
        center=_required(s, "center", 3, where, path),
        radius=_required(s, "radius", 1, where, path, positive=True)[0],
    ) for name, where, s in _entries(data, "sphere")]

    room = RoomSpec(
        name=str(name), role=role, interior=interior, wall_thickness=thickness, wall_height=height,
        spawn_grid=(grid[0], grid[1]), goal_size=goal_size, boxes=tuple(boxes), spheres=tuple(spheres),
        source=str(path),
    )
    # An obstacle may touch or sink into a border wall (envTest1's does) but not
    # stick out of the room.
    ox, oy = interior[0] / 2 + thickness, interior[1] / 2 + thickness
    room_area = box(-ox, -oy, ox, oy).buffer(1e-6)
    for kind, items in (("box", room.boxes), ("sphere", room.spheres)):
        for i, item in enumerate(items):
            if not room_area.contains(item.footprint()):
                raise RoomFileError(f"{path}: {kind}[{i}] ({item.name!r}) lies outside the room")
    if len(room.goal_cells) == 0:
        raise RoomFileError(f"{path}: field spawn.grid: no grid cell where the goal tile fits")
    return room


def load_room(path: str | Path | Traversable) -> RoomSpec:
    """Read and validate a room file (a path, or a shipped room's package-data file)."""
    if isinstance(path, str):
        path = Path(path)
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise RoomFileError(f"{path}: room file not found") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise RoomFileError(f"{path}: not valid TOML: {e}") from None
    return parse_room(data, path)


def room_names() -> list[str]:
    """The rooms shipped with the project, in the paper's order."""
    order = ["baseEnv", "intEnv", "finalEnv", "envTest1", "envTest2", "envTest3", "envTest4", "envTest5"]
    found = sorted(f.name.removesuffix(".toml") for f in ROOMS_DIR.iterdir() if f.name.endswith(".toml"))
    return [n for n in order if n in found] + [n for n in found if n not in order]


def get_room(name_or_path: str | Path) -> RoomSpec:
    """A shipped room by name (e.g. "finalEnv") or any room file by path."""
    p = Path(name_or_path)
    if p.suffix == ".toml":
        return load_room(p)
    candidate = ROOMS_DIR / f"{name_or_path}.toml"
    if not candidate.is_file():
        raise RoomFileError(f"unknown room {str(name_or_path)!r}; known rooms: {room_names()}")
    return _cached_room(candidate)


_CACHE: dict[str, RoomSpec] = {}


def _cached_room(file: Traversable) -> RoomSpec:
    if str(file) not in _CACHE:
        _CACHE[str(file)] = load_room(file)
    return _CACHE[str(file)]
