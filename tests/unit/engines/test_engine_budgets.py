"""Every engine has budgets and stops cleanly: steps, output memory, wall clock, Ctrl-C in the C
loop, a non-finite first derivative, the exact time a piston leaves its stroke, and batches that
report a bad design per design (hardening issue, engine classes)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest

import hydropin as hp
from hydropin.errors import DesignError, OptionError, SimulationError, SimulationInterrupted

pytest.importorskip("casadi")
ENGINES = ["reference", "compiled"]
BIG = hp.inputs.step(1.0)   # full valve opening: cyl1 reaches its end cap after about 0.27 s


@pytest.mark.parametrize("engine", ENGINES)
@pytest.mark.parametrize("force", [(1e308, 0.0, 1e308), (-1e308, 0.0, -1e308)])
def test_non_finite_first_derivative_is_reported_at_once(paper, engine, force):
    start = time.perf_counter()
    with pytest.raises(SimulationError, match=r"not finite at t = 0.*not the step size"):
        hp.simulate(paper, paper.rest_state(), 0.5, None, engine=engine, external_force=force)
    assert time.perf_counter() - start < 20.0   # (it used to loop forever at t = nan)


@pytest.mark.parametrize("engine", ENGINES)
@pytest.mark.parametrize("case", [
    dict(method="RK4", duration=2000.0),                        # 2e8 steps
    dict(method="RK4", duration=1.0, dt=1e-9),                  # 1e9 steps
    dict(method="RK45", duration=1.0, max_step=1e-300),         # a step budget that can never be met
    dict(method="RK45", duration=1.0, max_step=1e-9, max_steps=1000),
])
def test_step_and_memory_budgets_are_checked_before_running(paper, engine, case):
    case = dict(case)
    duration = case.pop("duration")
    start = time.perf_counter()
    with pytest.raises(OptionError, match=r"(max_steps|GB, more than the .* budget)"):
        hp.simulate(paper, paper.rest_state(), duration, None, engine=engine, **case)
    assert time.perf_counter() - start < 5.0


@pytest.mark.parametrize("engine", ENGINES)
def test_a_batch_output_budget_counts_every_design(paper, engine):
    start = time.perf_counter()
    with pytest.raises(OptionError, match=r"3000 x 100000 samples.*GB, more than the"):
        hp.simulate_batch(paper, [{}] * 3000, duration=1.0, t_eval=np.linspace(0.0, 1.0, 100_000), engine=engine)
    assert time.perf_counter() - start < 5.0


def test_the_reference_grid_counts_in_the_memory_budget(paper):
    # 2e7 RK4 steps with two outputs: the compiled loop holds two samples, the Python loop the whole grid.
    with pytest.raises(OptionError, match=r"GB, more than the"):
        hp.simulate(paper, paper.rest_state(), 20.0, None, method="RK4", dt=1e-6, t_eval=[0.0, 20.0],
                    engine="reference")


@pytest.mark.parametrize("engine,dt", [("compiled", 1e-6), ("reference", 1e-5)])
def test_wall_clock_budget_stops_a_long_run(paper, engine, dt):
    start = time.perf_counter()
    with pytest.raises(SimulationInterrupted, match=r"interrupted at t = .*max_wall_time"):
        hp.simulate(paper, paper.rest_state(), 5.0, hp.inputs.sine(1e-4, 5.0), engine=engine, method="RK4", dt=dt,
                    t_eval=[0.0, 5.0], max_wall_time=0.3)
    assert time.perf_counter() - start < 3.0


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_a_signal_stops_the_compiled_loop_within_half_a_second(tmp_path, sig):
    """The C loop polls Python's signal wakeup pipe: Ctrl-C / SIGTERM act in milliseconds."""
    script = tmp_path / "long.py"
    script.write_text(textwrap.dedent("""
        import signal, sys, time
        import hydropin as hp
        if len(sys.argv) > 1:   # a SIGTERM handler, as a service would install
            signal.signal(signal.SIGTERM, lambda *a: (_ for _ in ()).throw(KeyboardInterrupt()))
        robot = hp.load_robot("paper_2dof")
        x0 = robot.rest_state()
        hp.simulate(robot, x0, 1e-3, None, engine="compiled", method="RK4", dt=1e-5)   # compile first
        print("ready", flush=True)
        try:
            hp.simulate(robot, x0, 40.0, hp.inputs.sine(1e-4, 5.0), engine="compiled", method="RK4", dt=1e-6,
                        t_eval=[0.0, 40.0])
        except KeyboardInterrupt:
            print("interrupted", time.perf_counter(), flush=True)
            sys.exit(3)
        print("finished", flush=True)
    """))
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    args = [sys.executable, str(script)] + (["handler"] if sig == signal.SIGTERM else [])
    proc = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    try:
        assert proc.stdout.readline().strip() == "ready"
        time.sleep(0.5)                      # well inside the 40 s (about 15 s of C) loop
        sent = time.perf_counter()
        proc.send_signal(sig)
        out, err = proc.communicate(timeout=30)
        took = time.perf_counter() - sent
    finally:
        proc.kill()
    assert proc.returncode == 3, (out, err)
    assert "interrupted" in out and "Traceback" not in err
    assert took < 1.5, f"the loop took {took:.2f} s to stop"   # 0.5 s to act, plus interpreter exit


def test_bytes_an_earlier_signal_left_in_the_wakeup_pipe_do_not_stop_the_next_run(paper):
    """A signal that arrived after a loop finished leaves its byte in the process's wakeup pipe: the next run
    drains it first and runs to its end; a forked child makes a pipe of its own."""
    from hydropin.engines.compiled import engine

    x0 = paper.rest_state()
    hp.simulate(paper, x0, 1e-3, None, engine="compiled", method="RK4", dt=1e-4)
    (r, w), _ = engine._wake_pipe()
    os.write(w, b"\x02" * 300)   # more than one read of 256 takes
    traj = hp.simulate(paper, x0, 1e-3, None, engine="compiled", method="RK4", dt=1e-4)
    assert traj.stats["steps"] == 10
    with pytest.raises(BlockingIOError):
        os.read(r, 1)
    if hasattr(os, "fork"):
        rd, wr = os.pipe()
        pid = os.fork()
        if pid == 0:   # pragma: no cover - the child reports through the pipe
            os.write(wr, b"1" if engine._wake_pipe()[0] != (r, w) else b"0")
            os._exit(0)
        os.waitpid(pid, 0)
        assert os.read(rd, 1) == b"1"
        os.close(rd)
        os.close(wr)
        assert engine._wake_pipe()[0] == (r, w)


def test_reference_engine_reports_the_real_stroke_exit_time(paper_no_stops):
    """An event gives the exit time, not the next output sample (the compiled loop checks every step)."""
    paper = paper_no_stops   # leaving the stroke is an error only without end stops
    x0 = paper.rest_state()
    with pytest.raises(SimulationError, match=r"left its stroke at t = ([0-9.]+) s") as ref:
        hp.simulate(paper, x0, 0.5, BIG, method="RK45", rtol=1e-8, t_eval=[0.0, 0.25, 0.5], engine="reference")
    with pytest.raises(SimulationError, match=r"left its stroke at t = ([0-9.]+) s") as comp:
        hp.simulate(paper, x0, 0.5, BIG, method="RK45", rtol=1e-8, engine="compiled", t_eval=[0.0, 0.25, 0.5])
    import re

    t_ref = float(re.search(r"left its stroke at t = ([0-9.]+) s", str(ref.value)).group(1))
    t_comp = float(re.search(r"left its stroke at t = ([0-9.]+) s", str(comp.value)).group(1))
    assert 0.25 < t_ref < 0.5 and abs(t_ref - t_comp) < 2e-3, (t_ref, t_comp)
    # The event's time is where |x| = L/2: just before it the piston is inside, at it on the cap.
    tr = hp.simulate(paper, x0, t_ref * (1 - 1e-6), BIG, method="RK45", rtol=1e-10, engine="reference")
    half = 0.5 * paper.cylinders[0].stroke
    assert half * 0.999 < np.abs(tr.x[-1, 0]) < half


@pytest.mark.parametrize("engine", ENGINES)
def test_an_invalid_design_is_reported_per_design(paper, engine):
    designs = [{}, {"cyl1": {"head_area": 8e-4}}, {"cyl2": {"cap_area": 7.2e-4}}, {"cyl9": {"stroke": 0.1}}]
    kw = dict(duration=0.02, inputs=hp.inputs.sine(5e-4, 20.0), rtol=1e-7, engine=engine)
    res = hp.simulate_batch(paper, designs, on_failure="nan", **kw)
    assert list(res.status) == [0, -8, 0, -8]
    assert "design 1" in res.failures[1] and "head_area" in res.failures[1]
    assert "design 3" in res.failures[3] and "cyl9" in res.failures[3]
    assert res.failures[0] is None and res.failures[2] is None
    assert np.all(np.isnan(res.states[1])) and np.all(np.isfinite(res.states[[0, 2]]))
    single = hp.simulate(paper, paper.rest_state(), 0.02, kw["inputs"], rtol=1e-7, engine=engine, t_eval=res.t)
    np.testing.assert_allclose(res.q[0], single.q, atol=1e-9)
    with pytest.raises(DesignError, match=r"design 1 .*head_area"):
        hp.simulate_batch(paper, designs, **kw)


def test_compiled_engine_refuses_a_robot_without_cylinders_clearly(paper):
    import dataclasses

    bare = dataclasses.replace(paper, cylinders=())
    with pytest.raises(OptionError, match=r"no cylinders; engine='compiled' needs at least one"):
        hp.simulate(bare, np.zeros(bare.nx), 0.01, None, engine="compiled")
    tr = hp.simulate(bare, np.zeros(bare.nx), 0.01, None, engine="reference")   # falls under gravity
    assert np.all(np.isfinite(tr.q)) and np.abs(tr.q[-1] - tr.q[0]).max() > 0


@pytest.mark.parametrize("engine", ENGINES)
def test_stats_separate_the_time_loop_from_the_whole_call(paper, engine):
    tr = hp.simulate(paper, paper.rest_state(), 0.01, hp.inputs.sine(1e-3, 30.0), engine=engine)
    _, _, raw = hp.simulate(paper, paper.rest_state(), 0.01, None, engine=engine, raw=True)
    for st in (tr.stats, raw):
        assert 0.0 < st["wall_time"] < st["call_time"], st
