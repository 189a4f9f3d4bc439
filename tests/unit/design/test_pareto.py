"""Pareto fronts (:mod:`hydropin.design.pareto`): non-domination checked independently, values
against re-evaluation, the pick against a hand-computed weighted sum, the CSV and the CLI."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest

from hydropin.apps import cli
from hydropin.design import DesignProblem, ParetoFront, nsga2, planar_arm_space
from hydropin.design.pareto import non_dominated
from hydropin.errors import DesignError


def dominates(a, b) -> bool:
    return bool(np.all(a >= b) and np.any(a > b))


def test_non_dominated_by_brute_force(rng):
    V = rng.random((60, 3))
    V[5] = V[7]                          # equal rows do not dominate each other
    front = set(non_dominated(V).tolist())
    for i in range(len(V)):
        dominated = any(dominates(V[j], V[i]) for j in range(len(V)) if j != i)
        assert (i in front) == (not dominated), i
    assert non_dominated(np.array([[1.0, 0.0], [0.0, 1.0], [0.5, 0.5], [0.4, 0.4]])).tolist() == [0, 1, 2]


@pytest.fixture(scope="module")
def run(paper):
    problem = DesignProblem(paper, planar_arm_space(paper), ("e1", "e2", "e3"), "I", engine="compiled")
    return problem, nsga2(problem, pop_size=12, n_gen=4, seed=1)


def test_nsga2_front_is_the_non_dominated_set_of_everything_evaluated(run):
    problem, res = run
    front = res.front
    assert isinstance(front, ParetoFront) and len(front) >= 2 and front.evaluated == res.n_evaluations
    # every member against every other: no domination inside the front
    N = front.normalized
    assert not any(dominates(N[i], N[j]) for i in range(len(front)) for j in range(len(front)) if i != j)
    # every member's values are those of a fresh evaluation of its design
    for x, v in zip(front.X[:4], front.values[:4]):
        again = problem.evaluate(x)
        assert again.feasible and [again.values[k] for k in front.objectives] == list(v)


def test_pick_is_the_best_weighted_sum_and_is_the_optimum(run):
    problem, res = run
    front = res.front
    w = np.array([problem.weights[k] for k in front.objectives])
    by_hand = int(np.argmax([sum(wi * ni for wi, ni in zip(w, row)) for row in front.normalized]))
    assert front.pick(problem.weights) == by_hand
    np.testing.assert_array_equal(res.x, front.X[by_hand])
    assert res.score == pytest.approx(float(front.normalized[by_hand] @ w), rel=1e-12)
    other = front.pick({"e2": 1.0})
    assert front.normalized[other, 1] == front.normalized[:, 1].max()
    with pytest.raises(DesignError, match="unknown objectives"):
        front.pick({"e9": 1.0})
    with pytest.raises(DesignError, match="not all zero"):
        front.pick([0.0, 0.0, 0.0])


def test_front_csv_round_trip(run, tmp_path):
    _, res = run
    path = res.front.to_csv(tmp_path / "front.csv")
    with open(path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == len(res.front)
    assert list(rows[0]) == [*res.front.variables, *res.front.objectives]
    np.testing.assert_array_equal([[float(r[k]) for k in res.front.objectives] for r in rows], res.front.values)


def test_cli_nsga2_writes_the_front(tmp_path, capsys):
    out = tmp_path / "moo"
    code = cli.main(["optimize", "paper_2dof", "--optimizer", "pymoo:NSGA2", "--particles", "8", "--iterations", "2",
                     "--engine", "compiled", "--out", str(out), "--quiet"])
    printed = capsys.readouterr().out
    assert code == 0 and "Pareto front:" in printed
    assert (out / "front.csv").is_file() and (out / "front.png").stat().st_size > 1000
    result = json.loads((out / "result.json").read_text())
    assert result["front"]["size"] >= 1 and result["front"]["objectives"] == ["e1", "e2", "e3"]
