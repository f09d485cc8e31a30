<?xml version="1.0"?>
<!-- A compact planar holonomic base, collision shapes only (a <visual> would need a render device):
     prismatic x, prismatic y, continuous yaw from a fixed root; the chassis collider is a
     0.50 m long x 0.43 m wide x 0.25 m high box, 2 cm above the floor, its length along the robot's
     heading (+x of base_link). The intermediate links carry small masses so the velocity drives
     track their targets within one physics step. -->
<robot name="compact_base">
  <link name="root"/>
  <link name="x_link">
    <inertial><mass value="0.5"/><inertia ixx="0.005" iyy="0.005" izz="0.005" ixy="0" ixz="0" iyz="0"/></inertial>
  </link>
  <link name="y_link">
    <inertial><mass value="0.5"/><inertia ixx="0.005" iyy="0.005" izz="0.005" ixy="0" ixz="0" iyz="0"/></inertial>
  </link>
  <link name="base_link">
    <inertial>
      <origin xyz="0 0 0.145"/>
      <mass value="6.0"/>
      <inertia ixx="0.12" iyy="0.15" izz="0.22" ixy="0" ixz="0" iyz="0"/>
    </inertial>
    <collision>
      <origin xyz="0 0 0.145"/>
      <geometry><box size="0.5 0.43 0.25"/></geometry>
    </collision>
  </link>
  <joint name="base_x" type="prismatic">
    <parent link="root"/><child link="x_link"/><axis xyz="1 0 0"/>
    <limit lower="-100" upper="100" effort="1e9" velocity="100"/>
  </joint>
  <joint name="base_y" type="prismatic">
    <parent link="x_link"/><child link="y_link"/><axis xyz="0 1 0"/>
    <limit lower="-100" upper="100" effort="1e9" velocity="100"/>
  </joint>
  <joint name="base_yaw" type="continuous">
    <parent link="y_link"/><child link="base_link"/><axis xyz="0 0 1"/>
  </joint>
</robot>
