"""The real circuit's structure and door (docs/circuits.md): files, variants, defaults, refusals, batches.

The physics of each effect is tested in test_circuits.py (independent RHS, invariants, faults) and
its energy in test_circuit_energy.py; here: that every effect is an annotation field in URDF and
sidecar, that defaults are the ideal circuit bit for bit, that representations refuse what they
cannot represent exactly, and that a batch never drops a design's effect.
"""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

import hydropin as hp
from hydropin.errors import AnnotationError, DesignError, ModelError, OptionError, StateError
from hydropin.io.locate import robots_dir
from hydropin.simulation.batch import apply_design

EFFECTS = dict(internal_leakage=1e-12, external_leakage=2e-13, spool_time_constant=4e-3, spool_limit=2e-3,
               underlap=-1e-5, end_stop_stiffness=5e8, end_stop_damping=2e4, coulomb_friction=30.0,
               static_friction=45.0, stribeck_velocity=0.02, friction_velocity=5e-4)
FLUID = dict(vapour_pressure=-0.09e6, cavitation_width=5e3, pump_flow=2e-5, supply_volume=5e-4,
             relief_pressure=8e6, relief_gradient=2e-9)


def _annotated_urdf(tmp_path, cylinder_attrs: str, robot_attrs: str) -> str:
    text = (robots_dir() / "paper_2dof.urdf").read_text(encoding="utf-8")
    text = text.replace('flow_coefficient="1.63e-7" viscous_friction="0">',
                        f'flow_coefficient="1.63e-7" viscous_friction="0" {cylinder_attrs}>', 1)
    text = text.replace('end_effector="tip">', f'end_effector="tip" {robot_attrs}>', 1)
    if "vapour_pressure=" in robot_attrs:   # the paper's arm switches the cavitation floor off: this one sets it
        text = text.replace('vapour_pressure="off"', "", 1)
    path = tmp_path / "paper_circuit.urdf"
    path.write_text(text, encoding="utf-8")
    return str(path)


def test_every_effect_loads_from_urdf_attributes_as_from_python(tmp_path):
    cyl = " ".join(f'{k}="{v!r}"' for k, v in EFFECTS.items())
    rob = " ".join(f'{k}="{v!r}"' for k, v in FLUID.items())
    from_file = hp.load_robot(_annotated_urdf(tmp_path, cyl, rob))
    paper = hp.load_robot("paper_2dof")
    by_hand = paper.replace_cylinder("cyl1", **EFFECTS).with_fluid(**FLUID)
    assert from_file.design_table() == by_hand.design_table()
    assert from_file.circuit == by_hand.circuit
    c = from_file.circuit
    assert c.spool_orders == (1, 0) and c.leakage and c.friction and c.four_edge and c.saturated
    assert c.cavitation and c.pump and c.relief and not c.accumulator and not c.air
    assert from_file.nx == paper.nx + 1 + 1   # cyl1's spool position and the supply pressure
    # and through the design table (how variants and saved trajectories are rebuilt)
    assert paper.with_design(by_hand.design_table()).design_table() == by_hand.design_table()


def _cylinder_toml(name: str, base_link: str, base_point: str, rod_link: str, extra: str) -> str:
    """One paper_2dof cylinder table of a sidecar (Table I numbers), with ``extra`` lines."""
    return f"""[[hydraulics.cylinder]]
name = "{name}"
base_link = "{base_link}"
base_point = {base_point}
rod_link = "{rod_link}"
rod_point = [0.2, 0, 0]
cap_area = 7.0e-4
head_area = 5.4e-4
stroke = 0.075
cap_dead_volume = 2.0e-6
head_dead_volume = 2.0e-6
{extra}
"""


def test_sidecar_fields_and_datasheet_sizing(tmp_path):
    urdf = robots_dir() / "paper_2dof.urdf"
    side = tmp_path / "circuit.hydro.toml"
    side.write_text(f'''[hydraulics]
version = 1
urdf = "{urdf.as_posix()}"
bulk_modulus = 1.5e9
supply_pressure = 7.0e6
joint_damping = 363.0
end_effector = "tip"
air_fraction = 0.01
pump_flow = 1e-4
accumulator_volume = 1e-4
accumulator_precharge = 5e6
relief_pressure = 9e6
nominal = {{ joint2 = -1.0471975511965976 }}

{_cylinder_toml("cyl1", "pedestal", "[0, 0, 0.15]", "link1", """rated_flow = 6.6667e-4
rated_pressure_drop = 3.5e6
rated_opening = 1e-3
spool_frequency = 120.0
spool_damping = 0.8""")}
{_cylinder_toml("cyl2", "link1", "[0.35, 0, 0]", "link2", """flow_coefficient = 1.63e-7
end_stop_stiffness = 0
end_stop_damping = 0""")}
''', encoding="utf-8")
    with warnings.catch_warnings():
        warnings.simplefilter("error", hp.HydropinWarning)
        r = hp.load_robot(str(urdf), annotations=str(side))
    k = r.cylinders[0].flow_coefficient
    assert k == pytest.approx(6.6667e-4 / (1e-3 * math.sqrt(3.5e6)), rel=1e-15)
    assert r.circuit.spool_orders == (2, 0) and r.circuit.air and r.circuit.accumulator
    assert r.cylinders[1].end_stop_stiffness == 0.0 and r.circuit.end_stops     # cyl1 keeps its default stop
    # the same sizing through Python, and its refusals
    same = hp.load_robot("paper_2dof").replace_cylinder(0, rated_flow=6.6667e-4, rated_pressure_drop=3.5e6,
                                                         rated_opening=1e-3)
    assert same.cylinders[0].flow_coefficient == k
    with pytest.raises(ModelError, match="rated_opening"):
        hp.load_robot("paper_2dof").replace_cylinder(0, rated_flow=6.6667e-4, rated_pressure_drop=3.5e6)


@pytest.mark.parametrize("fields, match", [
    ({"spool_time_constant": 1e-3, "spool_frequency": 50.0}, "not both"),
    ({"coulomb_friction": 50.0, "static_friction": 10.0}, "static_friction"),
    ({"spool_limit": -1e-3}, "spool_limit"),
    ({"internal_leakage": 1.0}, "plausible range"),
])
def test_impossible_cylinder_effects_are_refused_naming_the_field(fields, match):
    with pytest.raises(AnnotationError, match=match):
        hp.load_robot("paper_2dof").replace_cylinder("cyl1", **fields)


@pytest.mark.parametrize("fields, match", [
    ({"relief_pressure": 8e6}, "pump supply"),
    ({"vapour_pressure": -2e5}, "vapour_pressure"),
    ({"vapour_pressure": -1e5, "atmospheric_pressure": 9e4}, "absolute zero"),
    ({"tank_pressure": 5e5, "vapour_pressure": 1e5}, "plausible range"),
    ({"tank_pressure": -5e3, "vapour_pressure": -1e3}, "the tank pressure"),
    ({"pump_flow": 1e-4, "accumulator_volume": 1e-4}, "accumulator_precharge"),
    ({"air_fraction": 0.9}, "plausible range"),
])
def test_impossible_fluid_effects_are_refused_naming_the_field(fields, match):
    with pytest.raises(ModelError, match=match):
        hp.load_robot("paper_2dof").with_fluid(**fields)


def test_defaults_are_the_ideal_circuit_bit_for_bit():
    """Inside the stroke the default end stops exert exactly zero force: the same states as a robot
    whose stops are compiled out, on both engines."""
    paper = hp.load_robot("paper_2dof")
    assert paper.circuit.end_stops and not any(paper.circuit.spool_orders)
    off = paper
    for name in paper.cylinder_names:
        off = off.replace_cylinder(name, end_stop_stiffness=0.0, end_stop_damping=0.0)
    assert not off.circuit.end_stops and off.circuit.ideal
    # a table without circuit fields is the old table: saved files and sweep databases keep their digests
    assert not {f for row in paper.design_table()["cylinders"] for f in row} & set(EFFECTS)
    te = np.linspace(0.0, 0.2, 41)
    for engine in ("compiled", "reference"):
        a = hp.simulate(paper, paper.rest_state(), 0.2, hp.inputs.sine(1e-3, 300.0), engine=engine, t_eval=te)
        b = hp.simulate(off, off.rest_state(), 0.2, hp.inputs.sine(1e-3, 300.0), engine=engine, t_eval=te)
        np.testing.assert_array_equal(a.states, b.states)
        assert np.all(a.end_stop_force == 0.0)
        np.testing.assert_array_equal(a.p_supply, paper.fluid.supply_pressure)
        np.testing.assert_array_equal(a.spool, a.u)


@pytest.mark.parametrize("representation, fluid, match", [
    ("casimir", {"air_fraction": 0.01}, "not exact with air"),
    ("reduced", {"vapour_pressure": -0.09e6}, "not exact with cavitation"),
    ("casimir", {"pump_flow": 1e-4, "accumulator_volume": 1e-4, "accumulator_precharge": 5e6}, "accumulator"),
])
def test_representations_refuse_what_they_cannot_represent_exactly(representation, fluid, match):
    r = hp.load_robot("paper_2dof").with_fluid(**fluid)
    with pytest.raises(OptionError, match=match) as info:
        hp.simulate(r, r.rest_state(), 0.01, representation=representation)
    assert "representation='pressure'" in str(info.value)
    hp.simulate(r, r.rest_state(), 0.01, representation="pressure", engine="compiled")   # the way out works


def test_a_batch_compiles_in_every_designs_terms():
    """A design with friction in a batch whose base has none runs with its friction (the same states as
    alone); the ideal design in the same kernel is unchanged bit for bit."""
    paper = hp.load_robot("paper_2dof")
    fric = {"all": {"coulomb_friction": 50.0, "static_friction": 80.0}}
    kw = dict(duration=0.2, inputs=hp.inputs.sine(1e-3, 1.0), rtol=1e-10)
    res = hp.simulate_batch(paper, [fric, {}], **kw)
    alone = apply_design(paper, fric)
    for b, robot in enumerate((alone, paper)):
        tr = hp.simulate(robot, robot.rest_state(), engine="compiled", t_eval=res.t, **kw)
        np.testing.assert_array_equal(res.states[b], tr.states)
    assert np.abs(res.states[0] - res.states[1]).max() > 1e3   # friction really changed the run
    with pytest.raises(DesignError, match="other states"):
        hp.simulate_batch(paper, [{"all": {"spool_time_constant": 5e-3}}], duration=0.01)


def test_with_effects_compiles_a_term_with_zero_coefficients():
    paper = hp.load_robot("paper_2dof")
    forced = paper.with_effects("friction", "leakage")
    assert forced.circuit.friction and forced.circuit.leakage and not paper.circuit.friction
    te = np.linspace(0.0, 0.1, 21)
    a = hp.simulate(paper, paper.rest_state(), 0.1, hp.inputs.sine(1e-3, 1.0), engine="compiled", t_eval=te)
    b = hp.simulate(forced, forced.rest_state(), 0.1, hp.inputs.sine(1e-3, 1.0), engine="compiled", t_eval=te)
    np.testing.assert_allclose(b.states, a.states, rtol=0, atol=1e-9 * np.abs(a.states).max())
    with pytest.raises(ModelError, match="unknown effect"):
        paper.with_effects("frictoin")


def test_supply_state_only_with_a_pump_and_pump_named_first():
    paper = hp.load_robot("paper_2dof")
    with pytest.raises(StateError, match="pump_flow"):
        paper.state(p_supply=1e6)
    with pytest.raises(ModelError, match="needs a pump supply"):
        paper.with_fluid(accumulator_volume=1e-3)
    pumped = paper.with_fluid(pump_flow=1e-4)
    x = pumped.state(p_supply=6e6).vector(pumped)
    assert x.shape == (pumped.nx,) and x[-1] == 6e6


def test_air_with_cavitation_stays_finite_at_the_floor():
    """ψ and β both clamp the base pressure above absolute zero: a chamber started at the vapour
    pressure has finite Casimirs and energy (no NaN)."""
    r = hp.load_robot("arm_1dof").with_fluid(air_fraction=0.005, vapour_pressure=-0.09e6, cavitation_width=2e4)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", hp.HydropinWarning)   # it does cavitate: that is the point
        tr = hp.simulate(r, r.state(p_cap=[1e6], p_head=[-8.99e4]), 0.01, t_eval=np.linspace(0.0, 0.01, 3))
    for name in ("casimir_cap", "casimir_head", "energy", "p_head"):
        assert np.all(np.isfinite(getattr(tr, name))), name
