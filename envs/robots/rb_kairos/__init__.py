"""Robotnik's RB-Kairos, as the authors' Unity build models it (shared/reference: the agent's facts)."""

from ..spec import RobotSpec

RB_KAIROS = RobotSpec(
    name="rb_kairos",
    package=__name__,
    urdf="rb_kairos.urdf",
    # The build's collider: 0.706 m wide x 0.929 m long x 0.492 m high.
    width=0.7058,
    length=0.9294,
    height=0.4915,
    # The build's 0.59 m mount on a root that sinks 0.07 m.
    lidar_height=0.58,
    # The build's 15 m rays (the paper gives no range).
    lidar_range=15.0,
    # RB-Kairos tops out near 3 m/s.
    top_speed=3.0,
    drive_damping=1e6,
    drive_force_limit=1e12,
    # Zero joint friction, or yaw runs about 0.03 rad/s slow.
    joint_friction=0.0,
)
