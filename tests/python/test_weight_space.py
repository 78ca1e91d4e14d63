"""Rig sequences: edited weights in marker space, weight space, both, or by leave-one-out (cgp.weight_space);
the editor's weights path with smoothness and sparsity; bad weight-track input (issue 15)."""
import warnings

import numpy as np
import pytest

import cgp
from cgp import formats as fm
from cgp.errors import InvalidArgumentError, NonFiniteError
from test_formats_weights import live_link_take


def _kernel(A, B, ls, mag):
    d = (A[:, None, :] - B[None, :, :]) / ls
    return mag * np.exp(-0.5 * np.sum(d * d, axis=-1))


def _matern52(A, B, ls, mag):
    a = np.sqrt(5.0) * np.sqrt(np.sum(((A[:, None, :] - B[None, :, :]) / ls) ** 2, axis=-1))
    return mag * (1 + a + a * a / 3) * np.exp(-a)


def _numpy_lowrank(style, S, Wk, X):
    """The low-rank model's edited weights at X (before clipping) in numpy: the latent curve's training targets
    from the C factorisation of the key frames (S, Wk), Eq. 3's mean with the Matern 5/2 kernel at the fitted
    hyper-parameters, the loadings and the model's formula (cgp.h, CGP_WEIGHT_MODEL_LOWRANK_*)."""
    from cgp import _cgp
    model = style.weight_model
    U, A, det = _cgp.weight_factor(S, Wk, np.zeros(S.shape[1]), np.ones(S.shape[1]),
                                   cgp.weight_space.MODEL_CODES[model], cgp.weight_space.LOWRANK_RANK)
    np.testing.assert_array_equal(A, style.weight_loadings)
    gp, cols = style.weight_gp, style.weight_inputs
    Xt = S[det][:, cols]
    np.testing.assert_array_equal(gp.X_train, Xt)
    ls, mag = gp.lengthscale, gp.magnitude
    Ky = _matern52(Xt, Xt, ls, mag) + (gp.noise + gp.jitter) * np.eye(len(Xt))
    u = _matern52(X[:, cols], Xt, ls, mag) @ np.linalg.solve(Ky, U[det])
    edit = u @ A.T
    return X + (X * edit if model == "lowrank_gain" else edit)


def _loo_prediction(model, S, Wk, K):
    """Each key frame's edited weights predicted without it (clipped): the per-shape models in numpy at the
    fit's hyper-parameters; a low-rank one learnt anew without the key (its leave-one-out is nested)."""
    out = []
    for i in range(len(S)):
        keep = np.arange(len(S)) != i
        if model in cgp.weight_space.LOWRANK_MODELS:
            m = cgp.weight_space.lowrank_fit(S[keep], Wk[keep], np.zeros(K), np.ones(K), model)
            out.append(S[i] if m is None else m.predict(S[i][None])[0])
        else:
            ard = cgp.weight_space._fit_models(S, Wk, models=[])[model][0]
            out.append(_numpy_weight_gp(model, ard, S, Wk)(S[i][None], np.flatnonzero(keep))[0])
    return np.clip(np.stack(out), 0, 1)


def _numpy_weight_gp(model, ard, S, Wk):
    """Eq. 3's mean in numpy for the weight-space GP of `model` (cgp.weight_space): predict(X, train rows) ->
    edited weights before clipping, with the C fit's hyper-parameters."""
    floor = cgp.weight_space.GAIN_FLOOR
    if model == "additive":
        T, mean = Wk, "identity"
    else:
        T, mean = (Wk - S) / np.maximum(np.abs(S), floor), "zero"
    gp = cgp.GaussianProcess(mean=mean, ard=ard).fit(S, T)
    th, d = gp.theta, S.shape[1]
    ls, mag = (th[:d], th[d]) if ard else (th[0], th[1])

    def predict(X, rows=slice(None)):
        Sr, Tr = S[rows], T[rows]
        Ky = _kernel(Sr, Sr, ls, mag) + (gp.noise + gp.jitter) * np.eye(len(Sr))
        if model == "additive":
            return X + _kernel(X, Sr, ls, mag) @ np.linalg.solve(Ky, Tr - Sr)
        return X + np.maximum(np.abs(X), floor) * (_kernel(X, Sr, ls, mag) @ np.linalg.solve(Ky, Tr))
    return predict


@pytest.fixture(scope="module")
def rig_session():
    rig = cgp.sample.face(seed=0).rig
    W = cgp.sample.performance(seed=0, frames=200).weights
    seq = rig.sequence(W, 30.0)
    session = cgp.EditSession(seq)
    # an edit made in weight space (the truth): brows up while the jaw opens, a context-dependent style
    names = list(rig.names)
    jaw = W[:, names.index("jawOpen")]
    Wt = W.copy()
    for n in ("browInnerUp", "browOuterUp_L", "browOuterUp_R"):
        Wt[:, names.index(n)] += 0.8 * jaw
    Wt = np.clip(Wt, 0, 1)
    keys = np.linspace(5, 195, 12).astype(int)
    for f in keys:
        session.edit(int(f), rig.markers(Wt[f]))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        session.learn()
        results = {s: session.apply(space=s) for s in ("markers", "weights", "both", "auto")}
    return rig, W, Wt, keys, session, results


def test_markers_space_is_the_inverse_rig_of_the_edit(rig_session):
    rig, W, Wt, keys, session, results = rig_session
    r = results["markers"]
    # the C editor's weights path: the rig's sequence solve of the edited markers (warm starts in chunks), bit
    # for bit; a cold solve per frame reaches the same KKT points (within the solver's KKT tolerance)
    np.testing.assert_array_equal(r.weights, rig.solve_weights(r.markers))
    inv = rig._inverse()
    np.testing.assert_allclose(r.weights, np.stack([inv.solve_frame(m, None, None, 0.0)[0] for m in r.markers]),
                               rtol=0, atol=1e-8)  # near-degenerate bounds: the KKT tolerance
    assert r.report["weight_space"]["space"] == "markers"
    for s in ("weights", "both", "auto"):  # the markers are the marker-space edit whatever the space
        np.testing.assert_array_equal(results[s].markers, r.markers)


def test_weights_space_is_the_gp_formula(rig_session):
    """result.weights of space="weights" against Eq. 3 written in numpy with the fitted hyper-parameters."""
    rig, W, Wt, keys, session, results = rig_session
    r = results["weights"]
    info = r.report["weight_space"]
    assert info["space"] == "weights"
    Wk = rig.solve_weights(np.stack([session._edits[int(f)] for f in keys]))
    np.testing.assert_allclose(Wk, Wt[keys], atol=1e-8)  # the rig's own edit: the key weights are exact
    if info["weight_model"] in cgp.weight_space.LOWRANK_MODELS:  # brows += 0.8 jaw: one shared curve
        np.testing.assert_allclose(r.weights, np.clip(_numpy_lowrank(session.style, W[keys], Wk, W), 0, 1),
                                   rtol=0, atol=1e-9)
    else:
        predict = _numpy_weight_gp(info["weight_model"], info["weight_gp_ard"], W[keys], Wk)
        np.testing.assert_allclose(r.weights, np.clip(predict(W), 0, 1), atol=1e-7)
    # rig_residual: the markers these weights leave against the marker-space edit
    res = np.sqrt(np.sum((rig.markers(r.weights) - r.markers) ** 2, axis=2).mean(axis=1))
    # (computed directly as |b - D^T w| in C: equal to rounding, ~1e-16 of the markers' scale, near 0 too)
    np.testing.assert_allclose(r.report["rig_residual"], res, rtol=1e-9, atol=1e-13 * np.abs(r.markers).max())


def test_both_space_is_the_kkt_point_toward_the_prior(rig_session):
    rig, W, Wt, keys, session, results = rig_session
    r, prior = results["both"], results["weights"].weights
    inv = rig._inverse()
    mu, s = session.style.weight_prior, inv.scale
    M = len(rig.marker_vertices)
    D = rig.markers(np.eye(rig.n_shapes)).reshape(rig.n_shapes, -1) - rig.neutral[rig.marker_vertices].reshape(1, -1)
    b = r.markers.reshape(len(W), -1) - rig.neutral[rig.marker_vertices].reshape(1, -1)
    w = r.weights
    g = (w @ D - b) @ D.T + mu * s * (w - prior)
    tol = 1e-8 * s
    inside = (w > 0) & (w < 1)
    assert np.all(np.abs(g[inside]) < tol)
    assert np.all(g[w == 0] > -tol) and np.all(g[w == 1] < tol)
    assert M == r.markers.shape[1]


def test_auto_takes_the_lowest_leave_one_out_error(rig_session):
    rig, W, Wt, keys, session, results = rig_session
    info = results["auto"].report["weight_space"]
    loo = info["loo_error"]
    assert info["space"] == min(("markers", "weights", "both"), key=lambda k: loo[k])
    np.testing.assert_array_equal(results["auto"].weights, results[info["space"]].weights)
    models = [m for m in cgp.weight_space.MODEL_CODES if f"weights_{m}" in loo]
    assert {"additive", "gain"} <= set(models)
    assert loo["weights"] == min(loo[f"weights_{m}"] for m in models)
    assert loo["both"] == min(loo[f"both_{m}"] for m in models)
    # the weights-space leave-one-out of each model: the per-shape ones against numpy refits without each key
    # (same hyper-parameters), the low-rank ones against the model learnt anew without each key (nested)
    Wk = rig.solve_weights(rig.markers(Wt[keys]))
    for model in models:
        err = _loo_prediction(model, W[keys], Wk, rig.n_shapes) - Wk
        assert loo[f"weights_{model}"] == pytest.approx(float(np.sqrt(np.mean(np.square(err)))), rel=1e-5,
                                                        abs=1e-12), model
    # the held-out truth agrees with the choice here: it is at least as good as the marker space
    held = np.setdiff1d(np.arange(len(W)), keys)
    e = {s: np.sqrt(np.mean((results[s].weights[held] - Wt[held]) ** 2)) for s in ("markers", "weights", "both")}
    assert e[info["space"]] <= e["markers"]


def test_both_prior_weight_is_chosen_by_leave_one_out(rig_session, tmp_path):
    """mu of the "both" space: the PRIOR_WEIGHTS entry with the lowest leave-one-out error of the key frames'
    weights (recomputed here from the style GP's residuals and the inverse rig), saved in the style and used by
    the C weights path (the KKT test above checks the solve at style.weight_prior)."""
    rig, W, Wt, keys, session, results = rig_session
    info, style = results["auto"].report["weight_space"], session.style
    loo, model = info["loo_error"], info["weight_model"]
    by_mu = {float(k): v for k, v in loo[f"both_{model}_by_prior"].items()}
    assert list(by_mu) == list(cgp.weight_space.PRIOR_WEIGHTS)
    assert style.weight_prior == info["weight_prior"] == loo["prior_weight"][model] == min(by_mu, key=by_mu.get)
    assert loo[f"both_{model}"] == by_mu[style.weight_prior]
    # one mu recomputed independently: the LOO markers decoded from the style GP's residuals, solved toward
    # the weight GP's clipped LOO prediction
    frames = np.array(sorted(session.edits))
    edited = np.stack([session.edits[int(f)] for f in frames])
    _, J = style.region_model.decode_affine()
    loo_markers = edited - (style.gp.loo_residuals() @ np.asarray(J).T).reshape(edited.shape)
    Wk = rig.solve_weights(edited)
    loo_w = _loo_prediction(model, W[frames], Wk, rig.n_shapes)
    mu = cgp.weight_space.PRIOR_WEIGHTS[-1]
    Wb = rig._inverse().solve_toward(loo_markers, loo_w, mu, 0.0)[0]
    assert by_mu[mu] == pytest.approx(float(np.sqrt(np.mean((Wb - Wk) ** 2))), rel=1e-4, abs=1e-10)
    # saved and loaded with the style (WSPC's prior field), and the loaded style's "both" weights identical
    style.save(tmp_path / "s.cgp")
    back = cgp.StyleModel.load(tmp_path / "s.cgp")
    assert back.weight_prior == style.weight_prior
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        again = back.apply(session.sequence, space="both", key_frames=True)
    np.testing.assert_array_equal(again.weights, results["both"].weights)


def test_space_refused_and_ignored_without_a_rig(rig_session):
    rig, W, Wt, keys, session, results = rig_session
    with pytest.raises(InvalidArgumentError, match="space"):
        session.apply(space="mesh")
    plain = cgp.EditSession(cgp.Sequence(session.sequence.markers, session.sequence.layout, 30.0))
    plain.edit(10, session._edits[int(keys[0])])
    assert plain.apply(space="weights").weights is None


def test_editor_smooth_and_sparsity():
    rig = cgp.sample.face(seed=0).rig
    W = cgp.sample.performance(seed=0, frames=150).weights
    seq = rig.sequence(W, 30.0)
    session = cgp.EditSession(seq)
    for f in (20, 75, 130):
        session.drag(f, {"mouth_corner_L": (0, -2, 0), "mouth_corner_R": (0, -2, 0)}, follow="region")
    style = session.learn()
    ed = cgp.Editor(style, target_neutral=rig.neutral[rig.marker_vertices])
    ed.set_rig(rig, smooth=0.5)
    Wout, markers, _, _, _ = ed.edit_weights(W)
    m_ref, _, _, _ = ed.edit_sequence(rig.markers(W))
    np.testing.assert_allclose(markers, m_ref, atol=1e-12)  # the C forward rig vs numpy's, to rounding
    np.testing.assert_array_equal(Wout, rig.solve_weights(markers, smooth=0.5))  # the same C solve, bit for bit
    m_ref = markers
    assert np.array_equal(ed.edit_weights(W, threads=1)[0], ed.edit_weights(W, threads=3)[0])
    rough = lambda X: float(np.sum(np.diff(X, 2, axis=0) ** 2))  # noqa: E731
    assert rough(Wout) < rough(rig.solve_weights(m_ref))
    # per frame: warm from and pulled toward the previous output (the engine's loop)
    inv = rig._inverse()
    prev = None
    for f in range(40):
        w, m, conf, rep = ed.edit_frame_weights(f, W[f], prev)
        np.testing.assert_allclose(m, m_ref[f], atol=1e-12)
        ref = inv.solve_frame(m, prev, prev, 0.5 if prev is not None else 0.0)[0]
        np.testing.assert_allclose(w, ref, atol=1e-9)
        prev = w
    ed.set_rig(rig, sparsity=0.05)
    w_sparse = ed.edit_frame_weights(5, W[5])[0]
    np.testing.assert_allclose(w_sparse, rig.solve_weights(m_ref[5], sparsity=0.05), atol=1e-9)
    assert np.count_nonzero(w_sparse) < np.count_nonzero(rig.solve_weights(m_ref[5]))
    for bad, error in ((dict(smooth=-1.0), InvalidArgumentError), (dict(sparsity=float("nan")), NonFiniteError),
                       (dict(smooth=True), TypeError)):  # cgp._arrays.number: the types C raises
        with pytest.raises(error, match="^" + next(iter(bad))):
            ed.set_rig(rig, **bad)
    with pytest.raises(ValueError):
        ed.edit_frame_weights(0, W[0], np.full(rig.n_shapes, np.nan))


def _take_with(tmp_path, name, header_extra=(), row_extra=(), over=None):
    src = tmp_path / "take.csv"
    live_link_take(src, np.random.default_rng(5), F=40)
    lines = src.read_text().splitlines()
    head = lines[0].split(",")
    out = [",".join(head + list(header_extra))]
    for i, line in enumerate(lines[1:]):
        cells = line.split(",") + list(row_extra)
        cells[1] = str(len(head) - 2 + len(header_extra))  # BlendShapeCount: the columns after it, as the app
        if over and i == over[0]:
            cells[head.index(over[1])] = over[2]
        out.append(",".join(cells))
    p = tmp_path / name
    p.write_text("\n".join(out) + "\n")
    return p


def test_load_sequence_reports_unmatched_channels_once(tmp_path):
    rig = cgp.sample.face(seed=0).rig
    p = _take_with(tmp_path, "odd.csv", ("FooShape", "BarShape"), ("0.5", "0.25"))
    with warnings.catch_warnings(record=True) as got:
        warnings.simplefilter("always")
        seq = cgp.load_sequence(p, rig=rig)
    hits = [w for w in got if issubclass(w.category, fm.blendshapes.UnmatchedChannelsWarning)]
    assert len(hits) == 1
    msg = str(hits[0].message)
    assert "odd.csv" in msg and "FooShape" in msg and "BarShape" in msg and "HeadYaw" not in msg
    assert seq.weights.shape == (40, rig.n_shapes)
    with warnings.catch_warnings(record=True) as got:  # a clean take: no warning (pose columns are not shapes)
        warnings.simplefilter("always")
        cgp.load_sequence(tmp_path / "take.csv", rig=rig)
    assert not [w for w in got if issubclass(w.category, fm.blendshapes.UnmatchedChannelsWarning)]
    with pytest.raises(InvalidArgumentError, match="matches no rig shape"):  # strict refuses instead
        cgp.load_sequence(p, rig=rig, strict=True)


def test_weights_outside_bounds_kept_unless_clip(tmp_path):
    rig = cgp.sample.face(seed=0).rig
    p = _take_with(tmp_path, "over.csv", over=(3, "JawOpen", "1.30000000"))
    k = rig.names.index("jawOpen")
    assert cgp.load_sequence(p, rig=rig).weights[3, k] == pytest.approx(1.3)
    assert cgp.load_sequence(p, rig=rig, clip=True).weights[3, k] == pytest.approx(1.0)


def test_malformed_timecode_and_layout_mismatch(tmp_path):
    rig = cgp.sample.face(seed=0).rig
    p = _take_with(tmp_path, "bad_tc.csv", over=(4, "Timecode", "12:xx:00:01.000"))
    with pytest.raises(cgp.errors.FileFormatError) as e:
        cgp.load_sequence(p, rig=rig)
    msg = str(e.value)
    assert "bad_tc.csv" in msg and "Timecode" in msg and "\n" not in msg
    # a style whose layout is not the rig's
    seq = cgp.load_sequence(tmp_path / "take.csv", rig=rig)
    small = cgp.Rig(rig.neutral, rig.faces, rig.names, rig.deltas, marker_vertices=rig.marker_vertices[:40],
                    layout=cgp.MarkerLayout(list(rig.layout.names[:40])))
    session = cgp.EditSession(seq)
    session.drag(10, {"brow_inner_L": (0, 2, 0)}, follow="region")
    style = session.learn()
    ed = cgp.Editor(style, target_neutral=rig.neutral[rig.marker_vertices])
    with pytest.raises(InvalidArgumentError, match="layout"):
        ed.set_rig(small)
    with pytest.raises(InvalidArgumentError):
        style.apply(small.sequence(seq.weights, seq.fps))


def test_solve_toward_binding_refuses_bad_priors():
    rig = cgp.sample.face(seed=0).rig
    W = cgp.sample.performance(seed=0, frames=10).weights
    inv = rig._inverse()
    m = rig.markers(W)
    for bad in (W[:5], W[:, :3], np.where(np.arange(W.size).reshape(W.shape) == 7, np.nan, W)):
        with pytest.raises(ValueError):
            inv.solve_toward(m, bad, 1.0)
    with pytest.raises(ValueError):
        inv.solve_toward(m, W, -1.0)
    # a huge pull lands on the (in-bound) prior; none is the plain solve
    np.testing.assert_allclose(inv.solve_toward(m, np.clip(W, 0, 1) * 0.5, 1e9)[0], np.clip(W, 0, 1) * 0.5, atol=1e-6)
    np.testing.assert_allclose(inv.solve_toward(m, W * 0, 0.0)[0], rig.solve_weights(m), atol=1e-9)
