<?xml version="1.0"?>
<!-- RB-Kairos, collision shapes only (a <visual> would need a render device).
     A planar holonomic base: prismatic x, prismatic y, continuous yaw, from a
     fixed root; the chassis collider is the build's 0.706 m wide x 0.929 m long
     x 0.492 m high box, its length along the robot's heading (+x of base_link).
     The intermediate links carry small masses so the velocity drives track
     their targets within one physics step. -->
<robot name="rb_kairos">
  <link name="root"/>
  <link name="x_link">
    <inertial><mass value="1.0"/><inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial>
  </link>
  <link name="y_link">
    <inertial><mass value="1.0"/><inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial>
  </link>
  <link name="base_link">
    <inertial>
      <origin xyz="0 0 0.254"/>
      <mass value="10.0"/>
      <inertia ixx="0.5" iyy="0.5" izz="0.8" ixy="0" ixz="0" iyz="0"/>
    </inertial>
    <collision>
      <origin xyz="0 0 0.2542"/>
      <geometry><box size="0.9294 0.7058 0.4915"/></geometry>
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
