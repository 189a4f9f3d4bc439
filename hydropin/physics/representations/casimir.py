"""Casimir form (paper §III, physics.md §3): (h1, h2) = (C+, C−) [Pa].

C± = ψ(p±) + b0 ln(V±/Vr±) is the log of each chamber's oil mass in pressure units; with the
valve closed it is constant. ``reference="mid"`` (default) takes Vr = V(x = 0), so C ≈ p;
``reference="area"`` reproduces the paper's log(V/A) offset (Vr± numerically equal to A±),
which loses about three digits when p is recovered (errata 10). The reference volumes belong
to the representation object (attributes ``vr_cap``, ``vr_head``).
"""

from __future__ import annotations

from hydropin.errors import OptionError
from hydropin.physics import hydraulics
from hydropin.physics.representations.base import Representation

REFERENCES = ("mid", "area")


class CasimirRepresentation(Representation):
    """Ċ+ = b0 Q+ / V+,  Ċ− = −b0 Q− / V−  (no ẋ term)."""

    name = "casimir"
    option_names = ("reference",)
    #: ψ⁻¹ must exist in closed form: entrained air has none (its ψ is exact, its inverse is not).
    fluid_models = ("liquid", "cavitation")

    def __init__(self, robot, params=None, *, fluid=None, reference: str = "mid"):
        if reference not in REFERENCES:
            raise OptionError(f"`casimir_reference` must be one of {REFERENCES}, got {reference!r}.")
        super().__init__(robot, params, fluid=fluid, reference=reference)
        if reference == "area":
            plungers = [c.name for c in robot.cylinders if not c.head_area > 0]
            if plungers:   # Vr− = A− = 0: ln(V−/0)
                raise OptionError(f"robot '{robot.name}': casimir_reference='area' divides by the head area, and "
                                  f"plunger(s) {plungers} have none (`head_area` = 0); use casimir_reference='mid'.")
        self.reference = reference
        self._last_logs = None
        p = self.params
        if reference == "mid":
            self.vr_cap, self.vr_head = hydraulics.reference_volumes(None, p)
        else:
            self.vr_cap, self.vr_head = 1.0 * p.cap_area, 1.0 * p.head_area

    def __getstate__(self) -> dict:
        # the last evaluation's cache holds the array module (its functions do not pickle): a
        # representation sent to a worker process (a batch's chunk) starts without it
        return {**self.__dict__, "_last_logs": None}

    def _logs(self, xp, vol_cap, vol_head):
        # One RHS asks for these twice (pressures, then the reduced force) with the same arrays.
        last = self._last_logs
        if last is not None and last[0] is vol_cap and last[1] is vol_head and last[2] is xp:
            return last[3]
        logs = _volume_logs(xp, self.fluid, vol_cap, vol_head, self.vr_cap, self.vr_head)
        self._last_logs = (vol_cap, vol_head, xp, logs)
        return logs

    def from_pressures(self, xp, vol_cap, vol_head, p_cap, p_head):
        return _casimirs(xp, self.fluid, p_cap, p_head, self._logs(xp, vol_cap, vol_head))

    @staticmethod
    def casimirs_of(robot, vol_cap, vol_head, p_cap, p_head):
        """(C+, C−) [Pa] with the mid-stroke reference from volumes and pressures (numbers), for any
        fluid model: the forward map ψ exists even where this form refuses to integrate (entrained air)."""
        from hydropin.physics.xp import NUMPY

        vr = hydraulics.reference_volumes(None, robot.params)
        return _casimirs(NUMPY, robot.fluid, p_cap, p_head, _volume_logs(NUMPY, robot.fluid, vol_cap, vol_head, *vr))

    def pressures(self, xp, vol_cap, vol_head, h1, h2):
        fl = self.fluid
        lc, lh = self._logs(xp, vol_cap, vol_head)
        return hydraulics.fluid_psi_inverse(xp, h1 - lc, fl), hydraulics.fluid_psi_inverse(xp, h2 - lh, fl)

    def rates(self, xp, xdot, vol_cap, vol_head, p_cap, p_head, flow_cap, flow_head, h1, h2):
        b0 = self.fluid.bulk_modulus
        return b0 * flow_cap / vol_cap, -b0 * flow_head / vol_head

    # -- the supply line's Casimir (pump supply): its volume is fixed, so C_s = ψ(p_s) and Ċ_s = b0 Q/V_s
    supports_accumulator = False

    def supply_from_pressure(self, xp, p_supply):
        return hydraulics.fluid_psi(xp, p_supply, self.fluid)

    def supply_pressure(self, xp, h):
        return hydraulics.fluid_psi_inverse(xp, h, self.fluid)

    def supply_rate(self, xp, p_supply, net_flow, h):
        return self.fluid.bulk_modulus * net_flow / self.fluid.supply_volume


def _volume_logs(xp, fluid, vol_cap, vol_head, vr_cap, vr_head):
    """b0 ln(V±/Vr±) [Pa], the volume part of the Casimirs."""
    b0 = fluid.bulk_modulus
    return b0 * xp.log(vol_cap / vr_cap), b0 * xp.log(vol_head / vr_head)


def _casimirs(xp, fluid, p_cap, p_head, logs):
    """C± = ψ(p±) + b0 ln(V±/Vr±) [Pa] (physics.md §3; any fluid model's ψ)."""
    return hydraulics.fluid_psi(xp, p_cap, fluid) + logs[0], hydraulics.fluid_psi(xp, p_head, fluid) + logs[1]
