"""Baseline 4: global ICA instead of region ICA (the paper's Fig. 3), with the same GP and constraints.

A cgp.RegionModel fitted with mode="global" (one region holding every marker, PCA + FastICA on the whole
face) is given to a cgp.EditSession, which then learns and applies exactly as libcgp's default does (GP
settings, augmentation with the edited frames, delta decode, constraints). Only the feature space differs. A
`Regions` constraint cannot restrict such a model to part of the face: its only region is "global".
"""

from __future__ import annotations

import warnings

import cgp


def fit_model(sequence: cgp.Sequence) -> cgp.RegionModel:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return cgp.RegionModel.fit(sequence.markers, sequence.layout, mode="global", fps=sequence.fps)


def session(sequence: cgp.Sequence, model: cgp.RegionModel | None = None) -> cgp.EditSession:
    return cgp.EditSession(sequence, region_model=model if model is not None else fit_model(sequence))
