"""The quality bench's baselines (bench/quality) on tiny synthetic cases, each against an independent numpy /
scipy / scikit-learn reference written here. Fast (no real data); `make quality` itself is not run here."""
import pathlib
import sys

import numpy as np
import pytest

import cgp

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[2]))
from bench.quality import global_ica, ikemoto, keyframe, metrics, no_edit, spacetime  # noqa: E402


@pytest.fixture
def motion(rng):
    """A smooth (F, M, 3) marker sequence of the default layout: a few temporal sources per region."""
    layout = cgp.MarkerLayout.default()
    F, M = 60, len(layout)
    t = np.linspace(0, 1, F)
    X = rng.normal(scale=10.0, size=(M, 3))[None].repeat(F, 0)
    for r in layout.region_names:
        idx = layout.region_indices(r)
        for k in range(2):
            X[:, idx] += np.sin(2 * np.pi * (k + 1) * t + rng.uniform(0, 6))[:, None, None] * \
                rng.normal(size=(len(idx), 3))[None]
    return X + 1e-3 * rng.normal(size=X.shape), layout


def test_no_edit_keeps_the_original_and_pastes_the_edits(motion, rng):
    X, _ = motion
    keys = np.array([3, 40])
    E = X[keys] + rng.normal(size=(2,) + X.shape[1:])
    P = no_edit.predict(X, keys, E)
    ref = X.copy()
    ref[keys] = E
    np.testing.assert_array_equal(P, ref)


def test_constant_offset_is_the_mean_key_displacement(motion, rng):
    X, _ = motion
    keys = np.array([5, 20, 50])
    E = X[keys] + rng.normal(size=(3,) + X.shape[1:])
    P = keyframe.constant_offset(X, keys, E)
    held = np.setdiff1d(np.arange(len(X)), keys)
    np.testing.assert_allclose(P[held], X[held] + np.mean(E - X[keys], axis=0), atol=1e-12)
    np.testing.assert_array_equal(P[keys], E)


def test_multiresolution_single_key_is_the_coarse_bspline_min_norm_fit():
    """One key: level 0 (control spacing F - 1) fits it exactly and finer levels add nothing, so the result is
    r * sum_j B_j(t) B_j(t_k) / sum_j B_j(t_k)^2 with B_j the uniform cubic B-splines (scipy reference)."""
    from scipy.interpolate import BSpline
    F, tk, r = 41, 13, np.array([2.0, -1.0])
    out = keyframe.interpolate([tk], r[None], F)
    h = F - 1.0
    t = np.arange(F, dtype=float)
    basis = []
    for j in range(int((F - 1) / h) + 4):         # control j: B-spline on knots (j-3)h .. (j+1)h
        b = BSpline.basis_element((np.arange(5) + j - 3) * h, extrapolate=False)
        basis.append(np.nan_to_num(b(t)))
    B = np.array(basis)                           # (n_ctrl, F)
    w = B[:, tk]
    ref = np.outer(B.T @ w / (w @ w), r)
    np.testing.assert_allclose(out, ref, atol=1e-12)
    np.testing.assert_allclose(out[tk], r, atol=1e-12)


def test_multiresolution_interpolates_keys_even_when_adjacent(rng):
    F = 120
    keys = np.array([0, 17, 18, 60, 119])
    v = rng.normal(size=(len(keys), 4))
    out = keyframe.interpolate(keys, v, F)
    np.testing.assert_allclose(out[keys], v, atol=1e-8)
    # and the propagation is linear in the displacements, as an interpolation operator must be
    w = rng.normal(size=v.shape)
    np.testing.assert_allclose(keyframe.interpolate(keys, 2 * v - w, F), 2 * out - keyframe.interpolate(keys, w, F),
                               atol=1e-9)


def test_ikemoto_gp_matches_scikit_learn_with_the_same_hyperparameters(rng):
    from sklearn.gaussian_process import GaussianProcessRegressor
    from sklearn.gaussian_process.kernels import RBF, ConstantKernel, WhiteKernel
    S, T, Xq = rng.normal(size=(15, 3)), rng.normal(size=(15, 2)), rng.normal(size=(7, 3))
    l, s2, n2 = 1.3, 0.8, 0.05
    gp = ikemoto.PlainGP(l, s2, n2).fit(S, T)
    sk = GaussianProcessRegressor(ConstantKernel(s2) * RBF(l) + WhiteKernel(n2 + 1e-8), optimizer=None)
    sk.fit(S, T - T.mean(0))
    np.testing.assert_allclose(gp.predict(Xq), sk.predict(Xq) + T.mean(0), atol=1e-9)
    # the fitted objective is scikit-learn's log marginal likelihood (summed over outputs)
    nll = gp._nll(np.log([l, s2, n2]), S, T - T.mean(0), ikemoto._sqdist(S, S))
    const = 0.5 * T.size * np.log(2 * np.pi)
    assert nll + const == pytest.approx(-sk.log_marginal_likelihood_value_, rel=1e-9)
    # and the marginal-likelihood fit is at least as good as scikit-learn's own optimiser from the same start
    fit = ikemoto.PlainGP().fit(S, T)
    sk2 = GaussianProcessRegressor(ConstantKernel(1.0) * RBF(1.0) + WhiteKernel(0.01), n_restarts_optimizer=2,
                                   random_state=0).fit(S, T - T.mean(0))
    assert fit._nll(fit.theta, S, T - T.mean(0), ikemoto._sqdist(S, S)) + const <= \
        -sk2.log_marginal_likelihood_value_ + 1e-3


def test_ikemoto_global_pca_is_the_svd_truncation(motion):
    X, _ = motion
    pca = ikemoto.GlobalPCA(X, 0.99)
    Xf = X.reshape(len(X), -1)
    mu = Xf.mean(0)
    _, s, Vt = np.linalg.svd(Xf - mu, full_matrices=False)
    k = int(np.argmax(np.cumsum(s ** 2) / np.sum(s ** 2) >= 0.99) + 1)
    assert pca.P.shape[1] == k
    ref = mu + (Xf - mu) @ Vt[:k].T @ Vt[:k]
    np.testing.assert_allclose(pca.decode(pca.encode(X), X.shape[1:]).reshape(len(X), -1), ref, atol=1e-9)


def test_global_ica_spans_the_global_pca_subspace(motion):
    X, layout = motion
    model = global_ica.fit_model(cgp.Sequence(X, layout, 30.0))
    assert model.region_names == ("global",)
    Xf = X.reshape(len(X), -1)
    mu = Xf.mean(0)
    _, s, Vt = np.linalg.svd(Xf - mu, full_matrices=False)
    k = model.n_features
    rec = model.decode(model.encode(X)).reshape(len(X), -1)
    np.testing.assert_allclose(rec, mu + (Xf - mu) @ Vt[:k].T @ Vt[:k], atol=1e-8 * np.abs(X).max())
    # an edit session on it learns and reproduces the edited frames
    s_ = global_ica.session(cgp.Sequence(X, layout, 30.0), model)
    E = X[[10, 30, 50]] + 0.5
    for f, e in zip([10, 30, 50], E):
        s_.edit(f, e)
    out = s_.apply().markers
    np.testing.assert_allclose(out[[10, 30, 50]], E)


def _spacetime_reference(X, a, b, target, a1, a2):
    """Eq. 8-11 written out independently: full marker displacement D (F, M, 3), minimised by scipy BFGS."""
    from scipy.optimize import minimize
    F, M, _ = X.shape

    def E(z):
        D = z.reshape(F, M, 3)
        Y = X + D
        g = np.linalg.norm(Y[:, a] - Y[:, b], axis=1)
        dd = D[2:] - 2 * D[1:-1] + D[:-2]
        return np.sum((g - target) ** 2) + a1 * np.sum(D ** 2) + a2 * np.sum(dd ** 2)

    r = minimize(E, np.zeros(F * M * 3), method="BFGS", options={"maxiter": 20000, "gtol": 1e-11})
    return X + r.x.reshape(F, M, 3), r.fun


def test_spacetime_matches_a_direct_minimisation_of_eq_8_to_11(rng):
    F, M = 12, 4
    X = rng.normal(size=(F, M, 3))
    a, b = 0, 2
    target = 1.3 * np.linalg.norm(X[:, a] - X[:, b], axis=1)
    Y, _, info = spacetime.solve(X, [(a, b, target, 1.0)])
    ref, fun = _spacetime_reference(X, a, b, target, spacetime.A1, spacetime.A2)
    assert info["objective"] == pytest.approx(fun, rel=1e-6, abs=1e-9)
    np.testing.assert_allclose(Y, ref, atol=2e-5)
    np.testing.assert_array_equal(Y[:, [1, 3]], X[:, [1, 3]])   # unconstrained markers do not move


def test_metrics_against_numpy_formulas(rng):
    A, B, C = (rng.normal(size=(9, 5, 3)) for _ in range(3))
    assert metrics.rmse(A, B) == pytest.approx(np.sqrt(np.mean(np.sum((A - B) ** 2, -1))))
    assert metrics.relative(A, B, C) == pytest.approx(metrics.rmse(A, B) / metrics.rmse(B, C))
    d2 = A[2:] - 2 * A[1:-1] + A[:-2]
    assert metrics.jitter(A) == pytest.approx(np.mean(np.sum(d2 ** 2, -1)))
    inside = np.array([True, True, False, False, False])
    dd = np.sum((A - B) ** 2, -1)
    assert metrics.leakage(A, B, inside) == pytest.approx(np.sqrt(dd[:, 2:].mean() / dd[:, :2].mean()))
