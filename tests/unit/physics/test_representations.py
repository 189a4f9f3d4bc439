"""The three exact representations (physics.md §2–§4): conversions, forces, rates, trajectories.

Same physics in three coordinate systems means: conversions round-trip, the cylinder force is the
same function of the physical state, the RHS of one form is the chain-rule image of another's, and
simulated trajectories agree to integration accuracy.
"""

from __future__ import annotations

import numpy as np
import pytest
from conftest import REPRESENTATIONS, random_posture, robot_by_name

import hydropin as hp
from hydropin.engines.reference import ReferenceRHS
from hydropin.errors import SimulationError
from hydropin.physics.kinematics import cylinder_lengths
from hydropin.physics.representations import convert_state, get_representation

PS = 7.0e6  # supply pressure of the paper robots [Pa]


def random_state(robot, rng, representation="pressure", reference="mid"):
    """Random physical state (pressures in [−0.1 ps, 1.1 ps], so reverse flows occur) as a vector."""
    q = random_posture(robot, rng)
    v = 0.5 * rng.standard_normal(robot.nv)
    ps = robot.fluid.supply_pressure
    pc, ph = rng.uniform(-0.1 * ps, 1.1 * ps, (2, robot.m))
    x = np.concatenate([q, v, pc, ph])
    return x if representation == "pressure" else convert_state(robot, x, "pressure", representation,
                                                                 reference=reference)


def own_volumes(robot, q):
    """V± = V0± + A±(L/2 ± x), x = l(q) − l_mid (physics.md §2), from the robot's raw cylinder fields."""
    l = cylinder_lengths(robot, robot.data(), q)
    out = []
    for c, li in zip(robot.cylinders, l):
        x = li - c.mid_length
        out.append((c.cap_dead_volume + c.cap_area * (c.stroke / 2 + x),
                    c.head_dead_volume + c.head_area * (c.stroke / 2 - x),
                    c.cap_dead_volume + c.cap_area * c.stroke / 2,
                    c.head_dead_volume + c.head_area * c.stroke / 2))
    return np.array(out).T  # (4, m): V+, V−, V+(0), V−(0)


# ---------------------------------------------------------------- conversions
@pytest.mark.parametrize("name", ["paper_2dof", "excavator_3dof"])
@pytest.mark.parametrize("target", ["casimir", "reduced"])
@pytest.mark.parametrize("reference", ["mid", "area"])
def test_round_trip(name, target, reference, rng):
    robot = robot_by_name(name)
    # C ~ b ln(V/A) ~ 5e9 Pa with the "area" reference: three digits fewer survive (errata 10)
    atol = 1e-6 if reference == "mid" else 1e-4
    for _ in range(10):
        x = random_state(robot, rng)
        y = convert_state(robot, x, "pressure", target, reference=reference)
        np.testing.assert_array_equal(y[: robot.nq + robot.nv], x[: robot.nq + robot.nv])
        back = convert_state(robot, y, target, "pressure", reference=reference)
        np.testing.assert_allclose(back, x, rtol=0, atol=atol)
        # and the other pair of the triangle
        other = "reduced" if target == "casimir" else "casimir"
        z = convert_state(robot, y, target, other, reference=reference)
        np.testing.assert_allclose(convert_state(robot, z, other, "pressure", reference=reference), x,
                                   rtol=0, atol=atol)


def test_casimir_values_closed_form(paper, rng):
    """C± = p± + b ln(V±/V±(0)) with Vr = V(x = 0) by default; Vr± = A± for reference="area"."""
    b = paper.fluid.bulk_modulus
    n = paper.nq + paper.nv
    for _ in range(5):
        x = random_state(paper, rng)
        q, pc, ph = x[:2], x[n:n + 2], x[n + 2:]
        Vp, Vm, Vp0, Vm0 = own_volumes(paper, q)
        c = convert_state(paper, x, "pressure", "casimir")
        np.testing.assert_allclose(c[n:n + 2], pc + b * np.log(Vp / Vp0), rtol=1e-13, atol=1e-6)
        np.testing.assert_allclose(c[n + 2:], ph + b * np.log(Vm / Vm0), rtol=1e-13, atol=1e-6)
        A = np.array([c_.cap_area for c_ in paper.cylinders]), np.array([c_.head_area for c_ in paper.cylinders])
        ca = convert_state(paper, x, "pressure", "casimir", reference="area")
        np.testing.assert_allclose(ca[n:n + 2], pc + b * np.log(Vp / A[0]), rtol=1e-13)
        np.testing.assert_allclose(ca[n + 2:], ph + b * np.log(Vm / A[1]), rtol=1e-13)
        # at mid stroke the default Casimir equals the pressure: C ≈ p (physics.md §3)
    x0 = paper.rest_state().vector(paper, "pressure")
    np.testing.assert_allclose(convert_state(paper, x0, "pressure", "casimir")[n:], x0[n:], rtol=0, atol=1e-6)


def test_reduced_is_an_orthogonal_rotation_of_the_casimirs(paper, rng):
    """C̄+ = (A+C+ − A−C−)/‖A‖, C̄− = (A−C+ + A+C−)/‖A‖, ‖A‖ = √(A+² + A−²) (errata 9)."""
    n = paper.nq + paper.nv
    Ap, Am = 7.0e-4, 5.4e-4
    norm = np.hypot(Ap, Am)
    for _ in range(5):
        x = random_state(paper, rng)
        c = convert_state(paper, x, "pressure", "casimir")
        r = convert_state(paper, x, "pressure", "reduced")
        Cp, Cm = c[n:n + 2], c[n + 2:]
        np.testing.assert_allclose(r[n:n + 2], (Ap * Cp - Am * Cm) / norm, rtol=1e-12, atol=1e-6)
        np.testing.assert_allclose(r[n + 2:], (Am * Cp + Ap * Cm) / norm, rtol=1e-12, atol=1e-6)
        # a rotation keeps the Euclidean norm of the pair
        np.testing.assert_allclose(np.hypot(r[n:n + 2], r[n + 2:]), np.hypot(Cp, Cm), rtol=1e-13)


def test_pressure_dependent_bulk_modulus_casimir(paper, rng):
    """β = b0 + b1 p: C = ψ(p) + b0 ln(V/Vr), ψ(p) = (b0/b1) ln(1 + b1 p / b0); exact round trip."""
    b0, b1 = 1.5e9, 8.0
    robot = paper.with_fluid(bulk_modulus_slope=b1)
    n = robot.nq + robot.nv
    for _ in range(10):
        x = random_state(robot, rng)
        Vp, Vm, Vp0, Vm0 = own_volumes(robot, x[:2])
        c = convert_state(robot, x, "pressure", "casimir")
        psi = lambda p: b0 / b1 * np.log(1 + b1 * p / b0)  # noqa: E731
        np.testing.assert_allclose(c[n:n + 2], psi(x[n:n + 2]) + b0 * np.log(Vp / Vp0), rtol=1e-12, atol=1e-6)
        np.testing.assert_allclose(c[n + 2:], psi(x[n + 2:]) + b0 * np.log(Vm / Vm0), rtol=1e-12, atol=1e-6)
        for reference in ("mid", "area"):
            y = convert_state(robot, x, "pressure", "casimir", reference=reference)
            np.testing.assert_allclose(convert_state(robot, y, "casimir", "pressure", reference=reference), x,
                                       rtol=0, atol=1e-4)


def test_reduced_refuses_pressure_dependent_bulk_modulus(paper):
    robot = paper.with_fluid(bulk_modulus_slope=8.0)
    with pytest.raises(SimulationError, match=r"reduced representation needs a constant bulk modulus.*casimir"):
        get_representation("reduced", robot)
    with pytest.raises(SimulationError,
                       match=r"constant bulk modulus.*bulk_modulus_slope = 8.*representation='casimir'"):
        hp.simulate(robot, robot.rest_state(), 1e-3, representation="reduced")
    # slope exactly 0 is fine
    get_representation("reduced", paper.with_fluid(bulk_modulus_slope=0.0))


def test_state_vector_equals_convert_state(paper, rng):
    q = random_posture(paper, rng)
    s = paper.state(q, rng.standard_normal(2), rng.uniform(0, PS, 2), rng.uniform(0, PS, 2))
    xp = s.vector(paper, "pressure")
    np.testing.assert_array_equal(xp, np.concatenate([s.q, s.v, s.p_cap, s.p_head]))
    for rep in ("casimir", "reduced"):
        np.testing.assert_allclose(s.vector(paper, rep), convert_state(paper, xp, "pressure", rep), rtol=1e-15)


# ---------------------------------------------------------------- forces and rates
@pytest.mark.parametrize("friction", [0.0, 3.0e3])
def test_force_is_the_same_function_of_the_physical_state(paper, rng, friction):
    """f = A+p+ − A−p− − c_f ẋ; the reduced form's closed form ‖A‖C̄+ − Φ'(x) − c_f ẋ agrees."""
    robot = paper.replace_cylinder(0, viscous_friction=friction).replace_cylinder(1, viscous_friction=friction)
    n = robot.nq + robot.nv
    rhs = {rep: ReferenceRHS(robot, rep, hp.inputs.as_input(None, 2)) for rep in REPRESENTATIONS}
    for _ in range(5):
        x = random_state(robot, rng)
        ev = rhs["pressure"].evaluate(0.0, x)
        f_expected = 7.0e-4 * x[n:n + 2] - 5.4e-4 * x[n + 2:] - friction * ev.kin.xdot
        np.testing.assert_allclose(ev.force, f_expected, rtol=1e-13, atol=1e-9)
        for rep in ("casimir", "reduced"):
            evr = rhs[rep].evaluate(0.0, convert_state(robot, x, "pressure", rep))
            # the reduced force subtracts Φ'(x) ~ 1e5 N from ‖A‖C̄+: allow its rounding
            np.testing.assert_allclose(evr.force, ev.force, rtol=1e-10, atol=1e-6)
            np.testing.assert_allclose(evr.p_cap, ev.p_cap, rtol=0, atol=1e-6)


@pytest.mark.parametrize("name", ["paper_2dof", "excavator_3dof"])
@pytest.mark.parametrize("target", ["casimir", "reduced"])
def test_rhs_is_the_chain_rule_image(name, target, rng):
    """f_target(φ(x)) = Dφ(x) · f_pressure(x): the same vector field in other coordinates.

    Dφ · f is a central difference of φ along the pressure-form RHS (φ is smooth: linear in p,
    logarithmic in V(q)); valves open with random signs and an external force at the tip.
    """
    robot = robot_by_name(name)
    u = rng.uniform(-1e-3, 1e-3, robot.m)
    d = np.array([30.0, 0.0, -50.0])
    f_p = ReferenceRHS(robot, "pressure", hp.inputs.step(u), external_force=d)
    f_t = ReferenceRHS(robot, target, hp.inputs.step(u), external_force=d)
    n = robot.nq + robot.nv

    def phi(x):
        return convert_state(robot, x, "pressure", target)

    for _ in range(5):
        x = random_state(robot, rng)
        fx = f_p(0.0, x)
        eps = 1e-7
        chain = (phi(x + eps * fx) - phi(x - eps * fx)) / (2 * eps)
        got = f_t(0.0, phi(x))
        np.testing.assert_allclose(got[:n], fx[:n], rtol=1e-11, atol=1e-9)
        scale = np.max(np.abs(fx[n:]))
        np.testing.assert_allclose(got[n:], chain[n:], rtol=0, atol=1e-7 * scale)


# ---------------------------------------------------------------- trajectories
def _paper_cases():
    # (label, input, balanced start, duration [s]); durations short: the reference engine is ~150 µs/RHS
    return [("table2_300Hz", hp.inputs.sine(1e-3, 300.0), True, 0.05),
            ("table3_1Hz", hp.inputs.sine(1e-3, 1.0), True, 0.1),
            ("fig3_gravity", None, False, 0.1)]


@pytest.mark.parametrize("label,inputs,balance,duration", _paper_cases(), ids=[c[0] for c in _paper_cases()])
def test_three_forms_give_the_same_trajectory(paper, label, inputs, balance, duration):
    """DOP853 at rtol 1e-12 with matched per-component atol (1e-12 rad, 1e-12 ps): the forms agree
    to |Δq| ≤ 1e-9 rad and |Δp| ≤ 1 Pa (acceptance); measured ~1e-13 rad and ~1e-3 Pa."""
    x0 = paper.rest_state(balance=balance)
    t_eval = np.linspace(0.0, duration, 101)
    trajs = {rep: hp.simulate(paper, x0, duration, inputs, representation=rep, method="DOP853",
                              rtol=1e-12, t_eval=t_eval) for rep in REPRESENTATIONS}
    ref = trajs["pressure"]
    # the run must actually move, or agreement would be trivial
    assert np.ptp(ref.p_cap, axis=0).min() > 1e3
    assert np.ptp(ref.q, axis=0).min() > 1e-6
    for rep in ("casimir", "reduced"):
        tr = trajs[rep]
        assert tr.representation == rep
        np.testing.assert_array_equal(tr.t, ref.t)
        dq = np.abs(tr.q - ref.q).max()
        dp = max(np.abs(tr.p_cap - ref.p_cap).max(), np.abs(tr.p_head - ref.p_head).max())
        assert dq <= 1e-9, f"{label} {rep}: |Δq| = {dq:.3g} rad"
        assert dq <= 1e-5 * np.ptp(ref.q, axis=0).min(), f"{label} {rep}: |Δq| = {dq:.3g} rad vs motion"
        assert dp <= 1.0, f"{label} {rep}: |Δp| = {dp:.3g} Pa"
        np.testing.assert_allclose(tr.v, ref.v, rtol=0, atol=1e-6)
        np.testing.assert_allclose(tr.force, ref.force, rtol=0, atol=1e-2)


def test_pressure_dependent_bulk_modulus_casimir_matches_pressure_form(paper):
    robot = paper.with_fluid(bulk_modulus_slope=8.0)
    t_eval = np.linspace(0.0, 0.02, 41)
    kw = dict(method="DOP853", rtol=1e-12, t_eval=t_eval)
    inp = hp.inputs.sine(1e-3, 300.0)
    a = hp.simulate(robot, robot.rest_state(), 0.02, inp, representation="pressure", **kw)
    b = hp.simulate(robot, robot.rest_state(), 0.02, inp, representation="casimir", **kw)
    assert np.abs(a.q - b.q).max() <= 1e-9
    assert max(np.abs(a.p_cap - b.p_cap).max(), np.abs(a.p_head - b.p_head).max()) <= 1.0
    # the slope matters: the constant-b run differs by far more than the tolerance
    c = hp.simulate(paper, paper.rest_state(), 0.02, inp, representation="pressure", **kw)
    assert np.abs(a.p_cap - c.p_cap).max() > 100.0


def test_initial_representation_vector_equals_state(paper, rng):
    """A Casimir vector passed with initial_representation='casimir' is the same start as the State."""
    s = paper.rest_state(balance=False)
    xc = s.vector(paper, "casimir")
    kw = dict(method="RK4", dt=1e-4, representation="pressure")
    a = hp.simulate(paper, s, 2e-3, None, **kw)
    b = hp.simulate(paper, xc, 2e-3, None, initial_representation="casimir", **kw)
    np.testing.assert_allclose(b.states, a.states, rtol=0, atol=1e-6)
    np.testing.assert_allclose(b.q, a.q, rtol=0, atol=1e-15)


def test_area_reference_casimir_run_matches(paper):
    """The paper's log(V/A) offset (|C| ≈ 5e9 Pa) still gives the same motion at rtol 1e-12, although
    recovering p from C loses about three digits (errata 10: measured |Δp| ~0.2 Pa vs ~1e-3 Pa)."""
    te = np.linspace(0.0, 0.02, 41)
    inp = hp.inputs.sine(1e-3, 300.0)
    a = hp.simulate(paper, paper.rest_state(), 0.02, inp, method="DOP853", rtol=1e-12, t_eval=te)
    b = hp.simulate(paper, paper.rest_state(), 0.02, inp, representation="casimir", casimir_reference="area",
                    method="DOP853", rtol=1e-12, t_eval=te)
    n = paper.nq + paper.nv
    assert np.all(np.abs(b.states[:, n:]) > 4e9)  # the states really are the offset Casimirs
    assert np.abs(a.q - b.q).max() <= 1e-9
    assert max(np.abs(a.p_cap - b.p_cap).max(), np.abs(a.p_head - b.p_head).max()) <= 1.0
    # the trajectory's Casimir columns use the documented V(x = 0) reference whatever the run used
    np.testing.assert_allclose(b.casimir_cap, a.casimir_cap, rtol=0, atol=1.0)


from hypothesis import given, settings
from hypothesis import strategies as st


@settings(max_examples=60, deadline=None)
@given(frac=st.floats(-0.9, 0.9), q2=st.floats(-1.3, -0.8),
       p_cap=st.floats(-5e5, 2e7), p_head=st.floats(-5e5, 2e7),
       source=st.sampled_from(["pressure", "casimir", "reduced"]),
       target=st.sampled_from(["pressure", "casimir", "reduced"]))
def test_conversions_round_trip_property(frac, q2, p_cap, p_head, source, target):
    """Any state in the stroke, any pressures: source -> target -> source is the identity."""
    from hydropin.physics.representations import convert_state

    robot = hp.load_robot("paper_2dof")
    q = np.array([frac * 0.25, q2])          # |q1| <= 0.23 rad keeps cylinder 1 inside its stroke
    x = robot.state(q, [0.1, -0.2], [p_cap, p_cap], [p_head, p_head]).vector(robot, source)
    back = convert_state(robot, convert_state(robot, x, source, target), target, source)
    np.testing.assert_allclose(back, x, rtol=1e-12, atol=1e-6)
