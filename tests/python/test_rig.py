"""The inverse rig (Rig.solve_weights, the C cgp_rig): bounded least squares against scipy's
lsq_linear(method='bvls') at length scales 1e-3..1e3, smoothness and sparsity against the same reference with
the extra terms stacked, dependent shapes, the rig file, and weights carried by edit results."""
import warnings

import numpy as np
import pytest
from scipy.optimize import lsq_linear

import cgp
from cgp.errors import FileFormatError, FileVersionError, InvalidArgumentError


def random_rig(rng, K=10, M=15, scale=1.0, n=40):
    """A rig of n vertices whose first M are the markers."""
    V = scale * rng.normal(size=(n, 3)) * 10
    F = np.array([[i, i + 1, i + 2] for i in range(n - 2)])
    D = scale * rng.normal(size=(K, n, 3))
    layout = cgp.MarkerLayout([f"m{i}" for i in range(M)])
    return cgp.Rig(V, F, [f"s{k}" for k in range(K)], D, marker_vertices=np.arange(M), layout=layout)


def reference(rig, m, lo, hi, smooth=0.0, target=None, sparsity=0.0):
    """scipy BVLS on the stacked system [A; sqrt(mu s) I] w ~ [b; sqrt(mu s) t]. The L1 term (linear for
    w >= 0) is folded into the right-hand side: min 1/2|Aw - b|^2 + lambda s 1^T w has the same minimiser as
    min 1/2|Aw - b'|^2 with A^T b' = A^T b - lambda s 1, i.e. b' = b - lambda s pinv(A^T) 1 (A of full
    column rank)."""
    mv = rig.marker_vertices
    A = rig.deltas[:, mv, :].reshape(rig.n_shapes, -1).T
    b = (m - rig.neutral[mv]).ravel()
    s = np.trace(A.T @ A) / rig.n_shapes
    if sparsity:
        b = b - sparsity * s * np.linalg.pinv(A.T) @ np.ones(rig.n_shapes)
    if smooth:
        A = np.vstack([A, np.sqrt(smooth * s) * np.eye(rig.n_shapes)])
        b = np.concatenate([b, np.sqrt(smooth * s) * target])
    return lsq_linear(A, b, bounds=(lo, hi), method="bvls", tol=1e-15, max_iter=10000).x


@pytest.mark.parametrize("scale", [1e-3, 1.0, 1e3])
def test_matches_scipy_bvls(rng, scale):
    rig = random_rig(rng, scale=scale)
    W_true = rng.uniform(-0.6, 1.6, size=(40, rig.n_shapes))
    m = rig.markers(W_true) + 0.2 * scale * rng.normal(size=(40, 15, 3))
    W = rig.solve_weights(m)
    assert W.shape == (40, rig.n_shapes)
    assert (W == 0).any() and (W == 1).any() and ((W > 0) & (W < 1)).any()  # all three cases occur
    for f in range(40):
        ref = reference(rig, m[f], 0.0, 1.0)
        np.testing.assert_allclose(W[f], ref, atol=1e-8, rtol=0)
    lo, hi = -0.5 * np.ones(rig.n_shapes), np.linspace(0.5, 1.5, rig.n_shapes)
    W2 = rig.solve_weights(m, bounds=(lo, hi))
    for f in range(0, 40, 5):
        np.testing.assert_allclose(W2[f], reference(rig, m[f], lo, hi), atol=1e-8, rtol=0)
    # one frame (M, 3) -> (K,)
    np.testing.assert_allclose(rig.solve_weights(m[3]), W[3], atol=1e-12)


@pytest.mark.parametrize("scale", [1e-3, 1.0, 1e3])
def test_cold_start_with_many_shapes_leaving_matches_scipy(rng, scale):
    """Cold starts whose first round fixes many shapes at once (the unconstrained minimiser makes at least 6
    negative: the tail of a cold solve, one factor downdate per shape) give scipy's BVLS answer; a sequence
    (warm starts) too."""
    K, M = 40, 30
    rig = random_rig(rng, K=K, M=M, scale=scale, n=60)
    inv = rig._inverse()
    A = rig.deltas[:, rig.marker_vertices, :].reshape(K, -1).T
    W_true = rng.uniform(-1.0, 1.2, size=(12, K))
    m = rig.markers(W_true) + 0.05 * scale * rng.normal(size=(12, M, 3))
    for f in range(12):
        unconstrained = np.linalg.lstsq(A, (m[f] - rig.neutral[rig.marker_vertices]).ravel(), rcond=None)[0]
        assert (unconstrained < 0).sum() >= 6  # the rebuild's case, checked independently of the C code
        w = inv.solve_frame(m[f], None, None, 0.0)[0]
        np.testing.assert_allclose(w, reference(rig, m[f], 0.0, 1.0), atol=1e-8, rtol=0)
    W = rig.solve_weights(m)
    for f in range(12):
        np.testing.assert_allclose(W[f], reference(rig, m[f], 0.0, 1.0), atol=1e-8, rtol=0)


def test_smooth_and_sparsity_match_scipy(rng):
    rig = random_rig(rng, K=8, M=12, scale=3.0)
    W_true = rng.uniform(0, 0.8, size=(30, 8))
    m = rig.markers(W_true) + 0.3 * rng.normal(size=(30, 12, 3))
    # sparsity: each frame independent
    Ws = rig.solve_weights(m, sparsity=0.02)
    for f in range(0, 30, 3):
        np.testing.assert_allclose(Ws[f], reference(rig, m[f], 0, 1, sparsity=0.02), atol=1e-8, rtol=0)
    assert Ws.sum() < rig.solve_weights(m).sum()
    # smoothness: pass 1 unsmoothed, pass 2 toward the mean of the neighbours' pass-1 weights
    W1 = rig.solve_weights(m)
    W2 = rig.solve_weights(m, smooth=0.5)
    for f in (0, 7, 29):
        nb = [f - 1 if f > 0 else f + 1, f + 1 if f < 29 else f - 1]
        t = 0.5 * (W1[nb[0]] + W1[nb[1]])
        np.testing.assert_allclose(W2[f], reference(rig, m[f], 0, 1, smooth=0.5, target=t), atol=1e-8, rtol=0)
    # the same for any thread count, bit for bit
    for th in (1, 2, 3):
        assert np.array_equal(rig.solve_weights(m, smooth=0.5, threads=th), W2)


def test_report_and_exact_recovery(rng):
    rig = random_rig(rng)
    W_true = rng.uniform(0.1, 0.9, size=(5, rig.n_shapes))
    W, rep = rig.solve_weights(rig.markers(W_true), return_report=True)
    np.testing.assert_allclose(W, W_true, atol=1e-10)
    assert rep["rig_residual"].shape == (5,) and rep["rig_residual"].max() < 1e-9
    assert (rep["rig_free"] == rig.n_shapes).all()
    m = rig.markers(W_true) + 1.0
    _, rep = rig.solve_weights(m, return_report=True)
    mv = rig.marker_vertices
    resid = np.sqrt(((rig.markers(rig.solve_weights(m)) - m) ** 2).sum((1, 2)) / len(mv))
    np.testing.assert_allclose(rep["rig_residual"], resid, rtol=1e-10)


def test_dependent_shapes_warn_and_split(rng):
    V = rng.normal(size=(20, 3))
    F = np.array([[0, 1, 2]])
    D = rng.normal(size=(4, 20, 3))
    D[2] = D[0]
    rig = cgp.Rig(V, F, ["a", "b", "a_copy", "c"], D, marker_vertices=np.arange(12),
                  layout=cgp.MarkerLayout([f"m{i}" for i in range(12)]))
    with pytest.warns(UserWarning, match="a_copy"):
        W = rig.solve_weights(rig.markers(np.array([0.6, 0.2, 0.0, 0.4])))
    np.testing.assert_allclose(W, [0.6, 0.2, 0.0, 0.4], atol=1e-6)  # the later copy takes ~nothing
    assert rig.dependent_shapes == ["a_copy"]


def test_bad_arguments(rng):
    rig = random_rig(rng)
    m = rig.markers(np.zeros(rig.n_shapes))
    with pytest.raises(InvalidArgumentError, match="markers"):
        rig.solve_weights(m[:, :2])
    with pytest.raises(InvalidArgumentError, match="smooth"):
        rig.solve_weights(m, smooth=-1)
    with pytest.raises(InvalidArgumentError, match="sparsity"):
        rig.solve_weights(m, sparsity=float("nan"))
    with pytest.raises(InvalidArgumentError, match="lower"):
        rig.solve_weights(m, bounds=(1, 0))
    with pytest.raises(InvalidArgumentError, match="sparsity"):
        rig.solve_weights(m, bounds=(-1, 1), sparsity=0.1)
    bad = m.copy()
    bad[0, 0] = np.nan
    with pytest.raises(cgp.errors.NonFiniteError):
        rig.solve_weights(bad)


def test_rig_file_round_trip(tmp_path, rng):
    rig = cgp.sample.face(seed=1).rig
    p = tmp_path / "rig.npz"
    rig.save(p)
    back = cgp.load_rig(p)
    assert back.names == rig.names and back.units == rig.units and back.layout == rig.layout
    for a in ("neutral", "faces", "deltas", "marker_vertices"):
        assert np.array_equal(getattr(back, a), getattr(rig, a))
    # a take through the loaded rig gives the same sequence and weights
    W = cgp.sample.performance(seed=1, frames=20).weights
    seq = back.sequence(W, 30.0)
    assert seq.rig is back and np.array_equal(seq.weights, W)
    np.testing.assert_allclose(back.solve_weights(seq.markers), np.clip(W, 0, 1), atol=1e-9)


def test_rig_file_refusals(tmp_path, rng):
    rig = random_rig(rng)
    p = tmp_path / "rig.npz"
    rig.save(p)
    z = dict(np.load(p))
    newer = dict(z, version=np.array(99))
    np.savez(tmp_path / "newer.npz", **newer)
    with pytest.raises(FileVersionError, match="newer"):
        cgp.load_rig(tmp_path / "newer.npz")
    for key in ("deltas", "names", "format"):
        np.savez(tmp_path / f"no_{key}.npz", **{k: v for k, v in z.items() if k != key})
        with pytest.raises(FileFormatError, match=key):
            cgp.load_rig(tmp_path / f"no_{key}.npz")
    np.savez(tmp_path / "bad_deltas.npz", **dict(z, deltas=z["deltas"][:, :3]))
    with pytest.raises(FileFormatError, match="deltas"):
        cgp.load_rig(tmp_path / "bad_deltas.npz")
    (tmp_path / "trunc.npz").write_bytes(p.read_bytes()[:100])
    with pytest.raises(FileFormatError):
        cgp.load_rig(tmp_path / "trunc.npz")
    before = p.read_bytes()
    with pytest.raises(InvalidArgumentError):
        rig.save(tmp_path / "rig.txt")
    assert p.read_bytes() == before


def test_rig_units_checked_where_given(tmp_path, rng):
    # attack 10: Rig(units="furlong") was accepted (any non-empty string), saved and loaded; the first
    # sequence made from it then failed with "units = 'furlong' is not a length unit", naming neither the rig
    # nor its file (`cgp --rig` said it without the file)
    rig = random_rig(rng)
    with pytest.raises(InvalidArgumentError, match="units = 'furlong' is not a length unit"):
        cgp.Rig(rig.neutral, rig.faces, rig.names, rig.deltas, units="furlong")
    assert cgp.Rig(rig.neutral, rig.faces, rig.names, rig.deltas, units="millimetres").units == "millimetres"
    rig.save(tmp_path / "rig.npz")
    np.savez(tmp_path / "bad.npz", **dict(np.load(tmp_path / "rig.npz"), units=np.array("furlong")))
    with pytest.raises(FileFormatError, match=r"bad.npz: units = 'furlong'"):
        cgp.load_rig(tmp_path / "bad.npz")


def test_results_carry_weights():
    rig = cgp.sample.face(seed=0).rig
    W = cgp.sample.performance(seed=0, frames=240).weights
    seq = rig.sequence(W, 30.0)
    session = cgp.EditSession(seq)
    for f in (40, 120, 200):
        session.drag(f, {"brow_inner_L": (0, 3, 0), "brow_inner_R": (0, 3, 0)}, follow="region")
    style = session.learn()
    result = session.apply(space="markers")
    assert result.weights.shape == (240, rig.n_shapes)
    # the apply solves each frame cold, solve_weights warm-starts from the frame before: the same KKT point, to
    # rounding (a weight of ~1e-10 may differ in its last bits, so an absolute floor far below any weight's use)
    np.testing.assert_allclose(result.weights, rig.solve_weights(result.markers), rtol=1e-7, atol=1e-12)
    assert result.report["rig_residual"].shape == (240,)
    # unedited frames far from the edits solve back near their input weights
    assert np.abs(result.weights - np.clip(W, 0, 1)).mean() < 0.1
    other = rig.sequence(cgp.sample.performance(seed=3, frames=60).weights, 30.0)
    r2 = style.apply(other)
    assert r2.weights.shape == (60, rig.n_shapes) and r2.report["rig_residual"].shape == (60,)
    plain = cgp.Sequence(seq.markers, seq.layout, seq.fps)
    assert style.apply(plain).weights is None


def test_editor_weights_path():
    """cgp.Editor.edit_weights (C: weights -> rig markers -> edit -> weights) against the chained Python calls."""
    rig = cgp.sample.face(seed=0).rig
    W = cgp.sample.performance(seed=0, frames=120).weights
    seq = rig.sequence(W, 30.0)
    session = cgp.EditSession(seq)
    for f in (20, 60, 100):
        session.drag(f, {"mouth_corner_L": (0, -2, 0), "mouth_corner_R": (0, -2, 0)}, follow="region")
    style = session.learn()
    ed = cgp.Editor(style, target_neutral=rig.neutral[rig.marker_vertices])
    ed.set_rig(rig)
    Wout, markers, verts, conf, rep = ed.edit_weights(W)
    m_ref, _, _, _ = ed.edit_sequence(rig.markers(W))
    np.testing.assert_allclose(markers, m_ref, atol=1e-12)
    np.testing.assert_array_equal(Wout, rig.solve_weights(markers))  # the rig's own sequence solve, bit for bit
    np.testing.assert_allclose(Wout, rig.solve_weights(m_ref), rtol=0, atol=1e-9)
    assert verts is None and rep["rig_residual"].shape == (120,)
    assert np.array_equal(ed.edit_weights(W, threads=1)[0], ed.edit_weights(W, threads=2)[0])
    assert np.abs(Wout - np.clip(W, 0, 1)).max() > 1e-3


def test_rig_pickles_as_plain_data():
    """A rig crosses process boundaries (Dask workers): its C inverse rigs and lock are remade on arrival."""
    import pickle
    rig = cgp.sample.face(0).rig
    perf = cgp.sample.performance(2, frames=20)
    ref = rig.solve_weights(rig.markers(perf.weights))
    back = pickle.loads(pickle.dumps(rig))
    np.testing.assert_array_equal(back.solve_weights(back.markers(perf.weights)), ref)
