"""Booleans are not numbers (issue 24, Low): numpy reads True as 1.0, so a flag passed where a vector or
a pressure belongs would run silently. Every vector that goes through the door's check is refused with
a message naming it, in every spelling (a bool, a bool array, a list holding one)."""
from __future__ import annotations

import numpy as np
import pytest

import hydropin as hp
from hydropin.errors import HydropinError
from hydropin.physics.kinematics import checked_vector


@pytest.mark.parametrize("value", [True, np.bool_(False), [True, 0.1], (0.0, False), np.array([True, False]),
                                   [[0.0], [True]]])
def test_checked_vector_refuses_booleans(value):
    with pytest.raises(HydropinError, match=r"`q`.*boolean"):
        checked_vector(value, 2, "q")


@pytest.mark.parametrize("value", [[1.0, 2], np.zeros(2), (0, 1), np.array([1, 2], dtype=np.int64)])
def test_numbers_still_pass(value):
    np.testing.assert_array_equal(checked_vector(value, 2, "q"), np.asarray(value, dtype=float))


def test_state_and_run_doors_refuse_booleans():
    robot = hp.load_robot("paper_2dof")
    pump = robot.with_fluid(pump_flow=1e-4)
    with pytest.raises(HydropinError, match="p_supply.*boolean"):
        pump.state(pump.q_nominal, p_supply=True)
    with pytest.raises(HydropinError, match="boolean"):
        robot.state([True, False])
    with pytest.raises(HydropinError, match="boolean"):
        hp.simulate(robot, robot.rest_state(), 0.01, external_force=[True, 0.0, 0.0])
