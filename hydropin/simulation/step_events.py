"""What happened to each environment in one step of :class:`hydropin.simulation.stepping.Stepper`: flags, not
exceptions (``sim.step(u)`` returns them, ``sim.events`` keeps the last).

Step of the data flow: *simulation* (above *engines* and *results*).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from hydropin.engines.abi import STATS_COLUMNS, STATUS_TEXT, Status
from hydropin.errors import SimulationError

__all__ = ["StepEvents"]

_STATUS = STATS_COLUMNS.index("status")
_FAIL_CYLINDER = STATS_COLUMNS.index("fail_cylinder")


def _state_flag(name: str, doc: str) -> property:
    """A :class:`StepEvents` flag computed from the states when first read (``StepEvents._flag``)."""
    return property(lambda self: self._flag(name), doc=doc)


class StepEvents:
    """What happened to each environment in the last step: flags, not exceptions.

    Attributes
    ----------
    status : (n_envs,) int array
        :class:`hydropin.engines.abi.Status` code of the step (0: it finished).
    failed : (n_envs,) bool array
        The step did not finish (a piston left its stroke, non-finite values, a step underflow or a budget):
        the environment keeps the last state the loop accepted (the start of the integrator step that failed: for
        ``stroke``, still inside the stroke) and is not stepped on until it is reset.
    non_finite, stroke : (n_envs,) bool arrays
        The failure was non-finite values / a piston past its end cap (or a chamber crushed through a soft
        end stop); ``fail_cylinder`` names the cylinder (-1: none).
    end_stop : (n_envs,) bool array
        A piston is on an end stop at the end of the step (|x| > L/2: the stop's spring is compressed).
    cavitation : (n_envs,) bool array
        A chamber pressure is below the vapour threshold at the end of the step
        (:func:`hydropin.results.validity.vapour_threshold`).
    overpressure : (n_envs,) bool array
        A chamber pressure is above 1.5 times the relief (or else the supply) pressure at the end of the step
        (:data:`hydropin.results.validity.OVERPRESSURE_FACTOR`, the test of ``find_problems``): no real circuit gets
        there; a fixed step too long for the chambers' stiffness does (a smaller ``dt / substeps``, or an
        adaptive method).
    contact : (n_envs,) bool array
        An environment contact (``hp.environment.contact``, ``ground``, ``wall``) touches (penetration > 0)
        at the end of the step.
    terminated : (n_envs,) bool array
        ``failed`` (what ends a learning episode without a reset).
    reason : list of str
        Why each environment failed, in words ("" where it finished).

    Notes
    -----
    ``status``, ``failed``, ``non_finite``, ``stroke`` and ``fail_cylinder`` come with the step; the others
    are computed from the states on first access (one evaluation for all environments).
    """

    __slots__ = ("_stepper", "_stats", "_k", "_flags")

    def __init__(self, stepper: Any, k: int, stats: np.ndarray) -> None:
        self._stepper = stepper  # the Stepper (hydropin.simulation.stepping), for the flags read from its states
        self._k = k              # the step these are of
        self._stats = stats      # this step's own copy of the loop's statistics rows
        self._flags: dict | None = None

    @property
    def status(self) -> np.ndarray:
        return self._stats[:, _STATUS]

    @property
    def fail_cylinder(self) -> np.ndarray:
        return self._stats[:, _FAIL_CYLINDER]

    @property
    def failed(self) -> np.ndarray:
        return self._stats[:, _STATUS] != Status.OK

    @property
    def non_finite(self) -> np.ndarray:
        return self._stats[:, _STATUS] == Status.NON_FINITE

    @property
    def stroke(self) -> np.ndarray:
        return self._stats[:, _STATUS] == Status.STROKE

    @property
    def terminated(self) -> np.ndarray:
        return self.failed

    @property
    def reason(self) -> list[str]:
        """Why each environment failed this step, in words ("" where it finished; the text of its ``status``)."""
        return [STATUS_TEXT.get(code, f"status {code}") if code else "" for code in self.status.tolist()]

    @property
    def any_failed(self) -> bool:
        """True when some environment failed this step."""
        return bool(self._stats[:, _STATUS].any())

    def _flag(self, name: str) -> np.ndarray:
        flags = self._flags if self._flags is not None else {}
        if name not in flags:
            if self._stepper._k != self._k:
                raise SimulationError(f"`{name}` of an earlier step: it is computed from the states when first read, "
                                      "and the environments have been stepped since; read it before the next step.")
            flags = self._flags = {**flags, **self._stepper.state_flags(contact=name == "contact")}
        return flags[name]

    end_stop = _state_flag("end_stop", "(n_envs,) bool: a piston on an end stop at the end of the step.")
    cavitation = _state_flag("cavitation", "(n_envs,) bool: a chamber below the vapour threshold.")
    overpressure = _state_flag("overpressure", "(n_envs,) bool: a chamber above 1.5 x the relief (else supply) "
                               "pressure.")
    contact = _state_flag("contact", "(n_envs,) bool: an environment contact touches.")

    def __repr__(self) -> str:
        if self.status.size <= 8:
            why = [r for r in self.reason if r]
            return (f"StepEvents(failed={self.failed.tolist()}, status={self.status.tolist()}"
                    + (f", reason={self.reason})" if why else ")"))
        first = next((f": environment {b}, {r}" for b, r in enumerate(self.reason) if r), "")
        return f"StepEvents({int(self.failed.sum())} of {self.status.size} failed{first})"
