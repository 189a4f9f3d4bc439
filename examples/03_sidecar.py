"""3. Annotate a URDF you cannot edit with a sidecar TOML: a plain two-link arm written inline,
given one cylinder per joint (the second spans from the world to link 2 over two joints).

Usage: python 03_sidecar.py
"""

from pathlib import Path

import hydropin as hp

folder = Path("example-output")
folder.mkdir(exist_ok=True)
link = """<link name="{n}"><inertial><origin xyz="0.25 0 0"/><mass value="2"/>
  <inertia ixx="0.001" iyy="0.04" izz="0.04" ixy="0" ixz="0" iyz="0"/></inertial></link>"""
(folder / "plain.urdf").write_text(f"""<robot name="plain">
  <link name="base"/>{link.format(n="l1")}{link.format(n="l2")}
  <joint name="j1" type="revolute"><parent link="base"/><child link="l1"/><origin xyz="0 0 0.3"/>
    <axis xyz="0 -1 0"/><limit lower="-2" upper="2" effort="1e4" velocity="5"/></joint>
  <joint name="j2" type="revolute"><parent link="l1"/><child link="l2"/><origin xyz="0.5 0 0"/>
    <axis xyz="0 -1 0"/><limit lower="-2" upper="2" effort="1e4" velocity="5"/></joint>
</robot>""")
cylinder = """[[hydraulics.cylinder]]
name = "{name}"
cap_area = 7.0e-4
head_area = 5.4e-4
stroke = 0.1
cap_dead_volume = 2e-6
head_dead_volume = 2e-6
flow_coefficient = 1.6e-7
base = {{ link = "base", xyz = {base} }}
rod_end = {{ link = "{rod_link}", xyz = [0.2, 0.0, 0.0] }}
"""
(folder / "plain.hydro.toml").write_text("""[hydraulics]
version = 1
bulk_modulus = 1.5e9
supply_pressure = 7.0e6
joint_damping = 50.0
[hydraulics.nominal]
j2 = -0.8
""" + cylinder.format(name="shoulder", base=[0.0, 0.0, 0.15], rod_link="l1")
    + cylinder.format(name="long", base=[-0.1, 0.0, 0.1], rod_link="l2"))
robot = hp.load_robot(folder / "plain.urdf", annotations=folder / "plain.hydro.toml")
from hydropin.physics.kinematics import cylinder_kinematics

kin = cylinder_kinematics(robot, robot.q_nominal)
print(robot)
print("G (m x nv) at the nominal posture:\n", kin.G)
traj = hp.simulate(robot, robot.rest_state(), 0.05, hp.inputs.step([5e-4, -5e-4]), rtol=1e-7)
print("after 0.05 s of a step input, q =", traj.q[-1])
