"""Reductions in the compiled loop (:mod:`hydropin.results.summary`), lazy trajectories and what uses them.

The loop's reductions are tested against their definition (:func:`reduce_samples` of
:func:`watch_values` over the derived arrays of the same samples), the compiled engine against
the reference engine on one fixed grid, the fast validity filter against the sample-by-sample
check it stands in for, and the design objective e3 from the loop against e3 from the samples.
"""

from __future__ import annotations

import dataclasses
import pickle
import warnings

import numpy as np
import pytest

import hydropin as hp
from hydropin.engines import get_engine
from hydropin.engines.compiled.derived import derived_arrays
from hydropin.engines.watch import WATCH_STATS, reduce_samples, watch_layout, watch_values
from hydropin.physics.schema import pack_params
from hydropin.results.summary import Summary, summarize
from hydropin.results.trajectory import LazyTrajectory
from hydropin.results.validity import find_problems, summary_causes
from hydropin.simulation.batch import simulate_batch
from hydropin.simulation.simulate import initial_vector, make_representation, prepare_run

#: The statistics that do not depend on where a constant row peaks (a structurally zero moment arm
#: is exactly 0 in numpy and rounding noise in generated code: its argmax is arbitrary).
VALUES = [WATCH_STATS.index(k) for k in ("first", "last", "min", "max", "integral")]


def worst(a: np.ndarray, b: np.ndarray, values_only: bool = False) -> float:
    """Largest difference of two summary tables relative to each row's scale (1 for a row of zeros,
    e.g. a moment arm that is structurally zero), after checking that their NaNs coincide."""
    if values_only:
        a, b = a[:, VALUES], b[:, VALUES]
    assert a.shape == b.shape and np.array_equal(np.isnan(a), np.isnan(b))
    scale = np.nanmax(np.abs(b), axis=1, keepdims=True)
    return float(np.nanmax(np.abs(a - b) / np.where(scale > 0, scale, 1.0)))


def _raw(robot, method, *, rep="pressure", t_eval=None, inputs=None, watch="full", duration=0.5, x0=None, **kw):
    """One compiled run through the engine interface: (t, X, summary table, P, options)."""
    eng = get_engine("compiled")
    r = make_representation(robot, rep)
    options = dict(duration=duration, method=method, rtol=1e-7, atol=None, t_eval=t_eval, dt=kw.pop("dt", 1e-4),
                   max_step=np.inf, first_step=None, max_steps=None, inputs=inputs, external_force=None,
                   external_force_frame=None, max_wall_time=np.inf)
    opts, _ = prepare_run(robot, eng, r, **options)
    opts = dataclasses.replace(opts, watch=watch)
    y0 = initial_vector(robot, robot.rest_state() if x0 is None else x0, r)
    P = pack_params(robot)
    run = eng.run(robot, r, y0[None], P[None], opts)
    t = run.t[0] if isinstance(run.t, list) else run.t
    return t, run.X[0], run.summary[0], P, opts


def _definition(robot, t, X, P, opts, rep="pressure", level="full"):
    cols = derived_arrays(robot, rep, t, X, opts.inputs, params=P)
    cols["q"] = X[:, :robot.nq]
    return reduce_samples(t, watch_values(robot, t, cols, level))


@pytest.mark.parametrize("method,t_eval", [("RK4", None), ("RK45", np.linspace(0, 0.5, 51)), ("RK45", None),
                                           ("ROS23", None), ("ROS23", np.linspace(0, 0.5, 37))])
def test_loop_reductions_equal_their_definition(paper, method, t_eval):
    inp = hp.inputs.sine([1e-3, -6e-4], [3.0, 5.0])
    t, X, table, P, opts = _raw(paper, method, t_eval=t_eval, inputs=inp)
    assert table.shape == (sum(k for _, k in watch_layout(paper)), len(WATCH_STATS))
    assert worst(table, _definition(paper, t, X, P, opts)) < 1e-12


@pytest.mark.parametrize("rep", ["casimir", "reduced"])
def test_loop_reductions_in_the_casimir_forms(paper, rep):
    inp = hp.inputs.sine(1e-3, 4.0)
    t, X, table, P, opts = _raw(paper, "RK45", rep=rep, t_eval=np.linspace(0, 0.5, 41), inputs=inp)
    assert worst(table, _definition(paper, t, X, P, opts, rep=rep)) < 1e-11


def test_loop_reductions_with_a_real_circuit(excavator):
    # Pump supply, relief, leakage, friction and a first-order spool: the supply row and the
    # supply energy come from the circuit's own states and flows.
    robot = excavator.with_fluid(pump_flow=2e-4, supply_volume=2e-3, relief_pressure=2.2e7)
    effects = {"internal_leakage": 1e-12, "coulomb_friction": 30.0, "static_friction": 45.0,
               "spool_time_constant": 5e-3}
    robot = robot.with_design({"cylinders": [{"name": n, **effects} for n in robot.cylinder_names]})
    inp = hp.inputs.sine(2e-3, 2.0)
    t, X, table, P, opts = _raw(robot, "ROS23", t_eval=np.linspace(0, 0.3, 61), inputs=inp, duration=0.3)
    assert worst(table, _definition(robot, t, X, P, opts)) < 1e-11
    s = Summary(robot, table, t)
    assert s.supply_energy > 0 and np.all(s.peak_flow > 0)


def test_both_engines_give_the_same_summary(paper):
    # One fixed RK4 grid, every step an output sample: the compiled loop's reductions against the
    # reference engine's samples reduced in numpy.
    inp = hp.inputs.sine(1e-3, 2.0)
    kw = dict(method="RK4", dt=2e-4, t_eval=np.linspace(0, 0.2, 1001))
    comp = hp.simulate(paper, paper.rest_state(), 0.2, inp, engine="compiled", **kw)
    ref = hp.simulate(paper, paper.rest_state(), 0.2, inp, engine="reference", **kw)
    assert worst(comp.summary.table, ref.summary.table, values_only=True) < 1e-9


def test_summary_scalars_by_hand(paper):
    inp = hp.inputs.sine(2e-3, 3.0)
    tr = hp.simulate(paper, paper.rest_state(), 0.5, inp, engine="compiled", method="RK45", rtol=1e-8,
                     t_eval=np.linspace(0, 0.5, 251))
    s = tr.summary
    assert s.peak_pressure == pytest.approx(max(tr.p_cap.max(), tr.p_head.max()), rel=1e-14)
    assert s.min_pressure == pytest.approx(min(tr.p_cap.min(), tr.p_head.min()), rel=1e-14)
    np.testing.assert_allclose(s.stroke_margin, 1 - np.abs(tr.x).max(axis=0) / (0.5 * paper.params.stroke), rtol=1e-13)
    np.testing.assert_allclose(s.peak_force, np.abs(tr.force).max(axis=0), rtol=1e-13)
    np.testing.assert_allclose(s.peak_flow, np.maximum(np.abs(tr.flow_cap), np.abs(tr.flow_head)).max(axis=0),
                               rtol=1e-13)
    # The energy drawn from the ideal supply: ∫ p_s Σ Q_supply dt with the critical-centre valve's
    # supply edge (the cap edge while the spool is open to the cap, else the head edge).
    q_s = np.where(tr.u > 0, tr.flow_cap, -tr.flow_head)
    assert s.supply_energy == pytest.approx(np.trapezoid(paper.fluid.supply_pressure * q_s.sum(axis=1), tr.t),
                                            rel=1e-10)
    from hydropin.design.objectives import peak
    assert s.peak_ee_force == pytest.approx(peak(tr.t, np.linalg.norm(tr.ee_force, axis=1)), rel=1e-12)
    d = s.as_dict()      # every scalar, as plain numbers (for JSON)
    assert list(d) == ["peak_pressure", "min_pressure", "stroke_margin", "peak_force", "peak_flow", "supply_energy",
                       "peak_ee_force"]
    assert d["peak_pressure"] == s.peak_pressure and d["stroke_margin"] == s.stroke_margin.tolist()


# --------------------------------------------------------------------------- validity filter
def _causes_both_ways(robot, traj):
    found = [f.cause for f in find_problems(robot, traj.t, traj.q, traj.x, traj.p_cap, traj.p_head,
                                            p_supply=traj.p_supply)]
    return summary_causes(robot, summarize(robot, traj, "check")), found


def test_the_fast_filter_finds_exactly_what_the_samples_show(paper):
    rest = paper.rest_state()
    swung = paper.state(rest.q, [2.0, 0.0], rest.p_cap, rest.p_head)   # cavitation + overpressure
    cases = [hp.simulate(paper, rest, 0.3, hp.inputs.sine(1e-3, 1.0), engine="compiled", warn=False),
             hp.simulate(paper, swung, 0.05, engine="compiled", warn=False)]
    for traj in cases:
        fast, slow = _causes_both_ways(paper, traj)
        assert fast == slow
    assert _causes_both_ways(paper, cases[1])[1] == ["cavitation", "overpressure"]
    # A pump too small for a valve ~600x the paper's, with a relief valve: the supply sags.
    big = paper.with_fluid(valve_regularization=1e5, pump_flow=2e-5, supply_volume=1e-4, relief_pressure=7.5e6)
    for i in range(big.m):
        big = big.replace_cylinder(i, flow_coefficient=1e-4, spool_limit=1e-3)
    inp = hp.inputs.piecewise_constant([0.0, 0.1], [[1e-3, 1e-3], [0.0, 0.0]])
    sag = hp.simulate(big, big.rest_state(), 0.4, inp, engine="compiled", t_eval=np.linspace(0, 0.4, 401),
                      warn=False)
    fast, slow = _causes_both_ways(big, sag)
    assert fast == slow and "supply_sag" in slow
    # the same samples against a relief valve set so low that the chambers pass 1.5 x its pressure (a relief
    # below the supply pressure is refused: supply and relief both lowered)
    low = big.with_fluid(supply_pressure=2e6, relief_pressure=2e6)
    fast, slow = _causes_both_ways(low, dataclasses.replace(sag))
    assert fast == slow and "overpressure" in slow
    # Moved samples (as in test_validity): past a joint limit, on an end stop, through a dead point.
    normal = cases[0]
    n = len(normal)
    for change in ({"q": np.column_stack([normal.q[:, 0], np.full(n, np.pi + 0.1)])},
                   {"x": normal.x + np.array([0.0, 0.5 * paper.params.stroke[1]])},
                   {"q": np.column_stack([np.linspace(-3.0, 3.0, n), normal.q[:, 1]])}):
        moved = dataclasses.replace(normal, **change)
        moved._moment_arms = None      # recompute the moment arms at the moved postures
        fast, slow = _causes_both_ways(paper, moved)
        assert fast == slow and slow, change.keys()


def test_compiled_run_warns_through_the_filter(paper):
    rest = paper.rest_state()
    swung = paper.state(rest.q, [2.0, 0.0], rest.p_cap, rest.p_head)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        tr = hp.simulate(paper, swung, 0.05, engine="compiled")
    msgs = [str(w.message) for w in caught if issubclass(w.category, hp.HydropinWarning)]
    assert len(msgs) == 2 and "vapour pressure" in msgs[0] and "supply pressure" in msgs[1]
    assert "x" in tr.derived.values and not tr.materialised   # the messages needed samples: those arrays only
    quiet = hp.simulate(paper, rest, 0.2, hp.inputs.sine(1e-3, 1.0), engine="compiled")
    assert not quiet.materialised   # nothing to say: no derived array was computed


# --------------------------------------------------------------------------- lazy trajectories
def test_lazy_trajectory_equals_the_eager_one(paper, tmp_path):
    inp = hp.inputs.sine(1e-3, 2.0)
    tr = hp.simulate(paper, paper.rest_state(), 0.2, inp, engine="compiled", method="RK45", rtol=1e-8)
    assert isinstance(tr, LazyTrajectory) and not tr.materialised
    assert tr.stats["call_time"] >= tr.stats["wall_time"] > 0
    eager = hp.simulate(paper, paper.rest_state(), 0.2, inp, engine="compiled", method="RK45", rtol=1e-8)
    _ = eager.p_cap
    for f in dataclasses.fields(hp.Trajectory):
        a, b = getattr(tr, f.name), getattr(eager, f.name)
        if isinstance(a, np.ndarray):
            np.testing.assert_array_equal(a, b, err_msg=f.name)
    assert tr.materialised and tr.robot_name == "paper_2dof"
    # pickling, saving and replace see a complete trajectory
    lazy = hp.simulate(paper, paper.rest_state(), 0.2, inp, engine="compiled", method="RK45", rtol=1e-8)
    back = pickle.loads(pickle.dumps(lazy))
    np.testing.assert_array_equal(back.energy, eager.energy)
    loaded = hp.Trajectory.load(lazy.save(tmp_path / "lazy.npz"))
    np.testing.assert_array_equal(loaded.force, eager.force)
    copy = dataclasses.replace(hp.simulate(paper, paper.rest_state(), 0.2, inp, engine="compiled"))
    assert copy.p_head.shape == (len(copy), paper.m)


def test_memoised_setup_follows_the_state_and_input(paper):
    # The checked initial vector and the input's encoding are reused per design, keyed on their numbers.
    rest = paper.rest_state()
    a = hp.simulate(paper, rest, 0.05, engine="compiled", method="RK4", dt=1e-4)
    other = paper.state(rest.q + np.array([0.05, 0.0]))
    b = hp.simulate(paper, other, 0.05, engine="compiled", method="RK4", dt=1e-4)
    assert not np.allclose(a.q[0], b.q[0])
    np.testing.assert_allclose(b.q[0], other.q, rtol=0, atol=0)
    inp = hp.inputs.sine(1e-3, 5.0)
    c = hp.simulate(paper, rest, 0.05, inp, engine="compiled", method="RK4", dt=1e-4)
    d = hp.simulate(paper, rest, 0.05, hp.inputs.sine(2e-3, 5.0), engine="compiled", method="RK4", dt=1e-4)
    np.testing.assert_allclose(d.u, 2 * c.u, rtol=1e-14)   # other numbers: a new encoding
    amp = np.array([1e-3, 1e-3])
    by_array = hp.inputs.sine(amp, 5.0)
    e = hp.simulate(paper, rest, 0.05, by_array, engine="compiled", method="RK4", dt=1e-4)
    amp[:] = 2e-3                            # the caller's array changed in place: a new encoding too
    f = hp.simulate(paper, rest, 0.05, by_array, engine="compiled", method="RK4", dt=1e-4)
    np.testing.assert_allclose(e.u, c.u, rtol=1e-14)
    np.testing.assert_allclose(f.u, 2 * c.u, rtol=1e-14)
    # inputs built afresh with new numbers, also when CPython hands a new number the id of one freed
    # before (its float free list does, in this very loop): every encoding and binding has its own numbers
    for k in range(1, 30):
        fresh = hp.inputs.sine(float(k) * 1e-4, 5.0)
        assert fresh.encoded(paper.m)[2][0] == float(k) * 1e-4
        assert fresh.check(paper.m)._columns("amplitude")[0][0] == float(k) * 1e-4
        assert fresh.m == 1 and not fresh.is_bound                  # binding returned a copy
        buffer = np.array([float(k) * 1e-4, 0.0])
        in_place = hp.inputs.sine(buffer, 5.0)
        bound = in_place.check(paper.m)
        buffer[0] = 1.0                                             # the bound copy keeps its own numbers
        assert bound._columns("amplitude")[0][0] == float(k) * 1e-4 and in_place.encoded(paper.m)[2][0] == 1.0
    with pytest.raises(hp.errors.StateError):   # a hand-made State is still checked (off its stroke)
        hp.simulate(paper, hp.State(rest.q + 9.0, rest.v, rest.p_cap, rest.p_head), 0.05, engine="compiled")
    # A State the design made is checked like any other: changed in place, it is refused.
    made = paper.rest_state()
    hp.simulate(paper, made, 0.05, engine="compiled")
    made.p_cap[0] = 1e9                           # changed in place: above the supply pressure
    with pytest.raises(hp.errors.StateError, match="p_cap"):
        hp.simulate(paper, made, 0.05, engine="compiled")


# --------------------------------------------------------------------------- batches
def test_batch_summaries_equal_the_trajectories(paper):
    designs = [{"all": {"cap_area": a}} for a in np.linspace(0.8, 1.2, 4) * paper.cylinders[0].cap_area]
    inp = hp.inputs.sine(1e-3, 3.0)
    kw = dict(duration=0.4, inputs=inp, method="RK45", rtol=1e-8, t_eval=np.linspace(0, 0.4, 81))
    full = simulate_batch(paper, designs, **kw)
    red = simulate_batch(paper, designs, keep="summary", **kw)
    assert red.states.shape == (4, 0, paper.nx) and full.states.shape == (4, 81, paper.nx)
    for b in range(4):
        ref = summarize(full.robots[b], full.trajectory(b))
        got = red.summaries[b]
        assert got.level == "full"
        assert worst(got.table, ref.table, values_only=True) < 1e-10
        assert got.peak_ee_force == pytest.approx(ref.peak_ee_force, rel=1e-10)
    np.testing.assert_allclose(red.summary("peak_pressure"), [s.peak_pressure for s in red.summaries])
    assert red.summary("stroke_margin").shape == (4, paper.m)
    with pytest.raises(hp.errors.OptionError, match="unknown summary scalar 'peak_presure'.*peak_pressure"):
        red.summary("peak_presure")
    with pytest.raises(KeyError, match="keep='summary'"):      # a check-level summary has no forces
        full.summary("peak_force")
    with pytest.raises(hp.errors.OptionError, match="keep"):
        simulate_batch(paper, designs, keep="everything", **kw)


def test_batch_warnings_are_the_same_without_states(paper):
    rest = paper.rest_state()
    swung = paper.state(rest.q, [2.0, 0.0], rest.p_cap, rest.p_head)
    x0 = [rest, swung, swung]

    def run(keep):
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            simulate_batch(paper, [{}, {}, {}], x0, duration=0.05, keep=keep)
        return [str(w.message) for w in caught if issubclass(w.category, hp.HydropinWarning)]

    with_states, without = run("states"), run("summary")
    assert len(with_states) == 2 and with_states == without


def test_e3_from_the_loop_equals_e3_from_the_samples(paper, rng):
    from hydropin.design import DesignProblem, planar_arm_space
    from hydropin.design.objectives import Objective, endpoint_force

    space = planar_arm_space(paper)
    fast = DesignProblem(paper, space, ("e1", "e2", "e3"), "I", engine="compiled")
    slow = DesignProblem(paper, space, ("e1", "e2", Objective("e3", endpoint_force)), "I", engine="compiled")
    assert fast.summary_only and not slow.summary_only
    lo, hi = np.asarray(space.lower), np.asarray(space.upper)
    X = lo + (hi - lo) * rng.random((6, lo.size))
    for a, b in zip(fast.evaluate_batch(X), slow.evaluate_batch(X)):
        assert a.status == b.status
        if a.feasible:
            assert a.values["e3"] == pytest.approx(b.values["e3"], rel=1e-12)


def _moment_arms_by_hand(robot, h: float = 1e-6) -> np.ndarray:
    """G = dl/dq (m, nv) at q_nominal by central differences of pin-to-pin distances computed with
    Pinocchio's forward kinematics alone (no hydropin kinematics involved)."""
    import pinocchio as pin

    data = robot.model.createData()

    def world(j, p):
        return np.asarray(data.oMi[j].act(np.asarray(p, float))) if j else np.asarray(p, float)

    def lengths(q):
        pin.forwardKinematics(robot.model, data, q)
        return np.array([np.linalg.norm(world(c.rod_joint, c.rod_point_joint) - world(c.base_joint, c.base_point_joint))
                         for c in robot.cylinders])

    q0 = robot.q_nominal
    return np.column_stack([(lengths(q0 + h * e) - lengths(q0 - h * e)) / (2 * h) for e in np.eye(robot.nv)])


def test_margin_objectives_by_hand(paper):

    from hydropin.design import DesignProblem, planar_arm_space
    from hydropin.design.objectives import MOMENT_ARM, STROKE_MARGIN

    # moment_arm: the rows of G = dl/dq from Pinocchio's forward kinematics alone
    G = _moment_arms_by_hand(paper)
    assert MOMENT_ARM(paper) == pytest.approx(np.linalg.norm(G, axis=1).min(), rel=1e-8)
    # stroke_margin: the loop's summary, the samples, and 1 - max|x|/(L/2) of a reference-engine run agree
    space = planar_arm_space(paper)
    fast = DesignProblem(paper, space, ("stroke_margin", "moment_arm"), normalize=False, engine="compiled")
    assert fast.summary_only
    value = fast.evaluate(space.nominal(paper)).values["stroke_margin"]
    step = fast.step
    # a tight reference run (the problem's default step response is method "auto" at 1e-7 rad)
    ref = hp.simulate(paper, paper.rest_state(), step.duration, hp.inputs.step(step.amplitude), method="RK45",
                      rtol=1e-10, t_eval=step.t_eval())
    by_hand = float(np.min(1.0 - np.abs(ref.x).max(axis=0) / (0.5 * paper.params.stroke)))
    assert 0.0 < value < 1.0 and value == pytest.approx(by_hand, rel=1e-6)
    assert STROKE_MARGIN(paper, ref) == pytest.approx(by_hand, rel=1e-15)


def capacity_by_bisection(robot, G, g, Je, plane, upper: float, n: int = 720) -> float:
    """The smallest endpoint force the cylinders hold over n directions of ``plane`` (3, 2), each found by
    bisection on Gᵀ f = g + J_eᵀ F with every f inside [p_t A+ − p_s A−, p_s A+ − p_t A−]."""
    fl, p = robot.fluid, robot.params
    f_hi = fl.supply_pressure * p.cap_area - fl.tank_pressure * p.head_area
    f_lo = fl.tank_pressure * p.cap_area - fl.supply_pressure * p.head_area

    def holds(F):
        f = np.linalg.solve(G.T, g + Je.T @ F)
        return bool(np.all((f >= f_lo) & (f <= f_hi)))

    best = np.inf
    for th in np.linspace(0, 2 * np.pi, n, endpoint=False):
        d = plane @ np.array([np.cos(th), np.sin(th)])
        lo, hi = 0.0, upper
        for _ in range(60):
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if holds(mid * d) else (lo, mid)
        best = min(best, lo)
    return best


def test_force_capacity_against_a_direction_sweep(paper):
    """The analytic capacity equals the smallest force held over 720 in-plane directions, found by
    bisection from Pinocchio's gravity and frame Jacobian and finite-difference moment arms."""
    import pinocchio as pin

    from hydropin.design.objectives import FORCE_CAPACITY

    model, q0 = paper.model, paper.q_nominal
    data = model.createData()
    G = _moment_arms_by_hand(paper)
    g = pin.computeGeneralizedGravity(model, data, q0)
    Je = pin.computeFrameJacobian(model, data, q0, paper.end_effector_id, pin.LOCAL_WORLD_ALIGNED)[:3]
    plane = np.array([[1.0, 0.0], [0.0, 0.0], [0.0, 1.0]])          # the arm's plane is x-z
    best = capacity_by_bisection(paper, G, g, Je, plane, 1e5)
    value = FORCE_CAPACITY(paper)
    assert value > 0 and value == pytest.approx(best, rel=2e-5)
    assert best >= value * (1 - 1e-9)               # no direction holds less than the capacity


def test_the_loops_verdict_is_the_fast_filter_on_any_table(paper, excavator):
    """``hp_causes`` in the compiled loop (:attr:`Stats.causes`) gives exactly the causes
    :func:`summary_causes` gives: on random summary tables with entries on, just inside and just outside
    every threshold, zeros, ties and sign changes of the moment arms, with and without a relief valve; and
    on the runs of the filter test through the engine."""
    import ctypes

    from hydropin.engines.compiled.engine import get_kernel
    from hydropin.results.validity import CAUSES, causes_of, check_plan, check_vector

    relief = paper.with_fluid(pump_flow=2e-5, supply_volume=1e-4, relief_pressure=2.5e7)
    rng = np.random.default_rng(7)
    for robot in (paper, relief, excavator):
        f = get_kernel(robot, make_representation(robot, "pressure")).impl._lib.hp_causes
        f.restype, f.argtypes = ctypes.c_long, [ctypes.c_void_p, ctypes.c_void_p]
        plan, vec = check_plan(robot), check_vector(robot)
        W = sum(k for _, k in watch_layout(robot, "check"))
        lo, hi, p0, s0, g0 = plan["lo"], plan["hi"], *plan["rows"]
        possible = {CAUSES[c] for c, e in zip(plan["cause_lo"], lo) if np.isfinite(e)}
        possible |= {CAUSES[c] for c, e in zip(plan["cause_hi"], hi) if np.isfinite(e)}
        possible |= {"dead_point"} | (set() if plan["relief"] else {"overpressure"})
        seen = set()
        for trial in range(3000):
            tab = rng.normal(size=(W, len(WATCH_STATS))) * 0.01
            tab[:, 2] = np.minimum(tab[:, 2], tab[:, 3])
            for r in range(lo.size):   # each bounded row: somewhere around its thresholds
                for col, edge in ((2, lo[r]), (3, hi[r])):
                    if np.isfinite(edge) and rng.random() < 0.5:
                        tab[r, col] = rng.choice([edge, np.nextafter(edge, -np.inf), np.nextafter(edge, np.inf),
                                                  edge * (1 + 0.1 * rng.normal())])
            tab[s0, 3] = 1e7 * rng.random()
            near = 1.5 * tab[s0, 3] * (1 + 1e-3 * rng.normal(size=s0 - p0))   # about the overpressure line
            tab[p0:s0, 3] = np.where(rng.random(s0 - p0) < 0.3, near, tab[p0:s0, 3])
            g = tab[g0:]
            g[rng.random(g.shape[0]) < 0.3, 0] = 0.0   # zero first-sample arms, and ties of |G|
            g[rng.random(g.shape[0]) < 0.2, 0] = -g[0, 0]
            got = causes_of(f(vec.ctypes.data, tab.ctypes.data))
            want = summary_causes(robot, tab, plan)
            assert got == want, (robot.name, trial, got, want)
            seen.update(want)
        assert seen == possible, (robot.name, seen, possible)
    # runs: the verdict the loop wrote equals the filter on the summary the loop wrote
    eng = get_engine("compiled")
    rest = paper.rest_state()
    swung = paper.state(rest.q, [2.0, 0.0], rest.p_cap, rest.p_head)
    for x0, inputs in ((rest, hp.inputs.sine(1e-3, 1.0)), (swung, None)):
        r = make_representation(paper, "pressure")
        opts, _ = prepare_run(paper, eng, r, duration=0.05, method="RK45", rtol=1e-7, atol=None, t_eval=None,
                              dt=None, max_step=np.inf, first_step=None, max_steps=None, inputs=inputs,
                              external_force=None, external_force_frame=None, max_wall_time=np.inf)
        opts = dataclasses.replace(opts, watch="check", check=check_vector(paper))
        run = eng.run(paper, r, initial_vector(paper, x0, r)[None], pack_params(paper)[None], opts)
        assert run.stats[0].causes >= 0
        assert causes_of(run.stats[0].causes) == summary_causes(paper, run.summary[0])
    assert causes_of(run.stats[0].causes) == ["cavitation", "overpressure"]
