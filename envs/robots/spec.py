"""`RobotSpec`: what the world needs to know about a robot, beside its URDF."""

from __future__ import annotations

from dataclasses import dataclass
from importlib import resources
from importlib.resources.abc import Traversable


@dataclass(frozen=True)
class RobotSpec:
    """A planar holonomic base: its URDF, its collider footprint, its lidar mount and its drives."""

    name: str
    """Robot id; also the name of its articulation in the scene (slot k's is "slot{k}/{name}")."""
    package: str
    """Import name of the robot's folder, which holds the URDF as package data."""
    urdf: str
    """File name of the URDF inside that folder: collision shapes only, prismatic x, prismatic y and
    continuous yaw joints from a fixed root, the chassis as the last link."""
    width: float
    """Collider extent across the heading, m (the footprint the spawn rule, goal test and path grid use)."""
    length: float
    """Collider extent along the heading, m."""
    height: float
    """Collider extent along z, m (the URDF's chassis box)."""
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

    def urdf_file(self) -> Traversable:
        """The URDF as package data; `importlib.resources.as_file` gives a path to load it from."""
        return resources.files(self.package) / self.urdf
