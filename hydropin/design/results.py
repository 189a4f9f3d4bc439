"""Reading a sweep back (after the store): rows, a pandas DataFrame, CSV or Parquet files.

the ``results`` table of a sweep database (:mod:`hydropin.design.store`) -> ``(columns, rows)``
ordered by sample index, a DataFrame indexed by it, or a ``.csv`` / ``.parquet`` file. Reading
needs no design problem: only the file.
"""

from __future__ import annotations

import csv
import importlib.util
import sqlite3
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator

from hydropin.design.store import sqlite_errors
from hydropin.errors import DesignError

__all__ = ["export", "load_dataframe", "read_rows"]

#: Rows per batch of a CSV export.
EXPORT_BATCH = 10_000


@contextmanager
def _results_cursor(db_path: str | Path) -> Iterator[sqlite3.Cursor]:
    """A cursor over all rows of the ``results`` table, ordered by sample index."""
    path = Path(db_path)
    if not path.is_file():
        raise DesignError(f"sweep database {path} does not exist.")
    with sqlite_errors(path, "open it for reading"):
        con = sqlite3.connect(str(path))
    try:
        tables = {r[0] for r in con.execute("SELECT name FROM sqlite_master WHERE type='table'")}
        if "results" not in tables:
            raise DesignError(f"{path} is not a hydropin sweep database (no `results` table).")
        yield con.execute("SELECT * FROM results ORDER BY idx")
    finally:
        con.close()


def read_rows(db_path: str | Path) -> tuple[list[str], list[tuple]]:
    """Column names and all rows ordered by sample index (no pandas needed)."""
    with _results_cursor(db_path) as cur:
        return [d[0] for d in cur.description], cur.fetchall()


def load_dataframe(db_path: str | Path):
    """The sweep as a pandas DataFrame indexed by sample index."""
    try:
        import pandas as pd  # lazy: an optional dependency (the design extra), slow to import
    except ImportError:
        raise DesignError("pandas is needed for DataFrames: `pip install pandas` "
                          "(CSV export works without it).") from None
    cols, rows = read_rows(db_path)
    return pd.DataFrame.from_records(rows, columns=cols).set_index("idx")


def export(db_path: str | Path, out: str | Path) -> Path:
    """Write the sweep to ``.csv`` (standard library) or ``.parquet`` (needs pyarrow)."""
    out = Path(out)
    if out.suffix == ".csv":
        try:
            # streamed in batches of EXPORT_BATCH rows: memory stays flat whatever the sweep's size
            with _results_cursor(db_path) as cur, open(out, "w", newline="") as fh:
                w = csv.writer(fh)
                w.writerow([d[0] for d in cur.description])
                for batch in iter(lambda: cur.fetchmany(EXPORT_BATCH), []):
                    w.writerows(batch)
        except OSError as exc:
            raise DesignError(f"cannot export the sweep to {out} ({exc.strerror or exc}); "
                              "fix: pass a writable path.") from None
        return out
    if out.suffix in (".parquet", ".pq"):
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
