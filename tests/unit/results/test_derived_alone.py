"""Each derived array read alone equals the all-at-once evaluation, bit for bit (issue 25, item 2).

A trajectory returned by ``hp.simulate`` computes a derived array on first access: the pressure form's
pressures from the state columns, the compiled engine's other arrays each from one shared evaluation of the
generated outputs. Every field read first, on its own fresh trajectory, must equal the one of a trajectory
whose arrays were all computed together (``Derived.compute``), in the pressure and Casimir forms and with
every circuit effect on (and LuGre friction, whose bristles enter the energy).
"""

from __future__ import annotations

import dataclasses
import warnings

import numpy as np
import pytest

import hydropin as hp
from hydropin.results.trajectory import METADATA_FIELDS, STATE_FIELDS, Trajectory

FIELDS = [f.name for f in dataclasses.fields(Trajectory)
          if f.name not in STATE_FIELDS and f.name not in METADATA_FIELDS]


def _every_effect(name: str):
    """``name`` with leakage, first-order spools, Coulomb/Stribeck friction, underlap, a pump supply with
    relief and accumulator, and cavitation."""
    robot = hp.load_robot(name)
    for cyl in robot.cylinder_names:
        robot = robot.replace_cylinder(cyl, internal_leakage=2e-14, external_leakage=5e-15, spool_time_constant=2e-3,
                                       coulomb_friction=50.0, static_friction=80.0, underlap=5e-5)
    ps = robot.fluid.supply_pressure
    return robot.with_fluid(pump_flow=4e-7, relief_pressure=1.02 * ps, accumulator_volume=1e-4,
                            accumulator_precharge=0.6 * ps, vapour_pressure=-9e4, cavitation_width=1e5)


def _controlled():
    """paper_2dof under a joint-space position PID (commands applied, targets kept)."""
    robot = hp.load_robot("paper_2dof")
    ctrl = hp.control.position(hp.targets.constant(robot.q_nominal + 0.05), kp=[40.0, 25.0], ki=[8.0, 0.0],
                               kd=[0.05, 0.02], space="joint")
    return robot.with_controller(ctrl)


CASES = {
    "paper_2dof-pressure": (lambda: hp.load_robot("paper_2dof"), "pressure", hp.inputs.sine(1e-3, 20.0)),
    "paper_2dof-controller": (_controlled, "pressure", None),
    "paper_2dof-external_force": (lambda: hp.load_robot("paper_2dof"), "pressure", hp.inputs.sine(1e-3, 20.0),
                                  {"external_force": [5.0, 0.0, -20.0]}),
    "paper_2dof-casimir": (lambda: hp.load_robot("paper_2dof"), "casimir", hp.inputs.sine(1e-3, 20.0)),
    "paper_2dof-lugre": (lambda: hp.load_robot("paper_2dof").replace_cylinder(
        "cyl1", coulomb_friction=60.0, static_friction=90.0, friction_model="lugre"), "pressure",
        hp.inputs.sine(1e-3, 20.0)),
    "excavator_3dof-every_effect": (lambda: _every_effect("excavator_3dof"), "pressure",
                                    hp.inputs.step([8e-4, -6e-4, 5e-4])),
}


_BUILT: dict = {}


def _case(name: str):
    """(robot, run(engine), the all-at-once trajectory) of ``CASES[name]``, built once per session."""
    if name not in _BUILT:
        _BUILT[name] = _build(name)
    return _BUILT[name]


@pytest.fixture(scope="module", params=sorted(CASES))
def case(request):
    return _case(request.param)


def _build(name: str):
    make, representation, inputs, *more = CASES[name]
    options = more[0] if more else {}
    robot = make()

    def run(engine: str = "compiled") -> Trajectory:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            return hp.simulate(robot, robot.rest_state(), 0.05, inputs, engine=engine, method="RK45", rtol=1e-8,
                               t_eval=np.linspace(0.0, 0.05, 51), representation=representation, **options)

    together = run()
    together.derived.compute()
    return robot, run, together


def _same(a, b, name):
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        assert isinstance(a, np.ndarray) and isinstance(b, np.ndarray), name
        assert a.shape == b.shape and a.dtype == b.dtype, name
        assert np.array_equal(a, b, equal_nan=True), (name, np.max(np.abs(a - b)))
    else:
        assert a == b, name


@pytest.mark.parametrize("name", FIELDS)
def test_each_field_read_alone_equals_all_at_once(case, name):
    robot, run, together = case
    tr = run()
    assert not tr.materialised
    _same(getattr(tr, name), getattr(together, name), name)
    assert not tr.materialised    # one array read (with what comes with it), not all of them together
    for other in FIELDS:   # what came with it, and everything read after it, equal too
        _same(getattr(tr, other), getattr(together, other), other)
    assert tr.materialised


@pytest.mark.parametrize("name", sorted(n for n in CASES if CASES[n][1] == "pressure"))
def test_pressures_of_the_pressure_form_need_no_evaluation(name):
    robot, run, together = _case(name)   # the Casimir form's pressures need the volumes: not this test's
    tr = run()
    assert tr.representation == "pressure"
    calls = []
    tr.derived._compute = lambda: calls.append("all") or together    # what would be computed
    p_cap, p_head = tr.p_cap, tr.p_head
    start = robot.nq + robot.nv
    np.testing.assert_array_equal(p_cap, tr.states[:, start:start + robot.m])
    assert calls == [] and not np.shares_memory(p_cap, tr.states) and not np.shares_memory(p_head, tr.states)


def test_moment_arms_alone_equal_the_complete_ones(case):
    _, run, together = case
    tr = run()
    G = tr.moment_arms
    assert not tr.materialised
    np.testing.assert_array_equal(G, together.moment_arms)


@pytest.mark.parametrize("name", ["paper_2dof-pressure", "paper_2dof-casimir"])
def test_reference_engine_pressures_alone(name):
    robot, run, _ = _case(name)   # the reference engine is the slow one: the paper's arm in both forms
    tr, full = run("reference"), run("reference")
    full.derived.compute()
    for name in ("p_cap", "p_head", "force", "energy"):
        _same(getattr(tr, name), getattr(full, name), name)


def test_the_cases_cover_what_they_name(case):
    """The controller's targets, the circuit's arrays and the Casimir form are really there."""
    robot, _, together = case
    assert (together.target is not None) == (robot.controller is not None)
    c = robot.circuit
    if robot.name == "excavator_3dof":
        assert c.leakage and c.pump and c.relief and c.friction and c.four_edge and c.cavitation and c.n_spool
        assert np.abs(together.leak_internal).max() > 0 and np.abs(together.friction_force).max() > 0
    assert together.representation in ("pressure", "casimir")
    assert np.abs(together.external_force).max() > 0 or np.abs(together.power_external).max() == 0
