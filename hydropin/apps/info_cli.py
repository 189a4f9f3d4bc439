"""``hydropin info ROBOT``: what a user needs to place cylinder pins on a robot.

The joints (type, axis, origin in the parent link as the URDF writes it, limits, damping, friction),
the links (with their parent joint and mass), the frames (by kind: a link and a joint may share a
name), the nominal posture, and, when the robot is annotated, its cylinders with their pins, lengths
and moment arms at the nominal posture. A URDF without annotations is shown too (no cylinders):
that is when the pins are still to be placed. The URDF's joints as written are read with yourdfpy
(imported here, lazily; without it, Pinocchio's placements are shown).

``hydropin/apps/cli.py`` wires the subcommand with :func:`add_arguments` and :func:`run`.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin

import hydropin as hp
from hydropin.errors import AnnotationError
from hydropin.io.annotations import read_urdf_annotations
from hydropin.model.loader import default_nominal, locate_robot
from hydropin.model.validation import check_urdf_structure, yourdfpy_urdf
from hydropin.physics.configuration import joint_kind_name
from hydropin.physics.frames import KIND_ORDER

__all__ = ["add_arguments", "run", "describe"]

_KIND = {pin.FrameType.BODY: "link", pin.FrameType.JOINT: "joint", pin.FrameType.FIXED_JOINT: "fixed joint",
         pin.FrameType.OP_FRAME: "operational", pin.FrameType.SENSOR: "sensor"}


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The options of ``hydropin info``."""
    p.add_argument("robot", help="bundled robot name, URDF, sidecar .hydro.toml, or example-robot-data name")
    p.add_argument("--annotations", metavar="TOML", help="sidecar .hydro.toml (then its cylinders are shown)")
    p.add_argument("--floating-base", action="store_true", help="a URDF without annotations: hang it on a "
                                                                "free-flyer (as floating_base = true would)")


def _urdf_parts(text: str) -> tuple[dict[str, Any], dict[str, float]]:
    """(joint name -> yourdfpy joint (axis, origin 4x4, limit) as the URDF writes it, link name -> mass [kg]);
    empty without yourdfpy."""
    try:
        urdf = yourdfpy_urdf(text)
    except ImportError:
        return {}, {}
    masses = {link.name: float(link.inertial.mass) for link in urdf.robot.links
              if link.inertial is not None and link.inertial.mass is not None}
    return {j.name: j for j in urdf.robot.joints}, masses


def _fmt(v, digits: int = 4) -> str:
    return "(" + ", ".join(f"{float(x) + 0.0:.{digits}g}" for x in np.asarray(v).ravel()) + ")"   # no "-0"


def _rpy(T: np.ndarray) -> np.ndarray:
    return np.asarray(pin.rpy.matrixToRpy(np.asarray(T)[:3, :3]))


def _model_of(args) -> tuple[Any, Any, str, str]:
    """(Robot or None, Pinocchio model, URDF text, name shown)."""
    path, bundled, _, shown, _ = locate_robot(args.robot)
    if path.name.endswith(".toml") or args.annotations is not None:
        robot = hp.load_robot(args.robot, annotations=args.annotations)
        return robot, robot.model, robot.urdf_text or "", robot.name
    text = path.read_text(encoding="utf-8")
    if read_urdf_annotations(text, str(path)) is not None:
        robot = hp.load_robot(args.robot)
        return robot, robot.model, text, robot.name
    check_urdf_structure(text, str(path))
    model = pin.buildModelFromXML(text, pin.JointModelFreeFlyer()) if args.floating_base else \
        pin.buildModelFromXML(text)
    return None, model, text, bundled or Path(path).stem


def describe(robot_ref: str, annotations: str | None = None, *, floating_base: bool = False) -> str:
    """The text ``hydropin info`` prints for a robot (see the module docstring)."""
    return "\n".join(_lines(argparse.Namespace(robot=robot_ref, annotations=annotations,
                                               floating_base=floating_base)))


def _lines(args) -> list[str]:
    robot, model, text, name = _model_of(args)
    urdf, masses = _urdf_parts(text) if text else ({}, {})
    q = robot.q_nominal if robot is not None else default_nominal(model)
    damping = robot.joint_damping if robot is not None else np.asarray(model.damping)
    friction = np.asarray(model.friction)
    out = [f"robot '{name}': nq = {model.nq}, nv = {model.nv}, {model.njoints - 1} joints, "
           f"mass {sum(float(model.inertias[j].mass) for j in range(model.njoints)):.4g} kg"
           + ("" if robot is None else f", {len(robot.cylinders)} cylinder(s)")
           + ("" if robot is not None else " (no hydraulic annotations: no cylinders yet)")]
    out += ["", "joints (origin: in the parent link, as the URDF writes it; axis: in the joint frame)"]
    lo, hi = np.asarray(model.lowerPositionLimit), np.asarray(model.upperPositionLimit)
    for j in range(1, model.njoints):
        jm, jname = model.joints[j], model.names[j]
        kind = joint_kind_name(jm.shortname())
        iq, iv = int(jm.idx_q), int(jm.idx_v)
        uj = urdf.get(jname)
        if uj is not None and uj.origin is not None:
            origin = f"xyz {_fmt(uj.origin[:3, 3])} rpy {_fmt(_rpy(uj.origin))}"
        else:
            M = model.jointPlacements[j]
            origin = f"xyz {_fmt(M.translation)} rpy {_fmt(pin.rpy.matrixToRpy(M.rotation))}"
        axis = f" axis {_fmt(uj.axis, 3)}" if uj is not None and uj.axis is not None and jm.nv == 1 else ""
        parent = model.names[model.parents[j]]
        if jm.nq == 1:
            limits = f" limits [{lo[iq]:.4g}, {hi[iq]:.4g}]" if np.isfinite(lo[iq]) and np.isfinite(hi[iq]) else ""
            nominal = f" nominal {q[iq]:.4g}"
        else:
            limits, nominal = "", f" nominal {_fmt(q[iq:iq + jm.nq])}"
        extra = f" damping {damping[iv]:.3g}" if jm.nv and damping[iv] else ""
        extra += f" friction {friction[iv]:.3g}" if jm.nv and friction[iv] else ""
        out.append(f"  {jname}: {kind}, after '{parent}', {origin}{axis}{limits}{nominal}{extra}")
    out += ["", "links (the joint that moves them" + (", their <mass>)" if masses else ")")]
    for f in model.frames:
        if f.type == pin.FrameType.BODY:
            mass = f", {masses[f.name]:.4g} kg" if f.name in masses else ""
            out.append(f"  {f.name}: moved by '{model.names[f.parentJoint]}'{mass}")
    out += ["", "frames (a name shared by a link and a joint means the link; 'joint:NAME' asks for the other)"]
    by_name: dict[str, list[str]] = {}
    for f in model.frames:
        by_name.setdefault(f.name, []).append(_KIND.get(f.type, str(f.type)))
    order = [_KIND[k] for k in KIND_ORDER]
    for fname, kinds in sorted(by_name.items()):
        kinds = sorted(set(kinds), key=lambda k: order.index(k) if k in order else 99)
        out.append(f"  {fname}: {' and '.join(kinds)}" + (" (shared name)" if len(kinds) > 1 else ""))
    out += ["", "nominal posture q_nominal: " + _fmt(q)]
    if robot is None:
        out += ["", f"cylinders: none. Write a sidecar (docs/annotations.md) and run "
                    f"`hydropin info {args.robot} --annotations FILE.hydro.toml`."]
        return out
    kin = hp.cylinder_kinematics(robot, robot.q_nominal)
    out += ["", "cylinders at the nominal posture (moment arm: ∂l/∂q, m/rad or m/m, per joint it spans)"]
    for i, c in enumerate(robot.cylinders):
        arms = ", ".join(f"{model.names[j]} {kin.G[i, model.idx_vs[j]]:+.4g}" for j in range(1, model.njoints)
                         if model.joints[j].nv == 1 and abs(kin.G[i, model.idx_vs[j]]) > 1e-12)
        out.append(f"  {c.name}: base '{c.base_link}' {_fmt(c.base_point)}, rod end '{c.rod_link}' "
                   f"{_fmt(c.rod_point)}; length {kin.l[i]:.4g} m (mid-stroke {c.mid_length:.4g} m), stroke "
                   f"{c.stroke:.4g} m, piston {kin.x[i]:+.4g} m; moment arms: {arms or 'none (spans no joint)'}")
    return out


def run(args) -> int:
    """``hydropin info``: print the description; hydropin errors propagate (the entry point prints them)."""
    if args.annotations is not None and not str(args.annotations).strip():
        raise AnnotationError("--annotations: empty path; pass a .hydro.toml file.")
    print("\n".join(_lines(args)))
    return 0
