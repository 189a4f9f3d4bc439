"""The reference RHS against RHS functions written here from physics.md alone (no hydropin helpers).

- paper_2dof and arm_1dof: own planar forward kinematics (physics.md §8), own closed-form M, C, g
  of the planar rod arm, own moment arms, own valve law (the four-case form of §2, not the compact
  one), own pressure / Casimir / reduced ODEs, numbers typed in from Table I.
- excavator_3dof and hyq: Pinocchio only for M (crba) and c + g (nonLinearEffects); attachment
  points from Pinocchio frames, moment arms from ω_j × (r − o_j) with joint axes read from the URDF
  text here, and the same own hydraulics.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET

import numpy as np
import pinocchio as pin
import pytest
from conftest import HAVE_ERD

import hydropin as hp
from hydropin.engines.reference import ReferenceRHS

# ---------------------------------------------------------------- Table I / §8 numbers
B, PS, PT = 1.5e9, 7.0e6, 0.0
AP, AM, L, V0, K, D = 7.0e-4, 5.4e-4, 75e-3, 2.0e-6, 1.63e-7, 363.0
H0, R, G0 = 0.3, 0.02, 9.81


def ssqrt(z, delta=0.0):
    z = np.asarray(z, dtype=float)
    out = np.sign(z) * np.sqrt(np.abs(z))
    if delta > 0:
        out = np.where(np.abs(z) < delta, z / np.sqrt(delta), out)
    return out


def own_valve(u, pc, ph, k, ps, pt, delta=0.0):
    """Q+ into the cap, Q− out of the head; the four-case form of physics.md §2."""
    qc = np.where(u >= 0, k * u * ssqrt(ps - pc, delta), k * u * ssqrt(pc - pt, delta))
    qh = np.where(u >= 0, k * u * ssqrt(ph - pt, delta), k * u * ssqrt(ps - ph, delta))
    return qc, qh


class Hyd:
    """Plain cylinder numbers, (m,) arrays."""

    def __init__(self, Ap, Am, L, V0p, V0m, k, cf, lmid, b, ps, pt, delta=0.0):
        self.Ap, self.Am, self.L, self.V0p, self.V0m = map(np.asarray, (Ap, Am, L, V0p, V0m))
        self.k, self.cf, self.lmid = np.asarray(k), np.asarray(cf), np.asarray(lmid)
        self.b, self.ps, self.pt, self.delta = b, ps, pt, delta

    def volumes(self, x):
        return self.V0p + self.Ap * (self.L / 2 + x), self.V0m + self.Am * (self.L / 2 - x)

    def vref(self):
        return self.volumes(np.zeros_like(self.L))


def own_rhs(hyd, kin_fn, dyn_fn, x, u, d, nq, m, representation="pressure", damping=None):
    """ẋ for state x = [q, v, h1, h2] of ``representation``.

    kin_fn(q) -> (l (m,), G (m, nv), Je (3, nv)); dyn_fn(q, v) -> (M, c + g).
    """
    q, v = x[:nq], x[nq:2 * nq]
    h1, h2 = x[2 * nq:2 * nq + m], x[2 * nq + m:]
    l, G, Je = kin_fn(q)
    xc = l - hyd.lmid
    xd = G @ v
    Vp, Vm = hyd.volumes(xc)
    Vp0, Vm0 = hyd.vref()
    b = hyd.b
    nrm = np.hypot(hyd.Ap, hyd.Am)
    if representation == "pressure":
        pc, ph = h1, h2
    else:
        if representation == "reduced":  # C = Rᵀ C̄
            Cp = (hyd.Ap * h1 + hyd.Am * h2) / nrm
            Cm = (-hyd.Am * h1 + hyd.Ap * h2) / nrm
        else:
            Cp, Cm = h1, h2
        pc, ph = Cp - b * np.log(Vp / Vp0), Cm - b * np.log(Vm / Vm0)
    qc, qh = own_valve(u, pc, ph, hyd.k, hyd.ps, hyd.pt, hyd.delta)
    f = hyd.Ap * pc - hyd.Am * ph - hyd.cf * xd
    tau = G.T @ f - damping * v + Je.T @ d
    M, h = dyn_fn(q, v)
    a = np.linalg.solve(M, tau - h)
    if representation == "pressure":
        dh1 = b / Vp * (qc - hyd.Ap * xd)
        dh2 = b / Vm * (-qh + hyd.Am * xd)
    else:
        dCp, dCm = b * qc / Vp, -b * qh / Vm
        if representation == "reduced":
            dh1, dh2 = (hyd.Ap * dCp - hyd.Am * dCm) / nrm, (hyd.Am * dCp + hyd.Ap * dCm) / nrm
        else:
            dh1, dh2 = dCp, dCm
    return np.concatenate([v, a, dh1, dh2])


# ---------------------------------------------------------------- planar arms by hand (§8)
def perp(t):
    return np.array([-np.sin(t), np.cos(t)])


def unit(t):
    return np.array([np.cos(t), np.sin(t)])


def planar_kinematics(q, ells, a, b_):
    """Cylinder lengths, G and tip Jacobian of the planar arms, in (x, z) coordinates.

    Returns Je as (3, n) with a zero y row (world y is the joint axis direction).
    """
    n = len(q)
    th = np.cumsum(q)
    j1 = np.array([0.0, H0])
    joints = [j1]
    for i in range(n - 1):
        joints.append(joints[-1] + ells[i] * unit(th[i]))

    def dpoint(i_link, s):
        """Point at s along link i_link: position and ∂/∂q (2, n)."""
        p = joints[i_link] + s * unit(th[i_link])
        J = np.zeros((2, n))
        for j in range(i_link + 1):  # joint j rotates everything from link j on
            J[:, j] = np.array([-(p - joints[j])[1], (p - joints[j])[0]])
        return p, J

    ls, Gs = [], []
    for i in range(n):
        if i == 0:
            pb, Jb = np.array([0.0, H0 - a[0]]), np.zeros((2, n))
        else:
            pb, Jb = dpoint(i - 1, ells[i - 1] - a[i])
        pr, Jr = dpoint(i, b_[i])
        dvec = pr - pb
        li = np.linalg.norm(dvec)
        ls.append(li)
        Gs.append(dvec / li @ (Jr - Jb))
    _, Jt = dpoint(n - 1, ells[-1])
    Je = np.zeros((3, n))
    Je[0], Je[2] = Jt[0], Jt[1]
    return np.array(ls), np.array(Gs), Je


def two_link_dynamics(q, v, ells=(0.5, 0.5), masses=(4.0, 3.0)):
    """M(q) and c(q, v) + g(q) of two uniform rods about −y joints, gravity −z."""
    (l1, l2), (m1, m2) = ells, masses
    c1, c2 = l1 / 2, l2 / 2
    I1, I2 = m1 * (3 * R ** 2 + l1 ** 2) / 12, m2 * (3 * R ** 2 + l2 ** 2) / 12
    cq2 = np.cos(q[1])
    M = np.array([[I1 + m1 * c1 ** 2 + I2 + m2 * (l1 ** 2 + c2 ** 2 + 2 * l1 * c2 * cq2),
                   I2 + m2 * (c2 ** 2 + l1 * c2 * cq2)],
                  [I2 + m2 * (c2 ** 2 + l1 * c2 * cq2), I2 + m2 * c2 ** 2]])
    h = m2 * l1 * c2 * np.sin(q[1])
    cor = np.array([-h * (2 * v[0] * v[1] + v[1] ** 2), h * v[0] ** 2])
    grav = np.array([(m1 * c1 + m2 * l1) * G0 * np.cos(q[0]) + m2 * c2 * G0 * np.cos(q[0] + q[1]),
                     m2 * c2 * G0 * np.cos(q[0] + q[1])])
    return M, cor + grav


def one_link_dynamics(q, v, ell=0.5, mass=4.0):
    J = mass * (3 * R ** 2 + ell ** 2) / 12 + mass * ell ** 2 / 4
    return np.array([[J]]), np.array([mass * ell / 2 * G0 * np.cos(q[0])])


PAPER = dict(ells=(0.5, 0.5), a=(0.15, 0.15), b_=(0.20, 0.20), qnom=np.array([0.0, -np.pi / 3]))
ARM = dict(ells=(0.5,), a=(0.15,), b_=(0.20,), qnom=np.array([0.0]))


def planar_setup(name, cf=0.0, pt=PT, delta=0.0):
    geo = PAPER if name == "paper_2dof" else ARM
    kin = lambda q: planar_kinematics(q, geo["ells"], geo["a"], geo["b_"])  # noqa: E731
    dyn = two_link_dynamics if name == "paper_2dof" else one_link_dynamics
    m = len(geo["ells"])
    lmid = kin(geo["qnom"])[0]  # the nominal posture is mid-stroke
    ones = np.ones(m)
    hyd = Hyd(AP * ones, AM * ones, L * ones, V0 * ones, V0 * ones, K * ones, cf * ones, lmid, B, PS, pt, delta)
    return kin, dyn, hyd, geo["qnom"], m


def random_states(rng, qnom, m, n, kin, hyd, count):
    """Random states near q_nom with every piston strictly inside its stroke."""
    out = []
    while len(out) < count:
        q = qnom + rng.uniform(-0.25, 0.25, len(qnom))
        if np.any(np.abs(kin(q)[0] - hyd.lmid) >= 0.45 * L):
            continue
        v = rng.uniform(-1.0, 1.0, n)
        p = rng.uniform(-0.1 * PS, 1.1 * PS, 2 * m)  # beyond supply and below tank: reverse flows
        out.append(np.concatenate([q, v, p]))
    return out


def to_rep(x, hyd, kin, nq, m, representation):
    """Own pressure -> Casimir / reduced conversion."""
    if representation == "pressure":
        return x
    q = x[:nq]
    Vp, Vm = hyd.volumes(kin(q)[0] - hyd.lmid)
    Vp0, Vm0 = hyd.vref()
    Cp = x[2 * nq:2 * nq + m] + hyd.b * np.log(Vp / Vp0)
    Cm = x[2 * nq + m:] + hyd.b * np.log(Vm / Vm0)
    if representation == "reduced":
        nrm = np.hypot(hyd.Ap, hyd.Am)
        Cp, Cm = (hyd.Ap * Cp - hyd.Am * Cm) / nrm, (hyd.Am * Cp + hyd.Ap * Cm) / nrm
    return np.concatenate([x[:2 * nq], Cp, Cm])


def assert_rhs_close(got, want, nq, what):
    # per block: velocities exactly, accelerations and hydraulic rates to 1e-9 relative of the block
    np.testing.assert_allclose(got[:nq], want[:nq], rtol=1e-14, atol=0, err_msg=what)
    for sl in (slice(nq, 2 * nq), slice(2 * nq, None)):
        scale = np.abs(want[sl]).max() + 1e-300
        np.testing.assert_allclose(got[sl], want[sl], rtol=1e-9, atol=1e-10 * scale, err_msg=what)


@pytest.mark.parametrize("representation", ["pressure", "casimir", "reduced"])
@pytest.mark.parametrize("name", ["paper_2dof", "arm_1dof"])
@pytest.mark.parametrize("variant", ["table1", "friction_tank_force", "regularised"])
def test_planar_rhs_equals_independent_rhs(name, representation, variant, rng):
    robot = hp.load_robot(name)
    cf, pt, delta, d = 0.0, PT, 0.0, np.zeros(3)
    if variant == "friction_tank_force":
        # pt ≠ 0 exercises errata 5 (Δ = (ps − pt)/2); d_y ≠ 0 must not matter for a −y-axis arm
        cf, pt, d = 2.5e3, 0.4e6, np.array([35.0, 80.0, -55.0])
        for i in range(robot.m):
            robot = robot.replace_cylinder(i, viscous_friction=cf)
        robot = robot.with_fluid(tank_pressure=pt)
    elif variant == "regularised":
        delta = 2.0e4
        robot = robot.with_fluid(valve_regularization=delta)
    kin, dyn, hyd, qnom, m = planar_setup(name, cf, pt, delta)
    np.testing.assert_allclose(robot.params.mid_length, hyd.lmid, rtol=1e-14)
    n = len(qnom)
    states = random_states(rng, qnom, m, n, kin, hyd, 8)
    for k, x in enumerate(states):
        u = rng.uniform(-1e-3, 1e-3, m)
        if k == 0:
            u[:] = 0.0
        elif k == 1:
            u[0] = 0.0
        if variant == "regularised" and k == 2:
            x[2 * n:] = PS - 0.3 * delta  # inside the linear zone of the root
        ref = ReferenceRHS(robot, representation, hp.inputs.step(u), external_force=d if d.any() else None)
        xr = to_rep(x, hyd, kin, n, m, representation)
        want = own_rhs(hyd, kin, dyn, xr, u, d, n, m, representation, damping=D * np.ones(n))
        assert_rhs_close(ref(0.0, xr), want, n, f"{name} {representation} {variant} state {k}")


def test_valve_directions_by_hand():
    """Sanity of the own valve law itself: u > 0 fills the cap from supply and drains the head."""
    qc, qh = own_valve(np.array([1e-3, -1e-3]), np.array([2e6, 2e6]), np.array([3e6, 3e6]), K, PS, 0.0)
    assert qc[0] == pytest.approx(K * 1e-3 * np.sqrt(5e6)) and qh[0] == pytest.approx(K * 1e-3 * np.sqrt(3e6))
    assert qc[1] == pytest.approx(-K * 1e-3 * np.sqrt(2e6)) and qh[1] == pytest.approx(-K * 1e-3 * np.sqrt(4e6))
    # reverse flow when p+ > ps: oil leaves the cap although the valve opens it to supply
    assert own_valve(np.array([1e-3]), np.array([8e6]), np.array([1e6]), K, PS, 0.0)[0][0] < 0


# ---------------------------------------------------------------- 3-D robots with Pinocchio dynamics
def urdf_axes(text):
    """Joint name -> axis (3,) in the joint frame, read from the URDF text."""
    out = {}
    for j in ET.fromstring(text).findall("joint"):  # direct children: <transmission> also holds <joint>
        ax = j.find("axis")
        out[j.get("name")] = (np.array([float(s) for s in ax.get("xyz").split()]) if ax is not None
                              else np.array([1.0, 0, 0]))
    return out


def pin_setup(robot):
    model = robot.model
    data = model.createData()
    axes = urdf_axes(robot.urdf_text)

    def anchor(link):
        if link == "world" and not model.existFrame("world"):
            return 0, pin.SE3.Identity()
        fr = model.frames[model.getFrameId(link)]
        return fr.parentJoint, fr.placement

    def point(q_jacobians, joint, local):
        oMi = data.oMi
        r = oMi[joint].act(local) if joint else local.copy()
        J = np.zeros((3, model.nv))
        j = joint
        while j > 0:  # walk to the root: each revolute ancestor rotates the point about its axis
            w = oMi[j].rotation @ axes[model.names[j]]
            J[:, model.idx_vs[j]] = np.cross(w, r - oMi[j].translation)
            j = model.parents[j]
        return r, J

    ends = []
    for c in robot.cylinders:
        jb, Mb = anchor(c.base_link)
        jr, Mr = anchor(c.rod_link)
        ends.append((jb, Mb.act(np.array(c.base_point)), jr, Mr.act(np.array(c.rod_point))))
    fe = model.frames[robot.end_effector_id]

    def kin(q):
        pin.forwardKinematics(model, data, q)
        ls, Gs = [], []
        for jb, pb, jr, pr in ends:
            rb, Jb = point(None, jb, pb)
            rr, Jr = point(None, jr, pr)
            dvec = rr - rb
            ls.append(np.linalg.norm(dvec))
            Gs.append(dvec / ls[-1] @ (Jr - Jb))
        _, Je = point(None, fe.parentJoint, fe.placement.translation)
        return np.array(ls), np.array(Gs), Je

    def dyn(q, v):
        return pin.crba(model, data, q).copy(), pin.nonLinearEffects(model, data, q, v).copy()

    def sym(M):
        return np.triu(M) + np.triu(M, 1).T

    dyn_sym = lambda q, v: (sym(dyn(q, v)[0]), dyn(q, v)[1])  # noqa: E731  crba fills the upper triangle
    cs = robot.cylinders
    lmid = kin(robot.q_nominal)[0]
    col = lambda f: np.array([getattr(c, f) for c in cs])  # noqa: E731
    fl = robot.fluid
    hyd = Hyd(col("cap_area"), col("head_area"), col("stroke"), col("cap_dead_volume"), col("head_dead_volume"),
              col("flow_coefficient"), col("viscous_friction"), lmid, fl.bulk_modulus, fl.supply_pressure,
              fl.tank_pressure)
    return kin, dyn_sym, hyd


PIN_ROBOTS = ["excavator_3dof",
              pytest.param("hyq", marks=pytest.mark.skipif(not HAVE_ERD, reason="no example-robot-data"))]


@pytest.mark.parametrize("representation", ["pressure", "casimir"])
@pytest.mark.parametrize("name", PIN_ROBOTS)
def test_pin_robot_rhs_equals_independent_rhs(name, representation, rng):
    # the plain liquid of the independent RHS (its states reach -0.1 p_s, below the default cavitation floor)
    robot = hp.load_robot(name).with_fluid(vapour_pressure=None)
    kin, dyn, hyd, = pin_setup(robot)
    np.testing.assert_allclose(robot.params.mid_length, hyd.lmid, rtol=1e-13)
    n, m = robot.nv, robot.m
    ps = robot.fluid.supply_pressure
    d = np.array([40.0, -25.0, -90.0])
    done = 0
    while done < 5:
        q = robot.q_nominal + rng.uniform(-0.2, 0.2, n)
        if np.any(np.abs(kin(q)[0] - hyd.lmid) >= 0.45 * hyd.L):
            continue
        x = np.concatenate([q, rng.uniform(-1, 1, n), rng.uniform(-0.1 * ps, 1.1 * ps, 2 * m)])
        u = rng.uniform(-1e-3, 1e-3, m)
        ref = ReferenceRHS(robot, representation, hp.inputs.step(u), external_force=d)
        xr = to_rep(x, hyd, kin, n, m, representation)
        want = own_rhs(hyd, kin, dyn, xr, u, d, n, m, representation, damping=robot.joint_damping)
        assert_rhs_close(ref(0.0, xr), want, n, f"{name} {representation} state {done}")
        done += 1
