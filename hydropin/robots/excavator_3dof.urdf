<?xml version="1.0"?>
<!-- hydropin "excavator_3dof": a planar boom-stick-bucket arm (about 1/10 of a mini excavator).
     Same conventions as the paper robots (docs/physics.md section 8): links along +x of their
     joint frames, joint axes -y (positive q raises a link), uniform solid rods (radius 0.04 m),
     boom foot on a fixed turret/pedestal at H0 = 0.5 m, tip frame at the bucket teeth.
     Dimensions, masses and hydraulics are plausible made-up values, not a real machine:
     ps = 20 MPa, mineral oil b = 1.5 GPa, hose dead volumes 0.05 L, valve
     k = 1.78e-4 m^2/(s sqrt(Pa)) = 20 L/min at 3.5 MPa per land with the spool fully open at
     u = 1 mm. The bucket cylinder is mounted on the boom (not on the stick, unlike real machines)
     so that it spans the stick and bucket joints. Nominal posture (mid-stroke):
     boom 0.6, stick -1.7, bucket -0.9 rad; every |x| < L/2 for |dq_i| <= 0.5 rad. Joint damping
     gives a Merritt damping ratio of about 0.15 per joint (the paper arm's D = 363 gives 0.17). -->
<robot name="excavator_3dof" xmlns:hydro="https://hydropin.org/schema/1">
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
      <origin xyz="0 0 0.25" rpy="0 0 0"/>
      <geometry><box size="0.3 0.3 0.5"/></geometry>
      <material name="pedestal_grey"/>
    </visual>
  </link>
  <joint name="world_to_pedestal" type="fixed">
    <parent link="world"/>
    <child link="pedestal"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
  </joint>
  <link name="boom">
    <inertial>
      <origin xyz="0.5 0 0" rpy="0 0 0"/>
      <mass value="60.0"/>
      <inertia ixx="0.048" ixy="0" ixz="0" iyy="5.024" iyz="0" izz="5.024"/>
    </inertial>
    <visual>
      <origin xyz="0.5 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.04" length="1.0"/></geometry>
      <material name="link_orange"/>
    </visual>
    <visual>
      <origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.06" length="0.12"/></geometry>
      <material name="joint_grey"/>
    </visual>
  </link>
  <joint name="boom_joint" type="revolute">
    <parent link="pedestal"/>
    <child link="boom"/>
    <origin xyz="0 0 0.5" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-3.141592653589793" upper="3.141592653589793" effort="10000" velocity="10"/>
  </joint>
  <link name="stick">
    <inertial>
      <origin xyz="0.35 0 0" rpy="0 0 0"/>
      <mass value="35.0"/>
      <inertia ixx="0.028000000000000004" ixy="0" ixz="0" iyy="1.4431666666666665" iyz="0" izz="1.4431666666666665"/>
    </inertial>
    <visual>
      <origin xyz="0.35 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.04" length="0.7"/></geometry>
      <material name="link_blue"/>
    </visual>
    <visual>
      <origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.06" length="0.12"/></geometry>
      <material name="joint_grey"/>
    </visual>
  </link>
  <joint name="stick_joint" type="revolute">
    <parent link="boom"/>
    <child link="stick"/>
    <origin xyz="1.0 0 0" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-3.141592653589793" upper="3.141592653589793" effort="10000" velocity="10"/>
  </joint>
  <link name="bucket">
    <inertial>
      <origin xyz="0.15 0 0" rpy="0 0 0"/>
      <mass value="25.0"/>
      <inertia ixx="0.02" ixy="0" ixz="0" iyy="0.1975" iyz="0" izz="0.1975"/>
    </inertial>
    <visual>
      <origin xyz="0.15 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.04" length="0.3"/></geometry>
      <material name="link_green"/>
    </visual>
    <visual>
      <origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.06" length="0.12"/></geometry>
      <material name="joint_grey"/>
    </visual>
  </link>
  <joint name="bucket_joint" type="revolute">
    <parent link="stick"/>
    <child link="bucket"/>
    <origin xyz="0.7 0 0" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-3.141592653589793" upper="3.141592653589793" effort="10000" velocity="10"/>
  </joint>
  <!-- massless tip frame (no <inertial>): Pinocchio merges it into the last link as a BODY frame -->
  <link name="tip">
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.06"/></geometry>
      <material name="tip_red"/>
    </visual>
  </link>
  <joint name="tip_joint" type="fixed">
    <parent link="bucket"/>
    <child link="tip"/>
    <origin xyz="0.3 0 0" rpy="0 0 0"/>
  </joint>
  <hydro:hydraulics version="1"
      bulk_modulus="1.5e9"
      bulk_modulus_slope="0"
      supply_pressure="20.0e6"
      tank_pressure="0"
      joint_damping="1000"
      end_effector="tip">
    <hydro:nominal joint="boom_joint" position="0.6"/>
    <hydro:nominal joint="stick_joint" position="-1.7"/>
    <hydro:nominal joint="bucket_joint" position="-0.9"/>
    <hydro:damping joint="boom_joint" value="3750.0"/>
    <hydro:damping joint="bucket_joint" value="85.0"/>
    <hydro:cylinder name="boom"
        cap_area="1.9635e-3" head_area="1.3477e-3" stroke="0.35"
        cap_dead_volume="5.0e-5" head_dead_volume="5.0e-5"
        flow_coefficient="1.78e-4" viscous_friction="0">
      <!-- bore 50 mm, rod 28 mm; turret (below and in front of the boom foot) to boom underside -->
      <hydro:base link="pedestal" xyz="0.12 0 0.2"/>
      <hydro:rod_end link="boom" xyz="0.5 0 -0.1"/>
    </hydro:cylinder>
    <hydro:cylinder name="stick"
        cap_area="1.2566e-3" head_area="8.765e-4" stroke="0.30"
        cap_dead_volume="5.0e-5" head_dead_volume="5.0e-5"
        flow_coefficient="1.78e-4" viscous_friction="0">
      <!-- bore 40 mm, rod 22 mm; boom top to the stick heel behind the stick pivot -->
      <hydro:base link="boom" xyz="0.3 0 0.12"/>
      <hydro:rod_end link="stick" xyz="-0.18 0 0.06"/>
    </hydro:cylinder>
    <hydro:cylinder name="bucket"
        cap_area="8.042e-4" head_area="5.498e-4" stroke="0.25"
        cap_dead_volume="5.0e-5" head_dead_volume="5.0e-5"
        flow_coefficient="1.78e-4" viscous_friction="0">
      <!-- bore 32 mm, rod 18 mm; spans TWO joints: boom nose to the bucket lever (G row (0, +, +)) -->
      <hydro:base link="boom" xyz="0.907 0 0.062"/>
      <hydro:rod_end link="bucket" xyz="0.078 0 -0.062"/>
    </hydro:cylinder>
  </hydro:hydraulics>
</robot>
