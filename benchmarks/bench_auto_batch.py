"""``method="auto"`` for a batch: every design's choice one by one against all of them as arrays.

paper_2dof, ``--designs`` (default 400) random designs of the paper's space (bench_batch's draw,
seed 9), each from its rest state, 1 s, accuracy 1e-6, three inputs: a 300 Hz and a 10 Hz sine
(RK4 territory, the RK4 error model's ladder search) and a 2e-4 m step (ROS23: linearisation and
spectrum only). ``one by one`` is one :func:`hydropin.simulation.auto.choose_method` call per design;
``batch`` is one :func:`hydropin.simulation.auto.choose_methods` call for all (what ``simulate_batch`` does).
The memo of choices is emptied before each timing, and the two must agree exactly (every field
of every :class:`~hydropin.simulation.auto.AutoChoice`). Medians of ``--trials`` timings. Writes
``benchmarks/results/auto_batch.md``.

Usage::

    python benchmarks/bench_auto_batch.py [--designs 400] [--trials 5]
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import numpy as np
from _common import machine
from bench_batch import designs

import hydropin as hp
from hydropin.physics.schema import pack_params
from hydropin.simulation import auto
from hydropin.simulation.batch import apply_design
from hydropin.simulation.simulate import initial_vector, make_representation

INPUTS = (("sine 300 Hz", hp.inputs.sine(1e-3, 300.0)), ("sine 10 Hz", hp.inputs.sine(1e-3, 10.0)),
          ("step 2e-4 m", hp.inputs.step(2e-4, 0.1)))


def _timed(f, trials: int) -> tuple[float, list]:
    times, out = [], None
    for _ in range(trials):
        auto._plans.clear()                      # no memo of an earlier choice
        start = time.perf_counter()
        out = f()
        times.append(time.perf_counter() - start)
    return statistics.median(times), out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--designs", type=int, default=400)
    ap.add_argument("--trials", type=int, default=5)
    args = ap.parse_args()
    base = hp.load_robot("paper_2dof")
    robots = [apply_design(base, d) for d in designs(args.designs, seed=9)]
    reps = [make_representation(r, "pressure") for r in robots]
    X0 = np.stack([initial_vector(r, r.rest_state(), rep) for r, rep in zip(robots, reps)])
    P = np.stack([pack_params(r) for r in robots])
    auto.choose_methods(robots[:2], reps[:2], X0[:2], P[:2], INPUTS[0][1], 1.0)   # load the evaluator
    lines = [f"Machine: {machine()}", "", f"`python benchmarks/bench_auto_batch.py --designs {args.designs}`", "",
             "| input | designs | one by one [ms/design] | batch [ms/design] | ratio | chosen | identical |",
             "|---|---:|---:|---:|---:|---|---|"]
    for label, inp in INPUTS:
        t_one, alone = _timed(lambda inp=inp: [auto.choose_method(r, rep, x, p, inp, 1.0, 1e-6)
                                               for r, rep, x, p in zip(robots, reps, X0, P)], args.trials)
        t_batch, batched = _timed(lambda inp=inp: auto.choose_methods(robots, reps, X0, P, inp, 1.0, 1e-6),
                                  args.trials)
        methods = {m: sum(c.method == m for c in batched) for m in ("RK4", "ROS23", "RODAS4P2")}
        n = len(robots)
        lines.append(f"| {label} | {n} | {1e3 * t_one / n:.3f} | {1e3 * t_batch / n:.3f} | {t_one / t_batch:.1f} | "
                     f"{methods} | {batched == alone} |")
        print(lines[-1], flush=True)
    text = "\n".join(lines) + "\n"
    print("\n" + text)
    (Path(__file__).resolve().parent / "results" / "auto_batch.md").write_text(text, encoding="utf-8")


if __name__ == "__main__":
    main()
