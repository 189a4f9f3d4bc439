"""Bad input is refused at the door with a hydropin error that names the culprit and the fix.

Every case writes an inline URDF (or sidecar) to ``tmp_path`` or passes a bad argument, and
checks the error class (a :class:`hydropin.HydropinError` subclass, also the matching builtin)
and, with ``match=``, that the message names what is wrong and what to do.
"""

from __future__ import annotations

import numpy as np
import pytest

import hydropin as hp
from hydropin import errors
from hydropin.physics.inputs import parse_spec

NS = 'xmlns:hydro="https://hydropin.org/schema/1"'

ROBOT = dict(version="1", bulk_modulus="1.5e9", supply_pressure="7.0e6", tank_pressure="0",
             joint_damping="363", end_effector="tip")
CYL = dict(name="cyl1", cap_area="7.0e-4", head_area="5.4e-4", stroke="0.075", cap_dead_volume="2.0e-6",
           head_dead_volume="2.0e-6", flow_coefficient="1.63e-7", viscous_friction="0")
BASE = dict(link="pedestal", xyz="0 0 0.15")
ROD = dict(link="link1", xyz="0.2 0 0")


def attrs(d):
    return " ".join(f'{k}="{v}"' for k, v in d.items() if v is not None)


def urdf(ns=NS, robot=None, cyl=None, base=None, rod=None, extra="", joint_type="revolute", prefix="hydro"):
    """A 1-DOF arm (physics.md §8 arm_1dof) with inline annotations; dict entries override, None deletes."""
    r, c, b, o = ({**ROBOT, **(robot or {})}, {**CYL, **(cyl or {})}, {**BASE, **(base or {})}, {**ROD, **(rod or {})})
    limit = '<limit lower="-3" upper="3" effort="1e4" velocity="10"/>' if joint_type != "continuous" else ""
    return f"""<?xml version="1.0"?>
<robot name="mini" {ns}>
  <link name="world"/>
  <link name="pedestal"/>
  <joint name="fix" type="fixed"><parent link="world"/><child link="pedestal"/></joint>
  <link name="link1">
    <inertial><origin xyz="0.25 0 0"/><mass value="4"/>
      <inertia ixx="0.0008" ixy="0" ixz="0" iyy="0.0837" iyz="0" izz="0.0837"/></inertial>
  </link>
  <joint name="joint1" type="{joint_type}"><parent link="pedestal"/><child link="link1"/>
    <origin xyz="0 0 0.3"/><axis xyz="0 -1 0"/>{limit}</joint>
  <link name="tip"/>
  <joint name="tip_joint" type="fixed"><parent link="link1"/><child link="tip"/><origin xyz="0.5 0 0"/></joint>
  <{prefix}:hydraulics {attrs(r)}>
    {extra}
    <{prefix}:cylinder {attrs(c)}>
      <{prefix}:base {attrs(b)}/>
      <{prefix}:rod_end {attrs(o)}/>
    </{prefix}:cylinder>
  </{prefix}:hydraulics>
</robot>
"""


PLAIN_URDF = urdf().split("  <hydro:hydraulics")[0] + "</robot>\n"

SIDECAR = """[hydraulics]
version = 1
{urdf_line}
bulk_modulus = 1.5e9
supply_pressure = 7.0e6
end_effector = "tip"

[[hydraulics.cylinder]]
name = "cyl1"
cap_area = 7.0e-4
head_area = 5.4e-4
stroke = 0.075
cap_dead_volume = 2.0e-6
head_dead_volume = 2.0e-6
flow_coefficient = 1.63e-7
base = {{ link = "pedestal", xyz = [0.0, 0.0, 0.15] }}
rod_end = {{ link = "link1", xyz = [0.2, 0.0, 0.0] }}
"""


def write(tmp_path, text, name="mini.urdf"):
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


def test_the_template_itself_loads(tmp_path):
    robot = hp.load_robot(write(tmp_path, urdf()))
    assert robot.m == 1 and robot.nq == 1
    assert robot.cylinders[0].mid_length == pytest.approx(0.25)
    # and the sidecar template, for the sidecar cases below
    write(tmp_path, PLAIN_URDF, "plain.urdf")
    side = write(tmp_path, SIDECAR.format(urdf_line='urdf = "plain.urdf"'), "mini.hydro.toml")
    assert hp.load_robot(side).cylinders[0].mid_length == pytest.approx(0.25)


# (id, urdf kwargs, error class, message pattern: culprit ... expectation / fix)
URDF_CASES = [
    ("unknown_link", dict(rod=dict(link="link7")), errors.AnnotationError,
     r"cylinder 'cyl1' `rod_end`: unknown link 'link7'\. Links of this URDF: \[.*'link1'.*\]"),
    ("undeclared_prefix", dict(ns=""), errors.AnnotationError,
     r"hydro.*Declare the namespace on <robot>: <robot name=\"\.\.\.\" xmlns:hydro=\"https://hydropin.org/schema/1\">"),
    ("foreign_namespace", dict(ns='xmlns:hydro="https://example.org/other"'), errors.AnnotationError,
     r"<hydraulics> is not in the hydropin namespace.*declare xmlns:hydro=\"https://hydropin.org/schema/1\""),
    ("missing_link_attribute", dict(base=dict(link=None)), errors.AnnotationError,
     r"cylinder 'cyl1' <base>: missing attribute `link`"),
    ("missing_required_field", dict(cyl=dict(stroke=None)), errors.AnnotationError,
     r"cylinder 'cyl1': missing required field `stroke` \(see docs/annotations.md\)"),
    ("zero_cap_area", dict(cyl=dict(cap_area="0")), errors.AnnotationError,
     r"cylinder 'cyl1': `cap_area` must be > 0, got 0"),
    ("negative_head_area", dict(cyl=dict(head_area="-5.4e-4")), errors.AnnotationError,
     r"cylinder 'cyl1': `head_area` must be >= 0, got -0.00054"),
    ("head_area_above_cap_area", dict(cyl=dict(head_area="7.5e-4")), errors.AnnotationError,
     r"cylinder 'cyl1': `head_area` \(0.00075 m²\) must be at most `cap_area` \(0.0007 m²\)"),
    ("zero_stroke", dict(cyl=dict(stroke="0")), errors.AnnotationError,
     r"cylinder 'cyl1': `stroke` must be > 0, got 0"),
    ("negative_stroke", dict(cyl=dict(stroke="-0.075")), errors.AnnotationError,
     r"cylinder 'cyl1': `stroke` must be > 0, got -0.075"),
    ("negative_dead_volume", dict(cyl=dict(head_dead_volume="-2e-6")), errors.AnnotationError,
     r"cylinder 'cyl1': `head_dead_volume` must be > 0, got -2e-06"),
    ("negative_flow_coefficient", dict(cyl=dict(flow_coefficient="-1e-7")), errors.AnnotationError,
     r"cylinder 'cyl1': `flow_coefficient` must be >= 0, got -1e-07"),
    ("nan_parameter", dict(cyl=dict(cap_area="nan")), errors.AnnotationError,
     r"cylinder 'cyl1': `cap_area` must be finite, got 'nan'\. Replace it with a real value"),
    ("inf_bulk_modulus", dict(robot=dict(bulk_modulus="inf")), errors.AnnotationError,
     r"`bulk_modulus` must be finite, got 'inf'"),
    ("not_a_number", dict(cyl=dict(stroke="75mm")), errors.AnnotationError,
     r"cylinder 'cyl1': `stroke` must be a number, got '75mm'\. Write it as a plain decimal"),
    ("supply_not_above_tank", dict(robot=dict(supply_pressure="1e6", tank_pressure="1e6")), errors.AnnotationError,
     r"`supply_pressure` \(1e\+06 Pa\) must exceed `tank_pressure` \(1e\+06 Pa\)"),
    ("non_positive_bulk_modulus", dict(robot=dict(bulk_modulus="0")), errors.AnnotationError,
     r"`bulk_modulus` must be > 0 Pa, got 0\. Typical mineral oil: 1.5e9"),
    ("zero_length_cylinder", dict(base=dict(xyz="0 0 0.3"), rod=dict(xyz="0 0 0")), errors.AnnotationError,
     r"cylinder 'cyl1': zero pin-to-pin length at the nominal posture.*move an attachment point"),
    ("same_rigid_body", dict(base=dict(link="link1", xyz="0.1 0 0")), errors.AnnotationError,
     r"cylinder 'cyl1': base \('link1'\) and rod end \('link1'\) are on the same rigid body.*separated by at least one "
     r"joint"),
    ("start_outside_stroke", dict(cyl=dict(mid_length="0.30")), errors.AnnotationError,
     r"cylinder 'cyl1': at the nominal posture the piston is outside its stroke \(x = -0.05 m.*Adjust `mid_length` or "
     r"`stroke`"),
    ("missing_version", dict(robot=dict(version=None)), errors.AnnotationError,
     r"missing `version`; add version = 1"),
    ("wrong_version", dict(robot=dict(version="2")), errors.AnnotationError,
     r"annotation format version '2' is not supported; this hydropin reads version 1"),
    ("missing_supply_pressure", dict(robot=dict(supply_pressure=None)), errors.AnnotationError,
     r"missing required hydraulics field `supply_pressure` \(Pa\)"),
    ("unknown_cylinder_field", dict(cyl=dict(bore="0.03")), errors.AnnotationError,
     r"cylinder 'cyl1': unknown field\(s\) \['bore'\]; allowed: \[.*'cap_area'.*\]"),
    ("unknown_robot_field", dict(robot=dict(pressure="1")), errors.AnnotationError,
     r"unknown hydraulics field\(s\) \['pressure'\]; allowed"),
    ("unknown_end_effector", dict(robot=dict(end_effector="hand")), errors.AnnotationError,
     r"unknown end_effector frame 'hand'; frames: \[.*'tip'.*\]"),
    ("nominal_unknown_joint", dict(extra='<hydro:nominal joint="elbow" position="0.1"/>'), errors.AnnotationError,
     r"nominal posture names unknown joint 'elbow'; joints: \['joint1'\]"),
    ("negative_joint_damping", dict(robot=dict(joint_damping="-1")), errors.AnnotationError,
     r"`joint_damping` must be >= 0, got -1"),
    ("unknown_element", dict(extra='<hydro:pump flow="1"/>'), errors.AnnotationError,
     r"<hydro:pump>: unknown element; <hydro:hydraulics> holds <hydro:cylinder>, <hydro:nominal> and <hydro:damping>"),
    ("bad_xyz", dict(rod=dict(xyz="0.2 0")), errors.AnnotationError,
     r"cylinder 'cyl1' `rod_end`: `xyz` must have 3 numbers \(x y z in metres\), got '0.2 0'"),
    # continuous joints load now (tests/test_floating_base.py); a planar joint is still refused, by name
    ("planar_joint", dict(joint_type="planar"), errors.ModelError,
     r"joint 'joint1' \(JointModelPlanar\) has nq=4 != nv=3; hydropin supports revolute, prismatic, continuous"),
    ("floating_base_not_bool", dict(robot=dict(floating_base="yes")), errors.AnnotationError,
     r"`floating_base` must be true or false, got 'yes'"),
]


@pytest.mark.parametrize("kwargs,error,pattern", [c[1:] for c in URDF_CASES], ids=[c[0] for c in URDF_CASES])
def test_bad_urdf_annotation(tmp_path, kwargs, error, pattern):
    path = write(tmp_path, urdf(**kwargs))
    with pytest.raises(error, match=pattern) as info:
        hp.load_robot(path)
    assert isinstance(info.value, hp.HydropinError)
    assert str(path) in str(info.value) or "line" in str(info.value), "the message must name the file"


def test_duplicate_cylinder_names(tmp_path):
    second = (f'<hydro:cylinder {attrs(CYL)}><hydro:base {attrs(BASE)}/>'
              '<hydro:rod_end link="link1" xyz="0.3 0 0"/></hydro:cylinder>')
    with pytest.raises(errors.AnnotationError, match=r"cylinder names must be unique; repeated: \['cyl1'\]"):
        hp.load_robot(write(tmp_path, urdf(extra=second)))


def test_not_well_formed_xml(tmp_path):
    with pytest.raises(errors.AnnotationError, match=r"mini.urdf: not well-formed XML"):
        hp.load_robot(write(tmp_path, urdf().replace("</robot>", "</robt>")))


def test_urdf_without_annotations(tmp_path):
    with pytest.raises(errors.AnnotationError, match=r"no hydraulic annotations\. Add a <hydro:hydraulics> "
                                                     r"element.*annotations="):
        hp.load_robot(write(tmp_path, PLAIN_URDF))


def test_unknown_robot_name():
    with pytest.raises(errors.RobotNotFoundError, match=r"no robot 'paper_3dof': not a file, and not a bundled robot "
                                                        r"\(\[.*'paper_2dof'.*\]\)\. Pass a URDF path"):
        hp.load_robot("paper_3dof")
    with pytest.raises(FileNotFoundError):  # the builtin also catches it
        hp.load_robot("paper_3dof")


def test_sidecar_without_urdf(tmp_path):
    side = write(tmp_path, SIDECAR.format(urdf_line=""), "mini.hydro.toml")
    with pytest.raises(errors.AnnotationError, match=r"mini.hydro.toml: a sidecar loaded on its own needs `urdf = "
                                                     r"\"\.\.\.\"` naming the URDF"):
        hp.load_robot(side)


def test_sidecar_pointing_to_a_missing_urdf(tmp_path):
    side = write(tmp_path, SIDECAR.format(urdf_line='urdf = "nowhere.urdf"'), "mini.hydro.toml")
    with pytest.raises(errors.RobotNotFoundError, match=r"URDF .*nowhere.urdf does not exist"):
        hp.load_robot(side)


def test_sidecar_not_toml(tmp_path):
    write(tmp_path, PLAIN_URDF, "plain.urdf")
    side = write(tmp_path, "[hydraulics\nversion = 1\n", "bad.hydro.toml")
    with pytest.raises(errors.AnnotationError, match=r"bad.hydro.toml is not valid TOML"):
        hp.load_robot(tmp_path / "plain.urdf", annotations=side)
    with pytest.raises(errors.AnnotationError, match=r"annotation file .*absent.hydro.toml does not exist; "
                                                     r"check the path"):
        hp.load_robot(tmp_path / "plain.urdf", annotations=tmp_path / "absent.hydro.toml")


def test_sidecar_unknown_link(tmp_path):
    write(tmp_path, PLAIN_URDF, "plain.urdf")
    side = write(tmp_path, SIDECAR.format(urdf_line='urdf = "plain.urdf"').replace('"pedestal"', '"base_link"'),
                 "mini.hydro.toml")
    with pytest.raises(errors.AnnotationError, match=r"mini.hydro.toml: cylinder 'cyl1' `base`: unknown link "
                                                     r"'base_link'\. Links of this URDF"):
        hp.load_robot(side)


# ---------------------------------------------------------------- design variants
def test_replace_cylinder_errors(paper):
    with pytest.raises(errors.ModelError, match=r"cannot change cylinder field `bore`; allowed: \[.*'cap_area'.*\]"):
        paper.replace_cylinder(0, bore=0.05)
    with pytest.raises(errors.ModelError, match=r"robot 'paper_2dof' has no cylinder 'cyl9'; cylinders: \['cyl1', "
                                                r"'cyl2'\]"):
        paper.replace_cylinder("cyl9", stroke=0.1)
    with pytest.raises(errors.ModelError, match=r"cylinder index 5 out of range 0..1"):
        paper.replace_cylinder(5, stroke=0.1)
    with pytest.raises(errors.AnnotationError, match=r"cylinder 'cyl2': `head_area` \(0.0008 m²\) must be at most "
                                                     r"`cap_area`"):
        paper.replace_cylinder("cyl2", head_area=8e-4)
    with pytest.raises(errors.AnnotationError, match=r"cylinder 'cyl1': `stroke` must be > 0 and finite, got nan"):
        paper.replace_cylinder("cyl1", stroke=float("nan"))
    with pytest.raises(errors.AnnotationError, match=r"cylinder 'cyl1': at the nominal posture the piston is outside "
                                                     r"its stroke"):
        paper.replace_cylinder("cyl1", mid_length=0.4)
    with pytest.raises(errors.ModelError, match=r"`base_point` must have shape \(3,\)"):
        paper.replace_cylinder("cyl1", base_point=(0.0, 0.15))


def test_with_fluid_errors(paper):
    with pytest.raises(errors.ModelError, match=r"`supply_pressure` \(1e\+06 Pa\) must exceed `tank_pressure` \(2e\+06 "
                                                r"Pa\)"):
        paper.with_fluid(supply_pressure=1e6, tank_pressure=2e6)
    with pytest.raises(errors.ModelError, match=r"`bulk_modulus` must be > 0"):
        paper.with_fluid(bulk_modulus=-1.0)


# ---------------------------------------------------------------- states
def test_state_errors(paper):
    with pytest.raises(errors.StateError, match=r"`q` must have shape \(2,\), got shape \(3,\)"):
        paper.state(q=[0.0, 0.0, 0.0])
    with pytest.raises(errors.StateError, match=r"`v` must be finite"):
        paper.state(v=[0.0, np.nan])
    with pytest.raises(errors.StateError, match=r"cylinder 'cyl1' is outside its stroke at q = \[0.5, "
                                                r"-1.047198\].*Choose a posture closer to the nominal one"):
        paper.state(q=[0.5, -np.pi / 3])
    with pytest.raises(errors.StateError, match=r"`p_cap` must have shape \(2,\)"):
        paper.state(p_cap=[1e6])
    with pytest.raises(errors.StateError, match=r"`external_force` must have shape \(3,\)"):
        paper.rest_state(external_force=[1.0, 2.0])


def test_wrong_state_shape_in_simulate(paper):
    with pytest.raises(errors.StateError, match=r"`x0` must have shape \(8,\) = \[q \(2\), v \(2\), 2 x 2 hydraulic "
                                                r"entries\] for robot 'paper_2dof', got shape \(6,\)"):
        hp.simulate(paper, np.zeros(6), 1e-3)
    x = paper.rest_state().vector(paper)
    x[5] = np.inf
    with pytest.raises(errors.StateError, match=r"`x0` must be finite; entries \[5\] are not"):
        hp.simulate(paper, x, 1e-3)
    x = paper.rest_state().vector(paper)
    x[0] = 0.6  # cylinder 1 beyond its stroke end
    with pytest.raises(errors.StateError, match=r"cylinder 'cyl1' is outside its stroke"):
        hp.simulate(paper, x, 1e-3)


# ---------------------------------------------------------------- simulate options
SIM_CASES = [
    ("unknown_representation", dict(representation="hamiltonian"), errors.SimulationError,
     r"unknown representation 'hamiltonian'; choose one of \['casimir', 'pressure', 'reduced'\]"),
    ("unknown_method", dict(method="Euler"), errors.SimulationError,
     r"unknown method 'Euler'; choose one of \[.*'RK45'.*'ABM4'.*\]"),
    ("unknown_engine", dict(engine="gpu"), errors.SimulationError,
     r"unknown engine 'gpu'; choose one of \['reference', 'compiled'\]"),
    ("unknown_initial_representation", dict(initial_representation="energy", x0="vector"), errors.SimulationError,
     r"unknown `initial_representation` 'energy'"),
    ("unknown_casimir_reference", dict(representation="casimir", casimir_reference="tank"), errors.SimulationError,
     r"unknown casimir_reference 'tank'; choose one of \['mid', 'area'\]"),
    ("negative_duration", dict(duration=-1.0), errors.SimulationError,
     r"`duration` must be a positive number of seconds, got -1.0"),
    ("zero_rtol", dict(rtol=0.0), errors.SimulationError, r"`rtol` must be a positive number, got 0.0"),
    ("atol_wrong_shape", dict(atol=np.ones(3)), errors.SimulationError,
     r"`atol` must be a positive scalar or a \(8,\) array"),
    ("dt_above_duration", dict(method="RK4", dt=1.0), errors.SimulationError,
     r"`dt` must be in \(0, duration\], got 1.0"),
    ("t_eval_unsorted", dict(t_eval=[0.0, 2e-3, 1e-3]), errors.SimulationError,
     r"`t_eval` must be finite, sorted and within \[0, duration=0.005\]"),
    ("t_eval_beyond_duration", dict(t_eval=[0.0, 0.01]), errors.SimulationError,
     r"`t_eval` must be finite, sorted and within \[0, duration=0.005\]"),
    ("t_eval_2d", dict(t_eval=np.zeros((2, 2))), errors.SimulationError,
     r"`t_eval` must be a non-empty 1-dimensional array of times \[s\]"),
    ("unknown_engine_option", dict(threads=4, engine="reference"), errors.SimulationError,
     r"unknown options \['threads'\] for the reference engine"),
    ("external_force_bad_shape", dict(external_force=[1.0, 2.0]), errors.SimulationError,
     r"`external_force` must be a finite \(3,\) world-frame force \[N\] or a callable d\(t\)"),
    ("input_wrong_length", dict(inputs=hp.inputs.sine([1e-3, 1e-3, 1e-3], 300.0)), errors.SimulationError,
     r"input sine: `amplitude` has 3 entries but the robot has 2 cylinders; give one value per cylinder or a single "
     r"shared value"),
    ("input_function_nan", dict(inputs=lambda t: float("nan")), errors.SimulationError,
     r"input function <lambda> returned array\(\[nan\]\) at t = 0 s; expected 2 finite spool positions"),
    ("external_force_function_nan", dict(external_force=lambda t: [float("nan"), 0.0, 0.0]), errors.SimulationError,
     r"`external_force` returned .* at t = 0 s; expected a finite \(3,\) world-frame force"),
    ("duration_string", dict(duration="1"), errors.SimulationError,
     r"`duration` must be a positive number of seconds, got '1'"),
    ("max_step_negative", dict(max_step=-1.0), errors.SimulationError,
     r"`max_step` must be a positive number of seconds"),
    ("representation_list", dict(representation=["pressure"]), errors.SimulationError,
     r"unknown representation \['pressure'\]; choose one of"),
    ("casimir_reference_unknown", dict(casimir_reference="x"), errors.SimulationError,
     r"unknown casimir_reference 'x'; choose one of \['mid', 'area'\]"),
    ("t_eval_nan", dict(t_eval=[0.0, float("nan")]), errors.SimulationError, r"`t_eval` must be finite, sorted"),
    ("input_not_understood", dict(inputs="sine"), errors.SimulationError,
     r"`inputs` must be None, a hydropin.inputs object \(sine/step/sampled\), a constant, or a callable"),
]


@pytest.mark.parametrize("options,error,pattern", [c[1:] for c in SIM_CASES], ids=[c[0] for c in SIM_CASES])
def test_bad_simulate_options(paper, options, error, pattern):
    options = dict(options)
    duration = options.pop("duration", 5e-3)
    x0 = paper.rest_state()
    if options.pop("x0", None) == "vector":  # initial_representation only applies to vectors
        x0 = x0.vector(paper)
    with pytest.raises(error, match=pattern) as info:
        hp.simulate(paper, x0, duration, **options)
    assert isinstance(info.value, hp.HydropinError)


def test_external_force_needs_an_end_effector(tmp_path):
    robot = hp.load_robot(write(tmp_path, urdf(robot=dict(end_effector=None))))
    with pytest.raises(errors.SimulationError, match=r"`external_force`: robot 'mini' has no end_effector; set "
                                                     r"`end_effector` in its annotations\. Pass "
                                                     r"`external_force_frame=` a frame name"):
        hp.simulate(robot, robot.rest_state(), 1e-3, external_force=[0.0, 0.0, -10.0])


def test_rest_state_that_cannot_balance(tmp_path, paper):
    """paper_2dof with one cylinder only: joint 2 carries gravity no cylinder can take (refused when strict; the
    default holds it as the reported residual, tests/unit/model/test_rest_residual.py)."""
    text = (paper.urdf_text.split("<hydro:cylinder name=\"cyl2\"")[0] + "</hydro:hydraulics>\n</robot>\n")
    robot = hp.load_robot(write(tmp_path, text, "one_cyl.urdf"))
    with pytest.raises(errors.StateError, match=r"the cylinders cannot balance the static load.*rest_state\(\.\.\., "
                                                r"strict=False\)"):
        robot.rest_state(strict=True)
    robot.rest_state(strict=False)


# ---------------------------------------------------------------- inputs
@pytest.mark.parametrize("spec,pattern", [
    ("sine:abc,300", r"input 'sine:abc,300': numbers expected after ':', e.g. sine:0.001,300"),
    ("square:1,2", r"input 'square:1,2' not understood; use sine:AMP,FREQ\[,PHASE\], step:AMP\[,T0\], zero, "
                   r"or a .csv file"),
    ("sine:0.001", r"input 'sine:0.001' not understood; use sine:AMP,FREQ"),
])
def test_bad_input_spec(spec, pattern):
    with pytest.raises(errors.SimulationError, match=pattern):
        parse_spec(spec)


def test_bad_sampled_input(tmp_path):
    with pytest.raises(errors.SimulationError, match=r"sampled input: `t` must be strictly increasing"):
        hp.inputs.sampled([0.0, 0.2, 0.1], [0.0, 1e-3, 0.0])
    with pytest.raises(errors.SimulationError, match=r"sampled input: `u` must have shape \(3,\) or \(3, m\), "
                                                     r"got \(2,\)"):
        hp.inputs.sampled([0.0, 0.1, 0.2], [0.0, 1e-3])
    bad = write(tmp_path, "t,u\n0.0,0.0\n0.1,abc\n", "u.csv")
    with pytest.raises(errors.SimulationError, match=r"input file .*u.csv: expected numeric CSV rows t,u1,...,um"):
        hp.inputs.from_csv(bad)
    with pytest.raises(errors.SimulationError, match=r"input file .*missing.csv: cannot be read"):
        hp.inputs.from_csv(tmp_path / "missing.csv")


# ---------------------------------------------------------------- trajectory files
@pytest.fixture(scope="module")
def saved_bytes(tmp_path_factory):
    robot = hp.load_robot("arm_1dof")
    tr = hp.simulate(robot, robot.rest_state(), 2e-3, hp.inputs.sine(1e-3, 300.0), method="RK4", dt=2e-4)
    path = tr.save(tmp_path_factory.mktemp("traj") / "run.npz")
    return path.read_bytes()


def test_corrupt_trajectory_file(tmp_path, saved_bytes):
    path = write(tmp_path, "this is not a zip archive", "run.npz")
    with pytest.raises(errors.TrajectoryFileError, match=r"run.npz is not a readable hydropin .npz.*Re-run the "
                                                         r"simulation and save it again"):
        hp.Trajectory.load(path)
    flipped = bytearray(saved_bytes)
    mid = len(flipped) // 2
    flipped[mid:mid + 64] = bytes(64)
    (tmp_path / "flipped.npz").write_bytes(bytes(flipped))
    with pytest.raises(errors.TrajectoryFileError, match=r"flipped.npz is not a readable hydropin .npz"):
        hp.Trajectory.load(tmp_path / "flipped.npz")


def test_truncated_trajectory_file(tmp_path, saved_bytes):
    path = tmp_path / "cut.npz"
    path.write_bytes(saved_bytes[: len(saved_bytes) * 2 // 3])
    with pytest.raises(errors.TrajectoryFileError, match=r"cut.npz is not a readable hydropin .npz"):
        hp.Trajectory.load(path)


def test_missing_trajectory_file(tmp_path):
    with pytest.raises(errors.TrajectoryFileError, match=r"trajectory file .*nothing.npz does not exist"):
        hp.Trajectory.load(tmp_path / "nothing.npz")


def test_foreign_npz(tmp_path):
    np.savez(tmp_path / "foreign.npz", t=np.arange(3.0))
    with pytest.raises(errors.TrajectoryFileError, match=r"foreign.npz has no valid `meta` entry; "
                                                         r"it was not written by hydropin"):
        hp.Trajectory.load(tmp_path / "foreign.npz")
    np.savez(tmp_path / "other.npz", meta=np.array('{"format": "other/9"}'), t=np.arange(3.0))
    with pytest.raises(errors.TrajectoryFileError, match=r"other.npz: format 'other/9' is not 'hydropin-trajectory/1'"):
        hp.Trajectory.load(tmp_path / "other.npz")
    np.savez(tmp_path / "few.npz", meta=np.array('{"format": "hydropin-trajectory/1"}'), t=np.arange(3.0))
    with pytest.raises(errors.TrajectoryFileError, match=r"few.npz lacks arrays \[.*'q'.*\]; "
                                                         r"it is truncated or from another tool"):
        hp.Trajectory.load(tmp_path / "few.npz")


def test_pickled_trajectory_is_refused(tmp_path, saved_bytes):
    """An object array needs pickle; loading must not execute it."""
    with np.load(__import__("io").BytesIO(saved_bytes)) as z:
        arrays = {k: z[k] for k in z.files}
    arrays["q"] = np.array([object()] * arrays["t"].size, dtype=object)
    np.savez(tmp_path / "pickled.npz", **arrays)
    with pytest.raises(errors.TrajectoryFileError, match=r"pickled.npz is not a readable hydropin .npz"):
        hp.Trajectory.load(tmp_path / "pickled.npz")


def test_every_error_class_is_a_hydropin_error_and_a_builtin():
    for cls, builtin in [(errors.AnnotationError, ValueError), (errors.RobotNotFoundError, FileNotFoundError),
                         (errors.ModelError, ValueError), (errors.StateError, ValueError),
                         (errors.SimulationError, RuntimeError), (errors.TrajectoryFileError, ValueError),
                         (errors.DesignError, ValueError)]:
        assert issubclass(cls, hp.HydropinError) and issubclass(cls, builtin)


# ------------------------------------- the CLI: one line, no traceback, exit 1 (run failure) or 2 (usage)
@pytest.mark.parametrize("case,code", [("unknown_robot", 1), ("bad_annotation", 1), ("bad_input_spec", 2)])
def test_cli_prints_the_error_without_traceback(tmp_path, case, code):
    import subprocess
    import sys

    if case == "unknown_robot":
        argv, pattern = ["simulate", "paper_3dof"], r"no robot 'paper_3dof'.*Pass a URDF path"
    elif case == "bad_annotation":
        path = write(tmp_path, urdf(cyl=dict(head_area="9e-4")))
        argv, pattern = ["simulate", str(path)], r"`head_area` \(0.0009 m²\) must be at most `cap_area`"
    else:
        argv = ["simulate", "arm_1dof", "--input", "square:1,2", "--duration", "1e-3"]
        pattern = r"input 'square:1,2' not understood"
    proc = subprocess.run([sys.executable, "-m", "hydropin", *argv], capture_output=True, text=True, timeout=120)
    assert proc.returncode == code, proc.stderr
    assert "Traceback" not in proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("hydropin: error: "), proc.stderr
    import re

    assert re.search(pattern, lines[0]), lines[0]


def test_trajectory_file_with_inconsistent_lengths(tmp_path, saved_bytes):
    import io

    with np.load(io.BytesIO(saved_bytes)) as z:
        arrays = {k: z[k] for k in z.files}
    arrays["q"] = arrays["q"][:-1]
    np.savez(tmp_path / "short.npz", **arrays)
    with pytest.raises(errors.TrajectoryFileError,
                       match=r"short.npz: arrays \['q'\] do not share the time axis of `t`"):
        hp.Trajectory.load(tmp_path / "short.npz")


def test_input_constructors_check_their_numbers():
    with pytest.raises(errors.SimulationError, match=r"input step: `amplitude` must be a finite number"):
        hp.inputs.step(float("nan"))
    with pytest.raises(errors.SimulationError, match=r"input sine: `frequency` must be a number or one number per "
                                                     r"cylinder, got 'a'"):
        hp.inputs.sine(1e-3, "a")
    with pytest.raises(errors.SimulationError, match=r"input sine: `amplitude` must be a finite number or 1-D array"):
        hp.inputs.sine(np.zeros((2, 2)), 1.0)
    with pytest.raises(errors.SimulationError, match=r"sampled input: `t` and `u` must be finite"):
        hp.inputs.sampled([0.0, float("nan")], [0.0, 1e-3])


def test_hand_made_state_is_checked(paper):
    from hydropin.model.robot import State

    good = paper.rest_state()
    outside = State(np.array([0.6, good.q[1]]), good.v, good.p_cap, good.p_head)   # cylinder 1 beyond its stroke
    with pytest.raises(errors.StateError, match=r"cylinder 'cyl1' is outside its stroke"):
        hp.simulate(paper, outside, 1e-3)
    with pytest.raises(errors.StateError, match=r"`q` must have shape \(2,\)"):
        hp.simulate(paper, State(np.zeros(3), good.v, good.p_cap, good.p_head), 1e-3)
    with pytest.raises(errors.StateError, match=r"`p_cap` must be finite"):
        hp.simulate(paper, State(good.q, good.v, np.array([np.nan, 1e6]), good.p_head), 1e-3)


@pytest.mark.parametrize("method", ["RK4"])
def test_reference_engine_reports_a_piston_leaving_its_stroke(paper_no_stops, method):
    """Full valve opening drives cyl1 into its end cap after ~0.27 s (as in the compiled engine's test)."""
    paper = paper_no_stops   # leaving the stroke is an error only without end stops
    with pytest.raises(errors.SimulationError, match=r"cylinder 'cyl1' left its stroke at t = 0\.2\d+ s .*Reduce the "
                                                     r"input"):
        hp.simulate(paper, paper.rest_state(), 0.4, hp.inputs.step(1.0), method=method, dt=1e-4, rtol=1e-6,
                    engine="reference")


def test_state_defaults_work_on_robots_with_undriven_joints():
    """ur5 has 2 cylinders on 6 joints: rest_state(strict=True) refuses an exact balance, state() uses least
    squares (as the default rest_state() does)."""
    from conftest import HAVE_ERD

    if not HAVE_ERD:
        pytest.skip("example-robot-data is not installed")
    ur5 = hp.load_robot("ur5")
    with pytest.raises(errors.StateError, match=r"cannot balance the static load.*strict=False"):
        ur5.rest_state(strict=True)
    st = ur5.state()
    np.testing.assert_allclose(st.p_cap, ur5.rest_state(strict=False).p_cap)
