"""Environments in vector lanes (engines/compiled/lanes.py): the same bits as the scalar path."""

from __future__ import annotations

import ctypes

import numpy as np
import pytest

import hydropin as hp
from hydropin.engines.abi import STATS_COLUMNS
from hydropin.engines.compiled.lanes import MIN_ENVS

ca = pytest.importorskip("casadi")


def _every_operator():
    """An SX function (x (6), u (2), p (2)) -> (n,) that holds every operator lane_source writes a rule for."""
    x, u, p = ca.SX.sym("x", 6), ca.SX.sym("u", 2), ca.SX.sym("p", 2)
    a, b, c = x[0], x[1], x[2]
    t = a * c   # sin and cos of one value: one sincos on lanes
    out = [ca.sin(t), x[3] * ca.cos(t), ca.cos(c), ca.sin(c),
           a + b, a - b, a * b, a / b, -a, a * a, 2 * a, 1 / a, ca.sqrt(ca.fabs(a)), ca.sin(a), ca.cos(b),
           ca.tan(c), ca.exp(-ca.fabs(a)), ca.log(ca.fabs(b) + 1), ca.tanh(a), ca.atan2(a, b), ca.fabs(a) ** b,
           c ** 3, ca.fmin(a, b), ca.fmax(a, b), ca.fmin(x[3], x[4]), ca.fmax(x[3], x[4]), ca.sign(a),
           a < b, a <= b, a == b, a != b, ca.logic_not(a), ca.logic_and(a, b), ca.logic_or(a, c),
           ca.if_else(a > 0, b, 0), ca.if_else(a < b, c, u[0]), ca.floor(a * 3), ca.ceil(b * 3), ca.fmod(a, b),
           ca.erf(a), ca.asin(ca.tanh(a)), ca.acos(ca.tanh(b)), ca.atan(a), ca.sinh(a / 10), ca.cosh(b / 10),
           ca.fmax(p[0], x[5]) * u[1] + p[1],
           # against constants (a bound: a comparison, libm for the zero of the other sign), in either order
           ca.fmax(a, 0.0), ca.fmin(b, 0.0), ca.fmax(0.0, x[3]), ca.fmin(0.0, x[4]), ca.fmax(a, -0.0),
           ca.fmin(-0.0, b), ca.fmax(b, 1.0), ca.fmin(1.0, a), ca.fmax(-2.5, c), ca.fmin(c, ca.inf),
           ca.fmax(x[3], -ca.inf), ca.fmin(x[4], 0.5), ca.fmax(x[3], float("nan")),
           # conditions of comparisons and logic (their masks read directly), and of other values
           ca.if_else(ca.logic_and(a < b, c > 0), u[0], 0), ca.logic_or(a <= b, ca.logic_not(b == c)),
           ca.if_else(ca.logic_not(a < c), b, 0), ca.if_else(ca.logic_or(a != c, x[3]), x[4], 0),
           ca.logic_and(ca.logic_not(a), b >= c)]
    return ca.Function("hp_rhs", [x, u, p], [ca.vertcat(*out)])


def _kernel(tmp_path, monkeypatch, fn):
    n = fn.size1_out(0)
    assert n > 6
    # the RHS's state is its output: pad x with inputs that are not read
    x, u, p = ca.SX.sym("x", n), fn.sx_in(1), fn.sx_in(2)
    return _kernel_of(tmp_path, monkeypatch, ca.Function("hp_rhs", [x, u, p], [fn(x[:6], u, p)]), n)


def _kernel_of(tmp_path, monkeypatch, f, n):
    """A lanes kernel of ``f`` (x (n), u (2), p (2)) -> (n,), built in ``tmp_path``."""
    from hydropin.engines.compiled.codegen import build_kernel, find_compiler, kernel_key

    if find_compiler() is None:
        pytest.skip("no C compiler")
    monkeypatch.setenv("HYDROPIN_CACHE_DIR", str(tmp_path))
    return build_kernel(kernel_key("test-lanes", f.name(), str(n), str(f), str(tmp_path)), lambda: f, nx=n, nu=2,
                        np_=2, nq=1, lanes=True), n


def _lanes_of(values, n, w):
    """(slots, n) rows (slots = groups x w lanes) -> the (groups, n, w) block the lane code reads."""
    values = np.asarray(values, dtype=float)
    return np.ascontiguousarray(values.reshape(-1, w, n).transpose(0, 2, 1))


def _slot(out, s):
    """Slot s of a (groups, n, w) block: its (n,) entries."""
    w = out.shape[2]
    return out[s // w, :, s % w]


def test_sin_and_cos_of_one_value_are_paired_only_while_it_is_held():
    from hydropin.engines.compiled.lanes import _sincos_pairs

    fn = _every_operator()
    pairs = _sincos_pairs(ca, fn)
    assert len(pairs) == 2
    assert sorted((fn.instruction_id(a), fn.instruction_id(b)) for a, b in pairs.items()) == \
        sorted([(ca.OP_SIN, ca.OP_COS), (ca.OP_COS, ca.OP_SIN)])    # either order
    for a, b in pairs.items():
        assert a < b and fn.instruction_input(a)[0] == fn.instruction_input(b)[0]
    x = ca.SX.sym("x")
    y = ca.sin(x)   # x's register is free after its last reader: cos(sin(x)) reads another value
    assert not _sincos_pairs(ca, ca.Function("f", [x], [ca.cos(y) + y]))


def _isas() -> list[str]:
    """The lanes' instruction sets this CPU runs (each is tested: a CI machine may build another than this one)."""
    from hydropin.engines.compiled import toolchain as tc

    names = [name for name, _ in tc.LANE_ISAS]
    return names[names.index(tc.lane_isa()):]


@pytest.mark.parametrize("isa", _isas())
def test_every_operator_on_lanes_gives_the_scalar_codes_bits(tmp_path, monkeypatch, isa):
    """Every operator with a lane rule, on random, tied and special operands: each lane's bits are the scalar
    code's, for every instruction set this CPU runs (8 lanes of 512 bits, 2 x 4 of 256 bits, the baseline)."""
    from hydropin.engines.compiled import codegen
    from hydropin.engines.compiled.lanes import lane_width
    from hydropin.engines.compiled.toolchain import lane_target

    monkeypatch.setattr(codegen, "lane_isa", lambda: isa)
    kernel, n = _kernel(tmp_path, monkeypatch, _every_operator())
    lib = kernel._lib
    w = lib.hp_lanes()
    built = lane_target(codegen.find_compiler(), isa)[0]   # the set, or the best below it the compiler takes
    assert w == lane_width(built) and lib.hp_lane_groups() == (2 if w == 4 else 1)   # a small RHS
    slots = w * lib.hp_lane_groups()
    dp = ctypes.POINTER(ctypes.c_double)
    rng = np.random.default_rng(3)
    special = [0.0, -0.0, np.nan, np.inf, -np.inf, 1.0, -1.0, 0.5]
    trials = 0
    for k in range(60):
        X = rng.normal(size=(slots, n)) * rng.choice([1e-3, 1.0, 1e3], size=(slots, 1))
        if k % 3 == 0:   # ties, signed zeros, NaN and infinities in every operand of fmin / fmax / comparisons
            X[:, :6] = rng.choice(special, size=(slots, 6))
        if k % 3 == 1:
            X[:, 1] = X[:, 0]
            X[:, 4] = -X[:, 3] * 0.0
        U = rng.normal(size=(slots, 2))
        P = rng.normal(size=(slots, 2))
        out = np.zeros((slots // w, n, w))
        xl, ul, pl = _lanes_of(X, n, w), _lanes_of(U, 2, w), _lanes_of(P, 2, w)
        with np.errstate(all="ignore"):
            lib.hp_eval_rhs_lanes(xl.ctypes.data_as(dp), ul.ctypes.data_as(dp), pl.ctypes.data_as(dp),
                                  out.ctypes.data_as(dp))
        for s in range(slots):
            alone = kernel.eval_rhs(X[s], U[s], P[s])
            got = _slot(out, s)
            same = (alone.view(np.int64) == got.view(np.int64)) | (np.isnan(alone) & np.isnan(got))
            assert same.all(), (k, s, np.flatnonzero(~same), alone[~same], got[~same])
            trials += 1
    assert trials == 60 * slots


def test_an_operator_without_a_lane_rule_leaves_the_lanes_out():
    from hydropin.engines.compiled.lanes import lane_source

    x = ca.SX.sym("x", 2)
    f = ca.Function("f", [x], [ca.erfinv(x[0]) + x[1]])
    assert lane_source(ca, f, "f_lanes") is None
    g = ca.Function("g", [x], [ca.sin(x[0]) * x[1]])
    assert "hpv_sin(" in lane_source(ca, g, "g_lanes")


@pytest.mark.parametrize("N", [MIN_ENVS + 3, 2 * MIN_ENVS - 1])
def test_environments_in_lanes_end_where_each_ends_alone_bit_for_bit(paper_no_stops, N):
    """Eleven environments (a lane call of two vectors, three alone) or fifteen (a call, then seven in the slots of
    another, the last environment in two), of two designs, some driven out of their stroke: each one's state,
    statistics and failure equal its own Simulator's, stepped alone, bit for bit."""
    robot = paper_no_stops
    n, dt, substeps = 1100, 0.01, 30   # driven out within about 10 s
    rng = np.random.default_rng(5)
    us = rng.uniform(-1e-3, 1e-3, (n, N, robot.m))
    us[:, [1, 6], :] = 8e-3          # these two leave their stroke (no end stops: the run ends there)
    us[:, 9, :] = -8e-3
    bigger = robot.replace_cylinder(0, cap_area=1.3 * robot.cylinders[0].cap_area)
    designs = ([robot] * 4 + [bigger, robot, robot, bigger] + [robot, bigger, robot, bigger] * 2)[:N]  # mixed
    sim = hp.Simulator(robot, method="RK4", engine="compiled", dt=dt, substeps=substeps, n_envs=N, designs=designs)
    assert sim.stepper.lanes in (4, 8)
    sim.reset()
    rows = {"status": [], "x": []}
    for k in range(n):
        sim.step(us[k])
        rows["x"].append(sim.x.copy())
        rows["status"].append(sim.stepper._stats.copy())
    failed = sim.events.failed
    assert failed[1] and failed[6] and failed[9] and failed.sum() == 3   # in lanes (1, 6), 9 alone or in lanes
    cols = [STATS_COLUMNS.index(c) for c in ("rhs_count", "steps", "status", "fail_cylinder", "fail_component")]
    for b in range(N):
        alone = hp.Simulator(designs[b], method="RK4", engine="compiled", dt=dt, substeps=substeps)
        assert alone.stepper.lanes == 0
        alone.reset()
        for k in range(n):
            alone.step(us[k, b])
            assert np.array_equal(alone.x, rows["x"][k][b]), (b, k)
            assert np.array_equal(alone.stepper._stats[0, cols], rows["status"][k][b, cols]), (b, k)
    assert not np.array_equal(rows["x"][-1][0], rows["x"][-1][4])   # the designs reach the lanes


def _trig_arguments(rng) -> np.ndarray:
    """Arguments where a sine is hard: near multiples of pi/2 (the reduction's cancellation, all three rounds),
    the edges of the reduction's range, tiny, subnormal and signed zero, infinities and NaN, and plain values."""
    k = np.concatenate([np.arange(-200, 201), rng.integers(-1_000_000, 1_000_000, 2000)]).astype(float)
    near = k * (np.pi / 2)
    near = np.concatenate([near, np.nextafter(near, np.inf), np.nextafter(near, -np.inf),
                           near * (1 + 1e-15 * rng.normal(size=near.size))])
    limit = 1647099.0
    edges = [limit, np.nextafter(limit, 0), np.nextafter(limit, np.inf), -limit, 1e22, -1e300, 5e-324, -5e-324,
             2.2e-308, 1e-300, 0.0, -0.0, np.inf, -np.inf, np.nan, np.pi / 4, np.nextafter(np.pi / 4, 1.0),
             np.pi, 1.5707963267948966, 3.1415926535897931, 6.283185307179586]
    plain = np.concatenate([rng.uniform(-10, 10, 20000), rng.uniform(-2e6, 2e6, 5000),
                            np.exp(rng.uniform(np.log(1e-300), np.log(1.6e6), 5000)) * rng.choice([-1, 1], 5000)])
    return np.concatenate([near, edges, plain])


def test_the_generated_sine_and_cosine_agree_on_lanes_and_alone_and_err_below_an_ulp(tmp_path, monkeypatch):
    """hp_math.h's sin and cos (the generated code's): a lane gives the scalar code's bits, paired (one sincos)
    or not; every finite result is within one ulp of the long-double sine and cosine (the exact values to
    about 2^-64), and libm's beyond the reduction's range."""
    K = 32
    x = ca.SX.sym("x", 3 * K)
    a = x[:K]
    f = ca.Function("hp_rhs", [x, ca.SX.sym("u", 2), ca.SX.sym("p", 2)],
                    [ca.vertcat(ca.sin(a), ca.cos(a), ca.sin(x[K:2 * K]))])
    kernel, n = _kernel_of(tmp_path, monkeypatch, f, 3 * K)
    lib = kernel._lib
    dp = ctypes.POINTER(ctypes.c_double)
    args = _trig_arguments(np.random.default_rng(11))
    w = lib.hp_lanes()
    slots = w * lib.hp_lane_groups()
    block = slots * K
    args = np.concatenate([args, np.zeros((-args.size) % block)])
    u, p = np.zeros(2), np.zeros(2)
    sin_out, cos_out = np.empty_like(args), np.empty_like(args)
    for start in range(0, args.size, block):
        X = np.zeros((slots, n))
        X[:, :K] = args[start:start + block].reshape(slots, K)
        X[:, K:2 * K] = X[:, :K]          # the same arguments again, for a sin alone (no cos of that value)
        out = np.zeros((slots // w, n, w))
        with np.errstate(all="ignore"):
            lib.hp_eval_rhs_lanes(_lanes_of(X, n, w).ctypes.data_as(dp), _lanes_of(np.zeros((slots, 2)), 2, w)
                                  .ctypes.data_as(dp), _lanes_of(np.zeros((slots, 2)), 2, w).ctypes.data_as(dp),
                                  out.ctypes.data_as(dp))
        got_all = np.stack([_slot(out, s) for s in range(slots)])   # (slots, n)
        for s in range(slots):
            with np.errstate(all="ignore"):
                alone = kernel.eval_rhs(X[s], u, p)
            got = got_all[s]
            same = (alone.view(np.int64) == got.view(np.int64)) | (np.isnan(alone) & np.isnan(got))
            assert same.all(), (start, s, X[s, :K][same[:K] == 0], alone[~same], got[~same])
            assert np.array_equal(alone[2 * K:], alone[:K], equal_nan=True)   # sin alone: sin paired with its cos
            assert np.array_equal(np.signbit(alone[2 * K:]), np.signbit(alone[:K]))
        sin_out[start:start + block] = got_all[:, :K].ravel()
        cos_out[start:start + block] = got_all[:, K:2 * K].ravel()
    finite = np.isfinite(args)
    assert np.isnan(sin_out[~finite]).all() and np.isnan(cos_out[~finite]).all()
    big = np.abs(args) >= 1647099.0
    with np.errstate(all="ignore"):
        assert np.array_equal(sin_out[big & finite], np.sin(args[big & finite]))
    xl = args[finite].astype(np.longdouble)
    for got, exact in ((sin_out[finite], np.sin(xl)), (cos_out[finite], np.cos(xl))):
        ulp = np.spacing(np.abs(exact.astype(float))).astype(np.longdouble)
        err = np.abs(got.astype(np.longdouble) - exact) / ulp
        assert float(err.max()) < 1.0, (float(err.max()), args[finite][np.argmax(err)])
    zero = args == 0.0
    assert np.array_equal(np.signbit(sin_out[zero]), np.signbit(args[zero])) and (cos_out[zero] == 1.0).all()  # ±0


def test_a_lane_that_blows_up_ends_where_it_ends_alone(paper):
    """RK4 beyond its stability (paper_2dof at 3 ms: the swing grows out of the stroke within a few hundred steps),
    and states that overflow within a step: every environment in lanes fails when, with the state, statistics
    and component, it fails stepped alone, and the lanes still live meanwhile go on as they go on alone."""
    import warnings

    from hydropin.engines.abi import Status

    N, n, dt = MIN_ENVS, 400, 3e-3
    rng = np.random.default_rng(9)
    us = rng.uniform(-1e-3, 1e-3, (n, N, paper.m)) * rng.uniform(0.0, 1.0, (1, N, 1))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")   # the step check warns about this step: that is the point
        lanes = hp.Simulator(paper, method="RK4", engine="compiled", dt=dt, n_envs=N)
        alone = [hp.Simulator(paper, method="RK4", engine="compiled", dt=dt) for _ in range(N)]
    assert lanes.stepper.lanes in (4, 8)
    for sim in [lanes, *alone]:
        sim.reset()
    cols = [STATS_COLUMNS.index(c) for c in ("rhs_count", "steps", "status", "fail_cylinder", "fail_component")]
    failed_at = {}
    for k in range(n):
        with np.errstate(all="ignore"):
            lanes.step(us[k])
            for b, sim in enumerate(alone):
                if b not in failed_at:
                    sim.step(us[k, b])
        for b, sim in enumerate(alone):
            assert np.array_equal(sim.x, lanes.x[b], equal_nan=True), (k, b)
            assert np.array_equal(sim.stepper._stats[0, cols], lanes.stepper._stats[b, cols]), (k, b)
            if sim.events.failed[0]:
                failed_at.setdefault(b, k)
    assert set(failed_at) == set(range(N)) and len(set(failed_at.values())) > 1, failed_at   # lanes failed apart
    assert (lanes.events.status == Status.STROKE).all()     # the swing grows until a piston leaves its stroke
    # a state that overflows within one step (velocities of 1e150 in two lanes): non-finite there, alone too,
    # the other lanes of their groups step on
    for sim in [lanes, *alone]:
        sim.reset()
    x = lanes.x.copy()
    x[[3, 5], paper.nq] = [1e150, -1e150]
    lanes.set_state(x)
    with np.errstate(all="ignore"):
        lanes.step(us[0])
        for b, sim in enumerate(alone):
            sim.set_state(x[b])
            sim.step(us[0, b])
    for b, sim in enumerate(alone):
        assert np.array_equal(sim.x, lanes.x[b], equal_nan=True), b
        assert np.array_equal(sim.stepper._stats[0, cols], lanes.stepper._stats[b, cols]), b
    assert lanes.events.status.tolist() == [0, 0, 0, Status.NON_FINITE, 0, Status.NON_FINITE, 0, 0]


def test_the_lanes_unit_is_built_for_the_cpus_instruction_set_or_the_best_the_compiler_takes(monkeypatch):
    """One instruction set per lanes kernel, in its key: the CPU's best (x86-64-v4, avx2, baseline), lowered to
    what the compiler accepts; another architecture builds the baseline."""
    from hydropin.engines.compiled import toolchain as tc
    from hydropin.engines.compiled.lanes import lane_width

    names = [name for name, _ in tc.LANE_ISAS]
    assert tc.lane_isa() in names
    monkeypatch.setattr(tc, "_accepts", lambda cc, flag: flag != "-march=x86-64-v4")
    assert tc.lane_target("cc", "x86-64-v4") == ("avx2", ("-mavx2",))
    assert tc.lane_target("cc", "avx2") == ("avx2", ("-mavx2",))
    monkeypatch.setattr(tc, "_accepts", lambda cc, flag: False)
    assert tc.lane_target("cc", "x86-64-v4") == ("baseline", ())
    assert lane_width("x86-64-v4") == 8 and lane_width("avx2") == lane_width("baseline") == 4
    monkeypatch.setattr(tc.platform, "machine", lambda: "aarch64")
    assert tc._detect_isa() == "baseline"
    monkeypatch.setattr(tc.platform, "machine", lambda: "x86_64")
    monkeypatch.setattr(tc, "_cpu_has", lambda feature: feature == "AVX2")
    assert tc._detect_isa() == "avx2"


def test_a_kernel_without_lanes_says_it_has_none(paper):
    """A kernel that steps one environment at a time reports no lanes and one vector per (absent) lane call, and a
    lanes kernel of the same robot its width and groups (what the Simulator splits its blocks by)."""
    from hydropin.engines.compiled.engine import get_kernel

    alone = get_kernel(paper, "pressure").impl._lib
    assert alone.hp_lanes() == 0 and alone.hp_lane_groups() == 1
    lanes = get_kernel(paper, "pressure", lanes=True).impl._lib
    assert lanes.hp_lanes() in (4, 8) and lanes.hp_lane_groups() == (2 if lanes.hp_lanes() == 4 else 1)
