"""The sweep store (last step of a sweep): one SQLite file per sweep, one row per scored design.

scored designs (:class:`~hydropin.design.problem.DesignResult`, from the run loop of
:mod:`hydropin.design.sweep`) -> rows of the ``results`` table, keyed by sample index; read back
with :mod:`hydropin.design.results`.

* **append-only, resumable** -- rows are committed in small groups (WAL journal); a row is either
  committed or absent, so after Ctrl-C or SIGKILL nothing is lost and nothing is duplicated (the
  index is the primary key), and :func:`open_sweep` tells which indices are still missing;
* **guarded** -- the ``meta`` table records a hash of the sweep (robot, base design, space, plan,
  objective names, weights, step-response settings, representation, engine -- a user objective is
  identified by its name only, so rename it when its code changes) and a digest of its sample
  matrix; a database of another sweep, a foreign SQLite file, or an existing sweep without
  ``resume`` raises :class:`~hydropin.errors.DesignError` -- never a silent overwrite;
* **one writer** -- :class:`SweepLock` holds an exclusive ``flock`` on the file for a whole run.
"""

from __future__ import annotations

import datetime as _dt
import hashlib
import json
import os
import sqlite3
from contextlib import contextmanager, suppress
from pathlib import Path
from typing import Iterator, Sequence

import numpy as np

from hydropin.design.plan import LHS_SAMPLER, SweepPlan
from hydropin.design.problem import DesignProblem, DesignResult
from hydropin.errors import DesignError
from hydropin.physics.schema import digest

__all__ = ["FORMAT", "STAT_COLUMNS", "SweepDatabase", "SweepLock", "open_sweep", "peek", "refuse_foreign",
           "result_columns", "result_row", "samples_digest", "sqlite_errors", "sweep_identity"]

FORMAT = "hydropin-sweep/1"
STAT_COLUMNS = ("rhs_count", "steps", "sim_wall_time")


def sweep_identity(problem: DesignProblem, plan: SweepPlan) -> tuple[str, dict]:
    """``(sweep_id, spec)``: a 20-hex-digit hash of ``spec``, the plain data that defines the sweep."""
    spec = {"format": FORMAT, "problem": problem.describe(), "plan": plan.to_dict(),
            "representation": problem.representation, "engine": problem.engine}
    if plan.method == "lhs":
        # LHS samples come from scipy since this key exists: older LHS databases hold other designs.
        spec["sampler"] = LHS_SAMPLER
    return digest(json.dumps(spec, sort_keys=True, default=float), size=20), spec


def samples_digest(X: np.ndarray) -> str:
    """SHA-256 of the sample matrix ``X (N, dim)`` (float64, C order)."""
    return hashlib.sha256(np.ascontiguousarray(X, dtype=np.float64).tobytes()).hexdigest()


def result_columns(problem: DesignProblem) -> list[tuple[str, str]]:
    """``(name, SQL type)`` of every column of the ``results`` table, in order."""
    cols = [("idx", "INTEGER PRIMARY KEY")]
    cols += [(n, "REAL") for n in problem.space.names]
    cols += [("status", "TEXT"), ("reason", "TEXT"), ("score", "REAL")]
    cols += [(n, "REAL") for n in problem.names] + [(f"{n}_norm", "REAL") for n in problem.names]
    cols += [("rhs_count", "INTEGER"), ("steps", "INTEGER"), ("sim_wall_time", "REAL"), ("wall_time", "REAL")]
    if problem.constraints:   # g per constraint (acceptable when <= 0) and the total violation
        cols += [(f"g_{c.name}", "REAL") for c in problem.constraints] + [("violation", "REAL")]
    names = [c for c, _ in cols]
    dup = sorted({c for c in names if names.count(c) > 1})
    if dup:
        raise DesignError(f"sweep column names clash: {dup}; rename the design variables or objectives.")
    return cols


def result_row(idx: int, res: DesignResult, problem: DesignProblem) -> tuple:
    """One ``results`` row (the order of :func:`result_columns`); objective values are NULL unless ok."""
    ok = res.feasible
    vals = [float(v) for v in res.x]
    vals += [res.status, res.reason, float(res.score) if ok else None]
    vals += [float(res.values[n]) if ok else None for n in problem.names]
    vals += [float(res.normalized[n]) if ok else None for n in problem.names]
    vals += [res.stats.get("rhs_count"), res.stats.get("steps"), res.stats.get("sim_wall_time"), float(res.wall_time)]
    if problem.constraints:
        vals += [float(res.constraints[c.name]) if ok else None for c in problem.constraints]
        vals += [float(res.violation) if ok else None]
    return (int(idx), *vals)


def _sqlite_fix(exc: BaseException) -> str:
    """What to do about a sqlite3 / OS error on the sweep file (the cause decides the advice)."""
    text = str(exc).lower()
    if isinstance(exc, sqlite3.IntegrityError):
        return ("another process wrote the same designs into it at the same time; let one sweep finish, then "
                "rerun with --resume")
    if "locked" in text or "busy" in text:
        return ("another process holds it (a running sweep or an open viewer); wait for it to finish, "
                "or pass another --db")
    if "not a database" in text or "malformed" in text or "corrupt" in text:
        return ("the file is damaged; move it away (finished rows may be recovered with `sqlite3 FILE .recover`) "
                "and rerun, or pass another --db")
    if isinstance(exc, OSError) and getattr(exc, "errno", None) == 28 or "full" in text:
        return "the disk is full; free space and rerun with --resume"
    return "pass a --db path in a writable local folder (not a network or read-only file system)"


@contextmanager
def sqlite_errors(path: Path, doing: str) -> Iterator[None]:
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


class SweepLock:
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
        with sqlite_errors(self.path, "open it"):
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
        with sqlite_errors(self.path, "read it"):
            return {r[0] for r in self.con.execute("SELECT name FROM sqlite_master WHERE type='table'")}

    def meta(self) -> dict[str, str]:
        if "meta" not in self.tables():
            return {}
        with sqlite_errors(self.path, "read its meta table"):
            return dict(self.con.execute("SELECT key, value FROM meta").fetchall())

    def create(self, sweep_id: str, spec: dict, columns: list[tuple[str, str]], n_total: int, *,
               digest: str | None = None) -> None:
        """The ``meta`` and (empty) ``results`` tables of a new sweep, in one transaction."""
        with sqlite_errors(self.path, "create the sweep tables"), self.con:
            self.con.execute("CREATE TABLE meta (key TEXT PRIMARY KEY, value TEXT NOT NULL)")
            cols = ", ".join(f'"{c}" {t}' for c, t in columns)
            self.con.execute(f"CREATE TABLE results ({cols})")
            now = _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")
            self.con.executemany("INSERT INTO meta VALUES (?, ?)", [
                ("format", FORMAT), ("sweep_id", sweep_id), ("spec", json.dumps(spec, default=float)),
                ("n_total", str(n_total)), ("created", now), ("columns", json.dumps([c for c, _ in columns]))]
                + ([("samples_sha256", digest)] if digest else []))

    def done(self) -> set[int]:
        with sqlite_errors(self.path, "read its results table"):
            return {r[0] for r in self.con.execute("SELECT idx FROM results")}

    def insert(self, rows: Sequence[tuple]) -> None:
        if not rows:
            return
        marks = ", ".join("?" * len(rows[0]))
        # one transaction: all rows of the group or none
        with sqlite_errors(self.path, f"store {len(rows)} result rows"), self.con:
            self.con.executemany(f"INSERT INTO results VALUES ({marks})", rows)

    def count(self) -> int:
        with sqlite_errors(self.path, "count its rows"):
            return int(self.con.execute("SELECT COUNT(*) FROM results").fetchone()[0])


def refuse_foreign(path: str | Path) -> bool:
    """Whether ``path`` holds a sweep database (False: absent or empty, a new sweep); a DesignError when it is
    anything else: not an SQLite file, or an SQLite file of another program. Nothing is written to the file:
    it is read only (:func:`peek`), so a refused file keeps every byte."""
    path = Path(path)
    existed = path.exists() and path.stat().st_size > 0
    if existed:
        try:
            with open(path, "rb") as fh:
                head = fh.read(16)
        except OSError as exc:
            raise DesignError(f"sweep database {path} cannot be read: {exc}.") from None
        if head != b"SQLite format 3\x00":
            raise DesignError(f"{path} exists and is not an SQLite database; refusing to overwrite it. "
                              "Choose another --db path.")
        # read-only first: a foreign file is refused before anything is written to it (SweepDatabase switches
        # the journal to WAL, which rewrites the file's header)
        tables, meta = peek(path)
        if not meta or meta.get("format") != FORMAT or "results" not in tables:
            raise DesignError(f"{path} is an SQLite file but not a hydropin sweep database; refusing to modify it. "
                              "Choose another --db path.")
    return existed


def peek(path: Path) -> tuple[set[str], dict[str, str]]:
    """The table names and the ``meta`` table ({} when absent) of an existing SQLite file, read without writing
    anything to it: read-only, and for a WAL-mode file with no ``-wal`` file beside it immutable (nothing is
    outside the main file then, and SQLite creates no ``-shm`` / ``-wal`` files)."""
    with open(path, "rb") as fh:
        header = fh.read(20)
    wal = len(header) == 20 and header[18] == 2          # the file's read format: 2 is WAL (sqlite.org/fileformat)
    mode = "immutable=1" if wal and not Path(f"{path}-wal").exists() else "mode=ro"
    with sqlite_errors(path, "read it"):
        con = sqlite3.connect(f"{path.resolve().as_uri()}?{mode}", uri=True, timeout=30.0)
        try:
            tables = {r[0] for r in con.execute("SELECT name FROM sqlite_master WHERE type='table'")}
            try:
                meta = dict(con.execute("SELECT key, value FROM meta").fetchall()) if "meta" in tables else {}
            except sqlite3.Error:   # a `meta` table of another program's layout: not a sweep
                meta = {}
        finally:
            con.close()
    return tables, meta


def open_sweep(path: str | Path, problem: DesignProblem, plan: SweepPlan, *,
               resume: bool) -> tuple[SweepDatabase, np.ndarray, set[int]]:
    """Open or create the database of a sweep.

    Returns
    -------
    db : SweepDatabase
    X : (N, dim) array
        The sweep's samples (``plan.samples(problem.space)``).
    done : set of int
        Sample indices already stored.

    Raises
    ------
    DesignError
        The file belongs to another sweep or is not a sweep database, or it holds this sweep
        and ``resume`` is False.
    """
    path = Path(path)
    sweep_id, spec = sweep_identity(problem, plan)
    X = plan.samples(problem.space)
    digest = samples_digest(X)
    refuse_foreign(path)   # read only: a foreign file keeps every byte
    db = SweepDatabase(path)
    try:
        meta = db.meta()
        if not meta:
            db.create(sweep_id, spec, result_columns(problem), len(X), digest=digest)
            return db, X, set()
        if meta["sweep_id"] != sweep_id:
            old = json.loads(meta.get("spec", "{}"))
            diff = sorted(k for k in set(old.get("problem", {})) | set(spec["problem"])
                          if old.get("problem", {}).get(k) != spec["problem"].get(k))
            diff += [k for k in ("plan", "sampler", "representation", "engine") if old.get(k) != spec.get(k)]
            raise DesignError(
                f"{path} holds a different sweep (id {meta['sweep_id']}, created {meta.get('created')}; "
                f"this sweep is {sweep_id}; differences in: {diff or 'settings'}). Use another --db file, "
                "or rerun with the original settings to resume."
            )
        if meta.get("samples_sha256", digest) != digest:  # a database without the digest is not checked
            raise DesignError(
                f"{path} holds this sweep, but its designs were drawn differently (another numpy or scipy "
                "version draws other samples from the same seed); finish it with the versions that began it, "
                "or choose another --db file."
            )
        done = db.done()
        if not resume:
            raise DesignError(
                f"{path} already holds this sweep ({len(done)} of {len(X)} designs done); pass --resume "
                "(resume=True) to compute the missing ones, or choose another --db file."
            )
        return db, X, done
    except BaseException:
        db.close()
        raise
