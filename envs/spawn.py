"""The spawn rule: robot and goal on the room's integer grid, the robot with its real collider.

The build redraws integer cells until nothing overlaps, but checks the robot with
a box smaller than its collider and never resets the heading. Here the heading
is drawn uniformly too, the test uses the robot's own collider (its URDF's chassis
box), and the goal tile never lies under the robot.

The rule depends on the room and the robot: `SpawnRule(room, robot)` holds the grid
cells where that robot fits. `spawn_rule` keeps one per (room, robot) pair.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np
from shapely.geometry import box

from .robots import RobotSpec, load_robot
from .room import RoomFileError, RoomSpec

_MAX_TRIES = 10_000


@dataclass(frozen=True)
class Spawn:
    """Where one episode starts."""

    robot: tuple[float, float, float]
    """Robot pose (x, y, yaw in rad) in the room frame."""
    goal: tuple[float, float]
    """Goal tile centre (x, y)."""


class SpawnRule:
    """Where one robot may start in one room, and the draw of an episode's start."""

    def __init__(self, room: RoomSpec, robot: RobotSpec):
        self.room, self.robot = room, robot
        lo, hi = room.spawn_grid
        # Cells where the robot fits at some heading (a disc of its half-width); tested exactly on draw.
        cells = [(x, y) for x in range(lo, hi + 1) for y in range(lo, hi + 1)
                 if room.disc_fits(x, y, robot.half_width)]
        self.robot_cells = np.asarray(cells, dtype=np.float64).reshape(-1, 2)
        if len(self.robot_cells) == 0:
            raise RoomFileError(f"{room.source or room.name}: field spawn.grid: no grid cell where robot "
                                f"{robot.name!r} ({robot.width:g} m wide) fits")

    def robot_fits(self, x: float, y: float, yaw: float) -> bool:
        """True when the robot's collider at (x, y, yaw) touches nothing."""
        return self.room.shape_fits(self.robot.footprint(x, y, yaw))

    def draw(self, rng: np.random.Generator) -> Spawn:
        """Draw a valid robot pose and goal; the draw depends only on `rng`.

        Raises RoomFileError (naming the room's file and its spawn grid) when no valid robot pose, or no
        goal tile clear of the robot, turns up in 10,000 draws: the grid leaves (almost) no room for an
        episode.
        """
        room, robot_cells, goal_cells = self.room, self.robot_cells, self.room.goal_cells
        for _ in range(_MAX_TRIES):
            x, y = robot_cells[rng.integers(len(robot_cells))]
            yaw = float(rng.uniform(-math.pi, math.pi))
            if self.robot_fits(x, y, yaw):
                break
        else:
            raise RoomFileError(f"{room.source or room.name}: field spawn.grid: no cell and heading where the "
                                f"robot touches nothing in {_MAX_TRIES} draws; widen the grid or clear the floor")
        footprint = self.robot.footprint(x, y, yaw)
        half_x, half_y = room.goal_size[0] / 2, room.goal_size[1] / 2
        for _ in range(_MAX_TRIES):
            gx, gy = goal_cells[rng.integers(len(goal_cells))]
            tile = (gx - half_x, gy - half_y, gx + half_x, gy + half_y)
            if not footprint.intersects(box(*tile)):
                break
        else:
            raise RoomFileError(f"{room.source or room.name}: field spawn.grid: no goal cell clear of the robot "
                                f"at ({x:g}, {y:g}) in {_MAX_TRIES} draws; widen the grid or clear the floor")
        return Spawn((float(x), float(y), yaw), (float(gx), float(gy)))


@lru_cache(maxsize=256)
def spawn_rule(room: RoomSpec, robot: RobotSpec) -> SpawnRule:
    """The spawn rule of `room` for `robot`, made once per pair (rooms and robots are frozen, hashable)."""
    return SpawnRule(room, robot)


def draw_spawn(room: RoomSpec, rng: np.random.Generator, robot: str | Path | RobotSpec | None = None) -> Spawn:
    """Draw a valid start for `robot` (default: the shipped presets' robot) in `room`; see `SpawnRule.draw`."""
    from .preset import DEFAULT_ROBOT

    return spawn_rule(room, load_robot(DEFAULT_ROBOT if robot is None else robot)).draw(rng)
