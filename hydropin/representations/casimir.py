"""Casimir form (paper §III, physics.md §3): (h1, h2) = (C+, C−) [Pa].

C± = ψ(p±) + b0 ln(V±/Vr±) is the log of each chamber's oil mass in pressure units; with the
valve closed it is constant. ``reference="mid"`` (default) takes Vr = V(x = 0), so C ≈ p;
``reference="area"`` reproduces the paper's log(V/A) offset (Vr± numerically equal to A±),
which loses about three digits when p is recovered (errata 10).
"""

from __future__ import annotations

import numpy as np

from hydropin import hydraulics
from hydropin.errors import SimulationError
from hydropin.representations.base import Representation

REFERENCES = ("mid", "area")


class CasimirRepresentation(Representation):
    """Ċ+ = b0 Q+ / V+,  Ċ− = −b0 Q− / V−  (no ẋ term)."""

    name = "casimir"

    def __init__(self, robot, params=None, reference: str = "mid"):
        super().__init__(robot, params)
        if reference not in REFERENCES:
            raise SimulationError(f"`casimir_reference` must be one of {REFERENCES}, got {reference!r}.")
        self.reference = reference
        self._last_logs = None
        if reference == "mid":
            self.vr_cap, self.vr_head = hydraulics.reference_volumes(self.params)
        else:
            self.vr_cap, self.vr_head = self.params.cap_area.copy(), self.params.head_area.copy()

    def _logs(self, v_cap, v_head):
        # One RHS asks for these twice (pressures, then the reduced force) with the same arrays.
        last = self._last_logs
        if last is not None and last[0] is v_cap and last[1] is v_head:
            return last[2]
        b0 = self.fluid.bulk_modulus
        logs = b0 * np.log(v_cap / self.vr_cap), b0 * np.log(v_head / self.vr_head)
        self._last_logs = (v_cap, v_head, logs)
        return logs

    def from_pressures(self, v_cap, v_head, p_cap, p_head):
        b0, b1 = self.fluid.bulk_modulus, self.fluid.bulk_modulus_slope
        lc, lh = self._logs(v_cap, v_head)
        return hydraulics.psi(p_cap, b0, b1) + lc, hydraulics.psi(p_head, b0, b1) + lh

    def pressures(self, v_cap, v_head, h1, h2):
        b0, b1 = self.fluid.bulk_modulus, self.fluid.bulk_modulus_slope
        lc, lh = self._logs(v_cap, v_head)
        return hydraulics.psi_inverse(h1 - lc, b0, b1), hydraulics.psi_inverse(h2 - lh, b0, b1)

    def rates(self, xdot, v_cap, v_head, p_cap, p_head, q_cap, q_head, h1, h2):
        b0 = self.fluid.bulk_modulus
        return b0 * q_cap / v_cap, -b0 * q_head / v_head
