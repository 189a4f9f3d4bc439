"""Progress in simulated seconds with an ETA (issue 24, B.11)."""

from __future__ import annotations

import builtins
import io
import re
import sys
import time

import numpy as np
import pytest

import hydropin as hp
from hydropin import progress as progress_mod
from hydropin.progress import AUTO_DELAY, Progress

RAW_FLOAT = re.compile(r"\d\.\d{6,}")   # 0.1234567891: what a bar of raw floats shows


class _Captured:
    """stderr as pytest captures it, taken for a terminal."""

    def __init__(self, capsys):
        self.capsys, self.text = capsys, ""

    def getvalue(self) -> str:
        self.text += self.capsys.readouterr().err
        return self.text


@pytest.fixture
def stderr(capsys, monkeypatch):
    monkeypatch.setattr(sys.stderr, "isatty", lambda: True)
    return _Captured(capsys)


def _feed(bar, total=1.0, steps=7):
    for k in range(1, steps + 1):
        bar(total * k / steps * 0.9999999)
        time.sleep(0.06)


@pytest.mark.parametrize("total", [1.0, 0.05, 37.5])
def test_the_tqdm_bar_reads_simulated_seconds_and_an_eta(stderr, total):
    import tqdm  # noqa: F401 -- in the test extra (design): missing it is a failure
    bar = Progress("simulate arm", total, True, unit="s")
    _feed(bar, total)
    text = stderr.getvalue()
    bar.close()
    assert "s simulated" in text and "ETA" in text and "elapsed" in text, text
    assert f"/ {total:.4g} s simulated" in text and not RAW_FLOAT.search(text), text


@pytest.mark.parametrize("total", [1.0, 12.0])
def test_the_plain_report_without_tqdm_too(stderr, monkeypatch, total):
    real_import = builtins.__import__

    def no_tqdm(name, *args, **kw):
        if name == "tqdm":
            raise ImportError("no tqdm")
        return real_import(name, *args, **kw)

    monkeypatch.setattr(builtins, "__import__", no_tqdm)
    bar = Progress("simulate arm", total, True, unit="s")
    assert bar._bar is None
    bar._last = -1.0   # the first report at once
    bar(0.25 * total)
    text = stderr.getvalue()
    assert "25.0 %" in text and f"{0.25 * total:.4g} / {total:.4g} s simulated" in text and "ETA" in text, text
    assert progress_mod._clock(3725.0) == "1:02:05" and progress_mod._clock(65.0) == "01:05"


def test_left_to_the_terminal_it_waits_before_it_appears(stderr, monkeypatch):
    """enabled=None: on a terminal, after AUTO_DELAY seconds only (a short run shows nothing)."""
    import tqdm  # noqa: F401 -- in the test extra (design): missing it is a failure
    monkeypatch.setattr(sys.stderr, "isatty", lambda: True)
    bar = Progress("simulate arm", 1.0, None, unit="s")
    assert bar.enabled and bar.delay == AUTO_DELAY
    bar(0.5)
    bar.close()
    assert "simulated" not in stderr.getvalue()
    late = Progress("simulate arm", 1.0, True, unit="s", delay=0.2)
    late(0.1)
    assert "simulated" not in stderr.getvalue()
    time.sleep(0.3)
    late(0.6)
    late.close()
    assert "simulated" in stderr.getvalue()


def test_off_when_stderr_is_not_a_terminal(monkeypatch):
    monkeypatch.setattr(sys, "stderr", io.StringIO())
    bar = Progress("simulate arm", 1.0, None, unit="s")
    bar(0.5)
    assert not bar.enabled and sys.stderr.getvalue() == ""


def test_a_reference_run_shows_its_simulated_time(stderr):
    import tqdm  # noqa: F401 -- in the test extra (design): missing it is a failure
    robot = hp.load_robot("arm_1dof")
    tr = hp.simulate(robot, robot.rest_state(), 0.05, hp.inputs.step(1e-4), engine="reference", method="RK45",
                     progress=True, t_eval=np.linspace(0, 0.05, 3))
    assert tr.t[-1] == pytest.approx(0.05)
    assert "s simulated" in stderr.getvalue() and "/ 0.05 s simulated" in stderr.getvalue()


def test_a_compiled_run_shows_its_simulated_time_while_the_loop_runs(stderr):
    """The C loop writes the time it reached; a thread reads it while the loop runs (one call, no chunks)."""
    import tqdm  # noqa: F401 -- in the test extra (design): missing it is a failure
    robot = hp.load_robot("arm_1dof")
    duration = 0.4
    # a fixed step small enough for the loop to run for about a second: several reports of the thread
    tr = hp.simulate(robot, robot.rest_state(), duration, hp.inputs.step(1e-4), engine="compiled", method="RK4",
                     dt=2e-7, progress=True, t_eval=np.linspace(0, duration, 3))
    assert tr.t[-1] == pytest.approx(duration)
    text = stderr.getvalue()
    assert f"/ {duration:.4g} s simulated" in text and not RAW_FLOAT.search(text), text


def test_the_loop_reports_times_that_grow_to_the_end(monkeypatch):
    """The values the thread reads: increasing, inside the run, more than one, without a terminal."""
    from hydropin.engines.abi import Status
    from hydropin.engines.compiled import engine as compiled_engine
    from hydropin.engines.compiled.engine import BoundKernel, get_kernel
    from hydropin.simulation.preparation import initial_vector, make_representation, packed_params

    monkeypatch.setattr(compiled_engine, "PROGRESS_INTERVAL", 0.02)
    robot = hp.load_robot("arm_1dof")
    rep = make_representation(robot, "pressure", None)
    kernel = get_kernel(robot, rep)
    x0 = initial_vector(robot, robot.rest_state(), rep, "pressure", None)
    P = packed_params(robot, None)[None, :]
    seen = []
    loop = BoundKernel(kernel, "RK4", P, duration=0.2, dt=2e-7, rtol=1e-6, atol=np.full(robot.nx, 1e-9),
                       t_eval=np.array([0.0, 0.2]), inputs=hp.inputs.step(1e-4))
    t, X, stats, wall, _ = loop(x0[None, :], seen.append)
    assert stats[0].status == Status.OK and len(seen) >= 3, seen
    assert all(0.0 <= a <= b <= 0.2 + 1e-12 for a, b in zip(seen, seen[1:])), seen
    assert seen[-1] > 0.0
