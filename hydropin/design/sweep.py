"""The sweep run loop: every design of a plan scored on an executor, each row stored as it arrives.

plan (:mod:`hydropin.design.plan`: ``X (N, dim)`` from the seed) -> :func:`run_sweep` (chunks of
designs scored by :meth:`DesignProblem._evaluate_serial` in this process or on an executor) ->
the store (:mod:`hydropin.design.store`: one SQLite row per design, committed in small groups)
-> :mod:`hydropin.design.results` (rows, DataFrame, CSV / Parquet).

* **resumable** -- ``resume=True`` on the same file computes only the indices that are missing;
  after Ctrl-C, SIGTERM or a worker failure every finished row is committed before the error
  propagates (after SIGKILL, every row of a committed group is there);
* **guarded** -- one run per file (an exclusive lock), and a file of another sweep is refused
  (see :mod:`hydropin.design.store`).

Executors: anything with ``submit`` returning a ``concurrent.futures.Future`` --
``ProcessPoolExecutor`` (the default, ``workers`` processes whose workers die with this one),
dask's ``client.get_executor()`` (:func:`~hydropin.design.pool.dask_executor` starts a
LocalCluster or connects to a scheduler address), or ``None`` / ``workers=0`` for in-process
evaluation.

The sweep's other parts stay importable from here: :class:`SweepPlan`, :func:`sample`,
:class:`SweepDatabase`, :func:`open_sweep`, :func:`read_rows`, :func:`load_dataframe`,
:func:`export`, :func:`dask_executor` and :func:`sweep_from_file`.
"""

from __future__ import annotations

import itertools
import os
import time
from concurrent.futures import FIRST_COMPLETED, wait
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np

from hydropin.design.plan import MAX_DESIGNS, METHODS, SweepPlan, sample
from hydropin.design.pool import dask_executor, executor_width, share, stop_pool, terminate_on_sigterm, worker_pool
from hydropin.design.problem import DesignProblem
from hydropin.design.results import export, load_dataframe, read_rows
from hydropin.design.store import (
    FORMAT,
    STAT_COLUMNS,
    SweepDatabase,
    SweepLock,
    open_sweep,
    refuse_foreign,
    result_row,
)
from hydropin.design.sweep_file import sweep_from_file
from hydropin.errors import DesignError
from hydropin.progress import Progress

__all__ = ["FORMAT", "MAX_DESIGNS", "METHODS", "STAT_COLUMNS", "SweepDatabase", "SweepPlan", "SweepSummary",
           "dask_executor", "default_workers", "export", "load_dataframe", "open_sweep", "read_rows", "run_sweep",
           "sample", "sweep_from_file"]


#: Seconds between two looks at how many workers the executor has (see :func:`run_sweep`).
WIDTH_RECHECK = 5.0
#: Most designs per task by default (and about 4 tasks per worker): a process pool's task costs
#: little, a dask task more (serialisation and scheduler round trips, in this process for a
#: LocalCluster), so dask tasks are larger (the throughputs: benchmarks/results/sweep_scale.md).
CHUNK = 32
DASK_CHUNK = 128
#: Tasks in flight per worker: one running, the others queued so no worker waits for the next
#: submission (see :func:`run_sweep`).
IN_FLIGHT = 2


def _sweep_task(problem: DesignProblem, indices: Sequence[int], X: np.ndarray) -> list[tuple]:
    """Worker entry point: score a chunk of designs, return database rows."""
    results = problem._evaluate_serial(np.atleast_2d(X))
    return [result_row(i, r, problem) for i, r in zip(indices, results)]


@dataclass
class SweepSummary:
    """What a :func:`run_sweep` call did."""

    path: Path
    n_total: int
    n_done_before: int
    n_computed: int
    n_ok: int
    wall_time: float
    sweep_id: str

    def __str__(self) -> str:
        return (f"sweep {self.sweep_id}: {self.n_done_before + self.n_computed}/{self.n_total} designs in "
                f"{self.path} ({self.n_computed} computed now, {self.n_ok} feasible of them, {self.wall_time:.1f} s)")


def default_workers() -> int:
    """Processes of the default pool: one per CPU."""
    return max(1, os.cpu_count() or 1)


def run_sweep(problem: DesignProblem, plan: SweepPlan, db_path: str | Path, *, executor=None,
              workers: int | None = None, resume: bool = False, chunk: int | None = None,
              progress: bool | None = None, commit_interval: float = 0.5) -> SweepSummary:
    """Score every design of ``plan`` and store the rows in ``db_path`` (see module docstring).

    Parameters
    ----------
    problem : DesignProblem
    plan : SweepPlan
    db_path : path
    executor : Executor-like with ``submit``, optional
        Used as given (not shut down). Default: a ``ProcessPoolExecutor(workers)``.
    workers : int, optional
        Processes of the default pool (default: CPU count); 0 or 1 evaluates in this process.
    resume : bool
        Continue a sweep already in ``db_path``.
    chunk : int, optional
        Designs per task (default: about 4 tasks per worker, at most :data:`CHUNK` designs, or
        :data:`DASK_CHUNK` on a dask executor).
    progress : bool, optional
        A progress bar on stderr (:class:`hydropin.progress.Progress`; default: when stderr is a
        terminal).
    commit_interval : float [s]
        Results are committed at least this often (and at the end, and on interruption).
    """
    start = time.perf_counter()
    refuse_foreign(db_path)     # before the nominal run: a foreign --db is refused first, and read only
    _ = problem.nominal_values  # once, here, before shipping the problem to workers
    lock = SweepLock(Path(db_path))  # one process per database: a concurrent resume is refused here
    try:
        with terminate_on_sigterm():
            return _run_locked(problem, plan, db_path, executor, workers, resume, chunk, progress,
                               commit_interval, start)
    finally:
        lock.release()


def _run_locked(problem, plan, db_path, executor, workers, resume, chunk, progress, commit_interval, start):
    db, X, done = open_sweep(db_path, problem, plan, resume=resume)
    sweep_id = db.meta()["sweep_id"]
    todo = [i for i in range(len(X)) if i not in done]
    n_before = len(done)
    own_pool = None
    serial = executor is None and (workers is not None and workers <= 1)
    if executor is None and not serial and todo:
        own_pool = executor = worker_pool(workers or default_workers())
    n_workers = (executor_width(executor) if executor is not None else None) or workers or default_workers()
    if chunk is None:
        cap = DASK_CHUNK if hasattr(executor, "_client") else CHUNK
        chunk = max(1, min(cap, len(todo) // (4 * max(1, n_workers)) or 1))
    chunks = [todo[k:k + chunk] for k in range(0, len(todo), chunk)]
    bar = Progress("sweep", len(X), progress, initial=n_before, unit="design")
    pending_rows: list[tuple] = []
    n_ok = 0
    last_commit = time.perf_counter()

    def flush(force: bool = False) -> None:
        nonlocal last_commit, pending_rows
        if pending_rows and (force or time.perf_counter() - last_commit >= commit_interval):
            db.insert(pending_rows)
            pending_rows = []
            last_commit = time.perf_counter()

    def take(rows: list[tuple]) -> None:
        nonlocal n_ok
        pending_rows.extend(rows)
        n_ok += sum(1 for r in rows if r[1 + problem.space.dim] == "ok")
        bar.advance(len(rows))
        flush()

    try:
        if serial:
            for c in chunks:
                take(_sweep_task(problem, c, X[c]))
        elif chunks:
            # At most 2 tasks per worker in flight: memory stays bounded whatever the sweep's size (only
            # these tasks' designs and rows are held, every result is stored and dropped as it arrives),
            # and each worker has its next task queued. The width is asked again every WIDTH_RECHECK
            # seconds: a dask cluster may grow (or shrink) during the run.
            it = iter(chunks)
            shared = share(executor, problem)  # on dask: sent to the workers once, not with every task
            running: set = set()
            window, checked = IN_FLIGHT * max(1, n_workers), time.perf_counter()
            while True:
                for c in itertools.islice(it, max(0, window - len(running))):
                    running.add(executor.submit(_sweep_task, shared, c, X[c]))
                if not running:
                    break
                finished, running = wait(running, return_when=FIRST_COMPLETED)
                for fut in finished:
                    take(fut.result())
                finished = fut = None  # drop the futures: dask releases a result once nobody holds its future
                if time.perf_counter() - checked > WIDTH_RECHECK:
                    window = IN_FLIGHT * max(1, executor_width(executor) or n_workers)
                    checked = time.perf_counter()
        flush(force=True)
    except BaseException:
        # Ctrl-C or a worker failure: keep every finished row, then re-raise.
        try:
            flush(force=True)
        finally:
            bar.close()
            if own_pool is not None:
                stop_pool(own_pool)  # the workers end now, not after their current chunk
            db.close()
        raise
    bar.close()
    if own_pool is not None:
        own_pool.shutdown()
    total = db.count()
    db.close()
    if total != len(X):
        raise DesignError(f"sweep {sweep_id}: {total} rows in {db_path} after the run, expected {len(X)}.")
    return SweepSummary(Path(db_path), len(X), n_before, len(todo), n_ok, time.perf_counter() - start, sweep_id)
