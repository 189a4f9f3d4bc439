"""Reduced "back-FMF" form (paper §IV corrected, physics.md §4): (h1, h2) = (C̄+, C̄−) [Pa].

C̄ is the Casimir pair rotated by the orthogonal matrix R = [[A+, −A−], [A−, A+]]/‖A‖, so the
mechanics sees only C̄+:  f = ‖A‖ C̄+ − Φ'(x) − c_f ẋ,  Φ'(x) = b [A+ ln(V+/Vr+) − A− ln(V−/Vr−)].
Constant bulk modulus only: with β(p) the closed form is lost.
"""

from __future__ import annotations

from hydropin.errors import OptionError
from hydropin.physics.representations.casimir import CasimirRepresentation


class ReducedRepresentation(CasimirRepresentation):
    """ḣ = R (Ċ+, Ċ−) with the Casimir rates; force in closed form."""

    name = "reduced"
    #: The closed-form force Φ'(x) holds for the plain liquid with constant β only.
    fluid_models = ("liquid",)

    def __init__(self, robot, params=None, *, fluid=None, reference: str = "mid"):
        if not robot.fluid.constant_bulk_modulus:
            raise OptionError(
                f"robot '{robot.name}': the reduced representation needs a constant bulk modulus "
                f"(bulk_modulus_slope = {robot.fluid.bulk_modulus_slope:g}); use representation='casimir'."
            )
        super().__init__(robot, params, fluid=fluid, reference=reference)
        a, c = self.params.cap_area, self.params.head_area
        self.norm = (a * a + c * c) ** 0.5
        self.rc, self.rh = a / self.norm, c / self.norm      # R = [[rc, −rh], [rh, rc]]

    def from_pressures(self, xp, vol_cap, vol_head, p_cap, p_head):
        cp, cm = super().from_pressures(xp, vol_cap, vol_head, p_cap, p_head)
        return self.rc * cp - self.rh * cm, self.rh * cp + self.rc * cm

    def casimirs(self, h1, h2):
        """(C+, C−) from (C̄+, C̄−): the transpose rotation."""
        return self.rc * h1 + self.rh * h2, -self.rh * h1 + self.rc * h2

    def pressures(self, xp, vol_cap, vol_head, h1, h2):
        return super().pressures(xp, vol_cap, vol_head, *self.casimirs(h1, h2))

    def back_fmf(self, xp, vol_cap, vol_head):
        """Φ'(x) [N]: the oil-column force that the Casimir part does not carry."""
        p = self.params
        lc, lh = self._logs(xp, vol_cap, vol_head)
        return p.cap_area * lc - p.head_area * lh

    def force(self, xp, x, xdot, vol_cap, vol_head, p_cap, p_head, h1, h2):
        return self.norm * h1 - self.back_fmf(xp, vol_cap, vol_head) - self.params.viscous_friction * xdot

    def rates(self, xp, xdot, vol_cap, vol_head, p_cap, p_head, flow_cap, flow_head, h1, h2):
        dcp, dcm = super().rates(xp, xdot, vol_cap, vol_head, p_cap, p_head, flow_cap, flow_head, h1, h2)
        return self.rc * dcp - self.rh * dcm, self.rh * dcp + self.rc * dcm

    @staticmethod
    def oil_stiffness(params, vol_cap, vol_head, b: float):
        """F0(x) = b (A+²/V+ + A−²/V−) [N/m], the oil-column stiffness Φ''(x)."""
        return b * (params.cap_area ** 2 / vol_cap + params.head_area ** 2 / vol_head)
