"""Response objectives: what a run shows, the valve step response (or a controller's task).

e3, the peak endpoint force ‖pinv(J_eᵀ) Gᵀ f(t)‖₂ (the run's ``ee_force``, from
:func:`hydropin.physics.endpoint.endpoint_force`), the stroke margin, and the ratings a run asks of the
hydraulics: peak pressure, peak flow, the energy drawn from the supply. Each reads the run's
:class:`~hydropin.results.summary.Summary` when it has one (the compiled engine reduces the run in its
loop and keeps no samples), else the same quantities from the samples. All are maximised, so costs
enter with a minus sign.
"""

from __future__ import annotations

import numpy as np

from hydropin.design.objectives.base import Objective, has_cylinders, needs_end_effector
from hydropin.errors import DesignError
from hydropin.results.summary import refined_peak

__all__ = ["E3", "HYDRAULIC_ENERGY", "PEAK_FLOW", "PEAK_PRESSURE", "STROKE_MARGIN", "endpoint_force",
           "hydraulic_energy", "peak", "peak_flow", "peak_pressure", "stroke_margin"]


# --------------------------------------------------------------------------- e3
def peak(t: np.ndarray, y: np.ndarray) -> float:
    """max(y), refined by a parabola through the largest sample and its neighbours (uniform t)."""
    y = np.asarray(y, dtype=float)
    i = int(np.argmax(y))
    nb = (lambda k: float(y[k]) if 0 <= k < y.size else np.nan)   # noqa: E731  a neighbour, NaN past an end
    return refined_peak(np.asarray(t, dtype=float), i, nb(i - 1), float(y[i]), nb(i + 1))


def endpoint_force(robot, trajectory) -> float:
    """e3: peak of ‖J_e^{−T} Gᵀ f(t)‖₂ over the step response [N]."""
    if trajectory is None:
        raise DesignError("e3 needs the step-response trajectory.")
    summary = getattr(trajectory, "summary", None)
    if summary is not None and "ee_force_norm" in summary:   # reduced in the compiled loop, same samples
        return summary.peak_ee_force
    F = np.asarray(trajectory.ee_force)
    if F.ndim != 2 or F.shape[1] != 3:
        raise DesignError(f"e3 needs `ee_force` of shape (N, 3) in the trajectory (an end effector), got {F.shape}.")
    return peak(np.asarray(trajectory.t), np.linalg.norm(F, axis=1))


# --------------------------------------------------------------------------- margins
def stroke_margin(robot, trajectory) -> float:
    """The smallest stroke margin over the step response [1]: min over cylinders of
    1 − max_t |x_i(t)| / (L_i/2) (1: never left mid-stroke; 0: reached an end of its stroke).

    Reads the loop's summary when the trajectory has one (:class:`hydropin.results.summary.Summary`), else
    the piston positions ``x`` of the samples (the same numbers on the same samples).
    """
    if trajectory is None:
        raise DesignError("stroke_margin needs the step-response trajectory.")
    summary = getattr(trajectory, "summary", None)
    if summary is not None and "x" in summary:
        return float(np.min(summary.stroke_margin))
    x = np.asarray(trajectory.x, dtype=float)
    return float(np.min(1.0 - np.abs(x).max(axis=0) / (0.5 * robot.params.stroke)))


# --------------------------------------------------------------------------- ratings of the run
def _summary_or_arrays(trajectory, what: str):
    if trajectory is None:
        raise DesignError(f"{what} needs the task's trajectory.")
    return getattr(trajectory, "summary", None)


def peak_pressure(robot, trajectory) -> float:
    """Minus the largest chamber pressure over the run [Pa] (cylinder and hose rating)."""
    summary = _summary_or_arrays(trajectory, "peak_pressure")
    if summary is not None and "p_cap" in summary:
        return -summary.peak_pressure
    return -float(max(np.max(trajectory.p_cap), np.max(trajectory.p_head)))


def peak_flow(robot, trajectory) -> float:
    """Minus the largest valve flow max(|Q+|, |Q−|) over the run and the cylinders [m³/s] (valve sizing)."""
    summary = _summary_or_arrays(trajectory, "peak_flow")
    if summary is not None and "flow_cap" in summary:
        return -float(np.max(summary.peak_flow))
    return -float(max(np.max(np.abs(trajectory.flow_cap)), np.max(np.abs(trajectory.flow_head))))


def hydraulic_energy(robot, trajectory) -> float:
    """Minus the hydraulic energy drawn from the supply ∫ p_s Σ Q_supply dt [J] (pump sizing)."""
    summary = _summary_or_arrays(trajectory, "hydraulic_energy")
    if summary is not None and "supply_power" in summary:
        return -summary.supply_energy
    p_s = np.asarray(trajectory.p_supply, dtype=float)
    power = p_s * np.sum(np.asarray(trajectory.flow_supply), axis=1)
    t = np.asarray(trajectory.t, dtype=float)
    return -float(np.sum(0.5 * (power[1:] + power[:-1]) * np.diff(t)))


E3 = Objective("e3", endpoint_force, needs_trajectory=True, unit="N",
               description="peak endpoint force of the valve step response", uses_summary=True,
               supports=needs_end_effector)
STROKE_MARGIN = Objective("stroke_margin", stroke_margin, needs_trajectory=True, unit="1",
                          description="smallest stroke margin 1 - max|x|/(L/2) over the step response",
                          uses_summary=True, supports=has_cylinders)
PEAK_PRESSURE = Objective("peak_pressure", peak_pressure, needs_trajectory=True, unit="Pa", uses_summary=True,
                          description="minus the largest chamber pressure of the run", supports=has_cylinders)
PEAK_FLOW = Objective("peak_flow", peak_flow, needs_trajectory=True, unit="m³/s", uses_summary=True,
                      description="minus the largest valve flow of the run (valve sizing)", supports=has_cylinders)
HYDRAULIC_ENERGY = Objective("hydraulic_energy", hydraulic_energy, needs_trajectory=True, unit="J",
                             uses_summary=True, description="minus the energy drawn from the supply (pump sizing)",
                             supports=has_cylinders)
