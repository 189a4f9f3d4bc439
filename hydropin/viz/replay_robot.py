"""Which design to draw: the robot loaded by name + a trajectory -> the design it was simulated with.

Step zero of a replay, before :func:`hydropin.viz.adapter.robot_view`. A trajectory of a design
variant (``robot.replace_cylinder(...)``, an optimised design) stores its cylinder table
(``Trajectory.design``); that table comes from a file, so its types and sizes are checked here
(:func:`check_design_table`) before :func:`hydropin.results.trajectory.robot_for_trajectory` rebuilds
the variant.
"""
from __future__ import annotations

import math
from collections.abc import Mapping

import pinocchio as pin

from hydropin.errors import HydropinError
from hydropin.io.trajectory_file import OPTIONAL_FLUID_FIELDS
from hydropin.results.trajectory import robot_for_trajectory

from .adapter import RobotView, fingerprint_of
from .checks import check_identity
from .errors import VizError


def _design_error(what: str, expected: str, got) -> VizError:
    text = repr(got)
    if len(text) > 60:
        text = text[:57] + "..."
    return VizError(
        f"the trajectory's design table is malformed: `{what}` must be {expected}, got {text}. "
        "The file is damaged or was edited; fix: re-run the simulation and save it again"
    )


def _is_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _check_numbers(what: str, v, n: int | None) -> None:
    """``v`` is a finite number (``n`` None) or a list of ``n`` finite numbers, else VizError."""
    if n is None:
        if not _is_number(v):
            raise _design_error(what, "a finite number", v)
        return
    if not (isinstance(v, (list, tuple)) and len(v) == n and all(_is_number(x) for x in v)):
        raise _design_error(what, f"a list of {n} finite numbers", v)


def check_design_table(robot, design) -> None:
    """Types and sizes of a trajectory's design table (``Trajectory.design``), before it is applied.

    The table comes from a file: a hand-edited or damaged one must give one clear message, not
    a ``KeyError`` or ``TypeError`` from deep inside :func:`hydropin.results.trajectory.robot_for_trajectory`.
    Values (positive areas, ...) are checked by the robot itself when the variant is built.
    """
    if not isinstance(design, Mapping):
        raise _design_error("design", "a table (mapping)", design)
    names = list(getattr(robot, "cylinder_names", [c.name for c in getattr(robot, "cylinders", ())]))
    rows = design.get("cylinders", [])
    if not isinstance(rows, (list, tuple)):
        raise _design_error("cylinders", "a list of cylinder tables", rows)
    for i, row in enumerate(rows):
        if not isinstance(row, Mapping):
            raise _design_error(f"cylinders[{i}]", "a cylinder table", row)
        name = row.get("name")
        if not isinstance(name, str) or name not in names:
            raise _design_error(f"cylinders[{i}].name", f"one of the robot's cylinders {names}", name)
        for k, v in row.items():  # every other field is a number, the two pins are 3-vectors [m]
            if k == "name":
                continue
            if k == "mid_length_given":
                if not isinstance(v, bool):
                    raise _design_error(f"cylinders[{i}].mid_length_given", "true or false", v)
                continue
            _check_numbers(f"cylinders[{i}].{k} (cylinder '{name}')", v,
                           3 if k in ("base_point", "rod_point") else None)
    fluid = design.get("fluid", {})
    if not isinstance(fluid, Mapping):
        raise _design_error("fluid", "a table of fluid settings", fluid)
    for k, v in fluid.items():
        if v is None and k in OPTIONAL_FLUID_FIELDS:   # an effect switched off (the paper's arms: no cavitation floor)
            continue
        _check_numbers(f"fluid.{k}", v, None)
    model = robot.model
    if "joint_damping" in design:
        _check_numbers("joint_damping", design["joint_damping"], model.nv)
    if "q_nominal" in design:
        _check_numbers("q_nominal", design["q_nominal"], model.nq)


def robot_for_replay(robot, traj):
    """The design ``traj`` was simulated with, given the robot loaded by name.

    A trajectory of a design variant (``robot.replace_cylinder(...)``, an optimised design) stores
    its cylinder table; :func:`hydropin.results.trajectory.robot_for_trajectory` rebuilds that variant so the
    replay draws the variant's attachments, not the nominal ones. Returns ``robot`` itself when the
    designs match, for a :class:`RobotView`, or for trajectories without design data.

    Raises
    ------
    VizError
        The trajectory belongs to another robot (name) or another structure (joints, cylinders).
    """
    if isinstance(robot, RobotView) or not isinstance(getattr(robot, "model", None), pin.Model):
        return robot  # robot_view() reports non-robots
    if not getattr(traj, "design_fingerprint", ""):
        return robot  # older files / duck-typed trajectories: drawn with the given design
    check_identity(str(getattr(robot, "name", robot.model.name)), fingerprint_of(robot), traj)
    check_design_table(robot, getattr(traj, "design", {}))
    try:
        return robot_for_trajectory(robot, traj)
    except HydropinError as exc:
        raise VizError(f"cannot replay this trajectory on robot '{robot.name}': {exc}") from exc
    except (TypeError, ValueError, KeyError, AttributeError, IndexError) as exc:
        # what check_design_table does not foresee still gets one line, not a traceback
        raise VizError(
            f"cannot replay this trajectory on robot '{robot.name}': its design table is malformed "
            f"({type(exc).__name__}: {exc}); fix: re-run the simulation and save it again"
        ) from exc
