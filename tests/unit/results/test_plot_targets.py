"""`traj.plot` draws a controller's targets over the measured joints or cylinders (issue 24, D.18)."""

from __future__ import annotations

import numpy as np
import pytest

import hydropin as hp


def _run(paper, space, engine):
    q0 = paper.q_nominal
    if space == "joint":
        target = hp.targets.minimum_jerk(q0 + np.array([0.05, -0.03]), duration=0.05, t0=0.01)
    else:
        x0 = hp.cylinder_kinematics(paper, q0).x
        target = hp.targets.minimum_jerk(x0 + np.array([2e-3, -1e-3]), duration=0.05, t0=0.01)
    ctrl = hp.control.position(target, kp=2000.0 if space == "joint" else 200.0, space=space)
    return hp.simulate(paper, paper.rest_state(), 0.08, controller=ctrl, engine=engine, method="RK45",
                       rtol=1e-7, t_eval=np.linspace(0, 0.08, 41), warn=False)


def _dashed(ax):
    return {ln.get_label(): ln for ln in ax.get_lines() if ln.get_linestyle() == "--"}


@pytest.mark.parametrize("engine", ["reference", "compiled"])
@pytest.mark.parametrize("space", ["joint", "cylinder"])
def test_targets_are_drawn_over_what_they_control(paper, space, engine, tmp_path):
    tr = _run(paper, space, engine)
    assert tr.stats["target_space"] == space and len(tr.stats["target_channels"]) == tr.target.shape[1]
    loaded = hp.Trajectory.load(tr.save(tmp_path / "run.npz"))   # the channels travel with the file
    for traj in (tr, loaded):
        fig = traj.plot(robot=paper)
        axes = fig.axes
        panel = axes[0] if space == "joint" else next(a for a in axes if "piston x" in a.get_ylabel())
        dashed = _dashed(panel)
        names = tr.joint_names if space == "joint" else tr.cylinder_names
        assert sorted(dashed) == sorted(f"{n} target" for n in names), list(dashed)
        for k, n in enumerate(names):
            y = np.asarray(dashed[f"{n} target"].get_ydata())
            if space == "joint":
                ref = tr.target[:, k] - tr.q[0, k]
                scale = y[-1] / ref[-1]   # mrad or rad, as the measured curve
                assert scale in (1.0, 1e3)
                np.testing.assert_allclose(y, scale * ref, rtol=1e-9, atol=1e-12)
            else:
                np.testing.assert_allclose(y, 1e3 * tr.target[:, k], rtol=1e-9)
        import matplotlib.pyplot as plt

        plt.close(fig)


def test_no_targets_no_overlay(paper):
    tr = hp.simulate(paper, paper.rest_state(), 0.01, None, t_eval=np.linspace(0, 0.01, 5), warn=False)
    fig = tr.plot(robot=paper)
    assert all(not _dashed(ax) or "p+" in ax.get_ylabel() for ax in fig.axes)
