"""Warnings and option values on the command line (issue 24, B.9 and the exit-2 item).

A warning is one line ``hydropin: warning: TEXT`` (no Python source echo, no location), grouped per cause
with a count over a batch, hidden by ``-q``; a joint parked on its limit that sags a few µrad is not
warned about; a bad option value is a usage error (exit 2).
"""

from __future__ import annotations

import argparse
import dataclasses
import subprocess
import sys
import warnings

import numpy as np
import pinocchio as pin
import pytest
from conftest import erd_param

import hydropin as hp
from hydropin.apps.cli_support import WarningReport, run_main
from hydropin.model.loader import NOMINAL_LIMIT_MARGIN, default_nominal
from hydropin.results.validity import JOINT_LIMIT_SLACK, check_trajectory, limits


def _parser(body):
    p = argparse.ArgumentParser(prog="x")
    p.add_argument("-q", "--quiet", action="store_true")
    p.set_defaults(func=lambda args: body() or 0)
    return p


def _batch_warnings():
    for k in range(18):   # one cause on 18 designs: numbers differ, the check is the same
        hp.errors.warn(f"design {k}: cylinder 'cyl1' cavitates at t = {0.01 * k:.3g} s: p_head = {-2e5 - k:.4g} Pa")
    hp.errors.warn("robot 'paper_2dof': joint 'joint2' is outside its URDF limits")
    warnings.warn("invalid value encountered in multiply", RuntimeWarning, stacklevel=1)


def test_warnings_are_one_line_each_and_grouped_per_cause(capsys):
    assert run_main(_parser(_batch_warnings), []) == 0
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert all(line.startswith("hydropin: warning: ") for line in lines), err
    assert len(lines) == 4, err   # three causes, one count
    assert lines[0].startswith("hydropin: warning: design 0: cylinder 'cyl1' cavitates")
    assert "17 more like \"design 0: cylinder 'cyl1' cavitates" in err and "(18 in all)" in err
    assert "hydropin: warning: RuntimeWarning: invalid value" in err
    for echo in ("sys.exit", "warnings.warn", "HydropinWarning:", ".py:", "UserWarning"):
        assert echo not in err, err


def test_quiet_hides_every_warning(capsys):
    assert run_main(_parser(_batch_warnings), ["-q"]) == 0
    assert capsys.readouterr().err == ""


def test_distinct_texts_are_distinct_causes():
    report = WarningReport(stream=open("/dev/null", "w"))
    with report:
        hp.errors.warn("joint 'a' past its limit by 1e-3 rad")
        hp.errors.warn("joint 'b' past its limit by 1e-3 rad")
        hp.errors.warn("joint 'a' past its limit by 2.5e-3 rad")
    assert sorted(n for _, n in report.counts.values()) == [1, 2]
    report.stream.close()


def test_a_real_run_prints_hydropin_lines_only(tmp_path):
    """`hydropin simulate` in a subprocess: the rest-state residual warning as one line; -q: none."""
    args = [sys.executable, "-m", "hydropin", "simulate", "ur5", "--duration", "0.002", "--samples", "3",
            "--engine", "reference", "--method", "RK4", "--dt", "1e-4"]
    try:
        hp.load_robot("ur5")
    except hp.errors.HydropinError:
        pytest.skip("example-robot-data is not installed")
    res = subprocess.run(args, cwd=tmp_path, capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr
    warned = [line for line in res.stderr.splitlines() if "warning" in line.lower()]
    assert warned and all(line.startswith("hydropin: warning: ") for line in warned), res.stderr
    assert "sys.exit" not in res.stderr and "main())" not in res.stderr
    quiet = subprocess.run(args + ["-q"], cwd=tmp_path, capture_output=True, text=True, timeout=600)
    assert quiet.returncode == 0 and "warning" not in quiet.stderr.lower(), quiet.stderr


# ---------------------------------------------------------------- joint limits: a tolerance, and nominal postures
@pytest.fixture(scope="module")
def short(paper):
    return hp.simulate(paper, paper.rest_state(), 0.02, None, warn=False, t_eval=np.linspace(0, 0.02, 11))


@pytest.mark.parametrize("side", ["upper", "lower"])
def test_a_sag_of_microradians_past_a_limit_is_not_warned(paper, short, side):
    lo, hi = paper.model.lowerPositionLimit, paper.model.upperPositionLimit
    span = hi[1] - lo[1]
    for past, warned in ((1.6e-6, False), (0.5 * JOINT_LIMIT_SLACK * span, False),
                         (2.0 * JOINT_LIMIT_SLACK * span, True), (0.1, True)):
        q = short.q.copy()
        q[5:, 1] = hi[1] + past if side == "upper" else lo[1] - past
        moved = dataclasses.replace(short)
        moved.q = q
        msgs = [m for m in check_trajectory(paper, moved, warn=False) if "URDF limits" in m]
        assert bool(msgs) == warned, (past, msgs)
    assert limits(paper).q_high[1] == pytest.approx(hi[1] + JOINT_LIMIT_SLACK * span)


def _chain(lower: float, upper: float):
    model = pin.Model()
    jid = model.addJoint(0, pin.JointModelRY(), pin.SE3.Identity(), "j")
    model.appendBodyToJoint(jid, pin.Inertia.FromSphere(1.0, 0.1), pin.SE3.Identity())
    model.lowerPositionLimit[:] = lower
    model.upperPositionLimit[:] = upper
    return model


@pytest.mark.parametrize("lower,upper,expected", [
    (0.0, 0.04, 0.0 + NOMINAL_LIMIT_MARGIN * 0.04),        # a finger closed on its lower stop
    (-1.5707, 0.0, 0.0 - NOMINAL_LIMIT_MARGIN * 1.5707),   # Z1's gripper: closed on its upper stop
    (-1.0, 1.0, 0.0),                                     # 0 inside: kept
    (0.5, 1.5, 1.0),                                      # 0 outside: the midpoint
])
def test_default_nominal_is_not_on_a_limit(lower, upper, expected):
    q = default_nominal(_chain(lower, upper))
    assert q[0] == pytest.approx(expected) and lower < q[0] < upper


@pytest.mark.parametrize("name", [erd_param("panda_3cyl")])
def test_panda_fingers_start_inside_their_limits(name):
    robot = hp.load_robot(name)
    lo, hi = robot.model.lowerPositionLimit, robot.model.upperPositionLimit
    limited = np.isfinite(lo) & np.isfinite(hi) & (lo < hi)
    assert np.all((robot.q_nominal[limited] > lo[limited]) & (robot.q_nominal[limited] < hi[limited]))


# ---------------------------------------------------------------- bad option values: exit 2
@pytest.mark.parametrize("option", [
    ["--duration", "-1"], ["--duration", "nan"], ["--duration", "inf"], ["--duration", "x"], ["--rtol", "0"],
    ["--rtol=-1e-8"], ["--accuracy", "-1"], ["--method", "RK4", "--dt", "0"], ["--dt", "inf"],
])
def test_bad_option_values_are_usage_errors(option, capsys):
    from hydropin.apps.cli import main

    with pytest.raises(SystemExit) as exc:
        main(["simulate", "arm_1dof", *option])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    flag, value = option[-1].split("=") if "=" in option[-1] else option[-2:]
    assert f"argument {flag}" in err and value in err
