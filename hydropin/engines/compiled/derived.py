"""Derived trajectory quantities of the compiled engine, evaluated for all samples at once.

Step of the data flow: *engines / compiled -> trajectory*. The same casadi expressions as the
compiled RHS (``build_rhs_function(..., outputs="all")``) are generated as C, compiled once per
topology and cached like the simulation kernels, and evaluated over all output samples in one
call (casadi's virtual machine when there is no C compiler); numpy then assembles them into the
fields of :class:`hydropin.Trajectory` exactly as :func:`hydropin.results.trajectory.trajectory_from_states`
defines them (which re-evaluates the Python reference RHS per sample). :class:`DerivedColumns`
assembles each field on its own first request, from the one evaluation; :func:`state_arrays` gives
the fields that need no evaluation (the pressure form's pressures are state columns).
"""

from __future__ import annotations

import numpy as np

from hydropin.cache import Cache, memo
from hydropin.engines.compiled.codegen import build_eval_kernel, find_compiler, kernel_key
from hydropin.engines.compiled.rhs import build_rhs_function, topology_key
from hydropin.physics.endpoint import endpoint_force
from hydropin.physics.inputs import as_input
from hydropin.physics.representations.pressure import PressureRepresentation
from hydropin.physics.schema import ParamLayout, pack_params

__all__ = ["STATE_ARRAYS", "DerivedColumns", "derived_arrays", "evaluate_outputs", "evaluator_key", "pressure_arrays",
           "pressure_columns", "state_arrays"]

#: The derived arrays :func:`state_arrays` can give (which ones it does depends on the representation).
STATE_ARRAYS = ("p_cap", "p_head", "u", "external_force", "target")

#: casadi Functions of the derived quantities by topology, for runs without a C compiler.
_FUNCTIONS = Cache("engines.compiled.derived_functions", maxsize=64)


def output_layout(robot, representation: str) -> list[tuple[str, int]]:
    """Names and sizes of the outputs of ``build_rhs_function(..., outputs="all")``, in order."""
    m, nv = robot.m, robot.nv
    out = [("dx", robot.nx), ("l", m), ("x", m), ("xdot", m), ("G", m * nv), ("p_cap", m), ("p_head", m),
           ("flow_cap", m), ("flow_head", m), ("force", m), ("tau", nv), ("vol_cap", m), ("vol_head", m),
           ("Gt_force", nv), ("spool", m), ("p_supply", 1), ("flow_supply", m), ("leak_internal", m),
           ("leak_cap", m), ("leak_head", m), ("friction", m), ("end_stop", m), ("relief", 1),
           ("u_applied", m), ("tau_loads", nv), ("kinetic", 1), ("potential", 1)]
    if robot.end_effector_id is not None:
        out += [("ee_position", 3), ("ee_jacobian", 3 * nv)]
    return out


def _topology(robot, representation, with_external_force: bool) -> str:
    rep_key = representation.key() if hasattr(representation, "key") else str(representation)
    return memo(robot, ("topology", rep_key, with_external_force),      # the same memo as the kernels'
                lambda: topology_key(robot, representation, with_external_force=with_external_force))


def evaluator_key(robot, representation, with_external_force: bool = False) -> str:
    """The cache key of the compiled derived-array evaluator of ``robot`` in ``representation`` (its file is
    ``hp_eval_<key>.so`` in the kernel cache). The output layout is part of it: an evaluator is only ever
    loaded with the outputs it was built for."""
    return kernel_key("derived", _topology(robot, representation, with_external_force),
                      repr(output_layout(robot, representation)))


def output_evaluator(robot, representation, compiler: str | None = None):
    """A callable ``(X (N, nx), U (N, nu), P (np,) or (N, np)) -> {name: (N, k)}`` of every output of
    :func:`output_layout` (no external force), the compiled evaluator found once: for a caller that evaluates
    the same robot again and again (``hp.Simulator.step``'s views), without the lookup of each call."""
    layout = output_layout(robot, representation)
    cc = None if compiler == "none" else (compiler or find_compiler())
    if cc is None:
        return lambda X, U, P: _evaluate(robot, representation, False, X, U, P, compiler)
    nout = sum(k for _, k in layout)
    ev = build_eval_kernel(evaluator_key(robot, representation, False), lambda: _expand(_flat(robot, representation,
                                                                                             False, layout)),
                           nx=robot.nx, nu=robot.nu, np_=ParamLayout.of(robot).size, nout=nout, compiler=cc,
                           label=f"'{robot.name}'")
    offsets = []
    k = 0
    for name, size in layout:
        offsets.append((name, k, k + size))
        k += size

    def evaluate(X, U, P) -> dict[str, np.ndarray]:
        out = ev(X, U, P)
        return {name: out[:, a:b] for name, a, b in offsets}

    return evaluate


def _flat(robot, representation, with_external_force: bool, layout):
    import casadi as ca

    f = build_rhs_function(robot, representation, with_external_force=with_external_force,
                           name="hp_all", outputs="all")
    names = [f.name_out(i) for i in range(f.n_out())]
    sizes = [f.size1_out(i) * f.size2_out(i) for i in range(f.n_out())]
    if list(zip(names, sizes)) != layout:  # guards output_layout against the builder
        raise RuntimeError(f"derived output layout mismatch: {list(zip(names, sizes))} != {layout}")
    xs, us, ps = f.mx_in()
    return ca.Function("hp_all_flat", [xs, us, ps], [ca.vertcat(*[ca.vec(o) for o in f(xs, us, ps)])])


def _evaluate(robot, representation: str, with_external_force: bool, X, U, P,
              compiler: str | None = None) -> dict[str, np.ndarray]:
    """All outputs at N samples, each (N, k): compiled evaluator if possible, else casadi's VM."""
    layout = output_layout(robot, representation)
    topo = _topology(robot, representation, with_external_force)

    def flat():
        return _flat(robot, representation, with_external_force, layout)

    nout = sum(k for _, k in layout)
    N = X.shape[0]
    cc = None if compiler == "none" else (compiler or find_compiler())
    if cc is not None:
        ev = build_eval_kernel(evaluator_key(robot, representation, with_external_force), lambda: _expand(flat()),
                               nx=robot.nx, nu=robot.nu, np_=P.shape[-1], nout=nout, compiler=cc,
                               label=f"'{robot.name}'")
        out = ev(X, U, P)
    else:
        f = _FUNCTIONS.get(topo, lambda: _expand(flat()))
        # The parameter is tiled, not broadcast: casadi's map has mis-handled broadcast inputs.
        Pm = P.T if P.ndim == 2 else np.tile(P[:, None], (1, N))
        out = np.array(f.map(N)(X.T, U.T, Pm)).T
    res, k = {}, 0
    for name, size in layout:
        res[name] = out[:, k:k + size]
        k += size
    return res


def evaluate_outputs(robot, representation, X: np.ndarray, U: np.ndarray, P: np.ndarray, *,
                     names: tuple[str, ...] | None = None, compiler: str | None = None) -> dict[str, np.ndarray]:
    """Outputs of ``build_rhs_function(..., outputs="all")`` at N rows (no external force).

    Parameters
    ----------
    X : (N, nx) array
    U : (N, nu) array
    P : (np,) or (N, np) array
        One design's packed parameters, or one row per sample (many designs in one call).
    names : tuple of str, optional
        The outputs wanted (default all of :func:`output_layout`), each (N, k).
    """
    out = _evaluate(robot, representation, False, np.ascontiguousarray(X, dtype=float),
                    np.ascontiguousarray(U, dtype=float), np.asarray(P, dtype=float), compiler)
    return out if names is None else {k: out[k] for k in names}


def _expand(f):
    """An SX version of an MX wrapper (one flat expression graph, as the code generator likes)."""
    return f.expand()


def derived_arrays(robot, representation: str, t: np.ndarray, X: np.ndarray, inputs, *,
                   external_force=None, casimir_reference: str = "mid",
                   compiler: str | None = None, params: np.ndarray | None = None) -> dict[str, np.ndarray]:
    """All derived arrays of a trajectory (the Trajectory fields except ``t``, ``q``, ``v``, ``states``).

    Parameters
    ----------
    robot : Robot
    representation : str
    t : (N,) array [s]
    X : (N, nx) array
        States of ``representation``.
    inputs : hydropin.inputs.Input or None
    external_force : (3,) array [N], optional
    casimir_reference : {"mid", "area"}
    params : (np,) array, optional
        The packed parameters of ``robot`` (the simulation's own; saves packing them again).

    Returns
    -------
    dict of arrays, time-major (see :data:`hydropin.results.trajectory.ARRAYS`), plus ``G`` (N, m, nv), the
    moment arms ∂l/∂q [m/rad or m/m], and ``kinetic_potential`` (N,) [J].
    """
    return DerivedColumns(robot, representation, t, X, inputs, external_force=external_force,
                          casimir_reference=casimir_reference, compiler=compiler, params=params).all()


class DerivedColumns:
    """The columns of :func:`derived_arrays`, each assembled on first request from one evaluation of the
    generated outputs at every sample (made on the first request that needs it).

    The parameters are :func:`derived_arrays`'. :meth:`get` of a name gives the array :func:`derived_arrays`
    holds under it (the same code: bit for bit), :meth:`all` the whole dict.
    """

    #: The names :meth:`get` knows (the keys of :func:`derived_arrays`, ``target`` with a controller only).
    NAMES = ("p_cap", "p_head", "x", "xdot", "force", "tau", "flow_cap", "flow_head", "vol_cap", "vol_head", "spool",
             "flow_supply", "leak_internal", "leak_cap", "leak_head", "friction_force", "end_stop_force", "p_supply",
             "relief_flow", "u", "external_force", "G", "kinetic_potential", "power_loads", "target", "ee_position",
             "ee_force", "power_external")
    _RENAMED = {"friction_force": "friction", "end_stop_force": "end_stop", "u": "u_applied"}

    def __init__(self, robot, representation, t: np.ndarray, X: np.ndarray, inputs, *, external_force=None,
                 casimir_reference: str = "mid", compiler: str | None = None,
                 params: np.ndarray | None = None) -> None:
        self.robot, self.representation, self.compiler = robot, representation, compiler
        self.t = np.asarray(t, dtype=float)
        self.X = np.asarray(X, dtype=float)
        self.d = None if external_force is None else np.asarray(external_force, dtype=float).reshape(3)
        self.P = (pack_params(robot, casimir_reference=casimir_reference, external_force=self.d) if params is None
                  else params)
        self.inputs = inputs
        self._U = self._o = None
        self.values: dict[str, np.ndarray] = {}

    @property
    def U(self) -> np.ndarray:
        """The inputs at the samples (N, nu)."""
        if self._U is None:
            robot = self.robot
            self._U = as_input(self.inputs, robot.nu if robot.controller is not None else robot.m).values(self.t)
        return self._U

    @property
    def outputs(self) -> dict[str, np.ndarray]:
        """Every output of :func:`output_layout` at the samples, each (N, k) (evaluated on first use)."""
        if self._o is None:
            self._o = _evaluate(self.robot, self.representation, self.d is not None, self.X,
                                np.ascontiguousarray(self.U), self.P, self.compiler)
        return self._o

    def get(self, name: str) -> np.ndarray:
        """The column ``name`` of :data:`NAMES`; KeyError for another name (or ``target`` without a controller)."""
        try:
            return self.values[name]
        except KeyError:
            pass
        if name not in self.NAMES or (name == "target" and self.robot.controller is None):
            raise KeyError(name)
        self.values[name] = value = self._make(name)
        return value

    def all(self) -> dict[str, np.ndarray]:
        """:func:`derived_arrays`' dict (a new dict; the arrays are the ones :meth:`get` gives)."""
        return {name: self.get(name) for name in self.NAMES
                if name != "target" or self.robot.controller is not None}

    def _make(self, name: str) -> np.ndarray:
        robot = self.robot
        N, nv = self.t.size, robot.nv
        if name == "external_force":
            return np.zeros((N, 3)) if self.d is None else np.tile(self.d, (N, 1))
        if name == "target":
            U = self.U
            return U[:, :U.shape[1] // 2]
        o = self.outputs
        if name in ("p_supply", "relief_flow"):
            return o["p_supply" if name == "p_supply" else "relief"][:, 0]
        if name == "G":
            # The moment arms, column-major (m, nv) per sample -> (N, m, nv): not a Trajectory field, but the
            # validity checks after a run read them here instead of recomputing the kinematics.
            return o["G"].reshape(N, nv, robot.m).transpose(0, 2, 1)
        if name == "kinetic_potential":
            return o["kinetic"][:, 0] + o["potential"][:, 0]
        if name == "power_loads":
            return np.einsum("ij,ij->i", self.X[:, robot.nq:robot.nq + nv], o["tau_loads"])
        if name in ("ee_position", "ee_force", "power_external"):
            if "ee_position" not in o:
                return np.zeros(N) if name == "power_external" else np.empty((N, 0))
            if name == "ee_position":
                return o["ee_position"]
            Je = o["ee_jacobian"].reshape(N, nv, 3).transpose(0, 2, 1)         # column-major (3, nv) -> (N, 3, nv)
            if name == "ee_force":
                return endpoint_force(Je, o["Gt_force"])
            # Without an external force the power is zero: skip the (N, 3, nv) contraction.
            v = self.X[:, robot.nq:robot.nq + nv]
            return np.zeros(N) if self.d is None else np.einsum("ni,nij,nj->n", self.get("external_force"), Je, v)
        # u: the commands applied (a controller's output); the target input is kept as `target` then.
        return o[self._RENAMED.get(name, name)]

def pressure_columns(robot, rep) -> tuple[np.ndarray, np.ndarray] | None:
    """The state columns (m,) of the cap-side and head-side pressures when ``rep``'s chamber states are the
    pressures themselves (``pressures`` returns them as they are), else None."""
    if getattr(type(rep), "pressures", None) is not PressureRepresentation.pressures:
        return None
    m, start = robot.m, robot.nq + robot.nv
    return np.arange(start, start + m), np.arange(start + m, start + 2 * m)


def pressure_arrays(X: np.ndarray, columns: tuple[np.ndarray, np.ndarray]) -> dict[str, np.ndarray]:
    """``{"p_cap", "p_head"}`` (N, m) [Pa], C-ordered copies of the states' ``columns`` (:func:`pressure_columns`;
    ``take``, as a strided copy of a few columns goes row by row at several times the cost)."""
    return {"p_cap": X.take(columns[0], axis=1), "p_head": X.take(columns[1], axis=1)}


def state_arrays(robot, name: str, t: np.ndarray, X: np.ndarray, inputs=None, *, pressures=None, external_force=None,
                 evaluated_input: bool = True) -> dict[str, np.ndarray] | None:
    """The derived array ``name`` when it needs no evaluation of the physics, else None.

    Each value equals, bit for bit, the one :func:`derived_arrays` gives: the chamber pressures of a
    representation whose states are the pressures (columns of ``X``, copied), and with
    ``evaluated_input`` the commands without a controller (the input at the samples), the constant
    external force and a controller's targets.

    Parameters
    ----------
    robot : Robot
    name : str
        A Trajectory field.
    t : (N,) array [s]
    X : (N, nx) array
        The run's states.
    inputs : Input or None
    pressures : ((m,) array, (m,) array), optional
        The pressures' state columns, :func:`pressure_columns` of the run's representation (None: its states
        are not the pressures).
    external_force : (3,) array [N], optional
        The constant external force (a callable one: None is returned for ``external_force``).
    evaluated_input : bool
        The input is evaluated as :func:`derived_arrays` does (``Input.values(t)``, the compiled engine's
        derived arrays); False gives the pressures only.

    Returns
    -------
    dict or None
        ``{"p_cap", "p_head"}`` (N, m) [Pa] together, or ``{name: array}``.
    """
    if name in ("p_cap", "p_head"):
        return None if pressures is None else pressure_arrays(X, pressures)
    if not evaluated_input:
        return None
    m, ctrl = robot.m, robot.controller
    if name == "u" and ctrl is None:
        return {"u": np.ascontiguousarray(as_input(inputs, m).values(np.asarray(t, dtype=float)))[:, :m]}
    if name == "target":
        if ctrl is None:
            return {"target": None}
        U = np.ascontiguousarray(as_input(inputs, robot.nu).values(np.asarray(t, dtype=float)))
        return {"target": U[:, :U.shape[1] // 2]}
    if name == "external_force" and not callable(external_force):
        N = np.asarray(t).shape[0]
        if external_force is None:
            return {"external_force": np.zeros((N, 3))}
        return {"external_force": np.tile(np.asarray(external_force, dtype=float).reshape(3), (N, 1))}
    return None
