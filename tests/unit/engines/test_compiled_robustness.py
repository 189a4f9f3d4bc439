"""Robustness of the compiled engine: the binary cache, bad inputs, failures during the run.

- The kernel cache survives damaged files (garbage, truncation), concurrent cold builds by two
  processes, and an unwritable cache folder (falls back to a temp folder with a warning).
- Failures report what, when and which cylinder: a piston leaving its stroke is a SimulationError
  naming the time and the cylinder on every method (and in the casadi fallback), never a silently
  returned trajectory; ``on_failure="nan"`` rows say why; max_steps exhaustion names the fix.
- Invalid designs (NaN, unknown cylinder or field) are a DesignError naming the design, before
  any run.
"""

from __future__ import annotations

import dataclasses
import importlib
import os
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("casadi")

import hydropin as hp
from hydropin.engines.compiled import codegen as _codegen
from hydropin.engines.compiled import engine as ce
from hydropin.engines.compiled import kernel_cache as _kernel_cache
from hydropin.engines.compiled import symbolic as _casadi_model
from hydropin.engines.compiled.derived import evaluator_key
from hydropin.engines.compiled.rhs import topology_key
from hydropin.errors import DesignError, SimulationError
from hydropin.simulation.simulate import initial_vector, simulate_compiled

needs_cc = pytest.mark.skipif(_codegen.find_compiler() is None, reason="no C compiler")
REPO = Path(__file__).resolve().parents[3]

#: a child process: one short compiled run of paper_2dof (RHS kernel + derived evaluator), prints
#: the kernel provenance and a checksum of the states.
CHILD = textwrap.dedent("""
    import warnings, numpy as np, hydropin as hp
    warnings.simplefilter("always")
    robot = hp.load_robot("paper_2dof")
    tr = hp.simulate(robot, robot.rest_state(), 0.01, hp.inputs.sine(1e-3, 300.0), engine="compiled",
                     method="RK4", dt=1e-4)
    print("KERNEL", tr.stats["kernel"])
    # the force needs the derived-quantity evaluator (the pressure form's pressures are state columns)
    print("SUM %.17g" % float(np.sum(tr.q) + np.sum(tr.p_cap) * 1e-9 + np.sum(tr.force) * 1e-9))
""")


def _child_env(cache: Path) -> dict:
    env = dict(os.environ, HYDROPIN_CACHE_DIR=str(cache), PYTHONWARNINGS="always")
    env["PYTHONPATH"] = os.pathsep.join([str(REPO), env.get("PYTHONPATH", "")])
    return env


def _run_child(cache: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", CHILD], env=_child_env(cache), capture_output=True, text=True,
                          timeout=300)


def _paper_kernel_files(paper) -> tuple[str, str]:
    topo = topology_key(paper, "pressure", with_external_force=False)
    return (f"hp_{_codegen.kernel_key(topo, 'rhs')}.so", f"hp_eval_{evaluator_key(paper, 'pressure')}.so")


@pytest.fixture
def fresh_caches(monkeypatch):
    """Empty the in-process kernel caches (before and after the test), with hp.simulate's kept set-ups,
    which hold their bound kernels (restored afterwards by monkeypatch)."""
    ce.KERNELS.clear()
    _codegen.LIBRARIES.clear()
    importlib.import_module("hydropin.simulation.simulate").SETUPS.clear()
    monkeypatch.setattr(_kernel_cache, "_checked_dirs", {})
    monkeypatch.setattr(_kernel_cache, "_warned_dirs", set())
    yield
    ce.KERNELS.clear()
    _codegen.LIBRARIES.clear()


# --------------------------------------------------------------------------- the binary cache
@needs_cc
def test_damaged_cached_kernels_are_detected_and_rebuilt(paper, tmp_path):
    # Warm kernels from the user cache, copied into a private cache, then damaged two ways.
    _ = hp.simulate(paper, paper.rest_state(), 0.001, engine="compiled", method="RK4", dt=1e-4).x  # the evaluator too
    rhs_name, eval_name = _paper_kernel_files(paper)
    cache = tmp_path / "cache"
    (cache / "compiled").mkdir(parents=True)
    for name in (rhs_name, eval_name):
        shutil.copy(_kernel_cache.cache_dir() / name, cache / "compiled" / name)
    reference = _run_child(cache)
    assert reference.returncode == 0, reference.stderr
    assert "KERNEL disk" in reference.stdout                     # the copies are valid cache hits
    rhs, ev = cache / "compiled" / rhs_name, cache / "compiled" / eval_name
    rhs.write_bytes(b"not a shared library\n" * 50)              # garbage
    data = ev.read_bytes()
    ev.write_bytes(data[: len(data) // 2])                      # truncated
    res = _run_child(cache)
    assert res.returncode == 0, res.stderr                       # no OSError, no crash
    assert "KERNEL built" in res.stdout
    assert res.stderr.count("rebuilding it") == 2, res.stderr
    assert rhs_name in res.stderr and eval_name in res.stderr
    assert res.stdout.split("SUM")[1] == reference.stdout.split("SUM")[1]
    assert _kernel_cache._intact(rhs) and _kernel_cache._intact(ev)


@needs_cc
def test_two_processes_building_one_kernel_on_a_cold_cache(tmp_path):
    cache = tmp_path / "cold"
    env = _child_env(cache)
    procs = [subprocess.Popen([sys.executable, "-c", CHILD], env=env, stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True) for _ in range(2)]
    outs = [p.communicate(timeout=300) for p in procs]
    for p, (_out, err) in zip(procs, outs):
        assert p.returncode == 0, err
    sums = [out.split("SUM")[1] for out, _ in outs]
    assert sums[0] == sums[1]
    libs = sorted((cache / "compiled").glob("hp_*.so"))
    assert len(libs) == 2 and all(_kernel_cache._intact(so) for so in libs)   # one kernel + one evaluator
    # no half-written temporaries left behind
    assert not [p for p in (cache / "compiled").iterdir() if p.is_dir()]


@needs_cc
def test_a_file_system_without_flock_builds_unlocked(tmp_path, monkeypatch):
    """Cluster file systems without flock (Lustre without -o flock: ENOLCK) must not stop a build."""
    import errno
    import fcntl

    def no_flock(fd, op):
        raise OSError(errno.ENOLCK, "No locks available")

    monkeypatch.setattr(fcntl, "flock", no_flock)
    entered = []
    with _kernel_cache._build_lock(tmp_path / "hp_x.so"):
        entered.append(True)
    assert entered == [True]


def test_unwritable_cache_dir_falls_back_to_temp_with_a_warning(paper, tmp_path, monkeypatch, fresh_caches):
    blocker = tmp_path / "a_file"
    blocker.write_text("in the way")
    monkeypatch.setenv("HYDROPIN_CACHE_DIR", str(blocker / "sub"))   # cannot be created, even by root
    monkeypatch.setattr(_kernel_cache.tempfile, "gettempdir", lambda: str(tmp_path / "tmp"))
    with pytest.warns(RuntimeWarning, match=r"not writable; using .*hydropin-cache"):
        tr = hp.simulate(paper, paper.rest_state(), 0.001, engine="compiled", method="RK4", dt=1e-4)
    assert np.all(np.isfinite(tr.q))
    assert list((tmp_path / "tmp").glob("hydropin-cache-*/compiled/hp_*.so"))


def test_unloadable_library_is_a_hydropin_error_naming_the_file(tmp_path):
    bad = tmp_path / "hp_bad.so"
    bad.write_bytes(b"\x7fELF garbage")
    with pytest.raises(SimulationError, match=r"hp_bad\.so.*delete the file"):
        _codegen.CompiledKernel(bad, 2, 1, 3)


# --------------------------------------------------------------------------- failures in the run
BIG = hp.inputs.step(1.0)   # full valve opening: cyl1 reaches its end cap after ~0.27 s


@needs_cc
@pytest.mark.parametrize("method,representation", [("RK4", "pressure"), ("ABM4", "pressure"), ("RK45", "pressure"),
                                                   ("RK23", "pressure"), ("ROS23", "pressure"), ("RK45", "casimir")])
def test_piston_leaving_its_stroke_is_an_error_naming_time_and_cylinder(paper_no_stops, method, representation):
    paper = paper_no_stops   # leaving the stroke is an error only without end stops
    kw = dict(duration=1.0, inputs=BIG, engine="compiled", method=method, representation=representation,
              dt=1e-5, rtol=1e-6)
    with pytest.raises(SimulationError, match=r"stopped at t = 0\.2\d+ s: cylinder 'cyl1' left its stroke") as info:
        hp.simulate(paper, paper.rest_state(), **kw)
    t_stop = float(str(info.value).split("t = ")[1].split(" s")[0])
    # just before that time the run is fine and the piston is near (not past) its end cap
    kw["duration"] = 0.98 * t_stop
    tr = hp.simulate(paper, paper.rest_state(), **kw)
    half = 0.5 * paper.cylinders[0].stroke
    assert 0.9 * half < np.max(np.abs(tr.x[:, 0])) < half


def test_piston_leaving_its_stroke_in_the_casadi_fallback(paper_no_stops, recwarn):
    paper = paper_no_stops   # leaving the stroke is an error only without end stops
    y0 = initial_vector(paper, paper.rest_state(), "pressure")
    with pytest.raises(SimulationError, match=r"stopped at t = 0\.2\d+ s: cylinder 'cyl1' left its stroke"):
        simulate_compiled(paper, y0, duration=0.5, inputs=BIG, method="RK4", dt=1e-4, compiler="none",
                             t_eval=np.linspace(0, 0.5, 51), raw=True)


@needs_cc
def test_batch_on_failure_nan_says_why_per_row(paper_no_stops):
    paper = paper_no_stops   # leaving the stroke is an error only without end stops
    slow = {"all": {"flow_coefficient": 0.1 * paper.cylinders[0].flow_coefficient}}
    res = hp.simulate_batch(paper, [{}, slow], inputs=BIG, duration=0.5, on_failure="nan")
    assert res.status.tolist() == [-6, 0]
    assert res.failures[1] is None
    assert "design 0" in res.failures[0] and "cylinder 'cyl1' left its stroke" in res.failures[0]
    assert 0.2 < res.t_stop[0] < 0.3 and res.t_stop[1] == 0.5
    after = res.t > res.t_stop[0]
    assert np.all(np.isnan(res.states[0, after])) and np.all(np.isfinite(res.states[0, ~after]))
    assert np.all(np.isfinite(res.states[1]))
    with pytest.raises(SimulationError, match=r"design 0.*left its stroke"):
        hp.simulate_batch(paper, [{}, slow], inputs=BIG, duration=0.5)


@needs_cc
def test_max_steps_exhaustion_names_the_fix(paper):
    with pytest.raises(SimulationError, match=r"stopped at t = .*\(max_steps\).*raise `max_steps`"):
        hp.simulate(paper, paper.rest_state(), 0.1, hp.inputs.sine(1e-3, 300.0), engine="compiled", max_steps=10)


def test_fixed_step_grid_longer_than_max_steps_is_refused_before_running(paper):
    with pytest.raises(SimulationError, match=r"needs 1000 steps .* max_steps = 10"):
        hp.simulate(paper, paper.rest_state(), 0.01, engine="compiled", method="RK4", dt=1e-5, max_steps=10)


# --------------------------------------------------------------------------- invalid designs
@pytest.mark.parametrize("design,match", [
    ({"cyl1": {"cap_area": float("nan")}}, r"design 1 .*cap_area"),
    ({"cyl1": {"base_point": (np.inf, 0.0, 0.0)}}, r"design 1 .*base_point"),
    ({"fluid": {"supply_pressure": float("nan")}}, r"design 1 .*supply_pressure"),
    ({"cylX": {"cap_area": 1e-3}}, r"design 1 .*no cylinder 'cylX'"),
    ({"cyl1": {"cap_aera": 1e-3}}, r"design 1 .*cap_aera"),
])
def test_invalid_designs_are_design_errors_naming_the_design(paper, design, match):
    with pytest.raises(DesignError, match=match):
        hp.simulate_batch(paper, [{}, design], duration=0.01)


def test_non_finite_parameters_that_bypass_the_robot_checks_are_refused(paper):
    from hydropin.errors import ModelError

    with pytest.raises(ModelError, match=r"`joint_damping` must be finite"):   # every Robot is checked now
        dataclasses.replace(paper, joint_damping=np.array([np.nan, 1.0]))
    broken = dataclasses.replace(paper)
    object.__setattr__(broken, "joint_damping", np.array([np.nan, 1.0]))    # bypassing even that
    y0 = initial_vector(paper, paper.rest_state(), "pressure")
    with pytest.raises(DesignError, match=r"joint_damping\[0\].*finite"):
        simulate_compiled(broken, y0, duration=0.01, method="RK4", dt=1e-4, raw=True)
    with pytest.raises(DesignError, match=r"design 1.*joint_damping\[0\]"):
        hp.simulate_batch(paper, [paper, broken], duration=0.01)


# --------------------------------------------------------------------------- per-call work
def test_model_fingerprint_is_memoised_per_model_and_sees_in_place_edits(paper, monkeypatch):
    import pinocchio as pin

    calls = []
    full = _casadi_model._full_fingerprint
    monkeypatch.setattr(_casadi_model, "_full_fingerprint", lambda m: calls.append(1) or full(m))
    model = pin.Model(paper.model)   # a private copy: edited below
    fp = _casadi_model.model_fingerprint(model)
    assert fp == full(paper.model) and len(calls) == 1
    for _ in range(3):
        assert _casadi_model.model_fingerprint(model) == fp
    assert len(calls) == 1
    inertia = model.inertias[1]
    inertia.mass = inertia.mass * 1.5
    model.inertias[1] = inertia
    assert _casadi_model.model_fingerprint(model) != fp
    assert len(calls) == 2


@needs_cc
def test_a_warm_compiled_call_does_not_recompute_the_model_fingerprint(paper, monkeypatch):
    kw = dict(engine="compiled", method="RK4", dt=1e-4)
    hp.simulate(paper, paper.rest_state(), 0.001, **kw)
    calls = []
    full = _casadi_model._full_fingerprint
    monkeypatch.setattr(_casadi_model, "_full_fingerprint", lambda m: calls.append(1) or full(m))
    hp.simulate(paper, paper.rest_state(), 0.001, **kw)
    assert calls == []


@pytest.mark.parametrize("option,value", [("first_step", -1e-3), ("first_step", float("nan")), ("first_step", 1.0),
                                          ("max_steps", 0), ("max_steps", 1.5), ("max_steps", True)])
def test_bad_step_controls_are_refused_not_ignored(paper, option, value):
    with pytest.raises(SimulationError, match=f"`{option}` must be"):
        hp.simulate(paper, paper.rest_state(), 0.01, engine="compiled", **{option: value})


def test_every_generator_module_is_in_the_cache_key():
    # An edit of any module that shapes a generated binary must give new cache keys (no stale .so).
    # The physics is written once (hydropin/physics) and the generator and C loop live in hydropin/engines:
    # every file under both is hashed, kinematics.py included.
    pkg = Path(hp.__file__).parent
    hashed = {p.relative_to(pkg).as_posix() for p in _codegen.generator_files()}
    for layer in ("physics", "engines"):
        on_disk = {p.relative_to(pkg).as_posix() for p in (pkg / layer).rglob("*")
                   if p.suffix in (".py", ".c", ".h") and p.is_file()}
        assert on_disk and on_disk <= hashed
    assert {"physics/kinematics.py", "physics/schema.py", "engines/compiled/c/hp_driver.c",
            "engines/abi.py"} <= hashed   # abi.py: the table hp_abi.h is generated from


def test_fallback_adaptive_solver_failure_is_a_simulation_error(paper_no_stops, recwarn):
    paper = paper_no_stops   # leaving the stroke is an error only without end stops
    # CVODES gives up at the end cap: a SimulationError with the time, not casadi's RuntimeError.
    y0 = initial_vector(paper, paper.rest_state(), "pressure")
    with pytest.raises(SimulationError, match=r"(left its stroke|CVODES\) failed for 'paper_2dof'.*end cap)"):
        simulate_compiled(paper, y0, duration=0.4, inputs=BIG, method="RK45", compiler="none",
                             t_eval=np.linspace(0, 0.4, 41), raw=True, max_steps=20_000)
