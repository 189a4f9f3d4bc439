"""The result of a simulation: the times, the states and metadata; derived arrays on first access.

A :class:`Trajectory` holds ``t``, the states (``states`` and their ``q``, ``v`` parts), the
representation and the run's statistics. Every other array (pressures, forces, flows, energy,
powers, ...; :data:`ARRAYS`) and the robot's metadata are read through one :class:`Derived`
object, which computes them on first access, each alone where the engine can give it so and the
others together (:mod:`hydropin.results.derived` says how), or holds them when they were given (a
loaded file, a trajectory built by hand). Files are :mod:`hydropin.io.trajectory_file`'s.
"""

from __future__ import annotations

import dataclasses
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np

from hydropin.errors import HydropinError, TrajectoryFileError
from hydropin.io import trajectory_file
from hydropin.io.trajectory_file import (
    ARRAYS,
    CIRCUIT_ARRAYS,
    FORMAT,
    MAX_LOAD_BYTES,
    OPTIONAL_ARRAYS,
    POWER_TERMS,
    check_design_table,
)
from hydropin.physics.plant.elements import n_element_states
from hydropin.results.plotting import plot_trajectory

__all__ = ["ARRAYS", "CIRCUIT_ARRAYS", "OPTIONAL_ARRAYS", "POWER_TERMS", "FORMAT", "MAX_LOAD_BYTES", "Derived",
           "LazyTrajectory", "METADATA_FIELDS", "Trajectory", "check_design_table", "design_fingerprint",
           "design_table", "robot_fingerprint", "robot_for_trajectory", "robot_metadata"]

#: Fields that describe the robot (:func:`robot_metadata`), computed apart from the arrays.
METADATA_FIELDS = ("robot_name", "cylinder_names", "joint_names", "robot_fingerprint", "design_fingerprint",
                   "design", "robot_source", "element_states")
_METADATA = frozenset(METADATA_FIELDS)
#: Fields a :class:`Trajectory` holds itself; every other field is read through its :class:`Derived`.
STATE_FIELDS = ("t", "q", "v", "states", "representation", "stats")


#: A value not known yet (None is a field's value).
_UNKNOWN = object()


class Derived:
    """The derived arrays and the robot's metadata of one trajectory, computed on first access.

    Parameters
    ----------
    compute : callable () -> Trajectory or (Trajectory, G), optional
        The complete trajectory (called once, on first access of a derived array that ``alone`` does not
        give); ``G`` (N, m, nv) [m/rad or m/m] the moment arms at the samples, when computed on the way.
    describe : callable () -> dict, optional
        :func:`robot_metadata` of the robot (called once, on first access of a metadata field).
    summarize : callable (Trajectory) -> Summary, optional
        Makes ``traj.summary`` (:mod:`hydropin.results.summary`) on first access.
    alone : callable (name) -> dict or None, optional
        The arrays that can be had without the complete trajectory, asked for ``name`` before ``compute``
        is called: a dict holding ``name`` (and what came with it), or None for "only with the others".
        Each value must equal, bit for bit, the one ``compute`` would give (``compute`` does not replace it).

    Attributes
    ----------
    values : dict
        name -> array (or metadata value) of what is known so far.
    moment_arms : (N, m, nv) array or None
        The moment arms, when the engine computed them with the derived arrays.
    summary : Summary or None
    """

    __slots__ = ("values", "moment_arms", "summary", "_compute", "_describe", "_summarize", "_alone")

    def __init__(self, compute: Callable | None = None, describe: Callable | None = None,
                 summarize: Callable | None = None, alone: Callable | None = None) -> None:
        self.values: dict[str, Any] = {}
        self.moment_arms = None
        self.summary = None
        self._compute, self._describe, self._summarize = compute, describe, summarize
        self._alone = alone if compute is not None else None

    @property
    def done(self) -> bool:
        """True once the derived arrays are known (computed together, or each one read)."""
        return self._compute is None or _DERIVED_FIELDS <= self.values.keys()

    def arms(self):
        """The moment arms (N, m, nv) when the engine computes them with the derived arrays (computing them:
        alone when ``alone`` gives ``"G"``, else with the others), else None."""
        if self.moment_arms is None and self._compute is not None:
            got = self._alone("G") if self._alone is not None else None
            if got is not None:
                self.moment_arms = got["G"]
            else:
                self.compute()
        return self.moment_arms

    def get(self, name: str) -> Any:
        """The value of ``name``, computing the arrays (or the metadata) if it is not known yet."""
        values = self.values
        value = values.get(name, _UNKNOWN)
        if value is not _UNKNOWN:
            return value
        metadata = name in _METADATA
        if metadata and self._describe is not None:
            describe, self._describe = self._describe, None
            for key, val in describe().items():
                values.setdefault(key, val)
            if name in values:
                return values[name]
        if self._alone is not None and not metadata:
            got = self._alone(name)
            if got is not None and name in got:
                for key, val in got.items():
                    values.setdefault(key, val)
                return values[name]
        if self._compute is not None:
            self.compute()
            return self.values[name]
        raise AttributeError(name)

    def compute(self) -> None:
        """Compute the derived arrays now (nothing when they are known)."""
        compute, self._compute = self._compute, None
        if compute is None:
            return
        self._alone = None
        got = compute()
        full, G = got if isinstance(got, tuple) else (got, None)
        for key, val in full.derived.values.items():
            self.values.setdefault(key, val)
        self.moment_arms = G

    def summary_of(self, traj: "Trajectory"):
        """``traj``'s summary, made on first call; AttributeError when there is no way to make one."""
        if self.summary is None:
            summarize, self._summarize = self._summarize, None
            if summarize is None:
                raise AttributeError("this trajectory carries no summary; use "
                                     "hydropin.results.summary.summarize(robot, traj).")
            self.summary = summarize(traj)
        return self.summary

    def complete(self) -> "Derived":
        """Every value computed, as a new holder without the callables (what a copy or a pickle keeps)."""
        if not self.done:
            self.compute()
        if self._describe is not None:
            self.get("robot_name")
        out = Derived()
        out.values = dict(self.values)
        out.summary = self.summary
        return out


@dataclass
class Trajectory:
    """A simulated trajectory; all arrays time-major (see :data:`ARRAYS` for shapes and units).

    The fields are its constructor's arguments (``dataclasses.replace`` and ``dataclasses.fields``
    see all of them); ``t``, ``q``, ``v``, ``states``, ``representation`` and ``stats`` are held by
    the trajectory, the others by :attr:`derived`, which computes them on first access for a
    trajectory returned by :func:`hydropin.simulate`. Pickling, saving and ``dataclasses.replace``
    see a complete trajectory.

    Attributes
    ----------
    robot_name : str
    representation : str
    cylinder_names, joint_names : list of str
    stats : dict
        ``rhs_count``, ``steps``, ``wall_time`` [s], ``method``, ``engine``, ``rtol``, ``atol``, …
    robot_source : dict
        Where the robot came from (:attr:`hydropin.Robot.origin`): ``robot`` (bundled name, absolute
        path, or ``"example-robot-data:<path>"``) and ``annotations`` (absolute sidecar path or None);
        a saved file adds ``robot_relative`` / ``annotations_relative``, the paths relative to the
        file's folder. ``hydropin replay`` loads the robot from it.
    derived : Derived
        The holder of every other field.
    """

    t: np.ndarray
    q: np.ndarray
    v: np.ndarray
    p_cap: np.ndarray
    p_head: np.ndarray
    casimir_cap: np.ndarray
    casimir_head: np.ndarray
    x: np.ndarray
    xdot: np.ndarray
    u: np.ndarray
    flow_cap: np.ndarray
    flow_head: np.ndarray
    force: np.ndarray
    tau: np.ndarray
    ee_position: np.ndarray
    ee_force: np.ndarray
    external_force: np.ndarray
    energy: np.ndarray
    power_damping: np.ndarray
    power_friction: np.ndarray
    power_external: np.ndarray
    power_hydraulic: np.ndarray
    states: np.ndarray
    spool: np.ndarray | None = None
    p_supply: np.ndarray | None = None
    flow_supply: np.ndarray | None = None
    leak_internal: np.ndarray | None = None
    leak_cap: np.ndarray | None = None
    leak_head: np.ndarray | None = None
    friction_force: np.ndarray | None = None
    end_stop_force: np.ndarray | None = None
    relief_flow: np.ndarray | None = None
    power_leakage: np.ndarray | None = None
    power_end_stop: np.ndarray | None = None
    power_pump: np.ndarray | None = None
    power_relief: np.ndarray | None = None
    power_loads: np.ndarray | None = None
    target: np.ndarray | None = None
    #: States after the circuit's in ``states`` (a controller's integrators and held command).
    element_states: int = 0
    robot_name: str = ""
    representation: str = "pressure"
    cylinder_names: list[str] = field(default_factory=list)
    joint_names: list[str] = field(default_factory=list)
    robot_fingerprint: str = ""
    design_fingerprint: str = ""
    design: dict[str, Any] = field(default_factory=dict)
    stats: dict[str, Any] = field(default_factory=dict)
    robot_source: dict[str, Any] = field(default_factory=dict)

    def __new__(cls, *args, **kwargs):
        self = super().__new__(cls)
        self.derived = Derived()     # before __init__ sets the fields it holds
        return self

    @classmethod
    def deferred(cls, t, states, nq: int, nv: int, representation: str, stats: dict, derive: Callable,
                 metadata: Callable, summary: Callable | None = None, alone: Callable | None = None) -> "Trajectory":
        """A trajectory of ``t`` and ``states`` whose other fields are computed on first access.

        Parameters
        ----------
        t : (N,) array [s]
        states : (N, nx) array
        nq, nv : int
        representation : str
        stats : dict
        derive : callable () -> Trajectory or (Trajectory, G)
            The complete trajectory (:class:`Derived`'s ``compute``).
        metadata : callable () -> dict
            :func:`robot_metadata` of the robot (called once).
        summary : callable (trajectory) -> Summary, optional
            Makes ``traj.summary`` on first access.
        alone : callable (name) -> dict or None, optional
            The arrays computed one at a time (:class:`Derived`'s ``alone``), tried before ``derive``.
        """
        self = object.__new__(cls)      # its own Derived, not the empty one of __new__
        self.__dict__.update(t=t, q=states[:, :nq], v=states[:, nq:nq + nv], states=states,
                             representation=representation, stats=stats,
                             derived=Derived(derive, metadata, summary, alone))
        return self

    @classmethod
    def from_parts(cls, t, q, v, states, representation: str, stats: dict, values: dict[str, Any]) -> "Trajectory":
        """A complete trajectory from its held fields and the values of the others (no keyword-by-keyword
        constructor).

        Parameters
        ----------
        t : (N,) array [s]
        q, v : (N, nq), (N, nv) arrays [rad or m, rad/s or m/s]
        states : (N, nx) array
        representation : str
        stats : dict
        values : dict
            Every other field by name (:data:`ARRAYS`, :data:`CIRCUIT_ARRAYS`, the metadata); absent
            optional arrays are None.
        """
        self = object.__new__(cls)
        derived = Derived()
        derived.values = {**_DEFAULTS, **values}
        self.__dict__.update(t=t, q=q, v=v, states=states, representation=representation, stats=stats,
                             derived=derived)
        return self

    def __len__(self) -> int:
        return int(self.t.shape[0])

    @property
    def materialised(self) -> bool:
        """True once the derived arrays have been computed (always for a trajectory given its arrays)."""
        return self.derived.done

    @property
    def moment_arms(self) -> np.ndarray | None:
        """The moment arms G (N, m, nv) [m/rad or m/m] at the samples when the engine computed them with
        the derived arrays (computing those), else None."""
        return self.derived.arms()

    @property
    def summary(self):
        """The run's :class:`~hydropin.results.summary.Summary` (full level: pressures, strokes, forces, flows,
        the supply energy and the endpoint force), made on first access; AttributeError for a trajectory
        without one (use :func:`hydropin.results.summary.summarize`)."""
        return self.derived.summary_of(self)

    @property
    def power(self) -> dict[str, np.ndarray]:
        """The power terms of dH/dt (physics.md §5, docs/circuits.md §7), each (N,) [W]: ``damping``,
        ``friction``, ``external``, ``hydraulic``, ``leakage``, ``end_stop``, ``pump``, ``relief``
        (a term a trajectory lacks is zero)."""
        zero = np.zeros_like(self.t, dtype=float)
        return {key: zero if getattr(self, name) is None else getattr(self, name) for key, name in POWER_TERMS.items()}

    @property
    def total_power(self) -> np.ndarray:
        """Sum of the power terms, equal to dH/dt (N,) [W]."""
        return sum(self.power.values())

    def __repr__(self) -> str:
        span = f"{self.t[0]:.4g}..{self.t[-1]:.4g} s" if len(self) else "empty"
        return f"Trajectory({self.robot_name!r}, {self.representation}, N={len(self)}, t={span})"

    def __getstate__(self) -> dict:
        state = dict(self.__dict__)
        state["derived"] = self.derived.complete()    # complete before it leaves the process
        return state

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)

    # ------------------------------------------------------------------ files
    def save(self, path: str | os.PathLike) -> Path:
        """Write an ``.npz`` (no pickle) atomically: an interrupted save leaves the old file intact.

        See :func:`hydropin.io.trajectory_file.write`; returns the path written (``.npz`` added).
        """
        meta = {"robot_name": self.robot_name, "representation": self.representation,
                "cylinder_names": self.cylinder_names, "joint_names": self.joint_names,
                "robot_fingerprint": self.robot_fingerprint, "design_fingerprint": self.design_fingerprint,
                "design": self.design, "stats": self.stats, "robot_source": self.robot_source,
                "element_states": self.element_states}
        arrays = {name: np.asarray(getattr(self, name)) for name in ARRAYS}
        arrays.update({name: np.asarray(getattr(self, name)) for name in (*CIRCUIT_ARRAYS, *OPTIONAL_ARRAYS)
                       if getattr(self, name) is not None})
        return trajectory_file.write(path, arrays, meta)

    @classmethod
    def load(cls, path: str | os.PathLike, *, max_bytes: int | None = None) -> "Trajectory":
        """Read a file written by :meth:`save`.

        Every array's shape and dtype is read from its ``.npy`` header and checked (float arrays
        only, shapes consistent with each other and with the metadata, total size within
        ``max_bytes``, default :data:`MAX_LOAD_BYTES`) before anything is decompressed, so a small
        file that inflates to gigabytes is refused, not loaded.

        Raises
        ------
        TrajectoryFileError
            Missing, corrupt, of another format, too large, or with inconsistent shapes or dtypes.
        """
        arrays, meta = trajectory_file.read(path, max_bytes=max_bytes)
        return cls(**arrays, **meta)

    # ------------------------------------------------------------------ plots
    def plot(self, path: str | os.PathLike | None = None, *, title: str | None = None, robot=None):
        """q (units per joint type), u, piston x in its stroke band, force, p+ and p− over time.

        See :func:`hydropin.results.plotting.plot_trajectory`; ``robot`` defaults to the recorded source.
        Returns the matplotlib figure.
        """
        return plot_trajectory(self, path, title=title, robot=robot)


class _Held:
    """A field of :class:`Trajectory` held by its :class:`Derived` (computed there on first access)."""

    __slots__ = ("name",)

    def __init__(self, name: str) -> None:
        self.name = name

    def __get__(self, obj, cls=None):
        if obj is None:
            return self
        derived = obj.derived
        value = derived.values.get(self.name, _UNKNOWN)   # (no KeyError raised on a first read: it costs more)
        return derived.get(self.name) if value is _UNKNOWN else value

    def __set__(self, obj, value) -> None:
        obj.derived.values[self.name] = value


#: Defaults of the fields a Derived holds (the optional arrays: None).
_DEFAULTS = {f.name: f.default for f in dataclasses.fields(Trajectory)
             if f.name not in STATE_FIELDS and f.default is not dataclasses.MISSING}
for _f in dataclasses.fields(Trajectory):
    if _f.name not in STATE_FIELDS:
        setattr(Trajectory, _f.name, _Held(_f.name))
del _f
#: The fields a Derived computes (every field but the held ones and the metadata).
_DERIVED_FIELDS = frozenset(f.name for f in dataclasses.fields(Trajectory)
                            if f.name not in STATE_FIELDS and f.name not in METADATA_FIELDS)

#: The name :func:`hydropin.simulate`'s trajectories had when they were a class of their own.
LazyTrajectory = Trajectory


# --------------------------------------------------------------------------- the robot's metadata
def robot_fingerprint(robot) -> str:
    """:meth:`hydropin.Robot.fingerprint` (matches files to robots)."""
    return robot.fingerprint()


def design_table(robot) -> dict[str, Any]:
    """:meth:`hydropin.Robot.design_table`."""
    return robot.design_table()


def design_fingerprint(robot) -> str:
    """:meth:`hydropin.Robot.design_fingerprint`."""
    return robot.design_fingerprint()


def robot_metadata(robot) -> dict[str, Any]:
    """The Trajectory fields that describe its robot (shared by every engine)."""
    return {"robot_name": robot.name, "cylinder_names": robot.cylinder_names,
            "joint_names": list(robot.model.names)[1:], "robot_fingerprint": robot_fingerprint(robot),
            "design_fingerprint": design_fingerprint(robot), "design": design_table(robot),
            "robot_source": dict(getattr(robot, "origin", None) or {}),
            "element_states": n_element_states(robot)}


def robot_for_trajectory(robot, traj: Trajectory):
    """The robot a trajectory was simulated with, given the robot loaded by its name.

    Returns ``robot`` when the design matches, else the design variant rebuilt from the design
    table saved with the trajectory (cylinders, fluid, joint damping, nominal posture).

    Raises
    ------
    TrajectoryFileError
        The trajectory belongs to another robot structure (name, joints or cylinders).
    """
    if traj.robot_fingerprint and traj.robot_fingerprint != robot_fingerprint(robot):
        raise TrajectoryFileError(
            f"the trajectory was simulated with robot '{traj.robot_name}' (cylinders {traj.cylinder_names}), "
            f"not with '{robot.name}' (cylinders {robot.cylinder_names}); load the robot it was made with."
        )
    design = traj.design
    if not traj.design_fingerprint or traj.design_fingerprint == design_fingerprint(robot) or not design:
        return robot
    check_design_table(design, robot.nv, robot.cylinder_names, nq=robot.nq)
    # Rows without `mid_length_given` follow the nominal-posture rule.
    rows = [{**row, "mid_length_given": bool(row.get("mid_length_given", False))}
            for row in design.get("cylinders", [])]
    try:
        return robot.with_design({**design, "cylinders": rows})
    except HydropinError as exc:
        raise TrajectoryFileError(f"the design table saved with the trajectory of '{traj.robot_name}' describes "
                                  f"an impossible robot: {exc}") from None
