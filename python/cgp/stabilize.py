"""Head-motion removal: a per-frame rigid (Kabsch) fit of stabiliser markers to a reference frame.

Transforms
----------
`stabilize` returns ``transforms`` as an (F, 4, 4) array of rigid matrices T_f = [[R_f, t_f], [0, 1]] that map
frame f's captured markers onto the reference: ``aligned[f] = markers[f] @ R_f.T + t_f``. `unstabilize`
inverts that (``markers[f] = (aligned[f] - t_f) @ R_f``) and also accepts the pair ``(R (F, 3, 3), t (F, 3))``.
"""

from __future__ import annotations

import numpy as np

from ._arrays import array
from .editor import rigid_fit
from .errors import InvalidArgumentError
from .layout import MarkerLayout


def _markers(markers, name):
    if hasattr(markers, "markers") and not isinstance(markers, np.ndarray):
        markers = markers.markers
    return array(markers, name, (None, None, 3), min_rows=1)


def _stabilizer_indices(stabilizers, layout, n_markers):
    if stabilizers is None:
        if layout is None:
            raise InvalidArgumentError("stabilizers: give marker indices or names, or a layout with stabilizers")
        stabilizers = layout.stabilizers
        if not stabilizers:
            raise InvalidArgumentError("stabilizers: the layout defines none; pass them explicitly")
    if isinstance(stabilizers, str):
        stabilizers = [stabilizers]
    idx = []
    for s in stabilizers:
        if isinstance(s, str):
            if layout is None:
                raise InvalidArgumentError(f"stabilizers: marker name '{s}' needs a layout")
            idx.append(layout.index(s))
        elif isinstance(s, (int, np.integer)) and not isinstance(s, bool):
            if not 0 <= int(s) < n_markers:
                raise InvalidArgumentError(f"stabilizers: marker index {int(s)} is outside [0, {n_markers})")
            idx.append(int(s))
        else:
            raise TypeError(f"stabilizers: {s!r} is neither a marker index nor a name")
    idx = np.array(idx, dtype=np.int64)
    if len(set(idx.tolist())) < 3:
        raise InvalidArgumentError(f"stabilizers: need at least 3 distinct markers, got {len(set(idx.tolist()))}")
    return idx


def kabsch(P: np.ndarray, Q: np.ndarray):
    """The rotation R and translation t minimising sum |R p_i + t - q_i|^2 (P, Q (n, 3)): cgp_rigid_fit in C."""
    return rigid_fit(P, Q)


def stabilize(markers, stabilizers=None, reference=0, layout: MarkerLayout | None = None):
    """Removes rigid head motion. Returns ``(aligned (F, M, 3), transforms (F, 4, 4))`` (see module doc).

    stabilizers: marker indices, or names when `layout` is given; None uses `layout.stabilizers`. At least
    3 distinct, non-collinear markers. reference: the frame index whose stabilisers the others are fitted to,
    or an (M, 3) array of reference positions.
    """
    x = _markers(markers, "markers")
    F, M, _ = x.shape
    if layout is not None:
        if not isinstance(layout, MarkerLayout):
            raise TypeError("layout must be a cgp.MarkerLayout")
        if len(layout) != M:
            raise InvalidArgumentError(f"markers has {M} markers per frame but the layout has {len(layout)}")
    idx = _stabilizer_indices(stabilizers, layout, M)
    if isinstance(reference, (int, np.integer)) and not isinstance(reference, bool):
        if not -F <= int(reference) < F:
            raise InvalidArgumentError(f"reference = {reference} is outside the {F} frames")
        ref = x[int(reference)]
    else:
        ref = _markers(np.asarray(reference)[None], "reference")[0]
        if ref.shape != (M, 3):
            raise InvalidArgumentError(f"reference must be a frame index or an ({M}, 3) array, got {ref.shape}")
    Q = ref[idx]
    Qc = Q - Q.mean(axis=0)
    spread = np.abs(Qc).max()  # the tolerance is relative to the stabilisers' own spread: unit-free
    if not spread > 0 or np.linalg.matrix_rank(Qc, tol=1e-9 * spread) < 2:
        raise InvalidArgumentError("stabilizers: the reference positions are collinear; a rotation is undefined")
    T = np.zeros((F, 4, 4))
    aligned = np.empty_like(x)
    for f in range(F):
        R, t = kabsch(x[f, idx], Q)
        T[f, :3, :3] = R
        T[f, :3, 3] = t
        T[f, 3, 3] = 1.0
        aligned[f] = x[f] @ R.T + t
    return aligned, T


def unstabilize(aligned, transforms):
    """Puts head motion back: the inverse of `stabilize`. transforms (F, 4, 4) or (R (F, 3, 3), t (F, 3))."""
    a = _markers(aligned, "aligned")
    F = a.shape[0]
    if isinstance(transforms, tuple):
        if len(transforms) != 2:
            raise InvalidArgumentError("transforms: expected (R (F, 3, 3), t (F, 3)) or an (F, 4, 4) array")
        R = array(transforms[0], "transforms[0] (R)", (F, 3, 3))
        t = array(transforms[1], "transforms[1] (t)", (F, 3))
    else:
        T = array(transforms, "transforms", (F, 4, 4))
        R, t = T[:, :3, :3], T[:, :3, 3]
    return np.einsum("fmj,fjk->fmk", a - t[:, None, :], R)
