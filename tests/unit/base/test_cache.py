"""hydropin.cache: bounded, locked, registered; per-object entries die with their object."""

from __future__ import annotations

import gc
import threading

import numpy as np
import pytest

from hydropin import cache


class Thing:
    pass


def test_a_cache_is_bounded_least_recently_used_first_out():
    c = cache.Cache("test-bounded", maxsize=2)
    made = []
    for key in ("a", "b", "a", "c", "b"):
        c.get(key, lambda key=key: made.append(key) or key.upper())
    assert made == ["a", "b", "c", "b"]   # "b" was the least recently used when "c" came
    assert len(c) == 2


def test_values_are_shared_read_only_arrays():
    c = cache.Cache("test-readonly", maxsize=4)
    a = c.get("x", lambda: np.zeros(3))
    with pytest.raises(ValueError, match="read-only"):
        a[0] = 1.0
    assert c.get("x", lambda: np.ones(3)) is a


def test_object_entries_die_with_their_object_and_never_alias_a_new_one():
    c = cache.ObjectCache("test-objects", per_object=4)
    obj = Thing()
    assert c.get(obj, "k", lambda: 1) == 1
    assert len(c) == 1
    del obj
    gc.collect()
    assert len(c) == 0
    # A new object at a reused address gets its own entries, not the dead one's.
    for _ in range(50):
        assert c.get(Thing(), "k", lambda: 2) == 2


def test_objects_without_weak_references_are_kept_alive_and_bounded():
    c = cache.ObjectCache("test-strong", per_object=4, max_objects=3)
    keys = [(i,) for i in range(5)]          # tuples cannot be weakly referenced
    for k in keys:
        c.get(k, "v", lambda k=k: k[0])
    assert len(c) == 3
    assert c.peek(keys[-1], "v") == 4 and c.peek(keys[0], "v") is None


def test_every_cache_is_registered_and_cleared_by_clear_caches():
    c = cache.Cache("test-registered", maxsize=4)
    c.get("k", lambda: 1)
    assert cache.caches()["test-registered"] is c
    cache.clear_caches()
    assert len(c) == 0
    with pytest.raises(ValueError, match="exists already"):
        cache.Cache("test-registered", maxsize=4)


def test_concurrent_makers_agree_on_one_value():
    c = cache.Cache("test-threads", maxsize=8)
    got = []
    barrier = threading.Barrier(8)

    def work():
        barrier.wait()
        got.append(c.get("k", lambda: object()))

    threads = [threading.Thread(target=work) for _ in range(8)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert len({id(g) for g in got}) == 1


def test_a_value_that_refers_to_its_object_frees_it_once_pushed_out():
    # A representation keeps its robot: the entry must not keep every robot of a sweep alive.
    c = cache.ObjectCache("test-self-reference", per_object=4, max_objects=2)
    refs = []
    for _ in range(5):
        obj = Thing()
        c.get(obj, "self", lambda obj=obj: [obj])
        refs.append(__import__("weakref").ref(obj))
        del obj
    gc.collect()
    assert [r() is None for r in refs] == [True, True, True, False, False]
