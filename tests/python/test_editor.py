"""The C editor (cgp_editor, cgp.Editor) against the Python reference of the same algorithm: cgp.retarget for
the face-to-face map, RegionModel.encode / GaussianProcess.predict / solve_features_sequence / decode_affine
for the rest, written out here in numpy."""
import numpy as np
import pytest

import cgp
from cgp import sample
from cgp.retarget import Retarget

F = 60


@pytest.fixture(scope="module")
def learnt():
    seq = sample.sequence(0, frames=F)
    s = cgp.EditSession(seq)
    wave = 0.6 * np.sin(np.arange(seq.n_markers) * 0.7)[:, None] * np.array([0.3, 1.0, 0.2])
    for f in range(0, F, 10):
        s.edit(f, seq.markers[f] + wave * (1 + 0.02 * f))
    style = s.learn(max_iter=60)
    return seq, s, style


@pytest.fixture(scope="module")
def other_face():
    return sample.sequence(1, frames=F)


def novelty_reference(style):
    """The guard's novelty data in numpy (cgp_style_opts.source_features in cgp.h): kept source rows, scales and
    the radius (nearest kept frame at least one second away); reference_apply adds the fallback."""
    Xs = style.source_features
    stride = -(-len(Xs) // 512)
    F = Xs[::stride]
    sd = F.std(axis=0)
    s = np.maximum(sd, 0.01 * np.sqrt(np.mean(sd ** 2)))
    D = np.sqrt((((F[:, None, :] - F[None, :, :]) / s) ** 2).mean(-1))
    gap = int(np.ceil(style.fps / stride))
    gap = (len(F) - 1 if len(F) > 1 else 1) if gap >= len(F) else gap  # shorter than a second: farthest apart
    idx = np.arange(len(F))
    D[np.abs(idx[:, None] - idx[None, :]) < gap] = np.inf
    R = max(float(D.min(axis=1).max()), 1e-6)
    return F, s, R


def training_edits(session, style):
    """The editing pairs' T - S in the style's features."""
    frames = sorted(session.edits)
    T = style.region_model.encode(np.stack([session.edits[f] for f in frames]))
    return T - style.region_model.encode(session.sequence.markers[frames])


def reference_apply(style, sequence, constraints, guard, retarget, edits=None):
    """The Python algorithm StyleModel used before it called C (cgp.retarget + numpy), with the novelty
    guard (edits: the training edits T - S, for the fallback)."""
    source = sequence.markers if retarget is None else retarget.to_source(sequence.markers)
    X = style.region_model.encode(source)
    U, V = style.gp.predict(X)
    conf = np.clip(1.0 - V / style.gp.magnitude, 0.0, 1.0)
    if guard:
        F, sc, R = novelty_reference(style)
        dist = np.sqrt((((X[:, None, :] - F[None, :, :]) / sc) ** 2).mean(-1)).min(axis=1)
        over = np.maximum(dist - R, 0.0)
        cn = np.exp(-over ** 2 / (2 * R ** 2))
        mean = edits.mean(axis=0)
        b = mean if mean @ mean >= 0.9 * np.mean(np.sum(edits ** 2, axis=1)) else np.zeros_like(mean)
        g = guard_factor(np.minimum(conf, cn))[:, None]
        U = X + b + g * (U - X - b)
    Y = cgp.solve_features_sequence(style.region_model, X, U, V, constraints)[0] if constraints else U
    _, J = style.region_model.decode_affine()
    delta = ((Y - X) @ J.T).reshape(sequence.n_frames, sequence.n_markers, 3)
    if retarget is not None:
        delta = retarget.edit_to_target(delta)
    return sequence.markers + delta, conf


def three_constraints(seq):
    lay = seq.layout
    return [cgp.KeepSpeech(), cgp.MarkerDistance(lay.names[10], lay.names[20], scale=1.0),
            cgp.MarkerPosition(5, seq.markers[0, 5] + [0.0, 0.5, 0.0], frames=(0, 20))]


def similarity_fit_ref(source, target):
    """Umeyama's (R, s, t) in numpy: the reference for cgp_similarity_fit (cgp.retarget.similarity_fit wraps C)."""
    mu_s, mu_t = source.mean(0), target.mean(0)
    a, b = source - mu_s, target - mu_t
    var_s = (a * a).sum() / len(a)
    U, S, Vt = np.linalg.svd(b.T @ a / len(a))
    D = np.eye(3)
    if np.linalg.det(U) * np.linalg.det(Vt) < 0:
        D[2, 2] = -1.0
    R = U @ D @ Vt
    s = float(np.trace(np.diag(S) @ D) / var_s)
    return R, s, mu_t - s * R @ mu_s


def test_similarity_fit_matches_python(rng):
    src = rng.normal(size=(30, 3))
    dst = 1.7 * src @ np.linalg.qr(rng.normal(size=(3, 3)))[0].T + [1, 2, 3] + 0.01 * rng.normal(size=(30, 3))
    R, s, t = cgp.editor.similarity_fit(src, dst)
    R0, s0, t0 = similarity_fit_ref(src, dst)
    np.testing.assert_allclose(R, R0, atol=1e-12)
    assert s == pytest.approx(s0, abs=1e-12)
    np.testing.assert_allclose(t, t0, atol=1e-12)
    R1, s1, t1 = cgp.retarget.similarity_fit(src, dst)  # the public name wraps the same C fit
    assert np.array_equal(R1, R) and s1 == s and np.array_equal(t1, t)
    with pytest.raises(cgp.errors.InvalidArgumentError, match="N >= 3"):
        cgp.retarget.similarity_fit(src[:2], dst[:2])
    with pytest.raises(cgp.errors.InvalidArgumentError, match="coincide"):
        cgp.editor.similarity_fit(np.ones((5, 3)), dst[:5])


def test_retarget_matches_python(learnt, other_face):
    seq, _, style = learnt
    tgt = other_face.markers[other_face.neutral]
    ref = Retarget.between(style.source_neutral, tgt, style.region_model.marker_regions)
    R0, s0, _ = similarity_fit_ref(tgt, style.source_neutral)  # the reference's fit against numpy's
    np.testing.assert_allclose(ref.rotation, R0, atol=1e-10)
    assert ref.scale == pytest.approx(s0, abs=1e-10)
    R, s, k = cgp.Editor(style, target_neutral=tgt).retarget
    np.testing.assert_allclose(R, ref.rotation, atol=1e-10)
    assert s == pytest.approx(ref.scale, abs=1e-10)
    np.testing.assert_allclose(k, ref.marker_scale, atol=1e-10)
    assert not np.allclose(k, 1.0)  # a real second face: the test exercises the per-region scales
    R, s, k = cgp.Editor(style).retarget
    np.testing.assert_array_equal(R, np.eye(3))
    assert s == 1.0 and np.all(k == 1.0)


@pytest.mark.parametrize("guard", [False, True])
@pytest.mark.parametrize("n_constraints", [0, 3])
def test_session_apply_matches_reference(learnt, guard, n_constraints):
    seq, s, style = learnt
    cons = three_constraints(seq)[:n_constraints]
    out = style._apply_features(seq, cons, guard=guard, threads=None, retarget=None, mesh_fn=lambda m: None)
    ref, conf = reference_apply(style, seq, cons, guard, None, training_edits(s, style))
    # With the nonlinear MarkerDistance the iterative solves (C and numpy) stop once the constraints are met
    # within tolerance, so rounding differences (e.g. the learnt style's, when another test limited BLAS to
    # one thread: seen 3.4e-8) move where they stop: as in test_transfer_matches_reference.
    np.testing.assert_allclose(out.markers, ref, rtol=0, atol=1e-10 if n_constraints == 0 else 1e-6)
    np.testing.assert_allclose(out.confidence, conf, rtol=0, atol=1e-12)
    assert np.abs(out.markers - seq.markers).max() > 0.05  # the style really edits
    if n_constraints:
        assert len(out.report["frames"]) == F and out.report["frames"][0].constraints == tuple(cons)


@pytest.mark.parametrize("n_constraints", [0, 3])
def test_transfer_matches_reference(learnt, other_face, n_constraints):
    _, s, style = learnt
    cons = three_constraints(other_face)[:n_constraints]
    out = style.apply(other_face, cons)
    ref_rt = Retarget.between(style.source_neutral, other_face.markers[other_face.neutral],
                              style.region_model.marker_regions)
    ref, conf = reference_apply(style, other_face, cons, True, ref_rt, training_edits(s, style))
    # Without constraints (and with the session's identity retarget) C and numpy agree to rounding. With a
    # nonlinear constraint (MarkerDistance) the iterative solve stops once the constraints are met within
    # their tolerance, so the ~1e-14 differences of the retargeted input can move where it stops by ~1e-7.
    np.testing.assert_allclose(out.markers, ref, rtol=0, atol=1e-10 if n_constraints == 0 else 1e-5)
    np.testing.assert_allclose(out.confidence, conf, rtol=0, atol=1e-10)
    assert out.mesh.shape == (F, other_face.rest_vertices.shape[0], 3)


def test_threads_frames_and_mesh_bit_identical(learnt):
    seq, _, style = learnt
    mv = seq.marker_vertices
    ed = cgp.Editor(style, mesh=(seq.rest_vertices, seq.faces), marker_vertices=mv, guard=False, threads=2)
    ed.set_constraints(three_constraints(seq))
    m1, v1, c1, r1 = ed.edit_sequence(seq.markers, mesh=True, threads=1)
    m2, v2, c2, r2 = ed.edit_sequence(seq.markers, mesh=True, threads=2)
    np.testing.assert_array_equal(m1, m2)
    np.testing.assert_array_equal(v1, v2)
    np.testing.assert_array_equal(c1, c2)
    for f in (0, 7, 33):
        mf, vf, cf = ed.edit_frame(f, seq.markers[f], mesh=True)
        np.testing.assert_array_equal(mf, m1[f])
        np.testing.assert_array_equal(vf, v1[f])
        assert cf == c1[f]
    # The mesh is the thin-shell deformation with the handles at the edited markers (the Python deformer).
    d = cgp.ThinShellDeformer(seq.rest_vertices, seq.faces, mv)
    np.testing.assert_allclose(v1, d.deform_sequence(m1), rtol=0, atol=1e-9)
    np.testing.assert_allclose(v1[:, mv], m1, rtol=0, atol=1e-12)
    # first_frame shifts the frame index the constraints see (MarkerPosition acts on frames 0..19 only)
    m3, _, _, _ = ed.edit_sequence(seq.markers[20:30], first_frame=20)
    np.testing.assert_array_equal(m3, m1[20:30])
    m4, _, _, _ = ed.edit_sequence(seq.markers[20:30], first_frame=0)
    assert not np.array_equal(m4, m1[20:30])


def test_float32_vertices(learnt):
    seq, _, style = learnt
    kw = dict(mesh=(seq.rest_vertices, seq.faces), marker_vertices=seq.marker_vertices)
    m64, v64, _, _ = cgp.Editor(style, **kw).edit_sequence(seq.markers[:5], mesh=True)
    m32, v32, _, _ = cgp.Editor(style, float32_output=True, **kw).edit_sequence(seq.markers[:5], mesh=True)
    assert v32.dtype == np.float32
    np.testing.assert_array_equal(m32, m64)
    np.testing.assert_allclose(v32, v64, rtol=0, atol=1e-3)


def test_bad_input(learnt):
    seq, _, style = learnt
    ed = cgp.Editor(style)
    with pytest.raises(ValueError, match="markers"):
        ed.edit_sequence(seq.markers[:, :10])
    bad = seq.markers[:3].copy()
    bad[1, 4, 2] = np.nan
    with pytest.raises(cgp.errors.NonFiniteError, match="markers_in"):
        ed.edit_sequence(bad)
    with pytest.raises(ValueError, match="rest mesh"):
        ed.edit_frame(0, seq.markers[0], mesh=True)
    with pytest.raises(ValueError, match="target_neutral"):
        cgp.Editor(style, target_neutral=np.zeros((4, 3)))
    with pytest.raises(TypeError, match="StyleModel"):
        cgp.Editor("style")
    ed.set_constraints([cgp.KeepSpeech()])
    with pytest.raises(cgp.errors.InvalidArgumentError, match="constraints\\[1\\]"):
        ed.set_constraints([cgp.MarkerPosition(0, [0, 0, 0]), cgp.MarkerDistance(3, 3)])
    # a failed set_constraints keeps the previous ones
    out, _, _, reports = ed.edit_sequence(seq.markers[:3])
    ref = cgp.Editor(style)
    ref.set_constraints([cgp.KeepSpeech()])
    np.testing.assert_array_equal(out, ref.edit_sequence(seq.markers[:3])[0])
    assert reports[0].constraints == (cgp.KeepSpeech(),) or len(reports[0].constraints) == 1
    with pytest.raises(cgp.errors.InvalidArgumentError, match="frames"):
        style._apply_features(seq, [cgp.KeepSpeech(frames=(0, F + 5))], guard=False, threads=None, retarget=None,
                              mesh_fn=lambda m: None)


def test_real_face_matches_reference(shared_data):
    """The ICT face driven by a real FACEGOOD speech track: the C path (EditSession.apply and a transfer of
    the style to a second performance) against the numpy reference; the mesh against ThinShellDeformer."""
    import cgp.formats as fm
    ict = np.load(shared_data / "ict" / "blendshapes.npz")
    names = [str(n) for n in ict["names"]]
    V = ict["neutral"].astype(np.float64) * 10.0  # cm -> mm
    faces = ict["faces"].astype(np.int64)
    mv, layout = cgp.place_markers(V, faces, landmarks=ict["landmarks"].astype(np.int64))
    rig = cgp.Rig(V, faces, names, ict["deltas"].astype(np.float64) * 10.0, marker_vertices=mv, layout=layout)
    mapping = shared_data / "facegood" / "facs_to_arkit.json"
    _, W, fps = fm.load_weights(shared_data / "facegood" / "track_2_01.npz", names, mapping=mapping)
    _, W2, _ = fm.load_weights(shared_data / "facegood" / "track_2_02.npz", names, mapping=mapping)
    seq = rig.sequence(np.vstack([np.zeros((1, len(names))), W[1000:1149]]), fps)
    other = rig.sequence(np.vstack([np.zeros((1, len(names))), W2[500:579]]), fps)
    s = cgp.EditSession(seq)
    mouth = np.array([r == "mouth" for r in layout.regions])
    for f in range(5, 150, 15):  # a real edit: the mouth's markers lifted 1.5 mm
        e = seq.markers[f].copy()
        e[mouth, 1] += 1.5
        s.edit(f, e)
    style = s.learn(max_iter=50)
    out = style._apply_features(seq, (), guard=False, threads=None, retarget=None, mesh_fn=lambda m: None)
    ref, conf = reference_apply(style, seq, (), False, None)
    np.testing.assert_allclose(out.markers, ref, rtol=0, atol=1e-10)
    np.testing.assert_allclose(out.confidence, conf, rtol=0, atol=1e-12)
    assert np.abs(out.markers - seq.markers)[:, mouth, 1].max() > 0.5
    tr = style.apply(other)
    ref_rt = Retarget.between(style.source_neutral, other.markers[other.neutral], style.region_model.marker_regions)
    ref, _ = reference_apply(style, other, (), True, ref_rt, training_edits(s, style))
    np.testing.assert_allclose(tr.markers, ref, rtol=0, atol=1e-10)
    ed = cgp.Editor(style, mesh=(V, faces), marker_vertices=mv)
    m, verts, _, _ = ed.edit_sequence(other.markers[:10], mesh=True)
    d = cgp.ThinShellDeformer(V, faces, mv)
    np.testing.assert_allclose(verts, d.deform_sequence(m), rtol=0, atol=1e-9)


@pytest.mark.parametrize("opts", [dict(ard=True), dict(learn_noise=True), dict(ard=True, learn_noise=True)])
def test_gp_variants_confidence(opts):
    """theta2 is found in theta whatever the GP's options (ARD length-scales, a learnt noise)."""
    seq = sample.sequence(0, frames=30)
    s = cgp.EditSession(seq)
    for f in (0, 10, 20):
        s.edit(f, seq.markers[f] + 0.3)
    style = s.learn(max_iter=30, **opts)
    out = style._apply_features(seq, (), guard=True, threads=None, retarget=None, mesh_fn=lambda m: None)
    ref, conf = reference_apply(style, seq, (), True, None, training_edits(s, style))
    np.testing.assert_allclose(out.confidence, conf, rtol=0, atol=1e-12)
    np.testing.assert_allclose(out.markers, ref, rtol=0, atol=1e-10)
    assert conf.max() > 0.5


def test_apply_progress_and_cancel(learnt):
    """The C editor reports progress between blocks of 256 frames; a true return cancels, an exception raised
    by the callback stops the C call and comes back as itself; results are unchanged by watching."""
    seq, s, style = learnt
    long = cgp.Sequence(np.concatenate([seq.markers] * 12), seq.layout, seq.fps)
    ref = style.apply(long, mesh=False)
    seen = []
    out = style.apply(long, mesh=False, progress=seen.append)
    np.testing.assert_array_equal(out.markers, ref.markers)
    n = long.n_frames
    assert seen == [min(1.0, k * 256 / n) for k in range(1, -(-n // 256) + 1)]
    with pytest.raises(cgp.errors.CancelledError, match="256 of"):
        style.apply(long, mesh=False, progress=lambda f: True)

    class Stop(Exception):
        pass

    def stop(f):
        raise Stop("page closed")
    with pytest.raises(Stop, match="page closed"):
        s.apply(progress=stop) if seq.n_frames > 256 else style.apply(long, mesh=False, progress=stop)
    # the editor is usable after a cancelled call
    np.testing.assert_array_equal(style.apply(long, mesh=False).markers, ref.markers)


def guard_factor(confidence):
    """Reference of the editor's step 4 (cgp.h): the smoothstep g(c) = c^2 (3 - 2c) of the clipped confidence,
    the share of the predicted edit a frame keeps with the guard on."""
    c = np.clip(confidence, 0.0, 1.0)
    return c * c * (3.0 - 2.0 * c)
