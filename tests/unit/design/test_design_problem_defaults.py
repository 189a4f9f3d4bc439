"""DesignProblem: engine "auto" by default, its cache of scored designs in hydropin.cache, StepResponse checks."""

from __future__ import annotations

import pickle

import numpy as np
import pytest

import hydropin as hp
from hydropin.cache import caches
from hydropin.design import DesignProblem, StepResponse, planar_arm_space, space_to_toml
from hydropin.design.sweep_file import sweep_from_file
from hydropin.engines import resolve_engine
from hydropin.errors import DesignError


@pytest.fixture(scope="module")
def space(paper):
    return planar_arm_space(paper)


def test_engine_auto_is_the_default_and_resolves(paper, space):
    auto = resolve_engine("auto")
    assert DesignProblem(paper, space, ("e1",)).engine == auto
    assert DesignProblem(paper, space, ("e1",), engine="auto").engine == auto
    assert DesignProblem(paper, space, ("e1",), engine="reference").engine == "reference"
    assert DesignProblem(paper, space, ("e1",)).with_options(weights=None).engine == auto
    with pytest.raises(DesignError, match=r"unknown engine 'fast'.*'auto'"):
        DesignProblem(paper, space, ("e1",), engine="fast")


def test_a_sweep_file_without_an_engine_takes_auto(paper, space, tmp_path):
    path = tmp_path / "space.toml"
    path.write_text(space_to_toml(space), encoding="utf-8")
    problem, _ = sweep_from_file(path, paper)
    assert problem.engine == resolve_engine("auto")
    assert sweep_from_file(path, paper, engine="reference")[0].engine == "reference"


def test_the_scored_designs_are_a_registered_cache_per_problem(paper, space):
    problem = DesignProblem(paper, space, ("e1", "e2"))
    other = DesignProblem(paper, space, ("e1", "e2"))
    X = space.lower + np.random.default_rng(3).random((3, space.dim)) * (space.upper - space.lower)
    first = problem.evaluate_batch(X)
    registered = [c for c in caches().values() if c is problem._scored]
    assert len(registered) == 1 and len(problem._scored) == 3 and len(other._scored) == 0
    assert all(r.stats.get("cached") for r in problem.evaluate_batch(X))
    hp.clear_caches()                                     # emptied with every other cache of the library
    assert len(problem._scored) == 0
    again = problem.evaluate_batch(X)
    assert not any(r.stats.get("cached") for r in again)
    assert [r.values for r in again] == [r.values for r in first] and [r.score for r in again] == [
        r.score for r in first]
    # a pickled problem (what a worker gets) carries its settings, not its scored designs
    back = pickle.loads(pickle.dumps(problem))
    assert len(back._scored) == 0 and back._scored is not problem._scored
    assert [r.score for r in back.evaluate_batch(X)] == [r.score for r in first]


def test_step_response_checks_its_settings_and_describes_them_as_plain_numbers():
    step = StepResponse(amplitude=1, duration=np.float64(0.5), n_samples=np.int64(11), rtol=1e-6)
    d = step.to_dict()
    assert d == {"amplitude": 1.0, "duration": 0.5, "n_samples": 11, "method": "RK45", "rtol": 1e-6, "dt": None}
    assert [type(d[k]) for k in ("amplitude", "duration", "n_samples", "rtol")] == [float, float, int, float]
    np.testing.assert_array_equal(step.t_eval(), np.linspace(0.0, 0.5, 11))
    assert StepResponse(**d) == step and hash(StepResponse(**d)) == hash(step)
    assert StepResponse(wall=True).to_dict()["wall"] is True and "wall" not in StepResponse().to_dict()
    with pytest.raises(AttributeError):
        step.duration = 1.0                                # frozen
    for bad, match in [({"amplitude": 2.0}, "amplitude"), ({"duration": -1.0}, "duration"),
                       ({"n_samples": 1}, "n_samples"), ({"n_samples": 2.5}, "n_samples"), ({"rtol": True}, "rtol"),
                       ({"method": 4}, "method"), ({"wall": 1}, "wall"), ({"dt": 1.0, "duration": 0.5}, "dt")]:
        with pytest.raises(DesignError, match=match):
            StepResponse(**bad)
