"""Array namespaces: the one vocabulary every physics function is written in.

Each hydraulic equation (volumes, valve, bulk modulus, the representations, the cylinder
kinematics, the inputs) is a function whose first argument is ``xp``, an array namespace:

- :data:`NUMPY` evaluates it with numbers (the reference engine, derived quantities);
- :func:`casadi_namespace` evaluates the *same* code with casadi SX symbols, from which the
  compiled engine generates C (one binary per robot topology, design numbers as parameters).

Only what the physics needs is here. Per-cylinder quantities are ``(m,)`` numpy arrays or
``(m, 1)`` SX column vectors; elementwise arithmetic is written with the ordinary operators.
Branches on *data* use :meth:`where`; branches on *structure* (a constant bulk modulus, a
cylinder attached to the world) use plain Python ``if``, since they are fixed per topology.
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np

__all__ = ["NUMPY", "casadi_namespace"]


def _np_rows(rows):
    return np.stack(rows) if rows else np.empty((0, 0))


#: The numpy namespace (numbers).
NUMPY = SimpleNamespace(
    name="numpy",
    symbolic=False,
    sqrt=np.sqrt, log=np.log, exp=np.exp, expm1=np.expm1, log1p=np.log1p,
    sin=np.sin, cos=np.cos, sinh=np.sinh, cosh=np.cosh, tanh=np.tanh, arcsinh=np.arcsinh,
    sign=np.sign, abs=np.abs, maximum=np.maximum, minimum=np.minimum,
    where=np.where,
    #: ``A b``: an (m, n) matrix times an (n,) vector -> (m,).
    matvec=np.matmul,
    #: ``eᵀ J``: a (k,) vector times a (k, n) matrix -> (n,) row.
    vecmat=np.matmul,
    transpose=np.transpose,
    #: Stack per-cylinder scalars into an (m,) vector.
    stack=np.array,
    #: Join vectors end to end.
    concat=lambda parts: np.concatenate([np.atleast_1d(a) for a in parts]) if parts else np.zeros(0),
    #: Stack (n,) rows into an (m, n) matrix.
    stack_rows=_np_rows,
    dot=np.dot,
    #: Sum of a vector's entries.
    total=np.sum,
    zeros=lambda *shape: np.zeros(shape),
    #: A constant array of numbers in this namespace.
    const=np.asarray,
    #: An (n,) vector with ``values`` (k,) at ``indices`` and zeros elsewhere.
    scatter=lambda values, indices, n: np.bincount(np.asarray(indices, dtype=int), weights=values, minlength=n)
    if len(indices) else np.zeros(n),
    pi=np.pi,
)

_casadi = None


def casadi_namespace():
    """The casadi SX namespace (symbols), built on first use (casadi is an optional dependency)."""
    global _casadi
    if _casadi is not None:
        return _casadi
    import casadi as ca

    def _ca_scatter(values, indices, n):
        out = ca.SX.zeros(n, 1)
        for k, i in enumerate(indices):
            out[int(i)] = out[int(i)] + values[k]
        return out

    def rows(rows):
        return ca.vertcat(*[ca.reshape(r, 1, -1) for r in rows]) if rows else ca.SX(0, 0)

    _casadi = SimpleNamespace(
        name="casadi",
        symbolic=True,
        sqrt=ca.sqrt, log=ca.log, exp=ca.exp, expm1=ca.expm1, log1p=ca.log1p,
        sin=ca.sin, cos=ca.cos, sinh=ca.sinh, cosh=ca.cosh, tanh=ca.tanh, arcsinh=ca.asinh,
        sign=ca.sign, abs=ca.fabs, maximum=ca.fmax, minimum=ca.fmin,
        # Both branches are evaluated; the generated C selects without propagating the other's NaN.
        where=lambda c, a, b: ca.if_else(c, a, b),
        matvec=ca.mtimes,
        vecmat=lambda e, J: ca.mtimes(e.T, J),
        transpose=lambda a: a.T,
        stack=lambda items: ca.vertcat(*items),
        concat=lambda parts: ca.vertcat(*parts) if parts else ca.SX(0, 1),
        stack_rows=rows,
        dot=ca.dot,
        total=ca.sum1,
        zeros=lambda *shape: ca.SX.zeros(*shape),
        const=lambda a: ca.DM(np.asarray(a, dtype=float)),
        scatter=_ca_scatter,
        pi=np.pi,
    )
    return _casadi
