"""Derived trajectory quantities of the compiled engine, evaluated for all samples at once.

Step of the data flow: *engines / compiled -> trajectory*. The same casadi expressions as the
compiled RHS (``build_rhs_function(..., outputs="all")``) are evaluated over all output samples
with one ``Function.map`` call in casadi's virtual machine, then assembled with numpy into the
fields of :class:`hydropin.Trajectory` exactly as :func:`hydropin.trajectory.trajectory_from_states`
defines them (which re-evaluates the Python reference RHS per sample: about 0.3 ms each).
"""

from __future__ import annotations

import numpy as np

__all__ = ["derived_arrays", "compiled_trajectory"]

_functions: dict[str, object] = {}


def _all_function(robot, representation: str, with_external_force: bool):
    from hydropin.engines._casadi_rhs import build_rhs_function, topology_key

    key = topology_key(robot, representation, with_external_force=with_external_force)
    f = _functions.get(key)
    if f is None:
        f = build_rhs_function(robot, representation, with_external_force=with_external_force,
                               name="hp_all", outputs="all")
        _functions[key] = f
    return f


def derived_arrays(robot, representation: str, t: np.ndarray, X: np.ndarray, inputs, *,
                   external_force=None, casimir_reference: str = "mid") -> dict[str, np.ndarray]:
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

    Returns
    -------
    dict of arrays, time-major (see :data:`hydropin.trajectory.ARRAYS`).
    """
    from hydropin import hydraulics
    from hydropin.engines._casadi_fallback import input_values
    from hydropin.engines._casadi_rhs import pack_params
    from hydropin.engines.compiled import encode_input

    t = np.asarray(t, dtype=float)
    X = np.asarray(X, dtype=float)
    N, m, nv = t.size, robot.m, robot.nv
    d = None if external_force is None else np.asarray(external_force, dtype=float).reshape(3)
    f = _all_function(robot, representation, d is not None)
    P = pack_params(robot, casimir_reference=casimir_reference, external_force=d)
    U = input_values(encode_input(inputs, m), m, t)
    # The parameter is tiled, not broadcast: casadi's map has mis-handled broadcast inputs (performance.md).
    outs = f.map(N)(X.T, U.T, np.tile(P[:, None], (1, N)))
    names = [f.name_out(i) for i in range(f.n_out())]
    o = {name: np.array(val) for name, val in zip(names, outs)}
    col = lambda name: o[name].T  # noqa: E731  (k, N) -> (N, k)
    b = robot.fluid.bulk_modulus
    vr_cap, vr_head = hydraulics.reference_volumes(robot.params)
    p_cap, p_head, v_cap, v_head = col("p_cap"), col("p_head"), col("v_cap"), col("v_head")
    q_cap, q_head, xdot = col("q_cap"), col("q_head"), col("xdot")
    v = X[:, robot.nq:robot.nq + nv]
    ext = np.zeros((N, 3)) if d is None else np.tile(d, (N, 1))
    out = {
        "p_cap": p_cap, "p_head": p_head,
        "casimir_cap": p_cap + b * np.log(v_cap / vr_cap), "casimir_head": p_head + b * np.log(v_head / vr_head),
        "x": col("x"), "xdot": xdot, "u": U, "flow_cap": q_cap, "flow_head": q_head, "force": col("force"),
        "tau": col("tau"), "external_force": ext,
    }
    fluid = np.sum(v_cap * hydraulics.oil_energy_density(p_cap, b) + v_head * hydraulics.oil_energy_density(p_head, b), axis=1)
    out["energy"] = o["kinetic"].ravel() + o["potential"].ravel() + fluid
    out["power_damping"] = -np.einsum("ij,ij->i", v, robot.joint_damping * v)
    out["power_friction"] = -np.sum(robot.params.viscous_friction * xdot ** 2, axis=1)
    out["power_hydraulic"] = np.sum(hydraulics.enthalpy_factor(p_cap, b) * q_cap
                                    - hydraulics.enthalpy_factor(p_head, b) * q_head, axis=1)
    if "ee_position" in o:
        Je = o["ee_jacobian"].T.reshape(N, nv, 3).transpose(0, 2, 1)       # (N, 3, nv)
        out["ee_position"] = col("ee_position")
        rhs = col("Gt_force")                                               # (N, nv)
        out["ee_force"] = np.einsum("nij,nj->ni", np.linalg.pinv(Je.transpose(0, 2, 1)), rhs)
        out["power_external"] = np.einsum("ni,nij,nj->n", ext, Je, v)
    else:
        out["ee_position"] = np.empty((N, 0))
        out["ee_force"] = np.empty((N, 0))
        out["power_external"] = np.zeros(N)
    return out


def compiled_trajectory(robot, t, X, *, representation: str, inputs, stats: dict, external_force=None,
                        casimir_reference: str = "mid"):
    """A :class:`hydropin.Trajectory` with derived quantities from :func:`derived_arrays`."""
    from hydropin.representations import get_representation
    from hydropin.trajectory import Trajectory, robot_fingerprint

    t = np.asarray(t, dtype=float)
    X = np.asarray(X, dtype=float)
    arrays = derived_arrays(robot, representation, t, X, inputs, external_force=external_force,
                            casimir_reference=casimir_reference)
    nq, nv = robot.nq, robot.nv
    return Trajectory(
        t=t, q=X[:, :nq].copy(), v=X[:, nq:nq + nv].copy(), states=X.copy(), robot_name=robot.name,
        representation=get_representation(representation, robot).name, cylinder_names=robot.cylinder_names,
        joint_names=list(robot.model.names)[1:], robot_fingerprint=robot_fingerprint(robot),
        stats=dict(stats), **arrays,
    )
