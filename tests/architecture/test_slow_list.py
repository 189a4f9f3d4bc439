"""tests/slow_tests.txt names tests that exist: an id left behind by a rename would silently put a slow test
back into ``pytest -m "not slow"``."""

from __future__ import annotations

import ast
import re
from pathlib import Path

from conftest import SLOW_LIST, slow_ids

ROOT = SLOW_LIST.parent.parent


def _functions(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(encoding="utf-8"))
    return {n.name for n in ast.walk(tree) if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef))}


def test_every_listed_slow_test_exists():
    ids = slow_ids()
    assert ids, f"{SLOW_LIST} lists no test"
    missing = []
    for node in sorted(ids):
        m = re.fullmatch(r"(tests/[\w/]+\.py)::(\w+)(\[.+\])?", node)
        if m is None:
            missing.append(f"{node} (not a pytest node id of a test function)")
            continue
        path = ROOT / m.group(1)
        if not path.is_file() or m.group(2) not in _functions(path):
            missing.append(node)
    assert not missing, f"{SLOW_LIST.name} names tests that do not exist: {missing}"


def test_the_list_marks_its_tests_slow(pytestconfig):
    """The hook marks what the list names (this file's own collection is enough to see it run)."""
    import conftest

    class Item:
        nodeid = sorted(slow_ids())[0]

        def __init__(self):
            self.marks = []

        def add_marker(self, mark):
            self.marks.append(mark)

    item, other = Item(), Item()
    other.nodeid = "tests/architecture/test_slow_list.py::test_every_listed_slow_test_exists"
    conftest.pytest_collection_modifyitems(pytestconfig, [item, other])
    assert [m.name for m in item.marks] == ["slow"] and other.marks == []
