"""The cavitation floor is on by default (issue 24, C.14): every bundled robot but the paper's loads
with it, files switch it off with "off" and round-trip that, the reduced form refuses it with a message
that says how to switch it off, and both engines run it state by state alike."""
from __future__ import annotations

import numpy as np
import pytest

import hydropin as hp
from hydropin.errors import OptionError
from hydropin.physics.schema import DEFAULT_VAPOUR_PRESSURE

PAPER = ("paper_2dof", "arm_1dof")


@pytest.mark.parametrize("name", sorted(hp.bundled_robots()))
def test_every_robot_but_the_papers_has_the_floor(name):
    robot = hp.load_robot(name)
    if name in PAPER:
        assert robot.fluid.vapour_pressure is None and not robot.circuit.cavitation
    else:
        assert robot.fluid.vapour_pressure == DEFAULT_VAPOUR_PRESSURE and robot.circuit.cavitation


def test_the_floor_is_the_default_of_a_file_that_says_nothing(tmp_path):
    """A sidecar without `vapour_pressure` gets the floor; "off" (or "none") switches it off."""
    paper = hp.load_robot("paper_2dof")
    text = paper.with_fluid(vapour_pressure=-5e4).save_sidecar(tmp_path / "a.hydro.toml").read_text(encoding="utf-8")
    assert "vapour_pressure = -50000" in text
    line = next(x for x in text.splitlines(keepends=True) if x.startswith("vapour_pressure = "))
    (tmp_path / "b.hydro.toml").write_text(text.replace(line, ""), encoding="utf-8")
    assert hp.load_robot(tmp_path / "b.hydro.toml").fluid.vapour_pressure == DEFAULT_VAPOUR_PRESSURE
    for word in ("off", "none"):
        (tmp_path / "c.hydro.toml").write_text(text.replace(line, f'vapour_pressure = "{word}"\n'), encoding="utf-8")
        assert hp.load_robot(tmp_path / "c.hydro.toml").fluid.vapour_pressure is None


@pytest.mark.parametrize("writer", ["save_sidecar", "save_urdf"])
def test_off_round_trips_through_files(tmp_path, writer):
    paper = hp.load_robot("paper_2dof")
    path = getattr(paper, writer)(tmp_path / ("p.hydro.toml" if writer == "save_sidecar" else "p.urdf"))
    assert "off" in path.read_text(encoding="utf-8")
    back = hp.load_robot(path)
    assert back.fluid.vapour_pressure is None
    assert back.design_fingerprint() == paper.design_fingerprint()
    on = hp.load_robot(getattr(paper.with_fluid(vapour_pressure=DEFAULT_VAPOUR_PRESSURE), writer)(
        tmp_path / ("q.hydro.toml" if writer == "save_sidecar" else "q.urdf")))
    assert on.fluid.vapour_pressure == DEFAULT_VAPOUR_PRESSURE


def test_the_reduced_form_refuses_the_default_floor_and_says_how():
    robot = hp.load_robot("excavator_3dof")
    with pytest.raises(OptionError, match=r"not exact with cavitation.*vapour_pressure=None"):
        hp.simulate(robot, robot.rest_state(), 0.01, representation="reduced")
    plain = robot.with_fluid(vapour_pressure=None)
    tr = hp.simulate(plain, plain.rest_state(), 0.01, representation="reduced", engine="compiled")
    assert np.all(np.isfinite(tr.q))


@pytest.mark.parametrize("representation", ["pressure", "casimir"])
def test_both_engines_run_the_default_floor_alike(representation):
    robot = hp.load_robot("excavator_3dof")
    x0 = robot.rest_state()
    te = np.linspace(0.0, 0.05, 11)
    kw = dict(inputs=hp.inputs.sine(2e-3, 5.0), representation=representation, rtol=1e-10, t_eval=te)
    ref = hp.simulate(robot, x0, 0.05, engine="reference", method="DOP853", **kw)
    com = hp.simulate(robot, x0, 0.05, engine="compiled", method="RK45", **kw)
    scale = np.maximum(np.abs(ref.states).max(axis=0), 1.0)
    assert np.abs((com.states - ref.states) / scale).max() < 1e-7
    # far above the vapour pressure the floor changes no pressure by more than w·e^{-(p - p_v)/w}
    plain = hp.simulate(robot.with_fluid(vapour_pressure=None), x0, 0.05, engine="compiled", method="RK45", **kw)
    gap = (min(plain.p_cap.min(), plain.p_head.min()) - DEFAULT_VAPOUR_PRESSURE) / robot.fluid.cavitation_width
    assert gap > 5   # this run stays far from it
    np.testing.assert_allclose(com.p_cap, plain.p_cap, rtol=1e-6, atol=robot.fluid.cavitation_width * np.exp(-gap) * 10)


def test_the_default_floor_costs_an_explicit_run_no_stiffness_linearisation(monkeypatch):
    """The door's stiffness estimate is for effects that add rates without bound; the floor only softens the
    oil near p_v, so a default robot's RK45 run (the default method) is not linearised for it."""
    import hydropin.simulation.auto as auto

    def refuse(*args, **kwargs):
        raise AssertionError("linearised")
    monkeypatch.setattr(auto, "linearise", refuse)
    robot = hp.load_robot("excavator_3dof")
    assert robot.circuit.cavitation
    tr = hp.simulate(robot, robot.rest_state(), 0.01, hp.inputs.sine(1e-3, 5.0), engine="compiled", method="RK45")
    assert np.all(np.isfinite(tr.q))
    # an effect that does add rates (leakage) still is, and the door's own handler does not swallow the assertion
    leaky = robot.replace_cylinder(0, internal_leakage=1e-11)
    with pytest.raises(AssertionError, match="linearised"):
        hp.simulate(leaky, leaky.rest_state(), 0.01, hp.inputs.sine(1e-3, 5.0), engine="compiled", method="RK45")
