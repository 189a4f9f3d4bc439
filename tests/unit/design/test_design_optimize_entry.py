"""hydropin.design.optimize: the one entry point runs each optimiser exactly as its own function does.

The problems score e1 and e2 only (kinematics, no simulation), so every run here takes milliseconds and
the comparisons are bit for bit.
"""

from __future__ import annotations

import numpy as np
import pytest

import hydropin.design as design
from hydropin.design import DesignProblem, nsga2, optimize, planar_arm_space, pso, run_differential_evolution, run_pymoo
from hydropin.errors import DesignError


@pytest.fixture(scope="module")
def problem(paper):
    return DesignProblem(paper, planar_arm_space(paper), ("e1", "e2"), (0.5, 0.5))


def same_history(a, b) -> None:
    np.testing.assert_array_equal(a.positions, b.positions)
    np.testing.assert_array_equal(a.scores, b.scores)
    np.testing.assert_array_equal(a.x, b.x)
    assert a.score == b.score and a.method == b.method and a.n_evaluations == b.n_evaluations


def test_the_package_attribute_is_the_module_and_it_is_callable():
    import hydropin.design.optimize as module

    assert design.optimize is module is optimize
    assert callable(optimize) and optimize.pso is pso and optimize.run_pymoo is run_pymoo
    from hydropin.design.optimize import optimize as function

    assert callable(function) and function is not module


def test_pso_through_the_entry_point_is_pso(problem):
    same_history(optimize(problem, "pso", population=5, iterations=3, seed=4),
                 pso(problem, n_particles=5, iterations=3, seed=4))
    # the function and the module call are one
    from hydropin.design.optimize import optimize as function

    same_history(function(problem, population=5, iterations=3, seed=4),
                 pso(problem, n_particles=5, iterations=3, seed=4))
    # the optimiser's own settings pass through, by their own names
    same_history(optimize(problem, "pso", n_particles=4, iterations=2, inertia=0.7, velocity_clamp=0.1, seed=1),
                 pso(problem, n_particles=4, iterations=2, inertia=0.7, velocity_clamp=0.1, seed=1))


def test_de_through_the_entry_point_is_scipy_de(problem):
    # population is the population size: scipy's multiplier is ceil(population / dim)
    dim = problem.space.dim
    same_history(optimize(problem, "de", population=2 * dim + 1, iterations=2, seed=3),
                 run_differential_evolution(problem, maxiter=2, popsize=3, seed=3))


def test_pymoo_and_nsga2_through_the_entry_point(problem):
    pytest.importorskip("pymoo")
    from pymoo.algorithms.moo.nsga2 import NSGA2
    from pymoo.algorithms.soo.nonconvex.ga import GA

    a = optimize(problem, "pymoo:NSGA2", population=6, iterations=2, seed=2)
    b = run_pymoo(problem, NSGA2(pop_size=6), n_gen=2, seed=2, multi=True)
    same_history(a, b)
    np.testing.assert_array_equal(a.front.X, b.front.X)
    same_history(optimize(problem, "nsga2", population=6, iterations=2, seed=2), nsga2(problem, pop_size=6, n_gen=2,
                                                                                       seed=2))
    same_history(optimize(problem, "pymoo:GA", population=6, iterations=2, seed=5),
                 run_pymoo(problem, GA(pop_size=6), n_gen=2, seed=5))
    # an algorithm object of one's own in place of NAME's
    same_history(optimize(problem, "pymoo:GA", algorithm=GA(pop_size=4), iterations=2, seed=5),
                 run_pymoo(problem, GA(pop_size=4), n_gen=2, seed=5))


def test_an_optimiser_replaced_on_the_module_is_the_one_run(problem, monkeypatch):
    calls = []
    monkeypatch.setattr(optimize, "pso", lambda *a, **k: calls.append(k) or "stand-in")
    assert optimize(problem, "pso", population=3, iterations=1, seed=9) == "stand-in"
    assert calls == [{"n_particles": 3, "iterations": 1, "seed": 9, "executor": None}]


@pytest.mark.parametrize("call, match", [
    (dict(optimizer="cmaes"), "unknown optimizer 'cmaes'.*pso, de, nsga2 or pymoo:NAME"),
    (dict(optimizer=3), "must be a name"),
    (dict(optimizer="pso", particles=3), r"no setting\(s\) \['particles'\].*n_particles"),
    (dict(optimizer="pso", population=3, n_particles=4), r"\['n_particles'\] given twice"),
    (dict(optimizer="nsga2", iterations=2, n_gen=3), r"\['n_gen'\] given twice"),
])
def test_bad_calls_name_the_culprit(problem, call, match):
    with pytest.raises(DesignError, match=match):
        optimize(problem, **call)


def test_an_unknown_pymoo_algorithm_names_the_known_ones(problem):
    with pytest.raises(DesignError, match="unknown pymoo algorithm 'Nope'.*NSGA2"):
        optimize(problem, "pymoo:Nope")
