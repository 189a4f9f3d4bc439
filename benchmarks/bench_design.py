"""Design optimisation: the paper's Case I (physics.md §9) with PSO, compiled vs reference engine.

Case I on paper_2dof: 10 particles, inertia 1, c1 = c2 = 0.4, seed 0, ``--iterations`` (default 50,
i.e. 510 designs, each with e1, e2 and a 0.2 s step response for e3, RK45 rtol 1e-7, 401 samples).
The compiled engine runs the full optimisation in both representations; the reference engine
runs the same swarm for ``--reference-iterations`` (default 5: its first 60 designs, identical to
the compiled run's first 60). Reported: wall time, designs, the optimum, and the reference /
compiled ratio on the identical shortened run plus the per-design ratio. Target (issue 4): Case I
with the fast engine in ≤ 5 s (the paper: 101 s); issue 14's: 0.3 s. The pressure form runs again on
a pool of 2 worker processes (one batch per worker per generation), which must follow the same swarm.

Then the two worked real-robot studies of ``hydropin design-study`` (issue 13): each study's NSGA-II
run (``--study-budget``, default ``full``: 24 × 12 = 288 designs) with its wall time and design
evaluations per second, compiled engine, the kernel compiled outside the timing (a ``ci``-budget
warm-up run first). ``--studies-only`` skips Case I. Writes ``benchmarks/results/design_studies.md``.

Usage::

    python benchmarks/bench_design.py [--iterations 50] [--reference-iterations 5] [--study-budget full]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from _common import machine

import hydropin as hp
from hydropin.design import DesignProblem, planar_arm_space, pso


def run(engine: str, representation: str, iterations: int, executor=None, cache: bool = True):
    robot = hp.load_robot("paper_2dof")
    problem = DesignProblem(robot, planar_arm_space(robot), ("e1", "e2", "e3"), "I",
                            representation=representation, engine=engine, cache=cache)
    start = time.perf_counter()
    res = pso(problem, n_particles=10, iterations=iterations, seed=0, executor=executor)
    return time.perf_counter() - start, res


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--iterations", type=int, default=50)
    ap.add_argument("--reference-iterations", type=int, default=5)
    ap.add_argument("--study-budget", default="full", choices=("full", "ci"))
    ap.add_argument("--studies-only", action="store_true")
    args = ap.parse_args()
    if not args.studies_only:
        case_one(args)
    studies(args.study_budget)


def studies(budget: str) -> None:
    """Both design studies: wall time and design evaluations per second of one NSGA-II run each."""
    import tempfile
    from pathlib import Path

    from hydropin.apps.studies import STUDIES, run_study

    lines = [f"Machine: {machine()}", "", f"`python benchmarks/bench_design.py --studies-only --study-budget {budget}`",
             "", "| study | NSGA-II | designs | wall [s] | design evaluations per second | front | hypervolume |",
             "|---|---|---:|---:|---:|---:|---:|"]
    with tempfile.TemporaryDirectory() as tmp:
        for name, study in STUDIES.items():
            run_study(name, Path(tmp) / "warm", budget="ci", replay=False, plots=False, quiet=True)   # compile
            rep = run_study(name, Path(tmp) / name, budget=budget, replay=False, plots=False, quiet=True)
            plan = study.budgets[budget]
            lines.append(f"| {name} | {plan.pop_size} × {plan.n_gen} | {rep.result.n_evaluations} | "
                         f"{rep.wall_time:.1f} | {rep.evaluations_per_second:.2f} | {len(rep.result.front)} | "
                         f"{rep.hypervolume[-1]:.4g} |")
    text = "\n".join(lines) + "\n"
    print(text)
    out = Path(__file__).resolve().parent / "results" / "design_studies.md"
    out.write_text(text, encoding="utf-8")


def case_one(args) -> None:
    # warm-up: compile/load the kernels and import scipy outside the timings
    for rep in ("pressure", "casimir"):
        run("compiled", rep, 0)
    run("reference", "pressure", 0)

    from hydropin.design.pool import worker_pool

    rows = []
    full = {}
    for rep in ("pressure", "casimir"):
        wall, res = run("compiled", rep, args.iterations)
        full[rep] = res
        rows.append(("compiled", rep, args.iterations, res.n_evaluations, wall, res))
    # The same swarm on both cores: each generation's 10 designs as two batches of 5, one per worker
    # (the workers keep the problem between generations); the pool is started outside the timing.
    # Without the problem's cache every one of the 510 requests is simulated (the swarm revisits designs):
    # the throughput of the evaluations themselves, here and on the workers.
    wall, res = run("compiled", "pressure", args.iterations, cache=False)
    rows.append(("compiled, no cache", "pressure", args.iterations, res.n_evaluations, wall, res))
    same_on_workers = np.array_equal(res.x, full["pressure"].x)
    with worker_pool(2) as pool:
        run("compiled", "pressure", 1, pool)
        for cache in (True, False):
            wall, res = run("compiled", "pressure", args.iterations, pool, cache=cache)
            rows.append((f"compiled, 2 workers{'' if cache else ', no cache'}", "pressure", args.iterations,
                         res.n_evaluations, wall, res))
            same_on_workers &= np.array_equal(res.x, full["pressure"].x) and res.score == full["pressure"].score
    short = {}
    for engine in ("compiled", "reference"):
        wall, res = run(engine, "pressure", args.reference_iterations, cache=False)   # the engines, every request
        short[engine] = (wall, res)
        rows.append((engine, "pressure", args.reference_iterations, res.n_evaluations, wall, res))

    print(f"Machine: {machine()}")
    print()
    lines = ["| engine | form | iterations | evaluations | simulated | wall [s] | per evaluation [ms] | "
             "optimum (a1, a2, b1, b2) [m] | F |", "|---|---|---|---:|---:|---:|---:|---|---|"]
    for engine, rep, it, n, wall, res in rows:
        x = ", ".join(f"{v:.4f}" for v in res.x)
        lines.append(f"| {engine} | {rep} | {it} | {n} | {n - res.n_cached} | {wall:.2f} | {1e3 * wall / n:.2f} | "
                     f"({x}) | {res.score:.5f} |")
    print("\n".join(lines))
    (wc, rc), (wr, rr) = short["compiled"], short["reference"]
    same = np.array_equal(rc.x, rr.x)
    print()
    same_forms = np.allclose(full["pressure"].x, full["casimir"].x, atol=1e-9)
    verdict = (f"Case I, fast engine, {args.iterations} iterations: pressure {rows[0][4]:.2f} s, "
               f"casimir {rows[1][4]:.2f} s; without the cache {rows[2][4]:.2f} s here, {rows[4][4]:.2f} s on 2 "
               f"workers (with it {rows[3][4]:.2f} s); issue 14's target 0.3 s, the paper 101 s. Same optimum in "
               f"both forms: {same_forms}; the same optimum without the cache and on the workers: {same_on_workers}.")
    print(verdict)
    from pathlib import Path

    out = Path(__file__).resolve().parent / "results" / "case_one.md"
    out.write_text("\n".join([f"Machine: {machine()}", "", "`python benchmarks/bench_design.py`", "", *lines, "",
                              verdict, ""]), encoding="utf-8")
    print(f"Reference / compiled on the identical {args.reference_iterations}-iteration run: {wr / wc:.1f}x "
          f"({wr:.2f} s vs {wc:.2f} s; same best design: {same}). "
          f"Extrapolated reference Case I ({rows[0][3]} designs): {wr / rr.n_evaluations * rows[0][3]:.0f} s.")


if __name__ == "__main__":
    main()
