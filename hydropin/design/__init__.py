"""Design optimisation and sweeps (step *design/* of the data flow).

space (variables -> Robot) -> objectives (by kind: kinematic e1, workspace e2, response e3, task) and
problem (weights, the step response of :mod:`~hydropin.design.step`) -> optimize (one entry point,
``optimize(problem, "pso" | "de" | "nsga2" | "pymoo:NAME", ...)``; NSGA-II -> pareto: the front, a design
picked by weights), or a sweep: plan (grid, random, LHS, Sobol, Halton samples) -> sweep (the run loop, on
pool executors) -> store (SQLite) -> results (rows, DataFrame, CSV) -> plots, paper. A sweep file
(sweep_file) turns one TOML into a problem and a plan. pymoo, dask, pandas and matplotlib are imported
only by the functions that need them.

``hydropin.design.optimize`` is the optimize module, callable as its :func:`~hydropin.design.optimize.optimize`
function: ``optimize(problem, "pso")`` runs the swarm, ``optimize.pso`` is the swarm itself.
"""

#: Public name -> the module that defines it, imported on first use (PEP 562): a worker process that unpickles
#: one function of one module imports that module, not every optimiser, plot and store of the package.
_LAZY = {
    "Objective": "hydropin.design.objectives",
    "endpoint_force": "hydropin.design.objectives",
    "manipulability": "hydropin.design.objectives",
    "over_postures": "hydropin.design.objectives",
    "workspace_area": "hydropin.design.objectives",
    "OptimizationResult": "hydropin.design.optimize",
    "nsga2": "hydropin.design.optimize",
    "pso": "hydropin.design.optimize",
    "run_differential_evolution": "hydropin.design.optimize",
    "run_pymoo": "hydropin.design.optimize",
    "ParetoFront": "hydropin.design.pareto",
    "SweepPlan": "hydropin.design.plan",
    "sample": "hydropin.design.plan",
    "CASES": "hydropin.design.problem",
    "DesignProblem": "hydropin.design.problem",
    "DesignResult": "hydropin.design.problem",
    "case_weights": "hydropin.design.problem",
    "export": "hydropin.design.results",
    "load_dataframe": "hydropin.design.results",
    "DesignSpace": "hydropin.design.space",
    "DesignVariable": "hydropin.design.space",
    "InfeasibleDesignError": "hydropin.design.space",
    "load_space": "hydropin.design.space",
    "planar_arm_space": "hydropin.design.space",
    "space_from_mapping": "hydropin.design.space",
    "space_to_toml": "hydropin.design.space",
    "StepResponse": "hydropin.design.step",
    "run_sweep": "hydropin.design.sweep",
}

__all__ = ["CASES", "DesignProblem", "DesignResult", "DesignSpace", "DesignVariable", "InfeasibleDesignError",
           "Objective", "OptimizationResult", "ParetoFront", "StepResponse", "SweepPlan", "case_weights",
           "endpoint_force", "export", "load_dataframe", "load_space", "manipulability", "nsga2", "optimize",
           "over_postures", "planar_arm_space", "pso", "run_differential_evolution", "run_pymoo", "run_sweep",
           "sample", "space_from_mapping", "space_to_toml", "workspace_area"]


def __getattr__(name):
    import importlib
    import os

    if name in _LAZY:
        value = getattr(importlib.import_module(_LAZY[name]), name)
    elif not name.startswith("_") and (os.path.isfile(os.path.join(__path__[0], name + ".py"))
                                       or os.path.isfile(os.path.join(__path__[0], name, "__init__.py"))):
        value = importlib.import_module(f"{__name__}.{name}")   # a module of the package (``design.plots``)
    else:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    globals()[name] = value
    return value


def __dir__():
    return sorted(set(globals()) | set(__all__))
