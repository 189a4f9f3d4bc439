"""1. Load a bundled robot, start from its gravity-balanced rest state, drive it with the paper's
300 Hz valve input, and save the trajectory and the Fig. 3 style plot.

Usage: python 01_simulate.py [ROBOT] [DURATION_S]
"""

import sys
from pathlib import Path

import hydropin as hp

robot = hp.load_robot(sys.argv[1] if len(sys.argv) > 1 else "paper_2dof")
duration = float(sys.argv[2]) if len(sys.argv) > 2 else 0.1
traj = hp.simulate(robot, robot.rest_state(strict=False), duration, hp.inputs.sine(1e-3, 300.0),
                   representation="casimir", method="RK45", rtol=1e-7)
out = Path("example-output")
traj.save(out / "01_simulate.npz")
traj.plot(out / "01_simulate.png")
print(traj, traj.stats["rhs_count"], "RHS evaluations")
print("final q:", traj.q[-1], "final cap pressures [MPa]:", traj.p_cap[-1] / 1e6)
