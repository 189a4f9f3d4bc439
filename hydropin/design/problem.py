"""A design problem: space + objectives + weights + simulation settings -> scored designs.

``F(x) = Σ_k w_k e_k(x) / e_k(x_nominal)`` is maximised (physics.md §9); the nominal design is the
robot as loaded. :meth:`DesignProblem.evaluate_batch` scores a whole population at once, serially
or through any ``concurrent.futures.Executor``-like object (``map``), and is the single entry
point every optimiser (PSO, pymoo, scipy) and the sweeps use. Infeasible designs come back with
``status = "infeasible"`` and a reason, failed simulations with ``status = "error"``; neither
has objective values (never NaN scores).

The step response behind e3 (its settings, its runs) is :mod:`hydropin.design.step`; the simulation
engine is an option (``engine="auto" | "reference" | "compiled"``, auto: compiled when casadi imports);
a batched simulator can be plugged in with ``batch_simulator``.
"""

from __future__ import annotations

import dataclasses
import hashlib
import itertools
import os
import pickle
import time
from dataclasses import dataclass, field
from functools import partial
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from hydropin.cache import Cache
from hydropin.design.constraints import PENALTY, Constraint, get_constraint
from hydropin.design.objectives import BUILTIN, Objective, get_objective
from hydropin.design.space import DesignSpace, InfeasibleDesignError, check_feasible
from hydropin.design.step import (
    MAX_STEP_SAMPLES,
    WALL_PROBE,
    StepResponse,
    StepSummary,
    StepTrajectory,
    compiled_batch,
    default_simulator,
    rest_state,
    tip_wall,
)
from hydropin.engines import ENGINES, resolve_engine
from hydropin.errors import DesignError, HydropinError
from hydropin.physics.representations import REPRESENTATIONS
from hydropin.results.trajectory import robot_fingerprint

__all__ = ["CACHE_SIZE", "CASES", "MAX_STEP_SAMPLES", "WALL_PROBE", "DesignProblem", "DesignResult", "StepResponse",
           "StepSummary", "StepTrajectory", "case_weights", "default_simulator", "rest_state", "tip_wall"]

#: The name tests/test_design_speed.py imports (the step responses of a population in one compiled call).
_compiled_batch = compiled_batch

CASES = {"I": {"e1": 0.4, "e2": 0.2, "e3": 0.4}, "II": {"e1": 0.2, "e2": 0.6, "e3": 0.2}}


@dataclass
class DesignResult:
    """The score of one design.

    Attributes
    ----------
    x : (dim,) array
    status : {"ok", "infeasible", "error"}
    reason : str
        Why a design is infeasible, or the error message ("" when ok).
    values : dict name -> float
        Raw objective values in their units (empty unless ok).
    normalized : dict name -> float
        ``values / |nominal values|`` (1 for the nominal design, −1 for a cost objective).
    score : float
        Weighted sum of the normalised values; ``-inf`` unless ok.
    stats : dict
        Simulation statistics (``rhs_count``, ``steps``, ``sim_wall_time`` [s]).
    wall_time : float [s]
        Total evaluation time of this design.
    constraints : dict name -> float
        The problem's constraint values g (acceptable when g <= 0; :mod:`hydropin.design.constraints`).
    violation : float
        Σ max(g, 0) over the constraints (0: every constraint holds).
    """

    x: np.ndarray
    status: str
    reason: str = ""
    values: dict = field(default_factory=dict)
    normalized: dict = field(default_factory=dict)
    score: float = -np.inf
    stats: dict = field(default_factory=dict)
    wall_time: float = 0.0
    constraints: dict = field(default_factory=dict)
    violation: float = 0.0

    @property
    def feasible(self) -> bool:
        return self.status == "ok"

    @property
    def acceptable(self) -> bool:
        """Evaluated (ok) and every constraint holds."""
        return self.status == "ok" and self.violation <= 0.0

    @property
    def penalized_score(self) -> float:
        """The score minus :data:`~hydropin.design.constraints.PENALTY` × violation (−inf unless ok):
        what the penalty methods (PSO, differential evolution) maximise."""
        return self.score - PENALTY * self.violation if self.feasible else -np.inf


class DesignProblem:
    """Score design vectors of a space on a base robot.

    Parameters
    ----------
    robot : Robot
        The base (nominal) design; normalisation uses its objective values.
    space : DesignSpace
    objectives : sequence of str / Objective / callable
        Default ``("e1", "e2", "e3")``.
    weights : mapping name -> float or sequence, optional
        Weights of the normalised objectives (default: all 1/k). ``"I"`` / ``"II"`` select the
        paper's cases.
    normalize : bool
        Divide every objective by the magnitude of its nominal value (the paper's ê = e/e_nominal;
        ê = e/|e_nominal| keeps a cost, which enters negated, a cost: the nominal design scores −1 in it).
    representation : {"pressure", "casimir", "reduced"}
        State form of the step-response simulation.
    engine : {"auto", "reference", "compiled"}
        Engine of the step responses; ``"auto"`` is the compiled engine when casadi imports, else the
        reference one. ``problem.engine`` is the engine it resolved to.
    step : StepResponse
    batch_simulator : callable, optional
        See :func:`default_simulator`.
    constraints : sequence of str / Constraint
        Must hold over the step response (:mod:`hydropin.design.constraints`: ``"stroke"``,
        ``"overpressure"``, ``"cavitation"``, ``"dead_point"``, ``"joint_limits"``, or your own);
        every optimiser handles them (a penalty for PSO and differential evolution, natively in pymoo).
    cache : bool
        :meth:`evaluate_batch` answers a design vector it has scored before from memory (the same
        result; ``stats["cached"]``); False scores every request again (e.g. to time the evaluations).
    """

    def __init__(self, robot, space: DesignSpace, objectives: Sequence = ("e1", "e2", "e3"), weights=None, *,
                 normalize: bool = True, representation: str = "pressure", engine: str = "auto",
                 step: StepResponse | None = None, batch_simulator: Callable | None = None,
                 constraints: Sequence = (), cache: bool = True):
        space.check_robot(robot)
        self._given_robot = robot     # with_options starts again from it (the wall is added once)
        if step is not None and step.wall:   # tip_wall refuses a controlled robot by name
            robot = robot.with_environment(tip_wall(robot, step.amplitude))
        self.robot = robot
        self.space = space
        if isinstance(objectives, (str, Objective)) or callable(objectives):
            objectives = (objectives,)   # one objective, not a sequence of characters
        self.objectives: tuple[Objective, ...] = tuple(get_objective(o) for o in objectives)
        if not self.objectives:
            raise DesignError(f"a design problem needs at least one objective, got {list(objectives)!r}; built-ins "
                              f"are {sorted(BUILTIN)} (default: e1, e2, e3).")
        self.constraints: tuple[Constraint, ...] = tuple(get_constraint(c) for c in constraints)
        cnames = [c.name for c in self.constraints]
        if len(set(cnames)) != len(cnames):
            raise DesignError(f"constraint names must be unique, got {cnames}.")
        refused_c = [(c.name, why) for c in self.constraints if (why := c.refusal(robot)) is not None]
        if refused_c:
            raise DesignError(f"constraint(s) {[n for n, _ in refused_c]} cannot be evaluated for robot "
                              f"'{robot.name}': " + "; ".join(why for _, why in refused_c) + ".")
        refused = [(o.name, why) for o in self.objectives if (why := o.refusal(robot)) is not None]
        if refused:   # at the door: before a nominal step response or any design is simulated
            usable = [n for n, o in BUILTIN.items() if o.refusal(robot) is None]
            raise DesignError(f"objective(s) {[n for n, _ in refused]} cannot be computed for robot '{robot.name}': "
                              + "; ".join(why for _, why in refused)
                              + f". Built-in objectives it supports: {usable or 'none'}"
                              + " (or pass an Objective(name, f(robot, trajectory))).")
        names = [o.name for o in self.objectives]
        if len(set(names)) != len(names):
            raise DesignError(f"objective names must be unique, got {names}.")
        self.weights = self._weights(weights, names)
        self.normalize = bool(normalize)
        if representation not in REPRESENTATIONS:
            raise DesignError(f"unknown representation {representation!r}; choose one of {sorted(REPRESENTATIONS)}.")
        resolved = resolve_engine(engine) if isinstance(engine, str) else engine
        if resolved not in ENGINES:
            raise DesignError(f"unknown engine {engine!r}; choose one of {['auto', *ENGINES]}.")
        self.representation = representation
        self.engine = resolved
        self.step = step or StepResponse()
        self.batch_simulator = batch_simulator
        self._nominal: dict[str, float] | None = None
        self.cache = bool(cache)
        self._scored = _scored_cache()
        self._scored_for: tuple | None = None

    @staticmethod
    def _weights(weights, names: list[str]) -> dict[str, float]:
        if weights is None:
            return {n: 1.0 / len(names) for n in names}
        if isinstance(weights, str):
            if weights not in CASES:
                raise DesignError(f"unknown case {weights!r}; the paper's cases are {sorted(CASES)}.")
            weights = CASES[weights]
        if isinstance(weights, Mapping):
            unknown = sorted(set(weights) - set(names))
            if unknown:
                raise DesignError(f"weights for unknown objectives {unknown}; objectives are {names}.")
            out = {n: float(weights.get(n, 0.0)) for n in names}
        else:
            w = list(weights)
            if len(w) != len(names):
                raise DesignError(f"{len(w)} weights given for {len(names)} objectives {names}.")
            out = {n: float(v) for n, v in zip(names, w)}
        if not all(np.isfinite(v) for v in out.values()) or all(v == 0 for v in out.values()):
            raise DesignError(f"weights must be finite and not all zero, got {out}.")
        return out

    # ------------------------------------------------------------------ description
    @property
    def names(self) -> list[str]:
        return [o.name for o in self.objectives]

    @property
    def needs_trajectory(self) -> bool:
        return any(o.needs_trajectory for o in self.objectives) or any(c.needs_trajectory for c in self.constraints)

    def with_options(self, **changes) -> "DesignProblem":
        """A copy with other ``representation``, ``engine``, ``weights``, ``step`` …"""
        kw = dict(objectives=self.objectives, weights=self.weights, normalize=self.normalize,
                  representation=self.representation, engine=self.engine, step=self.step,
                  batch_simulator=self.batch_simulator, constraints=self.constraints, cache=self.cache)
        kw.update(changes)
        robot, space = kw.pop("robot", self._given_robot), kw.pop("space", self.space)
        return DesignProblem(robot, space, **kw)

    def describe(self) -> dict:
        """Plain data identifying the problem (sweep databases store and compare it)."""
        base = {c.name: [list(c.base_point), list(c.rod_point), c.cap_area, c.head_area, c.stroke,
                         c.cap_dead_volume, c.head_dead_volume, c.flow_coefficient, c.viscous_friction]
                for c in self.robot.cylinders}
        return {"robot": self.robot.name, "robot_fingerprint": robot_fingerprint(self.robot), "base_design": base,
                "q_nominal": self.robot.q_nominal.tolist(), "space": self.space.to_dict(),
                "objectives": self.names, "weights": self.weights, "normalize": self.normalize,
                "step": self.step.to_dict(), **({"constraints": [c.name for c in self.constraints]}
                                                if self.constraints else {})}

    # ------------------------------------------------------------------ nominal
    @property
    def nominal_values(self) -> dict[str, float]:
        """Objective values of the base robot (computed once)."""
        if self._nominal is None:
            try:
                check_feasible(self.robot)
            except InfeasibleDesignError as exc:
                raise DesignError(f"the nominal design of '{self.robot.name}' is infeasible ({exc.reason}); "
                                  "it cannot normalise objectives.") from None
            res = self._score(self.robot, self._trajectories([self.robot])[0] if self.needs_trajectory else None,
                              np.full(self.space.dim, np.nan), nominal={n: 1.0 for n in self.names})
            if not res.feasible:
                raise DesignError(f"the nominal design of '{self.robot.name}' could not be evaluated: {res.reason}")
            zero = [n for n, v in res.values.items() if v == 0.0 and self.normalize]
            if zero:
                rest = [n for n in self.names if n not in zero]
                raise DesignError(
                    f"objective(s) {zero} are zero at the nominal design of '{self.robot.name}': a normalised score "
                    "divides each objective by its nominal value (ê = e/|e_nominal|), so these cannot be normalised. "
                    "Fix: drop them" + (f" (keep {rest})" if rest else "") + ", choose a base design or q_nominal "
                    "where they are not zero, or pass normalize=False ([objectives] normalize = false) if they are "
                    "not zero at other designs (the weights then apply to the raw values in their units).")
            self._nominal = res.values
        return self._nominal

    def set_nominal_values(self, values: Mapping[str, float]) -> None:
        """Fix the normalisation values (e.g. computed once, shipped to workers)."""
        self._nominal = {n: float(values[n]) for n in self.names}

    def nominal_result(self) -> DesignResult:
        """The nominal design scored like any other (score = Σ w when normalised)."""
        x = self.space.nominal(self.robot)
        nom = self.nominal_values
        norm = {n: (v / abs(nom[n]) if self.normalize else v) for n, v in nom.items()}
        return DesignResult(x, "ok", values=dict(nom), normalized=norm,
                            score=float(sum(self.weights[n] * norm[n] for n in self.names)))

    # ------------------------------------------------------------------ evaluation
    @property
    def summary_only(self) -> bool:
        """Every objective that needs the step response reads only its summary (so the compiled
        engine reduces it in the loop and keeps no samples)."""
        return (all(o.uses_summary for o in self.objectives if o.needs_trajectory)
                and all(c.uses_summary for c in self.constraints if c.needs_trajectory))

    def _trajectories(self, robots: list) -> list:
        if self.batch_simulator is not None:
            return list(self.batch_simulator(robots, representation=self.representation, engine=self.engine,
                                             step=self.step))
        return list(default_simulator(robots, representation=self.representation, engine=self.engine,
                                      step=self.step, summary=self.summary_only and self.engine == "compiled"))

    def _score(self, robot, traj, x: np.ndarray, nominal: Mapping[str, float] | None = None,
               batched: Mapping[str, Any] | None = None) -> DesignResult:
        nominal = self.nominal_values if nominal is None else nominal
        if isinstance(traj, BaseException):
            return DesignResult(x, "error", reason=" ".join(str(traj).split()))
        values = {}
        batched = batched or {}
        try:
            for o in self.objectives:
                if o.name in batched:   # from Objective.batch: a value, or what func would have raised
                    v = batched[o.name]
                    if isinstance(v, BaseException):
                        raise v
                    values[o.name] = float(v)
                else:
                    values[o.name] = o(robot, traj if o.needs_trajectory else None)
        except InfeasibleDesignError as exc:
            return DesignResult(x, "infeasible", reason=exc.reason)
        except HydropinError as exc:
            return DesignResult(x, "error", reason=" ".join(f"{type(exc).__name__}: {exc}".split()))
        bad = [n for n, v in values.items() if not np.isfinite(v)]
        if bad:
            return DesignResult(x, "error", reason=f"objectives {bad} are not finite", values=values)
        # by |nominal|: a cost enters negated (tracking, energy, ...), and dividing by its negative nominal
        # would turn minimising it into maximising it
        norm = {n: (v / abs(nominal[n]) if self.normalize else v) for n, v in values.items()}
        cons = {}
        try:
            for c in self.constraints:
                cons[c.name] = c(robot, traj if c.needs_trajectory else None)
        except HydropinError as exc:
            return DesignResult(x, "error", reason=" ".join(f"{type(exc).__name__}: {exc}".split()))
        bad = [n for n, v in cons.items() if not np.isfinite(v)]
        if bad:
            return DesignResult(x, "error", reason=f"constraints {bad} are not finite", values=values)
        stats = {}
        if traj is not None:
            s = traj.stats
            stats = {"rhs_count": int(s.get("rhs_count", -1)), "steps": int(s.get("steps", -1)),
                     "sim_wall_time": float(s.get("wall_time", np.nan))}
        return DesignResult(x, "ok", values=values, normalized=norm,
                            score=float(sum(self.weights[n] * norm[n] for n in self.names)), stats=stats,
                            constraints=cons, violation=float(sum(max(g, 0.0) for g in cons.values())))

    def evaluate(self, x) -> DesignResult:
        """Score one design vector ``(dim,)``; never raises for infeasible designs or failed runs."""
        return self._evaluate_serial(np.atleast_2d(np.asarray(x, dtype=float)))[0]

    def _evaluate_serial(self, X: np.ndarray) -> list[DesignResult]:
        nominal = self.nominal_values
        start = time.perf_counter()
        out: list[DesignResult | None] = [None] * len(X)
        robots, where = [], []
        for k, x in enumerate(X):
            x = self.space.check_vector(x)
            try:
                # x is checked: robot_at need not check it again
                robots.append(self.space.robot_at(self.robot, x, check_bounds=False))
                where.append(k)
            except InfeasibleDesignError as exc:
                out[k] = DesignResult(x, "infeasible", reason=exc.reason)
        # Objectives with a population form (e2) score every design at once, the same numbers.
        batched = {o.name: o.batch(robots) for o in self.objectives
                   if o.batch is not None and not o.needs_trajectory} if robots else {}
        trajs = self._trajectories(robots) if (self.needs_trajectory and robots) else [None] * len(robots)
        for i, (k, robot, traj) in enumerate(zip(where, robots, trajs)):
            out[k] = self._score(robot, traj, np.asarray(X[k], dtype=float), nominal,
                                 {n: v[i] for n, v in batched.items()})
        per = (time.perf_counter() - start) / max(1, len(X))
        for r in out:
            r.wall_time = per if r.wall_time == 0.0 else r.wall_time
        return out  # type: ignore[return-value]

    def evaluate_batch(self, X, executor=None, *, chunksize: int | None = None) -> list[DesignResult]:
        """Score a population ``X`` of shape ``(n, dim)``.

        A design vector this problem has scored before (the same numbers, bit for bit) is answered
        from its cache (``cache=True``, the last :data:`CACHE_SIZE` designs): the same
        :class:`DesignResult`, with ``stats["cached"] = True`` and ``wall_time = 0``. Swarms revisit
        designs: the paper's Case I asks for 510 evaluations of 109 distinct designs (particles
        clipped to the bounds). A repeat within ``X`` is scored once too.

        Parameters
        ----------
        X : (n, dim) array
        executor : concurrent.futures.Executor-like, optional
            Anything with ``map(fn, iterable)`` (process pool, dask ``client.get_executor()``);
            None evaluates here, as one batch (one ``batch_simulator`` call).
        chunksize : int, optional
            Designs per task. Default: the population split evenly over the executor's workers, so
            each worker scores its part as one batch (one compiled call for its step responses) and
            the problem travels once per task (a worker keeps it between tasks).
        """
        X = np.asarray(X, dtype=float)
        if X.ndim != 2 or X.shape[1] != self.space.dim:
            raise DesignError(f"a population must have shape (n, {self.space.dim}) for {self.space.names}, "
                              f"got {X.shape}.")
        if chunksize is not None and (isinstance(chunksize, bool) or not isinstance(chunksize, (int, np.integer))
                                      or chunksize < 1):
            raise DesignError(f"`chunksize` must be a positive number of designs per task, got {chunksize!r}.")
        _ = self.nominal_values  # computed here once, shipped to the workers with the problem
        if not self.cache:
            return self._evaluate_fresh(X, executor, chunksize)
        store = self._store()
        keys = [row.tobytes() for row in X]
        kept: dict[bytes, DesignResult] = {}   # this batch's answers, held here: an insert may push a hit out
        first: dict[bytes, int] = {}
        for k, key in enumerate(keys):
            if key not in kept and key not in first:
                hit = store.peek(key)
                if hit is None:
                    first[key] = k
                else:
                    kept[key] = hit
        fresh = self._evaluate_fresh(X[list(first.values())], executor, chunksize) if first else []
        for key, r in zip(first, fresh):
            kept[key] = store.get(key, partial(_copy_result, r))
        where = {key: i for i, key in enumerate(first)}
        out = []
        for k, key in enumerate(keys):
            if first.get(key) == k:
                out.append(fresh[where[key]])
            else:
                store.get(key, partial(kept.__getitem__, key))   # the most recently used now
                out.append(_copy_result(kept[key], cached=True))
        return out

    def _store(self) -> Cache:
        """The cache of scored designs, emptied when anything a score depends on has been changed."""
        nominal = self._nominal
        # objects compared by identity (kept here, so no other object can take an id they had), numbers by value
        objects = (self.robot, self.space, *self.objectives, *self.constraints, self.batch_simulator)
        values = (tuple(self.weights.items()), self.normalize, self.representation, self.engine, repr(self.step),
                  None if nominal is None else tuple(nominal.items()))
        old = self._scored_for
        if old is None or len(old[0]) != len(objects) or any(a is not b for a, b in zip(old[0], objects)) \
                or old[1] != values:
            self._scored.clear()
            self._scored_for = (objects, values)
        return self._scored

    def _evaluate_fresh(self, X: np.ndarray, executor, chunksize: int | None) -> list[DesignResult]:
        if executor is None or len(X) <= 1:
            return self._evaluate_serial(X)
        if chunksize is None:
            workers = getattr(executor, "_max_workers", None) or os.cpu_count() or 1
            chunksize = -(-len(X) // max(1, min(int(workers), len(X))))
        shipped = _Shipped(self)
        tasks = [(shipped, X[a:a + chunksize]) for a in range(0, len(X), int(chunksize))]
        return [r for part in executor.map(_evaluate_chunk, tasks) for r in part]

    def __getstate__(self) -> dict:
        # the cache stays here: a worker gets the problem's settings, not the designs scored so far
        # (and a problem's pickle, _Shipped's digest, does not change as the cache fills)
        state = dict(self.__dict__)
        state["_scored"], state["_scored_for"] = None, None
        return state

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        self._scored = _scored_cache()

    def __repr__(self) -> str:
        return (f"DesignProblem({self.robot.name!r}, {self.space!r}, weights={self.weights}, "
                f"representation={self.representation!r}, engine={self.engine!r})")


#: Designs a DesignProblem keeps scored (about 2 kB each).
CACHE_SIZE = 8192
_PROBLEMS = itertools.count()


def _scored_cache() -> Cache:
    """A problem's own cache of scored designs (registered, so ``hydropin.clear_caches()`` empties it)."""
    return Cache(f"design.problem.{next(_PROBLEMS)}", CACHE_SIZE)


def _copy_result(r: DesignResult, cached: bool = False) -> DesignResult:
    """A copy of a result that shares no mutable part with ``r`` (what the cache keeps and hands out)."""
    stats = {**r.stats, "cached": True} if cached else dict(r.stats)
    return dataclasses.replace(r, x=np.array(r.x, dtype=float), values=dict(r.values), normalized=dict(r.normalized),
                               stats=stats, constraints=dict(r.constraints),
                               wall_time=0.0 if cached else r.wall_time)


class _Shipped:
    """A problem on its way to worker processes: pickled once here, unpickled once per worker and
    content (a population's tasks, and the next generation's, reuse the worker's copy with its warm
    caches: kernels, nominal kinematics, representations)."""

    def __init__(self, problem: "DesignProblem") -> None:
        self.problem = problem
        self._sent: tuple[str, bytes] | None = None

    def __reduce__(self):
        # pickled once for all tasks (threads never pickle it)
        if self._sent is None:
            data = pickle.dumps(self.problem, protocol=pickle.HIGHEST_PROTOCOL)
            self._sent = (hashlib.blake2b(data, digest_size=16).hexdigest(), data)
        return _unship, self._sent


#: In a worker: the problems received, by the digest of their pickle (a few: one run's at a time).
_RECEIVED = Cache("design.received_problems", maxsize=4)


def _unship(key: str, data: bytes) -> "DesignProblem":
    return _RECEIVED.get(key, partial(pickle.loads, data))


def _evaluate_chunk(task) -> list[DesignResult]:
    """Worker entry point (module level, so process pools and dask can import it): one batch of designs."""
    shipped, X = task
    problem = shipped.problem if isinstance(shipped, _Shipped) else shipped
    return problem._evaluate_serial(np.atleast_2d(X))


def case_weights(case: str) -> dict[str, float]:
    """The paper's weights: Case I (0.4, 0.2, 0.4), Case II (0.2, 0.6, 0.2) for (e1, e2, e3)."""
    key = str(case).upper()
    if key not in CASES:
        raise DesignError(f"unknown case {case!r}; choose 'I' or 'II'.")
    return dict(CASES[key])
