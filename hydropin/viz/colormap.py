"""Pressure colour map of the replay: chamber pressure -> RGB (pure numpy, no meshcat).

Part of the visualisation step (``viz/``): every chamber of every cylinder is coloured by its
pressure on one fixed, documented scale from the tank pressure ``p_t`` to the supply pressure
``p_s`` of the robot's fluid. The map is matplotlib's *plasma* (perceptually uniform, luminance
increases monotonically, readable in grey scale and by colour-blind viewers), sampled at nine
stops and interpolated linearly in RGB:

======================  ==================  ======================
pressure                colour              RGB (0..1)
======================  ==================  ======================
``p_t`` (tank)          dark blue           (0.050, 0.030, 0.528)
``(p_t + p_s) / 2``     magenta-red         (0.798, 0.280, 0.470)
``p_s`` (supply)        yellow              (0.940, 0.975, 0.131)
======================  ==================  ======================

Pressures outside ``[p_t, p_s]`` (transients, cavitation guards) are clipped to the end colours.
The cap (piston side, ``+``) and head (rod side, ``-``) chambers use the same scale; they are
told apart by their place in the drawing: the cap chamber lies between the barrel's base end cap and
the piston, the head chamber between the piston and the rod gland (see :mod:`hydropin.viz`).
"""
from __future__ import annotations

import numpy as np

from .errors import VizError

#: Nine stops of matplotlib's ``plasma`` colour map at 0, 1/8, ..., 1 (RGB in 0..1); the values
#: were read from ``matplotlib.colormaps["plasma"](np.linspace(0, 1, 9))`` (matplotlib 3.11).
PLASMA_STOPS = np.array(
    [
        [0.050383, 0.029803, 0.527975],
        [0.299855, 0.009561, 0.631624],
        [0.494877, 0.011990, 0.657865],
        [0.665129, 0.138566, 0.585582],
        [0.798216, 0.280197, 0.469538],
        [0.901807, 0.425087, 0.359688],
        [0.973416, 0.585761, 0.251540],
        [0.993033, 0.771720, 0.154808],
        [0.940015, 0.975158, 0.131326],
    ]
)


def pressure_fraction(p, tank_pressure: float, supply_pressure: float) -> np.ndarray:
    """Position of a pressure on the colour scale.

    Parameters
    ----------
    p : array_like [Pa]
        Chamber pressure(s), any shape.
    tank_pressure, supply_pressure : float [Pa]
        Ends of the scale, ``supply_pressure > tank_pressure``.

    Returns
    -------
    s : ndarray, same shape as ``p``
        ``(p - p_t) / (p_s - p_t)`` clipped to ``[0, 1]``.
    """
    span = float(supply_pressure) - float(tank_pressure)
    if not span > 0.0:
        raise VizError(
            f"pressure colour map: `supply_pressure` ({supply_pressure:g} Pa) must exceed "
            f"`tank_pressure` ({tank_pressure:g} Pa); check the robot's fluid settings"
        )
    return np.clip((np.asarray(p, dtype=float) - float(tank_pressure)) / span, 0.0, 1.0)


def rgb_from_pressure(p, tank_pressure: float, supply_pressure: float) -> np.ndarray:
    """Colour of chamber pressure(s) on the replay's tank-to-supply scale.

    Parameters
    ----------
    p : array_like [Pa]
        Chamber pressure(s), shape ``S``.
    tank_pressure, supply_pressure : float [Pa]
        Ends of the scale (``robot.fluid.tank_pressure``, ``robot.fluid.supply_pressure``).

    Returns
    -------
    rgb : (*S, 3) ndarray
        RGB in ``[0, 1]``, linear interpolation between :data:`PLASMA_STOPS`.
    """
    s = pressure_fraction(p, tank_pressure, supply_pressure)
    pos = s * (len(PLASMA_STOPS) - 1)
    i = np.minimum(pos.astype(int), len(PLASMA_STOPS) - 2)
    w = (pos - i)[..., None]
    return (1.0 - w) * PLASMA_STOPS[i] + w * PLASMA_STOPS[i + 1]


def css_gradient() -> str:
    """CSS ``linear-gradient`` of the colour map (left = tank, right = supply), for legends."""
    last = len(PLASMA_STOPS) - 1
    stops = ", ".join(
        f"rgb({int(round(255 * r))},{int(round(255 * g))},{int(round(255 * b))}) {100 * k / last:.1f}%"
        for k, (r, g, b) in enumerate(PLASMA_STOPS)
    )
    return f"linear-gradient(to right, {stops})"
