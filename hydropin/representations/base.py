"""The representation contract: how the hydraulic half of a state vector maps to pressures.

Every state vector is ``[q (nq), v (nv), h1 (m), h2 (m)]``; a representation fixes what (h1, h2)
mean and how they evolve. Subclasses implement, for the *same* physics (physics.md §2–§4):

1. ``state_from_pressures(q, p_cap, p_head) -> (h1, h2)`` and its exact inverse
   ``pressures_from_state(q, h1, h2) -> (p_cap, p_head)``;
2. ``pressures(v_cap, v_head, h1, h2)``: the same inverse given chamber volumes (hot path);
3. ``force(x, xdot, v_cap, v_head, p_cap, p_head, h1, h2)``: the cylinder force f [N], (m,);
4. ``rates(xdot, v_cap, v_head, p_cap, p_head, q_cap, q_head, h1, h2) -> (ḣ1, ḣ2)``,
   written in the representation's own equations (not by the chain rule through pressures).

All arrays have shape ``(m,)``; units: pressures and Casimirs in Pa.
"""

from __future__ import annotations

import numpy as np

from hydropin import hydraulics
from hydropin.kinematics import cylinder_lengths


class Representation:
    """Base class; see the module docstring for the subclass contract."""

    name: str = ""

    def __init__(self, robot, params=None):
        self.params = robot.params if params is None else params
        self.fluid = robot.fluid
        self._robot = robot

    # -- conversions at a configuration q
    def _volumes_at(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        l = cylinder_lengths(self._robot, self._robot.data(), np.asarray(q, dtype=float), params=self.params)
        return hydraulics.volumes(self.params, l - self.params.mid_length)

    def state_from_pressures(self, robot, q, p_cap, p_head) -> tuple[np.ndarray, np.ndarray]:
        """(h1, h2), each (m,) [Pa], from q (nq,) and chamber pressures p_cap, p_head (m,) [Pa]."""
        vc, vh = self._volumes_at(q)
        return self.from_pressures(vc, vh, np.asarray(p_cap, float), np.asarray(p_head, float))

    def pressures_from_state(self, robot, q, h1, h2) -> tuple[np.ndarray, np.ndarray]:
        """(p_cap, p_head), each (m,) [Pa], from q (nq,) and the hydraulic state (h1, h2) (m,) [Pa]."""
        vc, vh = self._volumes_at(q)
        return self.pressures(vc, vh, np.asarray(h1, float), np.asarray(h2, float))

    # -- to implement
    def from_pressures(self, v_cap, v_head, p_cap, p_head):
        raise NotImplementedError

    def pressures(self, v_cap, v_head, h1, h2):
        raise NotImplementedError

    def force(self, x, xdot, v_cap, v_head, p_cap, p_head, h1, h2):
        p = self.params
        return p.cap_area * p_cap - p.head_area * p_head - p.viscous_friction * xdot

    def rates(self, xdot, v_cap, v_head, p_cap, p_head, q_cap, q_head, h1, h2):
        raise NotImplementedError

    # -- tolerance scale of (h1, h2): Pa for every form, so tolerances match per component (§7)
    def scale(self) -> np.ndarray:
        return np.full(2 * self.params.stroke.shape[0], self.fluid.supply_pressure)
