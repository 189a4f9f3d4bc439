"""End stops damped from the moving mass by default (issue 24, C.14): the derived damping against an
independent moving mass (finite differences of the pin-to-pin length and Pinocchio's CRBA), the
restitution of an impact on the default stop against the old fixed damping, and the rules that keep
files and design tables exact (a derived value is left out; a given one is kept)."""
from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pinocchio as pin
import pytest
from scipy.integrate import solve_ivp

import hydropin as hp
from hydropin.physics import hydraulics

ROBOTS = ["arm_1dof", "paper_2dof", "excavator_3dof", "hyq_floating"]


def pin_length(model, data, q, c) -> float:
    """Pin-to-pin length [m] at q, from Pinocchio's placements alone."""
    pin.forwardKinematics(model, data, q)
    world = [np.asarray(p, dtype=float) if j == 0 else data.oMi[j].act(np.asarray(p, dtype=float))
             for j, p in ((c.base_joint, c.base_point_joint), (c.rod_joint, c.rod_point_joint))]
    return float(np.linalg.norm(world[1] - world[0]))


def independent_masses(robot) -> np.ndarray:
    """m_i = 1 / (g_i M⁻¹ g_iᵀ), g by central differences of the length along each velocity direction."""
    model, q = robot.model, robot.q_nominal
    data = model.createData()
    h = 1e-6
    g = np.zeros((robot.m, model.nv))
    for k in range(model.nv):
        dv = np.zeros(model.nv)
        dv[k] = h
        qp, qm = pin.integrate(model, q, dv), pin.integrate(model, q, -dv)
        for i, c in enumerate(robot.cylinders):
            g[i, k] = (pin_length(model, data, qp, c) - pin_length(model, data, qm, c)) / (2 * h)
    mass = pin.crba(model, data, q)
    mass = np.triu(mass) + np.triu(mass, 1).T
    return 1.0 / np.einsum("ij,ji->i", g, np.linalg.solve(mass, g.T))


@pytest.mark.parametrize("name", ROBOTS)
def test_default_damping_is_critical_for_the_moving_mass(name):
    robot = hp.load_robot(name)
    masses = independent_masses(robot)
    k = robot.params.end_stop_stiffness
    np.testing.assert_allclose(robot.params.end_stop_damping, 2.0 * np.sqrt(k * masses), rtol=1e-6)
    # the default design's table and file leave the derived number out (old digests, exact reloads)
    assert all("end_stop_damping" not in row for row in robot.design_table()["cylinders"])


def restitution(mass: float, params, speed: float) -> float:
    """Rebound speed over impact speed of a mass hitting hydropin's end stop (its force law) at ``speed``."""
    half = 0.5 * float(params.stroke)

    def rhs(_t, y):
        return [y[1], float(hydraulics.end_stop_force(np, params, np.array(y[0]), np.array(y[1]))) / mass]

    def leaves(_t, y):
        return y[0] - half + 1e-12
    leaves.terminal, leaves.direction = True, -1
    period = np.sqrt(mass / float(params.end_stop_stiffness))
    sol = solve_ivp(rhs, [0.0, 200 * period], [half, speed], events=leaves, rtol=1e-10, atol=1e-14,
                    max_step=period / 50)
    assert sol.status == 1, "the mass never left the stop"
    return -sol.y[1, -1] / speed


@pytest.mark.parametrize("name", ["paper_2dof", "excavator_3dof"])
@pytest.mark.parametrize("speed", [0.1, 0.5, 1.0])
def test_an_impact_on_the_default_stop_barely_rebounds(name, speed):
    robot = hp.load_robot(name)
    mass = independent_masses(robot)
    for i, c in enumerate(robot.cylinders):
        stop = SimpleNamespace(stroke=c.stroke, end_stop_stiffness=c.end_stop_stiffness,
                               end_stop_damping=c.end_stop_damping, end_stop_transition=c.end_stop_transition)
        old = SimpleNamespace(**{**vars(stop), "end_stop_damping": 1e4, "end_stop_transition": 1e-4})
        e_new, e_old = restitution(mass[i], stop, speed), restitution(mass[i], old, speed)
        assert 0.0 <= e_new < 0.25, (c.name, e_new)
        assert e_old > e_new + 0.2   # what the fixed 1e4 N·s/m (and 0.1 mm ramp) gave: a bouncing piston


def test_given_damping_is_kept_and_none_derives_again(tmp_path):
    robot = hp.load_robot("paper_2dof")
    derived = robot.params.end_stop_damping.copy()
    given = robot.replace_cylinder("cyl1", end_stop_damping=1e4)
    assert given.params.end_stop_damping[0] == 1e4 and given.params.end_stop_damping[1] == derived[1]
    assert given.design_table()["cylinders"][0]["end_stop_damping"] == 1e4
    back = hp.load_robot(given.save_sidecar(tmp_path / "given.hydro.toml"))
    np.testing.assert_array_equal(back.params.end_stop_damping, given.params.end_stop_damping)
    again = given.replace_cylinder("cyl1", end_stop_damping=None)
    np.testing.assert_array_equal(again.params.end_stop_damping, derived)
    # the critical damping grows with the square root of the stop's stiffness
    stiff = robot.replace_cylinder("cyl1", end_stop_stiffness=4.0 * robot.cylinders[0].end_stop_stiffness,
                                   end_stop_damping=None)
    assert stiff.params.end_stop_damping[0] == pytest.approx(2.0 * derived[0], rel=1e-12)


def test_moved_pins_keep_the_number_and_reload_exactly(tmp_path):
    robot = hp.load_robot("paper_2dof")
    moved = robot.replace_cylinder("cyl2", rod_point=np.add(robot.cylinders[1].rod_point, [0.01, 0.0, 0.0]))
    np.testing.assert_array_equal(moved.params.end_stop_damping, robot.params.end_stop_damping)
    # the moved design would derive another number, so its table and file give the kept one
    assert "end_stop_damping" in moved.design_table()["cylinders"][1]
    back = hp.load_robot(moved.save_sidecar(tmp_path / "moved.hydro.toml"))
    np.testing.assert_array_equal(back.params.end_stop_damping, moved.params.end_stop_damping)
    assert back.design_fingerprint() == moved.design_fingerprint()


@pytest.mark.parametrize("name", ["excavator_3dof", "hyq_floating"])
def test_a_cylinders_number_does_not_depend_on_the_others_derived_with_it(name):
    """A file that gives some dampings derives the others alone: the same bits as all derived together
    (else a saved design reloads with another number and another fingerprint)."""
    from hydropin.model.stops import derived_damping

    robot = hp.load_robot(name)
    together = derived_damping(robot.model, robot.q_nominal, robot.cylinders)
    for i, c in enumerate(robot.cylinders):
        alone = derived_damping(robot.model, robot.q_nominal, [c])
        assert alone[0] == together[i]
