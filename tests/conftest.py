"""Shared fixtures: the bundled reference robots and a seeded random generator.

Robots are loaded once per session (a :class:`hydropin.Robot` is immutable); every test that
draws random numbers takes the ``rng`` fixture, a fresh ``numpy.random.Generator`` with a fixed
seed, so a failure reproduces exactly.
"""

from __future__ import annotations

import importlib.metadata
import signal
from pathlib import Path

import numpy as np
import pytest

import hydropin as hp

SEED = 20260613

# A test run a shell started in the background without job control (``cmd &`` in a script) inherits Ctrl-C
# ignored, and so would every process it starts: the tests that send SIGINT to a child would wait in vain.
if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)

#: bundled robots defined by URDFs in the repository
LOCAL_ROBOTS = ("arm_1dof", "paper_2dof", "excavator_3dof")
#: bundled sidecars for example-robot-data URDFs
ERD_ROBOTS = ("hyq", "ur5")


def _have_erd() -> bool:
    # The wheel installs data only (no importable module): ask for the distribution.
    try:
        importlib.metadata.distribution("example-robot-data")
    except importlib.metadata.PackageNotFoundError:
        return False
    return True


HAVE_ERD = _have_erd()


def erd_param(name: str):
    """A pytest param for an example-robot-data robot, skipped when the package is missing."""
    return pytest.param(name, marks=pytest.mark.skipif(not HAVE_ERD, reason="example-robot-data not installed"))


ALL_ROBOTS = [*LOCAL_ROBOTS, *(erd_param(n) for n in ERD_ROBOTS)]
REPRESENTATIONS = ("pressure", "casimir", "reduced")


@pytest.fixture
def rng() -> np.random.Generator:
    """A seeded generator (fresh per test, so tests do not depend on their order)."""
    return np.random.default_rng(SEED)


_CACHE: dict[str, hp.Robot] = {}


def robot_by_name(name: str) -> hp.Robot:
    """Load a bundled robot once per session, with the plain liquid: the cavitation floor (on by default
    on every robot but the paper's) switched off, so that the physics checks run in every representation,
    the reduced form included (which is exact for the plain liquid only). The floor itself is checked on
    the robots as they load in tests/integration/test_cavitation_default.py."""
    if name not in _CACHE:
        robot = hp.load_robot(name)
        _CACHE[name] = robot.with_fluid(vapour_pressure=None) if robot.fluid.vapour_pressure is not None else robot
    return _CACHE[name]


@pytest.fixture(scope="session")
def arm() -> hp.Robot:
    return robot_by_name("arm_1dof")


@pytest.fixture(scope="session")
def paper() -> hp.Robot:
    return robot_by_name("paper_2dof")


@pytest.fixture(scope="session")
def paper_no_stops(paper) -> hp.Robot:
    """paper_2dof with its end stops switched off: leaving the stroke ends the run (status -6)."""
    r = paper
    for name in r.cylinder_names:
        r = r.replace_cylinder(name, end_stop_stiffness=0.0)
    return r


@pytest.fixture(scope="session")
def excavator() -> hp.Robot:
    return robot_by_name("excavator_3dof")


@pytest.fixture(scope="session")
def hyq() -> hp.Robot:
    if not HAVE_ERD:
        pytest.skip("example-robot-data not installed")
    return robot_by_name("hyq")


def random_posture(robot: hp.Robot, rng: np.random.Generator, spread: float = 0.15,
                   margin: float = 0.8) -> np.ndarray:
    """A random q near the nominal posture with every piston inside ``margin`` × L/2.

    Rejection sampling; ``spread`` [rad] is the std of the joint offsets.
    """
    from hydropin.physics.kinematics import cylinder_lengths

    half = 0.5 * robot.params.stroke
    data = robot.data()
    for _ in range(1000):
        q = robot.q_nominal + spread * rng.standard_normal(robot.nq)
        x = cylinder_lengths(robot, data, q) - robot.params.mid_length
        if np.all(np.abs(x) < margin * half):
            return q
    raise RuntimeError(f"no posture inside the stroke found for {robot.name}")


#: Node ids marked ``slow`` beside the decorated tests (the file says how they were chosen).
SLOW_LIST = Path(__file__).with_name("slow_tests.txt")


def slow_ids() -> frozenset[str]:
    """The node ids of :data:`SLOW_LIST`."""
    lines = (line.strip() for line in SLOW_LIST.read_text(encoding="utf-8").splitlines())
    return frozenset(line for line in lines if line and not line.startswith("#"))


def pytest_collection_modifyitems(config, items):
    slow = slow_ids()
    for item in items:
        if item.nodeid in slow:
            item.add_marker(pytest.mark.slow)
