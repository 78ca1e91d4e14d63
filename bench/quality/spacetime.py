"""Baseline 5: the adapted space-time constraint method of the paper's Eq. 8-11 (after Gleicher 1997), for the
constraint comparison of Fig. 4, with a1 = 0.1 and a2 = 5.

How Eq. 8-11 are read here (the paper is not available; this is the reading implemented, stated exactly):

  Eq. 8   the edited trajectory is the original plus a displacement:  Y_f = X_f + J d_f,  f = 0 .. F-1,
          with X_f the (3M,) markers of frame f and J a fixed basis of the displacement (by default the
          marker coordinates themselves, J = I: the method works on the marker trajectories directly);
  Eq. 9   constraint violation, summed over frames and the constraints c active on them:
          E_c = sum_f sum_c w_c (g_c(Y_f) - t_cf)^2, with g_c a marker distance |Y_f[a] - Y_f[b]| and t_cf its
          target on frame f (e.g. 1.2 x the original mouth width);
  Eq. 10  deviation from the original motion:  E_d = sum_f |d_f|^2;
  Eq. 11  the objective, with a temporal smoothness term on the displacement (second differences, as in
          Gleicher's displacement-map formulation):
          E = E_c + a1 E_d + a2 sum_{f=1}^{F-2} |d_{f+1} - 2 d_f + d_{f-1}|^2,   a1 = 0.1, a2 = 5,
          minimised over all frames at once (a space-time problem, not frame by frame).

E is a non-linear least-squares problem; it is solved by damped Gauss-Newton (Levenberg-Marquardt) with the
sparse normal equations over the whole trajectory (scipy.sparse). With J = I only the coordinates of markers
named in a constraint get a non-zero gradient, and the objective is separable per coordinate otherwise, so the
other markers stay exactly at their original positions; the solver therefore only carries the constrained
markers' coordinates (identical optimum). Nothing couples neighbouring markers: that is the point of the
Fig. 4 comparison (the constraint is met by moving the named markers alone).
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

A1 = 0.1
A2 = 5.0


def _second_difference(F: int) -> sp.csr_matrix:
    if F < 3:
        return sp.csr_matrix((0, F))
    return sp.diags([np.ones(F - 2), -2 * np.ones(F - 2), np.ones(F - 2)], [0, 1, 2], shape=(F - 2, F)).tocsr()


def objective(X, d, J, constraints, a1=A1, a2=A2):
    """E of Eq. 11 for displacement coefficients d (F, k); X (F, 3M); J (3M, k)."""
    Y = X + d @ J.T
    F = len(X)
    Ec = 0.0
    for a, b, target, w in constraints:
        g = np.linalg.norm(Y[:, 3 * a:3 * a + 3] - Y[:, 3 * b:3 * b + 3], axis=1)
        Ec += float(w * ((g - target) ** 2).sum())
    L = _second_difference(F)
    return Ec + a1 * float((d * d).sum()) + a2 * float(((L @ d) ** 2).sum())


def solve(X, constraints, J=None, a1=A1, a2=A2, iters: int = 30, tol: float = 1e-10):
    """Minimise Eq. 11. X (F, M, 3) or (F, 3M); constraints: list of (a, b, target (F,), weight) marker-distance
    constraints. Returns (Y (F, M, 3), d, info)."""
    X = np.asarray(X, dtype=np.float64)
    shape = X.shape
    X = X.reshape(len(X), -1)
    F, n = X.shape
    cons = [(int(a), int(b), np.broadcast_to(np.asarray(t, dtype=np.float64), (F,)), float(w))
            for a, b, t, w in constraints]
    if J is None:  # the constrained markers' coordinates only (the others' optimum is d = 0 exactly)
        cols = sorted({3 * m + c for a, b, _, _ in cons for m in (a, b) for c in range(3)})
        J = np.zeros((n, len(cols)))
        J[cols, np.arange(len(cols))] = 1.0
    J = np.asarray(J, dtype=np.float64)
    k = J.shape[1]
    d = np.zeros((F, k))
    L = _second_difference(F)
    R = a1 * sp.identity(F * k) + a2 * sp.kron(L.T @ L, sp.identity(k))
    lam = 1e-3
    E = objective(X, d, J, cons, a1, a2)
    for it in range(iters):
        Y = X + d @ J.T
        rows, vals, res = [], [], []
        JtJ = np.zeros((F, k, k))
        g = (R @ d.reshape(-1)).reshape(F, k)
        for a, b, target, w in cons:
            diff = Y[:, 3 * a:3 * a + 3] - Y[:, 3 * b:3 * b + 3]
            dist = np.maximum(np.linalg.norm(diff, axis=1), 1e-12)
            u = diff / dist[:, None]
            Jc = np.einsum("fc,ck->fk", u, J[3 * a:3 * a + 3] - J[3 * b:3 * b + 3])   # (F, k)
            r = dist - target
            JtJ += w * Jc[:, :, None] * Jc[:, None, :]
            g += w * r[:, None] * Jc
        H = sp.block_diag(list(JtJ), format="csr") + R
        while True:
            step = spla.spsolve((H + lam * sp.identity(F * k)).tocsc(), -g.reshape(-1)).reshape(F, k)
            E_new = objective(X, d + step, J, cons, a1, a2)
            if E_new <= E:
                d, lam = d + step, max(lam / 10, 1e-12)
                break
            lam *= 10
            if lam > 1e12:
                break
        done = abs(E - E_new) <= tol * max(E, 1.0)
        E = min(E, E_new)
        if done or lam > 1e12:
            break
    Y = (X + d @ J.T).reshape(shape)
    return Y, d, {"objective": E, "iterations": it + 1}
