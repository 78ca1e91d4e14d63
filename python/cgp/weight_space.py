"""Edited rig weights of an EditSession on a rig sequence (issue 15): in which space to edit.

- "markers": the marker-space edit (EditSession.apply), its markers solved back to weights by the C inverse
  rig (bounded least squares, cgp_rig_solve_sequence).
- "weights": a GP learnt and applied in weight space directly (Eq. 1-3 with the identity mean, the C GP): from
  the key frames' input weights to their edited weights (the edited markers solved by the inverse rig), the
  isotropic or the ARD kernel, whichever has the lower leave-one-out error; clipped to the rig's bounds.
- "both": the marker-space edit's markers solved toward the weight-space prediction as a prior
  (cgp_rig_solve_sequence_toward with weight PRIOR_WEIGHT): the markers fix the weight directions the rig
  resolves at the markers, the prior the rest (shapes the markers barely tell apart, e.g. mouthPucker and
  mouthFunnel at 90 markers).
- "auto": the one of the three with the lowest leave-one-out error of the key frames' edited weights,
  computed from the C GP's closed-form leave-one-out residuals (cgp_gp_loo_residuals, Rasmussen & Williams
  Eq. 5.12): for the weight space directly; for the marker space the style GP's residuals decoded to markers
  (the region model's decode is affine) and solved by the inverse rig; for "both" those two combined as
  above. Constraints are left out of the estimate (they act on every frame alike).
The maths is all in C (GP, leave-one-out, inverse rig); this module only chooses and composes.
"""

from __future__ import annotations

import warnings

import numpy as np

from .errors import Error, InvalidArgumentError

SPACES = ("auto", "markers", "weights", "both")
#: mu of the "both" solve: the prior's pull relative to the rig's mean squared shape norm at the markers (unit-
#: free). Measured on the quality harness's three tracks (bench/quality, 20 key frames): 0.3-3 within 0.01 of
#: each other in held-out weight error; 1 the best on the hardest case (ICT + FACEGOOD, exaggerate_open).
PRIOR_WEIGHT = 1.0
#: fewer key frames than this: no leave-one-out estimate worth the name, "auto" keeps the marker space
MIN_KEYS_AUTO = 4


def check_space(space) -> str:
    if space not in SPACES:
        raise InvalidArgumentError(f"space must be one of {list(SPACES)}, got {space!r}")
    return space


def _rms(x) -> float:
    return float(np.sqrt(np.mean(np.square(x)))) if np.size(x) else 0.0


def _weight_gp(S, T):
    """The weight-space GP (identity mean), isotropic or ARD by leave-one-out as EditSession.learn."""
    from .gp import GaussianProcess
    fits = []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for ard in (False, True):
            gp = GaussianProcess(mean="identity", ard=ard).fit(S, T)
            fits.append((_rms(gp.loo_residuals()), ard, gp))
    return fits[1] if fits[1][0] < fits[0][0] * (1.0 - 1e-6) else fits[0]


def edited_weights(session, result, space: str, threads: int = 0) -> None:
    """Set result.weights (F, K) and result.report["rig_residual"] / ["weight_space"] for a session on a rig
    sequence (see the module doc); result.markers stays the marker-space edit."""
    space = check_space(space)
    seq = session.sequence
    rig = seq.rig
    frames = np.array(sorted(session._edits), dtype=np.int64)
    inv = rig._inverse()
    lo, hi = rig._bounds((0.0, 1.0))
    W_markers, rep = rig.solve_weights(result.markers, threads=threads, return_report=True)
    info = {"space": "markers", "requested": space}
    if space == "markers" or seq.weights is None or len(frames) == 0 or (space == "auto" and len(frames) < MIN_KEYS_AUTO):
        result.weights = W_markers
        result.report["rig_residual"] = rep["rig_residual"]
        result.report["weight_space"] = info
        return
    W_in = np.asarray(seq.weights, dtype=np.float64)
    edited = np.stack([session._edits[int(f)] for f in frames])
    W_keys = rig.solve_weights(edited, threads=threads)  # the key frames' edited weights
    try:
        loo_w, ard, gp = _weight_gp(W_in[frames], W_keys)
    except Error as e:
        if space != "auto":
            raise
        # e.g. key frames with identical input weights: no weight-space model, the marker space stands
        result.weights = W_markers
        result.report["rig_residual"] = rep["rig_residual"]
        result.report["weight_space"] = dict(info, note=f"weight-space GP not fitted: {e}")
        return
    prior = np.clip(gp.predict(W_in)[0], lo, hi)
    info.update(weight_gp_ard=bool(ard))
    candidates = {"markers": lambda: (W_markers, rep),
                  "weights": lambda: (prior, None),
                  "both": lambda: inv.solve_toward(result.markers, prior, PRIOR_WEIGHT, 0.0, threads)}
    if space == "auto":
        loo = _loo_errors(session, inv, edited, W_keys, gp, lo, hi, threads)
        info["loo_error"] = loo
        space = min(SPACES[1:], key=lambda s: (loo[s], SPACES.index(s)))  # ties: the simpler space
    W, rep2 = candidates[space]()
    info["space"] = space
    if rep2 is None:  # the markers these weights leave, against the marker-space edit
        rep2 = {"rig_residual": np.sqrt(np.mean((rig.markers(W) - result.markers) ** 2, axis=(1, 2)) * 3)}
    result.weights = W
    result.report["rig_residual"] = rep2["rig_residual"]
    result.report["weight_space"] = info


def _loo_errors(session, inv, edited, W_keys, gp_w, lo, hi, threads) -> dict:
    """RMS leave-one-out error of the key frames' edited weights for each space (see the module doc)."""
    n = len(W_keys)
    loo_pred_w = np.clip(W_keys - gp_w.loo_residuals(), lo, hi)
    style = session.style
    r = style.gp.loo_residuals()                        # (n, d): the style GP's, in its feature space
    _, J = style.region_model.decode_affine()           # decode(y) = offset + J y
    loo_markers = edited - (r @ np.asarray(J).T).reshape(edited.shape)
    W_m = inv.solve(loo_markers, 0.0, 0.0, 0, threads)[0]
    W_b = inv.solve_toward(loo_markers, loo_pred_w, PRIOR_WEIGHT, 0.0, threads)[0]
    return {"markers": _rms(W_m - W_keys), "weights": _rms(loo_pred_w - W_keys), "both": _rms(W_b - W_keys),
            "n_keys": n}
