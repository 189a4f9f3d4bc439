"""Sweep files (the start of ``hydropin sweep``): one TOML -> a design problem and a sweep plan.

a space TOML (:func:`hydropin.design.space.load_space`) with optional ``[sweep]``,
``[objectives]`` and ``[step]`` tables + the base robot -> (:class:`DesignProblem`,
:class:`SweepPlan`) -> :func:`hydropin.design.sweep.run_sweep`. Every table is checked here, at
the door, with errors naming the file, the table and the key.
"""

from __future__ import annotations

from pathlib import Path

from hydropin.design.constraints import get_constraint
from hydropin.design.plan import SweepPlan
from hydropin.design.problem import DesignProblem
from hydropin.design.space import load_space
from hydropin.design.step import StepResponse
from hydropin.errors import DesignError

__all__ = ["read_tables", "sweep_from_file"]


def read_tables(path: str | Path) -> tuple:
    """The space and the checked ``[sweep]``, ``[objectives]`` and ``[step]`` tables of a file, not yet a problem.

    Returns
    -------
    (DesignSpace, SweepPlan, dict, StepResponse)
        The dict holds what ``[objectives]`` gives (``names``, ``weights`` or ``case``, ``normalize``,
        ``representation``, ``engine``) and ``constraints`` (the names of ``[constraints]``); absent
        keys are absent. ``hydropin optimize`` merges its
        flags into them before building the problem, so an objective the flags replace is never
        checked against the robot.
    """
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
        raise DesignError(f"{path}: [objectives] `names` must be a list of objective names, "
                          f"got {ob['names']!r}.")
    if "weights" in ob:
        w = ob["weights"]
        vals = list(w.values()) if isinstance(w, dict) else w if isinstance(w, list) else None
        if vals is None or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in vals):
            raise DesignError(f"{path}: [objectives] `weights` must be a table name = number or a list of numbers, "
                              f"got {w!r}.")
    co = dict(extra.get("constraints", {}))
    unknown = sorted(set(co) - {"names"})
    if unknown:
        raise DesignError(f"{path}: unknown keys {unknown} in [constraints]; allowed: names.")
    if "names" in co:
        if not isinstance(co["names"], list) or not all(isinstance(n, str) for n in co["names"]):
            raise DesignError(f"{path}: [constraints] `names` must be a list of constraint names, got {co['names']!r}.")
        try:
            for name in co["names"]:
                get_constraint(name)
        except DesignError as exc:
            raise DesignError(f"{path}: [constraints]: {exc}") from None
        ob = {**ob, "constraints": list(co["names"])}
    st = dict(extra.get("step", {}))
    try:
        step = StepResponse(**st)
    except TypeError as exc:
        raise DesignError(f"{path}: bad [step] table ({exc}).") from None
    except DesignError as exc:
        raise DesignError(f"{path}: {exc}") from None
    return space, plan, ob, step


def sweep_from_file(path: str | Path, robot, *, engine: str | None = None,
                    representation: str | None = None) -> tuple[DesignProblem, SweepPlan]:
    """A (problem, plan) pair from a space TOML with optional ``[sweep]``, ``[objectives]``, ``[step]`` tables::

        [sweep]
        method = "lhs"      # grid | random | lhs | sobol | halton
        n = 200
        seed = 0
        points = 5          # grid: per variable, or a list
        [objectives]
        names = ["e1", "e2", "e3"]
        weights = { e1 = 0.4, e2 = 0.2, e3 = 0.4 }   # or case = "I"
        representation = "pressure"
        engine = "auto"     # auto (compiled when casadi imports) | compiled | reference
        [step]
        amplitude = 1e-3
        duration = 0.2
        [constraints]
        names = ["stroke", "overpressure"]

    The format is documented in docs/design.md.
    """
    space, plan, ob, step = read_tables(path)
    weights = ob.get("case", ob.get("weights"))
    problem = DesignProblem(robot, space, ob.get("names", ("e1", "e2", "e3")), weights,
                            normalize=bool(ob.get("normalize", True)),
                            representation=representation or ob.get("representation", "pressure"),
                            engine=engine or ob.get("engine", "auto"), step=step,
                            constraints=ob.get("constraints", ()))
    return problem, plan
