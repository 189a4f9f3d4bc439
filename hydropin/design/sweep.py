"""Design sweeps: grid / random / Latin-hypercube samples, scored in parallel, stored in SQLite.

Data flow: a :class:`SweepPlan` (method, n, seed) draws the full sample matrix ``X (N, dim)`` up
front from its seed, so the set of designs, and every row's values, are the same whatever
executor runs them (serial, a process pool, dask). :func:`run_sweep` writes each scored design
to an embedded SQLite database as soon as it arrives (WAL journal, committed in small groups),
keyed by its sample index:

* **resumable** — rerunning the same sweep on the same file (``resume=True``) computes only the
  indices that are missing; a row is either committed or absent, so after Ctrl-C or SIGKILL
  nothing is lost and nothing is duplicated (the index is the primary key);
* **guarded** — the file records a hash of the sweep (robot, base design, space, plan,
  objective names, weights, step-response settings, representation, engine — a user objective is
  identified by its name only, so rename it when its code changes); a database of another
  sweep, a foreign SQLite file, or an existing sweep without ``resume`` raises
  :class:`~hydropin.errors.DesignError` — never a silent overwrite.

Executors: anything with ``submit`` returning a ``concurrent.futures.Future`` —
``ProcessPoolExecutor`` (the default, ``workers`` processes), dask's ``client.get_executor()``
(:func:`dask_executor` starts a LocalCluster or connects to a scheduler address), or ``None`` /
``workers=0`` for in-process evaluation.
"""

from __future__ import annotations

import datetime as _dt
import hashlib
import itertools
import json
import math
import os
import sqlite3
import sys
import time
from contextlib import contextmanager, suppress
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterator, Sequence

import numpy as np

from hydropin.design.pool import stop_pool, terminate_on_sigterm, worker_pool
from hydropin.design.problem import DesignProblem, DesignResult
from hydropin.design.space import DesignSpace
from hydropin.errors import DesignError

FORMAT = "hydropin-sweep/1"
#: Most designs one sweep may hold (grid points multiplied out, or n): the sample matrix and the
#: database stay in the hundreds of megabytes.
MAX_DESIGNS = 1_000_000
METHODS = ("grid", "random", "lhs")
STAT_COLUMNS = ("rhs_count", "steps", "sim_wall_time")


# --------------------------------------------------------------------------- sampling
@dataclass(frozen=True)
class SweepPlan:
    """Which designs a sweep visits.

    Parameters
    ----------
    method : {"grid", "random", "lhs"}
    n : int
        Number of samples (random, lhs). For a grid, ``points`` per variable instead.
    seed : int
        Seeds random and lhs sampling.
    points : int or sequence of int
        Grid points per variable (all the same, or one per variable).
    """

    method: str = "lhs"
    n: int = 100
    seed: int = 0
    points: Any = 5

    def __post_init__(self) -> None:
        if not isinstance(self.method, str) or self.method not in METHODS:
            raise DesignError(f"unknown sampling method {self.method!r}; choose one of {list(METHODS)}.")
        if isinstance(self.n, bool) or not isinstance(self.n, (int, np.integer)) or self.n < 1:
            raise DesignError(f"sweep `n` must be a positive whole number, got {self.n!r}.")
        if self.method != "grid" and self.n > MAX_DESIGNS:
            raise DesignError(f"sweep `n` = {self.n} designs is above the limit of {MAX_DESIGNS}; "
                              "split the sweep or sample fewer designs.")
        if isinstance(self.seed, bool) or not isinstance(self.seed, (int, np.integer)) or not 0 <= self.seed < 2 ** 63:
            raise DesignError(f"sweep `seed` must be a whole number in [0, 2^63), got {self.seed!r}.")
        pts = self.points if isinstance(self.points, (list, tuple)) else [self.points]
        if not pts or not all(isinstance(p, (int, np.integer)) and not isinstance(p, bool) and p >= 1 for p in pts):
            raise DesignError(f"grid `points` must be a positive whole number or a list of them, got {self.points!r}.")
        if self.method == "grid":
            total = math.prod(int(p) for p in pts)
            if total > MAX_DESIGNS:  # the dimension is unknown here: a scalar is checked again in sample()
                raise DesignError(f"grid `points` {self.points!r} make {total:.4g} designs, above the limit of "
                                  f"{MAX_DESIGNS}; use fewer points per variable, or method = \"lhs\".")

    def to_dict(self) -> dict:
        pts = list(self.points) if isinstance(self.points, (list, tuple)) else self.points
        return {"method": self.method, "n": int(self.n), "seed": int(self.seed), "points": pts}

    def samples(self, space: DesignSpace) -> np.ndarray:
        """The sample matrix ``(N, dim)``, a pure function of the plan and the space."""
        return sample(space, self.method, n=self.n, seed=self.seed, points=self.points)


def sample(space: DesignSpace, method: str = "lhs", *, n: int = 100, seed: int = 0, points=5) -> np.ndarray:
    """Samples of a design space, shape ``(N, dim)``.

    ``grid``: the Cartesian product of ``points`` evenly spaced values per variable (bounds
    included), first variable slowest. ``random``: uniform. ``lhs``: Latin hypercube — each
    variable's range cut into ``n`` equal strata, one sample per stratum at a uniform position,
    strata paired by independent random permutations.
    """
    lo, hi = space.lower, space.upper
    if method == "grid":
        pts = [points] * space.dim if np.isscalar(points) else list(points)
        if len(pts) != space.dim or any(isinstance(p, bool) or int(p) < 1 for p in pts):
            raise DesignError(f"grid `points` must be a positive integer or {space.dim} of them for {space.names}, got {points!r}.")
        total = math.prod(int(p) for p in pts)
        if total > MAX_DESIGNS:
            raise DesignError(
                f"a grid of {' x '.join(str(int(p)) for p in pts)} points over {space.names} makes {total:.4g} designs, "
                f"above the limit of {MAX_DESIGNS}; use fewer points per variable, or method = \"lhs\" with n <= {MAX_DESIGNS}."
            )
        axes = [np.linspace(l, h, int(p)) if int(p) > 1 else np.array([0.5 * (l + h)]) for l, h, p in zip(lo, hi, pts)]
        return np.array(list(itertools.product(*axes)), dtype=float).reshape(-1, space.dim)
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or not 1 <= n <= MAX_DESIGNS:
        raise DesignError(f"sweep `n` must be a whole number in [1, {MAX_DESIGNS}], got {n!r}.")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise DesignError(f"sweep `seed` must be a whole number >= 0, got {seed!r}.")
    rng = np.random.default_rng(seed)
    if method == "random":
        return lo + rng.random((n, space.dim)) * (hi - lo)
    if method == "lhs":
        u = (np.stack([rng.permutation(n) for _ in range(space.dim)], axis=1) + rng.random((n, space.dim))) / n
        return lo + u * (hi - lo)
    raise DesignError(f"unknown sampling method {method!r}; choose one of {list(METHODS)}.")


# --------------------------------------------------------------------------- database
def _sweep_identity(problem: DesignProblem, plan: SweepPlan) -> tuple[str, dict]:
    spec = {"format": FORMAT, "problem": problem.describe(), "plan": plan.to_dict(),
            "representation": problem.representation, "engine": problem.engine}
    text = json.dumps(spec, sort_keys=True, default=float)
    return hashlib.sha256(text.encode()).hexdigest()[:20], spec


def _columns(problem: DesignProblem) -> list[tuple[str, str]]:
    cols = [("idx", "INTEGER PRIMARY KEY")]
    cols += [(n, "REAL") for n in problem.space.names]
    cols += [("status", "TEXT"), ("reason", "TEXT"), ("score", "REAL")]
    cols += [(n, "REAL") for n in problem.names] + [(f"{n}_norm", "REAL") for n in problem.names]
    cols += [("rhs_count", "INTEGER"), ("steps", "INTEGER"), ("sim_wall_time", "REAL"), ("wall_time", "REAL")]
    names = [c for c, _ in cols]
    dup = sorted({c for c in names if names.count(c) > 1})
    if dup:
        raise DesignError(f"sweep column names clash: {dup}; rename the design variables or objectives.")
    return cols


def _row(idx: int, res: DesignResult, problem: DesignProblem) -> tuple:
    ok = res.feasible
    vals = [float(v) for v in res.x]
    vals += [res.status, res.reason, float(res.score) if ok else None]
    vals += [float(res.values[n]) if ok else None for n in problem.names]
    vals += [float(res.normalized[n]) if ok else None for n in problem.names]
    vals += [res.stats.get("rhs_count"), res.stats.get("steps"), res.stats.get("sim_wall_time"), float(res.wall_time)]
    return (int(idx), *vals)


def _sqlite_fix(exc: BaseException) -> str:
    """What to do about a sqlite3 / OS error on the sweep file (the cause decides the advice)."""
    text = str(exc).lower()
    if isinstance(exc, sqlite3.IntegrityError):
        return ("another process wrote the same designs into it at the same time; let one sweep finish, then "
                "rerun with --resume")
    if "locked" in text or "busy" in text:
        return "another process holds it (a running sweep or an open viewer); wait for it to finish, or pass another --db"
    if "not a database" in text or "malformed" in text or "corrupt" in text:
        return ("the file is damaged; move it away (finished rows may be recovered with `sqlite3 FILE .recover`) "
                "and rerun, or pass another --db")
    if isinstance(exc, OSError) and getattr(exc, "errno", None) == 28 or "full" in text:
        return "the disk is full; free space and rerun with --resume"
    return "pass a --db path in a writable local folder (not a network or read-only file system)"


@contextmanager
def _sqlite_errors(path: Path, doing: str) -> Iterator[None]:
    """Turn sqlite3 / OS errors on the sweep file into a :class:`DesignError` naming the file."""
    try:
        yield
    except (sqlite3.Error, OSError) as exc:
        raise DesignError(
            f"sweep database {path}: cannot {doing} ({type(exc).__name__}: {exc}); fix: {_sqlite_fix(exc)}."
        ) from None


#: Descriptors of held sweep locks. A forked child (a pool worker) gets copies of them, and a flock
#: lives as long as any copy: every forked child closes its copies at once, so a lock ends with the
#: process that took it, never with a worker left over.
_held_locks: set[int] = set()


def _close_held_locks_in_child() -> None:
    for fd in list(_held_locks):
        with suppress(OSError):
            os.close(fd)
    _held_locks.clear()


if hasattr(os, "register_at_fork"):
    os.register_at_fork(after_in_child=_close_held_locks_in_child)


class _SweepLock:
    """An exclusive ``flock`` on the database file itself for the whole run (SQLite's own locks are
    POSIX record locks, independent of flock on Linux; the descriptor stays open until the
    connection is closed, so SQLite's locks are never dropped by closing it early). A raw
    descriptor, not a file object: nothing closes it behind our back in a forked child."""

    def __init__(self, path: Path):
        self.fd = None
        self.path = path
        try:
            import fcntl
        except ImportError:  # Windows: SQLite's own locking only
            return
        self.created = not path.exists()
        try:
            fd = os.open(path, os.O_RDWR | os.O_CREAT | getattr(os, "O_CLOEXEC", 0), 0o666)  # empty: a new sweep
        except OSError as exc:
            raise DesignError(f"sweep database {path}: cannot open it ({exc.strerror or exc}); "
                              f"fix: {_sqlite_fix(exc)}.") from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            os.close(fd)
            raise DesignError(
                f"sweep database {path} is in use by another running hydropin sweep; wait for it to finish "
                "(then --resume completes what is missing), or pass another --db."
            ) from None
        self.fd = fd
        _held_locks.add(fd)

    def release(self) -> None:
        if self.fd is not None:
            try:
                if self.created and os.fstat(self.fd).st_size == 0:
                    self.path.unlink()  # the run failed before writing anything: leave no empty file
            except OSError:
                pass
            _held_locks.discard(self.fd)
            os.close(self.fd)
            self.fd = None


class SweepDatabase:
    """An SQLite file holding one sweep: a ``meta`` table and a ``results`` table (one row per design)."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self.con = None
        with _sqlite_errors(self.path, "open it"):
            self.con = sqlite3.connect(str(self.path), timeout=30.0)
            try:
                self.con.execute("PRAGMA journal_mode=WAL")
                self.con.execute("PRAGMA synchronous=NORMAL")
            except BaseException:
                self.con.close()
                raise

    def close(self) -> None:
        if self.con is not None:
            self.con.close()

    def __enter__(self) -> "SweepDatabase":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def tables(self) -> set[str]:
        with _sqlite_errors(self.path, "read it"):
            return {r[0] for r in self.con.execute("SELECT name FROM sqlite_master WHERE type='table'")}

    def meta(self) -> dict[str, str]:
        if "meta" not in self.tables():
            return {}
        with _sqlite_errors(self.path, "read its meta table"):
            return dict(self.con.execute("SELECT key, value FROM meta").fetchall())

    def create(self, sweep_id: str, spec: dict, columns: list[tuple[str, str]], n_total: int) -> None:
        with _sqlite_errors(self.path, "create the sweep tables"), self.con:
            self.con.execute("CREATE TABLE meta (key TEXT PRIMARY KEY, value TEXT NOT NULL)")
            cols = ", ".join(f'"{c}" {t}' for c, t in columns)
            self.con.execute(f"CREATE TABLE results ({cols})")
            now = _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")
            self.con.executemany("INSERT INTO meta VALUES (?, ?)", [
                ("format", FORMAT), ("sweep_id", sweep_id), ("spec", json.dumps(spec, default=float)),
                ("n_total", str(n_total)), ("created", now), ("columns", json.dumps([c for c, _ in columns]))])

    def done(self) -> set[int]:
        with _sqlite_errors(self.path, "read its results table"):
            return {r[0] for r in self.con.execute("SELECT idx FROM results")}

    def insert(self, rows: Sequence[tuple]) -> None:
        if not rows:
            return
        marks = ", ".join("?" * len(rows[0]))
        with _sqlite_errors(self.path, f"store {len(rows)} result rows"), self.con:  # one transaction: all rows of the group or none
            self.con.executemany(f"INSERT INTO results VALUES ({marks})", rows)

    def count(self) -> int:
        with _sqlite_errors(self.path, "count its rows"):
            return int(self.con.execute("SELECT COUNT(*) FROM results").fetchone()[0])


def open_sweep(path: str | Path, problem: DesignProblem, plan: SweepPlan, *, resume: bool) -> tuple[SweepDatabase, np.ndarray, set[int]]:
    """Open or create the database of a sweep; returns (db, samples, indices already done).

    Raises
    ------
    DesignError
        The file belongs to another sweep or is not a sweep database, or it holds this sweep
        and ``resume`` is False.
    """
    path = Path(path)
    sweep_id, spec = _sweep_identity(problem, plan)
    X = plan.samples(problem.space)
    existed = path.exists() and path.stat().st_size > 0
    if existed:
        try:
            with open(path, "rb") as fh:
                head = fh.read(16)
        except OSError as exc:
            raise DesignError(f"sweep database {path} cannot be read: {exc}.") from None
        if head != b"SQLite format 3\x00":
            raise DesignError(f"{path} exists and is not an SQLite database; refusing to overwrite it. Choose another --db path.")
    db = SweepDatabase(path)
    try:
        meta = db.meta()
        if existed and (not meta or meta.get("format") != FORMAT or "results" not in db.tables()):
            raise DesignError(f"{path} is an SQLite file but not a hydropin sweep database; refusing to modify it. Choose another --db path.")
        if not meta:
            db.create(sweep_id, spec, _columns(problem), len(X))
            return db, X, set()
        if meta["sweep_id"] != sweep_id:
            old = json.loads(meta.get("spec", "{}"))
            diff = sorted(k for k in set(old.get("problem", {})) | set(spec["problem"])
                          if old.get("problem", {}).get(k) != spec["problem"].get(k))
            diff += [k for k in ("plan", "representation", "engine") if old.get(k) != spec.get(k)]
            raise DesignError(
                f"{path} holds a different sweep (id {meta['sweep_id']}, created {meta.get('created')}; this sweep is {sweep_id}; "
                f"differences in: {diff or 'settings'}). Use another --db file, or rerun with the original settings to resume."
            )
        done = db.done()
        if not resume:
            raise DesignError(
                f"{path} already holds this sweep ({len(done)} of {len(X)} designs done); pass --resume (resume=True) "
                "to compute the missing ones, or choose another --db file."
            )
        return db, X, done
    except BaseException:
        db.close()
        raise


# --------------------------------------------------------------------------- running
def _sweep_task(problem: DesignProblem, indices: Sequence[int], X: np.ndarray) -> list[tuple]:
    """Worker entry point: score a chunk of designs, return database rows."""
    results = problem._evaluate_serial(np.atleast_2d(X))
    return [_row(i, r, problem) for i, r in zip(indices, results)]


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
        return (f"sweep {self.sweep_id}: {self.n_done_before + self.n_computed}/{self.n_total} designs in {self.path} "
                f"({self.n_computed} computed now, {self.n_ok} feasible of them, {self.wall_time:.1f} s)")


def default_workers() -> int:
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
        Designs per task (default: about 4 tasks per worker, at most 32 designs).
    progress : bool, optional
        tqdm bar on stderr (default: when stderr is a terminal).
    commit_interval : float [s]
        Results are committed at least this often (and at the end, and on interruption).
    """
    start = time.perf_counter()
    _ = problem.nominal_values  # once, here, before shipping the problem to workers
    lock = _SweepLock(Path(db_path))  # one process per database: a concurrent resume is refused here
    try:
        with terminate_on_sigterm():
            return _run_locked(problem, plan, db_path, executor, workers, resume, chunk, progress,
                               commit_interval, start)
    finally:
        lock.release()


def _run_locked(problem, plan, db_path, executor, workers, resume, chunk, progress, commit_interval, start):
    from concurrent.futures import FIRST_COMPLETED, wait

    db, X, done = open_sweep(db_path, problem, plan, resume=resume)
    sweep_id = db.meta()["sweep_id"]
    todo = [i for i in range(len(X)) if i not in done]
    n_before = len(done)
    own_pool = None
    serial = executor is None and (workers is not None and workers <= 1)
    if executor is None and not serial and todo:
        own_pool = executor = worker_pool(workers or default_workers())
    n_workers = getattr(executor, "_max_workers", None) or workers or default_workers()
    if chunk is None:
        chunk = max(1, min(32, len(todo) // (4 * max(1, n_workers)) or 1))
    chunks = [todo[k:k + chunk] for k in range(0, len(todo), chunk)]
    bar = _bar(len(X), n_before, progress)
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
        bar.update(len(rows))
        flush()

    try:
        if serial:
            for c in chunks:
                take(_sweep_task(problem, c, X[c]))
        elif chunks:
            window = 2 * max(1, n_workers)
            it = iter(chunks)
            running = set()
            for c in itertools.islice(it, window):
                running.add(executor.submit(_sweep_task, problem, c, X[c]))
            while running:
                finished, running = wait(running, return_when=FIRST_COMPLETED)
                for fut in finished:
                    take(fut.result())
                for c in itertools.islice(it, len(finished)):
                    running.add(executor.submit(_sweep_task, problem, c, X[c]))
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


class _bar:
    def __init__(self, total: int, initial: int, enabled: bool | None):
        self.tq = None
        if enabled is None:
            enabled = sys.stderr.isatty()
        if enabled:
            try:
                from tqdm import tqdm

                self.tq = tqdm(total=total, initial=initial, desc="sweep", unit="design", file=sys.stderr)
            except ImportError:  # pragma: no cover
                self.tq = None

    def update(self, n: int) -> None:
        if self.tq is not None:
            self.tq.update(n)

    def close(self) -> None:
        if self.tq is not None:
            self.tq.close()


@contextmanager
def dask_executor(scheduler: str | None = None, *, n_workers: int = 2, temporary_directory: str | None = None,
                  connect_timeout: float = 8.0) -> Iterator[Any]:
    """A ``concurrent.futures``-style executor on dask.distributed.

    ``scheduler=None`` starts a ``LocalCluster`` (processes, one thread each, no dashboard) and
    stops it on exit; otherwise connects to ``tcp://host:port``, giving up after
    ``connect_timeout`` [s] with a :class:`DesignError`.
    """
    try:
        import dask
        from distributed import Client, LocalCluster
    except ImportError:
        raise DesignError("dask.distributed is not installed; `pip install 'hydropin[dask]'` (or use --workers).") from None
    cfg = {"temporary-directory": temporary_directory} if temporary_directory else {}
    with dask.config.set(cfg):
        if scheduler is None:
            cluster = LocalCluster(n_workers=n_workers, threads_per_worker=1, processes=True, dashboard_address=None)
            client = Client(cluster)
        else:
            cluster = None
            try:
                # distributed's default connect timeout is 30 s; a typo should fail fast
                client = Client(scheduler, timeout=connect_timeout)
            except (OSError, TimeoutError, ValueError) as exc:
                raise DesignError(
                    f"--scheduler {scheduler}: cannot connect to a dask scheduler within {connect_timeout:g} s "
                    f"({type(exc).__name__}: {exc}); fix: start one (`dask scheduler`) and pass its address "
                    "tcp://host:port, use --scheduler local, or use --workers N."
                ) from None
        try:
            yield client.get_executor(pure=False)
        finally:
            client.close()
            if cluster is not None:
                cluster.close()


# --------------------------------------------------------------------------- reading
def read_rows(db_path: str | Path) -> tuple[list[str], list[tuple]]:
    """Column names and all rows ordered by sample index (no pandas needed)."""
    path = Path(db_path)
    if not path.is_file():
        raise DesignError(f"sweep database {path} does not exist.")
    with _sqlite_errors(path, "open it for reading"):
        con = sqlite3.connect(str(path))
    try:
        tables = {r[0] for r in con.execute("SELECT name FROM sqlite_master WHERE type='table'")}
        if "results" not in tables:
            raise DesignError(f"{path} is not a hydropin sweep database (no `results` table).")
        cur = con.execute("SELECT * FROM results ORDER BY idx")
        cols = [d[0] for d in cur.description]
        return cols, cur.fetchall()
    finally:
        con.close()


def load_dataframe(db_path: str | Path):
    """The sweep as a pandas DataFrame indexed by sample index."""
    try:
        import pandas as pd
    except ImportError:
        raise DesignError("pandas is needed for DataFrames: `pip install pandas` (CSV export works without it).") from None
    cols, rows = read_rows(db_path)
    return pd.DataFrame.from_records(rows, columns=cols).set_index("idx")


def export(db_path: str | Path, out: str | Path) -> Path:
    """Write the sweep to ``.csv`` (standard library) or ``.parquet`` (needs pyarrow)."""
    import csv

    out = Path(out)
    if out.suffix == ".csv":
        cols, rows = read_rows(db_path)
        try:
            with open(out, "w", newline="") as fh:
                w = csv.writer(fh)
                w.writerow(cols)
                w.writerows(rows)
        except OSError as exc:
            raise DesignError(f"cannot export the sweep to {out} ({exc.strerror or exc}); fix: pass a writable path.") from None
        return out
    if out.suffix in (".parquet", ".pq"):
        import importlib.util

        if importlib.util.find_spec("pyarrow") is None:
            raise DesignError(
                f"cannot write {out}: Parquet export needs pyarrow, which is not installed. "
                "`pip install pyarrow`, or export to .csv instead."
            )
        df = load_dataframe(db_path)
        try:
            df.to_parquet(out)
        except OSError as exc:
            raise DesignError(f"cannot export the sweep to {out} ({exc}); fix: pass a writable path.") from None
        return out
    raise DesignError(f"unknown export format {out.suffix!r} for {out}; use .csv or .parquet.")


# --------------------------------------------------------------------------- sweep files
def sweep_from_file(path: str | Path, robot, *, engine: str | None = None, representation: str | None = None):
    """A (problem, plan) pair from a space TOML with optional ``[sweep]``, ``[objectives]`` and ``[step]`` tables::

        [sweep]
        method = "lhs"      # grid | random | lhs
        n = 200
        seed = 0
        points = 5          # grid: per variable, or a list
        [objectives]
        names = ["e1", "e2", "e3"]
        weights = { e1 = 0.4, e2 = 0.2, e3 = 0.4 }   # or case = "I"
        representation = "pressure"
        engine = "reference"
        [step]
        amplitude = 1e-3
        duration = 0.2
    """
    from hydropin.design.problem import StepResponse
    from hydropin.design.space import load_space

    space = load_space(path)
    extra = space.extra
    sw = dict(extra.get("sweep", {}))
    unknown = sorted(set(sw) - {"method", "n", "seed", "points"})
    if unknown:
        raise DesignError(f"{path}: unknown keys {unknown} in [sweep]; allowed: method, n, seed, points.")
    try:
        plan = SweepPlan(**sw)
    except DesignError as exc:
        raise DesignError(f"{path}: [sweep]: {exc}") from None
    ob = dict(extra.get("objectives", {}))
    allowed = {"names", "weights", "case", "representation", "engine", "normalize"}
    unknown = sorted(set(ob) - allowed)
    if unknown:
        raise DesignError(f"{path}: unknown keys {unknown} in [objectives]; allowed: {sorted(allowed)}.")
    for key, kinds, what in (("representation", str, "a representation name"), ("engine", str, "an engine name"),
                             ("normalize", bool, "true or false"), ("case", str, '"I" or "II"')):
        if key in ob and not isinstance(ob[key], kinds):
            raise DesignError(f"{path}: [objectives] `{key}` must be {what}, got {ob[key]!r}.")
    if "names" in ob and (not isinstance(ob["names"], list) or not all(isinstance(n, str) for n in ob["names"])):
        raise DesignError(f"{path}: [objectives] `names` must be a list of objective names, got {ob['names']!r}.")
    if "weights" in ob:
        w = ob["weights"]
        vals = list(w.values()) if isinstance(w, dict) else w if isinstance(w, list) else None
        if vals is None or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in vals):
            raise DesignError(f"{path}: [objectives] `weights` must be a table name = number or a list of numbers, got {w!r}.")
    st = dict(extra.get("step", {}))
    try:
        step = StepResponse(**st)
    except TypeError as exc:
        raise DesignError(f"{path}: bad [step] table ({exc}).") from None
    except DesignError as exc:
        raise DesignError(f"{path}: {exc}") from None
    weights = ob.get("case", ob.get("weights"))
    if (engine or ob.get("engine")) == "auto":
        from hydropin.engines import resolve_engine as pick_engine

        engine = pick_engine("auto")
    problem = DesignProblem(robot, space, ob.get("names", ("e1", "e2", "e3")), weights,
                            normalize=bool(ob.get("normalize", True)),
                            representation=representation or ob.get("representation", "pressure"),
                            engine=engine or ob.get("engine", "reference"), step=step)
    return problem, plan
