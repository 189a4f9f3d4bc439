"""What reading a derived array costs: the whole ``hp.simulate`` call with and without the first read.

paper_2dof, 1 s from the rest state, u = 1 mm sin(2π f t) built inline as users write it
(``inputs=hp.inputs.sine(1e-3, f)``), 1001 output times (``t_eval``), compiled engine. Rows: the 1 Hz
input with ROS23 at rtol 1e-5 and with ``method="auto"`` at ``accuracy=1e-6``, in the pressure and the
Casimir form, and the 300 Hz input with RK4 at dt 1 ms. Each trial runs every variant in turn
(interleaved, so all see the same machine state):

- *none*: the call alone (the Trajectory returned, nothing read);
- *p_cap*: the call and ``traj.p_cap`` (and ``traj.p_head``);
- *force*: the call and ``traj.force``;
- *energy*: the call and ``traj.energy``;
- *all*: the call and every derived array computed together (``traj.derived.compute()``, what the first
  read of any array cost before arrays were computed alone).

The variants run in a new random order each trial (in a fixed or turning order each one follows
the same other). *loop* is ``stats["wall_time"]`` of the *none* calls (the C time loop). Times are
medians over the trials [ms]; ratios are medians of the per-trial ratios (to *none* of the same
trial, and to that call's own loop). A second table gives the same in CPU time
(``time.process_time``): on a shared machine a call of a few ms is often preempted, which the wall
times show and the CPU times do not. A last line times, for the first row's runs, the two parts an
array that needs the physics costs: the evaluation of the generated outputs at all samples
(``DerivedColumns.outputs``) and the fluid terms' assembly (``fluid_fields``), against the loop.
Targets (issue 25): p_cap / none ≤ 1.2; (call + first read of the pressures) / loop ≤ 1.3.

Usage::

    python benchmarks/bench_derived.py [--trials 201]
"""

from __future__ import annotations

import argparse
import random
import statistics
import time
import warnings

import numpy as np
from _common import machine

import hydropin as hp
from hydropin.engines.compiled.derived import DerivedColumns
from hydropin.results.derived import fluid_fields

T_EVAL = np.linspace(0.0, 1.0, 1001)
ROWS = (("1 Hz", 1.0, "pressure", {"method": "ROS23", "rtol": 1e-5}),
        ("1 Hz", 1.0, "pressure", {"method": "auto", "accuracy": 1e-6}),
        ("1 Hz", 1.0, "casimir", {"method": "ROS23", "rtol": 1e-5}),
        ("300 Hz", 300.0, "pressure", {"method": "RK4", "dt": 1e-3}))
VARIANTS = ("none", "p_cap", "force", "energy", "all")


def _read(traj, variant: str) -> None:
    if variant == "p_cap":
        _ = traj.p_cap, traj.p_head
    elif variant in ("force", "energy"):
        _ = getattr(traj, variant)
    elif variant == "all":
        traj.derived.compute()


def _call(robot, x0, freq: float, representation: str, options: dict, variant: str) -> tuple[float, float, float]:
    """(whole call with the read [s], its C loop [s], the call's CPU time [s])."""
    cpu = time.process_time()
    start = time.perf_counter()
    traj = hp.simulate(robot, x0, 1.0, inputs=hp.inputs.sine(1e-3, freq), engine="compiled",
                       representation=representation, t_eval=T_EVAL, **options)
    _read(traj, variant)
    return time.perf_counter() - start, traj.stats["wall_time"], time.process_time() - cpu


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=201)
    args = ap.parse_args()
    warnings.simplefilter("ignore")
    robot = hp.load_robot("paper_2dof")
    x0 = robot.rest_state()
    print(f"Machine: {machine()}\n")
    heads = " | ".join(f"{v} [ms]" for v in VARIANTS)
    print(f"| input | form | setting | loop [ms] | {heads} | p_cap / none | force / none | energy / none | "
          "all / none | none / loop | p_cap / loop |")
    print("|---|---|---|" + "---:|" * (1 + len(VARIANTS) + 6))
    med = statistics.median
    cpu_rows = []
    for label, freq, representation, options in ROWS:
        for variant in VARIANTS:    # warm: kernels built, set-ups kept
            _call(robot, x0, freq, representation, options, variant)
        times = {v: [] for v in VARIANTS}
        ratios = {v: [] for v in VARIANTS}
        cpu_ratios = {v: [] for v in VARIANTS}
        loops, to_loop, cpu_times = [], {v: [] for v in VARIANTS}, {v: [] for v in VARIANTS}
        shuffle = random.Random(25)
        for _ in range(args.trials):
            order = list(VARIANTS)
            shuffle.shuffle(order)
            got = {v: _call(robot, x0, freq, representation, options, v) for v in order}
            loops.append(got["none"][1])
            for v in VARIANTS:
                times[v].append(got[v][0])
                ratios[v].append(got[v][0] / got["none"][0])
                to_loop[v].append(got[v][0] / got[v][1])
                cpu_times[v].append(got[v][2])
                cpu_ratios[v].append(got[v][2] / got["none"][2])
        setting = ", ".join(f"{k} {val:g}" if isinstance(val, float) else f"{k} {val}" for k, val in options.items())
        cells = " | ".join(f"{med(times[v]) * 1e3:.3f}" for v in VARIANTS)
        rat = " | ".join(f"{med(ratios[v]):.2f}" for v in ("p_cap", "force", "energy", "all"))
        print(f"| {label} | {representation} | {setting} | {med(loops) * 1e3:.3f} | {cells} | {rat} | "
              f"{med(to_loop['none']):.2f} | {med(to_loop['p_cap']):.2f} |")
        cpu_cells = " | ".join(f"{med(cpu_times[v]) * 1e3:.3f}" for v in VARIANTS)
        cpu_rat = " | ".join(f"{med(cpu_ratios[v]):.2f}" for v in ("p_cap", "force", "energy", "all"))
        cpu_rows.append(f"| {label} | {representation} | {setting} | {cpu_cells} | {cpu_rat} |")
    print("\nCPU time (time.process_time) of the same calls:\n")
    print(f"| input | form | setting | {heads} | p_cap / none | force / none | energy / none | all / none |")
    print("|---|---|---|" + "---:|" * (len(VARIANTS) + 4))
    print("\n".join(cpu_rows))
    print("\n" + _parts(robot, x0, args.trials))
    print(f"\ntrials: {args.trials}, {T_EVAL.size} output times")


def _parts(robot, x0, trials: int) -> str:
    """The evaluation of the generated outputs and the fluid assembly at the samples of the first row's runs."""
    _, freq, representation, options = ROWS[0]
    loops, evals, fluids = [], [], []
    for _ in range(trials):
        inputs = hp.inputs.sine(1e-3, freq)
        traj = hp.simulate(robot, x0, 1.0, inputs=inputs, engine="compiled", representation=representation,
                           t_eval=T_EVAL, **options)
        columns = DerivedColumns(robot, representation, traj.t, traj.states, inputs)
        _ = columns.U
        start = time.perf_counter()
        _ = columns.outputs
        evals.append(time.perf_counter() - start)
        start = time.perf_counter()
        fluid_fields(robot, traj.states, columns)
        fluids.append(time.perf_counter() - start)
        loops.append(traj.stats["wall_time"])
    med = statistics.median
    return (f"{ROWS[0][0]} {representation} {ROWS[0][3]}: loop {med(loops) * 1e3:.3f} ms, evaluation of the generated "
            f"outputs at the {T_EVAL.size} samples {med(evals) * 1e3:.3f} ms, fluid terms' assembly "
            f"{med(fluids) * 1e3:.3f} ms (medians)")


if __name__ == "__main__":
    main()
