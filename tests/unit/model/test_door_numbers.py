"""Every number of an annotation, a design variant or a design space passes a type, finite and plausible-range
check with its unit in the message (bools, 1e300, 1.5e9 in the wrong field, inf, β(p) ≤ 0, negative mass, a
massless moving link, a posture outside the URDF limits)."""


from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from _hostile import cli, mini_urdf, sidecar, urdf_file

import hydropin as hp
from hydropin import errors


def test_templates_load(tmp_path):
    assert hp.load_robot(urdf_file(tmp_path, mini_urdf())).m == 1
    assert hp.load_robot(sidecar(tmp_path)).cylinders[0].mid_length == pytest.approx(0.25)


# (id, sidecar field overrides, pattern): bools, magnitudes in the wrong field, non-finite values
SIDECAR_CASES = [
    ("bool_cap_area", dict(cap_area="true"), r"cylinder 'cyl1': `cap_area` must be a number, got the boolean true\. "
                                             r"Write it as a plain decimal in m²"),
    ("bool_supply", dict(supply_pressure="false"), r"`supply_pressure` must be a number, got the boolean false"),
    ("bool_in_xyz", dict(base="[0.0, true, 0.15]"), r"`base`: `xyz` must be a number, got the boolean true"),
    ("bool_damping_table", dict(more="[hydraulics.damping]\njoint1 = true"),
     r"\[damping\]: `joint1` must be a number, got the boolean"),
    ("bool_nominal", dict(more="[hydraulics.nominal]\njoint1 = false"),
     r"\[nominal\]: `joint1` must be a number, got the boolean"),
    ("huge_bulk_modulus", dict(bulk_modulus="1e300"), r"`bulk_modulus` = 1e\+300 Pa is outside the plausible range "
                                                      r"\[1e\+06, 1e\+11\] Pa"),
    ("slope_given_a_bulk_modulus", dict(bulk_modulus_slope="1.5e9"),
     r"`bulk_modulus_slope` = 1\.5e\+09 \(dimensionless"),
    ("supply_given_a_bulk_modulus", dict(supply_pressure="1.5e9"),
     r"`supply_pressure` = 1\.5e\+09 Pa is outside the plausible range"),
    ("damping_given_a_bulk_modulus", dict(joint_damping="1.5e9"), r"`joint_damping` = 1\.5e\+09 N·m·s/rad is outside"),
    ("cap_area_in_mm2", dict(cap_area="700.0", head_area="540.0"),
     r"`cap_area` = 700 m² is outside the plausible range"),
    ("flow_coefficient_1e300", dict(flow_coefficient="1e300"), r"`flow_coefficient` = 1e\+300 m²/\(s·√Pa\) is outside"),
    ("friction_given_a_bulk_modulus", dict(viscous_friction="1.5e9"),
     r"`viscous_friction` = 1\.5e\+09 N·s/m is outside"),
    ("point_at_1e300", dict(base="[0.0, 0.0, 1e300]"), r"`base`: `xyz` = 1e\+300 m is outside the plausible range"),
    ("inf_mid_length", dict(more='mid_length = inf'), r"cylinder 'cyl1': `mid_length` must be finite, got inf\. "
                                                      r"Replace it with a real value in m\."),
    ("nan_stroke", dict(stroke="nan"), r"`stroke` must be finite, got nan"),
    ("tank_far_below_vacuum", dict(tank_pressure="-5e8"), r"`tank_pressure` = -5e\+08 Pa is outside the plausible "
                                                          r"range \[-101325, 5e\+08\] Pa \(typical: 0; "
                                                          r"a gauge pressure, vacuum"),
    ("beta_negative_in_range", dict(bulk_modulus="1e6", bulk_modulus_slope="50.0", tank_pressure="-1e5"),
     r"β\(p\) = 1e\+06 \+ 50·p Pa is -4e\+06 Pa \(not > 0\) within \[tank, supply\]"),
    ("huge_integer", dict(stroke="1" + "0" * 400), r"`stroke` must be a number, got 1000"),
]


@pytest.mark.parametrize("fields,pattern", [c[1:] for c in SIDECAR_CASES], ids=[c[0] for c in SIDECAR_CASES])
def test_sidecar_numbers_are_typed_finite_and_plausible(tmp_path, fields, pattern):
    path = sidecar(tmp_path, **fields)
    with pytest.raises(errors.AnnotationError, match=pattern) as info:
        hp.load_robot(path)
    assert str(path) in str(info.value)


URDF_CASES = [
    ("text_true", dict(cyl=dict(cap_area="true")), errors.AnnotationError, r"`cap_area` must be a number, got 'true'"),
    ("inf_mid_length", dict(cyl=dict(mid_length="inf")), errors.AnnotationError,
     r"`mid_length` must be finite, got 'inf'\. Replace it with a real value in m\."),
    ("neg_inf_stroke", dict(cyl=dict(stroke="-inf")), errors.AnnotationError,
     r"`stroke` must be finite, got '-inf'\. Replace it with a real value in m\."),
    ("bulk_1e300", dict(robot=dict(bulk_modulus="1e300")), errors.AnnotationError,
     r"`bulk_modulus` = 1e\+300 Pa is outside"),
    ("supply_1.5e9", dict(robot=dict(supply_pressure="1.5e9")), errors.AnnotationError,
     r"`supply_pressure` = 1\.5e\+09 Pa"),
    ("flow_1.5e9", dict(cyl=dict(flow_coefficient="1.5e9")), errors.AnnotationError, r"`flow_coefficient` = 1\.5e\+09"),
    ("tank_-5e8", dict(robot=dict(tank_pressure="-5e8")), errors.AnnotationError, r"`tank_pressure` = -5e\+08 Pa"),
    ("regularization_above_span", dict(robot=dict(valve_regularization="8e6")), errors.AnnotationError,
     r"`valve_regularization` \(8e\+06 Pa\) must not exceed the supply span"),
    ("negative_mass", dict(mass="-4"), errors.ModelError, r"the links \['link1', 'tip'\] moved by joint 'joint1' have "
                                                          r"a mass of -4 kg; a <mass> must be >= 0"),
    ("indefinite_inertia", dict(ixx="-0.5"), errors.ModelError,
     r"links \['link1', 'tip'\] moved by joint 'joint1' have a rotational inertia that is not positive semi-definite"),
    ("massless_moving_link", dict(mass="0", ixx="0", iyy="0", izz="0"), errors.ModelError,
     r"mass matrix is singular at the nominal posture.*joint 'joint1' moves no mass"),
    ("nominal_far_outside_limits", dict(extra='<hydro:nominal joint="joint1" position="20"/>', lower="-1", upper="1"),
     errors.AnnotationError, r"nominal posture of joint 'joint1' \(20 rad or m\) is outside its URDF limits \[-1, 1\]"),
    ("nominal_just_outside_limits",
     dict(extra='<hydro:nominal joint="joint1" position="1.01"/>', lower="-1", upper="1"),
     errors.AnnotationError, r"joint 'joint1' \(1\.01 rad or m\) is outside its URDF limits"),
]


@pytest.mark.parametrize("kwargs,error,pattern", [c[1:] for c in URDF_CASES], ids=[c[0] for c in URDF_CASES])
def test_urdf_numbers_and_inertias_are_checked(tmp_path, kwargs, error, pattern):
    path = urdf_file(tmp_path, mini_urdf(**kwargs))
    with pytest.raises(error, match=pattern) as info:
        hp.load_robot(path)
    assert isinstance(info.value, hp.HydropinError) and str(path) in str(info.value)


def test_zero_limits_mean_unlimited_and_a_nominal_at_the_limit_is_fine(tmp_path):
    free = hp.load_robot(urdf_file(tmp_path, mini_urdf(extra='<hydro:nominal joint="joint1" position="7"/>',
                                                       lower="0", upper="0")))
    assert free.q_nominal[0] == 7.0
    edge = hp.load_robot(urdf_file(tmp_path, mini_urdf(extra='<hydro:nominal joint="joint1" position="1"/>',
                                                       lower="-1", upper="1"), "edge.urdf"))
    assert edge.q_nominal[0] == 1.0


@pytest.mark.parametrize("change,error,pattern", [
    (dict(cap_area=True), errors.AnnotationError, r"`cap_area` must be a number, got True"),
    (dict(mid_length=math.inf), errors.AnnotationError, r"`mid_length` must be > 0 and finite \(m\), got inf"),
    (dict(flow_coefficient=1e300), errors.AnnotationError, r"`flow_coefficient` = 1e\+300 m²/\(s·√Pa\) is outside"),
    (dict(viscous_friction=1.5e9), errors.AnnotationError, r"`viscous_friction` = 1\.5e\+09 N·s/m is outside"),
    (dict(stroke="0.1"), errors.AnnotationError, r"`stroke` must be a number, got '0\.1'"),
    (dict(rod_point=(0.2, 0.0, 1e300)), errors.AnnotationError, r"`rod_end`: `xyz` = 1e\+300 m is outside"),
])
def test_cylinder_variants_pass_the_same_checks(paper, change, error, pattern):
    with pytest.raises(error, match=pattern):
        paper.replace_cylinder("cyl1", **change)


@pytest.mark.parametrize("change,pattern", [
    (dict(supply_pressure=1.5e9), r"fluid: `supply_pressure` = 1\.5e\+09 Pa is outside"),
    (dict(tank_pressure=-5e8), r"`tank_pressure` = -5e\+08 Pa"),
    (dict(bulk_modulus=1e300), r"`bulk_modulus` = 1e\+300 Pa"),
    (dict(bulk_modulus=True), r"`bulk_modulus` must be a number, got the boolean true"),
    (dict(bulk_modulus=2e6, bulk_modulus_slope=60.0, tank_pressure=-1e5), r"β\(p\) = 2e\+06 \+ 60·p Pa is -4e\+06 Pa"),
])
def test_fluid_variants_pass_the_same_checks(paper, change, pattern):
    with pytest.raises(errors.ModelError, match=pattern):
        paper.with_fluid(**change)


def test_every_robot_construction_is_validated(paper):
    with pytest.raises(errors.ModelError, match=r"`joint_damping` must be 2 real numbers.*shape \(5,\)"):
        dataclasses.replace(paper, joint_damping=np.ones(5))
    with pytest.raises(errors.ModelError, match=r"`joint_damping` must be finite and >= 0"):
        paper.with_joint_damping([363.0, -1.0])
    with pytest.raises(errors.ModelError, match=r"`joint_damping\[1\]` = 1\.5e\+09 N·m·s/rad is outside"):
        paper.with_joint_damping([363.0, 1.5e9])
    with pytest.raises(errors.ModelError, match=r"`joint_damping` must be 2 real numbers"):
        dataclasses.replace(paper, joint_damping=np.array([1 + 1j, 2]))
    bad_fluid = dataclasses.replace(paper.fluid, supply_pressure=1e300)
    with pytest.raises(errors.ModelError, match=r"`supply_pressure` = 1e\+300 Pa"):
        dataclasses.replace(paper, fluid=bad_fluid)
    with pytest.raises(errors.AnnotationError, match=r"nominal posture of joint 'joint1' \(9 rad or m\) is outside"):
        paper.with_nominal([9.0, -1.0471975511965976])


@pytest.mark.parametrize("which,value,pattern", [
    ("p_cap", [7e8, 3.5e6], r"cylinder 'cyl1': `p_cap` = 7e\+08 Pa is far outside \[tank, supply\] = \[0, 7e\+06\] Pa "
                            r"\(allowed: 3 supply spans beyond either end, \[-2\.1e\+07, 2\.8e\+07\] Pa\)"),
    ("p_head", [3.5e6, -5e7], r"cylinder 'cyl2': `p_head` = -5e\+07 Pa is far outside"),
    ("p_cap", [3.5e6, 1.5e9], r"`p_cap` = 1\.5e\+09 Pa is far outside"),
])
def test_state_pressures_far_outside_the_supply_range_are_refused(paper, which, value, pattern):
    with pytest.raises(errors.StateError, match=pattern):
        paper.state(**{which: value})
    ok = paper.state(p_cap=[2.7e7, -2e7])                # within the margin: a load or a valve may do this
    assert ok.p_cap[0] == 2.7e7


def test_cli_tank_pressure_far_below_vacuum_with_the_casimir_form(tmp_path):
    path = urdf_file(tmp_path, mini_urdf(robot=dict(tank_pressure="-5e8")))
    cli(tmp_path, "simulate", path, "--representation", "casimir", "--duration", "1e-3",
        pattern=r"hydropin: error: .*mini\.urdf.*`tank_pressure` = -5e\+08 Pa")
    side = sidecar(tmp_path, tank_pressure="-3e6", supply_pressure="7e6")
    cli(tmp_path, "simulate", side, "--representation", "casimir", "--duration", "1e-3",
        pattern=r"`tank_pressure` = -3e\+06 Pa")
