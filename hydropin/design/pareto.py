"""Pareto fronts of a design problem: the non-dominated designs among all that were evaluated.

Step of the data flow: *optimize -> pareto*. A multi-objective run (``run_pymoo(..., multi=True)``,
e.g. NSGA-II; ``hydropin optimize --optimizer pymoo:NSGA2``) records every design it evaluates;
:meth:`ParetoFront.from_history` keeps the feasible ones no other feasible design dominates
(every objective maximised, as everywhere in :mod:`hydropin.design`). The front is exported as
CSV, plotted objective against objective, and a design is picked from it by weights afterwards
(:meth:`ParetoFront.pick`) — the trade-off is chosen after seeing it, not before the run.
"""

from __future__ import annotations

import csv
import io
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np

from hydropin.errors import DesignError, OutputError
from hydropin.io.paths import write_text_atomic

__all__ = ["ParetoFront", "non_dominated"]


def non_dominated(values: np.ndarray) -> np.ndarray:
    """Indices of the rows of ``values`` (n, k) that no other row dominates (all objectives maximised).

    Row a dominates row b when a >= b in every objective and a > b in at least one. Equal rows
    do not dominate each other (both are kept). O(n² k), fine for the thousands of designs a run
    evaluates.
    """
    V = np.asarray(values, dtype=float)
    if V.ndim != 2:
        raise DesignError(f"objective values must be an (n, k) array, got shape {V.shape}.")
    keep = []
    for i in range(V.shape[0]):
        ge = np.all(V >= V[i], axis=1)
        gt = np.any(V > V[i], axis=1)
        if not np.any(ge & gt):
            keep.append(i)
    return np.array(keep, dtype=int)


@dataclass(frozen=True)
class ParetoFront:
    """The non-dominated feasible designs of a run.

    Attributes
    ----------
    variables : list of str
        Design variable names (columns of ``X``).
    objectives : list of str
        Objective names (columns of ``values``).
    X : (k, dim) array
        The designs, in the variables' units.
    values : (k, n_obj) array
        Raw objective values (their units: :mod:`hydropin.design.objectives`).
    normalized : (k, n_obj) array
        ``values`` divided by the nominal design's (the problem's normalisation), what weights act on.
    evaluated : int
        Designs the run evaluated (feasible or not); the front is chosen among all of them.
    """

    variables: list
    objectives: list
    X: np.ndarray
    values: np.ndarray
    normalized: np.ndarray
    evaluated: int

    @classmethod
    def from_history(cls, problem, batches: Sequence) -> "ParetoFront":
        """The front of every design in ``batches`` (``(X, scores, results)`` as the optimisers record).

        Duplicates (the same design evaluated twice) are kept once.
        """
        names = list(problem.names)
        xs, vals, norm, seen, n = [], [], [], set(), 0
        for X, _, results in batches:
            for x, r in zip(np.asarray(X, dtype=float), results):
                n += 1
                key = np.asarray(x, dtype=float).tobytes()
                if not r.acceptable or key in seen:   # evaluated and within the problem's constraints
                    continue
                seen.add(key)
                xs.append(np.array(x, dtype=float))
                vals.append([r.values[k] for k in names])
                norm.append([r.normalized[k] for k in names])
        if not xs:
            raise DesignError("no feasible design within the constraints was evaluated: the Pareto front is empty.")
        idx = non_dominated(np.array(norm))
        return cls(list(problem.space.names), names, np.array(xs)[idx], np.array(vals)[idx], np.array(norm)[idx], n)

    def __len__(self) -> int:
        return int(self.X.shape[0])

    def _weights(self, weights) -> np.ndarray:
        if isinstance(weights, Mapping):
            unknown = sorted(set(weights) - set(self.objectives))
            if unknown:
                raise DesignError(f"weights for unknown objectives {unknown}; the front's objectives are "
                                  f"{self.objectives}.")
            w = np.array([float(weights.get(k, 0.0)) for k in self.objectives])
        else:
            w = np.asarray(weights, dtype=float).reshape(-1)
            if w.size != len(self.objectives):
                raise DesignError(f"{w.size} weights for the front's {len(self.objectives)} objectives "
                                  f"{self.objectives}.")
        if not np.all(np.isfinite(w)) or not np.any(w != 0):
            raise DesignError(f"weights must be finite and not all zero, got {w.tolist()}.")
        return w

    def pick(self, weights) -> int:
        """Index of the front member with the largest weighted sum of normalised objectives.

        Parameters
        ----------
        weights : mapping objective -> float, or a sequence in :attr:`objectives` order
        """
        return int(np.argmax(self.normalized @ self._weights(weights)))

    def rows(self) -> list[dict]:
        """One dict per member: the variables, then the raw objective values."""
        return [{**dict(zip(self.variables, map(float, x))), **dict(zip(self.objectives, map(float, v)))}
                for x, v in zip(self.X, self.values)]

    def to_csv(self, path: str | os.PathLike) -> Path:
        """Write the front as CSV (header: variables, then objectives), atomically."""
        path = Path(path)
        buf = io.StringIO()
        writer = csv.DictWriter(buf, fieldnames=[*self.variables, *self.objectives])
        writer.writeheader()
        writer.writerows(self.rows())
        return write_text_atomic(path, buf.getvalue(), what="Pareto front")

    def plot(self, path: str | os.PathLike, *, picked: int | None = None) -> Path:
        """Objective against objective for every pair (normalised values), the picked member marked."""
        import matplotlib

        matplotlib.use("Agg")   # headless: a file, never a window
        import matplotlib.pyplot as plt

        k = len(self.objectives)
        pairs = [(i, j) for i in range(k) for j in range(i + 1, k)] or [(0, 0)]
        fig, axes = plt.subplots(1, len(pairs), figsize=(4.0 * len(pairs), 3.6), squeeze=False)
        for ax, (i, j) in zip(axes[0], pairs):
            ax.scatter(self.normalized[:, i], self.normalized[:, j], s=18, label=f"front ({len(self)})")
            if picked is not None:
                ax.scatter(self.normalized[picked, i], self.normalized[picked, j], s=80, marker="*", color="C3",
                           label="picked")
            ax.set_xlabel(f"{self.objectives[i]} / nominal")
            ax.set_ylabel(f"{self.objectives[j]} / nominal")
            ax.grid(alpha=0.3)
        axes[0][0].legend(fontsize=8)
        fig.suptitle(f"Pareto front: {len(self)} of {self.evaluated} evaluated designs")
        fig.tight_layout()
        path = Path(path)
        try:
            fig.savefig(path, dpi=110)
        except OSError as exc:
            raise OutputError(f"cannot write the front plot to {path}: {exc.strerror or exc}.") from None
        finally:
            plt.close(fig)
        return path
