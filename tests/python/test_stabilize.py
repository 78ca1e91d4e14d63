"""cgp.stabilize / cgp.unstabilize: recover a known rigid head motion; inverse; names, layouts, bad input."""
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import cgp
from cgp.errors import InvalidArgumentError, NonFiniteError


def moving_head(rng, F=50, noise=0.0):
    layout = cgp.MarkerLayout.default()
    M = len(layout)
    face = rng.normal(size=(M, 3)) * 40
    X = np.repeat(face[None], F, axis=0)
    stab = layout.indices(layout.stabilizers)
    free = np.setdiff1d(np.arange(M), stab)
    X[:, free] += rng.normal(size=(F, len(free), 3)) * 3  # expression: everything but the stabilisers moves
    X[0] = face
    Rs = Rotation.from_rotvec(rng.normal(size=(F, 3)) * 0.2)
    Rs = Rotation.concatenate([Rotation.identity(), Rs[1:]])
    ts = rng.normal(size=(F, 3)) * 10
    ts[0] = 0
    captured = np.einsum("fij,fmj->fmi", Rs.as_matrix(), X) + ts[:, None, :]
    captured += noise * rng.normal(size=captured.shape)
    return captured, X, Rs, ts, layout


def test_recovers_a_known_rigid_motion(rng):
    captured, X, Rs, ts, layout = moving_head(rng)
    aligned, T = cgp.stabilize(captured, layout=layout)  # the layout's stabilisers by default
    assert T.shape == (len(X), 4, 4)
    np.testing.assert_allclose(aligned, X, atol=1e-9)
    # T_f undoes the head motion: its rotation is R_f^T
    err = (Rotation.from_matrix(T[:, :3, :3]) * Rs).magnitude()
    assert err.max() <= 1e-9
    np.testing.assert_allclose(T[:, 3], np.tile([0, 0, 0, 1.0], (len(X), 1)))
    np.testing.assert_allclose(cgp.unstabilize(aligned, T), captured, atol=1e-9)
    np.testing.assert_allclose(cgp.unstabilize(aligned, (T[:, :3, :3], T[:, :3, 3])), captured, atol=1e-9)


def test_names_indices_and_reference(rng):
    captured, X, Rs, ts, layout = moving_head(rng)
    names = list(layout.stabilizers)
    a1, _ = cgp.stabilize(captured, names, layout=layout)
    a2, _ = cgp.stabilize(captured, layout.indices(names))
    np.testing.assert_array_equal(a1, a2)
    a3, T3 = cgp.stabilize(captured, names, reference=3, layout=layout)
    np.testing.assert_allclose(a3[:, layout.indices(names)],
                               np.repeat(captured[3][layout.indices(names)][None], len(X), 0), atol=1e-9)
    np.testing.assert_allclose(T3[3], np.eye(4), atol=1e-12)


def test_noise_gives_a_small_error(rng):
    captured, X, Rs, ts, layout = moving_head(rng, noise=0.01)
    aligned, T = cgp.stabilize(captured, layout=layout)
    err = (Rotation.from_matrix(T[:, :3, :3]) * Rs).magnitude()
    assert err.max() < 5e-3


def test_bad_input(rng):
    captured, X, Rs, ts, layout = moving_head(rng, F=3)
    with pytest.raises(InvalidArgumentError, match="at least 3"):
        cgp.stabilize(captured, [0, 1])
    with pytest.raises(InvalidArgumentError, match="needs a layout"):
        cgp.stabilize(captured, ["temple_L", "temple_R", "nose_tip"])
    with pytest.raises(InvalidArgumentError, match="stabilizers"):
        cgp.stabilize(captured)
    with pytest.raises(InvalidArgumentError, match="outside"):
        cgp.stabilize(captured, [0, 1, 500])
    with pytest.raises(InvalidArgumentError, match="unknown marker"):
        cgp.stabilize(captured, ["nope", "temple_L", "temple_R"], layout=layout)
    with pytest.raises(InvalidArgumentError, match="reference"):
        cgp.stabilize(captured, [0, 1, 2], reference=7)
    with pytest.raises(InvalidArgumentError, match="markers"):
        cgp.stabilize(captured[0], [0, 1, 2])
    bad = captured.copy()
    bad[1, 4, 0] = np.inf
    with pytest.raises(NonFiniteError, match="markers"):
        cgp.stabilize(bad, [0, 1, 2])
    line = np.zeros((2, 5, 3))
    line[:, :, 0] = np.arange(5)
    with pytest.raises(InvalidArgumentError, match="collinear"):
        cgp.stabilize(line, [0, 1, 2])
    with pytest.raises(InvalidArgumentError, match="transforms"):
        cgp.unstabilize(captured, np.zeros((2, 4, 4)))
    with pytest.raises(TypeError, match="stabilizers"):
        cgp.stabilize(captured, [0, 1, 2.5])
