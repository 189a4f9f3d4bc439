"""Physics invariants and analytic references (physics.md §3, §5, §8).

- with the valves closed the Casimirs (chamber oil masses) are invariant, also with cylinder
  friction, joint damping and an external force;
- the power balance dH/dt = −vᵀDv − Σc_f ẋ² + vᵀJ_eᵀd + Σ[b(e^{p+/b}−1)Q+ − b(e^{p−/b}−1)Q−]
  closes pointwise and integrated over a run;
- the gravity-balanced rest state is an equilibrium;
- arm_1dof's linearised oil-column frequency equals Merritt's formula.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pinocchio as pin
import pytest
from conftest import REPRESENTATIONS, random_posture
from scipy.integrate import simpson

import hydropin as hp
from hydropin.engines.reference import ReferenceRHS
from hydropin.physics.representations import convert_state, get_representation
from hydropin.results.derived import trajectory_from_states


def with_friction(robot, c_f):
    for i in range(robot.m):
        robot = robot.replace_cylinder(i, viscous_friction=c_f)
    return robot


def numerical_jacobian(f, x, steps):
    """Central-difference Jacobian of f at x with per-component steps."""
    cols = []
    for j, h in enumerate(steps):
        e = np.zeros_like(x)
        e[j] = h
        cols.append((f(x + e) - f(x - e)) / (2 * h))
    return np.array(cols).T


# ---------------------------------------------------------------- Casimirs at u = 0
@pytest.mark.parametrize("c_f", [0.0, 5.0e3], ids=["no_friction", "cylinder_friction"])
@pytest.mark.parametrize("representation", REPRESENTATIONS)
def test_casimirs_constant_with_valves_closed(paper, representation, c_f):
    """Gravity response from zero net cylinder force (Fig. 3 start), damping D = 363 I, a tip force.

    In the Casimir forms the hydraulic states must not move at all (Ċ = b Q/V = 0 exactly); in the
    pressure form the Casimirs computed from (q, p) stay constant to integration accuracy.
    """
    robot = with_friction(paper, c_f)
    x0 = robot.rest_state(balance=False)
    d = np.array([20.0, 0.0, -40.0])
    tr = hp.simulate(robot, x0, 0.05, None, representation=representation, method="DOP853", rtol=1e-11,
                     external_force=d, t_eval=np.linspace(0, 0.05, 51))
    # the arm really moves and the pressures really change (gravity takes the load)
    assert np.ptp(tr.q, axis=0).min() > 5e-6
    assert np.ptp(tr.p_cap, axis=0).min() > 1e4
    n = robot.nq + robot.nv
    if representation != "pressure":
        np.testing.assert_array_equal(tr.states[:, n:], np.broadcast_to(tr.states[0, n:], tr.states[:, n:].shape))
    # the Casimirs of the trajectory, C = p + b ln(V/V(0)), from the pressures
    for C in (tr.casimir_cap, tr.casimir_head):
        drift = np.abs(C - C[0]).max()
        assert drift <= 1e-3, (f"{representation}: Casimir drift {drift:.3g} Pa "
                               f"(pressure swing {np.ptp(tr.p_cap):.3g} Pa)")


def test_casimirs_constant_on_the_spanning_excavator(excavator):
    robot = with_friction(excavator, 2.0e4)
    x0 = robot.rest_state(balance=False)
    tr = hp.simulate(robot, x0, 0.03, None, representation="pressure", method="DOP853", rtol=1e-11,
                     t_eval=np.linspace(0, 0.03, 31))
    assert np.ptp(tr.q, axis=0).min() > 1e-6
    for C in (tr.casimir_cap, tr.casimir_head):
        assert np.abs(C - C[0]).max() <= 1e-2  # pressures ~1e7 Pa: relative 1e-9


def test_casimirs_constant_with_pressure_dependent_bulk_modulus(paper):
    """β(p) = b0 + b1 p: the invariant is C = ψ(p) + b0 ln(V/Vr) (physics.md §3)."""
    robot = paper.with_fluid(bulk_modulus_slope=8.0)
    tr = hp.simulate(robot, robot.rest_state(balance=False), 0.05, None, representation="pressure",
                     method="DOP853", rtol=1e-11, t_eval=np.linspace(0, 0.05, 51))
    rep = get_representation("casimir", robot)
    C = np.array([np.concatenate(rep.state_from_pressures(robot, q, pc, ph))
                  for q, pc, ph in zip(tr.q, tr.p_cap, tr.p_head)])
    assert np.ptp(tr.p_cap, axis=0).min() > 1e4
    assert np.abs(C - C[0]).max() <= 1e-3
    # the trajectory's own Casimir columns must be the invariants of this fluid too
    for Ct in (tr.casimir_cap, tr.casimir_head):
        drift = np.abs(Ct - Ct[0]).max()
        assert drift <= 1e-3, f"Trajectory.casimir_* drift {drift:.3g} Pa: they ignore bulk_modulus_slope"


# ---------------------------------------------------------------- energy
def _energy(robot, states):
    """H of pressure-form states (via the trajectory's derived quantities)."""
    return trajectory_from_states(robot, np.zeros(len(states)), np.asarray(states)).energy


def test_energy_closed_form_at_rest(arm):
    """H = U_g + Σ V e(p), e(p) = b(e^{p/b} − 1) − p, T = 0 at rest; U_g = m g z_com (pedestal frame)."""
    s = arm.rest_state()
    x = s.vector(arm, "pressure")
    b = 1.5e9
    Vp = 2.0e-6 + 7.0e-4 * 0.0375
    Vm = 2.0e-6 + 5.4e-4 * 0.0375
    e = lambda p: b * np.expm1(p / b) - p  # noqa: E731
    H = 4.0 * 9.81 * 0.3 + Vp * e(s.p_cap[0]) + Vm * e(s.p_head[0])
    assert _energy(arm, [x])[0] == pytest.approx(H, rel=1e-12)


@pytest.mark.parametrize("c_f", [0.0, 4.0e3])
@pytest.mark.parametrize("name_fixture", ["arm", "paper", "excavator"])
def test_power_balance_pointwise(name_fixture, c_f, request, rng):
    """dH/dt by a central difference of H along the RHS equals the sum of the power terms."""
    robot = with_friction(request.getfixturevalue(name_fixture), c_f)
    d = np.array([25.0, 0.0, -60.0])
    for k in range(4):
        u = rng.uniform(-1e-3, 1e-3, robot.m)
        if k == 0:
            u[:] = 0.0
        rhs = ReferenceRHS(robot, "pressure", hp.inputs.step(u), external_force=d)
        q = random_posture(robot, rng)
        ps = robot.fluid.supply_pressure
        x = np.concatenate([q, 0.5 * rng.standard_normal(robot.nv), rng.uniform(0.05 * ps, 0.95 * ps, 2 * robot.m)])
        fx = rhs(0.0, x)
        eps = 1e-7
        Hp, Hm = _energy(robot, [x + eps * fx, x - eps * fx])
        dH = (Hp - Hm) / (2 * eps)
        tr = trajectory_from_states(robot, np.zeros(1), x[None], inputs=hp.inputs.step(u), external_force=d)
        terms = np.array([tr.power_damping[0], tr.power_friction[0], tr.power_external[0], tr.power_hydraulic[0]])
        assert terms.sum() == pytest.approx(tr.total_power[0], rel=1e-15)
        scale = np.abs(terms).sum()
        assert scale > 1.0
        assert abs(dH - terms.sum()) <= 1e-6 * scale, (dH, terms)
        # the terms themselves, by hand
        kin = rhs.evaluate(0.0, x).kin
        v = x[robot.nq:robot.nq + robot.nv]
        assert tr.power_damping[0] == pytest.approx(-v @ (robot.joint_damping * v), rel=1e-13)
        assert tr.power_friction[0] == pytest.approx(-c_f * np.sum(kin.xdot ** 2), rel=1e-13, abs=1e-12)


def test_power_balance_integrated_over_a_run(paper):
    """H(t) − H(0) = ∫₀ᵗ P dt over a valve step with damping, cylinder friction and a tip force.

    DOP853 at rtol 1e-12; P sampled densely and integrated by Simpson's rule (h = 2.5e-5 s against a
    ~200 Hz oil-column oscillation: quadrature error ~1e-9 relative).
    """
    robot = with_friction(paper, 3.0e3)
    d = lambda t: np.array([40.0 * np.sin(2 * np.pi * 50 * t), 0.0, -30.0])  # noqa: E731
    T = 0.03
    t = np.linspace(0.0, T, 1201)
    tr = hp.simulate(robot, robot.rest_state(), T, hp.inputs.step([5e-4, -4e-4]), method="DOP853",
                     rtol=1e-12, t_eval=t, external_force=d)
    P = tr.total_power
    work = np.array([simpson(P[: i + 1], x=t[: i + 1]) for i in range(2, t.size, 100)])
    dH = tr.energy[2::100] - tr.energy[0]
    scale = simpson(np.abs(tr.power_damping) + np.abs(tr.power_friction) + np.abs(tr.power_external)
                    + np.abs(tr.power_hydraulic), x=t)
    assert scale > 1e-3
    assert np.abs(dH - work).max() <= 1e-6 * scale, (dH, work)
    # each mechanism took part
    for key in ("damping", "friction", "external", "hydraulic"):
        assert np.abs(tr.power[key]).max() > 1e-6, key


def test_energy_conserved_without_damping(paper):
    """D = 0, c_f = 0, u = 0, no external force: H is a constant of motion."""
    robot = dataclasses.replace(paper, joint_damping=np.zeros(paper.nv))
    tr = hp.simulate(robot, robot.rest_state(balance=False), 0.05, None, method="DOP853", rtol=1e-12,
                     t_eval=np.linspace(0, 0.05, 26))
    assert np.ptp(tr.q, axis=0).min() > 1e-6
    swing = np.ptp(trajectory_from_states(robot, tr.t, tr.states).energy)
    assert swing <= 1e-9 * abs(tr.energy[0]), swing


# ---------------------------------------------------------------- statics
@pytest.mark.parametrize("name_fixture", ["arm", "paper", "excavator"])
def test_rest_state_is_an_equilibrium(name_fixture, request, rng):
    robot = request.getfixturevalue(name_fixture)
    d = np.array([30.0, 0.0, -20.0])
    for q, ext in ((robot.q_nominal, None), (random_posture(robot, rng), None), (robot.q_nominal, d)):
        s = robot.rest_state(q, external_force=ext)
        # p+ + p− = ps + pt, split of physics.md §8
        np.testing.assert_allclose(s.p_cap + s.p_head, robot.fluid.supply_pressure + robot.fluid.tank_pressure,
                                   rtol=1e-14)
        for rep in REPRESENTATIONS:
            rhs = ReferenceRHS(robot, rep, hp.inputs.as_input(None, robot.m), external_force=ext)
            dx = rhs(0.0, s.vector(robot, rep))
            a = dx[robot.nq:robot.nq + robot.nv]
            assert np.abs(a).max() <= 1e-9, (rep, a)
            np.testing.assert_array_equal(dx[:robot.nq], 0.0)
            assert np.abs(dx[robot.nq + robot.nv:]).max() <= 1e-6


def test_zero_force_start_falls_under_gravity(paper):
    """balance=False: zero net cylinder force, so the initial acceleration is −M⁻¹ g(q)."""
    s = paper.rest_state(balance=False)
    rhs = ReferenceRHS(paper, "pressure", hp.inputs.as_input(None, 2))
    ev = rhs.evaluate(0.0, s.vector(paper))
    np.testing.assert_allclose(ev.force, 0.0, atol=1e-9)
    data = paper.data()
    g = pin.computeGeneralizedGravity(paper.model, data, s.q)
    M = pin.crba(paper.model, data, s.q)
    np.testing.assert_allclose(ev.dx[2:4], -np.linalg.solve(M, g), rtol=1e-10)


# ---------------------------------------------------------------- linearisation
def _linearisation(robot, representation="pressure"):
    s = robot.rest_state()
    rhs = ReferenceRHS(robot, representation, hp.inputs.as_input(None, robot.m))
    x = s.vector(robot, representation)
    n = robot.nq + robot.nv
    steps = np.concatenate([np.full(n, 1e-7), np.full(2 * robot.m, 10.0)])
    return numerical_jacobian(lambda y: rhs(0.0, y), x, steps)


def test_merritt_frequency_arm_1dof(arm):
    """ω_h² = F0(0) G(q_nom)² / J_joint, F0 = b(A+²/V+ + A−²/V−), J_joint = m(3r² + ℓ²)/12 + m ℓ²/4."""
    b, Ap, Am, L, V0 = 1.5e9, 7.0e-4, 5.4e-4, 75e-3, 2.0e-6
    F0 = b * (Ap ** 2 / (V0 + Ap * L / 2) + Am ** 2 / (V0 + Am * L / 2))
    G = 0.15 * 0.20 / 0.25  # ab/l at q = 0
    m, ell, r = 4.0, 0.5, 0.02
    J = m * (3 * r ** 2 + ell ** 2) / 12 + m * ell ** 2 / 4
    omega_merritt = np.sqrt(F0 * G ** 2 / J)
    lam = np.linalg.eigvals(_linearisation(arm))
    osc = lam[np.abs(lam.imag) > 1.0]
    assert osc.size == 2, lam
    omega = np.abs(osc[0])  # |λ|² = K/J for J s² + D s + K
    assert omega == pytest.approx(omega_merritt, rel=5e-3)
    # the damping part: Re λ = −D/(2 J)
    assert osc[0].real == pytest.approx(-363.0 / (2 * J), rel=1e-4)
    # the other two eigenvalues are the Casimir directions: zero
    assert np.abs(lam[np.abs(lam.imag) <= 1.0]).max() <= 1e-3 * omega
    # beyond Merritt, K = Gᵀ F0 G − f l'' + ∂g/∂q exactly; at q = 0 ∂g/∂q = 0 and
    # l'' = −(ab)²/l³, f = m g ℓ/2 / G: the correction is ~1e-5 of K
    f = m * 9.81 * ell / 2 / G
    K = F0 * G ** 2 + f * (0.15 * 0.20) ** 2 / 0.25 ** 3
    assert omega == pytest.approx(np.sqrt(K / J), rel=1e-6)


def test_linearised_spectra_agree_across_forms(paper):
    """Exact changes of coordinates: identical linearised spectra (physics.md §7)."""
    spectra = [np.sort_complex(np.linalg.eigvals(_linearisation(paper, rep))) for rep in REPRESENTATIONS]
    scale = np.abs(spectra[0]).max()
    for s in spectra[1:]:
        np.testing.assert_allclose(s, spectra[0], rtol=0, atol=1e-6 * scale)


# ---------------------------------------------------------------- reduced form: potential and stiffness (§4)
def _phi_prime_and_F0(robot, x):
    """Φ'(x) = b[A+ ln(V+/Vr+) − A− ln(V−/Vr−)], F0 = b(A+²/V+ + A−²/V−), from the raw cylinder fields."""
    b = robot.fluid.bulk_modulus
    out = []
    for c, xi in zip(robot.cylinders, x):
        Vp = c.cap_dead_volume + c.cap_area * (c.stroke / 2 + xi)
        Vm = c.head_dead_volume + c.head_area * (c.stroke / 2 - xi)
        Vp0, Vm0 = c.cap_dead_volume + c.cap_area * c.stroke / 2, c.head_dead_volume + c.head_area * c.stroke / 2
        out.append((b * (c.cap_area * np.log(Vp / Vp0) - c.head_area * np.log(Vm / Vm0)),
                    b * (c.cap_area ** 2 / Vp + c.head_area ** 2 / Vm)))
    return np.array(out).T


@pytest.mark.parametrize("name_fixture", ["paper", "excavator"])
def test_reduced_force_is_the_gradient_of_the_oil_potential(name_fixture, request, rng):
    """With C̄ fixed: f = −∂U_h/∂x, U_h = Σ[Φ(x) − ‖A‖C̄+ x], and ∂f/∂x = −F0 = −Φ''."""
    from hydropin.physics.kinematics import cylinder_kinematics

    robot = request.getfixturevalue(name_fixture)
    rhs = ReferenceRHS(robot, "reduced", hp.inputs.as_input(None, robot.m))
    rep = rhs.rep
    n = robot.nq + robot.nv
    for _ in range(4):
        q = random_posture(robot, rng)
        ps = robot.fluid.supply_pressure
        x = convert_state(robot, np.concatenate([q, np.zeros(robot.nv), rng.uniform(0.2 * ps, 0.8 * ps, 2 * robot.m)]),
                          "pressure", "reduced")
        ev = rhs.evaluate(0.0, x)
        Cbar = x[n:n + robot.m]
        norm = np.hypot(robot.params.cap_area, robot.params.head_area)
        dphi, F0 = _phi_prime_and_F0(robot, ev.kin.x)
        np.testing.assert_allclose(ev.force, norm * Cbar - dphi, rtol=1e-10, atol=1e-6)
        # Φ' by differentiating Φ(x) = b Σ V (ln(V/Vr) − 1) numerically (errata 9: the closed form)
        h = 1e-7
        b = robot.fluid.bulk_modulus

        def Phi(xx, b=b):
            p = robot.params
            Vp = p.cap_dead_volume + p.cap_area * (p.stroke / 2 + xx)
            Vm = p.head_dead_volume + p.head_area * (p.stroke / 2 - xx)
            Vp0, Vm0 = p.cap_dead_volume + p.cap_area * p.stroke / 2, p.head_dead_volume + p.head_area * p.stroke / 2
            return b * (Vp * (np.log(Vp / Vp0) - 1) + Vm * (np.log(Vm / Vm0) - 1))

        np.testing.assert_allclose((Phi(ev.kin.x + h) - Phi(ev.kin.x - h)) / (2 * h), dphi, rtol=1e-5, atol=1e-2)
        np.testing.assert_allclose(F0, rep.oil_stiffness(robot.params, ev.vol_cap, ev.vol_head, b), rtol=1e-13)
        # stiffness in joint space at fixed C̄: −∂(Gᵀf)/∂q = Gᵀ diag(F0) G − Σ f_i ∇²l_i
        data = robot.data()

        def tau_h(qq, x=x):
            e = rhs.evaluate(0.0, np.concatenate([qq, np.zeros(robot.nv), x[n:]]))
            return e.kin.G.T @ e.force

        hq = 1e-6
        K_fd = -numerical_jacobian(tau_h, q, np.full(robot.nq, hq))
        hess = [numerical_jacobian(lambda qq, i=i, data=data: cylinder_kinematics(robot, qq, data=data).G[i], q,
                                   np.full(robot.nq, hq))
                for i in range(robot.m)]
        G = ev.kin.G
        K = G.T @ (F0[:, None] * G) - sum(ev.force[i] * hess[i] for i in range(robot.m))
        np.testing.assert_allclose(K_fd, K, rtol=0, atol=1e-6 * np.abs(K).max())
        np.testing.assert_allclose(K, K.T, rtol=0, atol=1e-6 * np.abs(K).max())  # a Hessian


def test_linearised_pressure_coupling_blocks(excavator):
    """Errata 7: ∂ṗ+/∂v = −b V+⁻¹ A+ G and ∂ṗ−/∂v = +b V−⁻¹ A− G, (m×n) blocks, not scalars."""
    from hydropin.physics.kinematics import cylinder_kinematics

    robot = excavator
    J = _linearisation(robot)
    nq, nv, m = robot.nq, robot.nv, robot.m
    s = robot.rest_state()
    kin = cylinder_kinematics(robot, s.q)
    p = robot.params
    Vp = p.cap_dead_volume + p.cap_area * (p.stroke / 2 + kin.x)
    Vm = p.head_dead_volume + p.head_area * (p.stroke / 2 - kin.x)
    b = robot.fluid.bulk_modulus
    J32 = -(b * p.cap_area / Vp)[:, None] * kin.G
    J42 = (b * p.head_area / Vm)[:, None] * kin.G
    np.testing.assert_allclose(J[nq + nv:nq + nv + m, nq:nq + nv], J32, rtol=1e-6, atol=1e-6 * np.abs(J32).max())
    np.testing.assert_allclose(J[nq + nv + m:, nq:nq + nv], J42, rtol=1e-6, atol=1e-6 * np.abs(J42).max())
    assert np.count_nonzero(np.abs(J32) > 1e-3 * np.abs(J32).max()) > m  # the spanning cylinder couples joints


# ---------------------------------------------------------------- 3-D robots (example-robot-data)
def test_casimirs_constant_on_hyq(hyq):
    robot = with_friction(hyq, 500.0)
    tr = hp.simulate(robot, robot.rest_state(balance=False), 0.01, None, method="DOP853", rtol=1e-11,
                     t_eval=np.linspace(0, 0.01, 11))
    assert np.ptp(tr.q, axis=0).max() > 1e-5
    for C in (tr.casimir_cap, tr.casimir_head):
        assert np.abs(C - C[0]).max() <= 1e-2  # ps = 16 MPa


@pytest.mark.parametrize("name_fixture", ["hyq", "ur5"])
def test_power_balance_pointwise_3d(name_fixture, request, rng):
    from conftest import HAVE_ERD, robot_by_name

    if not HAVE_ERD:
        pytest.skip("example-robot-data not installed")
    robot = with_friction(robot_by_name("hyq" if name_fixture == "hyq" else "ur5"), 300.0)
    d = np.array([10.0, -5.0, -20.0])
    for _ in range(3):
        u = rng.uniform(-1e-3, 1e-3, robot.m)
        rhs = ReferenceRHS(robot, "pressure", hp.inputs.step(u), external_force=d)
        ps = robot.fluid.supply_pressure
        x = np.concatenate([random_posture(robot, rng), 0.5 * rng.standard_normal(robot.nv),
                            rng.uniform(0.05 * ps, 0.95 * ps, 2 * robot.m)])
        fx = rhs(0.0, x)
        eps = 1e-7
        Hp, Hm = _energy(robot, [x + eps * fx, x - eps * fx])
        tr = trajectory_from_states(robot, np.zeros(1), x[None], inputs=hp.inputs.step(u), external_force=d)
        terms = np.array([tr.power_damping[0], tr.power_friction[0], tr.power_external[0], tr.power_hydraulic[0]])
        assert abs((Hp - Hm) / (2 * eps) - terms.sum()) <= 1e-6 * np.abs(terms).sum()


def test_rest_state_with_tank_pressure(paper):
    """pt ≠ 0: the split is p+ + p− = ps + pt, and the state is still an equilibrium."""
    robot = paper.with_fluid(tank_pressure=0.5e6)
    s = robot.rest_state()
    np.testing.assert_allclose(s.p_cap + s.p_head, 7.5e6, rtol=1e-14)
    rhs = ReferenceRHS(robot, "pressure", hp.inputs.as_input(None, 2))
    assert np.abs(rhs(0.0, s.vector(robot))[2:4]).max() <= 1e-9


def test_external_force_at_a_named_frame_does_virtual_work_there():
    """A force at a frame other than the end effector: τ = J_fᵀ d with that frame's Jacobian, and
    the power balance still closes (physics.md §1, §5)."""
    import pinocchio as pin

    import hydropin as hp
    from hydropin.engines.reference import ReferenceRHS
    from hydropin.physics.inputs import as_input

    robot = hp.load_robot("paper_2dof")
    d = np.array([3.0, 0.0, -40.0])
    x = robot.rest_state().vector(robot)
    x[2:4] = [0.05, -0.02]
    with_force = ReferenceRHS(robot, "pressure", as_input(None, 2), d, external_force_frame="link2")
    without = ReferenceRHS(robot, "pressure", as_input(None, 2))
    ev, ev0 = with_force.evaluate(0.0, x), without.evaluate(0.0, x)
    model, data = robot.model, robot.model.createData()
    fid = model.getFrameId("link2")
    J = pin.computeFrameJacobian(model, data, x[:2], fid, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)[:3]
    np.testing.assert_allclose(ev.tau - ev0.tau, J.T @ d, rtol=1e-12, atol=1e-12)
    tr = hp.simulate(robot, robot.rest_state(), 0.01, None, external_force=d, external_force_frame="link2",
                     method="DOP853", rtol=1e-10, t_eval=np.linspace(0, 0.01, 201))
    assert np.allclose(tr.power_external, np.einsum("ij,ij->i", tr.v, np.array(
        [pin.computeFrameJacobian(model, data, q, fid,
                                  pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)[:3].T @ d for q in tr.q])))
    from scipy.integrate import simpson
    work = simpson(tr.total_power, x=tr.t)
    assert abs((tr.energy[-1] - tr.energy[0]) - work) <= 1e-6 * max(abs(work), np.abs(tr.energy - tr.energy[0]).max())
    with pytest.raises(hp.HydropinError, match=r"has no frame 'nowhere'"):
        hp.simulate(robot, robot.rest_state(), 0.01, None, external_force=d, external_force_frame="nowhere")
