"""`spool_limit` is a command limit, not a spool stop (issue 24, C.14; docs/circuits.md §2).

The clip acts before the spool dynamics: a first-order spool never passes the limit, and a second-order
spool with damping ζ < 1 overshoots it after a step by the step response's exp(−πζ/√(1−ζ²)) (4.6 % at the
default ζ = 0.7), in both engines. The overshoot is computed here from the second-order step response, not
read from the library.
"""

from __future__ import annotations

import numpy as np
import pytest

import hydropin as hp

LIMIT = 2e-4   # [m]


def _spool_peak(robot, engine):
    """Largest spool travel [m] after a command step 10x past the limit."""
    tr = hp.simulate(robot, robot.rest_state(), 0.06, hp.inputs.step([10 * LIMIT, -10 * LIMIT]), engine=engine,
                     method="RK45", rtol=1e-10, t_eval=np.linspace(0, 0.06, 6001))
    return np.max(np.abs(tr.spool), axis=0)


@pytest.mark.parametrize("engine", ["reference", "compiled"])
@pytest.mark.parametrize("damping", [0.4, 0.7])
def test_second_order_spool_overshoots_the_command_limit(engine, damping):
    robot = hp.load_robot("paper_2dof")
    for name in robot.cylinder_names:
        robot = robot.replace_cylinder(name, spool_frequency=200.0, spool_damping=damping, spool_limit=LIMIT)
    overshoot = np.exp(-np.pi * damping / np.sqrt(1.0 - damping ** 2))
    np.testing.assert_allclose(_spool_peak(robot, engine), LIMIT * (1.0 + overshoot), rtol=1e-4)


@pytest.mark.parametrize("engine", ["reference", "compiled"])
def test_first_order_and_critically_damped_spools_stay_within_it(engine):
    robot = hp.load_robot("paper_2dof")
    variants = []
    for spool in ({"spool_time_constant": 2e-3}, {"spool_frequency": 200.0, "spool_damping": 1.0}):
        r = robot
        for name in robot.cylinder_names:
            r = r.replace_cylinder(name, spool_limit=LIMIT, **spool)
        variants.append(r)
    for r in variants:
        peak = _spool_peak(r, engine)
        assert np.all(peak <= LIMIT * (1 + 1e-9)) and np.all(peak > 0.999 * LIMIT), peak
