<?xml version="1.0"?>
<!--
  Three-DOF electro-hydraulic arm modelled on the Purdue rig of Yao & DeBoer (ACC 2002), Fig. 2.
  Published (see README.md beside this file): cylinder bore/rod, strokes, supply pressure, payload range.
  Estimated: link lengths, masses, inertias, attachment geometry (derived in README.md, section "Geometry").
  SI units throughout (m, kg, kg m^2, rad).

  Cylinder attachment frames are fixed "marker" links named <joint>_cyl_base / <joint>_cyl_rod; boomsim adds a
  MuJoCo site on each and spans a spatial tendon between them, so the tendon length is the cylinder's pin-to-pin
  length and its moment is dx_L/dq (eq. 1).

  The joint <limit effort> values are nominal; MuJoCo turns them into actuatorfrcrange, which would clip the
  tendon actuators, so boomsim removes that limit when it builds the model (tested).
-->
<robot name="purdue_arm">
  <mujoco>
    <compiler discardvisual="false" fusestatic="false" angle="radian"/>
  </mujoco>

  <material name="steel"><color rgba="0.55 0.57 0.60 1"/></material>
  <material name="yellow"><color rgba="0.95 0.75 0.10 1"/></material>
  <material name="dark"><color rgba="0.20 0.20 0.22 1"/></material>

  <!-- Base with the 1600 lb counterweight; welded to the world. -->
  <link name="base_link">
    <inertial>
      <origin xyz="0 0 0.15"/>
      <mass value="726"/>
      <inertia ixx="60" ixy="0" ixz="0" iyy="60" iyz="0" izz="80"/>
    </inertial>
    <visual>
      <origin xyz="-0.35 0 0.10"/>
      <geometry><box size="0.9 0.9 0.2"/></geometry>
      <material name="dark"/>
    </visual>
    <visual>
      <origin xyz="0 0 0.22"/>
      <geometry><cylinder radius="0.12" length="0.16"/></geometry>
      <material name="steel"/>
    </visual>
  </link>

  <joint name="swing" type="revolute">
    <parent link="base_link"/>
    <child link="turret"/>
    <origin xyz="0 0 0.30"/>
    <axis xyz="0 0 1"/>
    <limit lower="-0.65" upper="0.65" effort="4000" velocity="1.0"/>
    <dynamics damping="20" friction="0"/>
  </joint>

  <link name="turret">
    <inertial>
      <origin xyz="0.05 0 0.20"/>
      <mass value="60"/>
      <inertia ixx="2.0" ixy="0" ixz="0" iyy="2.0" iyz="0" izz="1.6"/>
    </inertial>
    <visual>
      <origin xyz="0.05 0 0.20"/>
      <geometry><box size="0.35 0.25 0.40"/></geometry>
      <material name="yellow"/>
    </visual>
  </link>

  <joint name="boom" type="revolute">
    <parent link="turret"/>
    <child link="boom"/>
    <origin xyz="0.15 0 0.55"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-0.50" upper="0.80" effort="4000" velocity="1.0"/>
    <dynamics damping="5" friction="0"/>
  </joint>

  <link name="boom">
    <inertial>
      <origin xyz="0.60 0 0"/>
      <mass value="35"/>
      <inertia ixx="0.12" ixy="0" ixz="0" iyy="4.3" iyz="0" izz="4.3"/>
    </inertial>
    <visual>
      <origin xyz="0.60 0 0"/>
      <geometry><box size="1.25 0.08 0.12"/></geometry>
      <material name="yellow"/>
    </visual>
    <visual>
      <origin xyz="0.589 0 -0.12"/>
      <geometry><box size="0.06 0.06 0.24"/></geometry>
      <material name="yellow"/>
    </visual>
    <visual>
      <origin xyz="0.527 0 0.15"/>
      <geometry><box size="0.06 0.06 0.28"/></geometry>
      <material name="yellow"/>
    </visual>
  </link>

  <joint name="stick" type="revolute">
    <parent link="boom"/>
    <child link="stick"/>
    <origin xyz="1.20 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-2.35" upper="-0.95" effort="4000" velocity="1.0"/>
    <dynamics damping="5" friction="0"/>
  </joint>

  <link name="stick">
    <inertial>
      <origin xyz="0.45 0 0"/>
      <mass value="20"/>
      <inertia ixx="0.05" ixy="0" ixz="0" iyy="1.8" iyz="0" izz="1.8"/>
    </inertial>
    <visual>
      <origin xyz="0.40 0 0"/>
      <geometry><box size="1.30 0.07 0.09"/></geometry>
      <material name="yellow"/>
    </visual>
  </link>

  <!-- Payload mount at the stick tip: the dumbbell payload (0-45 kg) is added here per scenario. -->
  <joint name="payload_mount_joint" type="fixed">
    <parent link="stick"/>
    <child link="payload_mount"/>
    <origin xyz="1.00 0 0"/>
  </joint>
  <link name="payload_mount">
    <inertial>
      <mass value="1.0"/>
      <inertia ixx="0.001" ixy="0" ixz="0" iyy="0.001" iyz="0" izz="0.001"/>
    </inertial>
    <visual>
      <geometry><box size="0.10 0.10 0.03"/></geometry>
      <material name="dark"/>
    </visual>
  </link>

  <!-- Cylinder attachment frames (pin centres). -->
  <joint name="swing_cyl_base_joint" type="fixed">
    <parent link="base_link"/><child link="swing_cyl_base"/>
    <origin xyz="0.0715 0.2371 0.25"/>
  </joint>
  <link name="swing_cyl_base"/>
  <joint name="swing_cyl_rod_joint" type="fixed">
    <parent link="turret"/><child link="swing_cyl_rod"/>
    <origin xyz="0.6905 0.0055 -0.05"/>
  </joint>
  <link name="swing_cyl_rod"/>

  <joint name="boom_cyl_base_joint" type="fixed">
    <parent link="turret"/><child link="boom_cyl_base"/>
    <origin xyz="0.165 0 0.325"/>
  </joint>
  <link name="boom_cyl_base"/>
  <joint name="boom_cyl_rod_joint" type="fixed">
    <parent link="boom"/><child link="boom_cyl_rod"/>
    <origin xyz="0.589 0 -0.2375"/>
  </joint>
  <link name="boom_cyl_rod"/>

  <joint name="stick_cyl_base_joint" type="fixed">
    <parent link="boom"/><child link="stick_cyl_base"/>
    <origin xyz="0.527 0 0.285"/>
  </joint>
  <link name="stick_cyl_base"/>
  <joint name="stick_cyl_rod_joint" type="fixed">
    <parent link="stick"/><child link="stick_cyl_rod"/>
    <origin xyz="-0.252 0 0.011"/>
  </joint>
  <link name="stick_cyl_rod"/>
</robot>
