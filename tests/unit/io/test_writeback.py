"""Writing a design back (hydropin.io.writeback): sidecar and URDF round trips reproduce the design exactly.

Every comparison is exact (``==`` on design tables, objective values and simulated states): the
writers print each float as its shortest round-trip text, so a reloaded design is the same design,
not a close one.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
import tomllib
from conftest import erd_param

import hydropin as hp
from hydropin.design.objectives import BUILTIN, manipulability
from hydropin.design.optimize import pso
from hydropin.design.problem import DesignProblem, StepResponse
from hydropin.design.space import DesignSpace, DesignVariable, planar_arm_space
from hydropin.errors import ModelError, OutputError

LOCAL = ("paper_2dof", "excavator_3dof", "arm_1dof")


# --------------------------------------------------------------------------- helpers
def _objectives(robot, names=None) -> dict:
    """Built-in objectives (default: every one the robot supports) at its own design (x = nominal
    of a one-variable space)."""
    if names is None:
        names = [n for n, o in BUILTIN.items() if o.refusal(robot) is None]
    c = robot.cylinders[0]
    space = DesignSpace((DesignVariable("A", 0.5 * c.cap_area, 2.0 * c.cap_area, field="cap_area", cylinder=c.name),))
    problem = DesignProblem(robot, space, names, normalize=False, engine="compiled",
                            step=StepResponse(duration=0.05))
    res = problem.evaluate(space.nominal(robot))
    assert res.feasible, res.reason
    return dict(res.values)


def _states(robot) -> np.ndarray:
    """A short compiled step response (raw states)."""
    t, X, _ = hp.simulate(robot, robot.rest_state(strict=False), 0.02, hp.inputs.step(1e-3), engine="compiled",
                          raw=True)
    return np.asarray(X)


def _assert_same_design(a, b) -> None:
    assert b.design_table() == a.design_table()
    assert b.design_fingerprint() == a.design_fingerprint()
    assert b.end_effector == a.end_effector
    assert np.array_equal(b.q_nominal, a.q_nominal) and np.array_equal(b.joint_damping, a.joint_damping)


def _variant(robot):
    """A design with moved pins, other areas, an explicit mid_length, per-joint damping, a moved
    nominal posture and non-default circuit fields on the cylinders and the fluid."""
    q = robot.q_nominal.copy()
    q[0] += 0.05
    v = robot.with_nominal(q)
    c0 = v.cylinders[0]
    v = v.replace_cylinder(0, base_point=tuple(np.add(c0.base_point, (0.003, 0.0, -0.011))),
                           rod_point=tuple(np.add(c0.rod_point, (0.0071, 0.0, 0.0))),
                           cap_area=c0.cap_area * 1.1, head_area=c0.head_area * 0.93,
                           internal_leakage=1e-12, coulomb_friction=30.0, static_friction=45.0,
                           spool_time_constant=5e-3)
    # a second-order spool on another cylinder (one cylinder cannot have both spool models)
    spool = {"spool_frequency": 120.0, "spool_damping": 0.8} if v.m > 1 else {}
    v = v.replace_cylinder(v.m - 1, mid_length=v.cylinders[-1].mid_length + 0.0013, external_leakage=3e-13,
                           underlap=-2e-6, end_stop_stiffness=2e9, **spool)
    v = v.with_fluid(supply_pressure=1.1 * robot.fluid.supply_pressure, pump_flow=2e-3, supply_volume=7e-4,
                     relief_pressure=1.3 * robot.fluid.supply_pressure, air_fraction=0.005)
    d = robot.joint_damping.copy()
    d[-1] += 17.25
    return v.with_joint_damping(d)


def _round_trips(robot, tmp_path: Path):
    side = robot.save_sidecar(tmp_path / "side" / "design.hydro.toml")
    urdf = robot.save_urdf(tmp_path / "urdf" / "design.urdf")
    return hp.load_robot(side), hp.load_robot(urdf)


# --------------------------------------------------------------------------- bundled URDF robots
@pytest.mark.parametrize("name", LOCAL)
def test_round_trip_bundled(name, tmp_path):
    robot = hp.load_robot(name)
    want = _objectives(robot)
    for back in _round_trips(robot, tmp_path):
        _assert_same_design(robot, back)
        assert _objectives(back) == want


@pytest.mark.parametrize("name", LOCAL)
def test_round_trip_variant_objectives_and_states(name, tmp_path):
    robot = _variant(hp.load_robot(name))
    assert robot.design_fingerprint() != hp.load_robot(name).design_fingerprint()
    want = _objectives(robot)
    states = _states(robot)
    for back in _round_trips(robot, tmp_path):
        _assert_same_design(robot, back)
        assert back.fluid == robot.fluid
        assert [dataclasses.asdict(c) for c in back.cylinders] == [dataclasses.asdict(c) for c in robot.cylinders]
        assert _objectives(back) == want
        assert np.array_equal(_states(back), states)


def test_paper_e1_e2_e3_exact(tmp_path):
    """The paper's objectives on its own space at x = nominal: the same three numbers after reloading."""
    robot = _variant(hp.load_robot("paper_2dof"))
    values = {}
    for r in (robot, *_round_trips(robot, tmp_path)):
        space = planar_arm_space(r)
        values[r.origin.get("robot", "memory")] = DesignProblem(
            r, space, ("e1", "e2", "e3"), normalize=False, engine="compiled",
            step=StepResponse(duration=0.05)).evaluate(space.nominal(r)).values
    first, *rest = values.values()
    assert set(first) == {"e1", "e2", "e3"} and all(v == first for v in rest)
    assert manipulability(robot) == first["e1"]


def test_sidecar_content(tmp_path):
    robot = _variant(hp.load_robot("paper_2dof"))
    path = robot.save_sidecar(tmp_path / "v.hydro.toml")
    doc = tomllib.loads(path.read_text(encoding="utf-8"))["hydraulics"]
    assert doc["urdf"] == str(robot.urdf_path.resolve())       # outside the sidecar's folder: absolute
    assert doc["pump_flow"] == 2e-3 and "accumulator_volume" not in doc   # the default: left out
    assert doc["vapour_pressure"] == "off"   # off where the default is on (the paper's arm has no cavitation floor)
    c0, c1 = doc["cylinder"]
    assert c0["coulomb_friction"] == 30.0 and c0["spool_time_constant"] == 5e-3 and "mid_length" not in c0
    assert c1["mid_length"] == robot.cylinders[1].mid_length and "internal_leakage" not in c1
    assert doc["damping"] == {"joint2": float(robot.joint_damping[1])}
    # a URDF next to the sidecar is referenced relatively, so the pair can move together
    local = tmp_path / "pair"
    robot.save_urdf(local / "arm.urdf")
    assert 'urdf = "arm.urdf"' in robot.save_sidecar(local / "arm.hydro.toml", urdf=local / "arm.urdf").read_text()
    _assert_same_design(robot, hp.load_robot(local / "arm.hydro.toml"))
    own = hp.load_robot(local / "arm.urdf")             # its own URDF next to it: relative by default
    assert 'urdf = "arm.urdf"' in own.save_sidecar(local / "b.hydro.toml").read_text()
    assert 'urdf = "../pair/arm.urdf"' in own.save_sidecar(local / "c.hydro.toml", urdf="../pair/arm.urdf").read_text()


def test_save_urdf_keeps_the_rest(tmp_path):
    robot = hp.load_robot("paper_2dof").replace_cylinder("cyl1", cap_area=8e-4)
    text = robot.save_urdf(tmp_path / "p.urdf").read_text(encoding="utf-8")
    original = robot.urdf_text
    assert text.count("<hydro:hydraulics") == 1 and 'cap_area="0.0008"' in text
    assert "<!-- massless tip frame" in text and "<!-- hydropin reference robot" in text  # comments kept
    assert 'xmlns:hydro="https://hydropin.org/schema/1"' in text and "-->\n<robot " in text
    # everything between <robot ...> and the old annotation block is there, byte for byte
    lines = original.splitlines()
    start = next(i for i, ln in enumerate(lines) if ln.startswith("<robot")) + 1
    end = next(i for i, ln in enumerate(lines) if "<hydro:hydraulics" in ln)
    assert "\n".join(lines[start:end]) + "\n  <hydro:hydraulics" in text
    assert text.rstrip().endswith("</hydro:hydraulics>\n</robot>")


def test_relative_meshes_rewritten(tmp_path):
    """A relative mesh path is rewritten for the new folder; a missing mesh is refused by name."""
    src = tmp_path / "src"
    (src / "meshes").mkdir(parents=True)
    (src / "meshes" / "link1.stl").write_bytes(b"solid x\nendsolid x\n")
    base = hp.load_robot("paper_2dof")
    text = base.urdf_text.replace('<geometry><cylinder radius="0.02" length="0.5"/></geometry>',
                                  '<geometry><mesh filename="meshes/link1.stl"/></geometry>', 1)
    (src / "arm.urdf").write_text(text, encoding="utf-8")
    robot = hp.load_robot(src / "arm.urdf")
    out = robot.save_urdf(tmp_path / "elsewhere" / "deep" / "arm.urdf")
    new = out.read_text(encoding="utf-8")
    assert 'filename="../../src/meshes/link1.stl"' in new
    assert (out.parent / "../../src/meshes/link1.stl").resolve().is_file()
    _assert_same_design(robot, hp.load_robot(out))
    (src / "meshes" / "link1.stl").unlink()
    with pytest.raises(ModelError, match=r"mesh 'meshes/link1.stl'.*does not exist.*check_meshes=False"):
        robot.save_urdf(tmp_path / "x.urdf")
    assert not (tmp_path / "x.urdf").exists()
    robot.save_urdf(tmp_path / "x.urdf", check_meshes=False)


# --------------------------------------------------------------------------- example-robot-data
@pytest.mark.parametrize("name", [erd_param("ur5"), erd_param("hyq")])
def test_round_trip_example_robot_data(name, tmp_path):
    robot = hp.load_robot(name)
    side = robot.save_sidecar(tmp_path / f"{name}.hydro.toml")
    doc = tomllib.loads(side.read_text(encoding="utf-8"))["hydraulics"]
    bundled = tomllib.loads(hp.bundled_robots()[name].read_text(encoding="utf-8"))["hydraulics"]
    assert doc["urdf"] == bundled["urdf"]            # example-robot-data:<path>, as the bundled file
    _assert_same_design(robot, hp.load_robot(side))
    urdf = robot.save_urdf(tmp_path / f"{name}.urdf")
    text = urdf.read_text(encoding="utf-8")
    meshes = [ln for ln in text.splitlines() if "<mesh " in ln]
    assert meshes and all("package://example-robot-data/" in ln for ln in meshes)   # kept as they were
    back = hp.load_robot(urdf)
    _assert_same_design(robot, back)
    want = _objectives(robot)                        # e3 (the step response's peak endpoint force)
    assert "e3" in want and _objectives(back) == want == _objectives(hp.load_robot(side))
    assert back.model.nq == robot.model.nq and list(back.model.names) == list(robot.model.names)
    # the viewer resolves the kept package:// URIs from example-robot-data's share folder
    from hydropin.viz.meshes import check_mesh_files, load_visual_model, share_dirs
    gm = load_visual_model(back.model, urdf, package_dirs=share_dirs())
    check_mesh_files(gm, [urdf.parent, *share_dirs()], str(urdf))


# --------------------------------------------------------------------------- optimisation results
def test_optimization_result_robot_and_cli_sidecar(tmp_path, capsys):
    base = hp.load_robot("paper_2dof")
    space = planar_arm_space(base)
    problem = DesignProblem(base, space, ("e1", "e2", "e3"), "I", engine="compiled", step=StepResponse(duration=0.05))
    res = pso(problem, n_particles=3, iterations=1, seed=3)
    assert res.robot.design_fingerprint() == space.robot_at(base, res.x).design_fingerprint()
    assert res.robot.design_fingerprint() != base.design_fingerprint()

    from hydropin.apps.design_cli import add_optimize_arguments, run_optimize
    out = tmp_path / "opt"
    args = add_optimize_arguments(argparse.ArgumentParser()).parse_args(
        ["paper_2dof", "--iterations", "1", "--particles", "3", "--seed", "3", "--engine", "compiled",
         "--step-duration", "0.05", "--out", str(out), "--quiet", "--no-plots"])
    assert run_optimize(args) == 0
    assert "optimum.hydro.toml" in capsys.readouterr().out
    summary = json.loads((out / "result.json").read_text())
    assert summary["sidecar"] == "optimum.hydro.toml"
    optimum = hp.load_robot(out / "optimum.hydro.toml")
    x = np.array([summary["x"][n] for n in space.names])
    assert optimum.design_fingerprint() == space.robot_at(base, x).design_fingerprint()
    # The optimum's objective values, recomputed from the file alone, are the ones result.json reports.
    # (Evaluated through a cap_area variable, an identity map: the space's a/b variables map x to
    # points by offset - x, whose inverse is not exact in the last bit, so it would test the map.)
    assert set(summary["values"]) == {"e1", "e2", "e3"}
    assert _objectives(optimum, list(summary["values"])) == summary["values"]


@pytest.mark.parametrize("method", ["de", "pymoo"])
def test_optimization_result_robot_other_optimizers(method):
    from hydropin.design import optimize

    base = hp.load_robot("arm_1dof")
    space = planar_arm_space(base)
    problem = DesignProblem(base, space, ("e1",), normalize=False)
    if method == "de":
        res = optimize.run_differential_evolution(problem, maxiter=1, popsize=2, seed=1)
    else:
        pytest.importorskip("pymoo")
        res = optimize.run_pymoo(problem, n_gen=1, seed=1)
    assert res.robot.design_fingerprint() == space.robot_at(base, res.x).design_fingerprint()


# --------------------------------------------------------------------------- hostile names and paths
HOSTILE = 'boom "big" & <co> \\ é ✓ \' \t'


def test_hostile_names_round_trip(tmp_path):
    """Names with quotes, an ampersand, angle brackets, a backslash, a tab and non-ASCII characters:
    TOML strings and keys are escaped, XML attributes by lxml."""
    base = hp.load_robot("paper_2dof")
    joint = 'jö "2" & \\x'
    xml_joint = joint.replace("&", "&amp;").replace('"', "&quot;")
    text = base.urdf_text.replace('name="joint2"', f'name="{xml_joint}"').replace(
        'joint="joint2"', f'joint="{xml_joint}"')
    (tmp_path / "h.urdf").write_text(text, encoding="utf-8")
    robot = hp.load_robot(tmp_path / "h.urdf")
    robot = dataclasses.replace(robot, cylinders=(dataclasses.replace(robot.cylinders[0], name=HOSTILE),
                                                  robot.cylinders[1]))
    robot = robot.with_joint_damping([363.0, 12.5])
    side, urdf = _round_trips(robot, tmp_path)
    for back in (side, urdf):
        assert back.cylinder_names == [HOSTILE, "cyl2"]
        assert back.model.names[2] == joint
        _assert_same_design(robot, back)


def test_control_characters(tmp_path):
    """A control character round-trips through a sidecar (TOML \\u escape) and is refused by name for a
    URDF (XML 1.0 cannot hold it); a newline in the robot's name cannot break the sidecar's comment."""
    base = hp.load_robot("arm_1dof")
    odd = "cyl\x01\n1"
    robot = dataclasses.replace(base, name="two\nlines", cylinders=(dataclasses.replace(base.cylinders[0], name=odd),))
    back = hp.load_robot(robot.save_sidecar(tmp_path / "c.hydro.toml"))
    assert back.cylinder_names == [odd]
    _assert_same_design(robot, back)
    with pytest.raises(ModelError, match="cannot be written into a URDF.*save_sidecar"):
        robot.save_urdf(tmp_path / "c.urdf")
    assert not (tmp_path / "c.urdf").exists()


@pytest.mark.parametrize("target", ["/proc/hydropin-test/x.hydro.toml", "/proc/x.urdf"])
def test_unwritable_path(target, tmp_path):
    robot = hp.load_robot("arm_1dof")
    save = robot.save_urdf if target.endswith(".urdf") else robot.save_sidecar
    with pytest.raises(OutputError, match=rf"cannot write the .*'{target}'.*fix: pass a path in a writable folder"):
        save(target)
    with pytest.raises(OutputError, match="is a folder"):
        robot.save_sidecar(tmp_path)


def test_write_is_atomic(tmp_path, monkeypatch):
    """A failed write leaves the previous file untouched and no temporary file behind."""
    import os

    robot = hp.load_robot("arm_1dof")
    path = robot.save_sidecar(tmp_path / "a.hydro.toml")
    before = path.read_bytes()

    def fail(src, dst):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(os, "replace", fail)
    with pytest.raises(OutputError, match="No space left on device"):
        robot.replace_cylinder(0, cap_area=8e-4).save_sidecar(path)
    assert path.read_bytes() == before and sorted(p.name for p in tmp_path.iterdir()) == ["a.hydro.toml"]
