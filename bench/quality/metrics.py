"""Error measures. Marker arrays are (F, M, 3) in mm; RMSE is over markers' 3-D distances:
sqrt(mean_f,m |a - b|^2)."""

from __future__ import annotations

import numpy as np


def rmse(a, b) -> float:
    return float(np.sqrt(np.mean(np.sum((np.asarray(a) - np.asarray(b)) ** 2, axis=-1))))


def per_frame_rmse(a, b) -> np.ndarray:
    return np.sqrt(np.mean(np.sum((np.asarray(a) - np.asarray(b)) ** 2, axis=-1), axis=-1))


def relative(pred, truth, original) -> float:
    """RMSE(pred - truth) / RMSE(truth - original): 0 is perfect, 1 is as bad as not editing."""
    den = rmse(truth, original)
    return rmse(pred, truth) / den if den > 0 else float("nan")


def jitter(x) -> float:
    """Mean squared second difference over time of (F, ...) trajectories."""
    x = np.asarray(x, dtype=np.float64)
    if len(x) < 3:
        return 0.0
    d2 = x[2:] - 2 * x[1:-1] + x[:-2]
    return float(np.mean(np.sum(d2 * d2, axis=-1)))


def jitter_ratio(pred, truth) -> float:
    j = jitter(truth)
    return jitter(pred) / j if j > 0 else float("nan")


def lip_gap(markers, layout) -> np.ndarray:
    up, lo = layout.role("upper_lip_inner"), layout.role("lower_lip_inner")
    m = np.asarray(markers)
    return np.linalg.norm(m[:, up] - m[:, lo], axis=-1)


def lip_sync_error(pred, original, layout) -> float:
    """RMS difference (mm) of the inner-lip opening from the original's, over the given frames."""
    return float(np.sqrt(np.mean((lip_gap(pred, layout) - lip_gap(original, layout)) ** 2)))


def leakage(pred, original, inside: np.ndarray) -> float:
    """RMS marker change outside the `inside` markers (bool (M,)) / RMS change inside."""
    d = np.sum((np.asarray(pred) - np.asarray(original)) ** 2, axis=-1)
    a, b = np.sqrt(d[:, ~inside].mean()), np.sqrt(d[:, inside].mean())
    return float(a / b) if b > 0 else float("nan")


def distance_residual(markers, a, b, target) -> np.ndarray:
    return np.linalg.norm(markers[:, a] - markers[:, b], axis=-1) - target


def rig_residual(markers, rig) -> float:
    """RMS distance (mm) of the markers from the closest face the rig can make (unbounded least-squares
    weights): 0 for any blend of the rig's shapes, larger for a face the rig cannot produce (a distorted one)."""
    mv = rig.marker_vertices
    B = rig.deltas[:, mv, :].reshape(rig.n_shapes, -1).T          # (3M, K)
    R = np.asarray(markers).reshape(len(markers), -1) - rig.neutral[mv].reshape(-1)
    W, *_ = np.linalg.lstsq(B, R.T, rcond=None)
    res = R.T - B @ W
    return float(np.sqrt(np.mean(res.reshape(len(mv), 3, -1).transpose(2, 0, 1).__pow__(2).sum(-1))))


def local_stretch(pred, ref, markers, rest, k: int = 4) -> float:
    """RMS change (mm) of the distances from each of `markers` to its k nearest other markers (in `rest`
    (M, 3)), pred against ref (F, M, 3): how much the constrained markers pull away from their neighbours."""
    rest = np.asarray(rest)
    out = []
    for a in markers:
        d = np.linalg.norm(rest - rest[a], axis=1)
        d[a] = np.inf
        nb = np.argsort(d)[:k]
        dp = np.linalg.norm(pred[:, nb] - pred[:, [a]], axis=-1)
        dr = np.linalg.norm(ref[:, nb] - ref[:, [a]], axis=-1)
        out.append((dp - dr) ** 2)
    return float(np.sqrt(np.mean(out)))
