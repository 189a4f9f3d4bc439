"""Acceptance tests of the real circuit (docs/circuits.md; issue 11).

1. An RHS written here (numpy + ``pin.aba``, own cylinder geometry, own valve, leakage, spool,
   friction and end stops; nothing from ``hydropin.physics.cylinders`` / ``hydropin.physics.hydraulics``) against
   ``hp.simulate`` on both engines.
2. The three representations agree with every effect each supports.
3. Closed valves: the Casimirs drift by exactly the integrated leak flow.
4. Fault scenarios complete with physical results.
5. 1000 random paper designs with random effects: no failure.
"""

from __future__ import annotations

import warnings

import numpy as np
import pinocchio as pin
import pytest
from scipy.integrate import cumulative_simpson, solve_ivp

import hydropin as hp
from hydropin.errors import SimulationError


# ---------------------------------------------------------------- 1. an independent RHS
def skew(w):
    return np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])


def own_geometry(robot):
    """kin(q) -> (l (m,), G (m, nv)) from the pin points of ``robot.params`` and Pinocchio frames."""
    model = robot.model
    data = model.createData()
    p = robot.params

    def point(joint, local):
        """World position of a point fixed in ``joint`` (0: the world) and its linear Jacobian."""
        if joint == 0:
            return np.array(local, dtype=float), np.zeros((3, model.nv))
        oMi = data.oMi[joint]
        r = oMi.act(np.array(local, dtype=float))
        J = pin.getJointJacobian(model, data, joint, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
        # v_point = v_origin + ω × (r − o) = J_lin q̇ − [r − o]× J_ang q̇
        return r, J[:3] - skew(r - oMi.translation) @ J[3:]

    def kin(q):
        pin.forwardKinematics(model, data, q)
        pin.computeJointJacobians(model, data, q)
        ls, rows = [], []
        for i in range(robot.m):
            rb, Jb = point(int(p.base_joint[i]), p.base_point[i])
            rr, Jr = point(int(p.rod_joint[i]), p.rod_point[i])
            d = rr - rb
            ls.append(np.linalg.norm(d))
            rows.append(d / ls[-1] @ (Jr - Jb))
        return np.array(ls), np.array(rows)

    return kin


def own_valve(s, pc, ph, k, ps, pt):
    """Critical-centre valve, four cases (physics.md §2): Q+ into the cap, Q− out of the head."""
    def root(z):
        return np.sign(z) * np.sqrt(np.abs(z))
    qc = np.where(s >= 0, k * s * root(ps - pc), k * s * root(pc - pt))
    qh = np.where(s >= 0, k * s * root(ph - pt), k * s * root(ps - ph))
    return qc, qh


def own_circuit_rhs(robot, inputs, gap=None):
    """ẋ of ``[q, v, p+, p−, s]``: first-order spools, leakage, Coulomb/Stribeck/viscous friction, stops.

    ``gap`` (m,) [m]: the nominal posture is at x = L/2 − gap instead of mid-stroke."""
    model = robot.model
    data = model.createData()
    kin = own_geometry(robot)
    nq, nv, m = model.nq, model.nv, robot.m
    p, fl = robot.params, robot.fluid
    Ap, Am, L = p.cap_area, p.head_area, p.stroke
    lmid = kin(robot.q_nominal)[0]   # own mid-stroke lengths
    if gap is not None:
        lmid = lmid - (L / 2 - gap)
    b, ps, pt = fl.bulk_modulus, fl.supply_pressure, fl.tank_pressure

    def rhs(t, y):
        q, v = y[:nq], y[nq:nq + nv]
        pc, ph = y[nq + nv:nq + nv + m], y[nq + nv + m:nq + nv + 2 * m]
        s = y[nq + nv + 2 * m:]
        l, G = kin(q)
        x = l - lmid
        xd = G @ v
        Vp, Vm = p.cap_dead_volume + Ap * (L / 2 + x), p.head_dead_volume + Am * (L / 2 - x)
        qc, qh = own_valve(s, pc, ph, p.flow_coefficient, ps, pt)
        q_int = p.internal_leakage * (pc - ph)
        q_ep, q_em = p.external_leakage * (pc - pt), p.external_leakage * (ph - pt)
        fc, fs = p.coulomb_friction, p.static_friction
        fr = (fc + (fs - fc) * np.exp(-(xd / p.stribeck_velocity) ** 2)) * np.tanh(xd / p.friction_velocity)
        out, inn = np.maximum(x - L / 2, 0), np.maximum(-L / 2 - x, 0)
        k, c, w = p.end_stop_stiffness, p.end_stop_damping, p.end_stop_transition
        stop = np.maximum(k * inn - c * xd * np.minimum(inn / w, 1), 0) - np.maximum(
            k * out + c * xd * np.minimum(out / w, 1), 0)
        f = Ap * pc - Am * ph - p.viscous_friction * xd - fr + stop
        tau = G.T @ f - robot.joint_damping * v
        a = pin.aba(model, data, q, v, tau)
        dpc = b / Vp * (qc - Ap * xd - q_int - q_ep)
        dph = b / Vm * (-qh + Am * xd + q_int - q_em)
        ds = (np.asarray(inputs(t), dtype=float) - s) / p.spool_time_constant
        return np.concatenate([v, a, dpc, dph, ds])

    return rhs


def effects_robot():
    """paper_2dof with leakage, first-order spools, Coulomb/Stribeck and viscous friction."""
    r = hp.load_robot("paper_2dof")
    r = r.replace_cylinder(0, internal_leakage=2e-14, external_leakage=5e-15, spool_time_constant=4e-3,
                           coulomb_friction=20.0, static_friction=35.0, stribeck_velocity=0.02,
                           friction_velocity=2e-3, viscous_friction=500.0)
    return r.replace_cylinder(1, internal_leakage=3e-14, external_leakage=2e-15, spool_time_constant=2.5e-3,
                              coulomb_friction=15.0, static_friction=25.0)


def test_own_geometry_matches_trajectory_x():
    """The own geometry gives the mid-stroke lengths hydropin uses (else part 1 compares nothing)."""
    r = effects_robot()
    kin = own_geometry(r)
    np.testing.assert_allclose(kin(r.q_nominal)[0], r.params.mid_length, rtol=1e-14)
    # finite-difference check of the own G
    q = r.q_nominal + np.array([0.1, -0.2])
    h = 1e-6
    G_fd = np.column_stack([(kin(q + h * e)[0] - kin(q - h * e)[0]) / (2 * h) for e in np.eye(r.nv)])
    np.testing.assert_allclose(kin(q)[1], G_fd, rtol=1e-8, atol=1e-10)


T1 = 0.2
TE1 = np.linspace(0.0, T1, 41)
#: the "stops" variant starts 20 µm from the extension stops, which the 5 Hz input then hits
GAP = 2e-5


@pytest.fixture(scope="module", params=["inside", "stops"])
def own_solution(request):
    r = effects_robot()
    gap = None
    if request.param == "stops":
        gap = GAP * np.ones(r.m)
        for i in range(r.m):
            r = r.replace_cylinder(i, mid_length=float(r.params.mid_length[i] - (r.params.stroke[i] / 2 - GAP)))
    inputs = hp.inputs.sine(1e-3, 5.0)
    x0 = r.rest_state()
    y0 = np.concatenate([x0.q, x0.v, x0.p_cap, x0.p_head, np.zeros(r.m)])
    ps = r.fluid.supply_pressure
    atol = 1e-12 * np.concatenate([np.ones(4), ps * np.ones(4), 1e-3 * np.ones(2)])
    sol = solve_ivp(own_circuit_rhs(r, inputs, gap), (0.0, T1), y0, method="DOP853", rtol=1e-12, atol=atol,
                    t_eval=TE1)
    assert sol.status == 0, sol.message
    return r, inputs, x0, sol.y.T, request.param


@pytest.mark.parametrize("engine, method", [("compiled", "RK45"), ("reference", "DOP853")])
def test_simulate_equals_independent_rhs(own_solution, engine, method):
    r, inputs, x0, want, variant = own_solution
    assert r.circuit.spool_orders == (1, 1) and r.circuit.leakage and r.circuit.friction
    traj = hp.simulate(r, x0, T1, inputs=inputs, representation="pressure", engine=engine, method=method,
                       rtol=1e-12, t_eval=TE1)
    # the run really moves and really leaks (else the comparison proves little)
    assert np.ptp(traj.q[:, 0]) > 1e-4 and np.abs(traj.leak_internal).max() > 1e-8
    assert np.abs(traj.friction_force).max() > 10.0
    if variant == "stops":   # both pistons pressed into their stops for a while
        assert np.all(np.abs(traj.end_stop_force).max(axis=0) > 100.0)
    err_q = np.abs(traj.q - want[:, :2]).max()
    err_p = max(np.abs(traj.p_cap - want[:, 4:6]).max(), np.abs(traj.p_head - want[:, 6:8]).max())
    err_s = np.abs(traj.spool - want[:, 8:]).max()
    assert err_q <= 1e-9, err_q
    assert err_p <= 1.0, err_p
    assert err_s <= 1e-12, err_s


# ---------------------------------------------------------------- 2. the representations agree
def circuit_robot():
    """Every effect the reduced form supports: leakage, clipped first- and second-order spools,
    an underlapped four-edge valve, friction, a pump with relief valve (end stops are always on)."""
    r = hp.load_robot("paper_2dof")
    r = r.replace_cylinder(0, internal_leakage=2e-14, external_leakage=5e-15, spool_time_constant=4e-3,
                           spool_limit=8e-4, underlap=2e-5, coulomb_friction=20.0, static_friction=35.0,
                           viscous_friction=300.0)
    r = r.replace_cylinder(1, internal_leakage=3e-14, external_leakage=2e-15, spool_frequency=80.0,
                           spool_damping=0.6, underlap=1e-5, coulomb_friction=15.0, static_friction=25.0)
    return r.with_fluid(pump_flow=4e-7, supply_volume=1e-4, relief_pressure=7.2e6)


CASES = {
    # name: (robot, representations compared with the pressure form)
    "all_effects": (circuit_robot, ("casimir", "reduced")),
    # β(p) and cavitation: the Casimir form only (docs/circuits.md, last table)
    "slope_cavitation": (lambda: circuit_robot().with_fluid(bulk_modulus_slope=6.0, vapour_pressure=-0.09e6),
                         ("casimir",)),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_representations_agree(case):
    make, others = CASES[case]
    r = make()
    te = np.linspace(0.0, 0.3, 61)
    x0 = r.rest_state()
    run = lambda rep: hp.simulate(r, x0, 0.3, inputs=hp.inputs.sine(1e-3, 5.0), representation=rep,  # noqa: E731
                                  engine="compiled", rtol=1e-11, t_eval=te)
    want = run("pressure")
    assert np.ptp(want.p_supply) > 1e4 and np.ptp(want.spool) > 1e-4   # the circuit states really move
    for rep in others:
        got = run(rep)
        assert np.abs(got.q - want.q).max() <= 1e-9, rep
        for name in ("p_cap", "p_head", "p_supply"):
            assert np.abs(getattr(got, name) - getattr(want, name)).max() <= 1.0, (rep, name)
        assert np.abs(got.spool - want.spool).max() <= 1e-10, rep


# ---------------------------------------------------------------- 3. Casimir drift by the leak flow
@pytest.mark.parametrize("representation, fluid", [
    ("pressure", "liquid"), ("casimir", "liquid"), ("reduced", "liquid"), ("pressure", "slope"),
    ("casimir", "slope")])   # the reduced form refuses β(p) (tested in test_representations.py)
def test_casimirs_drift_by_the_leak_flow(representation, fluid):
    """u = 0, critical centre: Ċ+ = −b0 (Q_int + Q_ext+)/V+, Ċ− = b0 (Q_int − Q_ext−)/V−."""
    r = effects_robot()
    if fluid == "slope":
        r = r.with_fluid(bulk_modulus_slope=6.0)
    te = np.linspace(0.0, 0.2, 4001)
    tr = hp.simulate(r, r.rest_state(), 0.2, inputs=hp.inputs.step(np.zeros(r.m)), representation=representation,
                     engine="compiled", rtol=1e-12, t_eval=te)
    p, b0 = r.params, r.fluid.bulk_modulus
    assert np.all(tr.flow_cap == 0.0) and np.all(tr.flow_head == 0.0)
    vp = p.cap_dead_volume + p.cap_area * (p.stroke / 2 + tr.x)
    vm = p.head_dead_volume + p.head_area * (p.stroke / 2 - tr.x)
    drift_cap = cumulative_simpson(-b0 * (tr.leak_internal + tr.leak_cap) / vp, x=tr.t, axis=0, initial=0.0)
    drift_head = cumulative_simpson(b0 * (tr.leak_internal - tr.leak_head) / vm, x=tr.t, axis=0, initial=0.0)
    assert np.abs(drift_cap[-1]).min() > 1e4   # a real drift, resolved to 1e-9 of itself below (measured ≤ 6e-11)
    np.testing.assert_allclose(tr.casimir_cap - tr.casimir_cap[0], drift_cap, rtol=0,
                               atol=1e-9 * np.abs(drift_cap).max())
    np.testing.assert_allclose(tr.casimir_head - tr.casimir_head[0], drift_head, rtol=0,
                               atol=1e-9 * np.abs(drift_head).max())


# ---------------------------------------------------------------- 4. fault scenarios
P_VAPOUR = -0.09e6   # gauge [Pa], ~11 kPa absolute


def big_valve_robot(k=1e-4, **fluid):
    """paper_2dof with a valve ~600x the paper's, spools clipped at ±1 mm (full opening).

    The exact square-root orifice is infinitely stiff at zero pressure drop; against an end stop
    with the valve open that drop goes to zero, so the runs regularise it (1 bar): unregularised,
    a 0.5 s slam took 4.5 million RK45 steps."""
    r = hp.load_robot("paper_2dof").with_fluid(valve_regularization=1e5, **fluid)
    for i in range(r.m):
        r = r.replace_cylinder(i, flow_coefficient=k, spool_limit=1e-3)
    return r


def simulate_warned(*args, **kwargs):
    """hp.simulate, and the texts of the HydropinWarnings it issued."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        tr = hp.simulate(*args, **kwargs)
    return tr, [str(w.message) for w in caught if issubclass(w.category, hp.HydropinWarning)]


def assert_warned(texts, phrase, cylinder=None):
    """Exactly one warning contains ``phrase``; it names the time (and the cylinder)."""
    hits = [t for t in texts if phrase in t]
    assert len(hits) == 1, (phrase, texts)
    assert "at t = " in hits[0]
    if cylinder is not None:
        assert f"cylinder '{cylinder}'" in hits[0], hits[0]


def assert_physical(r, tr, vapour=None):
    """Status ok (simulate raised otherwise), finite, positive volumes, pistons within their stops."""
    p = r.params
    assert np.all(np.isfinite(tr.states))
    for name in ("p_cap", "p_head", "q", "v", "x", "end_stop_force"):
        assert np.all(np.isfinite(getattr(tr, name))), name
    vp = p.cap_dead_volume + p.cap_area * (p.stroke / 2 + tr.x)
    vm = p.head_dead_volume + p.head_area * (p.stroke / 2 - tr.x)
    assert vp.min() > 0.5 * p.cap_dead_volume.min() and vm.min() > 0.5 * p.head_dead_volume.min()
    # penetration into a stop of k = 1e8 N/m under the ~5 kN a cylinder can push: well under 1 mm
    assert np.all(np.abs(tr.x) - p.stroke / 2 < 1e-3)
    if vapour is not None:
        # the pressure form integrates p: integration error may dip below p_v, where β is floored at
        # 1e-9 β̃ so that a chamber there can refill (measured: at most 0.9 Pa below, at rtol 1e-10)
        assert min(tr.p_cap.min(), tr.p_head.min()) >= vapour - 1.0


@pytest.mark.parametrize("direction", [1, -1])
def test_slam_into_each_end_stop(direction):
    r = big_valve_robot()
    tr, texts = simulate_warned(r, r.rest_state(), 1.0, inputs=hp.inputs.step(direction * 2e-3 * np.ones(r.m)),
                                engine="compiled", t_eval=np.linspace(0.0, 1.0, 2001))
    assert_physical(r, tr)
    assert_warned(texts, "reaches its end stop")
    half = r.params.stroke / 2
    assert np.all(direction * tr.x[-1] > half)              # every piston rests on its stop ...
    assert np.all(-direction * tr.end_stop_force[-1] > 100.0)   # ... which pushes it back
    assert np.abs(tr.v[-1]).max() < 1e-6
    assert np.abs(tr.spool).max() <= 1e-3                    # the command 2 mm is clipped to the limit


def test_valve_reversal_at_full_flow():
    r = big_valve_robot()
    inp = hp.inputs.piecewise_constant([0.0, 0.12], [[2e-3, 2e-3], [-2e-3, -2e-3]])
    tr, texts = simulate_warned(r, r.rest_state(), 0.3, inputs=inp, engine="compiled",
                                t_eval=np.linspace(0.0, 0.3, 3001))
    assert_physical(r, tr)
    # reversing a full-flow piston pulls the chamber that now drains far below the vapour pressure (the
    # liquid model has no cavitation here): the warning says the motion after that is not physical
    assert_warned(texts, "below the vapour pressure")
    before, after = tr.t < 0.12, tr.t > 0.2
    assert np.all(tr.xdot[before][-1] > 0.05) and np.all(tr.xdot[after][-1] < -0.05)   # full flow both ways
    assert max(tr.p_cap.max(), tr.p_head.max()) < 3 * r.fluid.supply_pressure


@pytest.mark.parametrize("representation", ["pressure", "casimir"])
def test_cavitation_on_fast_retraction(representation):
    # the pistons rebound off lightly damped stops (ζ ≈ 0.03, restitution ≈ 0.8): the rebound pulls the
    # cap chambers into tension (the derived, critically damped default stops them without a rebound)
    def bouncy(rr):
        return rr.replace_cylinders({i: {"end_stop_damping": 1e4} for i in range(rr.m)})
    plain = bouncy(big_valve_robot())
    r = bouncy(big_valve_robot(vapour_pressure=P_VAPOUR))
    run = lambda rr: hp.simulate(rr, rr.rest_state(), 0.3, inputs=hp.inputs.step(-2e-3 * np.ones(rr.m)),  # noqa: E731
                                 representation=representation, engine="compiled", rtol=1e-10,
                                 t_eval=np.linspace(0.0, 0.3, 3001))
    if representation == "pressure":   # without the model the liquid goes below the vapour pressure
        assert run(plain).p_cap.min() < P_VAPOUR - 1e4
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        tr = run(r)
    assert_warned([str(w.message) for w in caught], "has reached the vapour pressure")
    # the pressure form integrates p itself: the floor holds to the integrator's tolerance
    # (measured −0.017 Pa at rtol 1e-10); the Casimir form holds it exactly
    assert_physical(r, tr)
    assert min(tr.p_cap.min(), tr.p_head.min()) >= (P_VAPOUR - 1.0 if representation == "pressure" else P_VAPOUR)
    assert tr.p_cap.min() < P_VAPOUR + 1e3                   # it did cavitate


def overload(r, representation):
    # 5 kN down at the tip: far more than cyl1 (A+ p_s = 4.9 kN at ~0.1 m from joint 1) can hold
    return hp.simulate(r, r.rest_state(), 1.0, inputs=hp.inputs.step(1e-3 * np.ones(r.m)), engine="compiled",
                       representation=representation, rtol=1e-10, external_force=np.array([0.0, 0.0, -5000.0]),
                       t_eval=np.linspace(0.0, 1.0, 1001))


def test_load_beyond_capacity_sinks_to_the_stop_and_rests():
    r = big_valve_robot(vapour_pressure=P_VAPOUR)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        tr = overload(r, "pressure")
    assert_physical(r, tr, vapour=P_VAPOUR)
    assert_warned([str(w.message) for w in caught], "reaches its end stop", r.cylinder_names[0])
    half = r.params.stroke[0] / 2
    assert tr.x[-1, 0] < -half and tr.end_stop_force[-1, 0] > 1e3   # resting on the retraction stop
    assert abs(tr.v[-1, 0]) < 1e-5 and np.ptp(tr.x[-100:, 0]) < 1e-5   # and stays there (the last 0.1 s)


@pytest.mark.parametrize("representation", ["pressure", "casimir"])
def test_cavitated_chamber_refills_from_tank(representation):
    """After the overload, both head chambers cavitated (p = p_v) while open to tank (u > 0): oil
    flows in from tank, so at rest on the stop they refill to about the tank pressure."""
    r = big_valve_robot(vapour_pressure=P_VAPOUR)
    tr = overload(r, representation)
    assert np.all(tr.p_head[1:200].min(axis=0) < P_VAPOUR + 1.0)                  # cavitated
    assert np.all(np.abs(tr.p_head[-1] - r.fluid.tank_pressure) < 1e3), tr.p_head[-1]   # refilled


def test_pump_smaller_than_the_valves_demand():
    r = big_valve_robot().with_fluid(pump_flow=2e-5, supply_volume=1e-4, relief_pressure=7.5e6)
    inp = hp.inputs.piecewise_constant([0.0, 0.1], [[1e-3, 1e-3], [0.0, 0.0]])
    tr, texts = simulate_warned(r, r.rest_state(), 0.4, inputs=inp, engine="compiled",
                                t_eval=np.linspace(0.0, 0.4, 401))
    assert_physical(r, tr)
    assert_warned(texts, "the supply pressure falls")
    ps0 = r.fluid.supply_pressure
    open_, closed = tr.t <= 0.1, tr.t >= 0.3
    assert tr.flow_supply[open_].sum(axis=1).max() > 5 * r.fluid.pump_flow     # the valves want more ...
    assert tr.p_supply[open_].min() < 0.5 * ps0                                # ... so the supply sags
    # and recovers once they close, up to the relief valve's cracking pressure (+ Q_p / g_r)
    np.testing.assert_allclose(tr.p_supply[closed], 7.5e6 + 2e-5 / r.fluid.relief_gradient, rtol=1e-4)
    np.testing.assert_allclose(tr.relief_flow[closed], 2e-5, rtol=1e-3)


def test_no_end_stop_still_fails_leaving_the_stroke():
    r = big_valve_robot()
    for i in range(r.m):
        r = r.replace_cylinder(i, end_stop_stiffness=0.0)
    with pytest.raises(SimulationError, match="left its stroke"):
        hp.simulate(r, r.rest_state(), 1.0, inputs=hp.inputs.step(2e-3 * np.ones(r.m)), engine="compiled")


# ---------------------------------------------------------------- 5. 1000 random designs, no failure
def random_designs(robot, rng, n, spool_order):
    """Paper designs (physics.md §9: a_i in [0.10, 0.25], b_i in [0.15, 0.30]) with random effects.

    The spool order is fixed per batch (it changes the state vector); everything else is drawn
    per cylinder: leakage, friction, underlap, valve size, end-stop stiffness and spool constants.
    """
    from hydropin.design import planar_arm_space

    space = planar_arm_space(robot)
    designs = []
    for x in rng.uniform(space.lower, space.upper, (n, space.dim)):
        d = {name: {} for name in robot.cylinder_names}
        for var, val in zip(space.variables, x):
            cyl = robot.cylinders[robot.cylinder_index(var.cylinder)]
            point = list(d[var.cylinder].get(var.field, getattr(cyl, var.field)))
            point[var.component] = var.field_value(val)
            d[var.cylinder][var.field] = tuple(point)
        for ch in d.values():
            fc = rng.uniform(0.0, 50.0)
            ch.update(internal_leakage=rng.uniform(0.0, 5e-14), external_leakage=rng.uniform(0.0, 1e-14),
                      coulomb_friction=fc, static_friction=fc + rng.uniform(0.0, 50.0),
                      underlap=rng.choice([0.0, rng.uniform(0.0, 2e-5)]),
                      flow_coefficient=1.63e-7 * 10 ** rng.uniform(0.0, 3.0),
                      end_stop_stiffness=10 ** rng.uniform(7.0, 9.0))
            if spool_order == 1:
                ch["spool_time_constant"] = 10 ** rng.uniform(-3.0, -1.5)
            else:
                ch.update(spool_frequency=rng.uniform(30.0, 200.0), spool_damping=rng.uniform(0.4, 1.0))
        designs.append(d)
    return designs


@pytest.mark.slow
@pytest.mark.parametrize("spool_order", [1, 2])
def test_random_designs_never_fail(paper, rng, spool_order):
    # the base robot carries the batch's state layout (a spool order is structure, not a number)
    spool = dict(spool_time_constant=5e-3) if spool_order == 1 else dict(spool_frequency=100.0)
    # a 0.5 bar linear zone of the orifice: against a stop with the valve open the exact root is
    # infinitely stiff (measured unregularised: 35 s and up to 4.5 million steps for one design)
    base = paper.with_fluid(valve_regularization=5e4)
    for i in range(paper.m):
        base = base.replace_cylinder(i, **spool)
    designs = random_designs(base, rng, 500, spool_order)
    res = hp.simulate_batch(base, designs, duration=0.2, inputs=hp.inputs.sine(3e-3, 2.5, offset=1e-3),
                            engine="compiled", on_failure="nan", t_eval=np.linspace(0.0, 0.2, 201))
    assert len(res) == 500 and res.robots[0].circuit.spool_orders == (spool_order,) * 2
    bad = [(i, res.failures[i]) for i in np.flatnonzero(res.status != 0)]
    assert not bad, bad[:3]
    assert np.all(np.isfinite(res.states))
    assert np.ptp(res.q[:, :, 0], axis=1).min() > 0.0    # every design moved
    # and the fast ones reached their end stops (8 of every 100 with this seed)
    assert sum(np.abs(res.trajectory(i).end_stop_force).max() > 0 for i in range(0, 500, 5)) >= 3
