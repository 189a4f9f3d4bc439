"""The endpoint force of the cylinders, F_e = pinv(J_eᵀ) Gᵀ f (physics.md §9), for N samples at once.

The one formula every caller uses: the derived arrays of a run, the design objectives and the replays.
"""

from __future__ import annotations

import numpy as np

__all__ = ["endpoint_force"]


def endpoint_force(jacobians: np.ndarray, joint_torque: np.ndarray) -> np.ndarray:
    """Minimum-norm F with J_eᵀ F = τ, i.e. pinv(J_eᵀ) τ, for N samples at once.

    Parameters
    ----------
    jacobians : (N, 3, nv) array
        Linear end-effector Jacobians J_e (any number of rows k ≤ 3 in general).
    joint_torque : (N, nv) array [N·m]
        Here Gᵀ f, the joint torque of the cylinders.

    Returns
    -------
    (N, 3) array [N], world frame (N, k in general). Uses the Gram matrix in closed form (fast); falls
    back to SVD where it is ill-conditioned.
    """
    live = np.any(jacobians != 0.0, axis=(0, 2))
    if not live.all() and live.any():
        # A planar arm: J_e's out-of-plane row is zero at every sample, so the minimum-norm F has no
        # component there; solving the reduced problem keeps the closed form (rank-deficient otherwise).
        out = np.zeros(jacobians.shape[:2])
        out[:, live] = endpoint_force(jacobians[:, live, :], joint_torque)
        return out
    A = np.transpose(jacobians, (0, 2, 1))                       # (N, nv, k) = J_eᵀ
    nv, k = A.shape[1], A.shape[2]
    if nv >= k:                                                  # full column rank: (AᵀA)⁻¹ Aᵀ τ
        cols = [A[:, :, i] for i in range(k)]                   # (N, nv) columns of A
        gram = [[np.einsum("nj,nj->n", ci, cj) for cj in cols] for ci in cols]
        out, ok = _solve_gram(gram, [np.einsum("nj,nj->n", c, joint_torque) for c in cols])
        out = np.stack(out, axis=1)
    else:                                                        # full row rank: Aᵀ(AAᵀ)⁻¹ τ
        rows = [A[:, i, :] for i in range(nv)]                  # (N, 3) rows of A
        gram = [[np.einsum("nk,nk->n", ri, rj) for rj in rows] for ri in rows]
        y, ok = _solve_gram(gram, [joint_torque[:, i] for i in range(nv)])
        out = sum(y[i][:, None] * rows[i] for i in range(nv))
    if not ok.all():   # rank-deficient or ill-conditioned samples (a planar arm's zero row, a singular posture)
        bad = ~ok
        out[bad] = np.einsum("nij,nj->ni", np.linalg.pinv(A[bad]), joint_torque[bad])
    return out


def _solve_gram(M, r):
    """``M⁻¹ r`` for N symmetric (k, k) Gram matrices given entry by entry (``M[i][j]``, ``r[i]``: (N,)
    arrays, k ≤ 3), in closed form (adjugate), and ``ok`` (N,) where ``M`` is well conditioned.

    numpy's batched ``solve`` (and even ``einsum`` / ``@`` on (N, 2, 3) stacks) pays a per-matrix
    overhead, which these whole-array products avoid.
    """
    k = len(r)
    if k == 1:
        det, adj = M[0][0], [[np.ones_like(M[0][0])]]
    elif k == 2:
        det = M[0][0] * M[1][1] - M[0][1] * M[1][0]
        adj = [[M[1][1], -M[0][1]], [-M[1][0], M[0][0]]]
    else:
        def cof(i, j):
            rr = [x for x in range(3) if x != i]
            cc = [x for x in range(3) if x != j]
            return (-1.0) ** (i + j) * (M[rr[0]][cc[0]] * M[rr[1]][cc[1]] - M[rr[0]][cc[1]] * M[rr[1]][cc[0]])

        adj = [[cof(j, i) for j in range(3)] for i in range(3)]   # the transposed cofactors
        det = M[0][0] * adj[0][0] + M[0][1] * adj[1][0] + M[0][2] * adj[2][0]
    scale = sum(M[i][i] for i in range(k)) ** k
    # The Gram matrix squares J_e's condition number: refuse the closed form where det/trace^k says
    # cond(M) beyond about 1e8 (SVD there), so the result keeps the accuracy of an SVD-based pinv.
    ok = np.abs(det) > 1e-8 * scale
    safe = np.where(ok, det, 1.0)
    return [sum(adj[i][j] * r[j] for j in range(k)) / safe for i in range(k)], ok
