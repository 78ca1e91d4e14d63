"""The built-in sample: face mesh validity, markers, the blendshape rig and the performance."""
import numpy as np
import pytest
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components

import cgp
from cgp import sample


@pytest.fixture(scope="module")
def face0():
    return sample.face(0)


@pytest.fixture(scope="module")
def face1():
    return sample.face(1)


def _edges(F):
    return np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])


def _boundary_graph(F, n):
    e = np.sort(_edges(F), axis=1)
    u, c = np.unique(e, axis=0, return_counts=True)
    b = u[c == 1]
    G = sp.coo_matrix((np.ones(len(b)), (b[:, 0], b[:, 1])), shape=(n, n))
    return b, (G + G.T).tocsr()


def _w(name, value=1.0):
    w = np.zeros(len(sample.SHAPES))
    w[sample.SHAPES.index(name)] = value
    return w


# ---------------------------------------------------------------------------------------------------- mesh

@pytest.mark.parametrize("which", ["face0", "face1"])
def test_mesh_is_a_valid_manifold_sheet_with_four_boundary_loops(which, request):
    f = request.getfixturevalue(which)
    V, F = f.vertices, f.faces
    n = V.shape[0]
    assert 8000 <= n <= 13000
    assert F.dtype.kind == "i" and F.min() == 0 and F.max() == n - 1
    assert len(np.unique(F)) == n                                  # no unreferenced vertex
    # manifold edges and consistent winding: every undirected edge in at most 2 triangles, every directed
    # edge exactly once
    und = np.sort(_edges(F), axis=1)
    _, cu = np.unique(und, axis=0, return_counts=True)
    assert cu.max() == 2
    _, cd = np.unique(_edges(F), axis=0, return_counts=True)
    assert cd.max() == 1
    # no degenerate triangles: area and smallest angle
    a, b, c = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
    area = 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)
    assert area.min() > 1e-2 * np.median(area)
    for p, q, r in ((a, b, c), (b, c, a), (c, a, b)):
        u, v = q - p, r - p
        cosang = np.sum(u * v, 1) / np.linalg.norm(u, axis=1) / np.linalg.norm(v, axis=1)
        assert np.degrees(np.arccos(cosang.max())) > 4.0
    # one connected component
    G = sp.coo_matrix((np.ones(3 * len(F)), tuple(_edges(F).T)), shape=(n, n))
    ncomp, _ = connected_components(G, directed=False)
    assert ncomp == 1
    # boundary: every boundary vertex on exactly 2 boundary edges (vertex-manifold), 4 loops
    b, B = _boundary_graph(F, n)
    bverts = np.unique(b)
    assert np.all(np.diff(B.indptr)[bverts] == 2)
    sub = B[bverts][:, bverts]
    nloops, _ = connected_components(sub, directed=False)
    assert nloops == 4
    # Euler characteristic of a disk with 3 holes
    assert n - len(np.unique(und, axis=0)) + len(F) == -2
    # normals point out of the face (+z) in the middle of the face
    fn = np.cross(b_ := V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
    centre = (np.abs(V[F].mean(1)[:, 0]) < 20) & (np.abs(V[F].mean(1)[:, 1]) < 40)
    assert np.mean(fn[centre, 2] > 0) > 0.95
    del b_


def test_openings_are_the_eyes_and_the_mouth(face0):
    f = face0
    V = f.vertices
    _, B = _boundary_graph(f.faces, len(V))
    for name, loop in f.boundary.items():
        assert loop.size >= 8
        # consecutive loop vertices are boundary edges and the loop is closed
        nxt = np.roll(loop, -1)
        assert np.all(np.asarray(B[loop, nxt]).ravel() == 1)
        c = V[loop].mean(0)
        if name == "eye_L":
            assert c[0] > 15 and 15 < c[1] < 50
        elif name == "eye_R":
            assert c[0] < -15 and 15 < c[1] < 50
        else:
            assert abs(c[0]) < 1e-6 and c[1] < V[f.marker_vertices[f.layout.index("nose_tip")], 1] - 10


def test_face_shape_is_plausible(face0):
    f = face0
    M = {n: f.vertices[v] for n, v in zip(f.layout.names, f.marker_vertices)}
    # the nose tip is the most forward point of the face; eyes sit in sockets behind brows and cheekbones
    assert np.argmax(f.vertices[:, 2]) in np.flatnonzero(f.region_mask("nose"))
    assert M["nose_tip"][2] > M["lip_upper_outer_C"][2] + 8
    assert M["lid_upper_mid_L"][2] < M["brow_mid_L"][2]
    assert M["lid_lower_mid_L"][2] < M["cheekbone_inner_L"][2]
    assert M["chin_C"][2] > M["chin_upper_C"][2]                     # chin in front of the mentolabial sulcus
    # proportions in mm: interpupillary ~55-70, face height (rim) ~180-220, mouth width ~40-60
    ipd = np.linalg.norm(0.5 * (M["eye_corner_inner_L"] + M["eye_corner_outer_L"])
                         - 0.5 * (M["eye_corner_inner_R"] + M["eye_corner_outer_R"]))
    assert 55 < ipd < 70
    assert 180 < np.ptp(f.vertices[:, 1]) < 220
    assert 40 < M["mouth_corner_L"][0] - M["mouth_corner_R"][0] < 60
    # left/right mirror symmetry of the seed-0 mesh
    mirror = f.vertices * [-1, 1, 1]
    from scipy.spatial import cKDTree
    d, _ = cKDTree(f.vertices).query(mirror)
    assert d.max() < 1e-9


def test_generation_is_deterministic_and_the_seed_changes_shape_and_topology(face0, face1):
    again = sample.face(0)
    np.testing.assert_array_equal(again.vertices, face0.vertices)
    np.testing.assert_array_equal(again.faces, face0.faces)
    np.testing.assert_array_equal(again.marker_vertices, face0.marker_vertices)
    np.testing.assert_array_equal(again.rig.deltas, face0.rig.deltas)
    assert face1.n_vertices != face0.n_vertices
    assert face1.layout == face0.layout == cgp.MarkerLayout.default()
    assert face1.rig.names == face0.rig.names
    # different proportions: marker configurations differ by more than a rigid offset
    a, b = face0.markers, face1.markers
    a, b = a - a.mean(0), b - b.mean(0)
    assert np.sqrt(np.mean(np.sum((a - b) ** 2, axis=1))) > 1.0


# ---------------------------------------------------------------------------------------------------- markers

def test_markers_are_distinct_and_in_their_regions(face0, face1):
    for f in (face0, face1):
        assert f.marker_vertices.shape == (90,)
        assert len(np.unique(f.marker_vertices)) == 90
        lab = f.region_of_vertex[f.marker_vertices]
        assert [cgp.REGIONS[i] for i in lab] == list(f.layout.regions)
        assert set(np.unique(f.region_of_vertex)) == set(range(6))


def test_marker_roles_match_the_geometry(face0, face1):
    for f in (face0, face1):
        lay, V = f.layout, f.vertices
        P = {r: V[f.marker_vertices[lay.role(r)]] for r in lay.roles}
        M = {n: V[v] for n, v in zip(lay.names, f.marker_vertices)}
        assert P["mouth_corner_left"][0] > 15 > -15 > P["mouth_corner_right"][0]
        assert P["upper_lip"][1] > P["upper_lip_inner"][1] > P["lower_lip_inner"][1] > P["lower_lip"][1]
        assert P["chin"][1] < P["lower_lip"][1] - 15
        for S in ("left", "right"):
            sg = 1 if S == "left" else -1
            assert P[f"eye_upper_{S}"][1] > P[f"eye_lower_{S}"][1] + 5
            assert sg * P[f"eye_outer_{S}"][0] > sg * P[f"eye_inner_{S}"][0] > 5
            assert P[f"brow_{S}"][1] > P[f"eye_upper_{S}"][1] + 5
            assert sg * P[f"brow_outer_{S}"][0] > sg * P[f"brow_inner_{S}"][0]
            assert sg * P[f"jaw_{S}"][0] > 30
        assert P["nose_tip"][2] == max(p[2] for p in M.values())
        assert abs(P["forehead_center"][0]) < 1.0
        assert P["forehead_center"][1] == max(p[1] for p in M.values() if abs(p[0]) < 20)
        # rim markers lie on the openings: lids on the eye loops, inner lips and corners on the mouth loop,
        # and the corners are the loop's extreme-x vertices
        mouth = f.boundary["mouth"]
        for n in ("mouth_corner_L", "mouth_corner_R", "lip_upper_inner_C", "lip_lower_inner_C",
                  "lip_upper_inner_L", "lip_lower_inner_R"):
            assert f.marker_vertices[lay.index(n)] in mouth
        assert f.marker_vertices[lay.index("mouth_corner_L")] == mouth[np.argmax(V[mouth, 0])]
        assert f.marker_vertices[lay.index("mouth_corner_R")] == mouth[np.argmin(V[mouth, 0])]
        for S in ("L", "R"):
            eye = f.boundary[f"eye_{S}"]
            for n in lay.names:
                if n.endswith(S) and (n.startswith("lid_") or n.startswith("eye_corner_")):
                    assert f.marker_vertices[lay.index(n)] in eye
        # _L markers on the subject's left (+x)
        for n, p in M.items():
            if n.endswith("_L") or n[-2:] in ("L1", "L2"):
                assert p[0] > 0, n
            if n.endswith("_R") or n[-2:] in ("R1", "R2"):
                assert p[0] < 0, n


# ---------------------------------------------------------------------------------------------------- rig

def test_rig_is_linear_against_a_numpy_reference(face0, rng):
    r = face0.rig
    assert isinstance(r, cgp.Rig)
    assert r.names == sample.SHAPES and r.deltas.shape == (len(sample.SHAPES), face0.n_vertices, 3)
    W = rng.uniform(0, 1, (4, r.n_shapes))
    ref = r.neutral[None] + np.einsum("fk,kvc->fvc", W, r.deltas)
    np.testing.assert_allclose(r.mesh(W), ref, rtol=0, atol=1e-9)
    np.testing.assert_allclose(r.mesh(W[1]), ref[1], rtol=0, atol=1e-9)
    np.testing.assert_allclose(r.markers(W), ref[:, face0.marker_vertices], rtol=0, atol=1e-9)
    np.testing.assert_array_equal(r.mesh(np.zeros(r.n_shapes)), r.neutral)
    # a mapping name -> weight is the same as the array
    np.testing.assert_allclose(r.mesh({"jawOpen": W[0, 0], "eyeBlink_L": W[0, 12]}),
                               r.neutral + W[0, 0] * r.deltas[0] + W[0, 12] * r.deltas[12], atol=1e-9)
    seq = r.sequence(W, fps=24)
    assert isinstance(seq, cgp.Sequence) and seq.fps == 24 and seq.n_frames == 4
    np.testing.assert_allclose(seq.markers, ref[:, face0.marker_vertices], atol=1e-9)
    assert seq.has_mesh and not seq.is_mesh_sequence
    np.testing.assert_array_equal(seq.rest_vertices, r.neutral)
    full = r.sequence(W, fps=24, mesh="frames")
    assert full.is_mesh_sequence
    np.testing.assert_allclose(full.mesh_vertices, ref, atol=1e-9)
    assert r.sequence(W, 24, mesh=None).has_mesh is False


def test_rig_rejects_bad_input(face0):
    r = face0.rig
    with pytest.raises(cgp.errors.InvalidArgumentError, match="weights"):
        r.mesh(np.zeros(3))
    with pytest.raises(cgp.errors.NonFiniteError, match="weights"):
        r.mesh(np.full(r.n_shapes, np.nan))
    with pytest.raises(cgp.errors.InvalidArgumentError, match="unknown shape 'jawClose'"):
        r.mesh({"jawClose": 1.0})
    with pytest.raises(TypeError, match="weights"):
        r.mesh("jawOpen")
    with pytest.raises(cgp.errors.InvalidArgumentError, match="deltas"):
        cgp.Rig(r.neutral, r.faces, ["a"], np.zeros((2, r.n_vertices, 3)))
    with pytest.raises(cgp.errors.InvalidArgumentError, match="faces"):
        cgp.Rig(r.neutral, r.faces + r.n_vertices, [], np.zeros((0, r.n_vertices, 3)))
    with pytest.raises(cgp.errors.InvalidArgumentError, match="mesh"):
        r.sequence(np.zeros((2, r.n_shapes)), 30, mesh="all")
    bare = cgp.Rig(r.neutral, r.faces, r.names, r.deltas)
    with pytest.raises(cgp.errors.InvalidArgumentError, match="marker_vertices"):
        bare.markers(np.zeros(r.n_shapes))


def test_blink_closes_the_lids(face0, face1):
    for f in (face0, face1):
        lay = f.layout
        for S, other in (("L", "R"), ("R", "L")):
            def gap(M, side):
                return np.linalg.norm(M[lay.index(f"lid_upper_mid_{side}")] - M[lay.index(f"lid_lower_mid_{side}")])
            M0, M1 = f.rig.markers(np.zeros(f.rig.n_shapes)), f.rig.markers(_w(f"eyeBlink_{S}"))
            assert gap(M1, S) < 0.2 * gap(M0, S)
            for q in ("inner", "outer"):
                g0 = M0[lay.index(f"lid_upper_{q}_{S}"), 1] - M0[lay.index(f"lid_lower_{q}_{S}"), 1]
                g1 = M1[lay.index(f"lid_upper_{q}_{S}"), 1] - M1[lay.index(f"lid_lower_{q}_{S}"), 1]
                assert 0 <= g1 < 0.2 * g0                       # closed, and the lids do not cross
            assert abs(gap(M1, other) - gap(M0, other)) < 1e-6  # the other eye stays open
            d = np.linalg.norm(f.rig.deltas[f.rig.index(f"eyeBlink_{S}")], axis=1)
            assert d[~f.region_mask("eyes") & ~f.region_mask("forehead")].max() < 1.0   # localised


def test_jaw_open_and_mouth_shapes_move_the_right_way(face0):
    f, lay = face0, face0.layout
    M0 = f.rig.markers(np.zeros(f.rig.n_shapes))

    def mk(name, shape, w=1.0):
        return f.rig.markers(_w(shape, w))[lay.index(name)] - M0[lay.index(name)]

    def lipgap(M):
        return M[lay.index("lip_upper_inner_C"), 1] - M[lay.index("lip_lower_inner_C"), 1]
    Mj = f.rig.markers(_w("jawOpen"))
    assert lipgap(Mj) > lipgap(M0) + 8.0
    assert 10.0 <= -mk("chin_C", "jawOpen")[1] <= 15.0
    assert abs(mk("nose_tip", "jawOpen")).max() < 1e-6 and abs(mk("lip_upper_inner_C", "jawOpen")).max() < 1.0
    # smile pulls the corner up and out, frown pulls it down, on its own side only
    for S, sg in (("L", 1), ("R", -1)):
        d = mk(f"mouth_corner_{S}", f"mouthSmile_{S}")
        assert d[1] > 3.0 and sg * d[0] > 2.0
        other = "R" if S == "L" else "L"
        assert np.abs(mk(f"mouth_corner_{other}", f"mouthSmile_{S}")).max() < 0.05
        assert mk(f"mouth_corner_{S}", f"mouthFrown_{S}")[1] < -3.0
        assert mk(f"brow_outer_{S}", f"browOuterUp_{S}")[1] > 4.0
        assert mk(f"brow_inner_{S}", f"browDown_{S}")[1] < -2.0
    # lip rounding: lips forward, corners in; the funnel opens the lips, the pucker keeps them closed
    for shape in ("mouthPucker", "mouthFunnel"):
        assert mk("lip_upper_outer_C", shape)[2] > 5.0
        assert mk("mouth_corner_L", shape)[0] < -2.0 and mk("mouth_corner_R", shape)[0] > 2.0
    assert lipgap(f.rig.markers(_w("mouthFunnel"))) > lipgap(M0) + 4.0
    assert abs(lipgap(f.rig.markers(_w("mouthPucker"))) - lipgap(M0)) < 0.5
    assert mk("brow_inner_L", "browInnerUp")[1] > 4.0 and mk("brow_inner_R", "browInnerUp")[1] > 4.0
    puff = mk("cheek_mid_inner_L", "cheekPuff")
    assert np.linalg.norm(puff) > 3.0 and puff[0] > 0        # outwards on the left cheek


def test_shapes_are_smooth_localised_and_do_not_fold_the_mesh(face0):
    f = face0
    V, F = f.vertices, f.faces
    e = np.unique(np.sort(_edges(F), axis=1), axis=0)
    L = np.linalg.norm(V[e[:, 0]] - V[e[:, 1]], axis=1)
    n0 = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
    for k, name in enumerate(f.rig.names):
        D = f.rig.deltas[k]
        mag = np.linalg.norm(D, axis=1)
        assert 4.0 < mag.max() < 16.0, name                     # realistic sizes in mm
        # smooth: neighbouring vertices move alike (strain below 1; a blink closes a sharp-cornered opening,
        # so its rim shears more near the eye corners)
        strain = np.linalg.norm(D[e[:, 0]] - D[e[:, 1]], axis=1) / L
        assert strain.max() < (1.5 if name.startswith("eyeBlink") else 0.9), (name, strain.max())
        # localised: at most half of the face moves by more than 5 % of the shape's maximum
        assert np.mean(mag > 0.05 * mag.max()) < 0.5, name
        W = V + D
        n1 = np.cross(W[F[:, 1]] - W[F[:, 0]], W[F[:, 2]] - W[F[:, 0]])
        cos = np.sum(n0 * n1, 1) / np.linalg.norm(n0, axis=1) / np.linalg.norm(n1, axis=1)
        assert cos.min() > 0.0, name                            # no triangle turns over


# ---------------------------------------------------------------------------------------------------- sequence

@pytest.fixture(scope="module")
def perf():
    return sample.performance(0, frames=500, fps=30)


def test_performance_and_sequence_basics(face0, perf):
    W, names, fps = perf
    assert W.shape == (500, len(sample.SHAPES)) and names == sample.SHAPES and fps == 30
    assert W.min() >= 0 and W.max() <= 1
    np.testing.assert_array_equal(W[0], 0)
    np.testing.assert_array_equal(sample.performance(0, 500, 30).weights, W)
    assert not np.array_equal(sample.performance(1, 500, 30).weights, W)
    seq = sample.sequence(0, frames=500, fps=30)
    assert isinstance(seq, cgp.Sequence) and seq.n_frames == 500 and seq.fps == 30 and seq.neutral == 0
    assert seq.layout == cgp.MarkerLayout.default()
    np.testing.assert_array_equal(seq.marker_vertices, face0.marker_vertices)
    np.testing.assert_array_equal(seq.rest_vertices, face0.vertices)
    np.testing.assert_allclose(seq.markers[0], face0.vertices[face0.marker_vertices], atol=1e-12)
    ref = face0.vertices[face0.marker_vertices] + np.einsum("fk,kmc->fmc", W,
                                                           face0.rig.deltas[:, face0.marker_vertices])
    np.testing.assert_allclose(seq.markers, ref, atol=1e-9)
    # the same performance drives a second face
    s1 = sample.sequence(0, frames=50, face=sample.face(1))
    assert s1.rest_vertices.shape[0] == sample.face(1).n_vertices
    with pytest.raises(cgp.errors.InvalidArgumentError, match="frames"):
        sample.performance(0, frames=0)
    with pytest.raises(cgp.errors.InvalidArgumentError, match="seed"):
        sample.face(-1)
    with pytest.raises(TypeError, match="seed"):
        sample.face("0")


def _band_fraction(x, fps, lo, hi):
    x = x - x.mean()
    p = np.abs(np.fft.rfft(x * np.hanning(len(x)))) ** 2
    f = np.fft.rfftfreq(len(x), 1.0 / fps)
    return p[(f > 0) & (f >= lo) & (f <= hi)].sum() / p[f > 0].sum()


@pytest.mark.parametrize("seed", [0, 3])
def test_sequence_has_syllable_rate_mouth_and_slow_brows(seed):
    seq = sample.sequence(seed, frames=500, fps=30)
    lay, M = seq.layout, seq.markers
    gap = M[:, lay.index("lip_upper_inner_C"), 1] - M[:, lay.index("lip_lower_inner_C"), 1]
    assert np.ptp(gap) > 5.0                                    # the mouth really opens
    assert _band_fraction(gap, seq.fps, 2.0, 8.0) > 0.5
    brow = M[:, lay.index("brow_mid_L"), 1]
    assert np.ptp(brow) > 1.0
    assert _band_fraction(brow, seq.fps, 0.0, 1.0) > 0.8
    assert _band_fraction(brow, seq.fps, 2.0, 8.0) < 0.05
    # blinks every 2-5 s: count the closings of the left eye
    perf = sample.performance(seed, 500, 30)
    b = perf.weights[:, sample.SHAPES.index("eyeBlink_L")] > 0.5
    onsets = np.flatnonzero(b[1:] & ~b[:-1]) / 30.0
    assert 3 <= len(onsets) <= 8
    assert np.all(np.diff(onsets) > 1.9) and np.all(np.diff(onsets) < 5.6)
    # pauses: some stretches of >= 0.3 s with the jaw almost still
    jaw = perf.weights[:, sample.SHAPES.index("jawOpen")]
    quiet = np.convolve((jaw < 0.05).astype(float), np.ones(9), "valid") == 9
    assert quiet.sum() > 0


@pytest.mark.parametrize("seed", [2, 5, 14])
def test_other_seeds_give_valid_faces_markers_and_shapes(seed):
    f = sample.face(seed)
    V, F = f.vertices, f.faces
    _, cu = np.unique(np.sort(_edges(F), axis=1), axis=0, return_counts=True)
    assert cu.max() == 2
    _, cd = np.unique(_edges(F), axis=0, return_counts=True)
    assert cd.max() == 1
    assert len(np.unique(f.marker_vertices)) == 90
    assert [cgp.REGIONS[i] for i in f.region_of_vertex[f.marker_vertices]] == list(f.layout.regions)
    n0 = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
    for k in range(f.rig.n_shapes):
        W = V + f.rig.deltas[k]
        n1 = np.cross(W[F[:, 1]] - W[F[:, 0]], W[F[:, 2]] - W[F[:, 0]])
        assert np.all(np.sum(n0 * n1, 1) > 0), f.rig.names[k]


def test_rig_has_the_52_arkit_shapes_independent_at_the_markers(face0):
    """Every Live Link Face blendshape column maps onto one sample shape, and the inverse rig recovers a
    weight vector that drives all 52 exactly (no shape is dependent on others at the 90 markers)."""
    from cgp.formats import LIVE_LINK_SHAPES, mapping_matrix
    r = face0.rig
    assert r.n_shapes == 52
    G = mapping_matrix(LIVE_LINK_SHAPES, r.names)
    assert (G.sum(axis=1) == 1).all() and (G.sum(axis=0) == 1).all()  # one to one
    assert r.dependent_shapes == []
    w = np.linspace(0.1, 0.9, 52)
    np.testing.assert_allclose(r.solve_weights(r.markers(w)), w, atol=1e-10)
