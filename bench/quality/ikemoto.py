"""Baseline 3: a plain GP on global features, without constraints (Ikemoto, Arikan & Forsyth 2009,
"Generalizing motion edits with Gaussian processes").

Features: global PCA (one region, every marker; `variance` = 99% of the variance kept) of the original
sequence's markers together with the edited key frames, so the basis can represent the edit (a plain PCA of
the original alone cannot represent an edit the sequence never shows, e.g. brows that never move). The GP maps a frame's features x to its edited features y: zero mean after removing the training
targets' mean, isotropic squared-exponential kernel k(a, b) = s2 exp(-|a - b|^2 / (2 l^2)) plus noise n2 on
the diagonal, hyper-parameters (l, s2, n2) by maximising the log marginal likelihood (L-BFGS on log-params,
one start at the median distance). The prediction is decoded directly (mean + P y): what the PCA basis does
not span is lost, as in a plain feature-space regression. Pure numpy + scipy.optimize; independent of libcgp.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import minimize


class GlobalPCA:
    def __init__(self, X: np.ndarray, variance: float = 0.99):
        X = np.asarray(X, dtype=np.float64).reshape(len(X), -1)
        self.mean = X.mean(0)
        _, s, Vt = np.linalg.svd(X - self.mean, full_matrices=False)
        var = s ** 2
        k = int(np.searchsorted(np.cumsum(var) / var.sum(), variance) + 1)
        self.P = Vt[:k].T                                    # (3M, k)

    def encode(self, X):
        return (np.asarray(X, dtype=np.float64).reshape(len(X), -1) - self.mean) @ self.P

    def decode(self, Y, shape):
        return (self.mean + Y @ self.P.T).reshape((len(Y),) + shape)


def _sqdist(A, B):
    return np.maximum((A * A).sum(1)[:, None] + (B * B).sum(1)[None] - 2 * A @ B.T, 0.0)


class PlainGP:
    """Zero-mean GP (on centred targets) with an isotropic SE kernel, fitted by marginal likelihood."""

    def __init__(self, lengthscale=None, magnitude=None, noise=None):
        self.theta = None if lengthscale is None else np.log([lengthscale, magnitude, noise])

    def _nll(self, theta, S, Y, D2):
        l, s2, n2 = np.exp(theta)
        K = s2 * np.exp(-D2 / (2 * l * l)) + (n2 + 1e-8) * np.eye(len(S))
        try:
            L = np.linalg.cholesky(K)
        except np.linalg.LinAlgError:
            return 1e25
        a = np.linalg.solve(L.T, np.linalg.solve(L, Y))
        return 0.5 * float((Y * a).sum()) + Y.shape[1] * float(np.log(np.diag(L)).sum())

    def fit(self, S, T):
        S = np.asarray(S, dtype=np.float64)
        T = np.asarray(T, dtype=np.float64)
        self.S, self.mu = S, T.mean(0)
        Y = T - self.mu
        D2 = _sqdist(S, S)
        if self.theta is None:
            med = np.sqrt(np.median(D2[np.triu_indices(len(S), 1)])) if len(S) > 1 else 1.0
            v = max(float(Y.var(0).sum()), 1e-8)
            t0 = np.log([max(med, 1e-6), v, 1e-2 * v])
            res = minimize(self._nll, t0, args=(S, Y, D2), method="L-BFGS-B",
                           bounds=[(t0[0] - 5, t0[0] + 5), (t0[1] - 10, t0[1] + 5), (t0[1] - 20, t0[1])],
                           options={"maxiter": 100})
            self.theta = res.x
        l, s2, n2 = np.exp(self.theta)
        K = s2 * np.exp(-D2 / (2 * l * l)) + (n2 + 1e-8) * np.eye(len(S))
        self.alpha = np.linalg.solve(K, Y)
        return self

    def predict(self, X):
        l, s2, _ = np.exp(self.theta)
        Ks = s2 * np.exp(-_sqdist(np.asarray(X, dtype=np.float64), self.S) / (2 * l * l))
        return self.mu + Ks @ self.alpha


def predict(original: np.ndarray, keys, edited: np.ndarray, variance: float = 0.99) -> np.ndarray:
    """original (F, M, 3), keys (N,), edited (N, M, 3) -> (F, M, 3)."""
    original = np.asarray(original, dtype=np.float64)
    keys = np.asarray(keys, dtype=np.int64)
    pca = GlobalPCA(np.concatenate([original, np.asarray(edited, dtype=np.float64)]), variance)
    X = pca.encode(original)
    gp = PlainGP().fit(X[keys], pca.encode(edited))
    out = pca.decode(gp.predict(X), original.shape[1:])
    out[keys] = edited
    return out
