"""URDF texts with an XML encoding declaration (as many example-robot-data files carry) read by yourdfpy.

lxml refuses a ``str`` with ``<?xml ... encoding="UTF-8"?>``; `hydropin info` on such a robot used to end
in a traceback from yourdfpy's fallback parser.
"""

from __future__ import annotations

import subprocess
import sys

import pytest

from hydropin.model.validation import yourdfpy_findings, yourdfpy_urdf

BODY = """<robot name="two">
  <link name="base"/>
  <link name="arm"><inertial><mass value="1.5"/>
    <inertia ixx="1" iyy="1" izz="1" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <joint name="j1" type="revolute"><parent link="base"/><child link="arm"/><axis xyz="0 1 0"/>
    <limit lower="-1" upper="1" effort="1" velocity="1"/></joint>
</robot>"""


@pytest.mark.parametrize("declaration", ['<?xml version="1.0" encoding="UTF-8"?>\n',
                                         "<?xml version='1.0' encoding='utf-8'?>\n", '<?xml version="1.0"?>\n', ""])
def test_a_declared_encoding_is_read(declaration):
    urdf = yourdfpy_urdf(declaration + BODY)
    assert sorted(link.name for link in urdf.robot.links) == ["arm", "base"]
    assert [j.name for j in urdf.robot.joints] == ["j1"]
    assert urdf.robot.links[[lk.name for lk in urdf.robot.links].index("arm")].inertial.mass == 1.5


@pytest.mark.parametrize("declaration", ['<?xml version="1.0" encoding="UTF-8"?>\n', ""])
def test_findings_of_a_declared_text_are_yourdfpys_not_a_parse_failure(declaration):
    broken = declaration + BODY.replace('type="revolute"', 'type="hinge"')
    found = yourdfpy_findings(broken)
    assert len(found) == 1 and "type" in found[0] and "revolute" in found[0], found   # yourdfpy's own finding
    assert yourdfpy_findings(declaration + BODY) == []


def test_info_on_an_example_robot_data_arm_with_a_declaration():
    out = subprocess.run([sys.executable, "-m", "hydropin", "info", "example-robot-data:so100"], capture_output=True,
                         text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    assert "Traceback" not in out.stderr and "encoding declaration" not in out.stderr, out.stderr
    assert "shoulder_lift: revolute" in out.stdout and "gripper: link and joint (shared name)" in out.stdout
