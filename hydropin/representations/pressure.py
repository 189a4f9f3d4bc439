"""The paper's conventional form: (h1, h2) = (p+, p−) [Pa] (physics.md §2)."""

from __future__ import annotations

from hydropin import hydraulics
from hydropin.representations.base import Representation


class PressureRepresentation(Representation):
    """ṗ+ = β(p+)/V+ (Q+ − A+ ẋ),  ṗ− = β(p−)/V− (−Q− + A− ẋ)."""

    name = "pressure"

    def from_pressures(self, v_cap, v_head, p_cap, p_head):
        return p_cap.copy(), p_head.copy()

    def pressures(self, v_cap, v_head, h1, h2):
        return h1, h2

    def rates(self, xdot, v_cap, v_head, p_cap, p_head, q_cap, q_head, h1, h2):
        p, b0, b1 = self.params, self.fluid.bulk_modulus, self.fluid.bulk_modulus_slope
        return (hydraulics.bulk_modulus(p_cap, b0, b1) / v_cap * (q_cap - p.cap_area * xdot),
                hydraulics.bulk_modulus(p_head, b0, b1) / v_head * (-q_head + p.head_area * xdot))
