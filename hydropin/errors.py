"""Exception hierarchy: every error hydropin raises derives from :class:`HydropinError`.

Each class also subclasses the matching builtin so ``except ValueError`` keeps working.
Messages name the culprit (file, element, cylinder, argument), what was expected, what
arrived, and how to fix it.
"""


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

    A ``ValueError`` (invalid arguments raise ``ValueError`` subclasses); it also stays a
    :class:`SimulationError`, which such errors were before 0.2, so existing handlers keep working.
    """


class SimulationInterrupted(SimulationError):
    """A run stopped by Ctrl-C / SIGTERM or by its wall-clock budget (``max_wall_time``)."""


class TrajectoryFileError(HydropinError, ValueError):
    """A saved trajectory file is missing, corrupt or of an unknown format."""


class DesignError(HydropinError, ValueError):
    """A design space, design vector or sweep definition is invalid."""


class OutputError(HydropinError, OSError):
    """An output file or folder cannot be written."""
