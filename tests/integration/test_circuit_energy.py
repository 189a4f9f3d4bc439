"""The real circuit's energy (docs/circuits.md §7): stored energy of every fluid model, and the power
balance H(t) − H(0) = ∫ P dt with every dissipation and storage switched on, in both engines."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy.integrate import cumulative_trapezoid, quad
from scipy.optimize import brentq

import hydropin as hp
from hydropin.engines.reference import ReferenceRHS
from hydropin.model.robot import Fluid
from hydropin.physics import hydraulics
from hydropin.physics.kinematics import cylinder_kinematics
from hydropin.physics.xp import NUMPY
from hydropin.results.derived import trajectory_from_states

_BASE = Fluid(bulk_modulus=1.5e9, supply_pressure=7e6, vapour_pressure=None)   # the plain liquid
FLUIDS = {
    "liquid": _BASE,
    "liquid_slope": dataclasses.replace(_BASE, bulk_modulus_slope=6.0),
    "air_isothermal": dataclasses.replace(_BASE, air_fraction=0.01),
    "air_polytropic": dataclasses.replace(_BASE, air_fraction=0.02, polytropic_index=1.4, bulk_modulus_slope=5.0),
    "cavitation": dataclasses.replace(_BASE, vapour_pressure=-9e4),
    "cavitation_slope": dataclasses.replace(_BASE, vapour_pressure=-9e4, cavitation_width=3e3, bulk_modulus_slope=6.0),
}


def _quad_enthalpy(p, fluid):
    """φ(p) = (1/v(p)) ∫₀ᵖ v(s) ds, v = e^{−ψ/b0}, by adaptive quadrature (breakpoints at the cavitation
    structure)."""
    b0 = fluid.bulk_modulus

    def v(s):
        return np.exp(-hydraulics.fluid_psi(NUMPY, np.asarray(s, float), fluid) / b0)

    pts = None
    if fluid.cavitation:
        pts = [fluid.vapour_pressure + k * fluid.cavitation_width for k in (1e-3, 1e-2, 0.1, 1.0, 3.0, 10.0)]
        pts = [x for x in pts if min(0.0, p) < x < max(0.0, p)] or None
    integral, _ = quad(v, 0.0, p, epsabs=0.0, epsrel=1e-13, limit=500, points=pts)
    return integral / v(p)


@pytest.mark.parametrize("name", sorted(FLUIDS))
def test_enthalpy_and_energy_density_against_quadrature(name):
    """φ and e = φ − p of every fluid model equal scipy's adaptive quadrature of their definition."""
    fluid = FLUIDS[name]
    if fluid.cavitation:
        ps = np.array([-8.99e4, -8e4, -5e4, -1e3, 1e3, 1e5, 3e6, 2.5e7])
    else:
        ps = np.array([-5e4, 1e3, 1e5, 3e6, 2.5e7])
    phi = hydraulics.fluid_enthalpy_factor(ps, fluid)
    ref = np.array([_quad_enthalpy(p, fluid) for p in ps])
    np.testing.assert_allclose(phi, ref, rtol=1e-12)
    e = hydraulics.fluid_energy_density(ps, fluid)
    np.testing.assert_array_equal(e, phi - ps if (fluid.air or fluid.cavitation) else e)
    np.testing.assert_allclose(e + ps, ref, rtol=1e-12)
    assert np.all(e > 0)   # stored energy is positive away from p = 0
    # shape preserved, (N, m) in, (N, m) out
    assert hydraulics.fluid_enthalpy_factor(ps.reshape(-1, 1) * np.ones(3), fluid).shape == (ps.size, 3)


@pytest.mark.parametrize("name", ["liquid", "liquid_slope"])
def test_liquid_energy_is_the_old_closed_form(name):
    fluid = FLUIDS[name]
    p = np.linspace(-5e4, 3e7, 7)
    np.testing.assert_array_equal(hydraulics.fluid_energy_density(p, fluid),
                                  hydraulics.oil_energy_density(p, fluid.bulk_modulus, fluid.bulk_modulus_slope))
    np.testing.assert_array_equal(hydraulics.fluid_enthalpy_factor(p, fluid),
                                  hydraulics.enthalpy_factor(p, fluid.bulk_modulus, fluid.bulk_modulus_slope))


@pytest.mark.parametrize("index", [1.0, 1.4])
def test_accumulator_gas_energy_is_the_work_on_the_gas(index):
    """E_gas(p) = ∫_{p0}^{p} s dV_acc(s), gauge, against quadrature of the accumulator's compliance; and
    the supply node's stored energy (oil in line and accumulator, plus gas) changes at φ(p_s) times the net
    flow in (checked by a central difference in p)."""
    fluid = dataclasses.replace(_BASE, pump_flow=1e-4, accumulator_volume=1e-4, accumulator_precharge=4e6,
                                accumulator_index=index)
    for p in (3e6, 4.5e6, 7e6, 2e7):
        ref, _ = quad(lambda s: s * hydraulics.accumulator_oil(NUMPY, fluid, s)[1], fluid.accumulator_precharge,
                      max(p, fluid.accumulator_precharge), epsabs=0.0, epsrel=1e-13)
        assert float(hydraulics.accumulator_gas_energy(p, fluid)) == pytest.approx(ref, rel=1e-12, abs=1e-12)
    # Node energy E(p) = (V_s + V_acc) e(p) + E_gas(p); oil mass M = ρ(p) (V_s + V_acc(p)).
    # dE/dt = φ(p) Q_net with Q_net = Ṁ/ρ = ((V_s + V_acc)/β + V_acc') ṗ, so dE/dp = φ(p) ((V_s + V_acc)/β + V_acc').
    for p in (4.5e6, 7e6, 2e7):
        def energy(pp):
            return ((fluid.supply_volume + hydraulics.accumulator_oil(NUMPY, fluid, pp)[0])
                    * hydraulics.fluid_energy_density(pp, fluid) + hydraulics.accumulator_gas_energy(pp, fluid))
        h = 100.0   # Pa: truncation and roundoff both ~1e-10 relative
        de_dp = (energy(p + h) - energy(p - h)) / (2 * h)
        oil, compliance = hydraulics.accumulator_oil(NUMPY, fluid, p)
        storage = (fluid.supply_volume + oil) / hydraulics.fluid_bulk_modulus(NUMPY, p, fluid) + compliance
        assert de_dp == pytest.approx(hydraulics.fluid_enthalpy_factor(p, fluid) * storage, rel=1e-8)


# ---------------------------------------------------------------- the power balance of a run
def _every_effect(air: bool):
    """paper_2dof with leakage, first-order spools, Coulomb/Stribeck friction, underlap, a pump supply
    with relief and accumulator, and cavitation (``air=False``) or entrained air (``air=True``)."""
    robot = hp.load_robot("paper_2dof")
    # lightly damped stops (not the critically damped default): the piston's rebound off the stop pulls
    # its chamber down to the vapour pressure, so cavitation takes part in the balance
    for name in robot.cylinder_names:
        robot = robot.replace_cylinder(name, internal_leakage=2e-14, external_leakage=5e-15, spool_time_constant=2e-3,
                                       coulomb_friction=50.0, static_friction=80.0, underlap=5e-5,
                                       end_stop_damping=1e4, end_stop_transition=1e-4)
    fluid = dict(air_fraction=0.01) if air else dict(vapour_pressure=-9e4, cavitation_width=1e5)
    return robot.with_fluid(pump_flow=4e-7, relief_pressure=7.15e6, accumulator_volume=1e-4,
                            accumulator_precharge=4e6, **fluid)


def _posture(robot, gap):
    """q with cylinder 1 ``gap`` [m] short of its outer end (negative: inside the end stop)."""
    data = robot.data()
    q0 = robot.q_nominal

    def short(a):
        return cylinder_kinematics(robot, q0 + np.array([a, 0.0]), np.zeros(robot.nv), data=data).x[0] - (0.0375 - gap)

    return q0 + np.array([brentq(short, 0.1, 0.6), 0.0])


def _slam_start(robot, gap=5e-6, speed=0.4):
    """Rest pressures with cylinder 1 ``gap`` [m] short of its outer end, joint 1 turning at ``speed``
    [rad/s] towards it (the piston slams into the end stop and stays there), supply above the relief."""
    return dataclasses.replace(robot.rest_state(_posture(robot, gap)), v=np.array([speed, 0.0]), p_supply=7.2e6)


@pytest.fixture(scope="module", params=["cavitation", "air"])
def every_effect(request):
    robot = _every_effect(request.param == "air")
    return request.param, robot, _slam_start(robot)


@pytest.mark.parametrize("engine", ["reference", "compiled"])
def test_power_balance_with_every_effect(every_effect, engine):
    """H(t) − H(0) = ∫₀ᵗ Σ P dt (cumulative trapezoid, 4001 samples over 20 ms), relative to ∫ Σ |P| dt.

    Measured: 1.1e-7 with cavitation, both engines, the same at rtol 1e-12 (the trapezoid's error, not
    the integrator's). Without the supply-line energy, the end stops' or the leakage's power the
    residual is 1e-2 or more.
    """
    label, robot, start = every_effect
    T = 0.02
    t = np.linspace(0.0, T, 4001)
    tr = hp.simulate(robot, start, T, hp.inputs.step([8e-4, -6e-4]), engine=engine,
                     method="DOP853" if engine == "reference" else "RK45", rtol=1e-10, t_eval=t)
    P = tr.total_power
    work = cumulative_trapezoid(P, t, initial=0.0)
    dH = tr.energy - tr.energy[0]
    scale = np.trapezoid(sum(np.abs(a) for a in tr.power.values()), t)
    assert np.abs(dH - work).max() <= 1e-6 * scale, (np.abs(dH - work).max() / scale)
    # every mechanism took part (relief: the supply starts above the cracking pressure)
    for key in ("damping", "friction", "hydraulic", "leakage", "end_stop", "pump", "relief"):
        assert np.trapezoid(np.abs(tr.power[key]), t) > 1e-4 * scale, key
    assert np.abs(tr.end_stop_force[:, 0]).max() > 1e3
    if label == "cavitation":   # a chamber went into the softened zone near the vapour pressure
        z = (min(tr.p_cap.min(), tr.p_head.min()) - robot.fluid.vapour_pressure) / robot.fluid.cavitation_width
        assert z < 0.1
    # leaving out a term breaks the balance
    for key in ("leakage", "end_stop", "pump"):
        short = cumulative_trapezoid(P - tr.power[key], t, initial=0.0)
        assert np.abs(dH - short).max() > 1e-4 * scale, key


def test_power_balance_pointwise_every_effect(rng):
    """dH/dt by a central difference along the reference RHS equals Σ P at random states (supply above
    and below the relief pressure, spools off-centre, one piston inside its end stop)."""
    robot = _every_effect(air=False)
    u = hp.inputs.step([8e-4, -6e-4])
    rhs = ReferenceRHS(robot, "pressure", u)
    inside = _posture(robot, -1e-4)
    for k in range(3):
        q = inside if k == 0 else robot.q_nominal + rng.uniform(-0.1, 0.1, robot.nq)
        x = np.concatenate([q, rng.standard_normal(robot.nv), rng.uniform(-5e4, 7e6, 2 * robot.m),
                            rng.uniform(-1e-3, 1e-3, robot.circuit.n_spool), [6.9e6 + 2e5 * k]])
        fx = rhs(0.0, x)
        eps = 1e-7
        H = trajectory_from_states(robot, np.zeros(2), np.array([x + eps * fx, x - eps * fx]), inputs=u).energy
        tr = trajectory_from_states(robot, np.zeros(1), x[None], inputs=u)
        scale = sum(abs(a[0]) for a in tr.power.values())
        assert abs((H[0] - H[1]) / (2 * eps) - tr.total_power[0]) <= 1e-6 * scale
        if k == 0:
            assert tr.end_stop_force[0, 0] < 0 and tr.power_end_stop[0] != 0


# ---------------------------------------------------------------- files
def _short_circuit_trajectory():
    robot = _every_effect(air=False)
    x = _slam_start(robot, gap=1e-3).vector(robot)
    states = np.array([x, x * (1 + 1e-6), x * (1 - 1e-6)])
    return robot, trajectory_from_states(robot, np.array([0.0, 1e-3, 2e-3]), states,
                                         inputs=hp.inputs.step([8e-4, -6e-4]))


def test_circuit_arrays_and_power_terms_round_trip(tmp_path):
    from hydropin.results.trajectory import CIRCUIT_ARRAYS
    robot, tr = _short_circuit_trajectory()
    assert tr.states.shape[1] == 2 * robot.nq + 2 * robot.m + robot.circuit.n_extra
    back = hp.Trajectory.load(tr.save(tmp_path / "c.npz"))
    for k in CIRCUIT_ARRAYS:
        np.testing.assert_array_equal(getattr(back, k), getattr(tr, k), err_msg=k)
    assert set(back.power) == set(tr.power)
    np.testing.assert_array_equal(back.total_power, tr.total_power)
    assert np.all(back.power_pump > 0) and np.all(back.power_relief < 0) and np.all(back.power_leakage != 0)


def _rewrite(path, out, drop=(), replace=None):
    """Copy an .npz trajectory file leaving out members ``drop`` and replacing members ``replace``."""
    with np.load(path, allow_pickle=False) as z:
        members = {k: z[k] for k in z.files if k not in drop}
    members.update(replace or {})
    np.savez_compressed(out, **members)
    return out


def test_files_without_circuit_arrays_load_as_the_ideal_circuit(tmp_path):
    """A file written before the circuit arrays (paper_2dof, ideal circuit) loads with zero circuit flows,
    forces and power terms, the input as spool position and the design's supply pressure."""
    from hydropin.results.trajectory import CIRCUIT_ARRAYS
    robot = hp.load_robot("paper_2dof")
    tr = hp.simulate(robot, robot.rest_state(), 1e-3, hp.inputs.step([5e-4, 0.0]), method="RK4", dt=1e-4)
    old = _rewrite(tr.save(tmp_path / "new.npz"), tmp_path / "old.npz", drop=CIRCUIT_ARRAYS)
    back = hp.Trajectory.load(old)
    np.testing.assert_array_equal(back.p_supply, np.full(len(tr), 7.0e6))
    np.testing.assert_array_equal(back.spool, tr.u)
    for k in ("flow_supply", "leak_internal", "friction_force", "end_stop_force", "relief_flow", "power_leakage",
              "power_end_stop", "power_pump", "power_relief"):
        assert getattr(back, k).shape == getattr(tr, k).shape and not np.any(getattr(back, k)), k
    np.testing.assert_array_equal(back.total_power, tr.total_power)


def test_loader_checks_the_shapes_of_circuit_arrays(tmp_path):
    robot, tr = _short_circuit_trajectory()
    path = tr.save(tmp_path / "c.npz")
    bad = _rewrite(path, tmp_path / "bad.npz", replace={"leak_cap": np.zeros((3, 3))})
    with pytest.raises(hp.errors.TrajectoryFileError, match="leak_cap"):
        hp.Trajectory.load(bad)
    bad = _rewrite(path, tmp_path / "bad2.npz", replace={"power_pump": np.zeros((3, 2))})
    with pytest.raises(hp.errors.TrajectoryFileError, match="power_pump"):
        hp.Trajectory.load(bad)
    # the states carry the circuit's extra states: 2 spools + supply here
    bad = _rewrite(path, tmp_path / "bad3.npz", replace={"states": tr.states[:, :-1]})
    with pytest.raises(hp.errors.TrajectoryFileError, match="states"):
        hp.Trajectory.load(bad)
