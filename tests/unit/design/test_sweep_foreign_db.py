"""Issue 24 E.26: a foreign SQLite ``--db`` is refused before anything is written to it.

The old order opened the file with the sweep's own connection, which switched it to WAL mode (a header
rewrite) before the meta table was read. Every variant here records the file's bytes and the folder's listing
before the sweep and checks both after the refusal.
"""

from __future__ import annotations

import hashlib
import os
import sqlite3

import pytest

import hydropin as hp
from hydropin.apps import design_cli
from hydropin.design.space import planar_arm_space, space_to_toml
from hydropin.design.sweep import run_sweep
from hydropin.design.sweep_file import sweep_from_file
from hydropin.errors import DesignError


def _rollback(path):
    con = sqlite3.connect(path)
    con.execute("CREATE TABLE users (name TEXT, age INTEGER)")
    con.executemany("INSERT INTO users VALUES (?, ?)", [("ada", 36), ("alan", 41)])
    con.commit()
    con.close()


def _wal(path):
    con = sqlite3.connect(path)
    con.execute("PRAGMA journal_mode=WAL")
    con.execute("CREATE TABLE log (t REAL, message TEXT)")
    con.execute("INSERT INTO log VALUES (0.0, 'start')")
    con.commit()
    con.close()


def _other_meta(path):
    """A meta(key, value) table and a results table, as a sweep has, of another format."""
    con = sqlite3.connect(path)
    con.execute("CREATE TABLE meta (key TEXT PRIMARY KEY, value TEXT NOT NULL)")
    con.execute("CREATE TABLE results (idx INTEGER PRIMARY KEY)")
    con.execute("INSERT INTO meta VALUES ('format', 'someone-else/3')")
    con.commit()
    con.close()


def _odd_meta(path):
    """A meta table of another layout (no key/value columns)."""
    con = sqlite3.connect(path)
    con.execute("CREATE TABLE meta (version INTEGER)")
    con.execute("INSERT INTO meta VALUES (7)")
    con.commit()
    con.close()


FOREIGN = {"rollback": _rollback, "wal": _wal, "other_meta": _other_meta, "odd_meta": _odd_meta}


def _snapshot(path):
    folder = path.parent
    return (hashlib.sha256(path.read_bytes()).hexdigest(), os.stat(path).st_mtime_ns,
            sorted(p.name for p in folder.iterdir()))


@pytest.fixture(scope="module")
def space_file(tmp_path_factory):
    robot = hp.load_robot("paper_2dof")
    path = tmp_path_factory.mktemp("space") / "space.toml"
    path.write_text(space_to_toml(planar_arm_space(robot), objectives={"names": ["e1", "moment_arm"],
                                                                        "engine": "reference"},
                                  sweep={"method": "random", "n": 2, "seed": 0}))
    return str(path)


@pytest.mark.parametrize("kind", sorted(FOREIGN))
def test_cli_refuses_a_foreign_db_untouched(tmp_path, kind, space_file, capsys):
    db = tmp_path / "theirs.sqlite"
    FOREIGN[kind](db)
    before = _snapshot(db)
    assert design_cli.main(["sweep", "paper_2dof", "--space", space_file, "--db", str(db), "--workers", "0",
                            "-q"]) == 1
    err = capsys.readouterr().err
    assert "not a hydropin sweep database" in err and "another --db" in err and "Traceback" not in err
    assert _snapshot(db) == before                   # every byte, the mtime, and no -wal / -shm beside it


@pytest.mark.parametrize("kind", sorted(FOREIGN))
@pytest.mark.parametrize("resume", [False, True])
def test_api_refuses_a_foreign_db_untouched(tmp_path, kind, resume, space_file):
    db = tmp_path / "theirs.sqlite"
    FOREIGN[kind](db)
    before = _snapshot(db)
    problem, plan = sweep_from_file(space_file, hp.load_robot("paper_2dof"))
    with pytest.raises(DesignError, match="not a hydropin sweep database"):
        run_sweep(problem, plan, db, workers=0, resume=resume, progress=False)
    assert _snapshot(db) == before


def test_a_sweep_db_is_still_resumed(tmp_path, space_file):
    """The read-only look keeps the sweep's own file usable: a finished sweep in WAL mode resumes."""
    db = tmp_path / "ours.sqlite"
    problem, plan = sweep_from_file(space_file, hp.load_robot("paper_2dof"))
    first = run_sweep(problem, plan, db, workers=0, progress=False)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ours.sqlite"]
    again = run_sweep(problem, plan, db, workers=0, resume=True, progress=False)
    assert str(first).split()[0] == str(again).split()[0]
    con = sqlite3.connect(db)
    assert con.execute("SELECT COUNT(*) FROM results").fetchone()[0] == 2
    con.close()


def test_not_sqlite_is_refused_untouched(tmp_path, space_file, capsys):
    db = tmp_path / "notes.sqlite"
    db.write_text("my notes, not a database\n")
    before = _snapshot(db)
    assert design_cli.main(["sweep", "paper_2dof", "--space", space_file, "--db", str(db), "--workers", "0",
                            "-q"]) == 1
    assert "not an SQLite database" in capsys.readouterr().err
    assert _snapshot(db) == before
