"""Derived trajectory quantities of the compiled engine, evaluated for all samples at once.

Step of the data flow: *engines / compiled -> trajectory*. The same casadi expressions as the
compiled RHS (``build_rhs_function(..., outputs="all")``) are generated as C, compiled once per
topology and cached like the simulation kernels, and evaluated over all output samples in one
call (casadi's virtual machine when there is no C compiler); numpy then assembles them into the
fields of :class:`hydropin.Trajectory` exactly as :func:`hydropin.results.trajectory.trajectory_from_states`
defines them (which re-evaluates the Python reference RHS per sample).
"""

from __future__ import annotations

import numpy as np

from hydropin.cache import Cache, memo
from hydropin.engines.compiled.codegen import build_eval_kernel, find_compiler, kernel_key
from hydropin.engines.compiled.rhs import build_rhs_function, topology_key
from hydropin.physics.endpoint import endpoint_force
from hydropin.physics.inputs import as_input
from hydropin.physics.schema import pack_params

__all__ = ["derived_arrays", "evaluate_outputs", "evaluator_key"]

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


def _evaluate(robot, representation: str, with_external_force: bool, X, U, P,
              compiler: str | None = None) -> dict[str, np.ndarray]:
    """All outputs at N samples, each (N, k): compiled evaluator if possible, else casadi's VM."""
    layout = output_layout(robot, representation)
    topo = _topology(robot, representation, with_external_force)

    def flat():
        import casadi as ca

        f = build_rhs_function(robot, representation, with_external_force=with_external_force,
                               name="hp_all", outputs="all")
        names = [f.name_out(i) for i in range(f.n_out())]
        sizes = [f.size1_out(i) * f.size2_out(i) for i in range(f.n_out())]
        if list(zip(names, sizes)) != layout:  # guards output_layout against the builder
            raise RuntimeError(f"derived output layout mismatch: {list(zip(names, sizes))} != {layout}")
        xs, us, ps = f.mx_in()
        return ca.Function("hp_all_flat", [xs, us, ps], [ca.vertcat(*[ca.vec(o) for o in f(xs, us, ps)])])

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
    t = np.asarray(t, dtype=float)
    X = np.asarray(X, dtype=float)
    N, m, nv = t.size, robot.m, robot.nv
    d = None if external_force is None else np.asarray(external_force, dtype=float).reshape(3)
    P = pack_params(robot, casimir_reference=casimir_reference, external_force=d) if params is None else params
    ctrl = robot.controller
    U = as_input(inputs, robot.nu if ctrl is not None else m).values(t)
    o = _evaluate(robot, representation, d is not None, X, np.ascontiguousarray(U), P, compiler)
    col = o.__getitem__
    v = X[:, robot.nq:robot.nq + nv]
    ext = np.zeros((N, 3)) if d is None else np.tile(d, (N, 1))
    out = {k: col(k) for k in ("p_cap", "p_head", "x", "xdot", "force", "tau", "flow_cap", "flow_head", "vol_cap",
                               "vol_head", "spool", "flow_supply", "leak_internal", "leak_cap", "leak_head")}
    out.update(friction_force=col("friction"), end_stop_force=col("end_stop"), p_supply=col("p_supply")[:, 0],
               relief_flow=col("relief")[:, 0])
    # The moment arms, column-major (m, nv) per sample -> (N, m, nv): not a Trajectory field, but the
    # validity checks after a run read them here instead of recomputing the kinematics.
    # u: the commands applied (a controller's output); the target input is kept as `target` then.
    out.update(u=col("u_applied"), external_force=ext, G=o["G"].reshape(N, nv, m).transpose(0, 2, 1),
               kinetic_potential=o["kinetic"][:, 0] + o["potential"][:, 0])
    out["power_loads"] = np.einsum("ij,ij->i", v, col("tau_loads"))
    if ctrl is not None:
        out["target"] = U[:, :U.shape[1] // 2]
    if "ee_position" in o:
        Je = o["ee_jacobian"].reshape(N, nv, 3).transpose(0, 2, 1)         # column-major (3, nv) -> (N, 3, nv)
        out["ee_position"] = col("ee_position")
        rhs = col("Gt_force")                                               # (N, nv)
        out["ee_force"] = endpoint_force(Je, rhs)
        # Without an external force the power is zero: skip the (N, 3, nv) contraction.
        out["power_external"] = np.zeros(N) if d is None else np.einsum("ni,nij,nj->n", ext, Je, v)
    else:
        out["ee_position"] = np.empty((N, 0))
        out["ee_force"] = np.empty((N, 0))
        out["power_external"] = np.zeros(N)
    return out
