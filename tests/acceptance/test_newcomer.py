"""A newcomer's first day on their own robot (issue 10): one group of tests per friction point.

1. trajectories record the robot source; ``hydropin replay`` finds it, or says to pass ``--robot``;
2. ``load_robot`` knows example-robot-data names and the ``example-robot-data:`` prefix;
3. the CLI: ``--version``, defaults in every ``--help``, exit 1 (failure) / 2 (usage), ``-q``/``-v``,
   messages in CLI syntax, the Python API's defaults;
4. a progress line while the compiled engine compiles;
5. the ``--plot`` figure: units per joint type, u, x with the stroke band, force, a legend that fits;
6. documented support, URDF damping, a nominal posture inside the joint limits;
7. one naming scheme for cylinder ends; public ``hp.cylinder_kinematics``;
8. per-cylinder ``--input``.

Command lines run through subprocess (``python -m hydropin``), as a user runs them.
"""

from __future__ import annotations

import inspect
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from _content import assert_figure, assert_replay
from conftest import HAVE_ERD

import hydropin as hp
from hydropin import errors

ROOT = Path(__file__).resolve().parents[2]
NS = 'xmlns:hydro="https://hydropin.org/schema/1"'
needs_erd = pytest.mark.skipif(not HAVE_ERD, reason="example-robot-data not installed")


def cli(*args, cwd=None, env=None, timeout=300):
    """``hydropin ARGS`` in a subprocess: (exit code, stdout, stderr)."""
    res = subprocess.run([sys.executable, "-m", "hydropin", *map(str, args)], cwd=cwd, capture_output=True,
                         text=True, timeout=timeout, env={**os.environ, "MPLBACKEND": "Agg", **(env or {})})
    return res.returncode, res.stdout, res.stderr


def one_error_line(err: str, code: int, expected: int) -> str:
    assert code == expected, err
    assert "Traceback" not in err, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("hydropin: error: "), err
    return lines[0]


def chain_urdf(n_revolute: int = 2, *, prismatic: bool = True, damping: str = "", joint_damping: str | None = "10",
               nominal: str = "", cyl_ends: str | None = None, limits=(-3.0, 3.0), annotate: bool = True) -> str:
    """A planar chain: ``n_revolute`` revolute joints j1.. and optionally a prismatic ``slide`` (limits
    [0.02, 0.12], 0 outside them), one cylinder on j1 and one on the slide, flat end names as attributes."""
    links, joints = [], []
    parent = "base"
    for i in range(1, n_revolute + 1):
        links.append(f'<link name="l{i}"><inertial><origin xyz="0.15 0 0"/><mass value="1"/>'
                     '<inertia ixx="1e-3" iyy="1e-2" izz="1e-2" ixy="0" ixz="0" iyz="0"/></inertial></link>')
        origin = "0 0 0.3" if i == 1 else "0.3 0 0"
        joints.append(f'<joint name="j{i}" type="revolute"><parent link="{parent}"/><child link="l{i}"/>'
                      f'<origin xyz="{origin}"/><axis xyz="0 -1 0"/>'
                      f'<limit lower="{limits[0]}" upper="{limits[1]}" effort="1e4" velocity="10"/>{damping}</joint>')
        parent = f"l{i}"
    cyl2 = ""
    if prismatic:
        links.append('<link name="slider"><inertial><origin xyz="0.05 0 0"/><mass value="0.5"/>'
                     '<inertia ixx="1e-4" iyy="1e-3" izz="1e-3" ixy="0" ixz="0" iyz="0"/></inertial></link>')
        joints.append(f'<joint name="slide" type="prismatic"><parent link="{parent}"/><child link="slider"/>'
                      '<origin xyz="0.3 0 0"/><axis xyz="1 0 0"/>'
                      f'<limit lower="0.02" upper="0.12" effort="1e4" velocity="1"/>{damping}</joint>')
        cyl2 = (f'<hydro:cylinder name="slide_cyl" cap_area="4.9e-4" head_area="2.9e-4" stroke="0.1" '
                f'cap_dead_volume="1e-6" head_dead_volume="1e-6" flow_coefficient="5e-5" '
                f'base_link="{parent}" base_point="0.05 0 0.03" rod_link="slider" rod_point="0 0 0.03"/>')
    # base_point z = 0.05 (was 0.12): the mid-stroke length is 0.234 m, longer than the 0.2 m stroke
    # (a shorter one is warned about at load, see tests/test_validity.py).
    ends = cyl_ends if cyl_ends is not None else \
        'base_link="base" base_point="0.12 0 0.05" rod_link="l1" rod_point="0.2 0 -0.03"'
    jd = f'joint_damping="{joint_damping}"' if joint_damping is not None else ""
    hyd = f"""<hydro:hydraulics version="1" bulk_modulus="1.5e9" supply_pressure="16e6" {jd}>
    {nominal}
    <hydro:cylinder name="cyl1" cap_area="1.2566e-3" head_area="7.657e-4" stroke="0.2"
        cap_dead_volume="2e-6" head_dead_volume="2e-6" flow_coefficient="1e-4" {ends}/>
    {cyl2}
  </hydro:hydraulics>""" if annotate else ""
    return f"""<?xml version="1.0"?>
<robot name="chain" {NS}>
  <link name="world"/><link name="base"/>
  <joint name="fix" type="fixed"><parent link="world"/><child link="base"/></joint>
  {' '.join(links)}
  {' '.join(joints)}
  {hyd}
</robot>
"""


def write(tmp_path, text, name="chain.urdf") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


PANDA_SIDECAR = """[hydraulics]
version = 1
urdf = "{urdf}"
bulk_modulus = 1.5e9
supply_pressure = 16.0e6
[hydraulics.nominal]
panda_joint2 = 0.3
[[hydraulics.cylinder]]
name = "elbow"
base_link = "panda_link3"
base_point = [0.1, 0.0, 0.0]
rod_link = "panda_link4"
rod_point = [0.0, 0.1, 0.0]
cap_area = 2.0e-4
head_area = 1.2e-4
stroke = 0.08
cap_dead_volume = 2.0e-6
head_dead_volume = 2.0e-6
flow_coefficient = 2.0e-5
"""


# ============================================================== 1. robot source and replay
@pytest.fixture()
def path_robot_run(tmp_path):
    """A robot loaded from a URDF path (not bundled), simulated by the CLI into run.npz."""
    proj = tmp_path / "proj"
    proj.mkdir()
    urdf = write(proj, chain_urdf(1, prismatic=False), "myarm.urdf")
    code, out, err = cli("simulate", urdf, "--duration", "0.01", "--samples", "21", "--out", proj / "run.npz",
                         "-q", cwd=tmp_path)
    assert code == 0, err
    return proj, urdf


def test_trajectory_records_the_robot_source(path_robot_run, tmp_path):
    proj, urdf = path_robot_run
    traj = hp.Trajectory.load(proj / "run.npz")
    assert traj.robot_source["robot"] == str(urdf.resolve())
    assert traj.robot_source["annotations"] is None
    assert traj.robot_source["robot_relative"] == "myarm.urdf"
    # bundled robots and sidecars are recorded as given / resolved
    paper = hp.load_robot("paper_2dof")
    t2 = hp.simulate(paper, paper.rest_state(), 1e-3)
    assert t2.robot_source == {"robot": "paper_2dof", "annotations": None}
    t2.save(tmp_path / "p.npz")
    assert hp.Trajectory.load(tmp_path / "p.npz").robot_source["robot"] == "paper_2dof"


def test_replay_finds_a_non_bundled_robot_and_its_moved_folder(path_robot_run, tmp_path):
    proj, _ = path_robot_run
    code, out, err = cli("replay", proj / "run.npz", "--html", tmp_path / "a.html")
    assert code == 0, err
    assert_replay(tmp_path / "a.html")
    moved = shutil.move(str(proj), str(tmp_path / "moved"))       # the whole project folder moved
    code, out, err = cli("replay", Path(moved) / "run.npz", "--html", tmp_path / "b.html")
    assert code == 0, err


def test_replay_of_a_robot_that_is_gone_says_to_pass_robot(path_robot_run, tmp_path):
    proj, urdf = path_robot_run
    shutil.move(str(urdf), str(tmp_path / "elsewhere.urdf"))
    code, out, err = cli("replay", proj / "run.npz", "--html", tmp_path / "c.html")
    line = one_error_line(err, code, 1)
    assert "myarm.urdf" in line and "no longer there" in line and "--robot" in line
    code, out, err = cli("replay", proj / "run.npz", "--html", tmp_path / "c.html", "--robot",
                         tmp_path / "elsewhere.urdf")
    assert code == 0, err


def test_readme_mentions_replay_robot_option():
    readme = (ROOT / "README.md").read_text()
    assert "--robot" in readme and "records" in readme


# ============================================================== 2. example-robot-data
@needs_erd
def test_example_robot_data_prefix_path_and_name(tmp_path):
    side = write(tmp_path, PANDA_SIDECAR.format(urdf="example-robot-data:panda"), "panda.hydro.toml")
    a = hp.load_robot("example-robot-data:panda_description/urdf/panda.urdf", annotations=side)
    b = hp.load_robot("panda", annotations=side)                   # a bare example-robot-data name
    c = hp.load_robot(side)                                        # the sidecar names its URDF by name
    for r in (a, b, c):
        assert r.nq == 9 and r.cylinder_names == ["elbow"]
    assert a.origin["robot"] == "example-robot-data:panda_description/urdf/panda.urdf"
    assert b.origin["robot"] == a.origin["robot"]


@needs_erd
def test_bare_example_robot_data_urdf_asks_for_a_sidecar():
    with pytest.raises(errors.AnnotationError, match=r"panda: no hydraulic annotations.*--annotations "
                                                     r"panda\.hydro\.toml"
                                                     r".*Joints: panda_joint1 \(revolute\)"):
        hp.load_robot("panda")
    with pytest.raises(errors.RobotNotFoundError,
                       match=r"no such robot or file in example-robot-data.*names: .*'panda'"):
        hp.load_robot("example-robot-data:no_such_robot")


@needs_erd
def test_bundled_names_win_over_example_robot_data():
    assert hp.load_robot("ur5").m == 2                             # the bundled hydraulic UR5
    with pytest.raises(errors.AnnotationError, match="no hydraulic annotations"):
        hp.load_robot("example-robot-data:ur5")                    # the plain URDF


@needs_erd
@pytest.mark.slow
def test_cli_simulates_panda_with_a_sidecar(tmp_path):
    write(tmp_path, PANDA_SIDECAR.format(urdf="example-robot-data:panda"), "panda.hydro.toml")
    code, out, err = cli("simulate", "panda", "--annotations", "panda.hydro.toml", "--duration", "0.002",
                         "--samples", "5", cwd=tmp_path)
    assert code == 0, err
    # 1 cylinder on 9 joints: its least-squares balance needs impossible pressures, so the run starts
    # with zero cylinder force, and says so.
    assert "least-squares balance" in err and "zero cylinder force" in err


# ============================================================== 3. the CLI
def test_version():
    code, out, err = cli("--version")
    assert code == 0 and out.strip() == f"hydropin {hp.__version__}"


@pytest.mark.parametrize("command,expect", [
    ("simulate", ["(default: pressure)", "(default: auto)", "(default: 1e-08)", "else reference; reference "
                  "(numpy) or compiled (generated C; compiles once per robot topology) (default: auto)",
                  "(default: 1.0)", "(default: 1001)"]),
    ("paper", ["(default: hydropin-paper)", "(auto: compiled when casadi is installed, else reference) "
               "(default: auto)", "(default: 1e-07)"]),
    ("replay", ["(default 30)", "(default: where the trajectory"]),
    ("optimize", ["(default 50)", "default: pso", "default: pressure"]),
    ("sweep", ["default results.sqlite", "default: CPU count"]),
])
def test_help_shows_the_defaults(command, expect):
    code, out, err = cli(command, "--help")
    assert code == 0, err
    flat = " ".join(out.split())
    for text in expect:
        assert text in flat, (text, out)
    assert "-q, --quiet" in out and "-v, --verbose" in out


def test_cli_defaults_are_the_python_api_defaults():
    from hydropin.apps.cli import build_parser

    sim, options = inspect.signature(hp.simulate).parameters, hp.SimOptions()   # the options' one default each
    sub = next(a for a in build_parser()._actions if a.dest == "command").choices["simulate"]
    for option in ("rtol", "representation", "engine"):
        assert sub.get_default(option) == getattr(options, option), option
    assert sub.get_default("duration") == sim["duration"].default
    # The one planned difference (issue 14): the command line picks its integrator (method="auto"),
    # while hp.simulate keeps RK45 so that scripts reproduce their numbers; "auto" is one argument away.
    assert sub.get_default("method") == "auto" and options.method == "RK45"
    assert "auto" in inspect.getdoc(hp.simulate)


def test_readme_quick_start_uses_the_cli_default_representation():
    readme = (ROOT / "README.md").read_text()
    quick = readme.split("## Quick start", 1)[1].split("\n## ", 1)[0]
    code = quick.split("```python", 1)[1].split("```", 1)[0]
    command = re.search(r"`(hydropin simulate [^`]*)`", quick).group(1)
    assert "representation" not in code and "--representation" not in command    # both use the default
    # the first screen keeps exactly the two set-up commands
    assert 'pip install ".[all]" && hydropin paper' in quick and 'pip install ".[test]" && pytest' in quick


def test_exit_codes_usage_2_failure_1(tmp_path):
    code, out, err = cli("simulate", "paper_2dof", "--no-such-option")
    assert code == 2 and "usage:" in err and "Traceback" not in err
    code, out, err = cli("simulate", "paper_2dof", "--input", "square:1,2")
    one_error_line(err, code, 2)
    code, out, err = cli("replay", tmp_path / "x.npz")
    assert "nothing to do" in one_error_line(err, code, 2)
    code, out, err = cli("simulate", "no_such_robot")
    assert "no robot 'no_such_robot'" in one_error_line(err, code, 1)
    code, out, err = cli("simulate", "paper_2dof", "--duration", "0.5", "--method", "RK4",
                         "--dt", "1e-2")   # a fixed step far beyond the oil column's stability limit: the run fails
    assert "crushed a chamber through its end stop" in one_error_line(err, code, 1)


def test_engine_and_method_mismatch_is_a_usage_error_in_cli_words():
    code, out, err = cli("simulate", "arm_1dof", "--method", "ROS23", "--engine", "reference")
    assert "--method ROS23" in (line := one_error_line(err, code, 2)) and "--engine compiled" in line
    code, out, err = cli("simulate", "arm_1dof", "--method", "DOP853", "--engine", "compiled")
    assert "--engine reference" in (line := one_error_line(err, code, 2)) and "engine='" not in line


def test_messages_use_cli_syntax(tmp_path):
    plain = write(tmp_path, chain_urdf(annotate=False))
    code, out, err = cli("simulate", plain)
    line = one_error_line(err, code, 1)
    assert "--annotations chain.hydro.toml" in line
    assert not re.search(r"pass annotations=", line)


def test_quiet_and_verbose():
    code, out, err = cli("simulate", "arm_1dof", "--duration", "0.002", "-q")
    assert code == 0 and out == "" and err == ""
    code, out, err = cli("-q", "simulate", "arm_1dof", "--duration", "0.002")
    assert code == 0 and out == ""
    code, out, err = cli("simulate", "arm_1dof", "--duration", "0.002", "-v")
    assert code == 0 and "rhs_count:" in out and "time loop" in out
    code, out, err = cli("simulate", "no_such_robot", "-v")
    assert code == 1 and "Traceback" in err                     # -v shows where it failed


# ============================================================== 4. compile progress
def test_compiled_engine_says_it_compiles_once(tmp_path):
    env = {"HYDROPIN_CACHE_DIR": str(tmp_path / "cache")}
    args = ("simulate", "arm_1dof", "--engine", "compiled", "--duration", "0.01")
    code, out, err = cli(*args, env=env)
    assert code == 0, err
    assert "compiling the C kernel for 'arm_1dof'" in err
    assert "kernel compiled in" in out and "in all" in out
    code, out, err = cli(*args, env=env)
    assert code == 0 and "compiling" not in err and "kernel from the cache" in out
    env2 = {"HYDROPIN_CACHE_DIR": str(tmp_path / "cache2")}
    code, out, err = cli(*args, "-q", env=env2)
    assert code == 0 and err == ""


# ============================================================== 5. the plot
def _labels(fig):
    return [ax.get_ylabel() for ax in fig.axes]


def test_plot_units_per_joint_type_and_hydraulic_panels(tmp_path):
    from hydropin.results.plotting import plot_trajectory

    robot = hp.load_robot(write(tmp_path, chain_urdf(1, prismatic=True)))
    traj = hp.simulate(robot, robot.rest_state(), 0.02, hp.inputs.sine([1e-3, 1e-3], 20.0))
    fig = plot_trajectory(traj)                                   # robot from traj.robot_source
    labels = " | ".join(_labels(fig))
    assert re.search(r"q − q\(0\) \[m?rad\]\nrevolute", labels), labels
    assert re.search(r"q − q\(0\) \[mm\]\nprismatic", labels), labels
    for text in ("u (spool) [mm]", "piston x [mm]", "cylinder force", "p+ solid, p− dashed"):
        assert text in labels, labels
    x_ax = next(ax for ax in fig.axes if ax.get_ylabel().startswith("piston x"))
    lo, hi = x_ax.get_ylim()
    assert hi >= 100.0 and lo <= -100.0                           # the stroke band ±L/2 = ±100 mm is shown
    q_legend = [t.get_text() for t in fig.axes[1].get_legend().get_texts()]
    assert q_legend == ["slide (q0 = +0.0700 m)"]


def test_many_joints_put_the_legend_beside_the_axes(tmp_path):
    from hydropin.results.plotting import LEGEND_INSIDE_MAX, plot_trajectory

    robot = hp.load_robot(write(tmp_path, chain_urdf(8, prismatic=False)))
    traj = hp.simulate(robot, robot.state(), 0.002)
    fig = plot_trajectory(traj, tmp_path / "many.png")
    ax = fig.axes[0]
    assert len(ax.get_lines()) == 8 > LEGEND_INSIDE_MAX
    fig.canvas.draw()
    leg = ax.get_legend().get_window_extent()
    assert leg.x0 >= ax.get_window_extent().x1 - 1                 # right of the axes: hides no curve
    assert_figure(tmp_path / "many.png")


def test_cli_plot(tmp_path):
    code, out, err = cli("simulate", "paper_2dof", "--duration", "0.01", "--plot", "r.png", cwd=tmp_path)
    assert code == 0, err
    assert_figure(tmp_path / "r.png")


# ============================================================== 6. support, damping, nominal posture
def test_docs_say_what_is_supported():
    for doc in ("README.md", "docs/annotations.md"):
        text = " ".join((ROOT / doc).read_text().split())
        assert "prismatic" in text and "continuous" in text and "floating" in text and "mimic" in text, doc


def test_urdf_damping_is_used_without_joint_damping(tmp_path):
    robot = hp.load_robot(write(tmp_path, chain_urdf(2, damping='<dynamics damping="7"/>', joint_damping=None)))
    np.testing.assert_array_equal(robot.joint_damping, [7.0, 7.0, 7.0])
    robot = hp.load_robot(write(tmp_path, chain_urdf(2, damping='<dynamics damping="7"/>', joint_damping="10")))
    np.testing.assert_array_equal(robot.joint_damping, [10.0, 10.0, 10.0])   # explicit joint_damping wins
    robot = hp.load_robot(write(tmp_path, chain_urdf(
        2, damping='<dynamics damping="7"/>', joint_damping=None, nominal='<hydro:damping joint="j2" value="3"/>')))
    np.testing.assert_array_equal(robot.joint_damping, [7.0, 3.0, 7.0])      # per-joint entries win over both
    robot = hp.load_robot(write(tmp_path, chain_urdf(2, joint_damping=None)))
    np.testing.assert_array_equal(robot.joint_damping, 0.0)                  # neither: no damping


def test_unlisted_nominal_joints_stay_inside_their_limits(tmp_path):
    robot = hp.load_robot(write(tmp_path, chain_urdf(2, prismatic=True)))
    np.testing.assert_allclose(robot.q_nominal, [0.0, 0.0, 0.07])            # 0 within ±3, slide at the midpoint
    robot = hp.load_robot(write(tmp_path, chain_urdf(2, prismatic=False, limits=(0.5, 1.5))))
    np.testing.assert_allclose(robot.q_nominal, [1.0, 1.0])
    robot = hp.load_robot(write(tmp_path, chain_urdf(2, prismatic=False, limits=(0.5, 1.5),
                                                     nominal='<hydro:nominal joint="j1" position="0.6"/>')))
    np.testing.assert_allclose(robot.q_nominal, [0.6, 1.0])                  # a listed joint is taken as given


def test_docs_state_the_damping_and_nominal_rules():
    text = " ".join((ROOT / "docs" / "annotations.md").read_text().split())
    assert "<dynamics damping>" in text and "midpoint" in text


# ============================================================== 7. naming, kinematics
SIDECAR_FLAT = """[hydraulics]
version = 1
urdf = "chain.urdf"
bulk_modulus = 1.5e9
supply_pressure = 16e6
[[hydraulics.cylinder]]
name = "cyl1"
cap_area = 1.2566e-3
head_area = 7.657e-4
stroke = 0.2
cap_dead_volume = 2e-6
head_dead_volume = 2e-6
flow_coefficient = 1e-4
{ends}
"""


@pytest.mark.parametrize("ends", [
    'base_link = "base"\nbase_point = [0.12, 0, 0.05]\nrod_link = "l1"\nrod_point = [0.2, 0, -0.03]',
    'base = { link = "base", xyz = [0.12, 0, 0.05] }\nrod_end = { link = "l1", xyz = [0.2, 0, -0.03] }',
    'base_link = "base"\nbase_point = [0.12, 0, 0.05]\nrod_end_link = "l1"\nrod_end_point = [0.2, 0, -0.03]',
])
def test_one_naming_scheme_with_aliases(tmp_path, ends):
    write(tmp_path, chain_urdf(1, prismatic=False, annotate=False))
    robot = hp.load_robot(write(tmp_path, SIDECAR_FLAT.format(ends=ends), "chain.hydro.toml"))
    c = robot.cylinders[0]
    assert (c.base_link, c.base_point, c.rod_link, c.rod_point) == ("base", (0.12, 0.0, 0.05), "l1", (0.2, 0.0, -0.03))


def test_urdf_accepts_both_spellings_and_refuses_an_end_given_twice(tmp_path):
    nested = '><hydro:base link="base" xyz="0.12 0 0.05"/><hydro:rod_end link="l1" xyz="0.2 0 -0.03"/></hydro:cylinder'
    text = chain_urdf(1, prismatic=False, cyl_ends="").replace('flow_coefficient="1e-4" />',
                                                               'flow_coefficient="1e-4"' + nested + ">")
    a = hp.load_robot(write(tmp_path, text, "nested.urdf"))
    b = hp.load_robot(write(tmp_path, chain_urdf(1, prismatic=False), "flat.urdf"))
    assert a.cylinders[0].rod_point == b.cylinders[0].rod_point == (0.2, 0.0, -0.03)
    twice = write(tmp_path, SIDECAR_FLAT.format(
        ends='base = { link = "base", xyz = [0, 0, 0.1] }\nbase_link = "base"\nbase_point = [0, 0, 0.1]\n'
             'rod_link = "l1"\nrod_point = [0.2, 0, 0]'), "twice.hydro.toml")
    write(tmp_path, chain_urdf(1, prismatic=False, annotate=False))
    with pytest.raises(errors.AnnotationError, match=r"the base end is given twice"):
        hp.load_robot(twice)


def test_replace_cylinder_accepts_the_aliases(paper):
    a = paper.replace_cylinder("cyl1", rod_point=(0.21, 0.0, 0.0))
    b = paper.replace_cylinder("cyl1", rod_end_point=(0.21, 0.0, 0.0))
    assert a.cylinders[0].rod_point == b.cylinders[0].rod_point == (0.21, 0.0, 0.0)


def test_public_cylinder_kinematics(paper):
    q = paper.q_nominal + np.array([0.05, -0.02])
    v = np.array([0.3, -0.1])
    kin = hp.cylinder_kinematics(paper, q, v)
    assert isinstance(kin, hp.CylinderKinematics)
    assert kin.l.shape == kin.x.shape == kin.xdot.shape == kin.stroke.shape == kin.margin.shape == (2,)
    assert kin.G.shape == (2, 2) and kin.e.shape == kin.r_base.shape == kin.r_rod.shape == (2, 3)
    np.testing.assert_allclose(kin.xdot, kin.G @ v)
    np.testing.assert_allclose(kin.moment_arms, kin.G)
    np.testing.assert_allclose(kin.margin, paper.params.stroke / 2 - np.abs(kin.x))
    # paper_2dof at the nominal posture: the moment arm of cyl1 is b1·a1/l1 = 0.2·0.15/0.25 = 0.12 m
    np.testing.assert_allclose(paper.cylinder_state().G[0, 0], 0.12, rtol=1e-12)
    np.testing.assert_allclose(paper.cylinder_state(q, v).l, kin.l)
    with pytest.raises(errors.StateError, match=r"`q` must have shape \(2,\)"):
        hp.cylinder_kinematics(paper, [0.0])
    doc = hp.CylinderKinematics.__doc__
    for name in ("l :", "x :", "G :", "xdot :", "stroke :", "moment arm"):
        assert name in doc, name


def test_annotation_docs_name_one_scheme():
    text = (ROOT / "docs" / "annotations.md").read_text()
    for name in ("base_link", "base_point", "rod_link", "rod_point", "rod_end", "cylinder_kinematics"):
        assert name in text, name


# ============================================================== 8. per-cylinder inputs
def test_parse_per_cylinder_inputs():
    from hydropin.apps.cli import UsageError, parse_input

    sine = parse_input("sine:1e-3/2e-3,300")
    np.testing.assert_allclose(sine.value(1.0 / 1200.0), [1e-3, 2e-3])
    np.testing.assert_allclose(parse_input("sine:1e-3,300/150,0").value(1 / 1200.0),
                               [1e-3, 1e-3 * np.sin(np.pi / 4)], atol=1e-15)
    np.testing.assert_allclose(parse_input("step:1e-3/-1e-3").value(0.0), [1e-3, -1e-3])
    np.testing.assert_allclose(parse_input("sine:0.001,300").value(1 / 1200.0), 1e-3)   # the shared form stays
    for bad in ("sine:1e-3/x,300", "square:1", "step:1e-3,0.1/0.2"):
        with pytest.raises(UsageError):
            parse_input(bad)


def test_cli_per_cylinder_input(tmp_path):
    code, out, err = cli("simulate", "paper_2dof", "--input", "sine:1e-3/2e-3,300", "--duration", "0.01",
                         "--out", "r.npz", "-q", cwd=tmp_path)
    assert code == 0, err
    traj = hp.Trajectory.load(tmp_path / "r.npz")
    np.testing.assert_allclose(np.ptp(traj.u, axis=0), [2e-3, 4e-3], rtol=1e-2)
    code, out, err = cli("simulate", "paper_2dof", "--input", "sine:1e-3/2e-3/3e-3,300")
    line = one_error_line(err, code, 2)
    assert "3 entries but the robot has 2 cylinders" in line and "cyl1" in line


def test_help_documents_the_per_cylinder_form():
    code, out, err = cli("simulate", "--help")
    assert "sine:1e-3/2e-3,300" in out
