"""cgp.ThinShellDeformer against an independent scipy.sparse solve of the same energy."""
import threading

import numpy as np
import pytest
import scipy.sparse as sp
import scipy.sparse.linalg as spla

import cgp
from cgp.errors import InvalidArgumentError, NonFiniteError, StateError


# ---------------------------------------------------------------- independent reference (numpy / scipy)
def cot_laplacian(V, F):
    """L_ij = (cot a_ij + cot b_ij) / 2, L_ii = -sum_j L_ij."""
    n = len(V)
    rows, cols, vals = [], [], []
    for c in range(3):
        i, j, k = F[:, c], F[:, (c + 1) % 3], F[:, (c + 2) % 3]
        u, w = V[j] - V[i], V[k] - V[i]
        cot = np.einsum("ij,ij->i", u, w) / np.linalg.norm(np.cross(u, w), axis=1)
        rows += [j, k]
        cols += [k, j]
        vals += [0.5 * cot, 0.5 * cot]
    W = sp.coo_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(n, n)).tocsr()
    return W - sp.diags(np.asarray(W.sum(axis=1)).ravel())


def mass(V, F, kind):
    n = len(V)
    area = 0.5 * np.linalg.norm(np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]]), axis=1)
    M = np.zeros(n)
    if kind == "barycentric":
        for c in range(3):
            np.add.at(M, F[:, c], area / 3)
        return M
    # mixed Voronoi (Meyer et al. 2003), written from angles
    ang = np.empty((len(F), 3))
    for c in range(3):
        u = V[F[:, (c + 1) % 3]] - V[F[:, c]]
        w = V[F[:, (c + 2) % 3]] - V[F[:, c]]
        ang[:, c] = np.arccos(np.clip(np.einsum("ij,ij->i", u, w) /
                                      (np.linalg.norm(u, axis=1) * np.linalg.norm(w, axis=1)), -1, 1))
    obtuse = ang > np.pi / 2
    for t in range(len(F)):
        for c in range(3):
            i = F[t, c]
            if obtuse[t].any():
                M[i] += area[t] / 2 if obtuse[t, c] else area[t] / 4
            else:
                a, b = (c + 1) % 3, (c + 2) % 3
                lij = np.sum((V[F[t, a]] - V[i]) ** 2)  # edge (c, a): opposite corner b
                lik = np.sum((V[F[t, b]] - V[i]) ** 2)  # edge (c, b): opposite corner a
                M[i] += (lij / np.tan(ang[t, b]) + lik / np.tan(ang[t, a])) / 8
    return M


def reference_deform(V, F, handles, P, stretch=1.0, bend=1.0, mass_kind="barycentric"):
    L = cot_laplacian(V, F)
    M = mass(V, F, mass_kind)
    M = M / M.mean()  # normalised by the mean vertex area: the same deformation in any length unit
    A = (-stretch * L + bend * (L @ sp.diags(1.0 / M) @ L)).tocsc()
    n = len(V)
    free = np.setdiff1d(np.arange(n), handles)
    dc = P - V[handles]
    Aff = A[free][:, free]
    Afc = A[free][:, handles]
    d = np.zeros((n, 3))
    d[handles] = dc
    d[free] = spla.splu(Aff.tocsc()).solve(-(Afc @ dc))
    return V + d


def grid(nx=11, ny=9, seed=0):
    rng = np.random.default_rng(seed)
    x, y = np.meshgrid(np.linspace(0, 1, nx), np.linspace(0, 1, ny))
    V = np.stack([x.ravel(), y.ravel(), 0.2 * np.sin(3 * x.ravel()) * np.cos(2 * y.ravel())], 1)
    V[:, :2] += 0.02 * (rng.random((nx * ny, 2)) - 0.5)
    F = []
    for j in range(ny - 1):
        for i in range(nx - 1):
            a = j * nx + i
            b, c, d = a + 1, a + nx, a + nx + 1
            F += [(a, b, d), (a, d, c)] if (i + j) % 2 else [(a, b, c), (b, d, c)]
    return V, np.array(F, dtype=np.int64)


def farthest_points(V, k, start=0):
    chosen = [start]
    dist = np.linalg.norm(V - V[start], axis=1)
    for _ in range(k - 1):
        nxt = int(np.argmax(dist))
        chosen.append(nxt)
        dist = np.minimum(dist, np.linalg.norm(V - V[nxt], axis=1))
    return np.array(chosen, dtype=np.int64)


@pytest.fixture
def small():
    V, F = grid()
    handles = np.array([0, 10, 49, 88, 98, 30, 60, 14], dtype=np.int64)
    return V, F, handles


def offsets(rng, V, handles, scale=0.2):
    return V[handles] + scale * (rng.random((len(handles), 3)) - 0.5)


# ---------------------------------------------------------------- properties
@pytest.mark.parametrize("mode,dtype", [("solve", "float64"), ("basis", "float64"), ("basis", "float32")])
def test_handles_rest_translation(small, rng, mode, dtype):
    V, F, handles = small
    d = cgp.ThinShellDeformer(V, F, handles, mode=mode, dtype=dtype)
    assert d.mode == mode and d.n_vertices == len(V) and np.array_equal(d.handles, handles)
    P = offsets(rng, V, handles)
    out = d.deform(P)
    assert out.shape == (len(V), 3) and out.dtype == np.float64
    np.testing.assert_allclose(out[handles], P, rtol=0, atol=1e-12)
    np.testing.assert_allclose(d.deform(V[handles]), V, rtol=0, atol=1e-12)
    t = np.array([0.3, -1.2, 2.5])
    tol = 1e-5 if dtype == "float32" else 1e-9
    np.testing.assert_allclose(d.deform(V[handles] + t), V + t, rtol=0, atol=tol)


@pytest.mark.parametrize("mass_kind", ["barycentric", "voronoi"])
@pytest.mark.parametrize("stretch,bend", [(1.0, 1.0), (0.0, 1.0), (1.0, 0.0), (0.3, 5.0)])
def test_matches_scipy_small(small, rng, mass_kind, stretch, bend):
    V, F, handles = small
    P = offsets(rng, V, handles)
    ref = reference_deform(V, F, handles, P, stretch, bend, mass_kind)
    for mode in ("solve", "basis"):
        for factor in ("auto", "simplicial", "supernodal"):
            d = cgp.ThinShellDeformer(V, F, handles, stretch=stretch, bend=bend, mode=mode, dtype="float64",
                                      mass=mass_kind, factor=factor)
            np.testing.assert_allclose(d.deform(P), ref, rtol=0, atol=1e-8)


def test_matches_scipy_ict_face(shared_data, rng):
    path = shared_data / "ict" / "neutral.obj"
    if not path.exists():
        pytest.skip(f"{path} not found")
    V, F = cgp.read_obj(path)
    assert V.shape == (9409, 3)
    handles = farthest_points(V, 90)
    P = V[handles] + 0.5 * (rng.random((90, 3)) - 0.5)  # offsets of up to 0.25 cm on a ~15 cm face
    ref = reference_deform(V, F, handles, P)
    solve = cgp.ThinShellDeformer(V, F, handles, mode="solve").deform(P)
    np.testing.assert_allclose(solve, ref, rtol=0, atol=1e-8)
    b64 = cgp.ThinShellDeformer(V, F, handles, mode="basis", dtype="float64")
    np.testing.assert_allclose(b64.deform(P), solve, rtol=0, atol=1e-10)
    b32 = cgp.ThinShellDeformer(V, F, handles)  # auto -> basis, float32
    assert b32.mode == "basis" and b32.basis.dtype == np.float32 and b32.basis.shape == (9409, 90)
    np.testing.assert_allclose(b32.deform(P), solve, rtol=0, atol=1e-5)
    # the basis itself: d = W @ offsets
    np.testing.assert_allclose(V + b64.basis @ (P - V[handles]), solve, rtol=0, atol=1e-10)


def test_basis_equals_solve_and_sequences(rng):
    V, F = grid(45, 40, seed=3)  # 1800 vertices: several row blocks
    handles = farthest_points(V, 30)
    H = np.stack([offsets(rng, V, handles) for _ in range(6)])
    ds = cgp.ThinShellDeformer(V, F, handles, mode="solve")
    ref = np.stack([ds.deform(p) for p in H])
    np.testing.assert_array_equal(ds.deform_sequence(H, threads=1), ref)
    np.testing.assert_array_equal(ds.deform_sequence(H, threads=2), ref)
    for dtype, tol in (("float32", 1e-5), ("float64", 1e-10)):
        db = cgp.ThinShellDeformer(V, F, handles, mode="basis", dtype=dtype)
        s1 = db.deform_sequence(H, threads=1)
        s2 = db.deform_sequence(H, threads=2)
        assert s1.shape == (6, len(V), 3) and s1.dtype == np.float64
        np.testing.assert_array_equal(s1, s2)
        np.testing.assert_array_equal(s1, np.stack([db.deform(p) for p in H]))
        np.testing.assert_allclose(s1, ref, rtol=0, atol=tol)
        # float32 outputs, and a caller-owned out array
        f32 = db.deform_sequence(H, dtype="float32")
        assert f32.dtype == np.float32
        np.testing.assert_allclose(f32, ref, rtol=0, atol=1e-5)
        out = np.empty((len(V), 3), np.float32)
        assert db.deform(H[0].astype(np.float32), out=out) is out
        np.testing.assert_array_equal(out, f32[0])
        W = db.basis
        np.testing.assert_allclose(V + W.astype(np.float64) @ (H[2] - V[handles]), ref[2], rtol=0, atol=tol)
    with pytest.raises(StateError, match="solve mode"):
        ds.basis


def test_gil_released_and_threads_independent(small, rng):
    V, F, handles = small
    d1 = cgp.ThinShellDeformer(V, F, handles, threads=1)
    d2 = cgp.ThinShellDeformer(V, F, handles, threads=2)
    P = offsets(rng, V, handles)
    results = {}

    def work(name, d):
        results[name] = d.deform(P)

    ts = [threading.Thread(target=work, args=(k, d)) for k, d in (("a", d1), ("b", d2))]
    [t.start() for t in ts]
    [t.join() for t in ts]
    np.testing.assert_array_equal(results["a"], results["b"])


@pytest.mark.parametrize("mode", ["solve", "basis"])
def test_one_deformer_from_several_threads(small, rng, mode):
    V, F, handles = small
    d = cgp.ThinShellDeformer(V, F, handles, mode=mode)
    P = [offsets(rng, V, handles) for _ in range(4)]
    expected = [d.deform(p) for p in P]
    got = [None] * 4

    def work(i):
        for _ in range(50):
            got[i] = d.deform(P[i])

    ts = [threading.Thread(target=work, args=(i,)) for i in range(4)]
    [t.start() for t in ts]
    [t.join() for t in ts]
    for g, e in zip(got, expected):
        np.testing.assert_array_equal(g, e)


def test_info_and_timings(small):
    V, F, handles = small
    info = cgp.ThinShellDeformer(V, F, handles, mode="basis").info
    panels = -(-len(V) // 32)  # float32 W is stored in panels of 32 rows (zero padded)
    assert info["basis_bytes"] == panels * 32 * len(handles) * 4
    assert info["factor_seconds"] >= 0 and info["factor_nnz"] > 0


# ---------------------------------------------------------------- bad input
def test_bad_input(small):
    V, F, handles = small
    D = cgp.ThinShellDeformer
    with pytest.raises(InvalidArgumentError, match=r"handles\[1\] = 999"):
        D(V, F, [0, 999])
    with pytest.raises(InvalidArgumentError, match=r"handles\[0\] and handles\[2\]"):
        D(V, F, [4, 7, 4])
    F2 = F.copy()
    F2[5, 1] = len(V)
    with pytest.raises(InvalidArgumentError, match=r"F\[5\]"):
        D(V, F2, handles)
    F3 = np.vstack([F, [F[0, 1], F[0, 2], 40]])  # third face on an interior edge
    with pytest.raises(InvalidArgumentError, match="non-manifold"):
        D(V, F3, handles)
    V2 = V.copy()
    V2[7, 2] = np.nan
    with pytest.raises(NonFiniteError, match=r"V\[23\]"):
        D(V2, F, handles)
    # two copies of the mesh, handles on one only
    VV = np.vstack([V, V + [5, 0, 0]])
    FF = np.vstack([F, F + len(V)])
    with pytest.raises(InvalidArgumentError, match=f"component 1 \\({len(V)} vertices"):
        D(VV, FF, handles)
    # degenerate triangle: reported, or dropped with a tolerance
    Vd = np.array([[0, 0, 0], [1, 0, 0], [2, 0, 0], [1, 1, 0], [2, 1, 0.0]])
    Fd = np.array([[0, 1, 2], [0, 2, 3], [1, 4, 3]])
    with pytest.raises(InvalidArgumentError, match=r"F\[0\].*degenerate"):
        D(Vd, Fd, [0, 3])
    dd = D(Vd, Fd, [0, 3], degenerate_area_tol=0.0)
    assert dd.dropped_faces == 1
    with pytest.raises(InvalidArgumentError, match="degenerate_area_tol"):
        D(Vd, Fd, [0, 3], degenerate_area_tol=-1)
    # types, shapes, option strings
    with pytest.raises(TypeError, match="F"):
        D(V, F.astype(float), handles)
    with pytest.raises(ValueError, match="V must have shape"):
        D(V[:, :2], F, handles)
    with pytest.raises(InvalidArgumentError, match="mode"):
        D(V, F, handles, mode="fast")
    with pytest.raises(InvalidArgumentError, match="mass"):
        D(V, F, handles, mass="cotan")
    with pytest.raises(InvalidArgumentError, match="dtype"):
        D(V, F, handles, dtype="int8")
    with pytest.raises(InvalidArgumentError, match="stretch"):
        D(V, F, handles, stretch=-1)
    d = D(V, F, handles)
    P = V[handles].copy()
    P[2, 0] = np.inf
    with pytest.raises(NonFiniteError, match=r"handle_positions\[6\]"):
        d.deform(P)
    with pytest.raises(ValueError, match="handle_positions must have shape"):
        d.deform(V[handles][:-1])
    with pytest.raises(ValueError, match="H must have shape"):
        d.deform_sequence(V[handles])
    with pytest.raises(TypeError, match="out"):
        d.deform(V[handles], out=np.empty((len(V), 3), np.int32))
    with pytest.raises(ValueError, match="out must have shape"):
        d.deform(V[handles], out=np.empty((len(V), 2)))
    np.testing.assert_allclose(d.deform(V[handles]), V, atol=1e-12)  # still usable after the failures


@pytest.mark.parametrize("scale", [1e-3, 1e-2, 1 / 25.4, 1e3])
def test_deformation_is_unit_free(small, rng, scale):
    """The same mesh and handle offsets in another unit deform the same, scaled (mass normalised)."""
    V, F, handles = small
    P = V[handles] + 0.1 * rng.standard_normal((len(handles), 3))
    ref = cgp.ThinShellDeformer(V, F, handles, dtype="float64").deform(P)
    out = cgp.ThinShellDeformer(V * scale, F, handles, dtype="float64").deform(P * scale)
    np.testing.assert_allclose(out / scale, ref, rtol=0, atol=1e-9 * np.abs(ref).max())


def test_float16_basis_rounds_the_float64_basis():
    """dtype="float16" (issue 16): the stored basis is the float64 basis rounded to half, and a frame stays
    within cgp.h's bound 2^-11 sum_j |W_ij| |d_j| (+ float32 arithmetic) of the float64 frame."""
    V, F = grid(20, 20)
    handles = np.array([0, 19, 380, 399, 210], dtype=np.int64)
    D = cgp.ThinShellDeformer
    d64 = D(V, F, handles, mode="basis", dtype="float64")
    d16 = D(V, F, handles, mode="basis", dtype="float16")
    assert d16.dtype == np.float16
    W, W16 = d64.basis, d16.basis.astype(np.float64)
    np.testing.assert_array_equal(W16, W.astype(np.float16).astype(np.float64))  # numpy's own rounding
    rng = np.random.default_rng(4)
    disp = 0.1 * rng.standard_normal((len(handles), 3))
    P = V[handles] + disp
    err = np.abs(d16.deform(P) - d64.deform(P))
    bound = 2.0**-11 * (np.abs(W) @ np.abs(disp)) + 1e-6 * (np.abs(W) @ np.abs(disp)) + 1e-12
    assert np.all(err <= bound) and err.max() > 0
