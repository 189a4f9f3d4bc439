"""Hostile inputs at the doors of the environment, the quadruped helpers, batches, trajectory files, fluid
numbers, the CLI's --plot and design spaces: each is refused with a hydropin error naming the culprit
(never a raw Pinocchio / numpy / matplotlib exception, a hang, or a silent misreading), and the inputs
that are right keep working (checked against an independent computation where there is physics)."""

from __future__ import annotations

import json
import time

import numpy as np
import pytest
from _hostile import cli
from scipy.integrate import quad

import hydropin as hp
from hydropin.apps import quadruped as Q
from hydropin.errors import DesignError, HydropinError, ModelError, OptionError, StateError, TrajectoryFileError
from hydropin.physics.hydraulics import fluid_energy_density, fluid_psi
from hydropin.physics.plant.environment import MAX_SINK
from hydropin.physics.xp import NUMPY


@pytest.fixture(scope="module")
def two():
    return hp.load_robot("paper_2dof")


@pytest.fixture(scope="module")
def hyq():
    return Q.hyq()


# ------------------------------------------------------------------ environment elements
@pytest.mark.parametrize("joints, kw, match", [
    (["universe"], {}, "'universe' is Pinocchio's name for the fixed world"),
    (["joint1", "joint1"], {}, "twice"),
    ([], {}, "empty"),
    (["joint1"], {"kp": True}, "not text or booleans"),
    (["joint1"], {"kp": "5"}, "not text or booleans"),
    (["joint1"], {"kd": [True]}, "not text or booleans"),
    (["joint1"], {"reference": "0.1"}, "not text or booleans"),
])
def test_joint_servo_refuses_by_name(two, joints, kw, match):
    with pytest.raises(ModelError, match=match):
        two.with_environment(hp.environment.joint_servo(joints, **{"kp": 10.0, **kw}))


def test_a_joint_name_is_one_joint_not_its_characters(two):
    one = two.with_environment(hp.environment.joint_servo("joint2", kp=10.0))
    listed = two.with_environment(hp.environment.joint_servo(["joint2"], kp=10.0))
    from hydropin.physics.plant.elements import element_numbers, plant_key
    assert plant_key(one) == plant_key(listed)
    np.testing.assert_array_equal(element_numbers(one), element_numbers(listed))


@pytest.mark.parametrize("kw", [{"stiffness": True}, {"stiffness": "1e6"}, {"damping": False}, {"friction": "0.8"},
                                {"normal": "001"}, {"origin": ["0", 0, 0]}, {"point": (True, 0, 0)}])
def test_contact_numbers_are_numbers(kw):
    args = {"normal": (0, 0, 1), "origin": (0, 0, 0), **kw}
    with pytest.raises(ModelError):
        hp.environment.wall("tip", **args)


@pytest.mark.parametrize("scale", [1e300, 1e-200, 1.0, 3e-320])
def test_a_contact_normal_is_a_unit_direction_at_any_scale(scale):
    wall = hp.environment.wall("tip", normal=(scale, 2 * scale, -2 * scale), origin=(0, 0, 0))
    np.testing.assert_allclose(wall.normal, np.array([1.0, 2.0, -2.0]) / 3.0, rtol=1e-12)


def test_ground_height_is_a_number():
    with pytest.raises(ModelError, match="height"):
        hp.environment.ground("tip", height="0")
    with pytest.raises(ModelError, match="height"):
        hp.environment.ground("tip", height=True)


# ------------------------------------------------------------------ standing, quadruped helpers
def test_standing_state_checks_q(hyq):
    r = hyq.robot
    bad_quat = np.array(hyq.state.q, dtype=float)
    bad_quat[3:7] = [0.0, 0.0, 0.0, 2.0]
    nan = np.array(hyq.state.q, dtype=float)
    nan[8] = np.nan
    for q, match in ((np.zeros(3), "must be 19 finite"), (nan, "non-finite"), (bad_quat, "norm 2"),
                     (["a"] * r.nq, "not text")):
        with pytest.raises((StateError, ModelError), match=match):
            hp.environment.standing_state(r, q=q)


def test_a_stance_carries_the_weight_and_a_soft_ground_is_refused(hyq):
    """The stance's normal forces carry the robot's weight (independent: total mass × g), at a sink
    F/k well inside MAX_SINK; a ground so soft that the robot would stand metres inside it is refused."""
    import pinocchio as pin

    r = hyq.robot
    weight = pin.computeTotalMass(r.model) * 9.81
    assert np.sum(hyq.normal_forces) == pytest.approx(weight, rel=1e-6)
    assert np.max(hyq.normal_forces / 2e5) < MAX_SINK
    for k in (1.0, 100.0, weight / 4 / (2 * MAX_SINK)):
        with pytest.raises(ModelError, match="deep in the ground"):
            Q.hyq(stiffness=k)


def test_ground_stance_checks_its_names(hyq):
    robot = hp.load_robot("hyq_floating")
    with pytest.raises(ModelError, match="no joint 'nope'"):
        Q.ground_stance(robot, Q.HYQ_FEET, servo_joints=["nope"])
    with pytest.raises(ModelError, match="'universe' is Pinocchio's name for the fixed world"):
        Q.ground_stance(robot, Q.HYQ_FEET, servo_joints=["universe"])
    with pytest.raises(ModelError, match="twice"):
        Q.ground_stance(robot, ["lf_foot", "lf_foot", "rf_foot", "rh_foot"])
    with pytest.raises(ModelError, match="list of them"):
        Q.ground_stance(robot, Q.HYQ_FEET, servo_joints=[1, 2])
    one = Q.ground_stance(robot, Q.HYQ_FEET, servo_joints="lf_haa_joint")
    assert one.servo_joints == ["lf_haa_joint"]


@pytest.mark.parametrize("kw, match", [({"cycles": 10**7}, "target samples"), ({"samples": 10**9}, "target samples"),
                                       ({"cycles": True}, "whole number"), ({"samples": 2.5}, "whole number"),
                                       ({"knee": "0.3"}, "knee"), ({"period": 0.0}, "period"),
                                       ({"period": float("inf")}, "period"), ({"start": -1.0}, "start")])
def test_squat_targets_sizes_and_types(hyq, kw, match):
    start = time.perf_counter()
    with pytest.raises(ModelError, match=match):
        Q.squat_targets(hyq, **kw)
    assert time.perf_counter() - start < 1.0     # refused at the door, nothing allocated


# ------------------------------------------------------------------ batches
@pytest.mark.parametrize("kw, error, match", [
    ({"executor": object()}, OptionError, "executor"),
    ({"executor": "pool"}, OptionError, "executor"),
    ({"chunks": 0}, OptionError, "chunks"),
    ({"chunks": True}, OptionError, "chunks"),
])
def test_batch_arguments(two, kw, error, match):
    with pytest.raises(error, match=match):
        hp.simulate_batch(two, [{}], duration=0.01, **kw)
    with pytest.raises(DesignError, match="sequence of designs"):
        hp.simulate_batch(two, {"cyl1": {"stroke": 0.08}}, duration=0.01)


# ------------------------------------------------------------------ trajectory files
def _rewrite(path, change_meta=None, change_arrays=None):
    with np.load(path, allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    meta = json.loads(str(arrays.pop("meta")))
    if change_meta:
        change_meta(meta)
    if change_arrays:
        change_arrays(arrays)
    np.savez_compressed(path, meta=np.array(json.dumps(meta)), **arrays)


def test_trajectory_load_refuses_malformed_design_rows_and_nan_circuit_arrays(two, tmp_path):
    traj = hp.simulate(two, two.rest_state(), 0.01, engine="reference", method="RK45")
    good = traj.save(tmp_path / "good.npz")
    hp.Trajectory.load(good)
    cases = {
        "spool_frequency": lambda m: m["design"]["cylinders"][0].update(spool_frequency="x"),
        "spool_time_constant": lambda m: m["design"]["cylinders"][0].update(spool_time_constant=[None]),
        "cap_area": lambda m: m["design"]["cylinders"][0].update(cap_area=True),
        "fluid": lambda m: m["design"]["fluid"].update(supply_pressure=float("nan")),
    }
    for name, change in cases.items():
        path = tmp_path / f"{name}.npz"
        path.write_bytes(good.read_bytes())
        _rewrite(path, change_meta=change)
        with pytest.raises(TrajectoryFileError, match=name if name != "fluid" else "fluid"):
            hp.Trajectory.load(path)
    for name in ("flow_supply", "p_supply", "spool"):
        path = tmp_path / f"nan_{name}.npz"
        path.write_bytes(good.read_bytes())

        def poison(arrays, name=name):
            a = np.array(arrays[name], dtype=float)
            a.reshape(-1)[a.size // 2] = np.nan
            arrays[name] = a

        _rewrite(path, change_arrays=poison)
        with pytest.raises(TrajectoryFileError, match=f"`{name}` is not finite"):
            hp.Trajectory.load(path)


# ------------------------------------------------------------------ fluid numbers
@pytest.mark.parametrize("vp", [-5e-324, -1e-300, -1.0, -999.0, 0.0])
def test_a_vapour_pressure_just_below_zero_is_refused(two, vp):
    with pytest.raises(HydropinError, match="vapour_pressure"):
        two.with_fluid(vapour_pressure=vp)


@pytest.mark.parametrize("vp, width", [(-1e3, 1.0), (-1e3, 1e3), (-9e4, 5e3)])
def test_the_stored_energy_with_cavitation_against_a_quadrature(two, vp, width):
    """e(p) = φ(p) − p with φ(p) = ∫₀ᵖ exp((ψ(p) − ψ(s))/β₀) ds, integrated directly in s (scipy), at the
    smallest accepted depth of the vapour pressure and a usual one."""
    fluid = two.with_fluid(vapour_pressure=vp, cavitation_width=width).fluid
    b0 = fluid.bulk_modulus
    for p in (0.5 * vp, 1e3, 1e5, 7e6):
        psi_p = float(fluid_psi(NUMPY, np.array(p), fluid))
        phi, _ = quad(lambda s, c=psi_p: np.exp((c - float(fluid_psi(NUMPY, np.array(s), fluid))) / b0), 0.0, p,
                      epsabs=0.0, epsrel=1e-12, limit=400, points=[vp + width] if p < 0 else None)
        e = float(fluid_energy_density(np.array([p]), fluid)[0])
        assert np.isfinite(e)
        assert e == pytest.approx(phi - p, rel=1e-7, abs=1e-9 * abs(p))


def test_relief_pressure_against_the_supply(two):
    with pytest.raises(HydropinError, match="relief_pressure"):
        two.with_fluid(pump_flow=1e-3, relief_pressure=0.5 * two.fluid.supply_pressure)
    at = two.with_fluid(pump_flow=1e-3, relief_pressure=two.fluid.supply_pressure)
    assert at.fluid.relief_pressure == two.fluid.supply_pressure


# ------------------------------------------------------------------ CLI and files
def test_plot_format_is_checked_before_the_run(tmp_path):
    cli(tmp_path, "simulate", "arm_1dof", "--duration", "0.01", "--plot", "out.txt", pattern="unknown format '.txt'")
    assert not (tmp_path / "out.txt").exists()


def test_a_space_nested_thousands_deep(tmp_path):
    from hydropin.design.space import load_space

    path = tmp_path / "deep.toml"
    path.write_text("[variables]\nx = " + "[" * 5000 + "]" * 5000 + "\n")
    with pytest.raises(DesignError, match="nested too deeply"):
        load_space(path)


# ------------------------------------------------------------------ controllers and targets
@pytest.mark.parametrize("kw, match", [
    ({"kp": True}, "kp"), ({"kp": "5"}, "kp"), ({"ki": [1.0, "2"]}, "ki"),
    ({"joints": ["joint1", "joint1"]}, "twice"), ({"rate": True}, "rate"), ({"limit": True}, "limit"),
    ({"rate": 1e300}, "plausible range"), ({"rate": 1e-308}, "plausible range"),
])
def test_controller_numbers_and_channels(two, kw, match):
    targets = [0.0] if "joints" in kw else [0.0, 0.0]
    with pytest.raises(ModelError, match=match):
        two.with_controller(hp.control.position(targets, **{"kp": 1.0, **kw}))


def test_a_joint_name_is_one_channel(two):
    one = two.with_controller(hp.control.position([0.0], kp=1.0, joints="joint2"))
    assert one.controller.channels == ["joint2"]


@pytest.mark.parametrize("make, match", [
    (lambda: hp.targets.sampled([1.0, 2.0], [0.0, 1.0]), "first sample is at t = 1"),
    (lambda: hp.targets.sampled([0.0, 1.0], ["0", 1.0]), "not text"),
    (lambda: hp.targets.step(True), "not text"),
    (lambda: hp.targets.step("0.3"), "not text"),
    (lambda: hp.targets.sine([1.0, "2"], 1.0), "not text"),
    (lambda: hp.targets.minimum_jerk([0.1], duration=False), "not text"),
])
def test_targets_refuse_text_booleans_and_a_late_grid(make, match):
    with pytest.raises(HydropinError, match=match):
        make()


def test_a_sampled_grid_from_zero_or_before_is_taken():
    for t in ([0.0, 1.0], [-0.5, 0.5, 1.0]):
        target = hp.targets.sampled(t, np.linspace(0.0, 1.0, len(t)))
        inp = target.as_input(1, np.zeros(1))
        assert inp is not None


@pytest.mark.parametrize("p_supply", [1e10, -1e7, float("nan"), 1e300])
def test_the_supply_line_pressure_is_checked(two, p_supply):
    pumped = two.with_fluid(pump_flow=1e-4, supply_volume=1e-4, relief_pressure=8e6)
    with pytest.raises(StateError, match="p_supply"):
        pumped.state(p_supply=p_supply)
    assert pumped.state(p_supply=7.5e6).p_supply == 7.5e6
