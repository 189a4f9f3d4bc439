"""Shared inputs of the hostile-input tests: small URDF and sidecar templates, and a CLI runner that
requires one line naming the culprit (never a traceback)."""


from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path
from xml.sax.saxutils import quoteattr

REPO = Path(__file__).resolve().parents[1]
IS_ROOT = hasattr(os, "getuid") and os.getuid() == 0
NOBODY = 65534



def cli_env(tmp_path: Path, **extra) -> dict:
    env = dict(os.environ, PYTHONWARNINGS="always")
    env.setdefault("HYDROPIN_CACHE_DIR", str(tmp_path / "cli-cache"))
    env["PYTHONPATH"] = os.pathsep.join([str(REPO), env.get("PYTHONPATH", "")])
    env.update({k: str(v) for k, v in extra.items()})
    return env


def cli(tmp_path: Path, *argv, pattern: str, timeout: float = 120, **env) -> subprocess.CompletedProcess:
    """Run the CLI; require a non-zero exit, no traceback, and ``pattern`` in its stderr."""
    proc = subprocess.run([sys.executable, "-m", "hydropin", *map(str, argv)], capture_output=True, text=True,
                          timeout=timeout, cwd=tmp_path, env=cli_env(tmp_path, **env))
    assert proc.returncode != 0, proc.stdout + proc.stderr
    assert "Traceback" not in proc.stderr, proc.stderr
    assert re.search(pattern, proc.stderr), proc.stderr
    return proc


MINI_URDF = """<?xml version="1.0"?>
<robot name="mini" xmlns:hydro="https://hydropin.org/schema/1">
  <link name="world"/>
  <link name="pedestal"/>
  <joint name="fix" type="fixed"><parent link="world"/><child link="pedestal"/></joint>
  <link name="link1">
    <inertial><origin xyz="0.25 0 0"/><mass value="{mass}"/>
      <inertia ixx="{ixx}" ixy="0" ixz="0" iyy="{iyy}" iyz="0" izz="{izz}"/></inertial>
  </link>
  <joint name="joint1" type="revolute"><parent link="pedestal"/><child link="link1"/>
    <origin xyz="0 0 0.3"/><axis xyz="0 -1 0"/>\
<limit lower="{lower}" upper="{upper}" effort="1e4" velocity="10"/></joint>
  <link name="tip"/>
  <joint name="tip_joint" type="fixed"><parent link="link1"/><child link="tip"/><origin xyz="0.5 0 0"/></joint>
  {hydraulics}
</robot>
"""
ROBOT_ATTRS = dict(version="1", bulk_modulus="1.5e9", supply_pressure="7.0e6", tank_pressure="0",
                   joint_damping="363", end_effector="tip")
CYL_ATTRS = dict(name="cyl1", cap_area="7.0e-4", head_area="5.4e-4", stroke="0.075", cap_dead_volume="2.0e-6",
                 head_dead_volume="2.0e-6", flow_coefficient="1.63e-7", viscous_friction="0")


def _attrs(d: dict) -> str:
    return " ".join(f"{k}={quoteattr(str(v))}" for k, v in d.items() if v is not None)


def mini_urdf(robot=None, cyl=None, extra="", base="0 0 0.15", rod="0.2 0 0", hydraulics=True, **inertial) -> str:
    r, c = {**ROBOT_ATTRS, **(robot or {})}, {**CYL_ATTRS, **(cyl or {})}
    block = (f'<hydro:hydraulics {_attrs(r)}>{extra}<hydro:cylinder {_attrs(c)}>'
             f'<hydro:base link="pedestal" xyz={quoteattr(base)}/><hydro:rod_end link="link1" xyz={quoteattr(rod)}/>'
             '</hydro:cylinder></hydro:hydraulics>') if hydraulics else ""
    values = dict(mass="4", ixx="0.0008", iyy="0.0837", izz="0.0837", lower="-3", upper="3")
    values.update({k: str(v) for k, v in inertial.items()})
    return MINI_URDF.format(hydraulics=block, **values)


SIDECAR_HEAD = """[hydraulics]
version = 1
urdf = "plain.urdf"
bulk_modulus = {bulk_modulus}
bulk_modulus_slope = {bulk_modulus_slope}
supply_pressure = {supply_pressure}
tank_pressure = {tank_pressure}
joint_damping = {joint_damping}
end_effector = "tip"

[[hydraulics.cylinder]]
name = "cyl1"
cap_area = {cap_area}
head_area = {head_area}
stroke = {stroke}
cap_dead_volume = 2.0e-6
head_dead_volume = 2.0e-6
flow_coefficient = {flow_coefficient}
viscous_friction = {viscous_friction}
base = {{ link = "pedestal", xyz = {base} }}
rod_end = {{ link = "link1", xyz = [0.2, 0.0, 0.0] }}
{more}
"""
SIDECAR_DEFAULTS = dict(bulk_modulus="1.5e9", bulk_modulus_slope="0.0", supply_pressure="7.0e6", tank_pressure="0.0",
                        joint_damping="363.0", cap_area="7.0e-4", head_area="5.4e-4", stroke="0.075",
                        flow_coefficient="1.63e-7", viscous_friction="0.0", base="[0.0, 0.0, 0.15]", more="")


def sidecar(tmp_path: Path, name="mini.hydro.toml", **fields) -> Path:
    (tmp_path / "plain.urdf").write_text(mini_urdf(hydraulics=False), encoding="utf-8")
    path = tmp_path / name
    path.write_text(SIDECAR_HEAD.format(**{**SIDECAR_DEFAULTS, **fields}), encoding="utf-8")
    return path


def urdf_file(tmp_path: Path, text: str, name="mini.urdf") -> Path:
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


SPACE = """name = "hostile"
robot = "paper_2dof"
{top}
[[variables]]
name = "b1"
cylinder = "cyl1"
field = "rod_point"
component = "x"
bounds = {bounds}
{variables}
"""


def space_file(tmp_path: Path, top: str = "", bounds: str = "[0.15, 0.30]", variables: str = "",
               name="space.toml") -> Path:
    path = tmp_path / name
    path.write_text(SPACE.format(top=top, bounds=bounds, variables=variables), encoding="utf-8")
    return path
