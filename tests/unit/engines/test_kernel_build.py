"""The kernel build in translation units: the Jacobian unit (in one segment or many) gives the very bits of
the single generated function compiled at -O2, a failed unit names its compiler output, and the pieces of a
build link into one library."""

from __future__ import annotations

import ctypes
from pathlib import Path

import numpy as np
import pytest

import hydropin as hp
from hydropin.engines.compiled import toolchain
from hydropin.engines.compiled.codegen import find_compiler, generate_c
from hydropin.engines.compiled.rhs import build_rhs_function, pack_params
from hydropin.errors import SimulationError
from hydropin.simulation.simulate import initial_vector

_SPLIT = toolchain._split_body
needs_cc = pytest.mark.skipif(find_compiler() is None, reason="no C compiler")


def test_segments_keep_every_statement_in_order():
    """Work-array statements become locals; an entry read before it is written is read from w, one a later
    segment reads is stored back at the end."""
    chunks = [["  w[0]=arg[0]? arg[0][0] : 0;", "  w[1]=(w[0]*w[0]);"],
              ["  w[2]=(w[1]+w[0]);", "  w[1]=(w[2]?w[1]:0);"],
              ["  if (res[0]!=0) res[0][0]=w[1];"]]
    a, b, c = toolchain._segments(chunks)
    assert a == ["  casadi_real v0, v1;", "  v0=arg[0]? arg[0][0] : 0;", "  v1=(v0*v0);", "  w[0]=v0;", "  w[1]=v1;"]
    assert b == ["  casadi_real v1, v2;", "  v2=(w[1]+w[0]);", "  v1=(v2?w[1]:0);", "  w[1]=v1;"]
    assert c == ["  if (res[0]!=0) res[0][0]=w[1];"]


def _jacobian_library(folder: Path, f, lines_per_unit: int | None, accelerations: int | None = None):
    """A library of hp_jac only: the units of toolchain.jacobian_units for the Jacobian function ``f``, or for
    casadi's derivatives of the RHS ``f`` (None: the single function, -O2)."""
    import casadi as ca

    folder.mkdir()
    out = folder / "lib.so"
    jac = f if accelerations is not None else toolchain.rhs_jacobian(ca, f)
    with toolchain.compile_units(folder, find_compiler(), out) as submit:
        if lines_per_unit is None:
            jac = ca.Function("hp_jac", jac.sx_in(), jac.call(jac.sx_in()))
            generate_c(folder, "hp_jac_gen.c", [jac])   # as the engine writes a unit (hp_math.h's sin and cos)
            submit(toolchain.Unit("hp_jac_gen.c", toolchain.HOT_FLAGS))
        else:
            units = toolchain.jacobian_units(ca, jac, folder, accelerations=accelerations,
                                             lines_per_unit=lines_per_unit)
            assert len(units) > (2 if lines_per_unit < 1000 else 1) or toolchain._split_body is not _SPLIT
            for unit in units:
                submit(unit)
    lib = ctypes.CDLL(str(out))
    lib.hp_jac.restype = ctypes.c_int
    return lib


def _evaluate(lib, x, u, p, nx, nu):
    dp = ctypes.POINTER(ctypes.c_double)
    J, Fu = np.full((nx, nx), np.nan), np.full((nu, nx), np.nan)   # column-major (nx, nx) and (nx, nu)
    arg = (dp * 3)(*(a.ctypes.data_as(dp) for a in (x, u, p)))
    res = (dp * 2)(J.ctypes.data_as(dp), Fu.ctypes.data_as(dp))
    w = np.zeros(200000)
    assert lib.hp_jac(arg, res, None, w.ctypes.data_as(dp), 0) == 0
    return J.T.copy(), Fu.T.copy()


@needs_cc
@pytest.mark.parametrize("robot_name", ["paper_2dof", "excavator_3dof"])
def test_jacobian_units_give_the_single_functions_bits(tmp_path, robot_name):
    """The Jacobian in one unit at -Og, and cut into many segments, equals the single function at -O2 bit for
    bit at random states (the exact derivative is not recomputed: its operations run in their order)."""
    robot = hp.load_robot(robot_name)
    f = build_rhs_function(robot, "pressure")
    ref = _jacobian_library(tmp_path / "single", f, None)
    one = _jacobian_library(tmp_path / "one", f, 10 ** 9)
    many = _jacobian_library(tmp_path / "many", f, 150)
    rng = np.random.default_rng(3)
    x0 = np.asarray(initial_vector(robot, robot.rest_state(), "pressure"), dtype=float)
    p = np.ascontiguousarray(pack_params(robot), dtype=float)
    for _ in range(5):
        x = np.ascontiguousarray(x0 * (1 + 0.05 * rng.standard_normal(x0.size)) + 1e-3 * rng.standard_normal(x0.size))
        u = np.ascontiguousarray(1e-3 * rng.standard_normal(robot.nu))
        want = _evaluate(ref, x, u, p, robot.nx, robot.nu)
        assert np.all(np.isfinite(want[0]))
        for lib in (one, many):
            got = _evaluate(lib, x, u, p, robot.nx, robot.nu)
            np.testing.assert_array_equal(got[0], want[0])
            np.testing.assert_array_equal(got[1], want[1])


@needs_cc
@pytest.mark.parametrize("robot_name", ["paper_2dof", "ur5", "hyq_floating"])
def test_the_jacobian_through_the_inverse_dynamics_is_casadis_derivative_of_the_rhs(tmp_path, robot_name):
    """The kernel's Jacobian (acceleration rows M⁻¹ (∂τ/∂x − ∂RNEA/∂(q, v)), M factored in C) equals casadi's
    derivatives of the RHS through the articulated-body algorithm, evaluated in casadi's virtual machine, to
    rounding, at random states: a fixed base, a 6-joint arm, and a floating base (quaternion coordinates)."""
    import casadi as ca

    robot = hp.load_robot(robot_name)
    f = build_rhs_function(robot, "pressure")
    ref = toolchain.rhs_jacobian(ca, f)
    parts = build_rhs_function(robot, "pressure", name="hp_jac_full", outputs="jacobian")
    assert parts.n_instructions() < ref.n_instructions()
    lib = _jacobian_library(tmp_path / "parts", parts, 10 ** 9, accelerations=robot.nq)
    rng = np.random.default_rng(5)
    x0 = np.asarray(initial_vector(robot, robot.rest_state(), "pressure"), dtype=float)
    p = np.ascontiguousarray(pack_params(robot), dtype=float)
    acc = slice(robot.nq, robot.nq + robot.nv)
    for _ in range(3):
        x = np.ascontiguousarray(x0 * (1 + 0.05 * rng.standard_normal(x0.size)) + 1e-3 * rng.standard_normal(x0.size))
        u = np.ascontiguousarray(1e-3 * rng.standard_normal(robot.nu))
        J, Fu = _evaluate(lib, x, u, p, robot.nx, robot.nu)
        J_ref, Fu_ref = (np.array(m) for m in ref(x, u, p))
        assert np.all(np.isfinite(J)) and np.abs(J_ref[acc]).max() > 0
        for got, want in ((J, J_ref), (Fu, Fu_ref)):
            for rows in (acc, np.r_[0:robot.nq, robot.nq + robot.nv:robot.nx]):
                scale = max(np.abs(want[rows]).max(), 1e-300)
                np.testing.assert_allclose(got[rows], want[rows], rtol=0, atol=1e-11 * scale)


@needs_cc
def test_another_casadi_layout_compiles_the_generated_function_as_it_is(tmp_path, monkeypatch):
    """Where casadi's C is not one statement per line, the generated function is compiled whole (with work
    arrays of its own) and gives the same bits."""
    robot = hp.load_robot("paper_2dof")
    f = build_rhs_function(robot, "pressure")
    ref = _jacobian_library(tmp_path / "single", f, None)
    monkeypatch.setattr(toolchain, "_split_body", lambda text, fname: None)
    whole = _jacobian_library(tmp_path / "whole", f, 10 ** 9)
    x = np.ascontiguousarray(initial_vector(robot, robot.rest_state(), "pressure"), dtype=float)
    u, p = np.array([1e-4, -2e-4]), np.ascontiguousarray(pack_params(robot), dtype=float)
    for got, want in zip(_evaluate(whole, x, u, p, robot.nx, robot.nu), _evaluate(ref, x, u, p, robot.nx, robot.nu)):
        np.testing.assert_array_equal(got, want)


@needs_cc
def test_a_failed_unit_names_the_compiler_output(tmp_path):
    (tmp_path / "good.c").write_text("int good(void) { return 1; }\n")
    (tmp_path / "bad.c").write_text("int bad(void) { return not_declared; }\n")
    with pytest.raises(SimulationError, match="not_declared"):
        with toolchain.compile_units(tmp_path, find_compiler(), tmp_path / "lib.so") as submit:
            submit(toolchain.Unit("good.c", toolchain.HOT_FLAGS))
            submit(toolchain.Unit("bad.c", toolchain.HOT_FLAGS))
    assert not (tmp_path / "lib.so").exists()


def test_build_slots_is_a_positive_count():
    assert toolchain.build_slots() >= 1


@pytest.mark.parametrize("robot_name,outputs", [("paper_2dof", "all"), ("paper_2dof", "check"),
                                                 ("excavator_3dof", "full"), ("excavator_3dof", "rhs")])
def test_merged_subexpressions_give_the_same_bits(monkeypatch, robot_name, outputs):
    """The generated functions merge equal subexpressions (``casadi.cse``): at random states every output
    equals, bit for bit, the function built without merging, and the merged one has fewer instructions."""
    import casadi as ca

    robot = hp.load_robot(robot_name)
    merged = build_rhs_function(robot, "pressure", outputs=outputs)
    monkeypatch.setattr(ca, "cse", lambda exprs: exprs)
    plain = build_rhs_function(robot, "pressure", outputs=outputs)
    assert merged.n_instructions() < plain.n_instructions()
    rng = np.random.default_rng(5)
    x0 = np.asarray(initial_vector(robot, robot.rest_state(), "pressure"), dtype=float)
    p = pack_params(robot)
    for _ in range(5):
        x = x0 * (1 + 0.05 * rng.standard_normal(x0.size)) + 1e-3 * rng.standard_normal(x0.size)
        u = 1e-3 * rng.standard_normal(robot.nu)
        for a, b in zip(merged(x, u, p) if merged.n_out() > 1 else [merged(x, u, p)],
                        plain(x, u, p) if plain.n_out() > 1 else [plain(x, u, p)]):
            assert np.all(np.isfinite(np.asarray(b)))
            np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


@needs_cc
def test_a_compiler_that_refuses_an_optional_flag_builds_without_it(tmp_path):
    """A compiler that does not know ``-fno-semantic-interposition`` (an older clang) builds the library without
    that flag, and one that knows it gets it; a required flag is never dropped."""
    refusing = tmp_path / "oldcc"
    refusing.write_text("#!/bin/sh\nfor a in \"$@\"; do [ \"$a\" = -fno-semantic-interposition ] && "
                        "{ echo \"unknown argument: $a\" >&2; exit 1; }; done\n"
                        f"exec {find_compiler()} \"$@\"\n")
    refusing.chmod(0o755)
    flags = toolchain.HOT_FLAGS
    assert "-fno-semantic-interposition" in toolchain.usable_flags(find_compiler(), flags)
    assert toolchain.usable_flags(str(refusing), flags) == tuple(f for f in flags if f not in toolchain.OPTIONAL_FLAGS)
    assert {"-O2", "-fPIC"} <= set(toolchain.usable_flags(str(refusing), flags))
    (tmp_path / "a.c").write_text("double hp_twice(double x) { return 2.0 * x; }\n")
    out = tmp_path / "lib.so"
    with toolchain.compile_units(tmp_path, str(refusing), out) as submit:
        submit(toolchain.Unit("a.c", flags))
    lib = ctypes.CDLL(str(out))
    lib.hp_twice.restype, lib.hp_twice.argtypes = ctypes.c_double, [ctypes.c_double]
    assert lib.hp_twice(1.5) == 3.0


@needs_cc
def test_a_large_rhs_compiled_as_a_unit_of_its_own_gives_the_same_runs(tmp_path, monkeypatch):
    """Above LARGE_RHS instructions the RHS is a translation unit of its own with LARGE_RHS_FLAGS (the loop's
    unit reads its declarations): the runs of every method family are those of the RHS compiled inside the
    loop's unit at -O2, bit for bit (no flag reorders a floating-point operation)."""
    from hydropin.engines.compiled import codegen

    monkeypatch.setenv("HYDROPIN_CACHE_DIR", str(tmp_path))
    runs = {}
    for threshold in (10 ** 9, 0):
        monkeypatch.setattr(codegen, "LARGE_RHS", threshold)
        robot = hp.load_robot("paper_2dof").with_fluid()   # a robot object of its own: its kernel key anew
        for method in ("RK45", "ROS23"):
            traj = hp.simulate(robot, robot.rest_state(), 0.3, inputs=hp.inputs.sine(2e-3, 3.0), method=method,
                               engine="compiled")
            runs.setdefault(method, []).append((traj.q, traj.p_cap, traj.stats["steps"]))
    built = sorted(p.name for p in tmp_path.rglob("hp_*.so"))
    assert len(built) == 4, built          # two kernels (RHS, with the Jacobian) for each threshold
    own_unit = [hasattr(ctypes.CDLL(str(p)), "hp_rhs_large_casadi_int_size") for p in tmp_path.rglob("hp_*.so")]
    assert sorted(own_unit) == [False, False, True, True]
    for method, ((q0, p0, n0), (q1, p1, n1)) in runs.items():
        assert n0 == n1 > 10, method
        np.testing.assert_array_equal(q0, q1)
        np.testing.assert_array_equal(p0, p1)


def test_an_unknown_output_kind_is_refused_by_name():
    """build_rhs_function refuses an ``outputs`` it does not know instead of building the plain RHS."""
    with pytest.raises(ValueError, match="outputs='jacobians'"):
        build_rhs_function(hp.load_robot("paper_2dof"), "pressure", outputs="jacobians")
