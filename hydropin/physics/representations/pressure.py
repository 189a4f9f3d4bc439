"""The paper's conventional form: (h1, h2) = (p+, p−) [Pa] (physics.md §2)."""

from __future__ import annotations

from hydropin.physics import hydraulics
from hydropin.physics.representations.base import Representation


class PressureRepresentation(Representation):
    """ṗ+ = β(p+)/V+ (Q+ − A+ ẋ),  ṗ− = β(p−)/V− (−Q− + A− ẋ)."""

    name = "pressure"
    fluid_models = ("liquid", "air", "cavitation")

    def from_pressures(self, xp, vol_cap, vol_head, p_cap, p_head):
        return 1.0 * p_cap, 1.0 * p_head   # fresh arrays (style.md: the solver may keep references)

    def pressures(self, xp, vol_cap, vol_head, h1, h2):
        return h1, h2

    def rates(self, xp, xdot, vol_cap, vol_head, p_cap, p_head, flow_cap, flow_head, h1, h2):
        p, fl = self.params, self.fluid
        if self.constant_bulk_modulus and not (fl.air or fl.cavitation):
            beta_cap = beta_head = fl.bulk_modulus
        else:   # β(p): oil stiffening with pressure, entrained air, the softening above the vapour pressure
            beta_cap = hydraulics.fluid_bulk_modulus(xp, p_cap, fl)
            beta_head = hydraulics.fluid_bulk_modulus(xp, p_head, fl)
        return (beta_cap / vol_cap * (flow_cap - p.cap_area * xdot),
                beta_head / vol_head * (-flow_head + p.head_area * xdot))
