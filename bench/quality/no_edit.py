"""Baseline 1: no edit. Every frame keeps the original markers (edited frames get their edits)."""

from __future__ import annotations

import numpy as np


def predict(original: np.ndarray, keys, edited: np.ndarray) -> np.ndarray:
    """original (F, M, 3), keys (N,), edited (N, M, 3) -> (F, M, 3): the original with the edits pasted in."""
    out = np.array(original, dtype=np.float64, copy=True)
    out[np.asarray(keys, dtype=np.int64)] = edited
    return out
