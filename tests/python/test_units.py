"""Results do not depend on the length unit: the whole editing path with the data scaled by s in
{1e-3, 1e-2, 1/25.4, 1e3} gives lengths scaled by s and the same unitless outputs (issue 13), and declared
units convert where two of them meet."""

import warnings

import numpy as np
import pytest

import cgp
from cgp.errors import InvalidArgumentError

SCALES = [1e-3, 1e-2, 1 / 25.4, 1e3]


def scaled(seq, s, units=None):
    mesh = None if not seq.has_mesh else (seq.mesh_vertices * s, seq.faces)
    return cgp.Sequence(seq.markers * s, seq.layout, seq.fps, mesh=mesh,
                        marker_vertices=seq.marker_vertices if seq.has_mesh else None, neutral=seq.neutral,
                        units=units or seq.units)


@pytest.fixture(scope="module")
def sample():
    return cgp.sample.sequence(seed=0, frames=160)


def session_result(seq, s, constraints):
    e = cgp.EditSession(seq)
    for f in (10, 60, 120):
        m = seq.markers[f].copy()
        m[:6, 1] += 2.0 * s            # a 2 mm brow raise, in the data's unit
        m[20:24, 0] += 0.7 * s
        e.edit(f, m)
    style = e.learn()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = e.apply(constraints)
    rec = e.recommend_keyframes(3)
    return style, res, rec


@pytest.mark.parametrize("s", SCALES)
def test_edit_session_is_scale_equivariant(sample, s):
    cons = [cgp.KeepSpeech(offset="style"), cgp.MouthWidth(scale=1.03)]
    s0, r0, k0 = session_result(sample, 1.0, cons)
    s1, r1, k1 = session_result(scaled(sample, s), s, cons)
    edit = np.abs(r0.markers - sample.markers).max()
    assert edit > 0.1                      # the edit is there (not lost, as it was in metres)
    np.testing.assert_allclose(r1.markers / s, r0.markers, rtol=0, atol=1e-9 * edit + 1e-9 * 0)
    np.testing.assert_allclose(r1.confidence, r0.confidence, rtol=0, atol=1e-9)
    np.testing.assert_array_equal(k1, k0)
    assert s1.selection["ard"] == s0.selection["ard"]
    np.testing.assert_allclose(s1.gp.theta[:-1] / s, s0.gp.theta[:-1], rtol=1e-8)
    np.testing.assert_allclose(r1.report["guard_factor"], r0.report["guard_factor"], atol=1e-9)
    f0, f1 = r0.report["frames"], r1.report["frames"]
    assert [f.all_met for f in f1] == [f.all_met for f in f0]
    np.testing.assert_allclose(r1.mesh / s, r0.mesh, rtol=0, atol=1e-5 * edit)  # float32 meshes


@pytest.mark.parametrize("s", SCALES)
def test_style_apply_and_guard_are_scale_equivariant(sample, s):
    style0, _, _ = session_result(sample, 1.0, ())
    style1, _, _ = session_result(scaled(sample, s), s, ())
    other = cgp.sample.sequence(seed=3, frames=90)
    a = style0.apply(other)
    b = style1.apply(scaled(other, s))
    np.testing.assert_allclose(b.markers / s, a.markers, rtol=0, atol=1e-9 * np.abs(a.markers - other.markers).max())
    np.testing.assert_allclose(b.confidence, a.confidence, atol=1e-9)
    np.testing.assert_allclose(b.report["novelty"], a.report["novelty"], atol=1e-9)


def test_region_model_and_gp_scale(sample):
    m0 = cgp.RegionModel.fit(sample.markers, sample.layout)
    for s in SCALES:
        m1 = cgp.RegionModel.fit(sample.markers * s, sample.layout)
        assert m1.length_scale == pytest.approx(m0.length_scale * s, rel=1e-12)
        x0, x1 = m0.encode(sample.markers[:20]), m1.encode(sample.markers[:20] * s)
        np.testing.assert_allclose(x1 / s, x0, atol=1e-9 * np.abs(x0).max())
    # the face size is the RMS distance of the mean face's markers from their centroid
    mean = sample.markers.mean(0)
    ref = np.sqrt(((mean - mean.mean(0)) ** 2).sum(1).mean())
    assert m0.length_scale == pytest.approx(ref, rel=1e-9)


def test_declared_units_convert(sample):
    style, _, _ = session_result(sample, 1.0, ())
    assert style.units == "mm"
    other = cgp.sample.sequence(seed=3, frames=60)
    ref = style.apply(other)
    in_m = scaled(other, 1e-3, units="m")
    out = style.apply(in_m)
    np.testing.assert_allclose(out.markers * 1e3, ref.markers, atol=1e-9 * np.abs(ref.markers).max())
    # through a file: the unit is kept
    import tempfile, os
    with tempfile.TemporaryDirectory() as d:
        p = os.path.join(d, "s.cgp")
        style.save(p)
        back = cgp.StyleModel.load(p)
        assert back.units == "mm"
        np.testing.assert_allclose(back.apply(in_m).markers, out.markers, atol=1e-12)


def test_units_names():
    assert cgp.units.canonical_unit("Millimetres") == "mm"
    assert cgp.units.unit_factor("m", "mm") == 1000.0
    assert cgp.units.unit_factor("in", "cm") == pytest.approx(2.54)
    with pytest.raises(InvalidArgumentError, match="m, dm, cm, mm, in, ft"):
        cgp.units.canonical_unit("furlong")
    seq = cgp.sample.sequence(seed=0, frames=5)
    with pytest.raises(InvalidArgumentError, match="not a length unit"):
        cgp.Sequence(seq.markers, seq.layout, seq.fps, units="cm-like")
    with pytest.raises(TypeError):
        cgp.Sequence(seq.markers, seq.layout, seq.fps, units=3)
    m = seq.to_units("m")
    np.testing.assert_array_equal(m.markers, seq.markers * 1e-3)
    assert m.units == "m" and seq.to_units("mm") is seq


@pytest.mark.parametrize("s", [1e-3, 1.0, 1e3])
def test_soft_distance_reaches_its_target(sample, s):
    """A MouthWidth 5 % wider on unedited frames reaches its target within 2 % of the requested change with
    the default weight, in any unit."""
    style, res, _ = session_result(scaled(sample, s), s, [cgp.MouthWidth(scale=1.05)])
    rep = res.report["frames"]
    shares = [f.residual[0] / f.requested[0] for f in rep if f.active[0] and f.requested[0] > 0]
    assert len(shares) > 100 and max(shares) <= 0.02 and np.median(shares) <= 0.011
    assert all(f.all_met for f in rep)


@pytest.mark.parametrize("s", SCALES)
def test_stabilize_is_scale_equivariant(sample, s):
    rng = np.random.default_rng(5)
    F = 30
    x = sample.markers[:F].copy()
    ang = 0.1 * rng.standard_normal((F, 3))
    moved = np.empty_like(x)
    for f in range(F):
        R = _rot(ang[f])
        moved[f] = x[f] @ R.T + 3.0 * rng.standard_normal(3)
    a0, T0 = cgp.stabilize(moved, layout=sample.layout)
    a1, T1 = cgp.stabilize(moved * s, layout=sample.layout)
    np.testing.assert_allclose(a1 / s, a0, atol=1e-9 * np.abs(a0).max())
    np.testing.assert_allclose(T1[:, :3, :3], T0[:, :3, :3], atol=1e-12)
    np.testing.assert_allclose(T1[:, :3, 3] / s, T0[:, :3, 3], atol=1e-9 * np.abs(T0[:, :3, 3]).max())
    # collinear stabilisers are refused at every scale
    bad = moved.copy()
    idx = [sample.layout.index(n) for n in sample.layout.stabilizers]
    bad[0, idx] = np.linspace(0, 1, len(idx))[:, None] * np.array([1.0, 2.0, 3.0]) * s
    with pytest.raises(InvalidArgumentError, match="collinear"):
        cgp.stabilize(bad, layout=sample.layout)


def _rot(v):
    th = np.linalg.norm(v)
    k = v / th
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(th) * K + (1 - np.cos(th)) * K @ K


@pytest.mark.parametrize("s", [1e-3, 1.0])
def test_each_mid_level_constraint_within_two_percent(sample, s):
    """MouthWidth, MouthHeight, EyeOpenness, BrowHeight and MarkerPosition, each alone with the default weight,
    reach their targets within 2 % of the requested change on every frame, in mm and in m."""
    seq = scaled(sample, s)
    m = seq.layout.index("mouth_corner_L")
    for c in (cgp.MouthWidth(scale=1.05), cgp.MouthHeight(scale=1.2), cgp.EyeOpenness("left", scale=0.8),
              cgp.BrowHeight("left", scale=1.1),
              cgp.MarkerPosition(m, seq.markers[30, m] + np.array([0.0, 1.0, 0.0]) * s, frames=(30, 31))):
        _, res, _ = session_result(seq, s, [c])
        reps = [f for f in res.report["frames"] if f.active[0] and f.requested[0] > 0]
        share = max(f.residual[0] / f.requested[0] for f in reps)
        assert reps and share <= 0.02, (type(c).__name__, share)


def test_keep_speech_without_speech_components_warns(sample):
    model = cgp.RegionModel.fit(sample.markers, sample.layout)
    model.set_labels(["expression"] * model.n_features)
    e = cgp.EditSession(sample, region_model=model)
    m = sample.markers[20].copy()
    m[:6, 1] += 2.0
    e.edit(20, m)
    e.learn()
    with pytest.warns(UserWarning, match="KeepSpeech.*'speech'.*set_labels") as rec:
        e.apply([cgp.KeepSpeech()])
    assert sum("KeepSpeech" in str(w.message) for w in rec) == 1


def test_an_unreachable_target_is_reported_once(sample):
    """A forehead marker (its region has 2 components) asked 5 mm along the direction its 2 features cannot
    move it: the basis cannot reach it, all_met is False there, and one UserWarning names the constraint with
    its residual and share (not one per frame)."""
    e = cgp.EditSession(sample)
    m = sample.markers[20].copy()
    m[:6, 1] += 2.0
    e.edit(20, m)
    style = e.learn()
    rm = style.region_model
    fore = rm.region_names.index("forehead")
    k = int(np.flatnonzero(rm.marker_regions == fore)[0])
    _, J = rm.decode_affine()
    Jk = J[3 * k:3 * k + 3][:, rm.feature_regions == fore]
    assert Jk.shape[1] < 3
    n = np.linalg.svd(Jk)[0][:, -1]   # a direction no combination of the region's features moves marker k
    far = cgp.MarkerPosition(k, sample.markers[40, k] + 5.0 * n, frames=(40, 45))
    with pytest.warns(UserWarning, match=r"constraints\[0\] \(MarkerPosition\) not met on 5 of 160 frames") as rec:
        res = e.apply([far])
    assert sum("MarkerPosition" in str(w.message) for w in rec) == 1
    rep = res.report["frames"][40]
    assert not rep.all_met and rep.residual[0] > 0.1 * rep.requested[0]


def test_bad_scales_and_units_are_refused(sample):
    for bad in (0.0, -1.0, float("nan"), float("inf")):
        with pytest.raises((InvalidArgumentError, TypeError), match="length_scale"):
            cgp.GaussianProcess(length_scale=bad)
    with pytest.raises(TypeError, match="length_scale"):
        cgp.GaussianProcess(length_scale="1")
    model = cgp.RegionModel.fit(sample.markers[:40], sample.layout)
    X = model.encode(sample.markers[:3])
    for bad in (-1.0, float("nan")):
        with pytest.raises(InvalidArgumentError, match="length_scale"):
            cgp.solve_features(model, X[0], X[1], 1.0, [cgp.MouthWidth(scale=1.1)], length_scale=bad)
    with pytest.raises(InvalidArgumentError, match="not a length unit"):
        sample.to_units("px")
    with pytest.raises(InvalidArgumentError, match="not a length unit"):
        cgp.units.unit_factor("mm", "")


DATA = __import__("pathlib").Path(__file__).resolve().parents[1] / "data"


def test_a_style_from_before_unit_free_constants_loads_and_behaves_as_it_did():
    """tests/data/style_before_units.cgp was written by libcgp 0.1.0 at commit 5541772 (absolute constants,
    GPRC section version 1), with that commit's own package:
        seq = cgp.sample.sequence(seed=0, frames=60); e = cgp.EditSession(seq)
        for f in (5, 30, 55): m = seq.markers[f].copy(); m[:6, 1] += 2.0; m[20:24, 0] += 0.7; e.edit(f, m)
        st = e.learn(ard=False); st.save(...)
        other = cgp.sample.sequence(seed=3, frames=20); r = st.apply(other)   # saved with its input
    It loads (no unit recorded, so no conversion) and applies as that version did: to the last bits of the
    retarget's similarity, whose 3x3 SVD is portable C since issue 17 (dense.c, for the engine runtime) instead
    of LAPACK's dgesvd (differences up to ~1e-14 of the face size; everything else is unchanged)."""
    style = cgp.StyleModel.load(DATA / "style_before_units.cgp")
    ref = np.load(DATA / "style_before_units_apply.npz")
    assert style.units is None
    seq = cgp.Sequence(ref["input"], style.layout, style.fps, units="m")  # a declared unit changes nothing here
    out = style.apply(seq, mesh=False)
    size = np.ptp(ref["markers"].reshape(-1, 3), axis=0).max()
    np.testing.assert_allclose(out.markers, ref["markers"], rtol=0, atol=1e-13 * size)
    np.testing.assert_allclose(out.confidence, ref["confidence"], rtol=1e-13, atol=0)


@pytest.mark.parametrize("s", [1e-3, 1.0, 1e3])
def test_a_penalised_keep_is_met_within_the_marker_tolerance(sample, s):
    """Attack pass 6: KeepSpeech beside MouthWidth (so penalised, not fixed) left its speech features ~3e-5 mm
    from where it holds them, yet was reported "not met on 160 of 160 frames" against its absolute 1.6e-10 L
    tolerance. The verdict now holds them to the marker tolerance 1.6e-4 L, in any unit; a keep too weak to hold
    is still reported."""
    seq = scaled(sample, s)
    e = cgp.EditSession(seq)
    for f in (10, 60, 120):
        m = seq.markers[f].copy()
        m[:6, 1] += 2.0 * s
        m[20:24, 0] += 0.7 * s
        e.edit(f, m)
    style = e.learn()
    L = style.region_model.length_scale
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no "not met" warning
        res = e.apply([cgp.KeepSpeech(), cgp.MouthWidth(scale=1.1)])
    frames = res.report["frames"]
    res0 = np.array([r.residual[0] for r in frames])
    tol = np.array([r.tolerance[0] for r in frames])
    assert all(r.active[0] and r.met[0] and not r.exact[0] for r in frames)
    assert (res0 > 1e-10 * 63 * s).any()        # above the old absolute 1.6e-10 L: these were "not met"
    assert (tol == tol[0]).all() and 1.6e-4 * 30 * s < tol[0] < 1.6e-4 * 100 * s   # 1.6e-4 L, L ~ the face
    assert res0.max() < 0.05 * tol[0]
    np.testing.assert_allclose(tol[0], 1.6e-4 * L, rtol=1e-12)
    weak = cgp.KeepSpeech(weight=1e-9, offset="style")          # at its cap it holds almost nothing
    with pytest.warns(UserWarning, match=r"constraints\[0\] \(KeepSpeech\) not met on"):
        e.apply([weak, cgp.MouthWidth(scale=1.1)])


@pytest.mark.parametrize("space", ["weights", "both"])
def test_rig_take_in_another_unit_gets_the_same_weights(space):
    # attack 10: a style applied to a rig take declared in another unit than its own ran the weights path with
    # space=False: the requested (or the style's saved) weight space was dropped for re-solving the markers,
    # so the same take as a rig in metres got weights up to 0.6 away from the take in mm (and no
    # report["weight_space"])
    rig = cgp.sample.face(seed=0).rig
    W = np.random.default_rng(0).uniform(0, 0.6, size=(30, rig.n_shapes))
    seq = rig.sequence(W, 30.0)
    session = cgp.EditSession(seq)
    for f in (4, 15, 26):
        e = seq.markers[f].copy()
        e[:20, 1] += 2.0
        session.edit(f, e)
    style = session.learn()
    in_m = cgp.Rig(rig.neutral * 1e-3, rig.faces, rig.names, rig.deltas * 1e-3, marker_vertices=rig.marker_vertices,
                   layout=rig.layout, units="m")
    a = style.apply(rig.sequence(W, 30.0), space=space)
    b = style.apply(in_m.sequence(W, 30.0), space=space)
    assert b.report["weight_space"]["space"] == space
    np.testing.assert_allclose(b.weights, a.weights, rtol=0, atol=1e-9)
    np.testing.assert_allclose(b.markers * 1e3, a.markers, rtol=1e-9, atol=1e-9 * np.abs(a.markers).max())
    np.testing.assert_allclose(b.report["rig_residual"] * 1e3, a.report["rig_residual"], rtol=1e-6, atol=1e-12)


def test_to_units_of_a_rig_take_converts_its_rig():
    # attack 10: seq.to_units("m") of a rig take kept its rig in mm beside markers in m, so an EditSession on
    # it solved metre markers with millimetre shapes: weights up to 1.0 away from the take in mm
    rig = cgp.sample.face(seed=0).rig
    W = np.random.default_rng(1).uniform(0, 0.6, size=(30, rig.n_shapes))

    def edited(seq, s):
        session = cgp.EditSession(seq)
        for f in (4, 15, 26):
            e = seq.markers[f].copy()
            e[:20, 1] += 2.0 * s
            session.edit(f, e)
        session.learn()
        return session.apply()
    in_m = rig.sequence(W, 30.0).to_units("m")
    assert in_m.rig.units == "m" and np.array_equal(in_m.rig.deltas, rig.deltas * 1e-3)
    np.testing.assert_array_equal(in_m.weights, W)
    a, b = edited(rig.sequence(W, 30.0), 1.0), edited(in_m, 1e-3)
    np.testing.assert_allclose(b.weights, a.weights, rtol=0, atol=1e-6)


def test_style_in_mm_on_take_in_m_reads_constraint_targets_in_the_takes_unit(sample):
    """A style learnt in mm applied to a take declared in m: MarkerPosition / MarkerDistance targets are in the
    take's unit (m), as the markers are; they were handed to the solver unconverted (a 0.02 m target read as
    0.02 mm, results 36 m off) and the reports' lengths came back in mm."""
    style, _, _ = session_result(sample, 1.0, ())
    lay, f = sample.layout, 30
    dist = float(np.linalg.norm(sample.markers[40, 0] - sample.markers[40, 5]))

    def cons(s):
        return [cgp.MarkerPosition(lay.names[60], (sample.markers[f, 60] + [0, 1.5, 0]) * s, frames=f),
                cgp.MarkerDistance(lay.names[0], lay.names[5], value=1.1 * dist * s, frames=40),
                cgp.MouthWidth(scale=1.03), cgp.KeepSpeech(offset="style")]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        a = style.apply(sample, cons(1.0), mesh=False)
        b = style.apply(sample.to_units("m"), cons(1e-3), mesh=False)
    edit = np.abs(a.markers - sample.markers).max()
    np.testing.assert_allclose(b.markers * 1e3, a.markers, rtol=0, atol=1e-9 * edit)
    np.testing.assert_allclose(b.confidence, a.confidence, atol=1e-12)
    ra, rb = a.report["frames"], b.report["frames"]
    assert [r.all_met for r in rb] == [r.all_met for r in ra]
    for k in ("residual", "requested", "tolerance"):
        np.testing.assert_allclose(rb.column(k) * 1e3, ra.column(k), rtol=1e-6, atol=1e-9 * edit)
    assert b.report["frames"][f].constraints[0].target == pytest.approx(cons(1e-3)[0].target)  # the user's own


def test_guard_radius_of_a_source_shorter_than_a_second(sample):
    """The guard's radius compares source frames one second apart; a take shorter than that (120 frames at
    1000 fps) compared neighbouring frames instead, so its radius fell to the frame-to-frame step: the same
    frames at 121 fps shrank a transfer's edit to 2 % where at 119 fps they kept it whole. Past the take's
    length the rate now changes nothing (the frames farthest apart)."""
    other = cgp.sample.sequence(1, frames=60)

    def guard_at(fps):
        sq = cgp.Sequence(sample.markers[:120], sample.layout, fps, units=sample.units)
        e = cgp.EditSession(sq)
        for f in (10, 60, 100):
            m = sq.markers[f].copy()
            m[:6, 1] += 2.0
            e.edit(f, m)
        r = e.learn().apply(other, mesh=False)
        return r.report["novelty"], r.report["guard_factor"]

    n119, g119 = guard_at(119.0)
    for fps in (121.0, 1000.0):
        n, g = guard_at(fps)
        np.testing.assert_allclose(n, n119, atol=1e-12)
        np.testing.assert_allclose(g, g119, atol=1e-12)
