"""Issue 14, second pass: numerics that Python used to compute again in numpy now run in C. The numpy formulas
live here, as the references the C results are checked against."""
import numpy as np
import pytest

import cgp
from cgp import sample
from cgp.errors import InvalidArgumentError, NonFiniteError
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
    np.testing.assert_allclose(K, _kernel_ref(A, B, ell, 2.0), rtol=1e-14, atol=0)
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

