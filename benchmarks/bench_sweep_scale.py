"""Sweep scale-out: the process pool against dask's LocalCluster on the same cores, and the peak
memory of large sweeps.

The sweep: paper_2dof, the paper's design space (a1, a2, b1, b2; :func:`planar_arm_space`),
objectives e1, e2, e3 with Case I weights and the default step response of ``hydropin sweep``
(a 1 mm valve step, 0.2 s, compiled RK45 at rtol 1e-7), Latin-hypercube samples, rows stored in
SQLite as they arrive (:func:`hydropin.design.sweep.run_sweep`).

1. Throughput: the same ``--n-throughput`` designs on ``worker_pool(W)`` and on
   ``dask_executor(n_workers=W)`` (W single-threaded workers each, both started and warmed up
   before timing), alternating, ``--repeats`` times; medians of designs/s and their ratio. Each
   path with ``run_sweep``'s default task size for it (what ``hydropin sweep`` does), and dask
   also with the pool's.
2. Memory: sweeps of ``--sizes`` designs on the dask LocalCluster; the resident memory of the whole
   process tree (this process, which runs the scheduler and the SQLite writer, plus every worker)
   is sampled every ``--interval`` s with psutil: the peak of the summed RSS (counts shared pages
   once per process, so an upper bound) and of the summed PSS (shared pages split between the
   processes). A size whose estimated time (from the measured throughput) exceeds ``--budget``
   seconds is skipped, and the table says so.

Usage::

    python benchmarks/bench_sweep_scale.py [--workers 2] [--n-throughput 2000] [--repeats 3]
        [--sizes 1000,10000,100000] [--budget 660] [--out benchmarks/results/sweep_scale.md]
"""

from __future__ import annotations

import argparse
import os
import statistics
import tempfile
import threading
import time
from pathlib import Path

from _common import machine

import hydropin as hp
from hydropin.design import DesignProblem, SweepPlan, planar_arm_space, sweep
from hydropin.design.pool import dask_executor, worker_pool
from hydropin.design.store import SweepDatabase
from hydropin.design.sweep import run_sweep
from hydropin.engines import resolve_engine


class TreeMemory:
    """Peak summed RSS and PSS [bytes] of this process and all its descendants, sampled in a thread."""

    def __init__(self, interval: float):
        import psutil

        self.psutil = psutil
        self.interval = interval
        self.me = psutil.Process()
        self.peak_rss = self.peak_pss = self.peak_parent = 0
        self.n_procs = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def sample(self) -> tuple[int, int, int]:
        rss = pss = 0
        procs = [self.me] + self.me.children(recursive=True)
        for p in procs:
            try:
                m = p.memory_full_info()
            except (self.psutil.NoSuchProcess, self.psutil.AccessDenied):
                continue
            rss += m.rss
            pss += getattr(m, "pss", m.rss)
        self.n_procs = max(self.n_procs, len(procs))
        return rss, pss, self.me.memory_info().rss

    def _run(self) -> None:
        while not self._stop.is_set():
            rss, pss, parent = self.sample()
            self.peak_rss, self.peak_pss = max(self.peak_rss, rss), max(self.peak_pss, pss)
            self.peak_parent = max(self.peak_parent, parent)
            self._stop.wait(self.interval)

    def __enter__(self) -> "TreeMemory":
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._thread.join()


def one_sweep(problem, n: int, seed: int, executor, folder: Path, chunk=None) -> tuple[float, int, int]:
    """Designs/s of one fresh sweep of ``n`` designs on ``executor``, the rows stored, the file size [bytes]."""
    db = folder / f"sweep-{time.monotonic_ns()}.sqlite"
    s = run_sweep(problem, SweepPlan("lhs", n=n, seed=seed), db, executor=executor, progress=False, chunk=chunk)
    with SweepDatabase(db) as d:
        rows = d.count()
    size = db.stat().st_size
    db.unlink()
    for extra in ("-wal", "-shm"):
        Path(str(db) + extra).unlink(missing_ok=True)
    return n / s.wall_time, rows, size


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--n-throughput", type=int, default=2000)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--sizes", default="1000,10000,100000")
    ap.add_argument("--budget", type=float, default=660.0, help="seconds one memory run may take (estimated)")
    ap.add_argument("--interval", type=float, default=1.0, help="seconds between memory samples")
    ap.add_argument("--out", help="also write the tables to this markdown file")
    args = ap.parse_args()
    W = args.workers
    robot = hp.load_robot("paper_2dof")
    engine = resolve_engine("auto")
    problem = DesignProblem(robot, planar_arm_space(robot), weights="I", engine=engine)
    _ = problem.nominal_values
    lines = [f"machine: {machine()}", "",
             f"paper_2dof, e1/e2/e3 Case I, default step response (0.2 s, RK45 rtol 1e-7), {engine} engine, "
             f"LHS; {W} single-threaded workers on each path.", ""]
    with tempfile.TemporaryDirectory(prefix="hp-sweep-scale-") as tmp:
        folder = Path(tmp)
        pool = worker_pool(W)
        try:
            with dask_executor(n_workers=W, temporary_directory=str(folder / "dask")) as dask_ex:
                for ex in (pool, dask_ex):  # warm-up: every worker imports hydropin and loads the kernel
                    one_sweep(problem, 8 * W, 99, ex, folder)
                n_t = args.n_throughput
                paths = {  # name: (executor, chunk); None = run_sweep's default for that executor
                    "process pool": (pool, None),
                    "dask LocalCluster": (dask_ex, None),
                    f"dask LocalCluster, pool's chunk ({sweep.CHUNK})": (dask_ex, sweep.CHUNK)}
                rates = {k: [] for k in paths}
                for r in range(args.repeats):
                    for name, (ex, chunk) in paths.items():
                        rate, rows, _ = one_sweep(problem, n_t, r, ex, folder, chunk)
                        assert rows == n_t
                        rates[name].append(rate)
                        print(f"  {name} repeat {r}: {rate:.1f} designs/s", flush=True)
                med = {k: statistics.median(v) for k, v in rates.items()}
                dflt = min(sweep.DASK_CHUNK, n_t // (4 * W))
                lines += [f"### Throughput: {n_t} designs, median of {args.repeats} alternating runs", "",
                          "| path | designs per task | designs/s (median) | / process pool | runs |",
                          "|---|---:|---:|---:|---|"]
                for k, v in rates.items():
                    per = paths[k][1] or (min(sweep.CHUNK, n_t // (4 * W)) if paths[k][0] is pool else dflt)
                    lines.append(f"| {k} | {per} | {med[k]:.1f} | {med[k] / med['process pool']:.3f} | "
                                 f"{', '.join(f'{x:.1f}' for x in v)} |")
                lines.append("")
                pool.shutdown()
                pool = None
                lines += ["### Memory of the dask path (whole process tree: sweep process with the scheduler "
                          f"and SQLite writer + {W} workers), sampled every {args.interval:g} s", "",
                          "| designs | wall [s] | designs/s | rows stored | db size [MB] | peak summed RSS [MB] "
                          "| peak summed PSS [MB] | peak RSS sweep process [MB] |",
                          "|---:|---:|---:|---:|---:|---:|---:|---:|"]
                for n in (int(s) for s in args.sizes.split(",")):
                    estimate = n / med["dask LocalCluster"]
                    if estimate > args.budget:
                        lines.append(f"| {n} | skipped: estimated {estimate:.0f} s > budget {args.budget:g} s "
                                     "| | | | | | |")
                        continue
                    t0 = time.perf_counter()
                    with TreeMemory(args.interval) as mem:
                        rate, rows, size = one_sweep(problem, n, 1000 + n, dask_ex, folder)
                    wall = time.perf_counter() - t0
                    lines.append(f"| {n} | {wall:.1f} | {rate:.1f} | {rows} | {size / 1e6:.1f} | "
                                 f"{mem.peak_rss / 1e6:.0f} | {mem.peak_pss / 1e6:.0f} | {mem.peak_parent / 1e6:.0f} |")
                    print(lines[-1], flush=True)
        finally:
            if pool is not None:
                pool.shutdown()
    text = "\n".join(lines)
    print(text)
    if args.out:
        Path(args.out).write_text(text + "\n", encoding="utf-8")


if __name__ == "__main__":
    main()
