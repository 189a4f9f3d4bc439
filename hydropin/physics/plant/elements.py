"""The robot's elements (:mod:`hydropin.physics.plant.base`): which ones, in what order, their numbers and states, and
their part of the right-hand side.

Step of the data flow: *robot -> engines*. Loads come first (the given ones, then the defaults of
:func:`hydropin.environment.default_loads`), then the controller; their numbers and states follow
that order in the parameter and state vectors. The functions at the end are called by
:func:`hydropin.physics.cylinders.system_terms` with numbers (reference engine) or symbols (compiled engine).
"""

from __future__ import annotations

import numpy as np

from hydropin.cache import ROBOT_CACHE, memo
from hydropin.errors import ModelError
from hydropin.physics.plant.base import Controller, PlantContext
from hydropin.physics.plant.environment import default_loads

__all__ = ["elements_of", "share_default_loads", "plant_key", "element_numbers", "n_element_params", "n_element_states",
           "element_state_names", "element_scale", "input_size", "controller_of", "split_numbers", "split_states",
           "loads_torque", "controller_command", "sampled_update", "sample_period"]


# ----------------------------------------------------------------------------- the robot's elements
def elements_of(robot) -> tuple:
    """The robot's elements in state/parameter order: loads first, then the controller (memoised)."""
    return _plant(robot)[0]


def _plant(robot) -> tuple:
    """``(elements, number of element states)`` of the robot, kept per design."""
    def make():
        out = _elements(robot)
        return out, sum(e.n_state(robot) for e in out)
    return memo(robot, ("elements",), make)


def _elements(robot) -> tuple:
    given = tuple(robot.elements or ())
    loads = [e for e in given if e.role == "load"] + list(default_loads(robot, given))
    ctrl = [e for e in given if e.role == "controller"]
    if len(ctrl) > 1:
        raise ModelError(f"robot '{robot.name}': {len(ctrl)} controllers attached; a robot has at most one "
                         "(combine the loops in one controller, e.g. hp.control.force(..., outer=position)).")
    out = tuple(e.bound(robot) for e in loads + ctrl)
    stateful = [e.kind for e in out if e.role == "load" and e.n_state(robot)]
    if stateful:   # system.system_terms gives states to the controller only
        raise ModelError(f"robot '{robot.name}': loads {stateful} declare states; only a controller may have "
                         "states (give the load's dynamics to a controller, or make it stateless).")
    return out


def share_default_loads(robot, *variants) -> None:
    """Give ``variants`` (designs of ``robot``'s model without explicit elements, like ``robot``) the default
    loads ``robot`` has bound, instead of binding them again: they are bound to the model only, and their
    numbers are read per design (:func:`element_numbers`)."""
    bound = _plant(robot)
    for variant in variants:
        ROBOT_CACHE.put(variant, ("elements",), bound)


def controller_of(robot) -> Controller | None:
    ctrl = [e for e in elements_of(robot) if e.role == "controller"]
    return ctrl[0] if ctrl else None


def plant_key(robot) -> str:
    """Structure of every element (part of the topology key of generated code)."""
    return memo(robot, ("plant_key",), lambda: "|".join(f"{type(e).__qualname__}:{e.key(robot)}"
                                                        for e in elements_of(robot)))


def element_numbers(robot) -> np.ndarray:
    """All elements' runtime numbers, concatenated."""
    parts = [np.asarray(e.numbers(robot), dtype=float).ravel() for e in elements_of(robot)]
    return np.concatenate(parts) if parts else np.zeros(0)


def n_element_params(robot) -> int:
    return memo(robot, ("n_element_params",), lambda: int(element_numbers(robot).size))


def n_element_states(robot) -> int:
    return _plant(robot)[1]


def element_state_names(robot) -> list[str]:
    return [n for e in elements_of(robot) for n in e.state_names(robot)]


def element_scale(robot) -> np.ndarray:
    parts = [np.asarray(e.state_scale(robot), dtype=float) for e in elements_of(robot)]
    return np.concatenate(parts) if parts else np.zeros(0)


def input_size(robot) -> int:
    """Length of the generated code's input vector: the controller's targets, else one command per cylinder."""
    ctrl = controller_of(robot)
    return max(robot.m if ctrl is None else ctrl.n_input(robot), 1)


def sample_period(robot) -> float | None:
    ctrl = controller_of(robot)
    return None if ctrl is None or ctrl.rate is None else 1.0 / float(ctrl.rate)


def _bounds(robot) -> tuple:
    """``((start, stop) of the numbers, (start, stop) of the states)`` per element (memoised: the
    reference engine splits at every RHS evaluation)."""
    def make():
        out, kp, ks = [], 0, 0
        for e in elements_of(robot):
            n_p, n_s = int(np.asarray(e.numbers(robot)).size), e.n_state(robot)
            out.append(((kp, kp + n_p), (ks, ks + n_s)))
            kp, ks = kp + n_p, ks + n_s
        return tuple(out)

    return memo(robot, ("element_bounds",), make)


def split_numbers(robot, P_elements) -> list:
    """Each element's slice of the elements' parameter block (numbers or symbols)."""
    return [P_elements[a:b] for (a, b), _ in _bounds(robot)]


def split_states(robot, z_elements) -> list:
    """Each element's slice of the element states."""
    return [z_elements[a:b] for _, (a, b) in _bounds(robot)]


# ----------------------------------------------------------------------------- the equations' use
def loads_torque(xp, robot, ctx: PlantContext, numbers: list):
    """Σ of the loads' joint torques (nv,), or None when the robot has no loads."""
    tau = None
    for e, p in zip(elements_of(robot), numbers):
        if e.role != "load":
            continue
        t = e.torque(xp, ctx, p)
        if t is not None:
            tau = t if tau is None else tau + t
    return tau


def controller_command(xp, robot, ctx: PlantContext, numbers: list, states: list, r):
    """``(u (m,), rates of the controller's states)`` or ``(None, [])`` without a controller."""
    for e, p, z in zip(elements_of(robot), numbers, states):
        if e.role == "controller":
            return e.command(xp, ctx, p, z, r)
    return None, []


def sampled_update(xp, robot, ctx: PlantContext, numbers: list, states: list, r):
    """The element states after a sample instant (only the controller's change), as a list."""
    out = []
    for e, p, z in zip(elements_of(robot), numbers, states):
        if e.role == "controller" and e.rate is not None:
            out += list(e.update(xp, ctx, p, z, r))
        else:
            out += [z[i] for i in range(e.n_state(robot))]
    return out
