"""Trajectory: documented shapes, derived quantities, and the portable ``.npz`` save/load round trip."""

from __future__ import annotations

import json
import zipfile

import numpy as np
import pinocchio as pin
import pytest

import hydropin as hp
from hydropin.physics.kinematics import cylinder_kinematics, point_jacobian_frame
from hydropin.results.derived import trajectory_from_states
from hydropin.results.trajectory import ARRAYS, CIRCUIT_ARRAYS


@pytest.fixture(scope="module")
def run():
    robot = hp.load_robot("paper_2dof")
    d = np.array([15.0, 0.0, -25.0])
    tr = hp.simulate(robot, robot.rest_state(), 4e-3, hp.inputs.sine(1e-3, 300.0), representation="casimir",
                     method="RK45", rtol=1e-9, external_force=d, t_eval=np.linspace(0, 4e-3, 21), engine="reference")
    return robot, tr, d


def test_shapes_are_time_major(run):
    robot, tr, _ = run
    N = 21
    assert len(tr) == N
    shapes = {"t": (N,), "q": (N, 2), "v": (N, 2), "p_cap": (N, 2), "p_head": (N, 2), "casimir_cap": (N, 2),
              "casimir_head": (N, 2), "x": (N, 2), "xdot": (N, 2), "u": (N, 2), "flow_cap": (N, 2),
              "flow_head": (N, 2), "force": (N, 2), "tau": (N, 2), "ee_position": (N, 3), "ee_force": (N, 3),
              "external_force": (N, 3), "energy": (N,), "power_damping": (N,), "power_friction": (N,),
              "power_external": (N,), "power_hydraulic": (N,), "states": (N, robot.nx)}
    assert set(shapes) == set(ARRAYS)
    for k, shape in shapes.items():
        assert getattr(tr, k).shape == shape, k
    assert tr.representation == "casimir" and tr.robot_name == "paper_2dof"
    assert tr.cylinder_names == ["cyl1", "cyl2"] and tr.joint_names == ["joint1", "joint2"]
    for key in ("rhs_count", "steps", "wall_time", "method", "representation", "engine"):
        assert key in tr.stats, key
    assert tr.stats["rhs_count"] > tr.stats["steps"] > 0
    assert set(tr.power) == {"damping", "friction", "external", "hydraulic", "leakage", "end_stop", "pump", "relief",
                             "loads"}
    np.testing.assert_allclose(tr.total_power, sum(tr.power.values()), rtol=1e-15)
    assert "paper_2dof" in repr(tr) and "casimir" in repr(tr)


def test_derived_quantities_by_hand(run):
    """force, tau, u, Casimirs, tip position and endpoint force from the states, recomputed here."""
    robot, tr, d = run
    data = robot.data()
    b = 1.5e9
    V0p, V0m = 2e-6 + 7e-4 * 0.0375, 2e-6 + 5.4e-4 * 0.0375
    for i in range(0, len(tr), 5):
        q, v = tr.q[i], tr.v[i]
        kin = cylinder_kinematics(robot, q, v, data=data)
        np.testing.assert_allclose(tr.x[i], kin.x, atol=1e-16)
        f = 7e-4 * tr.p_cap[i] - 5.4e-4 * tr.p_head[i]
        np.testing.assert_allclose(tr.force[i], f, rtol=1e-9, atol=1e-6)
        Je = point_jacobian_frame(robot, data, q)
        np.testing.assert_allclose(tr.tau[i], kin.G.T @ f - 363.0 * v + Je.T @ d, rtol=1e-9, atol=1e-6)
        np.testing.assert_allclose(tr.u[i], 1e-3 * np.sin(2 * np.pi * 300 * tr.t[i]), atol=1e-18)
        np.testing.assert_allclose(tr.casimir_cap[i], tr.p_cap[i] + b * np.log((V0p + 7e-4 * kin.x) / V0p), atol=1e-6)
        np.testing.assert_allclose(tr.casimir_head[i], tr.p_head[i] + b * np.log((V0m - 5.4e-4 * kin.x) / V0m),
                                   atol=1e-6)
        # casimir run: the raw states hold the Casimirs (reference "mid")
        np.testing.assert_allclose(tr.states[i, 4:6], tr.casimir_cap[i], atol=1e-6)
        pin.forwardKinematics(robot.model, data, q)
        pin.updateFramePlacements(robot.model, data)
        np.testing.assert_allclose(tr.ee_position[i], data.oMf[robot.end_effector_id].translation, atol=1e-15)
        # endpoint force F_e with J_eᵀ F_e = Gᵀ f (errata 2), in the x-z plane
        np.testing.assert_allclose(Je.T @ tr.ee_force[i], kin.G.T @ f, rtol=1e-9, atol=1e-6)
        assert abs(tr.ee_force[i, 1]) < 1e-9
        np.testing.assert_array_equal(tr.external_force[i], d)


def test_save_load_round_trip(run, tmp_path):
    _, tr, _ = run
    path = tr.save(tmp_path / "sub" / "run.npz")
    assert path == tmp_path / "sub" / "run.npz" and path.is_file()
    assert [p.name for p in path.parent.iterdir()] == ["run.npz"], "no temporary files left behind"
    back = hp.Trajectory.load(path)
    for k in (*ARRAYS, *CIRCUIT_ARRAYS):
        np.testing.assert_array_equal(getattr(back, k), getattr(tr, k), err_msg=k)
        assert getattr(back, k).dtype == getattr(tr, k).dtype, k
    for k in ("robot_name", "representation", "cylinder_names", "joint_names", "robot_fingerprint"):
        assert getattr(back, k) == getattr(tr, k), k
    assert back.stats["rhs_count"] == tr.stats["rhs_count"] and back.stats["method"] == "RK45"
    # the file is plain: every member a numeric array or the JSON meta string, loadable without pickle
    with np.load(path, allow_pickle=False) as z:
        assert json.loads(str(z["meta"]))["format"] == "hydropin-trajectory/1"
        assert all(z[k].dtype != object for k in z.files)
    assert zipfile.is_zipfile(path)


def test_save_adds_the_suffix_and_overwrites(run, tmp_path):
    _, tr, _ = run
    p = tr.save(tmp_path / "run")
    assert p.name == "run.npz"
    p2 = tr.save(tmp_path / "run.data")
    assert p2.name == "run.data.npz"
    short = hp.Trajectory.load(p)
    short.t = short.t[:3]
    for k in (*ARRAYS, *CIRCUIT_ARRAYS):
        if k != "t":
            setattr(short, k, getattr(short, k)[:3])
    short.save(p)  # replaces the old file atomically
    assert len(hp.Trajectory.load(p)) == 3


def test_round_trip_without_end_effector(tmp_path):
    """Robots without an end effector store (N, 0) end-effector arrays."""
    text = hp.load_robot("arm_1dof").urdf_text.replace('end_effector="tip"', "")
    path = tmp_path / "arm_no_ee.urdf"
    path.write_text(text)
    robot = hp.load_robot(path)
    assert robot.end_effector is None
    tr = hp.simulate(robot, robot.rest_state(balance=False), 1e-3, None, method="RK4", dt=1e-4)
    assert tr.ee_position.shape == (11, 0) and tr.ee_force.shape == (11, 0)
    back = hp.Trajectory.load(tr.save(tmp_path / "r.npz"))
    assert back.ee_position.shape == (11, 0)
    np.testing.assert_array_equal(back.q, tr.q)


def test_rederiving_from_states_reproduces_the_trajectory(run):
    """trajectory_from_states is a pure function of the states: any engine gets the same outputs."""
    robot, tr, d = run
    again = trajectory_from_states(robot, tr.t, tr.states, representation="casimir",
                                   inputs=hp.inputs.sine(1e-3, 300.0), external_force=d)
    for k in ARRAYS:
        np.testing.assert_array_equal(getattr(again, k), getattr(tr, k), err_msg=k)
    # and from the equivalent pressure-form states
    from hydropin.physics.representations import convert_state
    ps = np.array([convert_state(robot, s, "casimir", "pressure") for s in tr.states])
    viap = trajectory_from_states(robot, tr.t, ps, representation="pressure", inputs=hp.inputs.sine(1e-3, 300.0),
                                  external_force=d)
    for k in ("p_cap", "p_head", "force", "energy", "power_hydraulic", "casimir_cap"):
        np.testing.assert_allclose(getattr(viap, k), getattr(tr, k), rtol=1e-10, atol=1e-6, err_msg=k)


def test_design_variant_is_recorded_and_rebuilt(tmp_path):
    """A trajectory of a design variant carries its cylinder table; the variant is rebuilt from it."""
    from hydropin.results.trajectory import design_fingerprint, robot_for_trajectory

    base = hp.load_robot("paper_2dof")
    variant = base.replace_cylinder("cyl1", base_point=(0.0, 0.0, 0.12), cap_area=8e-4).with_fluid(supply_pressure=9e6)
    tr = hp.simulate(variant, variant.rest_state(), 0.002, None, method="RK4", dt=1e-4)
    tr.save(tmp_path / "v.npz")
    back = hp.Trajectory.load(tmp_path / "v.npz")
    assert back.design_fingerprint == design_fingerprint(variant) != design_fingerprint(base)
    rebuilt = robot_for_trajectory(base, back)
    assert design_fingerprint(rebuilt) == design_fingerprint(variant)
    assert rebuilt.cylinders[0].base_point == (0.0, 0.0, 0.12)
    assert rebuilt.fluid.supply_pressure == 9e6
    assert rebuilt.cylinders[0].mid_length == pytest.approx(variant.cylinders[0].mid_length, abs=1e-15)
    assert robot_for_trajectory(variant, back) is variant


def test_trajectory_of_another_robot_is_refused(tmp_path):
    from hydropin.errors import TrajectoryFileError
    from hydropin.results.trajectory import robot_for_trajectory

    arm = hp.load_robot("arm_1dof")
    tr = hp.simulate(arm, arm.rest_state(), 0.001, None, method="RK4", dt=1e-4)
    with pytest.raises(TrajectoryFileError, match=r"simulated with robot 'arm_1dof'.*load the robot it was made with"):
        robot_for_trajectory(hp.load_robot("paper_2dof"), tr)


@pytest.mark.parametrize("nv", [1, 2, 3, 6, 12])
def test_endpoint_force_equals_pseudo_inverse(rng, nv):
    from hydropin.physics.endpoint import endpoint_force

    J = rng.normal(size=(7, 3, nv))
    tau = rng.normal(size=(7, nv))
    ref = np.einsum("nij,nj->ni", np.linalg.pinv(np.transpose(J, (0, 2, 1))), tau)
    np.testing.assert_allclose(endpoint_force(J, tau), ref, rtol=1e-9, atol=1e-12)
    J[:, 2] = 0.0   # planar arm: no motion along one axis (rank 2), still the minimum-norm force
    ref = np.einsum("nij,nj->ni", np.linalg.pinv(np.transpose(J, (0, 2, 1))), tau)
    np.testing.assert_allclose(endpoint_force(J, tau), ref, rtol=1e-9, atol=1e-9)
