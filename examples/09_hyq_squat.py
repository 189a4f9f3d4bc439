"""9. A hydraulic quadruped squats: HyQ on a floating base, standing on penalty ground contacts at its
four feet, its eight leg cylinders under a joint-space position loop (docs/control.md).

- `hydropin.apps.quadruped.hyq()` stands the bundled `hyq_floating` on its feet: the base is lowered until
  the contact springs carry it, the chamber pressures balance the legs, and a PD servo holds the four
  hip-abduction joints (electric on the real robot; no cylinder drives them).
- `leg_controller` closes a PI loop with velocity feed-forward on the hip and knee joints, gains from
  the valve gain (docs/control.md §6-7); `squat_targets` bends every knee (the hips by half as much the
  other way) along minimum-jerk profiles.
- The compiled engine runs the whole loop (controller, contacts, servos) in generated C.

The script prints the base height range, the largest horizontal foot slip, the largest tracking error
and the loop time, and records an HTML replay (example-output/09_hyq_squat.html).

Usage: python 09_hyq_squat.py [KNEE_RAD]   (HYDROPIN_QUICK=1: a 0.6 s squat instead of 1 s)
"""

import os
import sys
import warnings
from pathlib import Path

import numpy as np
import pinocchio as pin

import hydropin as hp
from hydropin.apps.quadruped import HYQ_FEET, hyq, leg_controller, squat_targets

quick = os.environ.get("HYDROPIN_QUICK") == "1"
knee = float(sys.argv[1]) if len(sys.argv) > 1 else 0.2      # rad of extra knee bend at the bottom
out = Path("example-output")

stance = hyq()
robot = stance.robot.with_fluid(valve_regularization=1e4)    # Pa: near stall the exact √Δp makes steps crawl
print(f"{robot.name}: nq = {robot.nq}, nv = {robot.nv}, {robot.m} cylinders; the base went "
      f"{(robot.q_nominal[2] - stance.state.q[2]) * 1e3:.2f} mm down onto the contact springs")
print("foot normal forces at the start [N]:", np.round(stance.normal_forces, 1))

period = 0.6 if quick else 1.0        # s, one squat down and up
T = 0.1 + period + 0.2                # the motion starts at 0.1 s and holds the last 0.2 s
targets = squat_targets(stance, knee=knee, period=period, cycles=1)
controller = leg_controller(stance, targets)          # τ_c = 0.06 s: below the legs' hydraulic resonance
te = np.linspace(0.0, T, int(T * 200) + 1)
with warnings.catch_warnings(record=True) as caught:
    warnings.simplefilter("always")
    traj = hp.simulate(robot, stance.state, T, controller=controller, engine="compiled", method="ROS23",
                       rtol=1e-6, t_eval=te)

# tracking: the driven joints' angles against the targets the controller saw
model = robot.model
iq = [model.joints[model.getJointId(n)].idx_q for n in stance.driven_joints]
error = np.abs(traj.q[:, iq] - traj.target)
# foot slip: horizontal travel of each foot frame from where it stood at t = 0
data = model.createData()
fids = [model.getFrameId(f) for f in HYQ_FEET]
feet = np.empty((len(te), len(fids), 3))
for k, q in enumerate(traj.q):
    pin.framesForwardKinematics(model, data, q)
    feet[k] = [data.oMf[f].translation for f in fids]
slip = np.linalg.norm(feet[:, :, :2] - feet[0, :, :2], axis=2)

print(f"\nsquat of {knee} rad at the knees, period {period} s, {T:.1f} s simulated")
print(f"base height: {traj.q[:, 2].min():.4f} .. {traj.q[:, 2].max():.4f} m")
print(f"max foot slip: {slip.max() * 1e3:.2f} mm; feet lowest z: {feet[:, :, 2].min() * 1e3:.2f} mm")
print(f"max tracking error: {error.max() * 1e3:.2f} mrad (joint {stance.driven_joints[int(error.max(0).argmax())]})")
print(f"max spool command: {np.abs(traj.u).max() * 1e3:.3f} mm")
# Lowering the body is an overrunning load on critical-centre valves, and nothing sets the pressure level
# once they close again: some chambers go below zero gauge and stay there (the validity check warns).
# `robot.with_fluid(vapour_pressure=-0.09e6)` models the cavitation instead (docs/control.md).
validity = [str(w.message) for w in caught if issubclass(w.category, hp.HydropinWarning)]
print(f"lowest chamber pressure: {min(traj.p_cap.min(), traj.p_head.min()) / 1e6:.2f} MPa")
for message in validity:
    print(" -", message[:150], "...")
print(f"{traj.stats['steps']} steps, {traj.stats['wall_time'] * 1e3:.0f} ms in the compiled loop")

# the viewer moves the floating base with q (free-flyer configurations are interpolated on the manifold)
html = hp.viz.record(robot, traj, out / "09_hyq_squat.html", fps=30, speed=0.5)
print(f"replay: {html} ({html.stat().st_size / 1e6:.2f} MB, half speed); open it in any browser")
