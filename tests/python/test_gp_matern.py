"""cgp.GaussianProcess(kernel="matern52"): the Matérn 5/2 kernel against scikit-learn, numpy formulas, finite
differences and brute-force refits; its round trip through a style file; unit-freedom; why it exists (a sharp
onset from ~20 samples); and the refused values."""
import struct
import zlib

import numpy as np
import pytest

import cgp
from cgp import errors, sample
from cgp.gp import kernel_matrix

sk_gp = pytest.importorskip("sklearn.gaussian_process")
from sklearn.gaussian_process.kernels import ConstantKernel, Matern, WhiteKernel  # noqa: E402
from test_style_hostile import small_style  # noqa: E402


def GP(**kw):
    """sigma^2 absolute (0.01 unless given, sklearn's alpha): a length scale of 1 makes the relative noise exactly
    that (as test_gp.py's references)."""
    kw.setdefault("noise", 0.01)
    kw.setdefault("length_scale", 1.0)
    kw.setdefault("kernel", "matern52")
    return cgp.GaussianProcess(**kw)


def ref_kernel(A, B, ls, mag):
    """cgp.h: theta2 (1 + sqrt5 r + 5/3 r^2) exp(-sqrt5 r), r^2 = sum_j (a_j - b_j)^2 / l_j^2."""
    ls = np.broadcast_to(np.asarray(ls, float), (A.shape[1],))
    r = np.sqrt((((A[:, None, :] - B[None, :, :]) / ls) ** 2).sum(-1))
    return mag * (1 + np.sqrt(5) * r + 5 / 3 * r ** 2) * np.exp(-np.sqrt(5) * r)


def make_data(rng, n=20, d=4):
    S = rng.normal(size=(n, d))
    T = S + 0.5 * np.sin(S @ rng.normal(size=(d, d)) / np.sqrt(d)) + 0.02 * rng.normal(size=(n, d))
    return S, T


def sklearn_model(ls, mag, noise, S, Y):
    kernel = ConstantKernel(mag, "fixed") * Matern(ls, "fixed", nu=2.5)
    return sk_gp.GaussianProcessRegressor(kernel, alpha=noise, optimizer=None, normalize_y=False).fit(S, Y)


# ---------------------------------------------------------------- Eq. 3 and Eq. 1 against scikit-learn

@pytest.mark.parametrize("mean", ["identity", "zero"])
@pytest.mark.parametrize("ard", [False, True])
def test_fixed_theta_predict_equals_sklearn(rng, mean, ard):
    S, T = make_data(rng, n=25, d=5)
    ls = np.linspace(0.9, 2.1, 5) if ard else 1.7
    mag, noise = 0.6, 0.01
    gp = GP(noise=noise, mean=mean, ard=ard).fit(S, T, theta=np.r_[ls, mag], optimize=False)
    Y = T - S if mean == "identity" else T
    sk = sklearn_model(ls, mag, noise, S, Y)
    X = np.vstack([rng.normal(size=(40, 5)), S[:3] + 1e-3, 8 + rng.normal(size=(2, 5))])  # near and far frames
    U, V = gp.predict(X)
    Us, std = sk.predict(X, return_std=True)
    if mean == "identity":
        Us = Us + X
    np.testing.assert_allclose(U, Us, rtol=0, atol=1e-9)
    np.testing.assert_allclose(V, std[:, 0] ** 2, rtol=0, atol=1e-9)  # the latent variance, shared by the columns
    # the SE with the same theta predicts something else: the option reaches the C kernel
    se = GP(noise=noise, mean=mean, ard=ard, kernel="se").fit(S, T, theta=np.r_[ls, mag], optimize=False)
    assert np.abs(se.predict(X)[0] - U).max() > 1e-3


@pytest.mark.parametrize("ard", [False, True])
def test_nlml_and_gradient_equal_sklearn(rng, ard):
    S, T = make_data(rng, n=30, d=3)
    ls = np.array([0.8, 1.3, 1.9]) if ard else 1.4
    mag, noise = 0.7, 0.02
    gp = GP(noise=noise, ard=ard).fit(S, T, theta=np.r_[ls, mag], optimize=False)
    # sklearn: the log marginal likelihood (summed over the output columns) and its gradient in the logs of its
    # parameters, ordered (constant, length-scales); ours: the NLML and d / d log theta, (length-scales, theta2)
    kernel = ConstantKernel(mag, (1e-9, 1e9)) * Matern(ls, (1e-9, 1e9), nu=2.5)  # free: so that it has a gradient
    sk = sk_gp.GaussianProcessRegressor(kernel, alpha=noise, optimizer=None).fit(S, T - S)
    lml, dlml = sk.log_marginal_likelihood(np.log(np.r_[mag, ls]), eval_gradient=True)
    f, g = gp.neg_log_marginal_likelihood(eval_gradient=True)
    assert f == pytest.approx(-lml, rel=1e-11)
    np.testing.assert_allclose(g, -np.r_[dlml[1:], dlml[0]], rtol=1e-8, atol=1e-9)


def test_learnt_noise_nlml_and_gradient_equal_sklearn(rng):
    S, T = make_data(rng, n=24, d=3)
    ls, mag, noise = 1.2, 0.5, 0.03
    gp = GP(learn_noise=True).fit(S, T, theta=[ls, mag, noise], optimize=False)
    kernel = ConstantKernel(mag, (1e-9, 1e9)) * Matern(ls, (1e-9, 1e9), nu=2.5) + WhiteKernel(noise, (1e-12, 1e9))
    sk = sk_gp.GaussianProcessRegressor(kernel, alpha=0.0, optimizer=None).fit(S, T - S)
    lml, dlml = sk.log_marginal_likelihood(np.log([mag, ls, noise]), eval_gradient=True)  # (c, l, sigma^2)
    f, g = gp.neg_log_marginal_likelihood(eval_gradient=True)
    assert f == pytest.approx(-lml, rel=1e-11)
    np.testing.assert_allclose(g, -dlml[[1, 0, 2]], rtol=1e-8, atol=1e-9)


@pytest.mark.parametrize("ard,learn_noise,n", [(False, False, 12), (True, False, 12), (False, True, 12),
                                               (True, True, 60)])  # 60 > 48: Ky^-1 by LAPACK
def test_nlml_gradient_central_differences(rng, ard, learn_noise, n):
    S, T = make_data(rng, n=n, d=3)
    theta = np.r_[np.linspace(0.8, 1.6, 3) if ard else [1.1], 0.9, [0.04] if learn_noise else []]
    gp = GP(ard=ard, learn_noise=learn_noise, mean="zero").fit(S, T, theta=theta, optimize=False)
    _, g = gp.neg_log_marginal_likelihood(eval_gradient=True)
    h = 1e-5
    for i in range(len(theta)):
        up, dn = theta.copy(), theta.copy()
        up[i] *= np.exp(h)
        dn[i] *= np.exp(-h)
        fd = (gp.neg_log_marginal_likelihood(up) - gp.neg_log_marginal_likelihood(dn)) / (2 * h)
        assert abs(g[i] - fd) <= 1e-6 * max(1.0, abs(fd)), (i, g[i], fd)


@pytest.mark.parametrize("ard", [False, True])
def test_fit_no_worse_than_sklearn_from_the_same_start(rng, ard):
    S, T = make_data(rng, n=35, d=3)
    Y = T - S
    l0 = np.full(3, 1.0) if ard else 1.0
    c0 = float((Y ** 2).mean())
    kernel = ConstantKernel(c0, (1e-5, 1e5)) * Matern(l0, (1e-5, 1e5), nu=2.5)
    sk = sk_gp.GaussianProcessRegressor(kernel, alpha=0.01, n_restarts_optimizer=0).fit(S, Y)
    sk_nlml = -sk.log_marginal_likelihood_value_
    gp = GP(ard=ard, min_lengthscale_rel=0).fit(S, T, theta=np.r_[l0, c0], optimize=True, max_iter=200)
    assert gp.neg_log_marginal_likelihood() <= sk_nlml + 1e-6
    # the same objective: ours at sklearn's optimum is -sklearn's value
    c, *ls = np.exp(sk.kernel_.theta)
    assert gp.neg_log_marginal_likelihood(np.r_[ls, c]) == pytest.approx(sk_nlml, rel=1e-9)
    # and the multi-start fit too
    assert GP(ard=ard, min_lengthscale_rel=0).fit(S, T).neg_log_marginal_likelihood() <= sk_nlml + 1e-6


# ---------------------------------------------------------------- kernel matrix, leave-one-out

@pytest.mark.parametrize("ard", [False, True])
def test_kernel_matrix_equals_the_formula(rng, ard):
    A, B = rng.normal(size=(7, 4)), rng.normal(size=(5, 4)) * 2
    ell = np.array([0.7, 1.1, 1.9, 0.4]) if ard else 1.3
    K = kernel_matrix(A, B, ell, 2.0, kernel="matern52")
    np.testing.assert_allclose(K, ref_kernel(A, B, ell, 2.0), rtol=1e-13, atol=1e-300)
    KA = kernel_matrix(A, A, ell, 2.0, kernel="matern52")  # a set with itself: mirrored, theta2 on the diagonal
    np.testing.assert_array_equal(KA, KA.T)
    np.testing.assert_array_equal(KA.diagonal(), 2.0)
    np.testing.assert_array_equal(kernel_matrix(A, B, ell, 2.0), kernel_matrix(A, B, ell, 2.0, kernel="se"))
    assert np.abs(kernel_matrix(A, B, ell, 2.0) - K).max() > 1e-3
    # a fitted GP's own kernel between its training inputs is the one its fit factorised
    S, T = make_data(rng, n=10, d=4)
    gp = GP(ard=ard, noise=1e-10, max_jitter=0.0).fit(S, T, theta=np.r_[ell, 0.8], optimize=False)
    np.testing.assert_allclose(gp.predict(S)[0], T, atol=1e-6)  # noise-free: interpolates


# ---------------------------------------------------------------- options, copies, style files

def test_kernel_option_round_trips_through_c(rng):
    S, T = make_data(rng, n=12, d=3)
    assert cgp.GaussianProcess().kernel == "se"
    gp = GP(ard=True).fit(S, T)
    assert gp.kernel == "matern52" and gp._fitted().options["kernel"] == 1
    cp = gp.copy()
    assert cp.kernel == "matern52" and cp.ard
    for a, b in zip(gp.predict(S), cp.predict(S)):
        np.testing.assert_array_equal(a, b)
    assert GP().copy().kernel == "matern52"  # unfitted
    assert "kernel='matern52'" in repr(gp) and "kernel" not in repr(cgp.GaussianProcess())


@pytest.fixture(scope="module")
def matern_style():
    return small_style(ard=False, kernel="matern52")


def test_style_file_keeps_the_kernel_and_the_predictions_bit_for_bit(matern_style):
    seq, style = matern_style
    assert style.gp.kernel == "matern52"
    blob = style.to_bytes()
    loaded = cgp.StyleModel.from_bytes(blob)
    assert loaded.gp.kernel == "matern52"
    np.testing.assert_array_equal(loaded.gp.theta, style.gp.theta)
    X = style.region_model.encode(seq.markers)
    for a, b in zip(style.gp.predict(X), loaded.gp.predict(X)):
        np.testing.assert_array_equal(a, b)
    other = sample.sequence(1, frames=40)
    for s_ in (seq, other):
        a, b = style.apply(s_), loaded.apply(s_)
        np.testing.assert_array_equal(a.markers, b.markers)
        np.testing.assert_array_equal(a.confidence, b.confidence)
    assert loaded.to_bytes() == blob
    # the GP section (GPRC, container layout of serial.h) is version 3, its payload too, and holds the kernel id 1
    # after opts.threads (cgp_gp_write: u32 version, 2 f64, 5 u32, 2 f64, threads, kernel)
    pos, n, at = 16, struct.unpack_from("<I", blob, 12)[0], None
    for _ in range(n):
        tag, version, size = struct.unpack_from("<4sIQ", blob, pos)
        if tag == b"GPRC":
            payload = blob[pos + 16:pos + 16 + size]
            assert version == 3 and struct.unpack_from("<I", payload, 0)[0] == 3
            at = pos + 16 + 4 + 16 + 20 + 16 + 4
            assert struct.unpack_from("<I", blob, at)[0] == 1
        pos += 16 + size

    def with_kernel_id(k):  # the file with another kernel id, its CRC32 (the last 4 bytes) made right
        body = bytearray(blob[:-4])
        struct.pack_into("<I", body, at, k)
        return bytes(body) + struct.pack("<I", zlib.crc32(body) & 0xFFFFFFFF)

    assert cgp.StyleModel.from_bytes(with_kernel_id(0)).gp.kernel == "se"  # the id is what selects the kernel
    for k in (2, 0xFFFFFFFF):
        with pytest.raises(errors.FileFormatError, match="GPRC: Gaussian process kernel is unknown"):
            cgp.StyleModel.from_bytes(with_kernel_id(k))


# ---------------------------------------------------------------- units, motivation, bad values

@pytest.mark.parametrize("ard", [False, True])
@pytest.mark.parametrize("s", [1e-3, 1e3])
def test_fit_and_predict_are_unit_free(rng, ard, s):
    """S and T scaled by s: at a theta scaled (lengths by s, variances by s^2) the predictions scale to rounding;
    the maximum-likelihood fit's theta to the optimiser's tolerance (the last bits of S / L change its path: the
    SE's moves as much here), and so its predictions and the unitless confidence 1 - V / theta2."""
    S, T = make_data(rng, n=18, d=3)
    X = rng.normal(size=(6, 3))
    nl = 3 if ard else 1
    theta = np.r_[np.linspace(0.9, 1.7, nl), 0.4]
    scale = np.r_[np.full(nl, s), s * s]
    g0 = cgp.GaussianProcess(kernel="matern52", ard=ard).fit(S, T, theta=theta, optimize=False)
    g1 = cgp.GaussianProcess(kernel="matern52", ard=ard).fit(S * s, T * s, theta=theta * scale, optimize=False)
    U0, V0 = g0.predict(X)
    U1, V1 = g1.predict(X * s)
    np.testing.assert_allclose(U1 / s, U0, rtol=0, atol=1e-12 * (1 + np.abs(U0).max()))
    np.testing.assert_allclose(V1 / s ** 2, V0, rtol=1e-11)
    g0 = cgp.GaussianProcess(kernel="matern52", ard=ard).fit(S, T)
    g1 = cgp.GaussianProcess(kernel="matern52", ard=ard).fit(S * s, T * s)
    np.testing.assert_allclose(g1.theta / (g0.theta * scale), 1.0, rtol=1e-6)
    U0, V0 = g0.predict(X)
    U1, V1 = g1.predict(X * s)
    np.testing.assert_allclose(U1 / s, U0, rtol=0, atol=1e-7 * (1 + np.abs(U0).max()))
    np.testing.assert_allclose(1 - V1 / g1.magnitude, 1 - V0 / g0.magnitude, atol=1e-7)


@pytest.mark.parametrize("s", [1e-3, 1e3])
def test_edit_session_with_the_matern_kernel_is_unit_free(matern_style, s):
    seq, style = matern_style
    scaled = cgp.Sequence(seq.markers * s, seq.layout, seq.fps, units=seq.units)
    e = cgp.EditSession(scaled)
    for f in (0, 13, 26, 39):
        m = seq.markers[f].copy()
        m[:30, 1] += 0.8
        e.edit(f, m * s)
    st = e.learn(max_iter=40, ard=False, kernel="matern52")
    assert st.gp.kernel == "matern52"
    np.testing.assert_allclose(st.gp.theta[:1] / s, style.gp.theta[:1], rtol=1e-8)
    a, b = style.apply(seq), st.apply(scaled)
    edit = np.abs(a.markers - seq.markers).max()
    assert edit > 0.1
    np.testing.assert_allclose(b.markers / s, a.markers, rtol=0, atol=1e-9 * edit)
    np.testing.assert_allclose(b.confidence, a.confidence, atol=1e-9)


def smoothstep_of_one_input(X):
    t = np.clip(X[:, 0] / 0.3, 0, 1)
    return (t * t * (3 - 2 * t))[:, None]


@pytest.mark.parametrize("d,ard", [(1, False), (3, True)])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_matern_interpolates_a_sharp_onset_far_better_than_the_se(d, ard, seed):
    """Why the option exists (cgp.h): 20 samples of a smoothstep of one input, the held-out RMS error of each
    kernel's maximum-likelihood fit. Measured: the Matérn's 0.011-0.024, the SE's 0.04-13 (it rings)."""
    rng = np.random.default_rng(seed)
    S = rng.uniform(-1, 1, size=(20, d))
    X = rng.uniform(-1, 1, size=(2000, d))
    err = {}
    for kernel in ("se", "matern52"):
        gp = cgp.GaussianProcess(mean="zero", ard=ard, noise=1e-6, kernel=kernel).fit(S, smoothstep_of_one_input(S))
        err[kernel] = np.sqrt(((gp.predict(X)[0] - smoothstep_of_one_input(X)) ** 2).mean())
    assert err["matern52"] < 0.05
    assert err["matern52"] < 0.5 * err["se"], err


@pytest.mark.parametrize("bad", ["rbf", "SE", "matern", "", 1, None, b"se"])
def test_bad_kernel_is_refused_naming_the_choices(bad):
    with pytest.raises(errors.InvalidArgumentError, match=r"^kernel must be one of 'se', 'matern52', got"):
        cgp.GaussianProcess(kernel=bad)
    with pytest.raises(errors.InvalidArgumentError, match="kernel"):
        kernel_matrix(np.zeros((2, 2)), np.zeros((2, 2)), 1.0, kernel=bad)


def test_c_refuses_an_unknown_kernel_id():
    from cgp import _cgp
    with pytest.raises(errors.InvalidArgumentError, match="opts.kernel"):
        _cgp.GP(0.01, 1, False, False, 100, 3, 0.5, 1e-6, 0.0, 2)
    with pytest.raises(errors.InvalidArgumentError, match="kernel"):
        _cgp.gp_kernel_matrix(np.zeros((2, 2)), np.zeros((2, 2)), np.ones(1), 1.0, -1)


def test_key_frame_recommendation_scores_with_the_styles_kernel(matern_style, monkeypatch):
    """EditSession.recommend_keyframes after a Matérn fit scores with that kernel (cgp.gp.kernel_matrix), not the
    SE's with the Matérn's hyper-parameters."""
    from cgp import pipeline
    seq, _ = matern_style
    s = cgp.EditSession(seq)
    for f in (0, 13, 26, 39):
        e = seq.markers[f].copy()
        e[:30, 1] += 0.8
        s.edit(f, e)
    s.learn(max_iter=40, ard=False, kernel="matern52")
    seen = []
    real = pipeline.kernel_matrix
    monkeypatch.setattr(pipeline, "kernel_matrix", lambda *a: seen.append(a[4]) or real(*a))
    frames = s.recommend_keyframes(3)
    assert len(frames) == 3 and seen and set(seen) == {"matern52"}


def test_neg_log_prob_is_eq3_on_the_matern_prediction(rng):
    S, T = make_data(rng, n=15, d=3)
    gp = GP(ard=True).fit(S, T)
    X = rng.normal(size=(9, 3))
    Y = X + 0.1 * rng.normal(size=X.shape)
    U, V = gp.predict(X)
    L, G = gp.neg_log_prob(Y, X, return_grad=True)
    np.testing.assert_allclose(L, ((Y - U) ** 2).sum(1) / (2 * V) + 1.5 * np.log(V), rtol=1e-12)
    np.testing.assert_allclose(G, (Y - U) / V[:, None], rtol=1e-12)
