"""Casimir form (paper §III, physics.md §3): (h1, h2) = (C+, C−) [Pa].

C± = ψ(p±) + b0 ln(V±/Vr±) is the log of each chamber's oil mass in pressure units; with the
valve closed it is constant. ``reference="mid"`` (default) takes Vr = V(x = 0), so C ≈ p;
``reference="area"`` reproduces the paper's log(V/A) offset (Vr± numerically equal to A±),
which loses about three digits when p is recovered (errata 10). The reference volumes belong
to the representation object (attributes ``vr_cap``, ``vr_head``).
"""

from __future__ import annotations

from hydropin import hydraulics
from hydropin.errors import OptionError
from hydropin.representations.base import Representation

REFERENCES = ("mid", "area")


class CasimirRepresentation(Representation):
    """Ċ+ = b0 Q+ / V+,  Ċ− = −b0 Q− / V−  (no ẋ term)."""

    name = "casimir"
    option_names = ("reference",)

    def __init__(self, robot, params=None, *, fluid=None, reference: str = "mid"):
        if reference not in REFERENCES:
            raise OptionError(f"`casimir_reference` must be one of {REFERENCES}, got {reference!r}.")
        super().__init__(robot, params, fluid=fluid, reference=reference)
        self.reference = reference
        self._last_logs = None
        p = self.params
        if reference == "mid":
            self.vr_cap, self.vr_head = hydraulics.reference_volumes(None, p)
        else:
            self.vr_cap, self.vr_head = 1.0 * p.cap_area, 1.0 * p.head_area

    def _logs(self, xp, vol_cap, vol_head):
        # One RHS asks for these twice (pressures, then the reduced force) with the same arrays.
        last = self._last_logs
        if last is not None and last[0] is vol_cap and last[1] is vol_head and last[2] is xp:
            return last[3]
        b0 = self.fluid.bulk_modulus
        logs = b0 * xp.log(vol_cap / self.vr_cap), b0 * xp.log(vol_head / self.vr_head)
        self._last_logs = (vol_cap, vol_head, xp, logs)
        return logs

    def from_pressures(self, xp, vol_cap, vol_head, p_cap, p_head):
        fl, const = self.fluid, self.constant_bulk_modulus
        lc, lh = self._logs(xp, vol_cap, vol_head)
        return (hydraulics.psi(xp, p_cap, fl.bulk_modulus, fl.bulk_modulus_slope, const) + lc,
                hydraulics.psi(xp, p_head, fl.bulk_modulus, fl.bulk_modulus_slope, const) + lh)

    def pressures(self, xp, vol_cap, vol_head, h1, h2):
        fl, const = self.fluid, self.constant_bulk_modulus
        lc, lh = self._logs(xp, vol_cap, vol_head)
        return (hydraulics.psi_inverse(xp, h1 - lc, fl.bulk_modulus, fl.bulk_modulus_slope, const),
                hydraulics.psi_inverse(xp, h2 - lh, fl.bulk_modulus, fl.bulk_modulus_slope, const))

    def rates(self, xp, xdot, vol_cap, vol_head, p_cap, p_head, flow_cap, flow_head, h1, h2):
        b0 = self.fluid.bulk_modulus
        return b0 * flow_cap / vol_cap, -b0 * flow_head / vol_head
