"""Method 6: libcgp itself, through cgp.EditSession: the default (identity-mean GP, delta decode, basis
augmented with the edited frames, ARD chosen by leave-one-out) and the paper's zero-mean GP (mean="zero").
A region model fitted once per sequence is passed in (EditSession would fit the same one itself)."""

from __future__ import annotations

import time
import warnings

import cgp


def fit_model(sequence: cgp.Sequence) -> cgp.RegionModel:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return cgp.RegionModel.fit(sequence.markers, sequence.layout, fps=sequence.fps)


def run(sequence, keys, edited, constraints=(), mean="identity", model=None, session=None, space="auto"):
    """Edit `keys` to `edited`, learn, apply; returns (cgp.Result, style, seconds). space: how a rig
    sequence's weights are made (EditSession.apply; "auto" here, the lowest leave-one-out error)."""
    t0 = time.perf_counter()
    s = session if session is not None else cgp.EditSession(sequence, region_model=model)
    for f, m in zip(keys, edited):
        s.edit(int(f), m)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        style = s.learn(mean=mean)
        result = s.apply(list(constraints), space=space)
    return result, style, time.perf_counter() - t0
