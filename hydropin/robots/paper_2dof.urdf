<?xml version="1.0"?>
<!-- hydropin reference robot "paper_2dof" (paper Fig. 2, Table I), built exactly as
     docs/physics.md section 8: planar, links along +x of their joint frames, joint axes -y
     (positive q raises a link), uniform solid rods of radius 0.02 m, joint 1 on a fixed
     pedestal at H0 = 0.3 m. The nominal posture is mid-stroke (no mid_length given). -->
<robot name="paper_2dof" xmlns:hydro="https://hydropin.org/schema/1">
  <material name="pedestal_grey"><color rgba="0.35 0.35 0.38 1"/></material>
  <material name="joint_grey"><color rgba="0.2 0.2 0.2 1"/></material>
  <material name="link_orange"><color rgba="0.95 0.55 0.1 1"/></material>
  <material name="link_blue"><color rgba="0.15 0.45 0.85 1"/></material>
  <material name="link_green"><color rgba="0.2 0.7 0.3 1"/></material>
  <material name="tip_red"><color rgba="0.85 0.1 0.1 1"/></material>
  <link name="world"/>
  <!-- fixed vertical pedestal: frame at the floor, joint 1 at height H0 -->
  <link name="pedestal">
    <visual>
      <origin xyz="0 0 0.15" rpy="0 0 0"/>
      <geometry><box size="0.08 0.08 0.3"/></geometry>
      <material name="pedestal_grey"/>
    </visual>
  </link>
  <joint name="world_to_pedestal" type="fixed">
    <parent link="world"/>
    <child link="pedestal"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
  </joint>
  <link name="link1">
    <inertial>
      <origin xyz="0.25 0 0" rpy="0 0 0"/>
      <mass value="4.0"/>
      <inertia ixx="0.0008" ixy="0" ixz="0" iyy="0.08373333333333333" iyz="0" izz="0.08373333333333333"/>
    </inertial>
    <visual>
      <origin xyz="0.25 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.02" length="0.5"/></geometry>
      <material name="link_orange"/>
    </visual>
    <visual>
      <origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.03" length="0.06"/></geometry>
      <material name="joint_grey"/>
    </visual>
  </link>
  <joint name="joint1" type="revolute">
    <parent link="pedestal"/>
    <child link="link1"/>
    <origin xyz="0 0 0.3" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-3.141592653589793" upper="3.141592653589793" effort="10000" velocity="10"/>
  </joint>
  <link name="link2">
    <inertial>
      <origin xyz="0.25 0 0" rpy="0 0 0"/>
      <mass value="3.0"/>
      <inertia ixx="0.0006" ixy="0" ixz="0" iyy="0.0628" iyz="0" izz="0.0628"/>
    </inertial>
    <visual>
      <origin xyz="0.25 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.02" length="0.5"/></geometry>
      <material name="link_blue"/>
    </visual>
    <visual>
      <origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.03" length="0.06"/></geometry>
      <material name="joint_grey"/>
    </visual>
  </link>
  <joint name="joint2" type="revolute">
    <parent link="link1"/>
    <child link="link2"/>
    <origin xyz="0.5 0 0" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-3.141592653589793" upper="3.141592653589793" effort="10000" velocity="10"/>
  </joint>
  <!-- massless tip frame (no <inertial>): Pinocchio merges it into the last link as a BODY frame -->
  <link name="tip">
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.03"/></geometry>
      <material name="tip_red"/>
    </visual>
  </link>
  <joint name="tip_joint" type="fixed">
    <parent link="link2"/>
    <child link="tip"/>
    <origin xyz="0.5 0 0" rpy="0 0 0"/>
  </joint>
  <hydro:hydraulics version="1"
      bulk_modulus="1.5e9"
      bulk_modulus_slope="0"
      supply_pressure="7.0e6"
      tank_pressure="0"
      vapour_pressure="off"
      joint_damping="363"
      end_effector="tip">
    <hydro:nominal joint="joint2" position="-1.0471975511965976"/>
    <hydro:cylinder name="cyl1"
        cap_area="7.0e-4" head_area="5.4e-4" stroke="0.075"
        cap_dead_volume="2.0e-6" head_dead_volume="2.0e-6"
        flow_coefficient="1.63e-7" viscous_friction="0">
      <hydro:base link="pedestal" xyz="0 0 0.15"/>
      <hydro:rod_end link="link1" xyz="0.2 0 0"/>
    </hydro:cylinder>
    <hydro:cylinder name="cyl2"
        cap_area="7.0e-4" head_area="5.4e-4" stroke="0.075"
        cap_dead_volume="2.0e-6" head_dead_volume="2.0e-6"
        flow_coefficient="1.63e-7" viscous_friction="0">
      <hydro:base link="link1" xyz="0.35 0 0"/>
      <hydro:rod_end link="link2" xyz="0.2 0 0"/>
    </hydro:cylinder>
  </hydro:hydraulics>
</robot>
