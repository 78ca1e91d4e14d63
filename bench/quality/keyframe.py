"""Baseline 2: key-frame propagation of the edit displacement over time (the multiresolution / interpolation
family of Kircher & Garland 2006), and the constant-offset special case.

The displacement D_k = edited_k - original_k is known at the N key frames. `multiresolution` carries it to
every frame by multilevel cubic B-spline approximation in time (Lee, Wolberg & Shin 1997, the standard
multiresolution scattered-data interpolator): level 0 has control points every `F` frames (a smooth global
trend), each next level halves the spacing and fits the residual left at the key frames by the MBA rule

    phi_j = sum_k w_kj^2 phi_kj / sum_k w_kj^2,   phi_kj = w_kj r_k / sum_l w_kl^2

(w_kj the cubic B-spline weight of control point j at key k), down to a spacing of `finest` frames (that
level is repeated on the residual until the keys are met, for keys closer than the B-spline support). Coarse
levels give a smooth propagation between far-apart keys, fine levels make the keys exact. Nothing of the face
is used: only time. `constant_offset` adds the mean key displacement to every frame.
"""

from __future__ import annotations

import numpy as np


def bspline_weights(u: np.ndarray) -> np.ndarray:
    """Uniform cubic B-spline basis weights (len(u), 4) at fractional positions u in [0, 1)."""
    u = np.asarray(u, dtype=np.float64)
    return np.stack([(1 - u) ** 3 / 6, (3 * u ** 3 - 6 * u ** 2 + 4) / 6,
                     (-3 * u ** 3 + 3 * u ** 2 + 3 * u + 1) / 6, u ** 3 / 6], axis=1)


def _level(t: np.ndarray, r: np.ndarray, h: float, n_frames: int):
    """One MBA level with control spacing h: control values (n_ctrl, C) fitting residuals r (N, C) at t."""
    n_ctrl = int(np.floor((n_frames - 1) / h)) + 4
    s = t / h
    i = np.minimum(np.floor(s).astype(np.int64), n_ctrl - 4)
    w = bspline_weights(s - i)                               # (N, 4); control points i .. i+3
    wsum = (w * w).sum(1)
    num = np.zeros((n_ctrl, r.shape[1]))
    den = np.zeros(n_ctrl)
    for a in range(4):
        phi = (w[:, a] / wsum)[:, None] * r                  # phi_kj
        np.add.at(num, i + a, (w[:, a] ** 2)[:, None] * phi)
        np.add.at(den, i + a, w[:, a] ** 2)
    ctrl = np.where(den[:, None] > 0, num / np.where(den > 0, den, 1.0)[:, None], 0.0)
    return ctrl


def _evaluate(ctrl: np.ndarray, t: np.ndarray, h: float) -> np.ndarray:
    n_ctrl = len(ctrl)
    s = t / h
    i = np.minimum(np.floor(s).astype(np.int64), n_ctrl - 4)
    w = bspline_weights(s - i)
    return sum(w[:, a:a + 1] * ctrl[i + a] for a in range(4))


def interpolate(keys, values: np.ndarray, n_frames: int, finest: float = 1.0, max_repeats: int = 200) -> np.ndarray:
    """Multilevel B-spline interpolation of values (N, C) at integer frames keys (N,) onto 0..n_frames-1."""
    t_keys = np.asarray(keys, dtype=np.float64)
    vals = np.asarray(values, dtype=np.float64).reshape(len(t_keys), -1)
    t_all = np.arange(n_frames, dtype=np.float64)
    out = np.zeros((n_frames, vals.shape[1]))
    at_keys = np.zeros_like(vals)
    h = float(max(n_frames - 1, 1))
    scale = max(float(np.abs(vals).max()), 1e-300)
    repeats = 0
    while True:
        ctrl = _level(t_keys, vals - at_keys, h, n_frames)
        out += _evaluate(ctrl, t_all, h)
        at_keys += _evaluate(ctrl, t_keys, h)
        if h <= finest:
            # keys closer than 4 control spacings share control points, so one MBA pass at the finest level
            # leaves a residual there: repeat that level on the residual until the keys are met
            repeats += 1
            if np.abs(vals - at_keys).max() <= 1e-10 * scale or repeats >= max_repeats:
                break
        h = max(h / 2.0, finest)
    return out


def multiresolution(original: np.ndarray, keys, edited: np.ndarray, finest: float = 1.0) -> np.ndarray:
    """original (F, M, 3); keys (N,); edited (N, M, 3) -> (F, M, 3): original + propagated displacement."""
    original = np.asarray(original, dtype=np.float64)
    keys = np.asarray(keys, dtype=np.int64)
    D = (np.asarray(edited, dtype=np.float64) - original[keys]).reshape(len(keys), -1)
    disp = interpolate(keys, D, len(original), finest)
    out = original + disp.reshape(original.shape)
    out[keys] = edited
    return out


def constant_offset(original: np.ndarray, keys, edited: np.ndarray) -> np.ndarray:
    """The mean key displacement added to every frame (the edited frames keep their edits)."""
    original = np.asarray(original, dtype=np.float64)
    keys = np.asarray(keys, dtype=np.int64)
    out = original + (np.asarray(edited) - original[keys]).mean(0)[None]
    out[keys] = edited
    return out
