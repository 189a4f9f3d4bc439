"""The set-up of a design batch alone: 1000 points-only designs of paper_2dof, CPU time.

``simulate_batch`` of ``bench_batch.designs(N)`` (the paper's design vector drawn in its bounds) with
compiled RK45 at rtol 1e-6 over a 1 ms run, so the design set-up (variants, rest states, packed rows)
and the validity checks dominate the call; CPU time of the whole call, minimum and median over the
trials, after a 4-design warm-up. Only the public API is used, so the same command runs on an older
checkout (``PYTHONPATH=<checkout> python <checkout>/benchmarks/bench_batch_setup.py``) and the two
compare releases on one machine.

Usage::

    python benchmarks/bench_batch_setup.py [--designs 1000] [--trials 7]
"""

from __future__ import annotations

import argparse
import statistics
import time

from _common import machine, sine_input
from bench_batch import designs

import hydropin as hp


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--designs", type=int, default=1000)
    ap.add_argument("--trials", type=int, default=7)
    args = ap.parse_args()
    robot = hp.load_robot("paper_2dof")
    inputs = sine_input(300.0)
    ds = designs(args.designs)
    kw = dict(duration=1e-3, inputs=inputs, representation="pressure", on_failure="nan", method="RK45", rtol=1e-6,
              engine="compiled")
    hp.simulate_batch(robot, ds[:4], **kw)
    cpu = []
    for _ in range(args.trials):
        start = time.process_time()
        res = hp.simulate_batch(robot, ds, **kw)
        cpu.append(time.process_time() - start)
        assert int(res.ok.sum()) == len(ds), "every design must set up and run"
    print(f"Machine: {machine()}\n{hp.__file__}: {len(ds)} designs, set-up + 1 ms run, CPU min "
          f"{min(cpu):.3f} s, median {statistics.median(cpu):.3f} s")


if __name__ == "__main__":
    main()
