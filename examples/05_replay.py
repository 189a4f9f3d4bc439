"""5. Replay a simulation in the browser: one self-contained HTML file (no server needed to record
or to view it), cylinders coloured by chamber pressure (plasma map, tank = dark blue, supply =
yellow), force arrows, and a still drawing of a modified design. With --serve it also starts a live
meshcat viewer on 127.0.0.1 until Ctrl-C.

Usage: python 05_replay.py [ROBOT] [--serve]
"""

import sys
from pathlib import Path

import hydropin as hp

args = [a for a in sys.argv[1:] if not a.startswith("--")]
robot = hp.load_robot(args[0] if args else "paper_2dof")
out = Path("example-output")

# a slow valve swing, large enough to see (the paper's 1 mm spool moves the pistons < 1 mm)
traj = hp.simulate(robot, robot.rest_state(strict=False), 2.0, hp.inputs.sine(0.05, 0.5), rtol=1e-6)
traj.save(out / "05_replay.npz")
html = hp.viz.record(robot, traj, out / "05_replay.html", fps=30, speed=1.0, forces=True)
print(f"replay: {html} ({html.stat().st_size / 1e6:.2f} MB); open it in any browser")
print(f"same from the command line: hydropin replay {out / '05_replay.npz'} --html out.html")

# still drawing of a design variant: first cylinder's rod pin moved 5 cm further out
c0 = robot.cylinders[0]
moved = tuple(v + d for v, d in zip(c0.rod_point, (0.05, 0.0, 0.0)))
still = hp.viz.draw(robot.replace_cylinder(0, rod_point=moved), path=out / "05_design.html")
print(f"design drawing: {still}")

if "--serve" in sys.argv:
    with hp.viz.serve() as live:
        live.replay(robot, traj, forces=True)
        print(f"live viewer at {live.url} (loopback only); Ctrl-C to stop")
        try:
            live.wait()
        except KeyboardInterrupt:
            pass
