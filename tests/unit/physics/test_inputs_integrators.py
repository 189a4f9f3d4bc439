"""Valve inputs and integrators: input values, fixed-step RK4/ABM4 (order 4, RHS counts, Hermite
output) and the scipy methods against a tight reference."""

from __future__ import annotations

import numpy as np
import pytest

import hydropin as hp
from hydropin.engines.integrators import hermite
from hydropin.physics.inputs import as_input, from_csv, parse_spec

SCALE_P = 7.0e6  # ps of the paper robots: error scale of hydraulic entries [Pa]


# ---------------------------------------------------------------- inputs
def test_sine_values(rng):
    inp = hp.inputs.sine([1e-3, 2e-3], [300.0, 1.0], phase=[0.0, 0.5], offset=[0.0, 1e-4]).check(2)
    for t in rng.uniform(0, 1, 5):
        want = np.array([1e-3 * np.sin(2 * np.pi * 300 * t), 1e-4 + 2e-3 * np.sin(2 * np.pi * t + 0.5)])
        np.testing.assert_allclose(inp(t, None), want, rtol=1e-13, atol=1e-19)
    assert inp.kind == "sine" and inp.params["frequency"] == [300.0, 1.0]
    shared = hp.inputs.sine(1e-3, 300.0)
    assert shared(1.0 / 1200).shape == (1,) and shared(1.0 / 1200)[0] == pytest.approx(1e-3, rel=1e-12)


def test_step_and_zero():
    s = hp.inputs.step([1e-3, -2e-3], t0=0.01).check(2)
    np.testing.assert_array_equal(s(0.0099), [0.0, 0.0])
    np.testing.assert_array_equal(s(0.01), [1e-3, -2e-3])
    z = as_input(None, 3)
    np.testing.assert_array_equal(z(0.5, None), np.zeros(3))
    assert z.kind == "zero"
    c = as_input(5e-4, 2)  # a constant is a step at t = 0
    assert c.kind == "step"
    np.testing.assert_array_equal(np.broadcast_to(c(0.0), (2,)), [5e-4, 5e-4])


def test_sampled_linear_and_hold():
    t = np.array([0.0, 0.1, 0.3])
    u = np.array([[0.0, 1e-3], [1e-3, 0.0], [-1e-3, 1e-3]])
    lin = hp.inputs.sampled(t, u).check(2)
    np.testing.assert_allclose(lin(0.05), [5e-4, 5e-4], rtol=1e-13)
    np.testing.assert_allclose(lin(0.2), [0.0, 5e-4], rtol=1e-13, atol=1e-19)
    np.testing.assert_allclose(lin(-1.0), u[0])
    np.testing.assert_allclose(lin(9.0), u[-1])
    hold = hp.inputs.piecewise_constant(t, u).check(2)
    np.testing.assert_array_equal(hold(0.0999), u[0])
    np.testing.assert_array_equal(hold(0.1), u[1])
    np.testing.assert_array_equal(hold(5.0), u[2])
    assert lin.kind == "sampled" and hold.kind == "piecewise_constant"


def test_csv_and_cli_specs(tmp_path):
    path = tmp_path / "u.csv"
    path.write_text("# spool input\nt,u1,u2\n0.0,0.0,0.0\n0.1,1e-3,-1e-3\n")
    inp = from_csv(path)
    np.testing.assert_allclose(inp(0.05), [5e-4, -5e-4], rtol=1e-13)
    s = parse_spec("sine:0.001,300")
    assert s.kind == "sine" and s.params["amplitude"] == 0.001 and s.params["frequency"] == 300.0
    st = parse_spec("step:0.002,0.5")
    assert st.kind == "step" and st(0.4)[0] == 0.0 and st(0.5)[0] == 0.002
    assert parse_spec("zero").kind == "zero"
    np.testing.assert_allclose(parse_spec(str(path))(0.1), [1e-3, -1e-3])


def test_callable_inputs_equal_input_objects(paper):
    """u(t) and u(t, x) callables drive the same motion as the equivalent Sine object."""
    x0 = paper.rest_state()
    kw = dict(method="RK4", dt=1e-4, engine="reference")   # the engine that runs Python callables
    a = hp.simulate(paper, x0, 2e-3, hp.inputs.sine(1e-3, 300.0), **kw)
    b = hp.simulate(paper, x0, 2e-3, lambda t: 1e-3 * np.sin(2 * np.pi * 300.0 * t), **kw)
    seen = []

    def feedback(t, x):
        seen.append(np.shape(x))
        return np.full(2, 1e-3 * np.sin(2 * np.pi * 300.0 * t))

    c = hp.simulate(paper, x0, 2e-3, feedback, representation="casimir", **kw)
    np.testing.assert_allclose(b.states, a.states, rtol=0, atol=1e-9)
    np.testing.assert_allclose(c.q, a.q, rtol=0, atol=1e-12)
    assert set(seen) == {(paper.nx,)}
    np.testing.assert_allclose(b.u, a.u, atol=1e-18)


# ---------------------------------------------------------------- fixed-step integrators
SMOOTH = dict(amplitude=1e-4, frequency=50.0, offset=2e-4)  # u > 0 throughout: the RHS is smooth


@pytest.fixture(scope="module")
def smooth_reference():
    robot = hp.load_robot("paper_2dof")
    x0 = robot.rest_state(balance=False)
    T = 0.02
    ref = hp.simulate(robot, x0, T, hp.inputs.sine(**SMOOTH), method="DOP853", rtol=1e-13, t_eval=[T],
                      engine="reference")
    # smooth means: no zero crossing of u and no pressure reaching ps or pt (√ stays away from 0)
    return robot, x0, T, ref


@pytest.mark.parametrize("method", ["RK4", "ABM4"])
def test_fixed_step_convergence_order(method, smooth_reference):
    """Log-log slope of the end-point error against the step size is 4 (classical RK4 and ABM4 PECE)."""
    robot, x0, T, ref = smooth_reference
    scale = np.concatenate([np.ones(robot.nq + robot.nv), np.full(2 * robot.m, SCALE_P)])
    dts = np.array([2e-4, 1e-4, 5e-5, 2.5e-5])
    errs = []
    for dt in dts:
        tr = hp.simulate(robot, x0, T, hp.inputs.sine(**SMOOTH), method=method, dt=dt, engine="reference")
        assert tr.t[-1] == pytest.approx(T, rel=1e-14)
        assert np.all(tr.p_cap < SCALE_P) and np.all(tr.p_head > 0)
        errs.append(np.max(np.abs(tr.states[-1] - ref.states[-1]) / scale))
    errs = np.array(errs)
    # errors (≥ 1e-11) stay far above the reference's own error (~1e-13)
    assert errs[-1] > 30 * 1e-13
    slope = np.polyfit(np.log(dts), np.log(errs), 1)[0]
    assert 3.7 <= slope <= 4.3, (slope, errs)
    # and each halving gains about 2⁴ = 16
    assert np.all((errs[:-1] / errs[1:] > 11) & (errs[:-1] / errs[1:] < 23)), errs[:-1] / errs[1:]


def test_rhs_counts_and_grid(paper):
    """RK4: 4 RHS per step (+1 at t0); ABM4: RK4 start for 3 steps then 2 per step (PECE)."""
    x0 = paper.rest_state()
    n = 50
    rk = hp.simulate(paper, x0, 5e-3, None, method="RK4", dt=1e-4, engine="reference")
    abm = hp.simulate(paper, x0, 5e-3, None, method="ABM4", dt=1e-4, engine="reference")
    assert rk.stats["steps"] == abm.stats["steps"] == n
    assert rk.stats["rhs_count"] == 1 + 4 * n
    assert abm.stats["rhs_count"] == 1 + 4 * 3 + 2 * (n - 3)
    np.testing.assert_allclose(rk.t, np.linspace(0, 5e-3, n + 1), rtol=1e-15, atol=1e-20)
    # the grid is adjusted so it ends exactly at duration
    odd = hp.simulate(paper, x0, 1e-3, None, method="RK4", dt=3e-4, engine="reference")
    assert odd.stats["steps"] == 4 and odd.t[-1] == pytest.approx(1e-3, rel=1e-15)


def test_fixed_step_t_eval_uses_hermite_output(paper):
    x0 = paper.rest_state(balance=False)
    grid = hp.simulate(paper, x0, 4e-3, hp.inputs.sine(**SMOOTH), method="RK4", dt=1e-5, engine="reference")
    te = np.linspace(0, 4e-3, 17)
    out = hp.simulate(paper, x0, 4e-3, hp.inputs.sine(**SMOOTH), method="RK4", dt=1e-5, t_eval=te,
                      engine="reference")
    np.testing.assert_array_equal(out.t, te)
    # t_eval on grid points returns the grid states (to rounding of the grid times)
    idx = np.rint(te / 1e-5).astype(int)
    np.testing.assert_allclose(out.states, grid.states[idx], rtol=0, atol=1e-9)
    # off the grid: cubic Hermite of states and derivatives, exact for cubics
    tg = np.linspace(0, 1, 5)
    poly = lambda t: np.stack([t ** 3 - 2 * t, 0.5 * t ** 2 + 1], axis=-1)  # noqa: E731
    dpoly = lambda t: np.stack([3 * t ** 2 - 2, t], axis=-1)  # noqa: E731
    ts = np.linspace(0, 1, 23)
    np.testing.assert_allclose(hermite(tg, poly(tg), dpoly(tg), ts), poly(ts), rtol=1e-13, atol=1e-14)


@pytest.mark.parametrize("method", ["RK45", "RK23", "DOP853", "Radau", "BDF", "LSODA"])
def test_scipy_methods_agree_with_a_tight_reference(method, paper):
    """Every solve_ivp method at rtol 1e-8 lands within ~1e-6 (relative to scale) of DOP853 at 1e-13."""
    x0 = paper.rest_state()
    T = 3e-3
    inp = hp.inputs.sine(1e-3, 300.0)
    ref = hp.simulate(paper, x0, T, inp, method="DOP853", rtol=1e-13, t_eval=[T], engine="reference")
    tr = hp.simulate(paper, x0, T, inp, method=method, rtol=1e-8, t_eval=[0.0, T], engine="reference")
    scale = np.concatenate([np.ones(4), np.full(4, SCALE_P)])
    err = np.max(np.abs(tr.states[-1] - ref.states[-1]) / scale)
    assert err <= 1e-6, err
    assert tr.stats["method"] == method and tr.stats["steps"] > 0
    np.testing.assert_allclose(tr.states[0], x0.vector(paper), rtol=0, atol=1e-9)


def test_default_atol_is_matched_per_component(paper):
    from hydropin.simulation.simulate import default_atol

    for rep in ("pressure", "casimir", "reduced"):
        np.testing.assert_allclose(default_atol(paper, rep, 1e-8), 1e-8 * np.array([1, 1, 1, 1] + [SCALE_P] * 4))
