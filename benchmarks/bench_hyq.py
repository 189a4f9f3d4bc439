"""HyQ on the ground (issue 12): the cost of 1 s of a standing and a squatting hydraulic quadruped.

``hydropin.apps.quadruped.hyq()``: the bundled ``hyq_floating`` (free-flyer base, 8 cylinders on the hips
and knees, 4 electric hip-abduction joints on a PD servo) on 4 penalty ground contacts with friction,
joint position PI control (``leg_controller``). Compiled engine, ROS23 at rtol 1e-6 (the contacts and
the stiff regularised friction make explicit methods take ~10⁵ steps per second). Rows:

- *balanced*: the contact-balanced start (``standing_state``), held for 2 s;
- *disturbed*: dropped from 1 mm above it with the knee cap pressures 10 % high, 2 s;
- *squat*: knee 0.2 rad down and up in 1 s (1.5 s run);
- the disturbed stand at three loop time constants (the loaded legs' hydraulic resonance sets a limit).

Reported per row: loop time per simulated second (median of ``--trials``, the kernel built first),
steps, base height range, largest foot slip, the end speed and the largest tracking error. Target
(issue 12): ≤ 20 ms per simulated second standing. Writes ``results/hyq.md``.

    python benchmarks/bench_hyq.py [--trials 5]
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import numpy as np
import pinocchio as pin

import hydropin as hp
from hydropin.apps.quadruped import HYQ_FEET, hyq, leg_controller, squat_targets


def _feet(robot, q):
    data = robot.model.createData()
    pin.framesForwardKinematics(robot.model, data, pin.normalize(robot.model, q))
    return np.array([data.oMf[robot.model.getFrameId(f)].translation for f in HYQ_FEET])


def _disturbed(stance):
    s = stance.state
    pc = s.p_cap.copy()
    pc[[i for i, n in enumerate(stance.robot.cylinder_names) if "kfe" in n]] *= 1.1
    q = s.q.copy()
    q[2] += 0.001
    return stance.robot.state(q, s.v, pc, s.p_head)


def measure(stance, start, ctrl, T, trials):
    kw = dict(controller=ctrl, engine="compiled", method="ROS23", rtol=1e-6, t_eval=np.linspace(0, T, 101),
              warn=False)
    hp.simulate(stance.robot, start, T, **kw)          # builds the kernel once
    loops, tr = [], None
    for _ in range(trials):
        tr = hp.simulate(stance.robot, start, T, **kw)
        loops.append(tr.stats["wall_time"])
    f0 = _feet(stance.robot, tr.q[0])
    slip = max(float(np.max(np.linalg.norm((_feet(stance.robot, q) - f0)[:, :2], axis=1))) for q in tr.q)
    model = stance.robot.model
    iq = [model.joints[model.getJointId(n)].idx_q for n in stance.driven_joints]
    return {"ms_per_s": 1e3 * statistics.median(loops) / T, "steps": tr.stats["steps"],
            "dz_mm": 1e3 * float(np.ptp(tr.q[:, 2])), "slip_mm": 1e3 * slip, "v_end": float(np.abs(tr.v[-1]).max()),
            "err_mrad": 1e3 * float(np.max(np.abs(tr.q[:, iq] - tr.target))),
            "p_min_MPa": float(min(tr.p_cap.min(), tr.p_head.min())) / 1e6}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=5)
    ap.add_argument("--out", default=str(Path(__file__).resolve().parent / "results" / "hyq.md"))
    args = ap.parse_args()
    start = time.perf_counter()
    stance = hyq()
    rows = [("balanced stand, 2 s", measure(stance, stance.state, leg_controller(stance), 2.0, args.trials)),
            ("disturbed stand, 2 s", measure(stance, _disturbed(stance), leg_controller(stance), 2.0, args.trials)),
            ("squat 0.2 rad, 1.5 s", measure(stance, stance.state, leg_controller(stance, squat_targets(stance,
                                                                                                        knee=0.2)),
                                              1.5, args.trials))]
    for tc in (0.03, 0.1):
        rows.append((f"disturbed stand, τ_c = {tc:g} s", measure(stance, _disturbed(stance),
                                                                 leg_controller(stance, time_constant=tc), 2.0,
                                                                 args.trials)))
    head = ("| run (τ_c = 0.06 s unless said) | loop [ms per simulated s] | steps | base z range [mm] | "
            "max foot slip [mm] | max ‖v‖ at end | max tracking error [mrad] | min chamber p [MPa] |")
    lines = [head, "|" + "---|" * 8]
    for name, r in rows:
        lines.append(f"| {name} | {r['ms_per_s']:.2f} | {r['steps']} | {r['dz_mm']:.3f} | {r['slip_mm']:.3f} | "
                     f"{r['v_end']:.2e} | {r['err_mrad']:.2f} | {r['p_min_MPa']:.2f} |")
    text = "\n".join(lines)
    print(text)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text("# HyQ on the ground\n\n`python benchmarks/bench_hyq.py --trials "
                   f"{args.trials}` (compiled engine, ROS23, rtol 1e-6; median loop time).\n\n" + text + "\n",
                   encoding="utf-8")
    print(f"wrote {out} ({time.perf_counter() - start:.0f} s)")


if __name__ == "__main__":
    main()
