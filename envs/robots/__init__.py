"""Robots: one folder per robot, holding its URDF and its constants as a `RobotSpec`.

A second robot is one more folder beside `rb_kairos/`: its URDF and an `__init__.py` that
defines its `RobotSpec`. The shipped rooms, spawn rule, scene and lidar read the RB-Kairos.
"""

from .rb_kairos import RB_KAIROS
from .spec import RobotSpec

__all__ = ["RB_KAIROS", "RobotSpec"]
