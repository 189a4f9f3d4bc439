"""``hp.sensitivities``: exact derivatives of a run with respect to named design numbers and the initial state.

Step of the data flow: *simulation*. The parameters are named as in the robot files and the design table:
``"<cylinder>.<field>"`` for a field of :data:`hydropin.physics.schema.CYLINDER_FIELDS` (a pin point
``"<cylinder>.base_point"`` is its three coordinates, ``"<cylinder>.base_point[1]"`` one of them),
``"fluid.<field>"`` for :data:`hydropin.physics.schema.FLUID_FIELDS`, ``"joint_damping[i]"``, and ``"x0"`` /
``"x0[i]"`` for entries of the initial state vector (of the run's representation). Each name is an entry of
the packed parameter vector; the derivative is taken with every other entry held (a number the model derives
from another when a robot is built -- the mid-stroke length from the pin points, a derived end-stop damping --
stays at its value).

The forward sensitivity equations are generated with the RHS and integrated in the compiled C loop
(:mod:`hydropin.engines.compiled.sensitivity`): the same methods, with the step-size control including the
sensitivities. The reference (numpy) engine has no symbolic Jacobian: sensitivities are computed by the
compiled path only (a casadi virtual machine without a C compiler).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from hydropin.cache import memo
from hydropin.engines import ENGINES
from hydropin.engines.abi import Status
from hydropin.engines.compiled.engine import BoundKernel
from hydropin.engines.compiled.sensitivity import (
    OUTPUT_CHANNELS,
    build_output_jacobians,
    get_sensitivity_kernel,
    sensitivity_atol,
    sensitivity_scales,
)
from hydropin.engines.integrators import ROSENBROCK_METHODS
from hydropin.errors import OptionError, SimulationError
from hydropin.physics.inputs import as_input
from hydropin.physics.schema import CYLINDER_FIELDS, FLUID_FIELDS, ParamLayout
from hydropin.simulation.preparation import (
    initial_vector,
    make_representation,
    measured_channels,
    packed_params,
    prepare_run,
)

__all__ = ["sensitivities", "SensitivityRun", "Sensitivities", "parameter_directions", "CHANNELS"]

#: Channels a :class:`Sensitivities` gives with their derivatives (``"position"``: piston positions [m]).
CHANNELS = ("states", "q", "v", *OUTPUT_CHANNELS)


@dataclass(frozen=True)
class Directions:
    """Resolved parameter names: ``labels`` (k,) in the order of the derivatives, ``columns`` (packed-vector
    entries, first) and ``x0_columns`` (initial-state entries, after them)."""

    labels: tuple
    columns: tuple
    x0_columns: tuple


def _valid_names(robot) -> str:
    cyl = [f.name for f in CYLINDER_FIELDS]
    return (f"'<cylinder>.<field>' with <cylinder> one of {robot.cylinder_names} and <field> one of {cyl} (a "
            f"point field takes [0..2]); 'fluid.<field>' with <field> one of {[f.name for f in FLUID_FIELDS]}; "
            f"'joint_damping[i]' (i < {robot.nv}); 'x0' or 'x0[i]' (i < {robot.nx})")


def _index(text: str, name: str, n: int, robot) -> tuple[str, list[int]]:
    """``("base", [indices])`` of ``base`` or ``base[i]`` (all ``n`` entries without a subscript)."""
    if text.endswith("]") and "[" in text:
        base, _, sub = text[:-1].partition("[")
        try:
            i = int(sub)
        except ValueError:
            raise OptionError(f"parameter {name!r}: the subscript [{sub}] is not an integer; "
                              f"valid names: {_valid_names(robot)}.") from None
        if not 0 <= i < n:
            raise OptionError(f"parameter {name!r}: index {i} is outside [0, {n}); valid names: {_valid_names(robot)}.")
        return base, [i]
    return text, list(range(n))


def parameter_directions(robot, parameters) -> Directions:
    """Resolve parameter names (see the module docstring) into packed-vector and initial-state entries.

    Raises
    ------
    OptionError
        An unknown or repeated name, listing the valid ones.
    """
    if isinstance(parameters, str):
        parameters = [parameters]
    lay = ParamLayout.of(robot)
    widths = {f.name: f.width for f in CYLINDER_FIELDS}
    p_labels, columns, x_labels, x0_columns = [], [], [], []
    for name in parameters:
        if not isinstance(name, str):
            raise OptionError(f"parameter names must be strings, got {name!r}; valid names: {_valid_names(robot)}.")
        head, dot, rest = name.partition(".")
        if not dot:
            base, idx = _index(name, name, robot.nx if name.split("[")[0] == "x0" else robot.nv, robot)
            if base == "x0":
                x_labels += [f"x0[{i}]" for i in idx]
                x0_columns += idx
                continue
            if base == "joint_damping":
                for i in idx:
                    p_labels.append(f"joint_damping[{i}]")
                    columns.append(lay.damping_offset + i)
                continue
            raise OptionError(f"unknown parameter {name!r}; valid names: {_valid_names(robot)}.")
        if head == "fluid":
            if rest not in [f.name for f in FLUID_FIELDS]:
                raise OptionError(f"unknown fluid parameter {name!r}; valid names: {_valid_names(robot)}.")
            p_labels.append(name)
            columns.append(lay.fluid_offset(rest))
            continue
        if head not in robot.cylinder_names:
            raise OptionError(f"parameter {name!r}: no cylinder {head!r}; valid names: {_valid_names(robot)}.")
        i_cyl = robot.cylinder_names.index(head)
        fname = rest.split("[")[0]
        if fname not in widths:
            raise OptionError(f"parameter {name!r}: cylinders have no field {fname!r}; valid names: "
                              f"{_valid_names(robot)}.")
        base, idx = _index(rest, name, widths[fname], robot)
        off = lay.cylinder_offset(i_cyl, fname)
        for i in idx:
            p_labels.append(f"{head}.{fname}[{i}]" if widths[fname] > 1 else f"{head}.{fname}")
            columns.append(off + i)
    labels = p_labels + x_labels
    if len(set(labels)) != len(labels):
        dup = sorted({x for x in labels if labels.count(x) > 1})
        raise OptionError(f"parameters {dup} are named more than once; name each once.")
    if not labels:
        raise OptionError(f"no parameters given; valid names: {_valid_names(robot)}.")
    return Directions(tuple(labels), tuple(columns), tuple(x0_columns))


@dataclass
class Sensitivities:
    """A run with the derivatives of its samples with respect to ``names``.

    Attributes
    ----------
    t : (N,) array [s]
    names : tuple of str
        The directions θ (k,), in the order of the last axis of every derivative.
    values : (k,) array
        θ at which the run was made (SI; for an x0 entry, that entry of the start).
    states : (N, nx) array
        States of the run's representation.
    dstates : (N, nx, k) array
        ``∂states/∂θ``.
    """

    t: np.ndarray
    names: tuple
    values: np.ndarray
    states: np.ndarray
    dstates: np.ndarray
    robot: Any = field(repr=False, default=None)
    representation: Any = field(repr=False, default=None)
    P: np.ndarray = field(repr=False, default=None)
    inputs: Any = field(repr=False, default=None)
    columns: tuple = field(repr=False, default=())
    stats: dict = field(default_factory=dict)
    _outputs: dict | None = field(repr=False, default=None)

    def _channels(self) -> dict:
        if self._outputs is None:
            robot, rep = self.robot, self.representation
            fn = memo(robot, ("sensitivity_outputs", rep.key(), self.columns),
                      lambda: build_output_jacobians(robot, rep, list(self.columns)))
            N, m = self.t.size, robot.m
            U = self.inputs.values(self.t).reshape(N, -1) if robot.nu else np.zeros((N, 0))
            y, jx, jp = fn.map(N)(self.states.T, U.T, np.repeat(self.P[:, None], N, axis=1))
            y = np.asarray(y).T                                          # (N, 4 m)
            jx = np.asarray(jx).reshape(4 * m, N, robot.nx)   # map puts the N blocks side by side
            jx = np.transpose(jx, (1, 0, 2))
            dy = np.einsum("nyx,nxk->nyk", jx, self.dstates)
            kp = len(self.columns)
            if kp:
                jp = np.transpose(np.asarray(jp).reshape(4 * m, N, kp), (1, 0, 2))
                dy[:, :, :kp] += jp
            out = {}
            for c, name in enumerate(OUTPUT_CHANNELS):
                out[name] = (y[:, c * m:(c + 1) * m], dy[:, c * m:(c + 1) * m])
            self._outputs = out
        return self._outputs

    def channel(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        """``(values (N, w), derivatives (N, w, k))`` of a channel of :data:`CHANNELS`: ``states``, ``q`` [rad or m],
        ``v``, ``p_cap`` / ``p_head`` [Pa], ``force`` (rod forces A+p+ − A−p− minus friction, as the trajectory's
        ``force``) [N], ``position`` (piston positions from mid-stroke) [m]."""
        nq, nv = self.robot.nq, self.robot.nv
        if name == "states":
            return self.states, self.dstates
        if name == "q":
            return self.states[:, :nq], self.dstates[:, :nq]
        if name == "v":
            return self.states[:, nq:nq + nv], self.dstates[:, nq:nq + nv]
        if name in OUTPUT_CHANNELS:
            return self._channels()[name]
        raise OptionError(f"unknown channel {name!r}; choose one of {list(CHANNELS)}.")

    def derivative(self, channel: str, parameter: str | None = None) -> np.ndarray:
        """``∂channel/∂θ``: (N, w, k), or (N, w) for one ``parameter`` of :attr:`names`."""
        d = self.channel(channel)[1]
        if parameter is None:
            return d
        if parameter not in self.names:
            raise OptionError(f"no derivative with respect to {parameter!r}; this run has {list(self.names)}.")
        return d[..., self.names.index(parameter)]


class SensitivityRun:
    """One sensitivity set-up (kernel, options, directions) run for many parameter values and starts.

    ``SensitivityRun(robot, duration, inputs, parameters, **options)(x0, values=None)`` gives the
    :class:`Sensitivities` of :func:`sensitivities`; ``values`` (k_p,) replaces the packed entries of the
    parameter directions (the initial-state entries come from ``x0``). Options as :func:`sensitivities`.
    """

    def __init__(self, robot, duration: float, inputs=None, parameters=(), *, t_eval=None, method: str = "RK45",
                 rtol: float = 1e-8, atol=None, dt: float | None = None, max_step: float = np.inf,
                 max_steps: int | None = None, representation: str = "pressure",
                 initial_representation: str = "pressure", compiler: str | None = None,
                 max_wall_time: float = np.inf):
        self.robot = robot
        self.directions = parameter_directions(robot, parameters)
        rep = self.representation = make_representation(robot, representation)
        ctrl = robot.controller
        if ctrl is not None and inputs is not None:
            raise OptionError(f"robot '{robot.name}' runs under a {ctrl.kind} controller: its targets are the input; "
                              "pass `inputs=None` (as hp.simulate takes it).")
        self.initial_representation = initial_representation
        engine = ENGINES["compiled"]
        self.options, _ = prepare_run(robot, engine, rep, duration=duration, method=method, rtol=rtol, atol=atol,
                                      t_eval=t_eval, dt=dt, max_step=max_step, first_step=None,
                                      max_steps=max_steps, inputs=inputs, external_force=None,
                                      external_force_frame=None, max_wall_time=max_wall_time)
        d = self.directions
        self.kernel = get_sensitivity_kernel(robot, rep, d.columns, d.x0_columns, compiler=compiler,
                                             with_jacobian=method in ROSENBROCK_METHODS)
        self.P0 = packed_params(robot, None)

    @property
    def names(self) -> tuple:
        return self.directions.labels

    def start(self, x0) -> np.ndarray:
        """The start vector (nx,) of the run's representation."""
        return initial_vector(self.robot, x0, self.representation, self.initial_representation)

    def __call__(self, x0, values=None) -> Sensitivities:
        d, o, robot = self.directions, self.options, self.robot
        x = self.start(x0) if not (isinstance(x0, np.ndarray) and x0.shape == (robot.nx,)
                                   and self.initial_representation == self.representation.name) else x0
        P = self.P0.copy()
        if values is not None:
            values = np.asarray(values, dtype=float).reshape(-1)
            if values.shape != (len(d.columns),):
                raise OptionError(f"`values` must hold {len(d.columns)} numbers (the packed parameters "
                                  f"{list(d.labels[:len(d.columns)])}), got shape {values.shape}.")
            P[list(d.columns)] = values
        if not np.all(np.isfinite(P)):
            raise OptionError(f"robot '{robot.name}': a parameter value is not finite ({values!r}).")
        theta = P[list(d.columns)]
        scales = sensitivity_scales(theta, o.atol, d.x0_columns, o.rtol)
        atol = sensitivity_atol(o.atol, len(d.labels))
        inputs = o.inputs
        if robot.controller is not None:   # its targets start where the channels are at x0, as in hp.simulate
            inputs = as_input(robot.controller.target_input(robot, measured_channels(robot, self.representation, x)),
                              robot.nu)
        loop = BoundKernel(self.kernel, o.method, np.concatenate([P, scales])[None, :], duration=o.duration, dt=o.dt,
                           rtol=o.rtol, atol=atol, t_eval=o.t_eval, inputs=inputs, max_step=o.max_step,
                           max_steps=o.max_steps, max_wall_time=o.max_wall_time)
        t, Z, st, wall, _ = loop(self.kernel.initial(x[None, :], scales))
        if isinstance(Z, list):
            t, Z = t[0], Z[0]
        else:
            Z = Z[0]
        row = st[0]
        if row.status != Status.OK:
            raise SimulationError(f"the sensitivity run of robot '{robot.name}' failed at t = {row.t_stop:.6g} s: "
                                  f"{Status(int(row.status)).text}. Check the parameters {dict(zip(d.labels, theta))} "
                                  "and the input; a tighter `max_step` or method='RODAS4' may help a stiff run.")
        X, S = self.kernel.split(Z, scales)
        values_all = np.concatenate([theta, x[list(d.x0_columns)]])
        return Sensitivities(t=np.asarray(t), names=d.labels, values=values_all, states=X, dstates=S, robot=robot,
                             representation=self.representation, P=P, inputs=inputs, columns=d.columns,
                             stats={"wall_time": wall, "rhs_count": row.rhs_count, "steps": row.steps,
                                    "kernel": self.kernel.source, "kernel_time": self.kernel.build_time})


def sensitivities(robot, x0, duration: float = 1.0, inputs=None, parameters=(), *, t_eval=None,
                  method: str = "RK45", rtol: float = 1e-8, atol=None, **options: Any) -> Sensitivities:
    """The trajectory and its exact derivatives with respect to named parameters and the initial state.

    Parameters
    ----------
    robot : Robot
    x0 : State or (nx,) array
        The start (held when the parameters change: a State's pressures are numbers, not a rest state
        recomputed for the new parameters).
    duration : float [s]
    inputs : Input or None
        Valve spool input [m] (a kind the compiled loop has: sine, step, sampled, piecewise constant, ...).
    parameters : sequence of str
        Names (module docstring): ``"cyl1.internal_leakage"``, ``"fluid.bulk_modulus"``, ``"cyl2.rod_point"``,
        ``"joint_damping[0]"``, ``"x0"``, ``"x0[3]"``.
    t_eval : (N,) array [s], optional
        Output times (default: every accepted step of an adaptive method).
    method, rtol, atol :
        As :func:`hydropin.simulate` (compiled methods); ``atol`` is the states' (nx,); the loop integrates the
        sensitivities scaled by the parameters' magnitudes, ``|θ_j| ∂x/∂θ_j``, with the same tolerances
        (:mod:`hydropin.engines.compiled.sensitivity`).
    **options
        ``dt``, ``max_step``, ``max_steps``, ``representation`` ("pressure": the pressures are states),
        ``initial_representation``, ``compiler``, ``max_wall_time``.

    Returns
    -------
    Sensitivities
        ``t`` (N,), ``states`` (N, nx), ``dstates`` (N, nx, k) and :meth:`Sensitivities.channel` for ``q``, ``v``,
        ``p_cap``, ``p_head``, ``force``, ``position`` with their derivatives.

    Raises
    ------
    OptionError
        An unknown parameter name (the message lists the valid ones), bad options.
    SimulationError
        The run failed.
    """
    run = SensitivityRun(robot, duration, inputs, parameters, t_eval=t_eval, method=method, rtol=rtol, atol=atol,
                         **options)
    return run(x0)
