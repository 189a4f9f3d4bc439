"""``method="auto"`` (:mod:`hydropin.simulation.auto`): the RK4 error model against RK4 itself, the choice on
paper_2dof against a tight reference run, across random designs, and the ``accuracy`` checks.

Every error here is measured: a numpy RK4 loop against the matrix exponential for the model, the
compiled engine against RK45 at rtol 1e-12 for the choices.
"""

from __future__ import annotations

import warnings
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest
from scipy.linalg import expm

import hydropin as hp
from hydropin.design import planar_arm_space
from hydropin.errors import OptionError
from hydropin.physics.schema import pack_params
from hydropin.simulation import auto
from hydropin.simulation.auto import AutoChoice, choose_method, choose_methods, input_components, rk4_linear_error
from hydropin.simulation.simulate import initial_vector, make_representation

T_EVAL = np.linspace(0.0, 1.0, 101)


# ------------------------------------------------------------------- 1. the linear RK4 error model
def _test_system():
    """A damped oscillator (ω0 = 40 rad/s, ζ = 0.1) driven through a first-order lag (a = 300 1/s)."""
    w0, zeta, a = 40.0, 0.1, 300.0
    A = np.array([[0.0, 1.0, 0.0], [-w0 ** 2, -2 * zeta * w0, 1.0], [0.0, 0.0, -a]])
    B = np.array([0.0, 0.0, a])
    return A, B


def _rk4_against_exact(A, B, amp, w, phase, f0, h, n_steps):
    """max_n |x_RK4 − x_exact| per component for x' = A x + B (amp sin(wt + φ) − amp sin φ) + f0, x(0) = 0.

    The exact solution is the matrix exponential of the system augmented with the forcing's own
    oscillator (s, c) and a constant state.
    """
    n = A.shape[0]
    Aa = np.zeros((n + 3, n + 3))
    Aa[:n, :n] = A
    Aa[:n, n] = B * amp                               # u = amp s − amp sin φ (+ f0 through the constant)
    Aa[:n, n + 2] = f0 - B * amp * np.sin(phase)
    Aa[n, n + 1], Aa[n + 1, n] = w, -w                # s' = w c, c' = −w s
    z = np.concatenate([np.zeros(n), [np.sin(phase), np.cos(phase), 1.0]])
    step = expm(h * Aa)

    def f(t, x):
        return A @ x + B * (amp * np.sin(w * t + phase) - amp * np.sin(phase)) + f0

    x = np.zeros(n)
    worst = np.zeros(n)
    for k in range(n_steps):
        t = k * h
        k1 = f(t, x)
        k2 = f(t + h / 2, x + h / 2 * k1)
        k3 = f(t + h / 2, x + h / 2 * k2)
        k4 = f(t + h, x + h * k3)
        x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        z = step @ z
        worst = np.maximum(worst, np.abs(x - z[:n]))
    return worst


@pytest.mark.parametrize("h", [0.002, 0.006])   # h·|λ|max = 0.6 and 1.8 (near RK4's stability limit)
@pytest.mark.parametrize("push", [50.0, 0.0])     # a start off equilibrium (transient-dominated), or at rest
def test_rk4_error_model_matches_rk4_on_a_linear_system(h, push):
    A, B = _test_system()
    amp, w, phase = 1.0, 150.0, 0.4
    f0 = np.array([0.0, push, 0.0])
    duration = 1.2
    measured = _rk4_against_exact(A, B, amp, w, phase, f0, h, int(round(duration / h)))
    sine = hp.inputs.sine(amp, w / (2 * np.pi), phase=phase).check(1)
    _, omega, c = input_components(sine, 1)
    G = np.outer(B, c[:, 0]).astype(complex)
    G[:, omega == 0.0] += f0[:, None]
    exact = rk4_linear_error(A, G, omega, h, duration, exact=True)[0]
    fast = rk4_linear_error(A, G, omega, h, duration)[0]
    assert measured[0] > 1e-9                          # a real error, far above rounding
    # Steady state + transient evaluated at every step is the RK4 recursion itself: equal to rounding.
    np.testing.assert_allclose(exact, measured, rtol=1e-6)
    # The cheap estimate choose_method uses (steady amplitude + the transient's envelope at sampled
    # steps, added) bounds the error from above, by less than 2x (measured 1.0-1.9x).
    assert np.all(fast >= 0.95 * measured) and np.all(fast <= 2.0 * measured)
    if push:   # transient-dominated: the sum of the two maxima is the maximum of the sum
        np.testing.assert_allclose(fast[:2], measured[:2], rtol=0.10)


def test_rk4_error_model_sees_instability():
    A, B = _test_system()
    G = np.zeros((3, 1), complex)
    G[:, 0] = [0.0, 0.0, 1.0]                          # a constant forcing of the lag, from rest
    # h·300 = 3.3: outside RK4's stability interval on the real axis (2.785): the lag mode grows
    assert rk4_linear_error(A, G, np.zeros(1), 0.011, 1.0)[0].max() > 1e3
    assert rk4_linear_error(A, G, np.zeros(1), 0.009, 1.0)[0].max() < 1e-1


# ---------------------------------------------------------------------- 2. paper_2dof choices
def _setup(robot):
    x0s = robot.rest_state()
    rep = make_representation(robot, "pressure")
    return x0s, rep, initial_vector(robot, x0s, rep), pack_params(robot)


def _err_q(robot, x0s, inp, choice: AutoChoice) -> float:
    kw = {"dt": choice.dt} if choice.method == "RK4" else {"rtol": choice.rtol}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", hp.HydropinWarning)
        run = hp.simulate(robot, x0s, 1.0, inp, engine="compiled", method=choice.method, t_eval=T_EVAL, **kw)
        ref = hp.simulate(robot, x0s, 1.0, inp, engine="compiled", method="RK45", rtol=1e-12, t_eval=T_EVAL)
    return float(np.abs(run.q - ref.q).max())


@pytest.fixture(scope="module")
def paper():
    return hp.load_robot("paper_2dof")


@pytest.mark.parametrize("accuracy", [1e-6, 1e-5])
def test_paper_2dof_fast_sine_gets_rk4_and_meets_the_accuracy(paper, accuracy):
    x0s, rep, x0, P = _setup(paper)
    inp = hp.inputs.sine(1e-3, 300.0).check(paper.m)
    choice = choose_method(paper, rep, x0, P, inp, 1.0, accuracy=accuracy)
    assert choice.method == "RK4" and choice.rtol is None
    # Measured: dt 1e-3 gives 3.0e-7, 2e-3 is unstable; the choice is the stability/accuracy limit.
    assert 5e-4 <= choice.dt <= 1.6e-3
    assert choice.spectral_radius > 1e3 and choice.input_bandwidth == pytest.approx(2 * np.pi * 300)
    err = _err_q(paper, x0s, inp, choice)
    print(f"300 Hz accuracy {accuracy:.0e}: {choice.method} dt {choice.dt:.3g} err_q {err:.2e} "
          f"(estimate {choice.error_estimate:.2e})")
    assert err <= accuracy


@pytest.mark.parametrize("accuracy", [1e-6, 1e-5])
def test_paper_2dof_slow_sine_gets_rodas4p2_and_meets_the_accuracy(paper, accuracy):
    x0s, rep, x0, P = _setup(paper)
    inp = hp.inputs.sine(1e-3, 1.0).check(paper.m)
    choice = choose_method(paper, rep, x0, P, inp, 1.0, accuracy=accuracy)
    assert choice.method == "RODAS4P2" and choice.dt is None    # fourth order: cheaper than ROS23 on a sine
    assert accuracy <= choice.rtol <= 20 * accuracy
    err = _err_q(paper, x0s, inp, choice)
    print(f"1 Hz accuracy {accuracy:.0e}: RODAS4P2 rtol {choice.rtol:.3g} err_q {err:.2e} "
          f"(estimate {choice.error_estimate:.2e})")
    assert err <= accuracy


def test_stability_limited_rk4_step_is_stable_and_twice_it_is_not(paper):
    x0s, rep, x0, P = _setup(paper)
    inp = hp.inputs.sine(1e-3, 100.0).check(paper.m)
    choice = choose_method(paper, rep, x0, P, inp, 1.0, accuracy=1e-5)
    assert choice.method == "RK4" and "stability-limited" in choice.reason
    assert _err_q(paper, x0s, inp, choice) <= 1e-5
    # The margin is real: at twice the step RK4 leaves its stability region (the run blows up
    # into an end stop or its error explodes).
    twice = AutoChoice("RK4", 2 * choice.dt, None, 0.0, "", 0.0, 0.0)
    try:
        err = _err_q(paper, x0s, inp, twice)
    except hp.errors.SimulationError:
        err = np.inf
    assert err > 1e-3


@pytest.mark.parametrize("freq", [1.0, 300.0])
def test_arm_1dof_defective_linearisation_meets_the_accuracy(freq):
    # arm_1dof's A at rest has a Jordan block at 0 (no eigenbasis): the choice must still hold.
    robot = hp.load_robot("arm_1dof")
    x0s, rep, x0, P = _setup(robot)
    inp = hp.inputs.sine(1e-3, freq).check(robot.m)
    choice = choose_method(robot, rep, x0, P, inp, 1.0, accuracy=1e-6)
    assert choice.method == ("RK4" if freq > 100 else "RODAS4P2")
    assert _err_q(robot, x0s, inp, choice) <= 1e-6


def test_paper_2dof_step_gets_ros23(paper):
    x0s, rep, x0, P = _setup(paper)
    inp = hp.inputs.step(2e-4, 0.1).check(paper.m)
    choice = choose_method(paper, rep, x0, P, inp, 1.0, accuracy=1e-6)
    assert choice.method == "ROS23" and choice.input_bandwidth == np.inf
    assert _err_q(paper, x0s, inp, choice) <= 1e-6
    stats = choice.as_stats()
    assert stats["auto_method"] == "ROS23" and stats["auto_rtol"] == choice.rtol


def test_sampled_sine_bandwidth_is_its_frequency(paper):
    x0s, rep, x0, P = _setup(paper)
    t = np.linspace(0.0, 1.0, 2001)
    inp = hp.inputs.sampled(t, 1e-3 * np.sin(2 * np.pi * 20.0 * t)).check(paper.m)
    choice = choose_method(paper, rep, x0, P, inp, 1.0)
    assert choice.input_bandwidth == pytest.approx(2 * np.pi * 20.0, rel=0.01)


# ----------------------------------------------------------------------------- 3. across designs
def _random_designs(paper, rng, n: int) -> list:
    """``n`` feasible designs drawn uniformly in the paper's space (infeasible draws skipped)."""
    space = planar_arm_space(paper)
    designs = []
    while len(designs) < n:
        x = space.lower + rng.random(space.dim) * (space.upper - space.lower)
        try:
            designs.append(space.robot_at(paper, x))
        except hp.errors.HydropinError:
            continue
    return designs


def test_accuracy_holds_across_designs(paper, rng):
    designs = _random_designs(paper, rng, 8)
    failures = []
    for i, robot in enumerate(designs):
        x0s, rep, x0, P = _setup(robot)
        for freq, method in ((300.0, "RK4"), (1.0, "RODAS4P2")):
            inp = hp.inputs.sine(1e-3, freq).check(robot.m)
            choice = choose_method(robot, rep, x0, P, inp, 1.0, accuracy=1e-6)
            err = _err_q(robot, x0s, inp, choice)
            print(f"design {i} {freq:g} Hz: {choice.method} dt {choice.dt} rtol {choice.rtol} "
                  f"ρ {choice.spectral_radius:.0f} rad/s err_q {err:.2e} estimate {choice.error_estimate:.2e}")
            if choice.method != method or not err <= 1e-6:
                failures.append((i, freq, choice.method, err))
    assert not failures


@pytest.mark.parametrize("representation", ["pressure", "casimir"])
def test_a_batch_chooses_what_each_design_chooses_alone(paper, rng, representation):
    """choose_methods (one C call, stacked eigendecompositions, the error model for all designs at
    once) gives every design exactly the AutoChoice its own choose_method call gives: the same method,
    step, tolerance, estimate and reason, bit for bit; at 7 Hz some designs choose RK4, others RODAS4P2."""
    designs = _random_designs(paper, rng, 12) + [paper]
    reps = [make_representation(r, representation) for r in designs]
    X0 = np.stack([initial_vector(r, r.rest_state(), rep) for r, rep in zip(designs, reps)])
    P = np.stack([pack_params(r) for r in designs])
    for inp in (hp.inputs.sine(1e-3, 300.0), hp.inputs.sine(1e-3, 7.0), hp.inputs.sine(1e-3, 1.0),
                hp.inputs.step(2e-4, 0.1), None):
        auto._plans.clear()                         # no memo shared between the two ways
        batched = choose_methods(designs, reps, X0, P, inp, 1.0, accuracy=1e-6)
        auto._plans.clear()
        alone = [choose_method(r, rep, x, p, inp, 1.0, accuracy=1e-6) for r, rep, x, p in zip(designs, reps, X0, P)]
        assert batched == alone
        if isinstance(inp, hp.inputs.Sine) and inp.params["frequency"] == 7.0:
            assert {c.method for c in batched} == {"RK4", "RODAS4P2"}


def test_stacked_eigendecompositions_split_a_defective_matrix_alone():
    # A Jordan block (λ = 0 twice, one eigenvector) among diagonalisable matrices gets the split of
    # _eig_many on its own; the others keep their plain decomposition.
    A = np.array([[[-3.0, 1.0], [0.0, -5.0]], [[0.0, 1.0], [0.0, 0.0]], [[-1.0, 2.0], [-2.0, -1.0]]])
    lam, V, Vinv = auto.eig_many(A)
    for d in range(3):
        lam_d, V_d, Vinv_d = auto.eig_many(A[d][None])
        assert np.array_equal(lam[d], lam_d[0]) and np.array_equal(V[d], V_d[0])
        np.testing.assert_allclose(V[d] @ np.diag(lam[d]) @ Vinv[d], A[d], atol=1e-6)
    assert np.array_equal(np.sort_complex(lam[0]), [-5.0, -3.0])       # untouched
    assert np.all(lam[1] != 0.0) and np.abs(lam[1]).max() < 1e-8         # split by ~1e-9 ρ


# ------------------------------------------------------------------------------- 4. bad accuracy
@pytest.mark.parametrize("bad", [0.0, -1e-6, float("nan"), float("inf"), "1e-6", None, True])
def test_bad_accuracy_is_an_option_error_naming_the_fix(paper, bad):
    _, rep, x0, P = _setup(paper)
    with pytest.raises(OptionError, match=r"`accuracy` must be a positive finite number") as info:
        choose_method(paper, rep, x0, P, hp.inputs.sine(1e-3, 1.0), 1.0, accuracy=bad)
    assert "rad" in str(info.value) and "accuracy=1e-6" in str(info.value)


def test_reference_rhs_fallback_matches_the_compiled_rhs(paper):
    # Without a C compiler the linearisation evaluates the reference engine's RHS row by row.
    from hydropin.simulation.auto import _Evaluator

    _, rep, x0, P = _setup(paper)
    X = np.tile(x0, (3, 1))
    X[1, 4] += 1e3                                    # a cap pressure 1 kPa up
    U = np.zeros((3, paper.m))
    U[2, 0] = 1e-5                                    # a spool 10 µm open
    compiled = _Evaluator(paper, rep)(X, U, P)
    reference = _Evaluator(paper, rep, compiled=False)(X, U, P)
    assert not np.array_equal(reference, compiled)     # two computations, not one
    np.testing.assert_allclose(reference, compiled, rtol=1e-10, atol=1e-9 * np.abs(compiled).max())


# ------------------------------------------------------------------ 5. through simulate and batches
@pytest.mark.parametrize("engine", ["compiled", "reference"])
def test_simulate_auto_meets_the_accuracy_and_reports_its_choice(paper, engine):
    x0 = paper.rest_state()
    for freq, chosen in ((300.0, "RK4"), (1.0, "RODAS4P2" if engine == "compiled" else "Radau")):
        inp = hp.inputs.sine(1e-3, freq)
        duration = 1.0 if engine == "compiled" else 0.2     # the reference engine is slow
        te = np.linspace(0.0, duration, 51)
        ref = hp.simulate(paper, x0, duration, inp, engine="compiled", method="RK45", rtol=1e-12, t_eval=te)
        tr = hp.simulate(paper, x0, duration, inp, engine=engine, method="auto", accuracy=1e-6, t_eval=te)
        s = tr.stats
        assert s["method"] == chosen and s["requested_method"] == "auto" and s["auto_accuracy"] == 1e-6
        assert np.abs(tr.q - ref.q).max() <= 1e-6
        assert s["auto_error_estimate"] <= 1e-6 and s["auto_reason"]


def test_auto_refuses_what_it_cannot_choose_for(paper):
    x0 = paper.rest_state()
    with pytest.raises(OptionError, match="dt"):
        hp.simulate(paper, x0, 0.1, method="auto", dt=1e-4)
    with pytest.raises(OptionError, match="callable"):
        hp.simulate(paper, x0, 0.1, lambda t: np.zeros(2), method="auto")
    with pytest.raises(OptionError, match="method='auto'"):
        hp.simulate(paper, x0, 0.1, method="RK45", accuracy=1e-6)
    with pytest.raises(OptionError, match="accuracy"):
        hp.simulate(paper, x0, 0.1, method="auto", accuracy=-1.0, engine="compiled")


def test_batch_auto_holds_the_accuracy_for_every_design(paper, rng):
    designs = _random_designs(paper, rng, 6)
    te = np.linspace(0.0, 1.0, 51)
    for freq in (300.0, 1.0):
        inp = hp.inputs.sine(1e-3, freq)
        res = hp.simulate_batch(paper, designs, duration=1.0, inputs=inp, method="auto", t_eval=te)
        ref = hp.simulate_batch(paper, designs, duration=1.0, inputs=inp, method="RK45", rtol=1e-12, t_eval=te)
        assert res.ok.all() and res.stats["requested_method"] == "auto"
        assert np.abs(res.q - ref.q).max() <= 1e-6



@pytest.mark.parametrize("freq", [300.0, 7.0, 1.0])
def test_batch_auto_runs_every_design_as_alone(paper, rng, freq):
    """Every design of a method="auto" batch runs at its own choice: its row is its single auto run, bit for
    bit (at 7 Hz RK4 and RODAS4P2 designs share the batch), one run per distinct choice. The runs partition
    the designs, the Rosenbrock tolerances lie on their ladder, and a thread pool gives the same rows."""
    designs = _random_designs(paper, rng, 8) + [paper]
    te = np.linspace(0.0, 0.5, 51)
    inp = hp.inputs.sine(1e-3, freq)
    kw = dict(duration=0.5, inputs=inp, method="auto", accuracy=1e-6, t_eval=te)
    res = hp.simulate_batch(paper, designs, **kw)
    singles = [hp.simulate(r, r.rest_state(), 0.5, inp, engine="compiled", method="auto", t_eval=te)
               for r in designs]
    methods = {s.stats["method"] for s in singles}
    assert methods == ({"RK4", "RODAS4P2"} if freq == 7.0 else {"RK4"} if freq == 300.0 else {"RODAS4P2"})
    for b, single in enumerate(singles):
        np.testing.assert_array_equal(res.states[b], single.states)
        assert res.steps[b] == single.stats["steps"] and res.rhs_count[b] == single.stats["rhs_count"]
    groups = res.stats["auto_groups"]
    assert sorted(k for g in groups for k in g["designs"]) == list(range(len(designs)))
    for g in groups:
        own = {(singles[k].stats["method"], singles[k].stats.get("dt"), singles[k].stats["auto_rtol"])
               for k in g["designs"]}
        assert own == {(g["method"], g["dt"], g["rtol"])}
        if g["rtol"] is not None:
            k = np.log2(g["rtol"]) * auto.ROS23_RTOL_PER_OCTAVE
            assert abs(k - round(k)) < 1e-9
    assert len({(g["dt"], g["rtol"]) for g in groups}) == len(groups)
    assert res.stats["method"] == "+".join(dict.fromkeys(g["method"] for g in groups))
    for b in (0, len(designs) - 1):     # a design's own method in its trajectory's stats
        assert res.trajectory(b).stats["method"] == singles[b].stats["method"]
    with ThreadPoolExecutor(max_workers=2) as ex:
        par = hp.simulate_batch(paper, designs, executor=ex, chunks=2, **kw)
    np.testing.assert_array_equal(par.states, res.states)
    assert par.stats["auto_groups"] == groups


def test_cli_defaults_to_auto(tmp_path, capsys):
    from hydropin.apps.cli import main

    code = main(["simulate", "paper_2dof", "--input", "sine:1e-3,300", "--duration", "0.2", "--engine", "compiled"])
    out = capsys.readouterr().out
    assert code == 0 and "auto: RK4 dt=" in out
    code = main(["simulate", "paper_2dof", "--duration", "0.2", "--engine", "compiled", "--method", "RK45",
                 "--accuracy", "1e-6"])
    assert code == 2 and "--accuracy is the target of --method auto" in capsys.readouterr().err
