"""The three exact representations of the hydraulic state (physics.md §2–§4)."""

from __future__ import annotations

from hydropin.errors import SimulationError
from hydropin.representations.base import Representation
from hydropin.representations.casimir import CasimirRepresentation
from hydropin.representations.pressure import PressureRepresentation
from hydropin.representations.reduced import ReducedRepresentation

REPRESENTATIONS: dict[str, type[Representation]] = {
    "pressure": PressureRepresentation,
    "casimir": CasimirRepresentation,
    "reduced": ReducedRepresentation,
}


def get_representation(name: str | Representation, robot, params=None, **options) -> Representation:
    """A representation instance for ``robot``.

    Parameters
    ----------
    name : str or Representation
        ``"pressure"``, ``"casimir"`` or ``"reduced"`` (an instance is returned unchanged).
    robot : Robot
    params : CylinderParams, optional
        Cylinder data of a design variant (default ``robot.params``).
    **options
        ``reference="mid"|"area"``: Casimir reference volume (ignored by ``pressure``).
    """
    if isinstance(name, Representation):
        return name
    cls = REPRESENTATIONS.get(name) if isinstance(name, str) else None
    if cls is None:
        raise SimulationError(f"unknown representation {name!r}; choose one of {sorted(REPRESENTATIONS)}.")
    if cls is PressureRepresentation:
        options.pop("reference", None)
    return cls(robot, params, **options)


def convert_state(robot, x, source: str, target: str, **options):
    """Exact conversion of a state vector between representations.

    Parameters
    ----------
    robot : Robot
    x : (nx,) array
        ``[q (nq), v (nv), h1 (m), h2 (m)]`` in ``source``; hydraulic entries in Pa.
    source, target : str
        Representation names.
    **options
        ``reference="mid"|"area"`` for the Casimir forms.

    Returns
    -------
    (nx,) array in ``target``.
    """
    import numpy as np

    x = np.asarray(x, dtype=float)
    n = robot.nq + robot.nv
    src = get_representation(source, robot, **options)
    dst = get_representation(target, robot, **options)
    q = x[: robot.nq]
    pc, ph = src.pressures_from_state(robot, q, x[n: n + robot.m], x[n + robot.m:])
    h1, h2 = dst.state_from_pressures(robot, q, pc, ph)
    return np.concatenate([x[:n], h1, h2])


__all__ = ["REPRESENTATIONS", "Representation", "get_representation", "convert_state",
           "PressureRepresentation", "CasimirRepresentation", "ReducedRepresentation"]
