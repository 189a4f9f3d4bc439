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

from hydropin.design.objectives import Objective, endpoint_force, manipulability, over_postures, workspace_area
from hydropin.design.optimize import OptimizationResult, nsga2, pso, run_differential_evolution, run_pymoo
from hydropin.design.pareto import ParetoFront
from hydropin.design.plan import SweepPlan, sample
from hydropin.design.problem import CASES, DesignProblem, DesignResult, case_weights
from hydropin.design.results import export, load_dataframe
from hydropin.design.space import (
    DesignSpace,
    DesignVariable,
    InfeasibleDesignError,
    load_space,
    planar_arm_space,
    space_from_mapping,
    space_to_toml,
)
from hydropin.design.step import StepResponse
from hydropin.design.sweep import run_sweep

__all__ = ["CASES", "DesignProblem", "DesignResult", "DesignSpace", "DesignVariable", "InfeasibleDesignError",
           "Objective", "OptimizationResult", "ParetoFront", "StepResponse", "SweepPlan", "case_weights",
           "endpoint_force", "export", "load_dataframe", "load_space", "manipulability", "nsga2", "optimize",
           "over_postures", "planar_arm_space", "pso", "run_differential_evolution", "run_pymoo", "run_sweep",
           "sample", "space_from_mapping", "space_to_toml", "workspace_area"]
