"""Expressing one face's motion on another face with the same marker layout (paper section 4.2, Fig. 6).

A style is learnt in the feature space of its source face. To apply it to a sequence of another face:

1. Both faces are compared at their neutral frames. The target neutral is aligned to the source neutral by a
   similarity transform (rotation R, uniform scale s, translation; Umeyama's least-squares fit over all
   markers).
2. Per region r, the remaining size difference is a scale k_r: the RMS distance of the region's markers from
   their centroid on the source neutral, over the same on the aligned target neutral.
3. Target motion relative to its neutral, m - n_t, is carried over as n_s + k_r * s * R (m - n_t) for the
   markers of region r: the source face making the target's expression.
4. The style predicts an edit delta (M, 3) on that source-face motion; it is re-expressed on the target as
   R^T delta / (s * k_r) and added to the target's own markers.

For the source face itself this mapping is the identity (R = I, s = 1, k_r = 1).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .editor import similarity_fit as _c_similarity_fit
from .errors import InvalidArgumentError


def similarity_fit(source: np.ndarray, target: np.ndarray):
    """(R, s, t) minimising |s R source_i + t - target_i|^2 (Umeyama 1991); source, target (N, 3). Computed in
    C (cgp_similarity_fit, the fit the editor's retarget runs); the numpy formula is the tests' reference."""
    source = np.asarray(source, dtype=np.float64)
    target = np.asarray(target, dtype=np.float64)
    if source.shape != target.shape or source.ndim != 2 or source.shape[1] != 3 or source.shape[0] < 3:
        raise InvalidArgumentError(f"similarity_fit needs two (N >= 3, 3) point sets, got {source.shape} "
                                   f"and {target.shape}")
    return _c_similarity_fit(source, target)


@dataclass
class Retarget:
    """The map from a target face's motion to the source face of a style, and back for edits."""

    source_neutral: np.ndarray   # (M, 3)
    target_neutral: np.ndarray   # (M, 3)
    rotation: np.ndarray         # (3, 3): target frame -> source frame
    scale: float                 # uniform scale target -> source
    marker_scale: np.ndarray     # (M,) k_r of each marker's region

    @classmethod
    def between(cls, source_neutral, target_neutral, marker_regions) -> "Retarget":
        """marker_regions: (M,) region index per marker (regions scale separately)."""
        src = np.asarray(source_neutral, dtype=np.float64)
        tgt = np.asarray(target_neutral, dtype=np.float64)
        if src.shape != tgt.shape:
            raise InvalidArgumentError(f"the target face has {tgt.shape[0]} markers, the style's source face "
                                       f"{src.shape[0]}: a style applies only to the same marker layout")
        if np.array_equal(src, tgt):
            return cls(src, tgt, np.eye(3), 1.0, np.ones(len(src)))
        R, s, t = similarity_fit(tgt, src)
        aligned = s * tgt @ R.T + t
        regions = np.asarray(marker_regions)
        k = np.ones(len(src))
        for r in np.unique(regions):
            idx = np.flatnonzero(regions == r)
            if len(idx) < 2:
                continue
            rs = np.sqrt(((src[idx] - src[idx].mean(0)) ** 2).sum(1).mean())
            rt = np.sqrt(((aligned[idx] - aligned[idx].mean(0)) ** 2).sum(1).mean())
            if rt > 0 and rs > 0:
                k[idx] = rs / rt
        return cls(src, tgt, R, s, k)

    @property
    def is_identity(self) -> bool:
        return (np.array_equal(self.source_neutral, self.target_neutral) and self.scale == 1.0
                and np.array_equal(self.rotation, np.eye(3)) and np.all(self.marker_scale == 1.0))

    def to_source(self, markers: np.ndarray) -> np.ndarray:
        """Target markers (F, M, 3) -> the source face making the same motion."""
        if self.is_identity:
            return np.asarray(markers, dtype=np.float64)
        motion = (np.asarray(markers, dtype=np.float64) - self.target_neutral) @ self.rotation.T
        return self.source_neutral + (self.scale * self.marker_scale)[:, None] * motion

    def edit_to_target(self, delta: np.ndarray) -> np.ndarray:
        """An edit (F, M, 3) on the source face -> the same edit on the target face."""
        if self.is_identity:
            return delta
        return (delta / (self.scale * self.marker_scale)[:, None]) @ self.rotation
