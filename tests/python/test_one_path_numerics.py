"""Issue 14, second pass: numerics that Python used to compute again in numpy now run in C. The numpy formulas
live here, as the references the C results are checked against."""
import numpy as np
import pytest

import cgp
from cgp import sample
from cgp.errors import InvalidArgumentError, NonFiniteError
from cgp.editor import rigid_fit
from cgp.gp import kernel_matrix
from cgp.pipeline import recommend_frames


# --- the Eq. 2 kernel (cgp_gp_kernel_matrix) and key-frame recommendation -------------------------------------

def _kernel_ref(A, B, ell, magnitude):
    """Eq. 2 in numpy: magnitude exp(-0.5 |(a - b) / l|^2), l one value (isotropic) or one per feature (ARD)."""
    ell = np.atleast_1d(np.asarray(ell, dtype=np.float64))
    D2 = (((A[:, None, :] - B[None, :, :]) / ell) ** 2).sum(-1)
    return magnitude * np.exp(-0.5 * D2)


def _recommend_ref(X, k, chosen, lengthscale, magnitude, noise):
    """The greedy total-variance reduction as it was written in numpy before the kernel moved to C."""
    F = len(X)
    k = min(int(k), F - len(set(chosen)))
    sq = (X * X).sum(1)
    D2 = np.maximum(sq[:, None] + sq[None, :] - 2 * X @ X.T, 0.0)
    if lengthscale is None:
        iu = np.triu_indices(F, 1)
        med = np.median(np.sqrt(D2[iu]))
        lengthscale = med if med > 0 else 1.0
    C = _kernel_ref(X, X, lengthscale, magnitude)
    taken = np.zeros(F, dtype=bool)

    def condition(i):
        nonlocal C
        c = C[:, i].copy()
        C = C - np.outer(c, c) / (C[i, i] + noise)

    for f in chosen:
        condition(f)
        taken[f] = True
    picks = []
    for _ in range(k):
        gain = (C * C).sum(0) / (np.diag(C) + noise)
        gain[taken] = -np.inf
        i = int(np.argmax(gain))
        picks.append(i)
        taken[i] = True
        condition(i)
    return np.array(picks)


@pytest.mark.parametrize("scale", [1e-3, 1.0, 1e3])
@pytest.mark.parametrize("ard", [False, True])
def test_kernel_matrix_matches_eq2(scale, ard):
    rng = np.random.default_rng(3)
    A, B = rng.normal(size=(7, 4)) * scale, rng.normal(size=(5, 4)) * scale
    ell = (np.array([0.5, 1.0, 2.0, 4.0]) if ard else 1.3) * scale
    K = kernel_matrix(A, B, ell, 2.0)
    assert K.shape == (7, 5)
    np.testing.assert_allclose(K, _kernel_ref(A, B, ell, 2.0), rtol=1e-13, atol=0)
    S = kernel_matrix(A, A, ell, 2.0)  # a set with itself: the mirrored lower triangle
    np.testing.assert_array_equal(S, S.T)
    np.testing.assert_allclose(S, _kernel_ref(A, A, ell, 2.0), rtol=1e-13, atol=0)
    np.testing.assert_array_equal(kernel_matrix(A, A, ell, 2.0).diagonal(), 2.0)


def test_kernel_matrix_refuses_bad_input():
    A = np.zeros((3, 2))
    with pytest.raises(InvalidArgumentError, match="lengthscales"):
        kernel_matrix(A, A, [1.0, 2.0, 3.0])
    with pytest.raises(InvalidArgumentError, match="lengthscales"):
        kernel_matrix(A, A, 0.0)
    with pytest.raises(InvalidArgumentError, match="magnitude"):
        kernel_matrix(A, A, 1.0, -1.0)
    with pytest.raises(ValueError, match="columns"):
        kernel_matrix(A, np.zeros((3, 3)), 1.0)
    bad = A.copy()
    bad[1, 1] = np.nan
    with pytest.raises(NonFiniteError, match="A"):
        kernel_matrix(bad, A, 1.0)


@pytest.mark.parametrize("lengthscale", [None, 0.8, "ard"])
def test_recommend_frames_matches_the_numpy_reference(lengthscale):
    rng = np.random.default_rng(5)
    X = np.cumsum(rng.normal(size=(80, 3)), axis=0)
    ell = np.array([2.0, 3.0, 5.0]) if lengthscale == "ard" else lengthscale
    for chosen in ([], [10, 41]):
        got = recommend_frames(X, 6, chosen, ell, 1.5, 0.01)
        np.testing.assert_array_equal(got, _recommend_ref(X, 6, chosen, ell, 1.5, 0.01))


def test_recommend_keyframes_uses_the_learnt_kernel():
    seq = sample.sequence(0, frames=60)
    s = cgp.EditSession(seq)
    for f in (5, 30, 50):
        s.drag(f, {"mouth_corner_L": (0, -2, 0)}, follow="region")
    s.learn(max_iter=30)
    gp = s.style.gp
    X = s.style.region_model.encode(seq.markers)
    ref = _recommend_ref(X, 4, [5, 30, 50], gp.lengthscale, gp.magnitude, gp.noise)
    np.testing.assert_array_equal(s.recommend_keyframes(4), ref)


# --- the rigid fit (cgp_rigid_fit) behind stabilize ---------------------------------------------------------

def _kabsch_ref(P, Q):
    """Kabsch in numpy (the Python fit stabilize used before it called C)."""
    pc, qc = P.mean(axis=0), Q.mean(axis=0)
    U, _, Vt = np.linalg.svd((P - pc).T @ (Q - qc))
    d = np.sign(np.linalg.det(Vt.T @ U.T))
    R = Vt.T @ np.diag([1.0, 1.0, d if d != 0 else 1.0]) @ U.T
    return R, qc - R @ pc


@pytest.mark.parametrize("scale", [1e-3, 1.0, 1e3])
def test_rigid_fit_matches_kabsch(scale):
    rng = np.random.default_rng(11)
    P = rng.normal(size=(9, 3)) * scale
    ang = 0.6
    R0 = np.array([[np.cos(ang), 0, np.sin(ang)], [0, 1, 0], [-np.sin(ang), 0, np.cos(ang)]])
    Q = P @ R0.T + np.array([1.0, -2.0, 0.5]) * scale + rng.normal(size=P.shape) * 0.05 * scale
    R, t = rigid_fit(P, Q)
    Rr, tr = _kabsch_ref(P, Q)
    np.testing.assert_allclose(R, Rr, atol=1e-12)
    np.testing.assert_allclose(t, tr, atol=1e-12 * scale)
    assert abs(np.linalg.det(R) - 1.0) < 1e-12
    Rm, _ = rigid_fit(P, Q * np.array([-1.0, 1.0, 1.0]))  # a mirror: still a proper rotation
    np.testing.assert_allclose(Rm, _kabsch_ref(P, Q * np.array([-1.0, 1.0, 1.0]))[0], atol=1e-12)


def test_stabilize_matches_the_numpy_reference():
    seq = sample.sequence(0, frames=40)
    rng = np.random.default_rng(2)
    x = seq.markers.copy()
    for f in range(len(x)):  # a moving head
        a = 0.05 * np.sin(f / 5)
        R0 = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
        x[f] = x[f] @ R0.T + rng.normal(size=3)
    idx = [0, 3, 7, 11]
    aligned, T = cgp.stabilize(x, idx, reference=0)
    for f in range(len(x)):
        R, t = _kabsch_ref(x[f, idx], x[0, idx])
        np.testing.assert_allclose(T[f, :3, :3], R, atol=1e-12)
        np.testing.assert_allclose(aligned[f], x[f] @ R.T + t, atol=1e-9)


def test_rigid_fit_refuses_bad_input():
    with pytest.raises(InvalidArgumentError, match="n >= 3"):
        rigid_fit(np.zeros((2, 3)), np.zeros((2, 3)))
    bad = np.ones((4, 3))
    bad[2, 1] = np.inf
    with pytest.raises(NonFiniteError):
        rigid_fit(bad, np.ones((4, 3)))
    with pytest.raises(ValueError, match="target"):
        rigid_fit(np.ones((4, 3)), np.ones((5, 3)))


# --- the follow rule of a drag: one implementation for EditSession.drag and the studio ----------------------

def test_follow_rule_is_the_sessions_and_the_studios(tmp_path):
    from cgp.pipeline import follow_handles
    from cgp.studio.session import Folders, StudioSession
    seq = sample.sequence(0, frames=12)
    lay = seq.layout
    a, b = lay.index("mouth_corner_L"), lay.index("mouth_corner_R")
    regions = {lay.regions[a], lay.regions[b]}
    expect = sorted({a, b} | {j for j in range(len(lay)) if lay.regions[j] not in regions})
    np.testing.assert_array_equal(follow_handles(lay, {a: 0, b: 0}, "region"), expect)
    np.testing.assert_array_equal(follow_handles(lay, [a], "face"),
                                  sorted({a} | {lay.index(n) for n in lay.stabilizers}))
    with pytest.raises(InvalidArgumentError, match="follow"):
        follow_handles(lay, [a], "elsewhere")
    # a drag: handles stay exactly (the dragged ones move by their offsets), the free markers of the dragged
    # regions follow the mesh
    s = cgp.EditSession(seq)
    off = np.array([0.0, -2.0, 0.5])
    s.drag(4, {"mouth_corner_L": off, "mouth_corner_R": off}, follow="region")
    moved = s.edit_of(4) - seq.markers[4]
    held = [j for j in expect if j not in (a, b)]
    assert np.all(moved[held] == 0.0)
    np.testing.assert_array_equal(moved[[a, b]], [off, off])
    free = [j for j in range(len(lay)) if j not in expect]
    assert free and np.abs(moved[free]).max() > 1e-3 * np.abs(off).max()
    # the studio's coefficient column is the same rule with a unit offset (its deformer in solve mode)
    studio = StudioSession(seq, Folders([tmp_path]))
    unit = cgp.EditSession(seq)
    unit.drag(4, {"mouth_corner_L": (1.0, 0.0, 0.0)}, follow="region")
    c = studio.coefficients(a, "region")
    # float32 deformer outputs, solve mode vs a factorised basis: equal to float32 rounding
    np.testing.assert_allclose(c, (unit.edit_of(4) - seq.markers[4])[:, 0], rtol=0, atol=1e-6)
    assert np.all(c[[j for j in follow_handles(lay, [a], "region") if j != a]] == 0.0) and c[a] == 1.0
