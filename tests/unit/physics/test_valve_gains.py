"""The valve-gain rules of docs/control.md §6 (issue 24, C.13) against flow continuity computed here.

Velocity gain: a piston moving steadily with the valve open by u passes, through each edge, the flow it
displaces (Q+ = A+ ẋ into the cap, Q− = A− ẋ out of the head) while holding the cylinder force f. The
test finds that speed by a root search on the orifice law written out below (not the library's closed
form), and then checks that the library's own pressure-form RHS (``hydraulic_terms``) has both chamber
pressure rates zero there: a steady state of the engines' valve model. Force gain: a blocked piston's
force rate per spool travel, from the RHS (ḟ = A+ ṗ+ − A− ṗ−) and from the trapped-volume balance
written out here. Both directions; single-rod (two area ratios), double-rod and plunger cylinders;
unloaded and loaded; with a tank pressure.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import brentq

import hydropin as hp
from hydropin.physics.cylinders import hydraulic_terms
from hydropin.physics.representations import get_representation
from hydropin.physics.xp import NUMPY


def _variants():
    paper = hp.load_robot("paper_2dof")
    yield "paper single-rod", paper
    yield "paper, tank 0.3 MPa", paper.with_fluid(tank_pressure=3e5)
    yield "double-rod", paper.replace_cylinder("cyl1", head_area=7e-4).replace_cylinder("cyl2", head_area=7e-4)
    yield "thin rod", paper.replace_cylinder("cyl1", head_area=6.8e-4).replace_cylinder("cyl2", head_area=1e-4)
    yield "hyq", hp.load_robot("hyq")


VARIANTS = list(_variants())


def _steady_speed(a, c, k, u, ps, pt, f):
    """Steady piston speed [m/s] for spool u [m] against cylinder force f [N], by a root search on
    A+ p+(v) − A− p−(v) = f with the chamber pressures the orifices need to pass A± |v|."""
    def residual(v):
        q_cap, q_head = a * abs(v), c * abs(v)
        if u > 0:   # cap from supply, head to tank
            p_cap, p_head = ps - (q_cap / (k * u)) ** 2, pt + (q_head / (k * u)) ** 2
        else:       # cap to tank, head from supply
            p_cap, p_head = pt + (q_cap / (k * u)) ** 2, ps - (q_head / (k * u)) ** 2
        return a * p_cap - c * p_head - f

    sign = 1.0 if u > 0 else -1.0
    hi = 10.0 * k * abs(u) * np.sqrt(ps - pt + abs(f) / min(a, max(c, 1e-12))) / min(a, max(c, 1e-12))
    if residual(0.0) * residual(sign * hi) > 0:
        return 0.0   # the load stalls the piston that way
    return brentq(lambda s: residual(sign * s), 0.0, hi, xtol=1e-15, rtol=1e-14) * sign


@pytest.mark.parametrize("name,robot", VARIANTS, ids=[v[0] for v in VARIANTS])
@pytest.mark.parametrize("load", [0.0, 0.2, -0.3])
def test_velocity_gains_follow_flow_continuity(name, robot, load):
    """K_v± = ẋ/u of the steady state found here, both directions, within 1e-9; the engines' RHS is steady
    there (both pressure rates ≈ 0), so these are the speeds the simulation itself reaches."""
    p, fl = robot.params, robot.fluid
    ps, pt = fl.supply_pressure, fl.tank_pressure
    f = load * p.cap_area * (ps - pt)        # a fraction of the stall force, pushing (>0) or pulling (<0)
    ext, ret = hp.control.valve_gains(robot, force=f)
    rep = get_representation("pressure", robot)
    for i in range(robot.m):
        for u, gain in ((1e-4, ext[i]), (-1e-4, ret[i])):
            v = _steady_speed(p.cap_area[i], p.head_area[i], p.flow_coefficient[i], u, ps, pt, f[i])
            np.testing.assert_allclose(gain, v / u, rtol=1e-9, err_msg=f"{name} cyl {i} u={u:+g}")
            # the library's RHS at that speed, with the pressures the continuity needs: steady
            w = v / (p.flow_coefficient[i] * u)
            if u > 0:
                pc, ph = ps - (p.cap_area[i] * w) ** 2, pt + (p.head_area[i] * w) ** 2
            else:
                pc, ph = pt + (p.cap_area[i] * w) ** 2, ps - (p.head_area[i] * w) ** 2
            uu, xd = np.zeros(robot.m), np.zeros(robot.m)
            uu[i], xd[i] = u, v
            pcs, phs = np.full(robot.m, 0.5 * (ps + pt)), np.full(robot.m, 0.5 * (ps + pt))
            pcs[i], phs[i] = pc, ph
            t = hydraulic_terms(NUMPY, rep, p.mid_length.copy(), xd, pcs, phs, uu)
            beta_scale = fl.bulk_modulus * abs(v) * p.cap_area[i] / t.vol_cap[i]   # one term's size
            assert abs(t.dh1[i]) <= 1e-9 * beta_scale and abs(t.dh2[i]) <= 1e-9 * beta_scale, (name, i, u)


def test_single_rod_gains_differ_by_direction_and_double_rod_agree():
    """The old symmetric rule k √((p_s − p_t)/2)/A+ is the exact gain of a double-rod cylinder both ways, and
    of neither direction of a single-rod one (extending faster, by 1.17 on paper_2dof, 1.28 on hyq)."""
    for name, robot in VARIANTS:
        p, fl = robot.params, robot.fluid
        old = p.flow_coefficient * np.sqrt((fl.supply_pressure - fl.tank_pressure) / 2.0) / p.cap_area
        ext, ret = hp.control.valve_gains(robot)
        equal = p.head_area == p.cap_area
        np.testing.assert_allclose(ext[equal], old[equal], rtol=1e-12)
        np.testing.assert_allclose(ret[equal], old[equal], rtol=1e-12)
        assert np.all(ext[~equal] > 1.01 * old[~equal]), name
        assert np.all(np.abs(ret[~equal] / old[~equal] - 1.0) > 1e-3), name
        np.testing.assert_allclose(hp.control.valve_gain(robot, "mean"), 0.5 * (ext + ret), rtol=1e-14)
        np.testing.assert_allclose(hp.control.valve_gain(robot, "extend"), ext, rtol=1e-14)


def test_plunger_extends_and_stalls_retracting_unloaded():
    """A plunger (A− = 0): K_v+ = k √(p_s)/A+; unloaded it cannot retract (gain 0, and position_gains refuses
    that direction by the cylinder's name); a load pushing it in lets it retract at the continuity speed."""
    paper = hp.load_robot("paper_2dof")
    robot = paper.replace_cylinder("cyl1", head_area=0.0)
    p, fl = robot.params, robot.fluid
    ext, ret = hp.control.valve_gains(robot)
    np.testing.assert_allclose(ext[0], p.flow_coefficient[0] * np.sqrt(fl.supply_pressure) / p.cap_area[0], rtol=1e-12)
    assert ret[0] == 0.0
    with pytest.raises(hp.HydropinError, match="cyl1"):
        hp.control.position_gains(robot, 0.04, space="cylinder", direction="retract")
    f = np.array([500.0, 0.0])
    ret_loaded = hp.control.valve_gains(robot, force=f)[1][0]
    v = _steady_speed(p.cap_area[0], 0.0, p.flow_coefficient[0], -1e-4, fl.supply_pressure, fl.tank_pressure, 500.0)
    np.testing.assert_allclose(ret_loaded, v / -1e-4, rtol=1e-9)


@pytest.mark.parametrize("name,robot", VARIANTS, ids=[v[0] for v in VARIANTS])
@pytest.mark.parametrize("load", [0.0, 0.25])
def test_force_gains_of_a_blocked_piston(name, robot, load):
    """K_f± = ḟ/u of a blocked piston at mid-stroke, from the engines' RHS (ḟ = A+ṗ+ − A−ṗ−) and from the
    trapped-volume balance written out here, at the pressures of the force split p+ + p− = p_s + p_t."""
    p, fl = robot.params, robot.fluid
    ps, pt = fl.supply_pressure, fl.tank_pressure
    f = load * p.cap_area * (ps - pt)
    ext, ret = hp.control.force_gains(robot, force=f)
    pc = (f + p.head_area * (ps + pt)) / (p.cap_area + p.head_area)
    ph = ps + pt - pc
    vc = p.cap_dead_volume + p.cap_area * p.stroke / 2
    vh = p.head_dead_volume + p.head_area * p.stroke / 2
    beta_c = fl.bulk_modulus + fl.bulk_modulus_slope * pc
    beta_h = fl.bulk_modulus + fl.bulk_modulus_slope * ph
    rep = get_representation("pressure", robot)
    for u, gain in ((2e-4, ext), (-2e-4, ret)):
        # flow into the cap and out of the head, by the orifice law of the edge that is open
        q_cap = p.flow_coefficient * u * (np.sqrt(ps - pc) if u > 0 else np.sqrt(pc - pt))
        q_head = p.flow_coefficient * u * (np.sqrt(ph - pt) if u > 0 else np.sqrt(ps - ph))
        by_hand = p.cap_area * beta_c * q_cap / vc + p.head_area * beta_h * q_head / vh
        np.testing.assert_allclose(gain * u, by_hand, rtol=1e-12, err_msg=name)
        t = hydraulic_terms(NUMPY, rep, p.mid_length.copy(), np.zeros(robot.m), pc, ph, np.full(robot.m, u))
        np.testing.assert_allclose(gain * u, p.cap_area * t.dh1 - p.head_area * t.dh2, rtol=1e-10, err_msg=name)


def test_position_gains_per_direction():
    """kp = 1/(τ K_v) with the direction's exact gain; "both" takes the faster direction's gain; joint space
    reads the cylinder with the largest moment arm; a bad direction is refused by name."""
    robot = hp.load_robot("paper_2dof")
    x0 = robot.rest_state()
    f = robot.params.cap_area * x0.p_cap - robot.params.head_area * x0.p_head
    ext, ret = hp.control.valve_gains(robot, force=f)
    for direction, kv in (("extend", ext), ("retract", ret), ("mean", 0.5 * (ext + ret)),
                          ("both", np.maximum(ext, ret))):
        for space in ("cylinder", "joint"):
            kp = hp.control.position_gains(robot, 0.05, space=space, direction=direction, force=f)
            np.testing.assert_allclose(kp, 1.0 / (0.05 * kv), rtol=1e-12, err_msg=f"{direction} {space}")
    with pytest.raises(hp.HydropinError, match="direction"):
        hp.control.position_gains(robot, 0.05, direction="up")
    with pytest.raises(hp.HydropinError, match="force"):
        hp.control.valve_gains(robot, force=[1.0, np.nan])
