"""4. Inputs and loads: a sampled valve signal, a closed-loop callable u(t, x), fixed-step ABM4
(the paper's integrator), and an external force at the end effector balanced by the rest state.

Usage: python 04_inputs_and_forces.py [ROBOT]
"""

import sys

import numpy as np

import hydropin as hp

robot = hp.load_robot(sys.argv[1] if len(sys.argv) > 1 else "paper_2dof")
ts = np.linspace(0.0, 0.05, 11)
sampled = hp.inputs.sampled(ts, 1e-3 * np.sin(2 * np.pi * 40 * ts))
tr = hp.simulate(robot, robot.rest_state(), 0.05, sampled, method="ABM4", dt=2e-5)
print("sampled input, ABM4:", tr.stats["steps"], "steps,", tr.stats["rhs_count"], "RHS; q_end =", tr.q[-1])

q_ref = robot.q_nominal + 2e-4
def servo(t, x):
    """Proportional servo: each joint's error [rad] drives the spool of the cylinder on that joint."""
    return np.clip(5.0 * (q_ref - x[: robot.nq])[: robot.m], -1e-3, 1e-3)

tr = hp.simulate(robot, robot.rest_state(), 0.2, servo, rtol=1e-7)
print("servo: q error [rad] at the start", q_ref - tr.q[0], "and after 0.2 s", q_ref - tr.q[-1])

load = np.array([0.0, 0.0, -50.0])           # 50 N pushing the tip down
x0 = robot.rest_state(external_force=load)
tr = hp.simulate(robot, x0, 0.05, None, external_force=load, rtol=1e-9)
print("tip under 50 N, balanced start: max joint drift =", np.abs(tr.q - tr.q[0]).max(), "rad")
