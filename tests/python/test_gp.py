"""cgp.GaussianProcess against plain numpy formulas (Eq. 1-3), finite differences and scikit-learn."""
import numpy as np
import pytest
from scipy.spatial.distance import pdist

import cgp
from cgp import errors

sk_gp = pytest.importorskip("sklearn.gaussian_process")
from sklearn.gaussian_process.kernels import RBF, ConstantKernel  # noqa: E402


# ---------------------------------------------------------------- independent numpy reference


def GP(*args, **kw):
    """The references here take sigma^2 absolute (0.01 unless given, as sklearn's alpha): a length scale of 1
    makes the relative noise exactly that. Unit-free fitting is tested in test_units.py and test_gp.c."""
    if not args:
        kw.setdefault("noise", 0.01)
    kw.setdefault("length_scale", 1.0)
    return cgp.GaussianProcess(*args, **kw)

def ref_kernel(A, B, ls, mag):
    ls = np.broadcast_to(np.asarray(ls, float), (A.shape[1],))
    d2 = (((A[:, None, :] - B[None, :, :]) / ls) ** 2).sum(-1)
    return mag * np.exp(-0.5 * d2)  # Eq. 2


def split_theta(theta, d, ard, learn_noise, noise):
    nl = d if ard else 1
    ls, mag = theta[:nl], theta[nl]
    sig2 = theta[nl + 1] if learn_noise else noise
    return ls, mag, sig2


def ref_nlml(S, Y, ls, mag, sig2):
    n, dout = Y.shape
    K = ref_kernel(S, S, ls, mag) + sig2 * np.eye(n)
    sign, logdet = np.linalg.slogdet(K)
    assert sign > 0
    quad = np.trace(Y.T @ np.linalg.solve(K, Y))
    return 0.5 * dout * logdet + 0.5 * quad + 0.5 * n * dout * np.log(2 * np.pi)  # Eq. 1


def ref_predict(S, Y, X, ls, mag, sig2):
    K = ref_kernel(S, S, ls, mag) + sig2 * np.eye(len(S))
    Ks = ref_kernel(X, S, ls, mag)
    U = Ks @ np.linalg.solve(K, Y)
    V = mag - np.einsum("ij,ji->i", Ks, np.linalg.solve(K, Ks.T))  # Eq. 3, latent
    return U, V


def make_data(rng, n=20, d=4, dout=None, scale=1.0):
    dout = d if dout is None else dout
    S = rng.normal(size=(n, d)) * scale
    W = rng.normal(size=(d, dout)) / np.sqrt(d)
    T = S[:, :dout] if dout <= d else np.pad(S, ((0, 0), (0, dout - d)))
    T = T + 0.5 * np.sin(S @ W) + 0.02 * rng.normal(size=(n, dout))
    return S, T


VARIANTS = [("identity", False, False), ("zero", False, False), ("identity", True, False),
            ("zero", True, True), ("identity", False, True)]


def fixed_theta(d, ard, learn_noise):
    ls = list(np.linspace(0.9, 1.8, d)) if ard else [1.3]
    return np.array(ls + [0.8] + ([0.03] if learn_noise else []))


# ---------------------------------------------------------------- Eq. 1 and Eq. 3

@pytest.mark.parametrize("mean,ard,learn_noise", VARIANTS)
def test_nlml_and_predict_match_numpy(rng, mean, ard, learn_noise):
    S, T = make_data(rng, n=18, d=4)
    theta = fixed_theta(4, ard, learn_noise)
    gp = GP(noise=0.01, mean=mean, ard=ard, learn_noise=learn_noise)
    gp.fit(S, T, theta=theta, optimize=False)
    np.testing.assert_array_equal(gp.theta, theta)
    ls, mag, sig2 = split_theta(theta, 4, ard, learn_noise, 0.01)
    Y = T - S if mean == "identity" else T
    ref = ref_nlml(S, Y, ls, mag, sig2)
    assert abs(gp.neg_log_marginal_likelihood() - ref) <= 1e-10 * abs(ref)
    # at another theta
    theta2 = theta * 1.3
    ls2, mag2, s22 = split_theta(theta2, 4, ard, learn_noise, 0.01)
    ref2 = ref_nlml(S, Y, ls2, mag2, s22)
    assert abs(gp.neg_log_marginal_likelihood(theta2) - ref2) <= 1e-10 * abs(ref2)

    X = rng.normal(size=(7, 4))
    U, V = gp.predict(X)
    Ur, Vr = ref_predict(S, Y, X, ls, mag, sig2)
    if mean == "identity":
        Ur = Ur + X
    assert U.shape == (7, 4) and V.shape == (7,)
    np.testing.assert_allclose(U, Ur, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(V, Vr, rtol=1e-10)

    Yq = U + 0.3 * rng.normal(size=U.shape)
    L = gp.neg_log_prob(Yq, X)
    Lr = ((Yq - Ur) ** 2).sum(1) / (2 * Vr) + 0.5 * 4 * np.log(Vr)  # Eq. 3
    assert L.shape == (7,)
    np.testing.assert_allclose(L, Lr, rtol=1e-10)


@pytest.mark.parametrize("ard", [False, True])
def test_predict_far_from_the_origin(rng, ard):
    """Eq. 2 depends on x - s only, and predict expands |x - s|^2 about the training inputs' centre: data 1e5
    length scales away from the origin predict as the same data at the origin (numpy on the differences), where an
    expansion about the origin would lose ~1e-6 of every kernel value to rounding."""
    S, T = make_data(rng, n=18, d=4)
    X = S[:7] + 0.4 * rng.normal(size=(7, 4))
    theta = fixed_theta(4, ard, False)
    ls, mag, sig2 = split_theta(theta, 4, ard, False, 0.01)
    Ur, Vr = ref_predict(S, T, X, ls, mag, sig2)
    c = 1e5 * np.array([1.0, -2.0, 0.5, 3.0])
    gp = GP(noise=0.01, mean="zero", ard=ard).fit(S + c, T, theta=theta, optimize=False)
    U, V = gp.predict(X + c)
    np.testing.assert_allclose(U, Ur, rtol=1e-8, atol=1e-10)
    np.testing.assert_allclose(V, Vr, rtol=1e-8)
    u, v = gp.predict((X + c)[3])  # the single-frame path: the same bits as the batch
    assert np.array_equal(u[0], U[3]) and v[0] == V[3]


@pytest.mark.parametrize("mean", ["identity", "zero"])
def test_mean_edit_is_the_mean_of_the_training_edits(rng, mean):
    S = rng.normal(size=(9, 4))
    T = S + np.array([0.5, -1.0, 0.0, 2.0]) + 0.1 * rng.normal(size=(9, 4))
    gp = GP(mean=mean).fit(S, T)
    np.testing.assert_allclose(gp.mean_edit(), (T - S).mean(0), rtol=0, atol=1e-12)
    with pytest.raises(cgp.errors.InvalidArgumentError, match="d_in == d_out"):
        GP(mean="zero").fit(S, T[:, :2]).mean_edit()


def test_different_output_dimension_with_zero_mean(rng):
    S, T = make_data(rng, n=15, d=3, dout=5)
    gp = GP(mean="zero").fit(S, T, theta=[1.1, 0.9], optimize=False)
    X = rng.normal(size=(4, 3))
    U, V = gp.predict(X)
    Ur, Vr = ref_predict(S, T, X, 1.1, 0.9, 0.01)
    assert U.shape == (4, 5)
    np.testing.assert_allclose(U, Ur, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(V, Vr, rtol=1e-10)


# ---------------------------------------------------------------- gradients

@pytest.mark.parametrize("mean,ard,learn_noise", VARIANTS)
def test_nlml_gradient_finite_differences(rng, mean, ard, learn_noise):
    S, T = make_data(rng, n=16, d=3)
    theta = fixed_theta(3, ard, learn_noise)
    gp = GP(mean=mean, ard=ard, learn_noise=learn_noise).fit(S, T, theta, optimize=False)
    f, g = gp.neg_log_marginal_likelihood(eval_gradient=True)
    assert g.shape == theta.shape
    h = 1e-5
    for i in range(len(theta)):
        tp, tm = theta.copy(), theta.copy()
        tp[i] *= np.exp(h)
        tm[i] *= np.exp(-h)
        fd = (gp.neg_log_marginal_likelihood(tp) - gp.neg_log_marginal_likelihood(tm)) / (2 * h)
        assert abs(g[i] - fd) <= 1e-6 * max(1.0, abs(fd)), (i, g[i], fd)


def test_neg_log_prob_gradient_finite_differences(rng):
    S, T = make_data(rng, n=12, d=4)
    gp = GP().fit(S, T)
    X = rng.normal(size=(3, 4))
    Y = gp.predict(X)[0] + 0.2 * rng.normal(size=(3, 4))
    L, G = gp.neg_log_prob(Y, X, return_grad=True)
    assert G.shape == Y.shape
    h = 1e-6
    for i in range(3):
        for j in range(4):
            Yp, Ym = Y.copy(), Y.copy()
            Yp[i, j] += h
            Ym[i, j] -= h
            fd = (gp.neg_log_prob(Yp, X)[i] - gp.neg_log_prob(Ym, X)[i]) / (2 * h)
            assert abs(G[i, j] - fd) <= 1e-6 * max(1.0, abs(fd))


# ---------------------------------------------------------------- scikit-learn

@pytest.mark.parametrize("mean", ["identity", "zero"])
def test_fixed_theta_equals_sklearn(rng, mean):
    S, T = make_data(rng, n=25, d=5)
    ls, mag, noise = 1.7, 0.6, 0.01
    gp = GP(noise=noise, mean=mean).fit(S, T, theta=[ls, mag], optimize=False)
    Y = T - S if mean == "identity" else T
    sk = sk_gp.GaussianProcessRegressor(ConstantKernel(mag) * RBF(ls), alpha=noise, optimizer=None,
                                        normalize_y=False).fit(S, Y)
    X = rng.normal(size=(40, 5))
    U, V = gp.predict(X)
    Us, std = sk.predict(X, return_std=True)
    if mean == "identity":
        Us = Us + X
    np.testing.assert_allclose(U, Us, rtol=0, atol=1e-8)
    assert std.shape == (40, 5)  # multi-output sklearn repeats the shared variance per column
    np.testing.assert_allclose(V[:, None] + 0 * std, std ** 2, rtol=0, atol=1e-8)
    # sklearn's log marginal likelihood already sums over output columns
    lml = sk.log_marginal_likelihood(np.log([mag, ls]))
    assert abs(gp.neg_log_marginal_likelihood() + lml) <= 1e-10 * abs(lml)


# n = 140 > 128: the coarse runs use a subset of the frames
@pytest.mark.parametrize("mean,n", [("identity", 30), ("zero", 40), ("identity", 140)])
def test_fit_no_worse_than_sklearn_optimum(rng, mean, n):
    S, T = make_data(rng, n=n, d=4)
    Y = T - S if mean == "identity" else T
    kernel = ConstantKernel(1.0, (1e-5, 1e5)) * RBF(1.0, (1e-5, 1e5))
    sk = sk_gp.GaussianProcessRegressor(kernel, alpha=0.01, n_restarts_optimizer=4, random_state=0).fit(S, Y)
    sk_nlml = -sk.log_marginal_likelihood_value_
    gp = GP(noise=0.01, mean=mean, min_lengthscale_rel=0).fit(S, T)
    ours = gp.neg_log_marginal_likelihood()
    assert ours <= sk_nlml + 1e-6
    # and the same objective: our NLML at sklearn's optimum equals -sklearn's value
    c, ls = np.exp(sk.kernel_.theta)
    assert abs(gp.neg_log_marginal_likelihood([ls, c]) - sk_nlml) <= 1e-8 * abs(sk_nlml)


def test_fit_with_learnt_noise_no_worse_than_sklearn(rng):
    from sklearn.gaussian_process.kernels import WhiteKernel
    S, T = make_data(rng, n=30, d=3)
    Y = T - S
    kernel = ConstantKernel(1.0, (1e-5, 1e5)) * RBF(1.0, (1e-5, 1e5)) + WhiteKernel(0.01, (1e-8, 1e2))
    sk = sk_gp.GaussianProcessRegressor(kernel, alpha=0.0, n_restarts_optimizer=4, random_state=0).fit(S, Y)
    gp = GP(learn_noise=True, min_lengthscale_rel=0).fit(S, T)
    assert len(gp.theta) == 3 and gp.noise == gp.theta[2]
    assert gp.neg_log_marginal_likelihood() <= -sk.log_marginal_likelihood_value_ + 1e-6


# ---------------------------------------------------------------- the length-scale bound

def test_lengthscale_lower_bound_with_few_frames(rng):
    # 12 frames whose edits are unrelated to the inputs: plain ML wants a length-scale near 0.
    S = rng.normal(size=(12, 8))
    T = S + 0.5 * rng.normal(size=(12, 8))
    med = np.median(pdist(S))
    gp = GP().fit(S, T)
    assert abs(gp.lengthscale - 0.5 * med) <= 1e-9 * med
    free = GP(min_lengthscale_rel=0).fit(S, T)
    assert free.lengthscale < 0.45 * med
    assert free.neg_log_marginal_likelihood() <= free.neg_log_marginal_likelihood(gp.theta) + 1e-9
    tight = GP(min_lengthscale_rel=1.0).fit(S, T)
    assert abs(tight.lengthscale - med) <= 1e-9 * med


def test_real_speech_track_lengthscale_bound(shared_data):
    """A real FACEGOOD speech track (116 FACS weights), 12 'edited' frames with a smooth synthetic edit:
    the default bound holds the length-scale at or above 0.5 x the median distance."""
    path = shared_data / "facegood" / "track_2_01.npz"
    if not path.is_file():
        pytest.skip(f"{path} not found")
    with np.load(path) as z:
        W = np.asarray(z["weights"], dtype=np.float64)  # (frames, 116)
    frames = np.linspace(0, len(W) - 1, 12).astype(int)
    S = W[frames]
    T = S + 0.2 * np.tanh(S @ np.random.default_rng(1).normal(size=(S.shape[1], S.shape[1])) / 10)
    med = np.median(pdist(S))
    gp = GP().fit(S, T)
    assert gp.lengthscale >= 0.5 * med * (1 - 1e-12)
    U, V = gp.predict(W[::25])
    assert np.all(np.isfinite(U)) and np.all(V > 0)
    # training frames are reproduced to within the noise
    Ut, _ = gp.predict(S)
    assert np.abs(Ut - T).max() < np.abs(T - S).max()


# ---------------------------------------------------------------- shapes, threads, state

def test_single_frame_and_properties(rng):
    S, T = make_data(rng, n=10, d=3)
    gp = GP().fit(S, T)
    assert gp.n_train == 10
    np.testing.assert_array_equal(gp.X_train, S)
    u, v = gp.predict(S[2])  # one frame (D,) is M = 1
    U, V = gp.predict(S[2:3])
    assert u.shape == (1, 3) and v.shape == (1,)
    np.testing.assert_array_equal(u, U)
    np.testing.assert_array_equal(v, V)
    lp = gp.neg_log_prob(T[2], S[2])
    assert lp.shape == (1,) and lp[0] == gp.neg_log_prob(T[2:3], S[2:3])[0]
    assert gp.magnitude == gp.theta[1] and gp.lengthscale == gp.theta[0]
    assert gp.noise == 0.01 and gp.jitter == 0.0
    ard = GP(ard=True).fit(S, T)
    assert ard.theta.shape == (4,) and ard.lengthscale.shape == (3,)
    assert "fitted on 10 frames" in repr(gp)


def test_thread_count_invariance(rng):
    S, T = make_data(rng, n=50, d=6)
    X = rng.normal(size=(333, 6))
    Y = rng.normal(size=(333, 6))
    out = []
    for threads in (1, 2, 3):
        gp = GP(threads=threads).fit(S, T, theta=[2.0, 0.7], optimize=False)
        U, V = gp.predict(X)
        L, G = gp.neg_log_prob(Y, X, return_grad=True)
        out.append((U, V, L, G))
    for o in out[1:]:
        for a, b in zip(out[0], o):
            assert np.array_equal(a, b)


def test_fit_returns_self_and_failed_refit_keeps_model(rng):
    S, T = make_data(rng, n=10, d=3)
    gp = GP()
    assert gp.fit(S, T) is gp
    theta, U = gp.theta.copy(), gp.predict(S)[0]
    bad = S.copy()
    bad[0, 0] = np.nan
    with pytest.raises(errors.NonFiniteError):
        gp.fit(bad, T)
    np.testing.assert_array_equal(gp.theta, theta)
    np.testing.assert_array_equal(gp.predict(S)[0], U)


# ---------------------------------------------------------------- bad input

def test_bad_constructor_arguments():
    with pytest.raises(ValueError, match="mean"):
        GP(mean="linear")
    with pytest.raises(ValueError, match="noise"):
        GP(noise=-1)
    with pytest.raises(ValueError, match="noise"):
        GP(noise=np.nan)
    with pytest.raises(ValueError, match="noise"):
        GP(noise=0, learn_noise=True)
    with pytest.raises(TypeError, match="noise"):
        GP(noise="0.1")
    with pytest.raises(TypeError, match="ard"):
        GP(ard="yes")
    with pytest.raises(ValueError, match="n_starts"):
        GP(n_starts=0)
    with pytest.raises(ValueError, match="min_lengthscale_rel"):
        GP(min_lengthscale_rel=-0.1)
    with pytest.raises(TypeError, match="threads"):
        GP(threads=1.5)


def test_bad_fit_arguments(rng):
    S, T = make_data(rng, n=8, d=3)
    gp = GP()
    with pytest.raises(ValueError, match="S"):
        gp.fit(S[0], T)
    with pytest.raises(ValueError, match="T"):
        gp.fit(S, T[:, :, None])
    with pytest.raises(ValueError, match="rows"):
        gp.fit(S, T[:5])
    with pytest.raises(ValueError, match="d_out"):
        gp.fit(S, T[:, :2])  # identity mean needs D' == D
    with pytest.raises(ValueError, match="S"):
        gp.fit(np.zeros((0, 3)), np.zeros((0, 3)))
    with pytest.raises(TypeError, match="S"):
        gp.fit(np.array([["a", "b", "c"]] * 8), T)
    with pytest.raises(TypeError, match="T"):
        gp.fit(S, "T")
    with pytest.raises(TypeError, match="S"):
        gp.fit(None, T)
    Sn = S.copy()
    Sn[1, 2] = np.inf
    with pytest.raises(errors.NonFiniteError, match="S"):
        gp.fit(Sn, T)
    Tn = T.copy()
    Tn[0, 0] = np.nan
    with pytest.raises(errors.NonFiniteError, match="T"):
        gp.fit(S, Tn)
    with pytest.raises(ValueError, match="theta"):
        gp.fit(S, T, theta=[1.0, -1.0], optimize=False)
    with pytest.raises(ValueError, match="theta"):
        gp.fit(S, T, theta=[1.0, 0.0])
    with pytest.raises(ValueError, match="theta"):
        gp.fit(S, T, theta=[1.0, 2.0, 3.0], optimize=False)
    with pytest.raises(errors.NonFiniteError, match="theta"):
        gp.fit(S, T, theta=[np.nan, 1.0], optimize=False)
    with pytest.raises(ValueError, match="theta"):
        gp.fit(S, T, optimize=False)
    with pytest.raises(ValueError, match="max_iter"):
        gp.fit(S, T, max_iter=0)
    with pytest.raises(TypeError, match="optimize"):
        gp.fit(S, T, optimize="no")
    # integer arrays are accepted (converted)
    gp.fit(np.arange(24).reshape(8, 3), np.arange(24).reshape(8, 3) + 1, theta=[3.0, 1.0], optimize=False)


def test_predict_before_fit_and_bad_predict_arguments(rng):
    gp = GP()
    S, T = make_data(rng, n=8, d=3)
    for call in (lambda: gp.predict(S), lambda: gp.neg_log_prob(T, S), lambda: gp.theta,
                 lambda: gp.neg_log_marginal_likelihood(), lambda: gp.n_train, lambda: gp.X_train):
        with pytest.raises(errors.StateError, match="fit"):
            call()
    gp.fit(S, T)
    with pytest.raises(ValueError, match="X"):
        gp.predict(np.zeros((4, 2)))  # D mismatch
    with pytest.raises(ValueError, match="X"):
        gp.predict(np.zeros(5))
    with pytest.raises(ValueError, match="X"):
        gp.predict(np.zeros((0, 3)))
    with pytest.raises(ValueError, match="X"):
        gp.predict(np.zeros((2, 3, 1)))
    with pytest.raises(TypeError, match="X"):
        gp.predict("frames")
    with pytest.raises(TypeError, match="X"):
        gp.predict(np.zeros((2, 3), dtype=complex))
    Xn = np.zeros((2, 3))
    Xn[1, 1] = np.nan
    with pytest.raises(errors.NonFiniteError, match="X"):
        gp.predict(Xn)
    with pytest.raises(errors.NonFiniteError, match="X"):
        gp.neg_log_prob(np.zeros((2, 3)), Xn)
    Yn = np.zeros((2, 3))
    Yn[0, 0] = np.inf
    with pytest.raises(errors.NonFiniteError, match="Y"):
        gp.neg_log_prob(Yn, np.zeros((2, 3)))
    with pytest.raises(ValueError, match="Y"):
        gp.neg_log_prob(np.zeros((2, 4)), np.zeros((2, 3)))
    with pytest.raises(ValueError, match="frames"):
        gp.neg_log_prob(np.zeros((3, 3)), np.zeros((2, 3)))
    with pytest.raises(ValueError, match="theta"):
        gp.neg_log_marginal_likelihood([1.0])
    with pytest.raises(ValueError, match="theta"):
        gp.neg_log_marginal_likelihood([1.0, -2.0])


def test_not_positive_definite():
    S = np.array([[0.0, 0], [0, 0], [1, 0], [1, 0]])
    T = S + 0.1
    gp = GP(noise=0.0, max_jitter=0.0)
    with pytest.raises(errors.NotPositiveDefiniteError, match="positive definite"):
        gp.fit(S, T, theta=[1.0, 1.0], optimize=False)
    ok = GP(noise=0.0).fit(S, T, theta=[1.0, 1.0], optimize=False)
    assert 0 < ok.jitter <= 1e-6
    U, V = ok.predict(S)
    np.testing.assert_allclose(U, T, atol=1e-4)


def test_more_starts_never_worse_and_max_iter_is_respected(rng):
    S, T = make_data(rng, n=25, d=4)
    one = GP(n_starts=1, min_lengthscale_rel=0).fit(S, T)
    five = GP(n_starts=5, min_lengthscale_rel=0).fit(S, T)
    assert five.neg_log_marginal_likelihood() <= one.neg_log_marginal_likelihood() + 1e-9
    # one evaluation per run: theta stays at the start (c = 1: the median distance, theta2 = mean(Y^2))
    first = GP(n_starts=1).fit(S, T, max_iter=1)
    Y = T - S
    np.testing.assert_allclose(first.theta, [np.median(pdist(S)), np.mean(Y ** 2)], rtol=1e-12)
    # started from a given theta, one run goes downhill from there
    start = np.array([3.0, 0.5])
    g = GP(min_lengthscale_rel=0).fit(S, T, theta=start)
    assert g.neg_log_marginal_likelihood() < g.neg_log_marginal_likelihood(start)


@pytest.mark.parametrize("kernel", ["se", "matern52"])
@pytest.mark.parametrize("mean,ard", [("identity", False), ("identity", True), ("zero", False)])
def test_loo_residuals_equal_refits_without_each_pair(rng, mean, ard, kernel):
    """cgp_gp_loo_residuals against an independent reference: for each i, a GP fitted at the same theta and
    noise on the other N - 1 pairs, predicting pair i."""
    S = rng.normal(size=(9, 3))
    T = S + 0.3 * np.sin(S) + 0.05 * rng.normal(size=S.shape)
    gp = GP(mean=mean, ard=ard, kernel=kernel).fit(S, T)
    assert gp.jitter == 0.0
    r = gp.loo_residuals()
    for i in range(len(S)):
        keep = np.arange(len(S)) != i
        other = GP(noise=gp.noise, mean=mean, ard=ard, kernel=kernel, max_jitter=0.0).fit(
            S[keep], T[keep], theta=gp.theta, optimize=False)
        U, _ = other.predict(S[i:i + 1])
        Y = T[i] - (S[i] if mean == "identity" else 0.0)
        np.testing.assert_allclose(r[i], Y - (U[0] - (S[i] if mean == "identity" else 0.0)), atol=1e-10)


@pytest.mark.parametrize("scale", [1e-3, 1.0, 1e3])
@pytest.mark.parametrize("n", [1, 2, 7, 8, 40])
def test_median_distance_is_numpys_median_of_the_pairwise_distances(rng, scale, n):
    from cgp.gp import median_distance
    X = rng.normal(size=(n, 5)) * scale
    want = float(np.median(pdist(X))) if n > 1 else 1.0
    assert median_distance(X) == pytest.approx(want, rel=1e-14)
    assert median_distance(np.repeat(X[:1], 3, axis=0)) == 1.0  # coinciding rows: the fallback
    with pytest.raises(cgp.errors.NonFiniteError, match="^X"):
        median_distance(np.where(np.eye(max(n, 2), 5) > 0, np.nan, 1.0))
