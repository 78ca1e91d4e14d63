"""The low-rank weight models (issue 15; CGP_WEIGHT_MODEL_LOWRANK_*): the C factorisation cgp_weight_factor
against scipy's least squares and exact low-rank data, censoring at the bounds, the models learnt and chosen by
cgp.weight_space, the C editor's formula against numpy, the style file's WSPC v2 section and its damage."""
import struct
import warnings

import numpy as np
import pytest
from scipy.optimize import least_squares

import cgp
from cgp import _cgp
from cgp import weight_space as ws
from cgp.errors import InvalidArgumentError, NonFiniteError

ADD, GAIN = ws.MODEL_CODES["lowrank_additive"], ws.MODEL_CODES["lowrank_gain"]


def _masked_residual(W, E, U, A, gain, lo=0.0, hi=1.0):
    D = E - W
    P = W if gain else np.ones_like(W)
    obs = ((E > lo + 1e-9) & (E < hi - 1e-9)) | (np.abs(D) <= 1e-9)
    return np.sum(np.where(obs, D - P * (U @ A.T), 0.0) ** 2), obs


@pytest.mark.parametrize("gain", [False, True])
def test_factor_recovers_an_exact_rank_one_edit(gain):
    rng = np.random.default_rng(1)
    W = rng.uniform(0.05, 0.6, (15, 7))
    u = np.sin(3 * W[:, 2])                 # the shared curve, a function of one input
    a = np.array([0.3, -1.0, 0.5, 0.0, 0.8, 0.2, -0.4])
    E = W + (W if gain else 1.0) * np.outer(u, a) * 0.3
    E = np.clip(E, 0, 1)
    U, A, det = _cgp.weight_factor(W, E, None, None, GAIN if gain else ADD, 1)
    assert det.all()
    # unique up to scale: A's largest |entry| is +1 (here -1.0 -> the sign flips), and the product is exact
    assert np.max(np.abs(A)) == pytest.approx(1.0) and A[np.argmax(np.abs(A[:, 0])), 0] == 1.0
    np.testing.assert_allclose(A[:, 0], a / a[1], atol=1e-10)
    _, obs = _masked_residual(W, E, U, A, gain)
    assert obs.all() or not gain  # (the additive edit clips some weights at 0: censored, left out)
    np.testing.assert_allclose(((W if gain else 1.0) * (U @ A.T))[obs], (E - W)[obs], atol=1e-10)


@pytest.mark.parametrize("gain", [False, True])
@pytest.mark.parametrize("scale", [1e-3, 1.0, 1e3])
def test_factor_reaches_the_least_squares_optimum(gain, scale):
    """Noisy, partly censored data: C's residual is scipy's (least_squares over U and A from many starts), and
    the bounds scale with the weights (a rig's weights are unit-free, but its bounds need not be [0, 1])."""
    rng = np.random.default_rng(2)
    n, K = 12, 6
    W = rng.uniform(0, 0.8, (n, K))
    E = np.clip(W + (W if gain else 1.0) * np.outer(rng.normal(size=n), rng.normal(size=K)) * 0.6
                + 0.01 * rng.normal(size=(n, K)), 0, 1)
    lo, hi = np.zeros(K), np.ones(K)
    U, A, det = _cgp.weight_factor(W * scale, E * scale, lo * scale, hi * scale, GAIN if gain else ADD, 1)
    res_c, obs = _masked_residual(W * scale, E * scale, U, A, gain, 0.0, scale)
    P = W * scale if gain else np.ones_like(W)

    def f(x):
        return np.where(obs, (E - W) * scale - P * np.outer(x[:n], x[n:]), 0.0).ravel()
    best = min((least_squares(f, rng.normal(size=n + K), xtol=1e-15, ftol=1e-15, gtol=1e-15) for _ in range(8)),
               key=lambda r: r.cost)
    assert res_c <= 2 * best.cost * (1 + 1e-6) + 1e-20 * scale ** 2
    np.testing.assert_allclose(P * (U @ A.T), P * np.outer(best.x[:n], best.x[n:]), atol=1e-6 * scale)
    assert obs.sum() < obs.size  # some entries were censored (at 0 or 1)


@pytest.mark.parametrize("gain", [False, True])
@pytest.mark.parametrize("scale", [2.0 ** -300, 1e-100, 1e100, 2.0 ** 300])
def test_factor_is_unit_free_at_extreme_scales(gain, scale):
    """Weights and bounds of any magnitude factorise as at 1 (the start's subspace iteration squares the edits
    twice: unscaled, edits below ~1e-77 or above ~1e77 gave A = U = 0, nothing determined, no error)."""
    rng = np.random.default_rng(1)
    W = rng.uniform(0.05, 0.6, (15, 7))
    a = np.array([0.3, -1.0, 0.5, 0.0, 0.8, 0.2, -0.4])
    E = W + (W if gain else 1.0) * np.outer(np.sin(3 * W[:, 2]), a) * 0.3
    lo, hi = np.full(7, -1.0), np.full(7, 2.0)
    U1, A1, det1 = _cgp.weight_factor(W, E, lo, hi, GAIN if gain else ADD, 1)
    U, A, det = _cgp.weight_factor(W * scale, E * scale, lo * scale, hi * scale, GAIN if gain else ADD, 1)
    assert det.all() and (det == det1).all()
    np.testing.assert_allclose(A, A1, rtol=1e-10)
    np.testing.assert_allclose(U, U1 * (1.0 if gain else scale), rtol=1e-10)
    if np.log2(scale) % 1 == 0:  # a power of two: the same bits
        assert (A == A1).all() and (U == U1 * (1.0 if gain else scale)).all()


def test_factor_gives_a_shape_nothing_pins_no_loading():
    """A shape at 0 on every edited key and a little above it where nothing was edited, its edit there the
    inverse rig's rounding noise (1e-16): its loading was noise / noise, the largest, normalised to 1 (the real
    ones ~0.01, the latent curve x 60), so the editor edited that never-edited shape wildly wherever its weight
    is not 0, and the factors flipped with 1e-16 changes (the low-rank models depended on the length unit)."""
    rng = np.random.default_rng(4)
    n, K = 10, 4
    W = rng.uniform(0.1, 0.6, (n, K))
    g = np.r_[np.linspace(0.2, 1, 7), 0, 0, 0]
    a = np.array([1.0, 0.5, -0.3, 0.0])
    W[:7, 3] = 0.0
    W[7:, 3] = [0.003, 0.006, 0.014]
    E = W * (1 + np.outer(g, a))
    for eps in (0.0, 1e-16, -3e-16, 5e-16):
        E2 = E.copy()
        E2[7:, 3] += eps * np.array([1, -1, 2])
        E2[7:, 0] += eps
        U, A, det = _cgp.weight_factor(W, E2, None, None, GAIN, 1)
        np.testing.assert_allclose(A[:, 0], a, atol=1e-9)
        np.testing.assert_allclose(U[:, 0], g, atol=1e-9)
        assert det.all()


def test_factor_censors_edits_that_hit_a_bound():
    """A gain of 2 on weights near 0.7 clips at 1: counted as observed, the clipped frames would pull the
    curve down; censored, the curve is the unclipped one exactly."""
    rng = np.random.default_rng(3)
    W = rng.uniform(0.1, 0.7, (10, 4))
    g = np.linspace(0, 1, 10)
    E = np.clip(W * (1 + g[:, None]), 0, 1)
    assert (E == 1).any()
    U, A, det = _cgp.weight_factor(W, E, None, None, GAIN, 1)
    np.testing.assert_allclose(A[:, 0], 1.0, atol=1e-12)
    np.testing.assert_allclose(U[det, 0], g[det], atol=1e-12)
    # a key frame whose every entry is censored pins nothing: not determined, and its latent value is 0
    E2 = E.copy()
    E2[4] = 1.0
    U2, _, det2 = _cgp.weight_factor(W, E2, None, None, GAIN, 1)
    assert not det2[4] and U2[4, 0] == 0.0 and det2[np.arange(10) != 4].all()


def test_factor_refuses_bad_input():
    W = np.full((5, 3), 0.5)
    with pytest.raises(InvalidArgumentError, match="rank 0"):
        _cgp.weight_factor(W, W, None, None, ADD, 0)
    with pytest.raises(InvalidArgumentError, match="rank 6"):
        _cgp.weight_factor(W, W, None, None, ADD, 6)
    with pytest.raises(InvalidArgumentError, match="LOWRANK"):
        _cgp.weight_factor(W, W, None, None, 1, 1)
    bad = W.copy()
    bad[2, 1] = np.nan
    with pytest.raises(NonFiniteError, match=r"weights_edited\[7\] is NaN \(frame 2, shape 1\)"):
        _cgp.weight_factor(W, bad, None, None, ADD, 1)
    with pytest.raises(InvalidArgumentError, match="lower bound"):
        _cgp.weight_factor(W, W, np.ones(3), np.ones(3), ADD, 1)
    with pytest.raises(InvalidArgumentError, match="weights_edited"):
        _cgp.weight_factor(W, W[:4], None, None, ADD, 1)
    # no edit at all: nothing determined, no error (learning then leaves the model out)
    U, A, det = _cgp.weight_factor(W, W, None, None, ADD, 1)
    assert not det.any() and not U.any()


# ---------------------------------------------------------------- learnt on a rig sequence, applied in C

def _exaggerate_open(W, names):
    """The quality harness's context style: every mouth / jaw weight x (1 + 0.8 o), o a smoothstep of jawOpen."""
    jaw = W[:, names.index("jawOpen")]
    x = np.clip((jaw - 0.05) / 0.15, 0, 1)
    o = x * x * (3 - 2 * x)
    cols = [i for i, n in enumerate(names) if n.startswith("mouth") or n.startswith("jaw")]
    out = W.copy()
    out[:, cols] *= (1 + 0.8 * o)[:, None]
    return np.clip(out, 0, 1)


@pytest.fixture(scope="module")
def gain_session():
    face = cgp.sample.face(seed=0)
    rig = face.rig
    W = cgp.sample.performance(seed=0, frames=240).weights
    seq = rig.sequence(W, 30.0)
    names = list(rig.names)
    Wt = _exaggerate_open(W, names)
    session = cgp.EditSession(seq)
    keys = session.recommend_keyframes(20)
    for f in keys:
        session.edit(int(f), rig.markers(Wt[f]))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        session.learn()
    return rig, W, Wt, np.sort(keys), session


def _held_rel(W, Wt, P, keys):
    held = np.setdiff1d(np.arange(len(W)), keys)
    return np.sqrt(np.mean((P[held] - Wt[held]) ** 2)) / np.sqrt(np.mean((Wt[held] - W[held]) ** 2))


def test_auto_chooses_the_low_rank_gain_for_a_shared_curve(gain_session):
    rig, W, Wt, keys, session = gain_session
    info = session.style.weight_selection
    loo = info["loo_error"]
    assert {"weights_lowrank_gain", "weights_lowrank_additive", "both_lowrank_gain"} <= set(loo)
    assert info["weight_model"] == "lowrank_gain" and info["weight_inputs"] == ["jawOpen"]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        errs = {}
        for model in ("gain", "additive", "lowrank_gain"):
            ws.learn(session.style, session.sequence, np.array(sorted(session.edits)),
                     np.stack([session.edits[f] for f in sorted(session.edits)]), "weights", model=model)
            errs[model] = _held_rel(W, Wt, session.apply(space="weights").weights, keys)
    # the shared curve generalises where one GP per shape does not (the quality harness's hardest pair, here on
    # the built-in sample): a quarter of the per-shape models' error or less
    assert errs["lowrank_gain"] < 0.25 * min(errs["gain"], errs["additive"]), errs


def _numpy_lowrank(style, X):
    """The C editor's LOWRANK formula (editor.c, weight_space_prior) in numpy, the latent curve from the GP's
    own predict: w' = clip(w + [w o] A u(w[inputs]))."""
    u = style.weight_gp.predict(X[:, style.weight_inputs])[0]
    edit = u @ style.weight_loadings.T
    return np.clip(X + (X * edit if style.weight_model == "lowrank_gain" else edit), 0, 1)


@pytest.mark.parametrize("model", ["lowrank_gain", "lowrank_additive"])
def test_the_editor_applies_the_low_rank_formula_and_the_file_keeps_it(gain_session, model, tmp_path):
    rig, W, Wt, keys, session = gain_session
    frames = np.array(sorted(session.edits))
    after = np.stack([session.edits[f] for f in frames])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ws.learn(session.style, session.sequence, frames, after, "weights", model=model)
        r = session.apply(space="weights")
    style = session.style
    assert style.weight_model == model and style.weight_loadings.shape == (rig.n_shapes, ws.LOWRANK_RANK)
    assert np.all(np.diff(style.weight_inputs) > 0) and style.weight_gp.kernel == ws.LOWRANK_KERNEL
    np.testing.assert_allclose(r.weights, _numpy_lowrank(style, W), rtol=0, atol=1e-12)
    # saved (WSPC v2) and loaded: the same inputs, loadings, GP and weights, bit for bit
    style.save(tmp_path / "s.cgp")
    back = cgp.StyleModel.load(tmp_path / "s.cgp")
    assert back.weight_model == model and back.weight_gp.kernel == ws.LOWRANK_KERNEL
    np.testing.assert_array_equal(back.weight_inputs, style.weight_inputs)
    np.testing.assert_array_equal(back.weight_loadings, style.weight_loadings)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for space in ("weights", "both"):
            np.testing.assert_array_equal(back.apply(session.sequence, space=space, key_frames=True).weights,
                                          session.apply(space=space).weights)
    # an engine's frame calls: the editor's weights path frame by frame equals the sequence in "weights"
    ed = cgp.Editor(back, target_neutral=rig.neutral[rig.marker_vertices])
    ed.set_rig(rig)
    ed.set_weight_space("weights")
    one = np.stack([ed.edit_frame_weights(f, W[f])[0] for f in (3, 77, 150)])
    np.testing.assert_array_equal(one, r.weights[[3, 77, 150]])


def test_a_damaged_low_rank_section_is_refused(gain_session):
    """WSPC v2 (the low-rank fields between the floor and the GP): every truncation, each field out of range,
    NaN loadings, a rank that is not the GP's and a version that does not match the model: refused, naming the
    section; the untouched file loads."""
    from test_style_hostile import assemble, pieces
    rig, W, Wt, keys, session = gain_session
    frames = np.array(sorted(session.edits))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ws.learn(session.style, session.sequence, frames, np.stack([session.edits[f] for f in frames]), "weights",
                 model="lowrank_gain")
    data = session.style.to_bytes()
    header, secs = pieces(data)
    i = [t for t, _, _ in secs].index(b"WSPC")
    tag, ver, payload = secs[i]
    assert ver == 2
    K, rank, n_in = struct.unpack_from("<QII", payload, 24)
    assert (K, rank) == (rig.n_shapes, 1) and n_in == len(session.style.weight_inputs)
    loads_at = 40 + 4 * n_in

    def with_payload(p, version=2):
        return assemble(header, secs[:i] + [(tag, version, bytes(p))] + secs[i + 1:])

    cgp.StyleModel.from_bytes(with_payload(payload))
    for cut in range(0, loads_at + 8 * K + 16):
        with pytest.raises(cgp.errors.FileFormatError, match="WSPC"):
            cgp.StyleModel.from_bytes(with_payload(payload[:cut]))
    bad = []
    for fmt, at, value in (("<Q", 24, 0), ("<Q", 24, 1 << 60), ("<Q", 24, K + 1), ("<I", 32, 0), ("<I", 32, 2),
                           ("<I", 32, 5), ("<I", 36, 0), ("<I", 36, 17), ("<I", 40, K), ("<d", loads_at, np.nan),
                           ("<d", loads_at + 8, np.inf)):
        p = bytearray(payload)
        struct.pack_into(fmt, p, at, value)
        bad.append(with_payload(p))
    if n_in == 1:  # a second input equal to the first: not strictly increasing
        p = bytearray(payload[:36]) + struct.pack("<I", 2) + payload[40:44] + payload[40:]
        bad.append(with_payload(p))
    bad.append(with_payload(payload, version=1))  # a v1 section holds no low-rank model
    p = bytearray(payload)
    struct.pack_into("<I", p, 12, ws.MODEL_CODES["gain"])  # v2 with a per-shape model
    bad.append(with_payload(p))
    for b in bad:
        with pytest.raises(cgp.errors.FileFormatError, match="WSPC"):
            cgp.StyleModel.from_bytes(b)


@pytest.mark.parametrize("bad", ["nope", 3, ["gain"], {"gain": 1}, b"gain"])
def test_learn_refuses_a_bad_model_naming_it(gain_session, bad):
    """model= of cgp.weight_space.learn: anything but None or a model's name is an InvalidArgumentError naming
    `model` (a list was a bare TypeError 'unhashable type', from the dict lookup)."""
    rig, W, Wt, keys, session = gain_session
    frames = np.array(sorted(session.edits))
    with pytest.raises(InvalidArgumentError, match="model must be None or one of"):
        ws.learn(session.style, session.sequence, frames, np.stack([session.edits[f] for f in frames]), "weights",
                 model=bad)


@pytest.mark.parametrize("model", ["lowrank_gain", "lowrank_additive"])
def test_an_overflowing_low_rank_edit_is_never_nan(gain_session, model):
    """Finite but huge loadings (cgp_style_create takes any finite ones; a file's are only checked finite):
    the edit A u overflows to +-Inf, and w + w (A u) at a weight of 0 (or +Inf - Inf over a rank) was NaN,
    which the clip let through and the editor returned as OK. A weight at 0 stays there (the model's
    definition); the rest are clipped into the bounds."""
    rig, W, Wt, keys, session = gain_session
    style = session.style
    cols = [0]
    X = W[keys][:, cols]
    gp = cgp.GaussianProcess(mean="zero", kernel="matern52").fit(X, np.full((len(X), 1), 5.0))
    A = np.where(np.arange(rig.n_shapes) % 2 == 0, 1e308, -1e308)[:, None]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        style._set_weight_space(gp, "weights", list(rig.names), {}, model=model, inputs=cols, loadings=A)
    ed = cgp.Editor(style, target_neutral=rig.neutral[rig.marker_vertices])
    ed.set_rig(rig)
    ed.set_weight_space("weights")
    for f in keys[:5]:
        x = W[f].copy()
        x[1::3] = 0.0
        w = ed.edit_frame_weights(int(f), x)[0]
        assert np.isfinite(w).all() and (w >= 0).all() and (w <= 1).all()
        if model == "lowrank_gain":
            assert (w[x == 0] == 0).all()
    # rank 2, the two terms +Inf and -Inf: refused, naming the overflow
    gp2 = cgp.GaussianProcess(mean="zero", kernel="matern52").fit(X, np.tile([5.0, -5.0], (len(X), 1)))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        style._set_weight_space(gp2, "weights", list(rig.names), {}, model=model, inputs=cols,
                                loadings=np.full((rig.n_shapes, 2), 1e308))
    ed = cgp.Editor(style, target_neutral=rig.neutral[rig.marker_vertices])
    ed.set_rig(rig)
    ed.set_weight_space("weights")
    with pytest.raises(NonFiniteError, match="overflows"):
        ed.edit_frame_weights(int(keys[0]), W[keys[0]] + 0.01)


def test_the_low_rank_models_do_not_depend_on_the_length_unit(gain_session):
    """The rig in m and in km (markers x 1e-3, x 1e3): the key frames' edited weights differ by the inverse
    rig's rounding (~1e-14), and the low-rank models (factors, inputs, nested leave-one-out) must not. A shape
    pinned by nothing but that rounding took the largest loading, so U and A flipped sign with the unit."""
    rig = gain_session[0]
    W = cgp.sample.performance(seed=0, frames=120).weights
    Wt = _exaggerate_open(W, list(rig.names))
    keys = [3, 10, 20, 33, 41, 55, 60, 72, 80, 95, 101, 115]  # mouthFrown_R: 0 where the jaw opens
    K = rig.n_shapes
    lo, hi = np.zeros(K), np.ones(K)
    fits = []
    for s in (1.0, 1e-3, 1e3):
        r = cgp.Rig(rig.neutral * s, rig.faces, rig.names, rig.deltas * s, marker_vertices=rig.marker_vertices,
                    layout=rig.layout)
        Wk = r.solve_weights(r.markers(Wt[keys]))
        U, A, det = _cgp.weight_factor(W[keys], Wk, lo, hi, GAIN, 1)
        m = ws.lowrank_fit(W[keys], Wk, lo, hi, "lowrank_gain")
        fits.append((U, A, det, list(m.inputs), ws._lowrank_loo(W[keys], Wk, lo, hi, "lowrank_gain")))
    for U, A, det, inputs, loo in fits[1:]:
        assert (det == fits[0][2]).all() and inputs == fits[0][3]
        np.testing.assert_allclose(A, fits[0][1], atol=1e-9)
        np.testing.assert_allclose(U, fits[0][0], atol=1e-9)
        np.testing.assert_allclose(loo, fits[0][4], atol=1e-7)
