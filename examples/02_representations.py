"""2. The three exact representations give one trajectory: simulate paper_2dof in each and
print the largest differences from the pressure form, and the conserved Casimirs at u = 0.

Usage: python 02_representations.py [ROBOT] [DURATION_S]
"""

import sys

import numpy as np

import hydropin as hp

robot = hp.load_robot(sys.argv[1] if len(sys.argv) > 1 else "paper_2dof")
duration = float(sys.argv[2]) if len(sys.argv) > 2 else 0.05
x0 = robot.rest_state(strict=False)
t = np.linspace(0.0, duration, 201)
runs = {rep: hp.simulate(robot, x0, duration, hp.inputs.sine(1e-3, 300.0), representation=rep,
                         method="DOP853", rtol=1e-11, t_eval=t) for rep in ("pressure", "casimir", "reduced")}
for rep, tr in runs.items():
    print(f"{rep:9s} max|dq| = {np.abs(tr.q - runs['pressure'].q).max():.2e} rad, "
          f"max|dp+| = {np.abs(tr.p_cap - runs['pressure'].p_cap).max():.2e} Pa, RHS = {tr.stats['rhs_count']}")

closed = hp.simulate(robot, robot.rest_state(balance=False, strict=False), duration, None,
                     representation="pressure", method="DOP853", rtol=1e-11, t_eval=t)
drift = np.abs(closed.casimir_cap - closed.casimir_cap[0]).max()
print(f"valves closed: pressures swing by {np.ptp(closed.p_cap):.3g} Pa, Casimirs drift by {drift:.2e} Pa")
