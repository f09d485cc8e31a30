"""The spawn rule: robot and goal on the room's integer grid, the robot with its real collider.

The build redraws integer cells until nothing overlaps, but checks the robot with
a box smaller than its collider and never resets the heading. Here the heading
is drawn uniformly too, the test uses the real 0.706 m x 0.929 m collider, and
the goal tile never lies under the robot.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from shapely.geometry import box

from .room import RoomFileError, RoomSpec, robot_footprint

_MAX_TRIES = 10_000


@dataclass(frozen=True)
class Spawn:
    """Where one episode starts."""

    robot: tuple[float, float, float]
    """Robot pose (x, y, yaw in rad) in the room frame."""
    goal: tuple[float, float]
    """Goal tile centre (x, y)."""


def draw_spawn(room: RoomSpec, rng: np.random.Generator) -> Spawn:
    """Draw a valid robot pose and goal for `room`; the draw depends only on `rng`.

    Raises RoomFileError (naming the room's file and its spawn grid) when no valid robot pose, or no
    goal tile clear of the robot, turns up in 10,000 draws: the grid leaves (almost) no room for an
    episode.
    """
    robot_cells, goal_cells = room.candidate_cells, room.goal_cells
    for _ in range(_MAX_TRIES):
        x, y = robot_cells[rng.integers(len(robot_cells))]
        yaw = float(rng.uniform(-math.pi, math.pi))
        if room.robot_fits(x, y, yaw):
            break
    else:
        raise RoomFileError(f"{room.source or room.name}: field spawn.grid: no cell and heading where the robot "
                            f"touches nothing in {_MAX_TRIES} draws; widen the grid or clear the floor")
    footprint = robot_footprint(x, y, yaw)
    half_x, half_y = room.goal_size[0] / 2, room.goal_size[1] / 2
    for _ in range(_MAX_TRIES):
        gx, gy = goal_cells[rng.integers(len(goal_cells))]
        tile = (gx - half_x, gy - half_y, gx + half_x, gy + half_y)
        if not footprint.intersects(box(*tile)):
            break
    else:
        raise RoomFileError(f"{room.source or room.name}: field spawn.grid: no goal cell clear of the robot at "
                            f"({x:g}, {y:g}) in {_MAX_TRIES} draws; widen the grid or clear the floor")
    return Spawn((float(x), float(y), yaw), (float(gx), float(gy)))
