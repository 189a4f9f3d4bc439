"""Derived trajectory quantities: which engine computes them, and the reference definition.

:func:`trajectory_from_states` is the definition:
it re-evaluates the reference RHS (:class:`hydropin.engines.reference.ReferenceRHS`) at every
sample, so any engine's raw states give the same outputs. The compiled engine evaluates the same
single-source expressions for all samples at once in generated code
(:func:`hydropin.engines.compiled.derived.derived_arrays`); :func:`trajectory` picks one.
Either way :func:`assemble` adds the fluid terms (:mod:`hydropin.physics.energy`) and the robot's
metadata. :class:`RunArrays` gives a trajectory's arrays one at a time, each equal to :func:`trajectory`'s
bit for bit: the pressure form's pressures from the states, the compiled engine's other arrays from
one shared evaluation (:class:`~hydropin.engines.compiled.derived.DerivedColumns`).
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np

from hydropin.engines.base import RunOptions
from hydropin.engines.compiled.derived import DerivedColumns, derived_arrays, state_arrays
from hydropin.engines.reference import ReferenceRHS
from hydropin.physics.endpoint import endpoint_force
from hydropin.physics.energy import bristle_deflections, fluid_columns, joint_power, mechanical_energy
from hydropin.physics.inputs import as_input
from hydropin.physics.kinematics import frame_position, point_jacobian_frame
from hydropin.physics.representations import get_representation
from hydropin.physics.schema import unpack_params
from hydropin.results.summary import summarize
from hydropin.results.trajectory import ARRAYS, CIRCUIT_ARRAYS, OPTIONAL_ARRAYS, POWER_TERMS, Trajectory, robot_metadata

__all__ = ["FLUID_FIELDS", "RunArrays", "RunSource", "assemble", "compiled_trajectory", "fluid_fields", "trajectory",
           "trajectory_from_states"]


def trajectory(robot, rep, t, X, P, options: RunOptions, stats: dict, *, engine: str, derived: str = "compiled",
               external_force=None) -> tuple[Trajectory, np.ndarray | None]:
    """The Trajectory of one run: derived quantities in generated code (compiled engine) or by the
    reference definition (:func:`trajectory_from_states`).

    Returns
    -------
    (Trajectory, G)
        ``G`` (N, m, nv) [m/rad or m/m] the moment arms at the samples when generated code computed
        them on the way (for the validity checks), else None.
    """
    if engine == "compiled" and derived == "compiled":
        d = None if options.external_force_frame is None else unpack_params(robot, P)[3]
        return compiled_trajectory(robot, t, X, representation=rep, inputs=options.inputs, stats=stats,
                                   external_force=d, compiler=options.engine_options.get("compiler"), params=P,
                                   moment_arms=True)
    frame = options.external_force_frame if external_force is not None else None
    return trajectory_from_states(robot, t, X, representation=rep, inputs=options.inputs, stats=stats,
                                  external_force=external_force, external_force_frame=frame), None


class RunSource(NamedTuple):
    """What the derived arrays of a set-up's runs read besides their samples (:class:`RunArrays`).

    Attributes
    ----------
    robot : Robot
    rep : Representation
    P : (np,) array
        The packed parameters.
    options : RunOptions
        The run options (the bound input, the external force's frame, the compiler).
    engine : str
        The engine that runs them.
    derived : str
        Who evaluates the derived arrays of a compiled run (``"compiled"`` or ``"reference"``).
    external_force : None, (3,) array or callable d(t) [N]
    pressures : ((m,) array, (m,) array) or None
        The pressures' state columns where the states hold them
        (:func:`~hydropin.engines.compiled.derived.pressure_columns`).
    """

    robot: Any
    rep: Any
    P: np.ndarray
    options: RunOptions
    engine: str
    derived: str
    external_force: Any = None
    pressures: Any = None


class RunArrays:
    """The derived arrays of one run, made when a lazy Trajectory first reads them
    (:meth:`hydropin.results.trajectory.Trajectory.deferred`'s callables are this object's methods).

    :meth:`compute` gives the complete trajectory (:func:`trajectory`); :meth:`alone` one array at a time,
    each equal to the complete one bit for bit: the pressures of the pressure form are the states' columns
    with either engine; with the compiled engine's derived arrays the commands, the external force and the
    targets are the input and the parameters at the samples
    (:func:`hydropin.engines.compiled.derived.state_arrays`), and every other array is assembled alone from
    one evaluation of the generated outputs, shared by all the arrays read
    (:class:`~hydropin.engines.compiled.derived.DerivedColumns`), the fluid terms (Casimirs, energy, power
    terms) together. ``"G"`` gives the moment arms. None (for the other engine's other arrays) means
    "with the complete trajectory".

    Parameters
    ----------
    source : RunSource
        The set-up's robot, representation, parameters and options.
    t : (N,) array [s]
    X : (N, nx) array
        The run's states.
    stats : dict
        Its stats, kept by the complete trajectory.
    """

    __slots__ = ("source", "t", "X", "stats", "_made")

    def __init__(self, source: RunSource, t, X, stats: dict) -> None:
        self.source, self.t, self.X, self.stats, self._made = source, t, X, stats, None

    def compute(self) -> tuple[Trajectory, np.ndarray | None]:
        """The complete trajectory and the moment arms (:func:`trajectory`)."""
        s = self.source
        return trajectory(s.robot, s.rep, self.t, self.X, s.P, s.options, self.stats, engine=s.engine,
                          derived=s.derived, external_force=s.external_force)

    def describe(self) -> dict:
        """The robot's metadata fields (:func:`robot_metadata`)."""
        return robot_metadata(self.source.robot)

    def summarize(self, traj: Trajectory):
        """``traj``'s :class:`~hydropin.results.summary.Summary` (:func:`~hydropin.results.summary.summarize`)."""
        return summarize(self.source.robot, traj)

    def alone(self, name: str) -> dict | None:
        """``name``'s array and what came with it, or None for "only with the complete trajectory"."""
        s = self.source
        compiled = s.engine == "compiled" and s.derived == "compiled"
        d = self._force() if compiled and name == "external_force" else None
        got = state_arrays(s.robot, name, self.t, self.X, s.options.inputs, pressures=s.pressures, external_force=d,
                           evaluated_input=compiled)
        if got is not None or not compiled:
            return got
        if name in FLUID_FIELDS:
            return fluid_fields(s.robot, self.X, self._columns())
        if name in DerivedColumns.NAMES:
            try:
                return {name: self._columns().get(name)}
            except KeyError:     # `target` without a controller
                return None
        return None

    def _force(self):
        """The constant external force of the compiled run, as :func:`trajectory` reads it."""
        made, s = self._started(), self.source
        if "d" not in made:
            made["d"] = None if s.options.external_force_frame is None else unpack_params(s.robot, s.P)[3]
        return made["d"]

    def _columns(self) -> DerivedColumns:
        made, s = self._started(), self.source
        if "columns" not in made:
            made["columns"] = DerivedColumns(s.robot, s.rep, self.t, self.X, s.options.inputs,
                                             external_force=self._force(),
                                             compiler=s.options.engine_options.get("compiler"), params=s.P)
        return made["columns"]

    def _started(self) -> dict:
        if self._made is None:
            self._made = {}
        return self._made


#: The Trajectory fields :func:`assemble` makes from :func:`~hydropin.physics.energy.fluid_columns`.
FLUID_FIELDS = ("casimir_cap", "casimir_head", "energy", *(k for k in POWER_TERMS.values()
                                                          if k not in ("power_external", "power_loads")))
#: The columns :func:`~hydropin.physics.energy.fluid_columns` reads.
_FLUID_INPUTS = ("xdot", "vol_cap", "vol_head", "p_cap", "p_head", "flow_cap", "flow_head", "leak_internal",
                 "leak_cap", "leak_head", "friction_force", "end_stop_force", "p_supply", "flow_supply", "relief_flow")


def fluid_fields(robot, states: np.ndarray, columns: DerivedColumns) -> dict[str, np.ndarray]:
    """The fields of :data:`FLUID_FIELDS`, as :func:`assemble` makes them from the same columns."""
    cols = {k: columns.get(k) for k in _FLUID_INPUTS}
    if robot.circuit.lugre:
        cols["bristle"] = bristle_deflections(robot, states)
    v = states[:, robot.nq:robot.nq + robot.nv]
    fl = fluid_columns(robot, v, cols, columns.get("kinetic_potential"))
    return {k: fl[k] for k in FLUID_FIELDS}


def trajectory_from_states(robot, t: np.ndarray, states: np.ndarray, *, representation: str = "pressure",
                           inputs=None, stats: dict | None = None, external_force=None,
                           casimir_reference: str = "mid", external_force_frame: str | None = None) -> Trajectory:
    """Build a :class:`Trajectory` from raw states of any representation (reference evaluation).

    Parameters
    ----------
    robot : Robot
    t : (N,) array [s]
    states : (N, nx) array
        State vectors ``[q, v, h1, h2]`` of ``representation``.
    inputs : Input, optional
        The valve input used (re-evaluated at the samples); None for closed valves.
    stats : dict, optional
        Integrator statistics to keep.
    external_force : None, (3,) array or callable d(t) [N]
    external_force_frame : str or int, optional
        Frame of the external force (default: the end effector).
    """
    t = np.asarray(t, dtype=float)
    states = np.asarray(states, dtype=float)
    n, m, nq, nv = t.shape[0], robot.m, robot.nq, robot.nv
    ctrl = robot.controller
    inp = as_input(inputs, robot.nu if ctrl is not None else m)
    rhs = ReferenceRHS(robot, representation, inp, external_force, casimir_reference, external_force_frame)
    names = ("p_cap", "p_head", "vol_cap", "vol_head", "x", "xdot", "u", "flow_cap", "flow_head", "force")
    circuit = ("spool", "flow_supply", "leak_internal", "leak_cap", "leak_head", "friction_force", "end_stop_force")
    cols = {k: np.zeros((n, m)) for k in names + circuit}
    cols.update(p_supply=np.empty(n), relief_flow=np.zeros(n))
    ne = 3 if robot.end_effector_id is not None else 0
    cols.update(tau=np.empty((n, nv)), ee_position=np.empty((n, ne)), ee_force=np.empty((n, ne)),
                external_force=np.zeros((n, 3)), power_external=np.zeros(n), power_loads=np.zeros(n))
    energy = np.empty(n)
    model, data = robot.model, rhs.data
    for i in range(n):
        ev = rhs.evaluate(t[i], states[i], dynamics=False)
        q, v = states[i, :nq], states[i, nq:nq + nv]
        for k, val in zip(names, (ev.p_cap, ev.p_head, ev.vol_cap, ev.vol_head, ev.kin.x, ev.kin.xdot, ev.u,
                                  ev.flow_cap, ev.flow_head, ev.force)):
            cols[k][i] = val
        cols["tau"][i] = ev.tau
        ht = ev.terms
        for k, val in zip(circuit, (ht.spool, ht.flow_supply, ht.leak_internal, ht.leak_cap, ht.leak_head,
                                    ht.friction, ht.end_stop)):
            if val is not None:
                cols[k][i] = val
        cols["p_supply"][i] = ht.p_supply
        if ht.relief is not None:
            cols["relief_flow"][i] = ht.relief
        cols["external_force"][i] = ev.external_force
        if rhs.last_terms.tau_loads is not None:
            cols["power_loads"][i] = joint_power(v, rhs.last_terms.tau_loads)
        energy[i] = mechanical_energy(model, data, q, v)
        if ev.force_jacobian is not None:
            cols["power_external"][i] = joint_power(v, ev.force_jacobian.T @ ev.external_force)
        if ne:
            Je = point_jacobian_frame(robot, data, q, robot.end_effector_id, kinematics_done=True)
            cols["ee_position"][i] = frame_position(robot, data, robot.end_effector_id)
            cols["ee_force"][i] = endpoint_force(Je[None], (ev.kin.G.T @ ev.force)[None])[0]
    if ctrl is not None:
        cols["target"] = inp.values(t)[:, :robot.nu // 2]
    return assemble(robot, t, states, rhs.rep.name, cols, energy, stats)


def compiled_trajectory(robot, t, X, *, representation: str, inputs, stats: dict, external_force=None,
                        casimir_reference: str = "mid", compiler: str | None = None,
                        params: np.ndarray | None = None, moment_arms: bool = False):
    """A :class:`hydropin.Trajectory` with derived quantities from :func:`derived_arrays`.

    With ``moment_arms=True``: ``(Trajectory, G (N, m, nv))``, the moment arms at the samples too.
    """
    t = np.asarray(t, dtype=float)
    X = np.asarray(X, dtype=float)
    cols = derived_arrays(robot, representation, t, X, inputs, external_force=external_force,
                          casimir_reference=casimir_reference, compiler=compiler, params=params)
    G = cols.pop("G")
    traj = assemble(robot, t, X, get_representation(representation, robot).name, cols,
                    cols.pop("kinetic_potential"), stats)
    return (traj, G) if moment_arms else traj


def assemble(robot, t, states, representation: str, columns: dict[str, np.ndarray], kinetic_potential,
             stats: dict | None) -> Trajectory:
    """A Trajectory from states and per-sample columns (any engine): adds fluid terms and metadata.

    ``columns`` holds p_cap, p_head, vol_cap, vol_head, x, xdot, u, flow_cap, flow_head, force, tau,
    ee_position, ee_force, external_force, power_external; ``kinetic_potential`` is (N,) [J].
    """
    nq, nv = robot.nq, robot.nv
    v = states[:, nq:nq + nv]
    held = ("t", "q", "v", "states")
    if robot.circuit.lugre:   # the bristles' stored energy and rates (docs/friction.md)
        columns = {**columns, "bristle": bristle_deflections(robot, states)}
    fl = fluid_columns(robot, v, columns, kinetic_potential)
    values = {k: columns[k] for k in (*ARRAYS, *CIRCUIT_ARRAYS, *OPTIONAL_ARRAYS) if k in columns and k not in held}
    values.update({k: fl[k] for k in POWER_TERMS.values() if k in fl})
    values.update(casimir_cap=fl["casimir_cap"], casimir_head=fl["casimir_head"], energy=fl["energy"],
                  **robot_metadata(robot))
    return Trajectory.from_parts(np.asarray(t, dtype=float), states[:, :nq].copy(), v.copy(), states.copy(),
                                 representation, dict(stats or {}), values)
