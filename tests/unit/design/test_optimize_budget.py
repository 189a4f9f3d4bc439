"""Issue 24 E.28 and the Low item `--objectives ,`: an optimisation has a size budget checked before anything is
allocated, a seed numpy can take, and at least one objective.

Every refusal here must come before a design is scored: :meth:`DesignProblem.evaluate_batch` is replaced by a
recorder that fails the test when called.
"""

from __future__ import annotations

import numpy as np
import pytest

import hydropin as hp
from hydropin.apps import design_cli
from hydropin.design import optimize
from hydropin.design.problem import DesignProblem
from hydropin.design.space import planar_arm_space
from hydropin.errors import DesignError


@pytest.fixture(scope="module")
def problem():
    robot = hp.load_robot("paper_2dof")
    return DesignProblem(robot, planar_arm_space(robot), ["e1", "moment_arm"], engine="reference")


@pytest.fixture
def no_scoring(monkeypatch):
    def refuse(self, *a, **k):
        raise AssertionError("a design was scored before the refusal")

    monkeypatch.setattr(DesignProblem, "evaluate_batch", refuse)


def _cli(tmp_path, *extra):
    return design_cli.main(["optimize", "paper_2dof", "--objectives", "e1,moment_arm", "--engine", "reference",
                            "--no-plots", "--out", str(tmp_path / "o"), "-q", *extra])


# --------------------------------------------------------------------------- the budget
@pytest.mark.parametrize("optimizer, kw", [
    ("pso", dict(population=10**9, iterations=1)),                  # the OOM of the issue
    ("pso", dict(population=optimize.MAX_POPULATION + 1, iterations=1)),
    ("pso", dict(population=1000, iterations=optimize.MAX_EVALUATIONS // 1000)),   # 1000 x (K + 1) > budget
    ("de", dict(population=10**7, iterations=1)),
    ("nsga2", dict(population=10**8, iterations=2)),
    ("pymoo:GA", dict(population=10**8, iterations=2)),
])
def test_api_budget_refused_before_allocating(problem, no_scoring, optimizer, kw):
    with pytest.raises(DesignError, match="budget") as info:
        optimize(problem, optimizer, **kw)
    assert "fix:" in str(info.value)


@pytest.mark.parametrize("impl, kw", [
    (optimize.pso, dict(n_particles=10**9, iterations=1)),
    (optimize.run_differential_evolution, dict(popsize=10**8, maxiter=1)),
    (optimize.nsga2, dict(pop_size=10**8, n_gen=1)),
])
def test_direct_implementations_keep_the_budget(problem, no_scoring, impl, kw):
    with pytest.raises(DesignError, match="budget"):
        impl(problem, **kw)


@pytest.mark.parametrize("bad", [0, -3, 2.5, True, "10"])
def test_population_must_be_a_whole_number(problem, no_scoring, bad):
    with pytest.raises(DesignError, match="population"):
        optimize(problem, "pso", population=bad, iterations=1)


def test_within_the_budget_runs(problem):
    res = optimize(problem, "pso", population=2, iterations=1, seed=5)
    assert res.n_evaluations == 4 and np.isfinite(res.score)


@pytest.mark.parametrize("argv, needle", [
    (["--particles", "1e9"], "budget of"),
    (["--particles", "1000000000"], "budget of"),
    (["--particles", str(optimize.MAX_POPULATION + 1)], "budget of"),
    (["--iterations", "1e12"], "budget of"),
    (["--particles", "2.5"], "population size"),
    (["--particles", "nan"], "population size"),
])
def test_cli_budget_is_a_usage_error(tmp_path, capsys, monkeypatch, argv, needle):
    monkeypatch.setattr(hp, "load_robot", lambda *a, **k: pytest.fail("the robot was loaded before the refusal"))
    with pytest.raises(SystemExit) as info:       # argparse's own usage errors
        _cli(tmp_path, *argv)
    assert info.value.code == 2
    err = capsys.readouterr().err
    assert needle in err and "Traceback" not in err


def test_cli_product_budget_exit_2(tmp_path, capsys, monkeypatch):
    """Each option within its range, their product beyond the budget: exit 2 before the robot is loaded."""
    monkeypatch.setattr(hp, "load_robot", lambda *a, **k: pytest.fail("the robot was loaded before the refusal"))
    for particles, iterations in ((5000, 1000), (1000, optimize.MAX_EVALUATIONS // 1000)):
        code = _cli(tmp_path, "--particles", str(particles), "--iterations", str(iterations))
        err = capsys.readouterr().err
        assert code == 2 and "evaluations" in err and "budget" in err and "Traceback" not in err


# --------------------------------------------------------------------------- the seed
@pytest.mark.parametrize("seed", [-1, -(2**70), 1.5, True, "0"])
@pytest.mark.parametrize("optimizer", ["pso", "de", "nsga2"])
def test_api_seed_checked(problem, no_scoring, seed, optimizer):
    with pytest.raises(DesignError, match="seed"):
        optimize(problem, optimizer, population=2, iterations=1, seed=seed)


@pytest.mark.parametrize("seed", ["-1", "-12", "x", "0.5"])
def test_cli_seed_exit_2(tmp_path, capsys, seed):
    with pytest.raises(SystemExit) as info:
        _cli(tmp_path, "--seed", seed)
    assert info.value.code == 2
    err = capsys.readouterr().err
    assert "--seed" in err and "whole number >= 0" in err and "Traceback" not in err


def test_cli_sweep_seed_exit_2(tmp_path, capsys):
    with pytest.raises(SystemExit) as info:
        design_cli.main(["sweep", "paper_2dof", "--space", "x.toml", "--seed", "-1"])
    assert info.value.code == 2 and "whole number >= 0" in capsys.readouterr().err


# --------------------------------------------------------------------------- no objective
@pytest.mark.parametrize("text", [",", " , ", ",,,"])
def test_cli_objectives_naming_nothing(tmp_path, capsys, text):
    assert _cli(tmp_path, "--objectives", text) == 2
    err = capsys.readouterr().err
    assert "names no objectives" in err and "Traceback" not in err


@pytest.mark.parametrize("text", ["e1,,moment_arm", "e1,", ",e1"])
def test_cli_objectives_stray_comma(tmp_path, capsys, text):
    assert _cli(tmp_path, "--objectives", text) == 2
    assert "stray comma" in capsys.readouterr().err


@pytest.mark.parametrize("objectives", [(), []])
def test_api_problem_without_objectives(objectives):
    robot = hp.load_robot("paper_2dof")
    with pytest.raises(DesignError, match="at least one objective"):
        DesignProblem(robot, planar_arm_space(robot), objectives)


def test_api_single_name_is_one_objective():
    """A bare string is one objective, not a sequence of one-letter names."""
    robot = hp.load_robot("paper_2dof")
    assert DesignProblem(robot, planar_arm_space(robot), "e1", engine="reference").names == ["e1"]
