"""The pieces of the weight-space ideas harness (bench/quality/weight_space_ideas_gp.py) whose numbers decide
what is adopted, each against an independent reference written here: the leave-one-out predictions of the
additive and gain models (explicit refits without the left-out pair), the take's principal coordinates
(scikit-learn's PCA) and the span-restricted marker solve (numpy's least squares on the stacked system). Fast
(the built-in sample, no real data)."""
import pathlib
import sys
import types
import warnings

import numpy as np
import pytest

import cgp
from cgp import sample

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[2]))
from bench.quality import weight_space_ideas_gp as ideas  # noqa: E402


@pytest.mark.parametrize("kind", ["add", "gain"])
@pytest.mark.parametrize("scale", [1e-3, 1.0, 1e3])
def test_model_leave_one_out_matches_refits(kind, scale, rng):
    """Model.loo of the GP's closed-form residuals = each pair predicted by a GP fitted, at the same
    hyper-parameters and length unit, on the other pairs and mapped back to weights; at every input scale."""
    n, K = 12, 4
    S = rng.uniform(0, 1, size=(n, K)) * scale
    Wk = np.clip(S * (1 + 0.5 * np.sin(3 * S[:, :1] / scale)), 0, None)
    m = ideas.Model(kind, S, Wk)
    opts = dict(mean="zero", length_scale=float(np.sqrt(np.mean(np.sum((S - S.mean(0)) ** 2, 1)))))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        g = cgp.GaussianProcess(**opts).fit(S, m.T)
        got = m.loo(g.loo_residuals())
        want = np.empty_like(Wk)
        for i in range(n):
            keep = np.arange(n) != i
            gi = cgp.GaussianProcess(**opts).fit(S[keep], m.T[keep], theta=g.theta, optimize=False)
            want[i] = m.weights(S[i:i + 1], gi.predict(S[i:i + 1])[0])[0]
    np.testing.assert_allclose(got, want, rtol=1e-6, atol=1e-9 * scale)


def test_pca_coords_match_sklearn(rng):
    from sklearn.decomposition import PCA
    W = rng.normal(size=(200, 3)) @ rng.normal(size=(3, 9)) + 1e-3 * rng.normal(size=(200, 9))
    ref = PCA().fit(W)
    d = ideas.pca_dims(W, 0.99)
    assert d == int(np.argmax(np.cumsum(ref.explained_variance_ratio_) >= 0.99) + 1)
    got, want = ideas.pca_coords(W, d), ref.transform(W)[:, :d]
    np.testing.assert_allclose(np.abs(got), np.abs(want), atol=1e-9)  # each direction up to its sign
    np.testing.assert_allclose(np.abs(np.sum(got * want, 0)), np.sum(want * want, 0), rtol=1e-9)


def test_span_solve_matches_stacked_least_squares(rng):
    """w = P + c Q with c minimising |markers(w) - M|^2 + s mu |c|^2 (then clipped): numpy's lstsq on the
    stacked system [A^T; sqrt(s mu) I] c = [r; 0]."""
    rig = sample.face(seed=0).rig
    inv = rig._inverse()
    K = len(rig.names)
    P = rng.uniform(0.2, 0.4, size=(5, K))
    M = rig.markers(np.clip(P + 0.05 * rng.normal(size=P.shape), 0, 1))
    Q = np.linalg.qr(rng.normal(size=(K, 6)))[0].T
    mu = 0.3
    got = ideas._span_solve(rig, inv, M, P, Q, mu)
    b0 = rig.markers(np.zeros(K)).ravel()
    B = rig.markers(np.eye(K)).reshape(K, -1) - b0
    A = np.vstack([(Q @ B).T, np.sqrt(inv.scale * mu) * np.eye(len(Q))])
    for f in range(len(P)):
        r = np.r_[M[f].ravel() - b0 - P[f] @ B, np.zeros(len(Q))]
        c = np.linalg.lstsq(A, r, rcond=None)[0]
        np.testing.assert_allclose(got[f], np.clip(P[f] + c @ Q, 0, 1), atol=1e-9)


def test_cand_picks_the_lower_leave_one_out_error():
    """_cand keeps "weights" or "both", whichever the key frames' leave-one-out error prefers, and _auto_with
    keeps the library's choice on ties."""
    inv = types.SimpleNamespace(solve_toward=lambda M, P, mu: (P * 0 + 0.5,))
    Wk = np.full((3, 2), 0.5)
    p = types.SimpleNamespace(inv=inv, loo_m=None, Mm=None, Wk=Wk, auto_rel=0.3, auto_loo=0.01,
                              rel=lambda P: float(np.abs(P - 0.5).mean()),
                              loo_err=lambda L: float(np.abs(L - Wk).mean()))
    P = np.full((4, 2), 0.9)
    assert ideas._cand(p, P, np.full((3, 2), 0.6))[2] == "b"       # both: 0 error at the key frames
    assert ideas._auto_with(p, {"x": (0.1, 0.01, "w")})[2] == "library"
    assert ideas._auto_with(p, {"x": (0.1, 0.005, "w")}) == (0.1, 0.005, "x")
