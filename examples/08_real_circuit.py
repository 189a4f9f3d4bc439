"""8. A real circuit on the excavator: leaky cylinders with friction, servo valves with spool
dynamics, a pump with a relief valve and an accumulator instead of the ideal supply, cavitation,
and the warnings that say where the model stops being valid (docs/circuits.md).

The boom is lifted for 0.3 s and then the valves close. The script prints:
- the supply pressure, the spools and the leakage;
- the power terms, which still balance (the energy balance of docs/circuits.md §7);
- the validity warnings.

Usage: python 08_real_circuit.py
"""

import os
import warnings

import numpy as np

import hydropin as hp

quick = bool(os.environ.get("HYDROPIN_QUICK"))
ideal = hp.load_robot("excavator_3dof")
robot = ideal
for name in robot.cylinder_names:
    robot = robot.replace_cylinder(
        name,
        internal_leakage=2e-13, external_leakage=5e-14,          # m³/(s·Pa): worn seals
        spool_frequency=80.0, spool_damping=0.7, spool_limit=1e-3,  # a servo valve, ±1 mm
        coulomb_friction=150.0, static_friction=250.0,             # N: seal friction with a Stribeck peak
    )
robot = robot.with_fluid(
    pump_flow=6e-4,                  # m³/s = 36 L/min into the supply line
    supply_volume=2e-3,              # m³ of hose
    relief_pressure=22e6,            # Pa, above the nominal 20 MPa
    accumulator_volume=1e-3, accumulator_precharge=12e6,
    vapour_pressure=-0.09e6,         # gauge Pa: chambers cavitate instead of pulling
    valve_regularization=1e4,        # Pa: keeps the orifice Lipschitz (docs/circuits.md §3)
)
print(robot.circuit)
print("extra states:", robot.circuit.state_names(robot.cylinder_names))

T = 0.3 if quick else 0.6
lift = hp.inputs.piecewise_constant([0.0, 0.3], [[8e-4, 0.0, 0.0], [0.0, 0.0, 0.0]])
te = np.linspace(0.0, T, 601)
with warnings.catch_warnings(record=True) as caught:
    warnings.simplefilter("always")
    tr = hp.simulate(robot, robot.rest_state(), T, lift, engine="compiled", method="ROS23", rtol=1e-8, t_eval=te)
print(f"\n{tr.stats['steps']} steps, {tr.stats['wall_time'] * 1e3:.1f} ms in the loop")
print(f"supply pressure: {tr.p_supply.min() / 1e6:.2f} .. {tr.p_supply.max() / 1e6:.2f} MPa "
      f"(nominal {robot.fluid.supply_pressure / 1e6:.0f} MPa)")
print("boom spool: command", tr.u[len(te) // 4, 0], "m, position", round(float(tr.spool[len(te) // 4, 0]), 7), "m")
print(f"boom joint moved {np.degrees(tr.q[-1, 0] - tr.q[0, 0]):.2f} deg; leakage cap->head "
      f"{tr.leak_internal[:, 0].max() * 6e4:.3f} L/min at most")

# The energy balance: H(t) - H(0) against the integrated power terms (trapezoid rule).
total = tr.total_power
integrated = np.concatenate([[0.0], np.cumsum(0.5 * (total[1:] + total[:-1]) * np.diff(tr.t))])
scale = np.trapezoid(sum(np.abs(p) for p in tr.power.values()), tr.t)
print(f"power balance residual: {np.abs(tr.energy - tr.energy[0] - integrated).max() / scale:.1e} "
      "of the integrated |power| (the trapezoid rule's error at 601 samples)")
for name, p in tr.power.items():
    print(f"  {name:10s} {np.trapezoid(p, tr.t):+10.1f} J")

print(f"\n{len(caught)} warning(s):")
for w in caught:
    print(" -", str(w.message)[:160], "...")

# The same run with the ideal circuit of the paper, for comparison.
tr0 = hp.simulate(ideal, ideal.rest_state(), T, lift, engine="compiled", method="ROS23", rtol=1e-8, t_eval=te)
print(f"\nideal circuit: boom moved {np.degrees(tr0.q[-1, 0] - tr0.q[0, 0]):.2f} deg "
      f"(real circuit: {np.degrees(tr.q[-1, 0] - tr.q[0, 0]):.2f} deg)")
