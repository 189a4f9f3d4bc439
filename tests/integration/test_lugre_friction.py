"""Stick friction (issue 24, C.12; docs/friction.md): the regularised Stribeck law creeps below breakaway at
v_f·atanh(F/g(v)), the LuGre model holds; both engines and the three representations agree state by state;
the bristle's stored energy σ0 z²/2 closes the power balance; the field is read from files and the Python API."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy.integrate import cumulative_trapezoid
from scipy.optimize import brentq

import hydropin as hp
from hydropin.engines.reference import ReferenceRHS
from hydropin.errors import AnnotationError, DesignError, HydropinError
from hydropin.physics import lugre
from hydropin.physics.representations import convert_state
from hydropin.physics.xp import NUMPY
from hydropin.results.derived import trajectory_from_states

_URDF = """<?xml version="1.0"?>
<robot name="slider">
  <link name="base"/>
  <link name="slider">
    <inertial><origin xyz="0 0 0"/><mass value="20.0"/>
      <inertia ixx="0.1" ixy="0" ixz="0" iyy="0.1" iyz="0" izz="0.1"/></inertial>
  </link>
  <joint name="slide" type="prismatic">
    <parent link="base"/><child link="slider"/><origin xyz="0 0 0.5"/><axis xyz="0 0 1"/>
    <limit lower="-0.05" upper="0.05" effort="1e5" velocity="1"/>
  </joint>
</robot>
"""
F_C, F_S, V_S, V_F = 100.0, 150.0, 0.01, 1e-3
A_CAP = 7.0e-4


def _slider(tmp_path, model: str, extra: str = ""):
    """A 20 kg slider on a vertical prismatic joint lifted by one cylinder. Soft oil (1 MPa) in large dead
    volumes (10 L) makes the oil column a spring of 0.05 N/m: a pressure offset is a constant force on the
    piston, so the only thing that can hold it is friction."""
    (tmp_path / "slider.urdf").write_text(_URDF)
    side = tmp_path / f"slider_{model}.hydro.toml"
    side.write_text(f"""
[hydraulics]
version = 1
urdf = "slider.urdf"
bulk_modulus = 1.0e6
supply_pressure = 7.0e6
joint_damping = 0.0

[[hydraulics.cylinder]]
name = "lift"
cap_area = {A_CAP}
head_area = 5.4e-4
stroke = 0.1
cap_dead_volume = 1.0e-2
head_dead_volume = 1.0e-2
flow_coefficient = 1.63e-7
coulomb_friction = {F_C}
static_friction = {F_S}
stribeck_velocity = {V_S}
friction_velocity = {V_F}
friction_model = "{model}"
base = {{ link = "base", xyz = [0, 0, 0] }}
rod_end = {{ link = "slider", xyz = [0, 0, 0] }}
{extra}
""")
    return hp.load_robot(side)


def _loaded(robot, fraction: float):
    """The rest state with the cap pressure raised so that the net force on the piston is ``fraction`` of
    breakaway (upwards for fraction > 0)."""
    s = robot.rest_state()
    return dataclasses.replace(s, p_cap=s.p_cap + fraction * F_S / A_CAP)


def _net_force(robot, tr):
    """Pressure force minus the weight, (N,) [N]: the load the friction must carry (independent of the
    friction law; the slider's axis is vertical, so G = 1)."""
    p = robot.params
    weight = robot.model.inertias[1].mass * 9.81
    return p.cap_area[0] * tr.p_cap[:, 0] - p.head_area[0] * tr.p_head[:, 0] - weight


@pytest.fixture(scope="module")
def sliders(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("slider")
    return {m: _slider(tmp, m) for m in ("stribeck", "lugre")}


@pytest.mark.parametrize("fraction", [0.3, 0.7, -0.9])
def test_stribeck_creeps_at_the_predicted_speed(sliders, fraction):
    """Below breakaway the regularised law slides at the speed where g(v)·tanh(v/v_f) equals the load: about
    v_f·atanh(F/F_s) (0.87 mm/s at 70 %), never zero."""
    robot = sliders["stribeck"]
    T = 0.1
    tr = hp.simulate(robot, _loaded(robot, fraction), T, engine="compiled", rtol=1e-9, t_eval=np.linspace(0, T, 101))
    load = _net_force(robot, tr)[-1]
    speed = tr.v[-1, 0]

    def balance(v):
        return (F_C + (F_S - F_C) * np.exp(-(v / V_S) ** 2)) * np.tanh(v / V_F) - load

    exact = brentq(balance, -0.5 * V_S, 0.5 * V_S, xtol=1e-16)
    assert speed == pytest.approx(exact, rel=1e-4)
    # the rule v_f·atanh(F/F_s) ignores the Stribeck drop of g at the creep speed: 0.4 % at 70 %, 2.5 % at 90 %
    assert speed == pytest.approx(V_F * np.arctanh(fraction), rel=3e-2)
    # it keeps creeping: the travel grows linearly
    travel = tr.q[:, 0] - tr.q[0, 0]
    assert abs(travel[-1]) > 0.5 * abs(exact) * T


#: 2 √(σ0 M): the slider on its bristles critically damped.
_CRITICAL = 2.0 * np.sqrt(F_S / lugre.PRESLIDING_DISPLACEMENT * 20.0)


@pytest.mark.parametrize("engine, fraction, damping", [
    ("compiled", 0.3, None), ("compiled", 0.6, None), ("compiled", -0.6, None), ("reference", 0.6, None),
    ("compiled", 0.9, _CRITICAL), ("compiled", -0.9, _CRITICAL), ("reference", -0.9, _CRITICAL),
])
def test_lugre_holds_a_load_below_breakaway(sliders, engine, fraction, damping):
    """The same sudden load with LuGre: |ẋ| below 1e-9 m/s after settling, the bristles carrying the load
    (σ0 z = F), the travel a few bristle deflections (tens of µm, not the Stribeck law's creep of mm).

    Loads above the sliding friction F_c (here 0.9 F_s) hold when the bristle is damped enough that the step
    response does not overshoot past breakaway (:func:`test_a_sudden_load_can_break_an_underdamped_bristle_loose`).
    """
    robot = sliders["lugre"]
    if damping is not None:
        robot = robot.replace_cylinder("lift", bristle_damping=damping)
    T = 0.4
    tr = hp.simulate(robot, _loaded(robot, fraction), T, engine=engine, rtol=1e-10,
                     t_eval=np.linspace(0, T, 401))
    settled = tr.t >= 0.3
    assert np.abs(tr.v[settled, 0]).max() < 1e-9
    z = tr.states[:, -1]
    s0 = F_S / lugre.PRESLIDING_DISPLACEMENT   # the documented default
    load = _net_force(robot, tr)[-1]
    assert s0 * z[-1] == pytest.approx(load, rel=1e-4)
    # pre-sliding: some bristle deflections' worth of travel, then none (Stribeck creeps 0.1 to 0.6 mm here)
    assert abs(tr.q[-1, 0] - tr.q[0, 0]) < 10 * F_S / s0
    assert np.ptp(tr.q[settled, 0]) < 1e-10
    # its friction output is the bristle force (σ1 ż = 0 at rest)
    assert tr.friction_force[-1, 0] == pytest.approx(load, rel=1e-4)


def test_a_sudden_load_can_break_an_underdamped_bristle_loose(sliders):
    """LuGre's dynamics, not a defect: a step load of 0.9 F_s on the default bristle (damping ratio about 0.3
    with this 20 kg slider) overshoots; the bristles slip (LuGre has no sharp breakaway: they slip before σ0 z
    reaches F_s) and, as the load exceeds F_c, the slider slides on."""
    robot = sliders["lugre"]
    T = 0.05
    tr = hp.simulate(robot, _loaded(robot, -0.9), T, engine="compiled", rtol=1e-10, t_eval=np.linspace(0, T, 51))
    assert tr.v[-1, 0] < -1e-2   # sliding down
    g = lugre.stribeck_curve(NUMPY, robot.params, tr.xdot[-1])[0]
    assert tr.friction_force[-1, 0] == pytest.approx(-g, rel=1e-6)   # on the Stribeck curve


@pytest.mark.parametrize("fraction", [1.3, -1.6])
def test_lugre_slides_above_breakaway_on_the_stribeck_curve(sliders, fraction):
    """Above breakaway the slider accelerates; once sliding, the LuGre friction is the Stribeck curve g(ẋ)
    (steady bristles), as is the regularised law's away from zero speed."""
    robot = sliders["lugre"]
    T = 0.05
    tr = hp.simulate(robot, _loaded(robot, fraction), T, engine="compiled", rtol=1e-10,
                     t_eval=np.linspace(0, T, 51))
    v = tr.v[-1, 0]
    assert np.sign(v) == np.sign(fraction) and abs(v) > 1e-2
    g = lugre.stribeck_curve(NUMPY, robot.params, tr.xdot[-1])[0]
    assert tr.friction_force[-1, 0] == pytest.approx(np.sign(v) * g, rel=1e-6)


def _mixed(tmp_path=None):
    """paper_2dof with LuGre on cylinder 1 (defaults derived) and on cylinder 2 given explicitly, or Stribeck on
    cylinder 2: the per-cylinder choice and the blend of both laws."""
    robot = hp.load_robot("paper_2dof")
    a, b = robot.cylinder_names
    robot = robot.replace_cylinder(a, coulomb_friction=60.0, static_friction=90.0, friction_model="lugre")
    return {
        "all_lugre": robot.replace_cylinder(b, coulomb_friction=40.0, static_friction=70.0, friction_model="lugre",
                                            bristle_stiffness=2e6, bristle_damping=1e3),
        "mixed": robot.replace_cylinder(b, coulomb_friction=40.0, static_friction=70.0),
    }


@pytest.fixture(scope="module")
def mixed():
    return _mixed()


@pytest.mark.parametrize("name", ["all_lugre", "mixed"])
def test_engines_agree_state_by_state(mixed, name):
    """Reference and compiled engine on a valve step that breaks the pistons loose, every state (bristles
    included) to integration accuracy."""
    robot = mixed[name]
    assert robot.circuit.lugre == ((0, 1) if name == "all_lugre" else (0,))
    T = 0.05
    t = np.linspace(0, T, 26)
    u = hp.inputs.step([6e-4, -4e-4])
    runs = {e: hp.simulate(robot, robot.rest_state(), T, u, engine=e, method="DOP853" if e == "reference" else "RK45",
                           rtol=1e-11, t_eval=t) for e in ("reference", "compiled")}
    a, b = runs["reference"].states, runs["compiled"].states
    scale = np.concatenate([np.ones(robot.nq + robot.nv), np.full(2 * robot.m, 7e6),
                            np.full(robot.circuit.n_extra, 1e-5)])
    assert np.abs((a - b) / scale).max() < 1e-6
    z = a[:, -robot.circuit.n_bristle:]
    assert np.abs(z).max() > 1e-6   # the bristles took part
    for tr in runs.values():   # the derived friction of both engines agrees too
        np.testing.assert_allclose(tr.friction_force, runs["reference"].friction_force, rtol=1e-5, atol=1e-3)


@pytest.mark.parametrize("target", ["casimir", "reduced"])
def test_representations_agree(mixed, target):
    """The pressure form and the Casimir or reduced form give the same trajectory (converted state by state);
    the bristle states are the same numbers in every form."""
    robot = mixed["mixed"]
    T = 0.04
    t = np.linspace(0, T, 21)
    u = hp.inputs.step([6e-4, -4e-4])
    x0 = robot.rest_state()
    ref = hp.simulate(robot, x0, T, u, engine="compiled", rtol=1e-11, t_eval=t)
    got = hp.simulate(robot, x0, T, u, engine="compiled", representation=target, rtol=1e-11, t_eval=t)
    back = np.array([convert_state(robot, x, target, "pressure") for x in got.states])
    scale = np.concatenate([np.ones(robot.nq + robot.nv), np.full(2 * robot.m, 7e6), [1e-5]])
    assert np.abs((back - ref.states) / scale).max() < 1e-6
    np.testing.assert_allclose(got.energy, ref.energy, rtol=1e-8)


def test_power_balance_pointwise_with_bristles(mixed, rng):
    """dH/dt by a central difference along the reference RHS equals Σ P at random states, with H holding
    σ0 z²/2 and the friction's power its dissipation F ẋ − σ0 z ż; without the bristle energy it fails."""
    for name in ("all_lugre", "mixed"):
        robot = mixed[name]
        u = hp.inputs.step([6e-4, -4e-4])
        rhs = ReferenceRHS(robot, "pressure", u)
        for _ in range(4):
            q = robot.q_nominal + rng.uniform(-0.1, 0.1, robot.nq)
            x = np.concatenate([q, rng.standard_normal(robot.nv), rng.uniform(1e6, 6e6, 2 * robot.m),
                                rng.uniform(-3e-5, 3e-5, robot.circuit.n_bristle)])
            fx = rhs(0.0, x)
            eps = 1e-7
            pair = trajectory_from_states(robot, np.zeros(2), np.array([x + eps * fx, x - eps * fx]), inputs=u)
            tr = trajectory_from_states(robot, np.zeros(1), x[None], inputs=u)
            scale = sum(abs(a[0]) for a in tr.power.values())
            dH = (pair.energy[0] - pair.energy[1]) / (2 * eps)
            assert abs(dH - tr.total_power[0]) <= 1e-6 * scale
            # the bristles' share is not negligible: leaving it out breaks the balance
            s0 = lugre.bristle_parameters(NUMPY, robot.params)[0]
            z = np.zeros(robot.m)
            z[list(robot.circuit.lugre)] = x[-robot.circuit.n_bristle:]
            zdot = np.zeros(robot.m)
            zdot[list(robot.circuit.lugre)] = fx[-robot.circuit.n_bristle:]
            assert abs(np.sum(s0 * z * zdot)) > 1e-4 * scale


def test_power_balance_of_a_run(mixed):
    """H(t) − H(0) = ∫ Σ P dt over a breakaway run (cumulative trapezoid, 4001 samples)."""
    robot = mixed["all_lugre"]
    T = 0.02
    t = np.linspace(0.0, T, 4001)
    tr = hp.simulate(robot, robot.rest_state(), T, hp.inputs.step([6e-4, -4e-4]), engine="compiled", rtol=1e-11,
                     t_eval=t)
    work = cumulative_trapezoid(tr.total_power, t, initial=0.0)
    dH = tr.energy - tr.energy[0]
    scale = np.trapezoid(sum(np.abs(a) for a in tr.power.values()), t)
    assert np.abs(dH - work).max() <= 1e-6 * scale
    assert np.trapezoid(np.abs(tr.power["friction"]), t) > 1e-3 * scale


def test_default_parameters_and_passivity(rng):
    """σ0 = max(F_s, F_c)/10 µm and σ1 = F_c/v_s where the fields are 0, the given values otherwise; with the
    defaults the friction dissipates (F ẋ − σ0 z ż >= 0) for every |ẋ| <= 4 v_s and every reachable z
    (|σ0 z| <= g), checked against the quadratic form's discriminant σ1|ẋ| <= 4 g(ẋ)."""
    robot = hp.load_robot("paper_2dof").replace_cylinder(
        "cyl1", coulomb_friction=60.0, static_friction=90.0, stribeck_velocity=0.02, friction_model="lugre")
    p = robot.replace_cylinder("cyl2", coulomb_friction=40.0, static_friction=40.0, bristle_stiffness=3e6,
                               bristle_damping=77.0, friction_model="lugre").params
    s0, s1 = lugre.bristle_parameters(NUMPY, p)
    np.testing.assert_allclose(s0, [90.0 / 1e-5, 3e6])
    np.testing.assert_allclose(s1, [60.0 / 0.02, 77.0])
    for _ in range(200):
        v = rng.uniform(-4, 4, 2) * p.stribeck_velocity
        g = lugre.stribeck_curve(NUMPY, p, v)
        z = rng.uniform(-1, 1, 2) * g / s0
        force, rate = lugre.lugre_force(NUMPY, p, v, z)
        dissipation = force * v - s0 * z * rate
        assert dissipation[0] >= -1e-12 * (abs(force[0] * v[0]) + 1e-300)


@pytest.mark.parametrize("v", [-0.3, -2e-3, 1e-4, 0.05])
def test_steady_bristle_gives_the_stribeck_curve(v):
    """At constant speed the bristle settles at z = g(v) sign(v)/σ0 and the force is g(v) sign(v): integrate
    ż = ẋ − σ0|ẋ|z/g by its exact solution and compare with the closed form."""
    p = hp.load_robot("paper_2dof").replace_cylinder("cyl1", coulomb_friction=60.0, static_friction=90.0,
                                                     friction_model="lugre").params
    s0 = lugre.bristle_parameters(NUMPY, p)[0][0]
    g = lugre.stribeck_curve(NUMPY, p, np.array([v, v]))[0]
    rate = s0 * abs(v) / g
    z = np.sign(v) * g / s0 * (1 - np.exp(-rate * 50.0 / rate))   # 50 relaxation times from z = 0
    force, zdot = lugre.lugre_force(NUMPY, p, np.array([v, 0.0]), np.array([z, 0.0]))
    assert force[0] == pytest.approx(np.sign(v) * g, rel=1e-12)
    assert abs(zdot[0]) <= 1e-12 * abs(v)


def test_fields_from_files_and_python(tmp_path, sliders):
    """friction_model and the bristle numbers from a sidecar, from URDF write-back, from replace_cylinder and a
    design table; saved trajectories reload with their bristle state."""
    robot = _slider(tmp_path, "lugre", "bristle_stiffness = 5.0e6\nbristle_damping = 2.0e3")
    c = robot.cylinders[0]
    assert (c.friction_model, c.bristle_stiffness, c.bristle_damping) == ("lugre", 5e6, 2e3)
    assert robot.nx == 1 + 1 + 2 + 1 and robot.circuit.state_names(robot.cylinder_names) == ["bristle[lift]"]
    # write-back keeps it (sidecar and URDF)
    for kind in ("sidecar", "urdf"):
        out = tmp_path / ("back.hydro.toml" if kind == "sidecar" else "back.urdf")
        (robot.save_sidecar if kind == "sidecar" else robot.save_urdf)(out)
        again = hp.load_robot(out)
        assert again.cylinders[0].friction_model == "lugre"
        assert again.design_table() == robot.design_table()
    # the design table names it; a table switches the model back
    assert robot.design_table()["cylinders"][0]["friction_model"] == "lugre"
    assert "friction_model" not in sliders["stribeck"].design_table()["cylinders"][0]
    back = robot.with_design({"cylinders": [{"name": "lift", "friction_model": "stribeck"}]})
    assert back.circuit.lugre == () and back.nx == robot.nx - 1
    # a trajectory file of a LuGre run reloads
    tr = hp.simulate(robot, _loaded(robot, 0.5), 0.01, engine="compiled", t_eval=np.linspace(0, 0.01, 5))
    tr.save(tmp_path / "run.npz")
    loaded = hp.Trajectory.load(tmp_path / "run.npz")
    np.testing.assert_array_equal(loaded.states, tr.states)


@pytest.mark.parametrize("bad, match", [
    ('friction_model = "coulomb"', r"`friction_model` must be one of \['stribeck', 'lugre'\], got 'coulomb'"),
    ("friction_model = 1", r"`friction_model` must be one of"),
    ('friction_model = "lugre"\ncoulomb_friction = 0.0\nstatic_friction = 0.0', r"needs `coulomb_friction` > 0"),
    ("bristle_stiffness = -1.0", r"`bristle_stiffness` must be >= 0"),
    ("bristle_damping = 1e300", r"`bristle_damping` = 1e\+300 N·s/m is outside the plausible range"),
])
def test_bad_fields_are_refused_at_the_door(tmp_path, bad, match):
    (tmp_path / "slider.urdf").write_text(_URDF)
    side = tmp_path / "bad.hydro.toml"
    side.write_text(f"""
[hydraulics]
version = 1
urdf = "slider.urdf"
bulk_modulus = 1.5e9
supply_pressure = 7.0e6

[[hydraulics.cylinder]]
name = "lift"
cap_area = 7.0e-4
head_area = 5.4e-4
stroke = 0.1
cap_dead_volume = 2.0e-6
head_dead_volume = 2.0e-6
flow_coefficient = 1.63e-7
base = {{ link = "base", xyz = [0, 0, 0] }}
rod_end = {{ link = "slider", xyz = [0, 0, 0] }}
{bad}
""")
    with pytest.raises(AnnotationError, match=match):
        hp.load_robot(side)


@pytest.mark.parametrize("changes, match", [
    (dict(friction_model="dahl"), r"`friction_model` must be one of"),
    (dict(friction_model="lugre"), r"needs `coulomb_friction` > 0"),
    (dict(friction_model=None), r"`friction_model` must be one of"),
])
def test_bad_fields_are_refused_by_the_python_api(changes, match):
    robot = hp.load_robot("paper_2dof")
    with pytest.raises(HydropinError, match=match):
        robot.replace_cylinder("cyl1", **changes)


def test_a_batch_of_lugre_designs_is_its_single_runs(mixed):
    """simulate_batch over designs that vary the bristle numbers and the friction (one compiled call) gives
    each design's own simulate run, bristle states included; a design that switches the model back to Stribeck
    has another state layout and is refused with a clear message, not run with a wrong layout."""
    robot = mixed["all_lugre"]
    designs = [{"cyl1": {"bristle_stiffness": s0, "coulomb_friction": fc}}
               for s0, fc in ((0.0, 60.0), (4e6, 30.0), (1e7, 80.0))]
    T = 0.02
    t = np.linspace(0, T, 11)
    u = hp.inputs.step([6e-4, -4e-4])
    batch = hp.simulate_batch(robot, designs, duration=T, inputs=u, engine="compiled", rtol=1e-10, t_eval=t)
    for k, d in enumerate(designs):
        r = robot.replace_cylinder("cyl1", **d["cyl1"])
        one = hp.simulate(r, r.rest_state(), T, u, engine="compiled", rtol=1e-10, t_eval=t)
        scale = np.concatenate([np.ones(r.nq + r.nv), np.full(2 * r.m, 7e6), np.full(r.circuit.n_extra, 1e-5)])
        assert np.abs((batch.states[k] - one.states) / scale).max() < 1e-6
    assert len({float(np.abs(batch.states[k][:, -2]).max()) for k in range(3)}) == 3   # the bristles differ
    stribeck = {"cyl1": {"friction_model": "stribeck"}}
    with pytest.raises(DesignError, match="LuGre friction change the state vector"):
        hp.simulate_batch(robot, [designs[0], stribeck], duration=T, inputs=u, engine="compiled", t_eval=t)


def test_the_design_fast_path_reads_the_bristles(mixed):
    """The design objectives' batched endpoint force (design/fastkin.py) uses the bristle states: it equals the
    trajectory's ee_force of a LuGre run, where the Stribeck law at the same states would give another force."""
    from hydropin.design.fastkin import endpoint_forces

    robot = mixed["mixed"]
    T = 0.02
    tr = hp.simulate(robot, robot.rest_state(), T, hp.inputs.step([6e-4, -4e-4]), engine="compiled",
                     t_eval=np.linspace(0, T, 11))
    got = endpoint_forces(robot, tr.states)
    np.testing.assert_allclose(got, tr.ee_force, rtol=1e-10, atol=1e-9 * np.abs(tr.ee_force).max())
    stribeck = robot.replace_cylinder("cyl1", friction_model="stribeck")
    other = endpoint_forces(stribeck, np.delete(tr.states, robot.nq + robot.nv + 2 * robot.m, axis=1))
    assert np.abs(other - got).max() > 1e-3 * np.abs(got).max()
