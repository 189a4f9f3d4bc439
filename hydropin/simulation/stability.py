"""A fixed step against the stability of the robot it integrates: :func:`rk4_step_problem` says why an RK4 step
outside RK4's stability region at the start (the linearised RHS's eigenvalues) blows up, :func:`check_rk4_step`
warns it before a Simulator steps, and :func:`mode_component` names the state a mode lies along.

Step of the data flow: *simulation* (beside :mod:`hydropin.simulation.auto`, whose linearisation it uses).
"""

from __future__ import annotations

import math

import numpy as np

from hydropin.cache import memo
from hydropin.errors import HydropinError, warn
from hydropin.simulation.auto import linearise
from hydropin.simulation.preparation import default_atol, packed_params

__all__ = ["check_rk4_step", "rk4_step_problem", "mode_component", "RK4_MAX_SUBSTEPS"]


def mode_component(robot, rep, vec: np.ndarray) -> str:
    """The state component a mode's eigenvector ``vec`` (nx,) lies along most, a pressure and an angle on one
    footing (each scaled by its default absolute tolerance), named as :func:`state_component` names it."""
    from hydropin.engines.base import state_component

    scale = default_atol(robot, rep, 1.0)
    return state_component(robot, int(np.argmax(np.abs(vec) / scale)), rep.name)


def _rk4_excess(z: np.ndarray) -> np.ndarray:
    """|R(z)| of RK4's stability function R(z) = 1 + z + z²/2 + z³/6 + z⁴/24 over what the ODE itself does
    in a step, max(1, e^Re z) (a linearisation that grows, e.g. a load past its balance, may grow as the ODE
    does): > 1 where RK4 amplifies a mode that the ODE does not."""
    R = np.abs(1.0 + z * (1.0 + z * (0.5 + z * (1.0 / 6.0 + z / 24.0))))
    return R / np.maximum(1.0, np.exp(np.minimum(z.real, 700.0)))


#: RK4 sub-steps :func:`rk4_step_problem` looks for before it names only method='auto'.
RK4_MAX_SUBSTEPS = 1000


def check_rk4_step(robot, rep, x0: np.ndarray, h: float, *, dt: float | None = None) -> None:
    """Warn when RK4's step ``h`` [s] lies outside its stability region at ``x0``: :func:`rk4_step_problem`'s
    text as a :class:`~hydropin.errors.HydropinWarning`."""
    problem = rk4_step_problem(robot, rep, x0, h, dt=dt)
    if problem is not None:
        warn(problem)


def rk4_step_problem(robot, rep, x0: np.ndarray, h: float, *, dt: float | None = None) -> str | None:
    """Why RK4's step ``h`` [s] blows up from ``x0`` (a state vector of ``rep``, the valves closed), or None.

    Outside RK4's stability region the linearised state grows by ``max |R(h λ)| > 1`` per step (``λ`` the
    eigenvalues of ∂f/∂x, from central differences of the reference RHS) and a run from ``x0`` blows up
    within a few steps. The text names the mode, the growth per step and the fix that brings every ``h λ``
    inside the region: the ``substeps`` of the control period ``dt`` when it is given, else a smaller step
    ``dt``. None also when the model cannot be linearised there (the run's own checks name what is wrong).
    """
    try:
        P = packed_params(robot, None)
        with np.errstate(all="ignore"):
            _, A, _ = memo(robot, ("rk4_linearisation", rep.key(), np.asarray(x0, dtype=float).tobytes()),
                           lambda: linearise(robot, rep, x0, P, np.zeros(robot.m), compiled=False))
            if not np.all(np.isfinite(A)):
                return None
            lam, vec = np.linalg.eig(A)
    except (HydropinError, np.linalg.LinAlgError, ValueError, TypeError):
        return None
    gain = _rk4_excess(h * lam)
    k = int(np.argmax(gain))
    if gain[k] <= 1.0 + 1e-9:
        return None
    span = dt if dt is not None else h
    subs = next((n for n in range(2, RK4_MAX_SUBSTEPS + 1) if _rk4_excess(span / n * lam).max() <= 1.0 + 1e-9), None)
    growth = gain[k] * max(1.0, math.exp(min((h * lam[k]).real, 700.0)))
    text = (f"robot '{robot.name}': RK4 with a step of {h:.3g} s is unstable at the start state: its mode "
            f"λ = {lam[k]:.3g} rad/s (mostly {mode_component(robot, rep, vec[:, k])}) grows by |R(hλ)| = "
            f"{growth:.3g} per step, so the run blows up within a few steps")
    if subs is None:
        fix = (f"no step above {span / RK4_MAX_SUBSTEPS:.2g} s is stable there: use method='auto' (it chooses the "
               "integrator and its step) or 'ROS23' (implicit)")
    elif dt is not None:
        fix = (f"substeps={subs} (steps of {span / subs:.3g} s) is stable there, or method='auto' (it chooses the "
               "integrator and its step) or 'ROS23' (implicit, any step)")
    else:
        fix = (f"dt={span / subs:.3g} is stable there, or method='auto' (it chooses the integrator and its step) or "
               "'ROS23' (implicit, any step)")
    return f"{text}. {fix}."
