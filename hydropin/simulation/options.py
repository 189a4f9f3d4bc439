"""Every option of a run in one place: :class:`SimOptions`, one documented default each, checked once.

``hp.simulate``, ``hp.simulate_batch``, ``hp.prepare`` and :class:`hydropin.Simulator` all take these
options (as keywords, or as one ``SimOptions``). What can be checked without the robot and the run's
duration is checked when the options are made; the rest (the ``atol`` shape, ``dt`` and ``t_eval``
against the duration, the method on the chosen engine) when a run is set up
(:func:`hydropin.simulation.setup.prepare_run`).
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np

from hydropin.engines import ENGINES
from hydropin.engines.base import MAX_OUTPUT_BYTES
from hydropin.engines.integrators import FIXED_STEP_METHODS, ROSENBROCK_METHODS, SCIPY_METHODS
from hydropin.errors import OptionError
from hydropin.physics.representations import REFERENCES, REPRESENTATIONS, Representation

__all__ = ["SimOptions", "METHODS", "ENGINE_NAMES", "DEFAULT_MAX_STEPS", "DEFAULT_ACCURACY", "positive",
           "check_choice", "check_accuracy", "value_key"]

COMPILED_ONLY_METHODS = ROSENBROCK_METHODS
#: Every integrator a run may ask for (``"auto"`` besides: the choice of :mod:`hydropin.simulation.auto`).
METHODS = SCIPY_METHODS + FIXED_STEP_METHODS + COMPILED_ONLY_METHODS
#: What ``engine=`` accepts.
ENGINE_NAMES = ("auto", *ENGINES)
#: Step budget of a run (per design).
DEFAULT_MAX_STEPS = 50_000_000
#: Target max |q error| [rad] of ``method="auto"`` when ``accuracy`` is not given.
DEFAULT_ACCURACY = 1e-6


def positive(value, name: str, unit: str, allow_inf: bool = False) -> float:
    """``value`` as a float if it is a positive number (finite unless ``allow_inf``), else an OptionError."""
    ok = isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, bool)
    val = float(value) if ok else float("nan")
    if not (val > 0 and (np.isfinite(val) or (allow_inf and val == np.inf))):
        raise OptionError(f"`{name}` must be a positive number{unit}, got {value!r}.")
    return val


def check_choice(name: str, value, allowed) -> None:
    """An OptionError unless ``value`` is one of the strings ``allowed``."""
    if not isinstance(value, str) or value not in allowed:
        raise OptionError(f"unknown {name} {value!r}; choose one of {list(allowed)}.")


def check_accuracy(accuracy) -> float:
    """``accuracy`` as a float if it is a positive finite number [rad], else an OptionError saying what to pass."""
    ok = isinstance(accuracy, (int, float, np.integer, np.floating)) and not isinstance(accuracy, (bool, np.bool_))
    val = float(accuracy) if ok else float("nan")
    if not (val > 0 and np.isfinite(val)):
        raise OptionError(
            f"`accuracy` must be a positive finite number, the target max |q error| over the run in rad "
            f"(e.g. 1e-6), got {accuracy!r}; pass accuracy=1e-6, or a fixed method with dt/rtol instead of "
            "method='auto'."
        )
    return val


def value_key(a) -> Any:
    """A hashable image of an option's value, exact and by value: a float itself (a zero with its sign), an int
    or a bool with its type (True == 1 == 1.0, but a bool duration is refused and 1.0 is not), an array or a
    list by its shape and bytes, anything else itself (a string, None, a representation instance)."""
    t = type(a)
    if t is float:
        return a if a else (float, a.hex())
    if t is str or a is None:
        return a
    if t is int or t is bool or isinstance(a, (np.integer, np.bool_)):
        return (t, int(a))
    if isinstance(a, np.floating):
        return (t, float(a).hex())
    if isinstance(a, (np.ndarray, list, tuple)):
        arr = np.asarray(a, dtype=float)
        return (arr.shape, arr.tobytes())
    hash(a)    # a value that cannot be keyed raises TypeError here
    return a


def _read_only_copy(a) -> np.ndarray:
    out = np.array(a, dtype=float)   # a copy: a later change to the caller's array must not reach the options
    out.flags.writeable = False
    return out


@dataclasses.dataclass(frozen=True, eq=False)
class SimOptions:
    """The options of a simulation, checked when they are made: ``hp.SimOptions(method="auto", accuracy=1e-6)``.

    Pass them to :class:`hydropin.Simulator`, or their fields as keywords to ``hp.simulate``,
    ``hp.simulate_batch`` and ``hp.prepare``. Immutable; :meth:`replace` makes a changed copy. Two
    SimOptions with the same values are equal (arrays by their numbers).

    Attributes
    ----------
    engine : {"auto", "compiled", "reference"}
        ``"auto"`` (default): the compiled engine (generated C, the whole time loop in C) when casadi can be
        imported and the run can be compiled, else the reference engine (numpy and Pinocchio, a Python
        loop). A run the compiled engine cannot do (a Python callable input u(t) or force d(t), a force
        at a frame other than the end effector, a scipy-only method such as Radau or LSODA, a robot
        without cylinders) runs on the reference engine. ``"compiled"`` refuses such a run by name.
    method : str
        Integrator, default ``"RK45"``: a ``solve_ivp`` method (RK45, RK23, DOP853, Radau, BDF, LSODA;
        the compiled engine runs RK45 and RK23), fixed-step ``"RK4"`` / ``"ABM4"`` (step ``dt``),
        ``"ROS23"`` (Rosenbrock 2(3) with the exact Jacobian; compiled engine), ``"RODAS4"`` (Hairer-Wanner's
        L-stable Rosenbrock 4(3) with the exact Jacobian; compiled engine), ``"RODAS4P2"`` (its improvement
        for stiff modes driven by the input, Steinebach 2020: fewer steps than ROS23 at tight tolerances on
        smooth inputs; compiled engine), or ``"auto"``: the
        integrator and its step or tolerance chosen from the linearised stiffness and the input's
        bandwidth for a target ``accuracy`` (:func:`hydropin.simulation.auto.choose_method`; the choice
        is in ``stats["auto_*"]``; on the reference engine a Rosenbrock choice runs as Radau).
    rtol : float
        Relative tolerance of adaptive methods, default 1e-8.
    atol : None, float or (nx,) array
        Absolute tolerance; default None: per component ``rtol`` × (1 for q [rad] and v [rad/s], p_s [Pa]
        for each hydraulic entry: :func:`hydropin.simulation.setup.default_atol`).
    dt : float [s] or None
        Step of the fixed-step methods; default None: 1e-5 s.
    accuracy : float [rad] or None
        With ``method="auto"``: the target max |q error| over the run; default None: 1e-6 rad.
    representation : str or Representation
        State form of the run, default ``"pressure"`` (also ``"casimir"``, ``"reduced"``, a registered
        form's name, or an instance).
    initial_representation : str or Representation
        The form of an ``x0`` given as a vector, default ``"pressure"``.
    casimir_reference : {"mid", "area"}
        Reference volume of the Casimir forms, default ``"mid"`` (physics.md §3).
    t_eval : (N,) array [s] or None
        Output times; default None: the solver's steps (adaptive) or every step (fixed) of a single run,
        101 evenly spaced samples of a batch (whose designs share one grid).
    max_step : float [s]
        Largest step of adaptive methods, default inf (unlimited).
    first_step : float [s] or None
        First step of adaptive methods, default None (automatic).
    max_steps : int
        Step budget per design, default 50 000 000; a run stops with a message beyond it, and a run
        known to need more is refused before it starts.
    max_wall_time : float [s]
        Wall-clock budget per call, default inf (none); Ctrl-C stops any engine within milliseconds.
    max_output_bytes : int
        Memory budget of a call's outputs (states, derived arrays, a Python loop's grid), default 2 GiB;
        a run that would need more is refused before it starts.
    progress : bool or None
        A progress bar on stderr in simulated seconds with an ETA (both engines). Default None: when
        stderr is a terminal and the run lasts more than :data:`hydropin.progress.AUTO_DELAY` seconds.
    warn : bool
        Check the finished run's samples and issue one :class:`~hydropin.errors.HydropinWarning` per cause
        (a cavitating or over-pressured chamber, a piston on its end stop, a dead point, a joint past its
        URDF limits; :mod:`hydropin.results.validity`), default True. The compiled loop reduces what the
        check reads as it writes the samples.
    compiler : str or None
        C compiler of the compiled engine, default None (found on the path); ``"none"`` runs casadi's VM.
    derived : {"compiled", "reference"} or None
        How the compiled engine computes a trajectory's derived arrays, default None (``"compiled"``,
        generated code); ``"reference"``: the numpy functions.

    Raises
    ------
    OptionError
        A value that is not what the option takes, naming it and the fix.
    """

    engine: str = "auto"
    method: str = "RK45"
    rtol: float = 1e-8
    atol: Any = None
    dt: float | None = None
    accuracy: float | None = None
    representation: Any = "pressure"
    initial_representation: Any = "pressure"
    casimir_reference: str = "mid"
    t_eval: Any = None
    max_step: float = math.inf
    first_step: float | None = None
    max_steps: int = DEFAULT_MAX_STEPS
    max_wall_time: float = math.inf
    max_output_bytes: int = MAX_OUTPUT_BYTES
    progress: bool | None = None
    warn: bool = True
    compiler: str | None = None
    derived: str | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.engine, str) or self.engine not in ENGINE_NAMES:
            raise OptionError(f"unknown engine {self.engine!r}; choose one of {list(ENGINES)} (or 'auto').")
        if self.method != "auto":
            check_choice("method", self.method, METHODS)
        positive(self.rtol, "rtol", "")
        if self.atol is not None:
            try:
                a = np.array(self.atol, dtype=float)
            except (TypeError, ValueError):
                a = np.full(1, np.nan)
            if a.ndim > 1 or not np.all(np.isfinite(a)) or np.any(a <= 0):
                raise OptionError(f"`atol` must be a positive scalar or a (nx,) array, got {self.atol!r}.")
        if self.dt is not None:
            positive(self.dt, "dt", " of seconds")
        if self.method == "auto":
            if self.dt is not None:
                raise OptionError("method='auto' chooses the step itself; drop `dt`, or pick a fixed method "
                                  "(method='RK4', dt=...).")
            if self.accuracy is not None:
                check_accuracy(self.accuracy)
        elif self.accuracy is not None:
            raise OptionError(f"`accuracy` is the target of method='auto'; with method={self.method!r} set `rtol` or "
                              "`dt` instead, or pass method='auto'.")
        if not isinstance(self.representation, Representation):
            if not isinstance(self.representation, str) or self.representation not in REPRESENTATIONS:
                raise OptionError(f"unknown representation {self.representation!r}; choose one of "
                                  f"{sorted(REPRESENTATIONS)} (or register your own with "
                                  "hydropin.representations.register).")
        if not isinstance(self.initial_representation, Representation):
            check_choice("`initial_representation`", self.initial_representation, sorted(REPRESENTATIONS))
        check_choice("casimir_reference", self.casimir_reference, REFERENCES)
        if self.t_eval is not None:
            try:
                te = _read_only_copy(self.t_eval)
            except (TypeError, ValueError):
                raise OptionError("`t_eval` must be a 1-dimensional array of times [s].") from None
            if te.ndim != 1 or te.size == 0:
                raise OptionError("`t_eval` must be a non-empty 1-dimensional array of times [s].")
            # finite, sorted and within [0, duration]: checked with the run's duration (prepare_run)
            # The one field set after the dataclass's own __init__: the checked, read-only copy of the
            # caller's times (a later change to the caller's array must not reach a kept set-up).
            object.__setattr__(self, "t_eval", te)
        if self.atol is not None and isinstance(self.atol, (np.ndarray, list, tuple)):
            object.__setattr__(self, "atol", _read_only_copy(self.atol))
        positive(self.max_step, "max_step", " of seconds", allow_inf=True)
        if self.first_step is not None:
            positive(self.first_step, "first_step", " of seconds")
        ms = self.max_steps
        if isinstance(ms, bool) or not isinstance(ms, (int, np.integer)) or ms < 1:
            raise OptionError(f"`max_steps` must be a positive integer, got {ms!r}.")
        positive(self.max_wall_time, "max_wall_time", " of seconds", allow_inf=True)
        positive(self.max_output_bytes, "max_output_bytes", " of bytes", allow_inf=True)
        if self.progress is not None and not isinstance(self.progress, (bool, np.bool_)):
            raise OptionError(f"`progress` must be True, False or None (when stderr is a terminal), "
                              f"got {self.progress!r}.")
        if self.compiler is not None and not isinstance(self.compiler, str):
            raise OptionError(f"`compiler` must be a C compiler's name or path, or 'none' (casadi's VM), "
                              f"got {self.compiler!r}.")
        if self.derived is not None and self.derived not in ("compiled", "reference"):
            raise OptionError(f"`derived` must be 'compiled' or 'reference', got {self.derived!r}.")

    @classmethod
    def from_keywords(cls, options: dict, *, what: str = "hp.simulate") -> "SimOptions":
        """SimOptions from a dict of keyword options (``max_steps=None`` meaning the default); an OptionError
        names unknown keywords."""
        unknown = sorted(set(options) - set(FIELDS))
        if unknown:
            engine = options.get("engine", "auto")
            where = f"the {engine} engine" if engine in ENGINES else f"{what} (engine={engine!r})"
            raise OptionError(f"unknown options {unknown} for {where}; known: {list(FIELDS)} "
                              "(the fields of hp.SimOptions).")
        if "max_steps" in options and options["max_steps"] is None:
            options = {**options, "max_steps": DEFAULT_MAX_STEPS}
        return cls(**options)

    def replace(self, **changes) -> "SimOptions":
        """A copy with ``changes`` (checked like new options)."""
        return SimOptions.from_keywords({**self.as_dict(), **changes}) if changes else self

    def as_dict(self) -> dict:
        """The options as ``{field: value}``."""
        return {name: getattr(self, name) for name in FIELDS}

    def key(self) -> tuple:
        """A hashable image of every value (numbers by type and bits, arrays by their bytes)."""
        return tuple(value_key(getattr(self, name)) for name in FIELDS)

    def engine_options(self) -> dict:
        """The options the compiled engine reads beyond the common ones (``compiler``, ``derived``), as given."""
        return {k: v for k, v in (("compiler", self.compiler), ("derived", self.derived)) if v is not None}

    @property
    def target_accuracy(self) -> float:
        """``accuracy``, or :data:`DEFAULT_ACCURACY` when it is not given [rad]."""
        return DEFAULT_ACCURACY if self.accuracy is None else float(self.accuracy)

    def __eq__(self, other) -> bool:
        return isinstance(other, SimOptions) and self.key() == other.key()

    def __hash__(self) -> int:
        return hash(self.key())


#: The option names, in the order of :class:`SimOptions`.
FIELDS = tuple(f.name for f in dataclasses.fields(SimOptions))
