"""Representations of the hydraulic state (physics.md §2–§4), as plugins.

Three exact forms are built in (``pressure``, ``casimir``, ``reduced``). A user's own form is a
:class:`Representation` subclass (see the contract in :mod:`hydropin.physics.representations.base`)
registered with :func:`register`; it then runs on both engines and in ``simulate_batch``::

    @hp.representations.register
    class Asinh(hp.representations.Representation):
        name = "asinh"
        ...
"""

from __future__ import annotations

import numpy as np

from hydropin.errors import OptionError
from hydropin.physics.representations.base import Representation
from hydropin.physics.representations.casimir import REFERENCES, CasimirRepresentation
from hydropin.physics.representations.pressure import PressureRepresentation
from hydropin.physics.representations.reduced import ReducedRepresentation
from hydropin.physics.xp import NUMPY

BUILTIN = ("pressure", "casimir", "reduced")

REPRESENTATIONS: dict[str, type[Representation]] = {
    "pressure": PressureRepresentation,
    "casimir": CasimirRepresentation,
    "reduced": ReducedRepresentation,
}


def register(cls: type[Representation]) -> type[Representation]:
    """Make a :class:`Representation` subclass available by its ``name`` (usable as a decorator).

    Re-registering a user class under the same name replaces it (a re-run notebook cell);
    the built-in names cannot be replaced.

    Raises
    ------
    OptionError
        ``cls`` is not a Representation subclass, has no ``name``, or takes a built-in name.
    """
    if not (isinstance(cls, type) and issubclass(cls, Representation)):
        raise OptionError(f"register() takes a subclass of hydropin.representations.Representation, got {cls!r}.")
    name = getattr(cls, "name", "")
    if not isinstance(name, str) or not name.isidentifier():
        raise OptionError(f"representation class {cls.__qualname__} needs a `name` (an identifier string), "
                          f"got {name!r}.")
    if name in BUILTIN and REPRESENTATIONS[name] is not cls:
        raise OptionError(f"representation name {name!r} is built in; give {cls.__qualname__} another `name`.")
    REPRESENTATIONS[name] = cls
    return cls


def get_representation(name, robot, params=None, **options) -> Representation:
    """A representation instance for ``robot``.

    Parameters
    ----------
    name : str or Representation
        A registered name (``"pressure"``, ``"casimir"``, ``"reduced"`` or a user's); an
        instance is returned unchanged.
    robot : Robot
    params : CylinderParams, optional
        Cylinder data of a design variant (default ``robot.params``).
    **options
        ``reference="mid"|"area"``: Casimir reference volume (ignored by forms without it).
    """
    if isinstance(name, Representation):
        return name
    cls = REPRESENTATIONS.get(name) if isinstance(name, str) else None
    if cls is None:
        raise OptionError(f"unknown representation {name!r}; choose one of {sorted(REPRESENTATIONS)} "
                          "(or register your own with hydropin.representations.register).")
    if "reference" in options and "reference" not in cls.option_names:
        options.pop("reference")
    return cls(robot, params, **options)


def convert_state(robot, x, source, target, **options):
    """Exact conversion of a state vector between representations.

    Parameters
    ----------
    robot : Robot
    x : (nx,) array
        ``[q (nq), v (nv), h1 (m), h2 (m)]`` in ``source``; hydraulic entries in Pa.
    source, target : str or Representation
    **options
        ``reference="mid"|"area"`` for the Casimir forms.

    Returns
    -------
    (nx,) array in ``target``.
    """
    x = np.asarray(x, dtype=float)
    n = robot.nq + robot.nv
    src = get_representation(source, robot, **dict(options))
    dst = get_representation(target, robot, **dict(options))
    q, m = x[: robot.nq], robot.m
    pc, ph = src.pressures_from_state(robot, q, x[n: n + m], x[n + m:n + 2 * m])
    h1, h2 = dst.state_from_pressures(robot, q, pc, ph)
    extra = x[n + 2 * m:].copy()
    if robot.circuit.pump:   # the supply state (after the spool states): through the supply pressure
        k = robot.circuit.n_spool
        extra[k] = dst.supply_from_pressure(NUMPY, src.supply_pressure(NUMPY, extra[k]))
    return np.concatenate([x[:n], h1, h2, extra])


__all__ = ["REPRESENTATIONS", "REFERENCES", "Representation", "register", "get_representation",
           "convert_state", "PressureRepresentation", "CasimirRepresentation",
           "ReducedRepresentation"]
