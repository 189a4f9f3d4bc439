"""Hand-derived closed-form mechanics of the planar 2-link arm (the benchmark floor).

M(q), c(q, v), g(q) and the world positions of points fixed in the joint frames are written out
for paper_2dof's geometry (physics.md §8: links along +x of their joint frames, joint axes −y,
joint 1 at height H0 on the pedestal). Plugged into the same casadi RHS builder, code generator
and C driver as the generic engine, this is the physical limit the generic Featherstone ABA is
measured against. Numbers (lengths, masses, centres of mass, inertias) are read from the model.
"""

from __future__ import annotations

import numpy as np


class ClosedForm2Link:
    """``world(q, joint, point)`` and ``aba(q, v, tau)`` of a planar 2-link arm, in closed form."""

    def __init__(self, robot):
        model = robot.model
        if model.nq != 2 or model.njoints != 3:
            raise ValueError("ClosedForm2Link needs the planar 2-joint arm (paper_2dof)")
        self.base = np.array(model.jointPlacements[1].translation)        # joint 1 in the world
        self.l1 = float(model.jointPlacements[2].translation[0])           # joint 2 along link 1
        i1, i2 = model.inertias[1], model.inertias[2]
        self.m1, self.m2 = float(i1.mass), float(i2.mass)
        self.c1, self.c2 = float(i1.lever[0]), float(i2.lever[0])
        self.I1, self.I2 = float(i1.inertia[1, 1]), float(i2.inertia[1, 1])  # about the −y axis, at the c.o.m.
        self.g = -float(model.gravity.linear[2])

    def world(self, q, joint, point):
        import casadi as ca

        if joint == 0:
            return point
        th = q[0] if joint == 1 else q[0] + q[1]
        c, s = ca.cos(th), ca.sin(th)
        # rotation by th about −y: x -> (c, 0, s), z -> (−s, 0, c)
        origin = ca.DM(self.base)
        if joint == 2:
            origin = origin + self.l1 * ca.vertcat(ca.cos(q[0]), 0, ca.sin(q[0]))
        return origin + ca.vertcat(c * point[0] - s * point[2], point[1], s * point[0] + c * point[2])

    def aba(self, q, v, tau):
        import casadi as ca

        m1, m2, l1, c1, c2, I1, I2, g = self.m1, self.m2, self.l1, self.c1, self.c2, self.I1, self.I2, self.g
        cq2, sq2 = ca.cos(q[1]), ca.sin(q[1])
        M11 = I1 + m1 * c1 ** 2 + I2 + m2 * (l1 ** 2 + c2 ** 2 + 2 * l1 * c2 * cq2)
        M12 = I2 + m2 * (c2 ** 2 + l1 * c2 * cq2)
        M22 = I2 + m2 * c2 ** 2
        h = m2 * l1 * c2 * sq2
        cor1 = -h * (2 * v[0] * v[1] + v[1] ** 2)
        cor2 = h * v[0] ** 2
        g1 = (m1 * c1 + m2 * l1) * g * ca.cos(q[0]) + m2 * c2 * g * ca.cos(q[0] + q[1])
        g2 = m2 * c2 * g * ca.cos(q[0] + q[1])
        r1, r2 = tau[0] - cor1 - g1, tau[1] - cor2 - g2
        det = M11 * M22 - M12 * M12
        return ca.vertcat((M22 * r1 - M12 * r2) / det, (M11 * r2 - M12 * r1) / det)
