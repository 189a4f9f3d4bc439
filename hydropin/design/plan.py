"""The sweep plan (first step of a sweep): which designs it visits, as a sample matrix ``X (N, dim)``.

space (bounds) + :class:`SweepPlan` (method, n, seed, points) -> ``X`` -> the run loop
(:mod:`hydropin.design.sweep`) -> the store (:mod:`hydropin.design.store`).

``X`` is drawn in full, up front, from the seed alone: the set of designs and every row's values
are the same whatever executor scores them, and a resumed sweep finds the same design at the
same index.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from hydropin.design.space import DesignSpace
from hydropin.errors import DesignError

__all__ = ["LHS_SAMPLER", "MAX_DESIGNS", "METHODS", "SweepPlan", "sample"]

#: Most designs one sweep may hold (grid points multiplied out, or n): the sample matrix and the
#: database stay in the hundreds of megabytes.
MAX_DESIGNS = 1_000_000
METHODS = ("grid", "random", "lhs", "sobol", "halton")
#: The generator of LHS samples, part of an LHS sweep's identity (:mod:`hydropin.design.store`): another
#: generator draws other designs for the same (n, seed), so a sweep it began must not be resumed with this one.
LHS_SAMPLER = "scipy.stats.qmc.LatinHypercube"


@dataclass(frozen=True)
class SweepPlan:
    """Which designs a sweep visits.

    Parameters
    ----------
    method : {"grid", "random", "lhs", "sobol", "halton"}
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
        if isinstance(self.seed, bool) or not isinstance(self.seed, (int, np.integer)) \
                or not 0 <= self.seed < 2 ** 63:
            raise DesignError(f"sweep `seed` must be a whole number in [0, 2^63), got {self.seed!r}.")
        pts = self.points if isinstance(self.points, (list, tuple)) else [self.points]
        if not pts or not all(isinstance(p, (int, np.integer)) and not isinstance(p, bool) and p >= 1 for p in pts):
            raise DesignError(
                f"grid `points` must be a positive whole number or a list of them, got {self.points!r}.")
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
    """Samples of a design space, shape ``(N, dim)`` in the variables' units.

    ``grid``: the Cartesian product of ``points`` evenly spaced values per variable (bounds
    included), first variable slowest. ``random``: uniform (``numpy.random.default_rng(seed)``).
    ``lhs``: Latin hypercube (``scipy.stats.qmc.LatinHypercube``, scrambled, seeded by
    ``default_rng(seed)``) — each variable's range cut into ``n`` equal strata, one sample per
    stratum at a uniform position, strata paired by independent random permutations.
    ``sobol`` / ``halton``: scrambled low-discrepancy sequences (``scipy.stats.qmc.Sobol`` /
    ``Halton``, seeded the same way; Sobol is balanced for n a power of two).
    """
    lo, hi = space.lower, space.upper
    if method == "grid":
        return _grid(space, points)
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or not 1 <= n <= MAX_DESIGNS:
        raise DesignError(f"sweep `n` must be a whole number in [1, {MAX_DESIGNS}], got {n!r}.")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise DesignError(f"sweep `seed` must be a whole number >= 0, got {seed!r}.")
    rng = np.random.default_rng(seed)
    if method == "random":
        return lo + rng.random((n, space.dim)) * (hi - lo)
    if method == "lhs":
        return lo + _latin_hypercube(space.dim, int(n), rng) * (hi - lo)
    if method in ("sobol", "halton"):
        return lo + _low_discrepancy(method, space.dim, int(n), rng) * (hi - lo)
    raise DesignError(f"unknown sampling method {method!r}; choose one of {list(METHODS)}.")


def _grid(space: DesignSpace, points) -> np.ndarray:
    pts = [points] * space.dim if np.isscalar(points) else list(points)
    if len(pts) != space.dim or any(isinstance(p, bool) or int(p) < 1 for p in pts):
        raise DesignError(f"grid `points` must be a positive integer or {space.dim} of them for {space.names}, "
                          f"got {points!r}.")
    total = math.prod(int(p) for p in pts)
    if total > MAX_DESIGNS:
        raise DesignError(
            f"a grid of {' x '.join(str(int(p)) for p in pts)} points over {space.names} makes {total:.4g} designs, "
            f"above the limit of {MAX_DESIGNS}; use fewer points per variable, or method = \"lhs\" with "
            f"n <= {MAX_DESIGNS}."
        )
    axes = [np.linspace(lo, hi, int(p)) if int(p) > 1 else np.array([0.5 * (lo + hi)])
            for lo, hi, p in zip(space.lower, space.upper, pts)]
    return np.array(list(itertools.product(*axes)), dtype=float).reshape(-1, space.dim)


def _low_discrepancy(method: str, dim: int, n: int, rng: np.random.Generator) -> np.ndarray:
    """``(n, dim)`` scrambled Sobol or Halton points in the unit cube (``scipy.stats.qmc``), seeded by ``rng``.

    Sobol's balance properties hold for n a power of two; other n are allowed (scipy warns, the
    points are still a valid low-discrepancy prefix), the warning is kept out of the sweep's output.
    """
    import warnings

    from scipy.stats import qmc

    cls = qmc.Sobol if method == "sobol" else qmc.Halton
    try:
        engine = cls(dim, scramble=True, rng=rng)
    except TypeError:  # scipy < 1.15 calls the generator `seed`
        engine = cls(dim, scramble=True, seed=rng)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)   # Sobol's "n not a power of 2" balance note
        return engine.random(n)


def _latin_hypercube(dim: int, n: int, rng: np.random.Generator) -> np.ndarray:
    """``(n, dim)`` Latin-hypercube points in the unit cube, drawn from ``rng``."""
    # Lazy: scipy.stats takes about a second to import, and only LHS sweeps need it.
    from scipy.stats import qmc

    try:
        engine = qmc.LatinHypercube(dim, rng=rng)
    except TypeError:  # scipy < 1.15 calls the generator `seed`
        engine = qmc.LatinHypercube(dim, seed=rng)
    return engine.random(n)
