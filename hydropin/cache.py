"""The one cache helper: bounded, locked, registered caches, and per-object caches held by weak references.

Every cache of the library is made here, so :func:`clear_caches` empties them all and each has
one bound and one lock:

- :class:`Cache`: a bounded least-recently-used map from hashable keys (values made on a miss);
- :class:`ObjectCache`: values that belong to one live object (a Robot, a Pinocchio model, a
  design space), kept beside the object and not inside it; an entry dies with its object, so an
  object's ``id`` is never mistaken for another's. At most ``max_objects`` objects have entries
  (least recently used out first): a value that refers to its own object (a representation holds
  its robot) keeps that object alive only until it is pushed out, so a sweep of many designs holds
  a bounded number of them.

Arrays a cache returns are made read-only: a value is shared by every caller.
"""

from __future__ import annotations

import threading
import weakref
from collections import OrderedDict
from typing import Any, Callable, Hashable

import numpy as np

__all__ = ["Cache", "ObjectCache", "clear_caches", "caches", "memo", "model_memo"]

_REGISTRY: "weakref.WeakValueDictionary[str, Any]" = weakref.WeakValueDictionary()
_REGISTRY_LOCK = threading.Lock()


def _register(name: str, cache: Any) -> None:
    with _REGISTRY_LOCK:
        if name in _REGISTRY:
            raise ValueError(f"a cache named {name!r} exists already; give each cache its own name.")
        _REGISTRY[name] = cache


def _frozen(value: Any) -> Any:
    if isinstance(value, np.ndarray):
        value.flags.writeable = False
    return value


class Cache:
    """A bounded LRU map, safe across threads: ``get(key, make)`` returns the kept value or ``make()``.

    Parameters
    ----------
    name : str
        Unique name (:func:`caches` lists them).
    maxsize : int
        Entries kept; the least recently used goes first.
    """

    def __init__(self, name: str, maxsize: int) -> None:
        if not (isinstance(maxsize, int) and maxsize > 0):
            raise ValueError(f"cache {name!r}: `maxsize` must be a positive integer, got {maxsize!r}.")
        self.name, self.maxsize = name, maxsize
        self._data: OrderedDict = OrderedDict()
        self._lock = threading.RLock()
        _register(name, self)

    def get(self, key: Hashable, make: Callable[..., Any], *args: Any) -> Any:
        """The kept value of ``key``, else ``make(*args)``, kept (``args``: so a caller needs no closure)."""
        with self._lock:
            try:
                self._data.move_to_end(key)
                return self._data[key]
            except KeyError:
                pass
        # Made outside the lock: ``make`` may itself use caches (or take long, as a compile does).
        value = _frozen(make(*args))
        with self._lock:
            value = self._data.setdefault(key, value)
            self._data.move_to_end(key)
            while len(self._data) > self.maxsize:
                self._data.popitem(last=False)
        return value

    def peek(self, key: Hashable, default: Any = None) -> Any:
        """The kept value of ``key`` (``default`` if none), without making one."""
        with self._lock:
            return self._data.get(key, default)

    def clear(self) -> None:
        with self._lock:
            self._data.clear()

    def __len__(self) -> int:
        return len(self._data)

    def __repr__(self) -> str:
        return f"Cache({self.name!r}, {len(self)}/{self.maxsize})"


class ObjectCache:
    """Values per live object: ``get(obj, key, make)``; each object keeps at most ``per_object`` entries.

    Parameters
    ----------
    name : str
        Unique name.
    per_object : int
        Entries kept for one object (least recently used out first).
    max_objects : int
        Objects with entries (least recently used out first). Objects that cannot be weakly referenced
        are kept alive by their entries until then.
    """

    def __init__(self, name: str, per_object: int = 64, max_objects: int = 256) -> None:
        self.name, self.per_object, self.max_objects = name, per_object, max_objects
        self._entries: OrderedDict[int, tuple[Any, OrderedDict]] = OrderedDict()
        self._lock = threading.RLock()
        _register(name, self)

    def _store(self, obj: Any) -> OrderedDict:
        key = id(obj)
        hit = self._entries.get(key)
        if hit is not None and (hit[0]() if isinstance(hit[0], weakref.ref) else hit[0]) is obj:
            self._entries.move_to_end(key)
            return hit[1]
        store: OrderedDict = OrderedDict()
        try:
            ref: Any = weakref.ref(obj, lambda _r, k=key: self._forget(k, _r))
        except TypeError:   # not weakly referenceable: its entries keep it alive
            ref = obj
        self._entries[key] = (ref, store)
        self._entries.move_to_end(key)
        while len(self._entries) > self.max_objects:
            self._entries.popitem(last=False)
        return store

    def _forget(self, key: int, ref: weakref.ref) -> None:
        with self._lock:
            hit = self._entries.get(key)
            if hit is not None and hit[0] is ref:
                del self._entries[key]

    def get(self, obj: Any, key: Hashable, make: Callable[[], Any]) -> Any:
        with self._lock:
            store = self._store(obj)
            try:
                store.move_to_end(key)
                return store[key]
            except KeyError:
                pass
        value = _frozen(make())
        with self._lock:
            store = self._store(obj)
            value = store.setdefault(key, value)
            store.move_to_end(key)
            while len(store) > self.per_object:
                store.popitem(last=False)
        return value

    def peek(self, obj: Any, key: Hashable, default: Any = None) -> Any:
        """The kept value of ``key`` for ``obj`` (``default`` if none), without making one."""
        with self._lock:
            hit = self._entries.get(id(obj))
            if hit is None or (hit[0]() if isinstance(hit[0], weakref.ref) else hit[0]) is not obj:
                return default
            return hit[1].get(key, default)

    def put(self, obj: Any, key: Hashable, value: Any) -> None:
        """Keep ``value`` for ``obj`` (a value computed elsewhere, e.g. shared by a design variant)."""
        with self._lock:
            self._store(obj)[key] = _frozen(value)

    def clear(self) -> None:
        with self._lock:
            self._entries.clear()

    def __len__(self) -> int:
        return len(self._entries)

    def __repr__(self) -> str:
        return f"ObjectCache({self.name!r}, {len(self)} objects)"


def caches() -> dict[str, Any]:
    """Every live cache of the library, by name."""
    with _REGISTRY_LOCK:
        return dict(_REGISTRY)


def clear_caches() -> None:
    """Empty every cache of the library (kernel binaries on disk stay; they are checked on load)."""
    for cache in caches().values():
        cache.clear()


#: Derived values of one robot (one design): its elements, parameter layout, rest states, kernels' keys.
#: Entries die with their robot (weak references); the object bound is sized for a live design population
#: (a batch's set-up reads each design's entries in several passes, so a bound below the population size
#: would evict them between passes and recompute every one).
ROBOT_CACHE = ObjectCache("robot", per_object=64, max_objects=16384)
#: Derived values of one Pinocchio model, shared by every design variant built on it.
MODEL_CACHE = ObjectCache("model", per_object=64)


def memo(robot: Any, key: Hashable, make: Callable[[], Any]) -> Any:
    """``make()`` once per robot (design) and ``key``."""
    return ROBOT_CACHE.get(robot, key, make)


def model_memo(robot: Any, key: Hashable, make: Callable[[], Any]) -> Any:
    """``make()`` once per Pinocchio model and ``key``: shared by the design variants of one robot, which
    share its model (a value here may depend on the model, the nominal posture and the end effector only;
    the key must name anything else it depends on)."""
    return MODEL_CACHE.get(robot.model, (key, robot.q_nominal.tobytes(), robot.end_effector_id), make)
