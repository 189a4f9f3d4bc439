"""Annotations of the three example-robot-data robots of the first-day trial (issue 24), as Python dicts.

Not real machines: "what-if" hydraulic versions of Unitree's Z1 arm (3 cylinders on its parallel
pitch joints 2-4), of the Solo12 quadruped (4 knee cylinders, a floating base standing on the
ground) and of the Franka Panda (the bundled ``panda_3cyl`` sidecar's three cylinders). Given as
dicts (``load_robot(..., annotations=dict)``) so the tests need no files.
"""

from __future__ import annotations

import copy

#: HyQ-class small cylinders (bore 16 mm / rod 10 mm), 16 MPa supply.
_SMALL = dict(cap_area=2.0e-4, head_area=1.2e-4, stroke=0.06, cap_dead_volume=2.0e-6, head_dead_volume=2.0e-6,
              flow_coefficient=2.0e-5, viscous_friction=50.0)
#: Solo12 knees: bore 8 mm class, 40 mm stroke.
_KNEE = dict(cap_area=5.0e-5, head_area=3.0e-5, stroke=0.04, cap_dead_volume=5.0e-7, head_dead_volume=5.0e-7,
             flow_coefficient=5.0e-6, viscous_friction=20.0)

Z1 = {"hydraulics": {
    "version": 1, "bulk_modulus": 1.5e9, "supply_pressure": 16.0e6, "end_effector": "gripperStator",
    "nominal": {"joint2": 1.0, "joint3": -1.2, "joint4": 0.2, "jointGripper": -0.5},
    "cylinder": [
        {"name": "shoulder", **_SMALL, "base": {"link": "link01", "xyz": [0.09, 0.0, 0.045]},
         "rod_end": {"link": "link02", "xyz": [-0.10, 0.0, 0.04]}},
        {"name": "elbow", **_SMALL, "base": {"link": "link02", "xyz": [-0.18, 0.0, 0.05]},
         "rod_end": {"link": "link03", "xyz": [0.06, 0.0, 0.05]}},
        {"name": "wrist", **_SMALL, "base": {"link": "link03", "xyz": [0.08, 0.0, 0.0]},
         "rod_end": {"link": "link04", "xyz": [0.03, 0.0, 0.04]}},
    ],
}}
Z1_URDF = "example-robot-data:z1_description/urdf/z1.urdf"

_LEGS = {"FL": 1.0, "FR": 1.0, "HL": -1.0, "HR": -1.0}   # front legs bend their knees backwards
SOLO12 = {"hydraulics": {
    "version": 1, "bulk_modulus": 1.5e9, "supply_pressure": 16.0e6, "floating_base": True,
    "joint_damping": 0.5, "end_effector": "FL_FOOT",
    "nominal": {"root_joint": [0.0, 0.0, 0.2229, 0.0, 0.0, 0.0, 1.0],   # feet on z = 0
                **{f"{leg}_HFE": 0.8 * s for leg, s in _LEGS.items()},
                **{f"{leg}_KFE": -1.6 * s for leg, s in _LEGS.items()}},
    "cylinder": [
        {"name": f"{leg}_knee", **_KNEE,
         "base": {"link": f"{leg}_UPPER_LEG", "xyz": [0.03 * s, 0.03745 if leg[1] == "L" else -0.03745, -0.07]},
         "rod_end": {"link": f"{leg}_LOWER_LEG", "xyz": [0.025 * s, 0.0, -0.03]}}
        for leg, s in _LEGS.items()
    ],
}}
SOLO12_URDF = "example-robot-data:solo_description/robots/solo12.urdf"
SOLO12_FEET = ["FL_FOOT", "FR_FOOT", "HL_FOOT", "HR_FOOT"]

PANDA_URDF = "example-robot-data:panda_description/urdf/panda.urdf"


def annotations(which: str) -> dict:
    """A deep copy of one robot's annotation dict (``"z1"``, ``"solo12"``)."""
    return copy.deepcopy({"z1": Z1, "solo12": SOLO12}[which])
