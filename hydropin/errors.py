"""Exception hierarchy: every error hydropin raises derives from :class:`HydropinError`.

Each class also subclasses the matching builtin so ``except ValueError`` keeps working.
Messages name the culprit (file, element, cylinder, argument), what was expected, what
arrived, and how to fix it. Warnings (:class:`HydropinWarning`) go through :func:`warn`, which
points them at the user's line.
"""

import dataclasses
import os
import sys
import warnings


class HydropinError(Exception):
    """Base class of all hydropin errors."""


class AnnotationError(HydropinError, ValueError):
    """A cylinder annotation (URDF element or sidecar TOML) is malformed or inconsistent."""


class RobotNotFoundError(HydropinError, FileNotFoundError):
    """A robot name or URDF path could not be resolved."""


class ModelError(HydropinError, ValueError):
    """The URDF / Pinocchio model cannot be used (unsupported joint, unknown frame, ...)."""


class StateError(HydropinError, ValueError):
    """A state vector or initial condition has the wrong shape or is physically impossible."""


class SimulationError(HydropinError, RuntimeError):
    """A simulation failed or was asked for with invalid options."""


class OptionError(SimulationError, ValueError):
    """An invalid argument or option of ``simulate``, ``simulate_batch`` or an engine.

    A ``ValueError`` (invalid arguments raise ``ValueError`` subclasses) and a :class:`SimulationError`,
    so a handler of either catches it.
    """


class SimulationInterrupted(SimulationError):
    """A run stopped by Ctrl-C / SIGTERM or by its wall-clock budget (``max_wall_time``)."""


class TrajectoryFileError(HydropinError, ValueError):
    """A saved trajectory file is missing, corrupt or of an unknown format."""


class DesignError(HydropinError, ValueError):
    """A design space, design vector or sweep definition is invalid."""


class OutputError(HydropinError, OSError):
    """An output file or folder cannot be written."""


class HydropinWarning(UserWarning):
    """A result or an input that is allowed but probably not what was meant.

    Issued with :func:`warnings.warn`: a run that left the model's range of validity (a cavitating or
    over-pressured chamber, a piston on its end stop, a cylinder through a dead point, a joint past its
    URDF limits; :mod:`hydropin.results.validity`), or a robot with suspicious numbers (a supply pressure in bar
    or MPa instead of Pa). Turn them into errors with ``-W error::hydropin.HydropinWarning`` or
    ``warnings.simplefilter("error", hydropin.HydropinWarning)``.
    """


def _outside_hydropin() -> int:
    """The ``stacklevel`` of a :func:`warnings.warn` in the caller of this function that points at
    the first frame outside hydropin. Warnings are issued at varying depths (``simulate`` or
    ``simulate_compiled``; a robot built by ``load_robot``, ``with_fluid`` or a user's
    ``dataclasses.replace``, always through a dataclass ``__init__``: generated code, file
    ``<string>``, skipped like :mod:`dataclasses` itself)."""
    package = os.path.dirname(os.path.abspath(__file__)) + os.sep
    stdlib = os.path.abspath(dataclasses.__file__)

    def ours(code) -> bool:
        path = code.co_filename
        return (path == "<string>" and code.co_name == "__init__") or os.path.abspath(path) == stdlib \
            or os.path.abspath(path).startswith(package)

    frame, level = sys._getframe(2), 2   # 1: this function's caller (warn)
    while frame is not None and ours(frame.f_code):
        frame, level = frame.f_back, level + 1
    return level


def warn(message: str) -> None:
    """Issue ``message`` as a :class:`HydropinWarning` attributed to the first line outside hydropin."""
    warnings.warn(message, HydropinWarning, stacklevel=_outside_hydropin())
