"""Cylinder kinematics (physics.md §1): G = ∂l/∂q against finite differences on every bundled
robot, and l(q) against closed-form planar geometry of the reference arms (physics.md §8)."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from conftest import ALL_ROBOTS, random_posture, robot_by_name

from hydropin.physics.kinematics import cylinder_kinematics, cylinder_lengths, frame_position, point_jacobian_frame


def fd_jacobian_of_lengths(robot, q: np.ndarray, h: float = 1e-6) -> np.ndarray:
    """Central differences of l(q) along each velocity direction, on the manifold (pin.integrate)."""
    data = robot.data()
    out = np.empty((robot.m, robot.nv))
    for j in range(robot.nv):
        dv = np.zeros(robot.nv)
        dv[j] = h
        lp = cylinder_lengths(robot, data, pin.integrate(robot.model, q, dv))
        lm = cylinder_lengths(robot, data, pin.integrate(robot.model, q, -dv))
        out[:, j] = (lp - lm) / (2 * h)
    return out


@pytest.mark.parametrize("name", ALL_ROBOTS)
def test_G_matches_central_differences(name, rng):
    robot = robot_by_name(name)
    data = robot.data()
    postures = [robot.q_nominal] + [random_posture(robot, rng) for _ in range(4)]
    for q in postures:
        kin = cylinder_kinematics(robot, q, data=data)
        G_fd = fd_jacobian_of_lengths(robot, q)
        # Row-wise relative error: each cylinder's moment-arm vector against its own size.
        # Central differences with h = 1e-6 have ~1e-10 relative truncation+rounding error.
        for i in range(robot.m):
            scale = np.linalg.norm(G_fd[i])
            assert scale > 1e-6, f"{name}: cylinder {robot.cylinders[i].name} has no moment arm at q={q}"
            err = np.linalg.norm(kin.G[i] - G_fd[i]) / scale
            assert err <= 1e-7, f"{name} cylinder {robot.cylinders[i].name}: relative G error {err:.2e}"


@pytest.mark.parametrize("name", ALL_ROBOTS)
def test_mid_stroke_rule_and_xdot(name, rng):
    """x(q_nom) = 0 (nominal posture is mid-stroke), x = l − l_mid, ẋ = G v, l from two routes agree."""
    robot = robot_by_name(name)
    data = robot.data()
    kin0 = cylinder_kinematics(robot, robot.q_nominal, data=data)
    np.testing.assert_allclose(kin0.x, 0.0, atol=1e-12)
    q = random_posture(robot, rng)
    v = rng.standard_normal(robot.nv)
    kin = cylinder_kinematics(robot, q, v, data=data)
    np.testing.assert_allclose(kin.l, cylinder_lengths(robot, robot.data(), q), rtol=1e-14)
    np.testing.assert_allclose(kin.x, kin.l - robot.params.mid_length, rtol=0, atol=1e-15)
    np.testing.assert_allclose(kin.xdot, kin.G @ v, rtol=1e-14, atol=1e-16)
    np.testing.assert_allclose(np.linalg.norm(kin.e, axis=1), 1.0, rtol=1e-14)
    np.testing.assert_allclose(kin.r_rod - kin.r_base, kin.l[:, None] * kin.e, atol=1e-15)
    # ẋ is the time derivative of x along q̇ = v
    h = 1e-6
    xp = cylinder_lengths(robot, data, pin.integrate(robot.model, q, h * v))
    xm = cylinder_lengths(robot, data, pin.integrate(robot.model, q, -h * v))
    np.testing.assert_allclose(kin.xdot, (xp - xm) / (2 * h), rtol=1e-7, atol=1e-9)


def test_spanning_cylinder_is_not_diagonal(excavator):
    """The excavator's bucket cylinder runs from the boom to the bucket: it moves with two joints."""
    kin = cylinder_kinematics(excavator, excavator.q_nominal)
    i = excavator.cylinder_index("bucket")
    G = fd_jacobian_of_lengths(excavator, excavator.q_nominal)
    assert np.count_nonzero(np.abs(G[i]) > 1e-4) >= 2, G[i]
    assert abs(kin.G[i, 1]) > 1e-3 and abs(kin.G[i, 2]) > 1e-3
    # but not with the boom joint: both its ends ride on/after the boom
    assert abs(kin.G[i, 0]) < 1e-12


# ---------------------------------------------------------------- closed-form planar geometry (§8)
H0, A1, B1 = 0.3, 0.15, 0.20


def test_arm_1dof_length_closed_form(arm, rng):
    """Base at (0, 0, H0 − a), rod end at joint + b(cos q, 0, sin q): l² = a² + b² + 2ab sin q."""
    data = arm.data()
    for q in rng.uniform(-0.3, 0.3, 7):
        kin = cylinder_kinematics(arm, np.array([q]), data=data)
        l = np.sqrt(A1 ** 2 + B1 ** 2 + 2 * A1 * B1 * np.sin(q))
        np.testing.assert_allclose(kin.l, [l], rtol=1e-14)
        np.testing.assert_allclose(kin.G[:, 0], [A1 * B1 * np.cos(q) / l], rtol=1e-13)
        np.testing.assert_allclose(kin.r_base[0], [0, 0, H0 - A1], atol=1e-15)
        np.testing.assert_allclose(kin.r_rod[0], [B1 * np.cos(q), 0, H0 + B1 * np.sin(q)], atol=1e-15)
    # l_mid = l(q_nom = 0) = √(a² + b²) = 0.25 m
    assert arm.cylinders[0].mid_length == pytest.approx(0.25, rel=1e-14)


def test_paper_2dof_lengths_and_tip_closed_form(paper, rng):
    """Cylinder 2 spans joint 2 with arms a2 (before) and b2 (after): l² = a² + b² + 2ab cos q2."""
    data = paper.data()
    a2 = b2 = None
    a2, b2, l1 = 0.15, 0.20, 0.5
    for _ in range(5):
        q = paper.q_nominal + rng.uniform(-0.2, 0.2, 2)
        kin = cylinder_kinematics(paper, q, data=data)
        l_1 = np.sqrt(A1 ** 2 + B1 ** 2 + 2 * A1 * B1 * np.sin(q[0]))
        l_2 = np.sqrt(a2 ** 2 + b2 ** 2 + 2 * a2 * b2 * np.cos(q[1]))
        np.testing.assert_allclose(kin.l, [l_1, l_2], rtol=1e-14)
        G = np.array([[A1 * B1 * np.cos(q[0]) / l_1, 0.0], [0.0, -a2 * b2 * np.sin(q[1]) / l_2]])
        np.testing.assert_allclose(kin.G, G, rtol=1e-13, atol=1e-15)
        # tip at (ℓ1 c1 + ℓ2 c12, 0, H0 + ℓ1 s1 + ℓ2 s12); its Jacobian by hand
        c1, s1, c12, s12 = np.cos(q[0]), np.sin(q[0]), np.cos(q.sum()), np.sin(q.sum())
        pin.forwardKinematics(paper.model, data, q)
        np.testing.assert_allclose(frame_position(paper, data, paper.end_effector_id),
                                   [l1 * c1 + 0.5 * c12, 0.0, H0 + l1 * s1 + 0.5 * s12], atol=1e-15)
        Je = np.array([[-l1 * s1 - 0.5 * s12, -0.5 * s12], [0, 0], [l1 * c1 + 0.5 * c12, 0.5 * c12]])
        np.testing.assert_allclose(point_jacobian_frame(paper, data, q), Je, atol=1e-14)
    assert paper.cylinders[1].mid_length == pytest.approx(np.sqrt(a2 ** 2 + b2 ** 2 + a2 * b2), rel=1e-14)


def test_design_variant_moves_the_pin_and_reapplies_mid_stroke(paper):
    """replace_cylinder(base_point=...) changes a1; l_mid follows the nominal posture."""
    a1 = 0.20
    robot = paper.replace_cylinder("cyl1", base_point=(0.0, 0.0, H0 - a1))
    assert robot.model is paper.model
    assert robot.cylinders[0].mid_length == pytest.approx(np.hypot(a1, B1), rel=1e-14)
    kin = cylinder_kinematics(robot, robot.q_nominal)
    np.testing.assert_allclose(kin.x, 0.0, atol=1e-15)
    np.testing.assert_allclose(kin.G[0, 0], a1 * B1 / np.hypot(a1, B1), rtol=1e-13)


def test_with_nominal_recomputes_mid_stroke(paper):
    q_new = np.array([0.1, -0.9])
    robot = paper.with_nominal(q_new)
    np.testing.assert_array_equal(robot.q_nominal, q_new)
    kin = cylinder_kinematics(robot, q_new)
    np.testing.assert_allclose(kin.x, 0.0, atol=1e-15)
    l2 = np.sqrt(0.15 ** 2 + 0.20 ** 2 + 2 * 0.15 * 0.20 * np.cos(-0.9))
    assert robot.cylinders[1].mid_length == pytest.approx(l2, rel=1e-14)
    # an explicit mid_length is kept when the nominal posture changes
    fixed = paper.replace_cylinder("cyl2", mid_length=0.30).with_nominal(q_new)
    assert fixed.cylinders[1].mid_length == 0.30
