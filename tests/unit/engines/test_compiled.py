"""The compiled engine against the reference engine: RHS, fixed-step trajectories, inputs, errors.

The reference engine (numpy + pin.aba) is the ground truth; the compiled engine (casadi-generated
C + C time loop) must reproduce it state by state:
- RHS at random states: <= 1e-10 relative (per block: q̇, v̇, ḣ1, ḣ2), every robot, every form;
- fixed-step RK4/ABM4 trajectories: <= 1e-9 relative;
- the compiled RK45 is a transcription of scipy's: fed with the same RHS it takes the same steps.
"""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("casadi")

from conftest import ALL_ROBOTS, HAVE_ERD, REPRESENTATIONS, random_posture, robot_by_name

import hydropin as hp
from hydropin.engines.compiled import engine as ce
from hydropin.engines.compiled.codegen import find_compiler
from hydropin.engines.compiled.rhs import pack_params
from hydropin.engines.reference import ReferenceRHS
from hydropin.errors import SimulationError
from hydropin.simulation.simulate import default_atol, initial_vector, simulate_compiled

needs_cc = pytest.mark.skipif(find_compiler() is None, reason="no C compiler")

PANDA_SIDECAR = """
[hydraulics]
version = 1
urdf = "example-robot-data:panda_description/urdf/panda.urdf"
bulk_modulus = 1.5e9
supply_pressure = 16.0e6
joint_damping = 30.0
end_effector = "panda_hand_tcp"

[hydraulics.nominal]
panda_joint2 = 0.3
panda_joint4 = -1.5

[[hydraulics.cylinder]]
name = "shoulder"
cap_area = 2.0e-4
head_area = 1.2e-4
stroke = 0.08
cap_dead_volume = 2.0e-6
head_dead_volume = 2.0e-6
flow_coefficient = 2.0e-5
base = { link = "panda_link1", xyz = [0.12, 0.0, -0.05] }
rod_end = { link = "panda_link2", xyz = [0.0, -0.15, 0.06] }

[[hydraulics.cylinder]]
name = "elbow"
cap_area = 2.0e-4
head_area = 1.2e-4
stroke = 0.08
cap_dead_volume = 2.0e-6
head_dead_volume = 2.0e-6
flow_coefficient = 2.0e-5
viscous_friction = 50.0
base = { link = "panda_link2", xyz = [0.06, -0.1, 0.0] }
rod_end = { link = "panda_link4", xyz = [-0.05, 0.1, 0.0] }
"""


@pytest.fixture(scope="session")
def panda(tmp_path_factory):
    if not HAVE_ERD:
        pytest.skip("example-robot-data not installed")
    path = tmp_path_factory.mktemp("panda") / "panda.hydro.toml"
    path.write_text(PANDA_SIDECAR)
    # the plain liquid, as robot_by_name's: the engines are compared in every representation, reduced included
    return hp.load_robot(path).with_fluid(vapour_pressure=None)


def _robot(name, panda=None):
    return panda if name == "panda" else robot_by_name(name)


def _random_state(robot, rep, rng):
    """A state vector of ``rep`` near rest with random posture, velocity and pressures."""
    q = random_posture(robot, rng)
    rest = robot.rest_state(q, strict=False)
    ps = robot.fluid.supply_pressure
    pc = np.clip(rest.p_cap + 0.2 * ps * rng.standard_normal(robot.m), 0.05 * ps, 0.95 * ps)
    ph = np.clip(rest.p_head + 0.2 * ps * rng.standard_normal(robot.m), 0.05 * ps, 0.95 * ps)
    st = robot.state(q, 0.5 * rng.standard_normal(robot.nv), pc, ph)
    return st.vector(robot, rep)


def _block_rel_err(robot, d, d_ref):
    """Largest relative error over the blocks (q̇, v̇, ḣ1, ḣ2), each relative to its own max."""
    n1, n2, m = robot.nq, robot.nq + robot.nv, robot.m
    worst = 0.0
    for sl in (slice(0, n1), slice(n1, n2), slice(n2, n2 + m), slice(n2 + m, n2 + 2 * m)):
        scale = max(np.max(np.abs(d_ref[sl])), 1e-300)
        worst = max(worst, np.max(np.abs(d[sl] - d_ref[sl])) / scale)
    return worst


ROBOTS_AND_PANDA = [*ALL_ROBOTS, pytest.param("panda", marks=pytest.mark.skipif(not HAVE_ERD, reason="no erd"))]


@needs_cc
@pytest.mark.parametrize("rep", REPRESENTATIONS)
@pytest.mark.parametrize("name", ROBOTS_AND_PANDA)
def test_compiled_rhs_matches_reference(name, rep, rng, panda):
    robot = _robot(name, panda)
    kernel = ce.get_kernel(robot, rep)
    P = pack_params(robot)
    for _ in range(5):
        x = _random_state(robot, rep, rng)
        u = 1e-3 * rng.uniform(-1.0, 1.0, robot.m)
        d_ref = ReferenceRHS(robot, rep, lambda t, _x, u=u: u)(0.0, x)
        d = kernel.impl.eval_rhs(x, u, P)
        assert _block_rel_err(robot, d, d_ref) <= 1e-10


@needs_cc
@pytest.mark.parametrize("rep", REPRESENTATIONS)
def test_rhs_with_design_changes_uses_one_binary(paper, rep, rng):
    """Attachment points, areas, valve, supply... are runtime parameters: no recompilation."""
    kernel = ce.get_kernel(paper, rep)
    variant = (paper.replace_cylinder(0, base_point=(0.0, 0.0, 0.12), cap_area=8e-4, flow_coefficient=2e-7)
               .replace_cylinder(1, rod_point=(0.25, 0.0, 0.0), head_dead_volume=3e-6, viscous_friction=200.0)
               .with_fluid(supply_pressure=9e6, tank_pressure=2e5))
    assert ce.get_kernel(variant, rep).impl is kernel.impl
    x = _random_state(variant, rep, rng)
    u = np.array([7e-4, -4e-4])
    d_ref = ReferenceRHS(variant, rep, lambda t, _x: u)(0.0, x)
    assert _block_rel_err(variant, kernel.impl.eval_rhs(x, u, pack_params(variant)), d_ref) <= 1e-10
    # and the parameters really matter: the nominal design's parameters give another derivative
    assert _block_rel_err(variant, kernel.impl.eval_rhs(x, u, pack_params(paper)), d_ref) > 1e-6


@needs_cc
@pytest.mark.parametrize("rep", ["pressure", "casimir"])
def test_pressure_dependent_bulk_modulus_and_regularised_valve(paper, rep, rng):
    robot = paper.with_fluid(bulk_modulus_slope=12.0, valve_regularization=2e5)
    kernel = ce.get_kernel(robot, rep)
    for _ in range(3):
        x = _random_state(robot, rep, rng)
        u = 1e-3 * rng.uniform(-1.0, 1.0, robot.m)
        d_ref = ReferenceRHS(robot, rep, lambda t, _x, u=u: u)(0.0, x)
        assert _block_rel_err(robot, kernel.impl.eval_rhs(x, u, pack_params(robot)), d_ref) <= 1e-10


@needs_cc
def test_external_force_at_end_effector(paper, rng):
    d = np.array([15.0, 0.0, -40.0])
    kernel = ce.get_kernel(paper, "casimir", with_external_force=True)
    x = _random_state(paper, "casimir", rng)
    u = np.array([3e-4, 5e-4])
    d_ref = ReferenceRHS(paper, "casimir", lambda t, _x: u, external_force=d)(0.0, x)
    got = kernel.impl.eval_rhs(x, u, pack_params(paper, external_force=d))
    assert _block_rel_err(paper, got, d_ref) <= 1e-10


def _rel_traj_err(X, X_ref):
    scale = np.maximum(np.max(np.abs(X_ref), axis=0), 1e-300)
    return float(np.max(np.abs(X - X_ref) / scale))


@needs_cc
@pytest.mark.parametrize("method", ["RK4", "ABM4"])
@pytest.mark.parametrize("rep", REPRESENTATIONS)
def test_fixed_step_trajectory_matches_reference(paper, rep, method):
    inp = hp.inputs.sine(1e-3, 300.0)
    kw = dict(duration=0.02, inputs=inp, representation=rep, method=method, dt=1e-5)
    ref = hp.simulate(paper, paper.rest_state(), t_eval=np.linspace(0, 0.02, 21), **kw)
    y0 = initial_vector(paper, paper.rest_state(), rep)
    t, X, stats = simulate_compiled(paper, y0, t_eval=np.linspace(0, 0.02, 21), raw=True, **kw)
    assert _rel_traj_err(X, ref.states) <= 1e-9
    assert stats["rhs_count"] == ref.stats["rhs_count"]


@needs_cc
@pytest.mark.parametrize("name",
                         ["excavator_3dof",
                          pytest.param("hyq", marks=pytest.mark.skipif(not HAVE_ERD, reason="no erd"))])
def test_fixed_step_trajectory_larger_robots(name):
    robot = robot_by_name(name)
    kw = dict(duration=0.005, inputs=hp.inputs.sine(5e-4, 20.0), representation="casimir", method="RK4", dt=1e-5)
    ref = hp.simulate(robot, robot.rest_state(strict=False), **kw)
    y0 = initial_vector(robot, robot.rest_state(strict=False), "casimir")
    t, X, _ = simulate_compiled(robot, y0, raw=True, **kw)
    np.testing.assert_allclose(t, ref.t, rtol=0, atol=1e-15)
    assert _rel_traj_err(X, ref.states) <= 1e-9


@needs_cc
@pytest.mark.parametrize("inp", [
    hp.inputs.step(np.array([8e-4, -5e-4]), t0=0.00123),
    hp.inputs.sampled([0.0, 0.004, 0.011, 0.02], [[0.0, 1e-3], [1e-3, 0.0], [-5e-4, 5e-4], [0.0, 0.0]]),
    hp.inputs.piecewise_constant([0.0, 0.00333, 0.0101], [[1e-3, -1e-3], [0.0, 5e-4], [-8e-4, 0.0]]),
    hp.inputs.sine([1e-3, 5e-4], [300.0, 120.0], phase=[0.0, 1.0], offset=[1e-4, 0.0]),
], ids=["step", "sampled", "piecewise", "sine-per-cylinder"])
def test_inputs_evaluated_in_the_compiled_loop(paper, inp):
    kw = dict(duration=0.02, inputs=inp, representation="pressure", method="RK4", dt=2e-5)
    te = np.linspace(0.0, 0.02, 41)
    ref = hp.simulate(paper, paper.rest_state(), t_eval=te, **kw)
    y0 = initial_vector(paper, paper.rest_state(), "pressure")
    _, X, _ = simulate_compiled(paper, y0, t_eval=te, raw=True, **kw)
    assert _rel_traj_err(X, ref.states) <= 1e-9


@needs_cc
@pytest.mark.parametrize("method", ["RK45", "RK23"])
def test_adaptive_methods_reproduce_scipy_steps(paper, method):
    """scipy's solver fed with the compiled RHS takes exactly the compiled loop's steps."""
    from scipy.integrate import solve_ivp

    rep, T = "casimir", 0.01
    inp = hp.inputs.sine(1e-3, 300.0)
    kernel = ce.get_kernel(paper, rep)
    P = pack_params(paper)
    y0 = initial_vector(paper, paper.rest_state(), rep)
    atol = default_atol(paper, rep, 1e-7)
    sol = solve_ivp(lambda t, y: kernel.impl.eval_rhs(y, np.broadcast_to(inp(t), (2,)), P), (0.0, T), y0, method=method,
                    rtol=1e-7, atol=atol)
    t, X, stats = simulate_compiled(paper, y0, duration=T, inputs=inp, representation=rep, method=method,
                                       rtol=1e-7, raw=True)
    assert stats["rhs_count"] == sol.nfev
    # Same step sequence; the error estimate is a difference of nearly equal stages, so rounding
    # differences (numpy's dot vs C loops) move step sizes at the 1e-9 level, not more. Measured:
    # step times agree to 2.5e-10 relative, states to 2.9e-7 of their range (casimir, RK45).
    np.testing.assert_allclose(t, sol.t, rtol=1e-7, atol=1e-15)
    assert _rel_traj_err(X, sol.y.T) <= 5e-7


@needs_cc
@pytest.mark.parametrize("rep", REPRESENTATIONS)
def test_adaptive_compiled_is_accurate(paper, rep):
    """Compiled RK45 at rtol 1e-9 against a tight reference DOP853: err_q <= 1e-6 rad."""
    T, te = 0.1, np.linspace(0.0, 0.1, 11)
    inp = hp.inputs.sine(1e-3, 300.0)
    tight = hp.simulate(paper, paper.rest_state(), duration=T, inputs=inp, representation="pressure",
                        method="DOP853", rtol=1e-12, t_eval=te)
    traj = hp.simulate(paper, paper.rest_state(), duration=T, inputs=inp, representation=rep,
                       method="RK45", rtol=1e-9, t_eval=te, engine="compiled")
    assert np.max(np.abs(traj.q - tight.q)) <= 1e-6
    assert traj.stats["engine"] == "compiled" and traj.stats["steps"] > 10


@needs_cc
def test_simulate_dispatch_returns_trajectory(paper):
    traj = hp.simulate(paper, paper.rest_state(), duration=0.01, inputs=hp.inputs.sine(1e-3, 300.0),
                       representation="reduced", method="ABM4", dt=1e-5, engine="compiled",
                       t_eval=np.linspace(0, 0.01, 5))
    ref = hp.simulate(paper, paper.rest_state(), duration=0.01, inputs=hp.inputs.sine(1e-3, 300.0),
                      representation="reduced", method="ABM4", dt=1e-5, t_eval=np.linspace(0, 0.01, 5),
                      engine="reference")
    np.testing.assert_allclose(traj.p_cap, ref.p_cap, rtol=1e-9)
    np.testing.assert_allclose(traj.q, ref.q, rtol=0, atol=1e-11)
    assert traj.stats["engine"] == "compiled"


def test_callable_input_is_refused(paper):
    with pytest.raises(SimulationError, match="compiled.*callable.*engine='reference'"):
        hp.simulate(paper, paper.rest_state(), duration=0.01, inputs=lambda t: np.zeros(2), engine="compiled")


def test_unsupported_method_is_refused(paper):
    with pytest.raises(SimulationError, match="'LSODA' is not available on engine='compiled'"):
        hp.simulate(paper, paper.rest_state(), duration=0.01, method="LSODA", engine="compiled")


def test_callable_external_force_is_refused(paper):
    with pytest.raises(SimulationError, match="constant `external_force`"):
        hp.simulate(paper, paper.rest_state(), duration=0.01, engine="compiled",
                    external_force=lambda t: np.zeros(3))


@pytest.fixture
def empty_kernel_caches():
    """The in-process kernel caches emptied before and after (a kernel found in a test's own cache folder
    does not outlive the test)."""
    from hydropin.engines.compiled import codegen

    ce.KERNELS.clear()
    codegen.LIBRARIES.clear()
    yield lambda: (ce.KERNELS.clear(), codegen.LIBRARIES.clear())
    ce.KERNELS.clear()
    codegen.LIBRARIES.clear()


@needs_cc
def test_kernel_cache_memory_and_disk(paper, tmp_path, monkeypatch, empty_kernel_caches):
    monkeypatch.setenv("HYDROPIN_CACHE_DIR", str(tmp_path))
    k1 = ce.get_kernel(paper, "pressure")
    assert k1.source == "built"
    assert list((tmp_path / "compiled").glob("hp_*.so"))
    assert ce.get_kernel(paper, "pressure").source == "memory"
    empty_kernel_caches()
    k3 = ce.get_kernel(paper, "pressure")
    assert k3.source == "disk"
    # another topology (the casimir form) is another binary
    assert ce.get_kernel(paper, "casimir").impl.path != k3.impl.path


@pytest.mark.parametrize("method", ["RK4", "ABM4"])
def test_fallback_without_compiler_matches_reference(paper, method, recwarn):
    kw = dict(duration=0.005, inputs=hp.inputs.sine(1e-3, 300.0), representation="casimir", method=method, dt=1e-5)
    te = np.linspace(0, 0.005, 6)
    ref = hp.simulate(paper, paper.rest_state(), t_eval=te, **kw)
    y0 = initial_vector(paper, paper.rest_state(), "casimir")
    monkey = ce._warned_fallback
    try:
        ce._warned_fallback = False
        _, X, stats = simulate_compiled(paper, y0, t_eval=te, raw=True, compiler="none", **kw)
    finally:
        ce._warned_fallback = monkey
    assert stats["kernel"] == "casadi-fallback"
    assert any("virtual machine" in str(w.message) for w in recwarn.list)
    assert _rel_traj_err(X, ref.states) <= 1e-9


def test_fallback_adaptive_uses_cvodes_accurately(paper):
    y0 = initial_vector(paper, paper.rest_state(), "pressure")
    te = np.linspace(0, 0.02, 5)
    inp = hp.inputs.sine(1e-3, 300.0)
    tight = hp.simulate(paper, paper.rest_state(), duration=0.02, inputs=inp, method="DOP853", rtol=1e-12, t_eval=te)
    _, X, _ = simulate_compiled(paper, y0, duration=0.02, inputs=inp, method="RK45", rtol=1e-9,
                                   t_eval=te, raw=True, compiler="none")
    assert np.max(np.abs(X[:, :2] - tight.q)) <= 1e-6


TRAJ_FIELDS = ("t", "q", "v", "p_cap", "p_head", "casimir_cap", "casimir_head", "x", "xdot", "u", "flow_cap",
               "flow_head", "force", "tau", "ee_position", "ee_force", "external_force", "energy", "power_damping",
               "power_friction", "power_external", "power_hydraulic", "states")


@needs_cc
@pytest.mark.parametrize("name,rep,force", [
    ("paper_2dof", "reduced", (10.0, 0.0, -30.0)), ("paper_2dof", "casimir", None),
    ("excavator_3dof", "pressure", None),
    pytest.param("ur5", "casimir", (0.0, 5.0, -20.0), marks=pytest.mark.skipif(not HAVE_ERD, reason="no erd")),
    pytest.param("hyq", "pressure", None, marks=pytest.mark.skipif(not HAVE_ERD, reason="no erd")),
])
def test_compiled_derived_quantities_equal_reference_helper(name, rep, force):
    """The vectorised derived quantities equal trajectory_from_states (the Python definition)."""
    robot = robot_by_name(name)
    x0 = robot.rest_state(strict=False)
    kw = dict(duration=0.004, inputs=hp.inputs.sine(6e-4, 150.0, offset=1e-4), representation=rep, method="RK4",
              dt=2e-5, t_eval=np.linspace(0, 0.004, 9), external_force=force)
    y0 = initial_vector(robot, x0, rep)
    fast = simulate_compiled(robot, y0, **kw)
    slow = simulate_compiled(robot, y0, derived="reference", **kw)
    for key in TRAJ_FIELDS:
        a, b = getattr(fast, key), getattr(slow, key)
        assert a.shape == b.shape, key
        scale = max(np.max(np.abs(b)) if b.size else 0.0, 1e-300)
        assert np.max(np.abs(a - b), initial=0.0) <= 1e-9 * scale, key
    assert fast.representation == slow.representation and fast.joint_names == slow.joint_names
    assert fast.robot_fingerprint == slow.robot_fingerprint


def test_fallback_derived_quantities(paper):
    """Without a compiler the derived quantities come from casadi's VM, with the same values."""
    kw = dict(duration=0.002, inputs=hp.inputs.sine(1e-3, 300.0), representation="casimir", method="RK4", dt=1e-5,
              t_eval=np.linspace(0, 0.002, 5), external_force=(0.0, 0.0, -10.0))
    y0 = initial_vector(paper, paper.rest_state(), "casimir")
    vm = simulate_compiled(paper, y0, compiler="none", **kw)
    ref = simulate_compiled(paper, y0, derived="reference", **kw)
    for key in TRAJ_FIELDS:
        a, b = getattr(vm, key), getattr(ref, key)
        assert np.max(np.abs(a - b), initial=0.0) <= 1e-9 * max(np.max(np.abs(b)) if b.size else 0.0, 1e-300), key


@needs_cc
@pytest.mark.parametrize("rep", REPRESENTATIONS)
def test_rosenbrock_large_steps_on_slow_input(paper, rep):
    """ROS23 (exact Jacobian, L-stable) meets err_q <= 1e-6 on the 1 Hz input with few large steps,
    where the explicit RK45 is held to small steps by the stiff oil column."""
    T, te = 1.0, np.linspace(0.0, 1.0, 101)
    inp = hp.inputs.sine(1e-3, 1.0)
    tight = hp.simulate(paper, paper.rest_state(), duration=T, inputs=inp, method="RK45", rtol=1e-12,
                        t_eval=te, engine="compiled", raw=True)[1]
    y0 = initial_vector(paper, paper.rest_state(), rep)
    _, X, st = simulate_compiled(paper, y0, duration=T, inputs=inp, representation=rep, method="ROS23",
                                    rtol=1e-5, t_eval=te, raw=True)
    _, _, st45 = simulate_compiled(paper, y0, duration=T, inputs=inp, representation=rep, method="RK45",
                                      rtol=1e-5, t_eval=te, raw=True)
    assert np.max(np.abs(X[:, :2] - tight[:, :2])) <= 1e-6
    assert st["jacobian_count"] == st["steps"] and st["steps"] < st45["steps"] / 4


@needs_cc
def test_rosenbrock_jacobian_is_exact(paper, rng):
    """The generated Jacobian equals central finite differences of the compiled RHS."""
    import casadi as ca

    from hydropin.engines.compiled.rhs import build_rhs_function

    f = build_rhs_function(paper, "casimir")
    xs, us, ps = f.sx_in()
    jac = ca.Function("j", [xs, us, ps], [ca.jacobian(f(xs, us, ps), xs)])
    x = _random_state(paper, "casimir", rng)
    u, P = np.array([4e-4, -6e-4]), pack_params(paper)
    J = np.array(jac(x, u, P))
    kernel = ce.get_kernel(paper, "casimir")
    for j in range(paper.nx):
        h = 1e-6 * max(1.0, abs(x[j]))
        e = np.zeros(paper.nx)
        e[j] = h
        fd = (kernel.impl.eval_rhs(x + e, u, P) - kernel.impl.eval_rhs(x - e, u, P)) / (2 * h)
        assert np.allclose(J[:, j], fd, rtol=1e-5, atol=1e-6 * np.max(np.abs(J)))


def test_fallback_rosenbrock_uses_cvodes_bdf(paper):
    y0 = initial_vector(paper, paper.rest_state(), "pressure")
    te = np.linspace(0, 0.5, 6)
    inp = hp.inputs.sine(1e-3, 1.0)
    tight = hp.simulate(paper, paper.rest_state(), duration=0.5, inputs=inp, method="DOP853", rtol=1e-11, t_eval=te)
    _, X, st = simulate_compiled(paper, y0, duration=0.5, inputs=inp, method="ROS23", rtol=1e-8,
                                    t_eval=te, raw=True, compiler="none")
    assert st["kernel"] == "casadi-fallback"
    assert np.max(np.abs(X[:, :2] - tight.q)) <= 1e-6


# --------------------------------------------------------------------------- a run bound once
def _bound_and_fresh(robot, method, *, t_eval=None, compiler=None, **kw):
    """The engine's run bound once, and a function running it afresh: both take X0 (B, nx)."""
    import dataclasses

    from hydropin.engines import get_engine
    from hydropin.simulation.simulate import make_representation, prepare_run

    eng = get_engine("compiled")
    rep = make_representation(robot, "pressure")
    opts, _ = prepare_run(robot, eng, rep, duration=0.1, method=method, rtol=1e-7, atol=None, t_eval=t_eval,
                          dt=kw.get("dt"), max_step=np.inf, first_step=None, max_steps=None,
                          inputs=hp.inputs.sine(1e-3, 30.0), external_force=None, external_force_frame=None,
                          max_wall_time=np.inf, engine_options={} if compiler is None else {"compiler": compiler})
    opts = dataclasses.replace(opts, watch="check")
    P = np.stack([pack_params(robot)] * 2)
    return eng.bind(robot, rep, P, opts), lambda X0: eng.run(robot, rep, X0, P, opts)


@pytest.mark.parametrize("method, t_eval, compiler", [("RK4", None, None), ("RK45", None, None),
                                                      ("ROS23", np.linspace(0, 0.1, 11), None),
                                                      ("RK4", None, "none")],
                         ids=["RK4-grid", "RK45-steps", "ROS23-t_eval", "RK4-casadi-VM"])
def test_a_bound_run_equals_a_fresh_run_from_every_start(paper, method, t_eval, compiler):
    """Engine.bind(...)(X0) is Engine.run(..., X0, ...) with the set-up done once: the same times, states,
    statistics and reductions from start to start, and times of its own (changing a run's times in place
    changes neither the next run's outputs nor its grid)."""
    if compiler is None and find_compiler() is None:
        pytest.skip("no C compiler")
    bound, fresh = _bound_and_fresh(paper, method, t_eval=t_eval, compiler=compiler, dt=1e-4)
    rest = initial_vector(paper, paper.rest_state(), "pressure")
    moved = initial_vector(paper, paper.rest_state(paper.q_nominal + np.array([0.05, -0.03])), "pressure")
    for k, X0 in enumerate([np.stack([rest, moved]), np.stack([moved, rest]), np.stack([rest, moved])]):
        a, b = bound(X0), fresh(X0)
        ta, tb = (a.t, b.t) if isinstance(a.t, list) else ([a.t] * 2, [b.t] * 2)
        for i in range(2):
            np.testing.assert_array_equal(ta[i], tb[i])
            np.testing.assert_array_equal(a.X[i], b.X[i])
        assert [vars(s) for s in a.stats] == [vars(s) for s in b.stats]
        if compiler is None:
            np.testing.assert_array_equal(a.summary, b.summary)
            if k:    # the first run says how bind found its kernel; later ones found it in memory
                assert a.info == {"kernel": "memory", "kernel_time": 0.0}
        ta[0][:] = -1.0          # the caller's copy: the next run keeps its own grid and output times
