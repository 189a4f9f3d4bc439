"""Cost of each real-circuit effect (docs/circuits.md) on the compiled engine, relative to the ideal model.

paper_2dof, 1 s, u = 0.001 sin(2π f t) with f = 1 Hz and 300 Hz (the paper's inputs), from the
rest state, compiled RK45 at one tolerance for every row, 1001 output times. Each row switches one
effect on (its numbers are below); *loop* is the integration only (``stats["wall_time"]``, median
of the trials, the kernel built and warmed beforehand); *cost* = loop / ideal loop, from the same
run. *RHS* is the number of RHS evaluations (the ratio to the ideal row says how much of the cost
comes from more steps) and *per RHS* the loop time per evaluation relative to the ideal one (what
the extra terms cost in the generated code).

"End stops hit": the default stops (1e8 N/m, always in the code) with the nominal posture moved
next to the extension stop (``mid_length`` shortened so that x(q_nominal) = L/2 − δ, δ = 50 µm at
1 Hz and 0.4 µm at 300 Hz, less than the motion of each input), so the pistons really hit them.
Cavitation and air are the fluid models' cost at the paper's pressures (the chambers do not
cavitate there).

Usage::

    python benchmarks/bench_circuit_effects.py [--trials 21] [--rtol 1e-6]
"""

from __future__ import annotations

import argparse
import warnings

import numpy as np
from _common import machine, sine_input

import hydropin as hp

T = 1.0
TE = np.linspace(0.0, T, 1001)
FREQUENCIES = (1.0, 300.0)
#: δ = L/2 − x(q_nominal) of the "end stops hit" row, per input frequency [m]
STOP_GAP = {1.0: 5e-5, 300.0: 4e-7}


def each_cylinder(robot, **fields):
    for i in range(robot.m):
        robot = robot.replace_cylinder(i, **fields)
    return robot


def near_stop(robot, gap):
    """The nominal posture at x = L/2 − gap (pistons start next to the extension stop)."""
    p = robot.params
    for i in range(robot.m):
        robot = robot.replace_cylinder(i, mid_length=float(p.mid_length[i] - (p.stroke[i] / 2 - gap)))
    return robot


def variants(ideal, frequency):
    """(label, robot, numbers) of every row."""
    pump = dict(pump_flow=5e-7, relief_pressure=7.2e6)
    return [
        ("ideal", ideal, "the paper's circuit"),
        ("leakage", each_cylinder(ideal, internal_leakage=1e-14, external_leakage=1e-15),
         "c_i 1e-14, c_e 1e-15 m³/(s·Pa)"),
        ("first-order spool", each_cylinder(ideal, spool_time_constant=1e-3), "τ 1 ms"),
        ("second-order spool", each_cylinder(ideal, spool_frequency=200.0, spool_damping=0.7), "200 Hz, ζ 0.7"),
        ("four-edge valve", each_cylinder(ideal, underlap=1e-5), "underlap 10 µm"),
        ("friction", each_cylinder(ideal, coulomb_friction=20.0, static_friction=35.0),
         "F_c 20 N, F_s 35 N"),
        ("end stops hit", near_stop(ideal, STOP_GAP[frequency]), f"gap {STOP_GAP[frequency] * 1e6:g} µm"),
        ("cavitation", ideal.with_fluid(vapour_pressure=-0.09e6), "p_v −0.09 MPa"),
        ("air", ideal.with_fluid(air_fraction=0.01), "α 1 %"),
        ("pump + relief", ideal.with_fluid(**pump), "Q_p 5e-7 m³/s, relief 7.2 MPa"),
        ("accumulator", ideal.with_fluid(**pump, accumulator_volume=1e-4, accumulator_precharge=3e6),
         "pump + 0.1 L at 3 MPa"),
    ]


def run(robot, inputs, rtol):
    return hp.simulate(robot, robot.rest_state(), T, inputs=inputs, engine="compiled", method="RK45", rtol=rtol,
                       t_eval=TE)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=21)
    ap.add_argument("--rtol", type=float, default=1e-6)
    args = ap.parse_args()
    # the "end stops hit" row reaches the stops on purpose: its validity warning is not news here
    warnings.simplefilter("ignore", hp.HydropinWarning)
    ideal = hp.load_robot("paper_2dof")
    print(f"Machine: {machine()}")
    for f in FREQUENCIES:
        inputs = sine_input(f)
        rows = []
        for label, robot, numbers in variants(ideal, f):
            traj = run(robot, inputs, args.rtol)   # builds (or loads) and warms the kernel
            walls = [run(robot, inputs, args.rtol).stats["wall_time"] for _ in range(args.trials)]
            hit = float(np.mean(np.any(traj.end_stop_force != 0, axis=1)))
            rows.append((label, numbers, float(np.median(walls)), traj.stats["rhs_count"], hit))
        base_wall, base_rhs = rows[0][2], rows[0][3]
        print(f"\n### paper_2dof, 1 s, u = 0.001 sin(2π·{f:g} t), compiled RK45 rtol {args.rtol:g}\n")
        print("| effect | numbers | loop [ms] | cost | RHS | RHS ratio | per RHS | samples on a stop |")
        print("|---|---|---:|---:|---:|---:|---:|---:|")
        for label, numbers, wall, rhs, hit in rows:
            per = (wall / rhs) / (base_wall / base_rhs)
            print(f"| {label} | {numbers} | {wall * 1e3:.3g} | {wall / base_wall:.2f}x | {rhs} | "
                  f"{rhs / base_rhs:.2f} | {per:.2f}x | {hit:.0%} |")
    print(f"\ntrials: {args.trials} (median of the loop time, kernels built and warmed before)")


if __name__ == "__main__":
    main()
