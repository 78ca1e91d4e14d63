"""Edited rig weights on a rig sequence (issue 15): in which space to edit. THE place the default is decided.

A sequence made from a weight track (``sequence.rig`` and ``sequence.weights`` set, e.g. ``Rig.sequence`` or
``cgp.load_sequence(..., rig=...)``) gives edited weights ``result.weights`` (F, K). Three ways to make them,
all run by the C editor's weights path (cgp_editor_edit_sequence_weights, cgp_editor_set_weight_space):

- "markers": the marker-space edit's markers solved back to weights by the C inverse rig (bounded least
  squares, as ``Rig.solve_weights``: warm starts from frame to frame in chunks of 64 frames).
- "weights": a GP learnt in weight space (Eq. 1-3, the C GP) on the key frames' input weights w and their edited
  weights w' (the edited markers solved by the inverse rig), isotropic or ARD kernel by the lower leave-one-out
  error; its prediction at each frame's input weights, clipped to the rig's bounds. Two parametrisations
  (CGP_WEIGHT_MODEL_*), chosen by leave-one-out with the space: "additive", the GP of w' with the identity mean
  function; "gain", the GP of the relative edit (w' - w) / max(|w|, GAIN_FLOOR) with the zero mean function,
  w' = w + max(|w|, GAIN_FLOOR) U(w): a style that scales weights by a function of a few inputs (e.g. the mouth
  by the jaw) is smooth in them as a gain, a product of two inputs as an edit.
- "both": the marker-space edit's markers solved toward the weight-space prediction as a prior (weight mu,
  chosen from PRIOR_WEIGHTS by the same leave-one-out error, PRIOR_WEIGHT without one): the markers fix the
  weight directions the rig resolves at the markers, the prior the rest (shapes the markers barely tell
  apart, e.g. mouthPucker and mouthFunnel at 90 markers); how hard to pull depends on how good the prior is
  against how good the edited markers are, which only the key frames can tell.
- "auto": the one of the three with the lowest leave-one-out error of the key frames' edited weights, from the
  C GP's closed-form leave-one-out residuals (cgp_gp_loo_residuals, Rasmussen & Williams Eq. 5.12): for the
  weight space directly; for the marker space the style GP's residuals decoded to markers (the region model's
  decode is affine) and solved by the inverse rig; for "both" those two combined as above; each of "weights"
  and "both" with either parametrisation (five candidates). Constraints are left out of the estimate (they act
  on every frame alike). Fewer than MIN_KEYS_AUTO key frames: "markers".

The default, everywhere: ``EditSession.learn(space=None)`` on a rig sequence means DEFAULT_SPACE ("auto":
better than "markers" on 8 of 9 (data, style) pairs of bench/results/quality.md, never worse than the best
space by more than the table's last line says); learning always fits the weight-space GP when it can, saves
it with the space chosen in the style file (the 'WSPC' section), and ``EditSession.apply(space=None)``,
``StyleModel.apply(space=None)``, the studio, the command line and an engine's cgp_editor (its default
CGP_WEIGHT_SPACE_STYLE) all edit in that saved space, so their sequence calls give bit-identical weights (an
engine's frame-by-frame calls reach the same KKT points: cgp.h, cgp_editor_set_rig). Passing a space to
``apply`` overrides it for that call ("auto": the choice made when learning). A style learnt without a rig
(or a file from before the section) has no weight-space model: "markers".
The maths is all in C (GP, leave-one-out, inverse rig, the weights path); this module only chooses.
"""

from __future__ import annotations

import warnings

import numpy as np

from .errors import Error, InvalidArgumentError
from .gp import GaussianProcess

SPACES = ("auto", "markers", "weights", "both")
#: the one default of `space` (see the module doc)
DEFAULT_SPACE = "auto"
#: the C editor's codes (CGP_WEIGHT_SPACE_*)
SPACE_CODES = {"markers": 0, "weights": 1, "both": 2}
#: the weight-space GP's parametrisations (CGP_WEIGHT_MODEL_*)
MODEL_CODES = {"additive": 0, "gain": 1}
#: the gain model's floor f (a weight: rig weights are unit-free, and 0.05 of the default [0, 1] range keeps
#: the relative edit of a weight near 0, where it is undefined, an additive edit of that scale)
GAIN_FLOOR = 0.05
#: mu of the "both" solve: the prior's pull relative to the rig's mean squared shape norm at the markers (unit-
#: free); the default when there is no leave-one-out estimate (fewer than MIN_KEYS_AUTO key frames) and the C
#: default (CGP_WEIGHT_PRIOR_DEFAULT). 1 is the best on the hardest case of the quality harness (ICT +
#: FACEGOOD, exaggerate_open).
PRIOR_WEIGHT = 1.0
#: the mu "both" chooses from by leave-one-out (per parametrisation; ties: the earlier, PRIOR_WEIGHT first).
#: Measured (bench/quality, 20 key frames, 9 (data, style) pairs): picks 3 on Face Cap brows_with_jaw (held-out
#: weight error 0.102 -> 0.080), 1 elsewhere or a space without the prior; never worse held out than mu = 1.
PRIOR_WEIGHTS = (PRIOR_WEIGHT, 0.1, 0.3, 3.0, 10.0)
#: fewer key frames than this: no leave-one-out estimate worth the name, "auto" keeps the marker space
MIN_KEYS_AUTO = 4


def check_space(space, allow_none: bool = True):
    if space is None and allow_none:
        return None
    if space not in SPACES:
        raise InvalidArgumentError(f"space must be one of {list(SPACES)}" + (" or None" if allow_none else "")
                                   + f", got {space!r}")
    return space


def is_rig_sequence(sequence) -> bool:
    """A sequence made from a rig's weights, with the rig's markers."""
    rig = getattr(sequence, "rig", None)
    return (rig is not None and getattr(sequence, "weights", None) is not None and rig.marker_vertices is not None
            and sequence.markers.shape[1] == len(rig.marker_vertices))


def _rms(x) -> float:
    return float(np.sqrt(np.mean(np.square(x)))) if np.size(x) else 0.0


def _weight_gp(S, T, mean="identity"):
    """The weight-space GP, isotropic or ARD by leave-one-out as EditSession.learn."""
    fits = []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for ard in (False, True):
            gp = GaussianProcess(mean=mean, ard=ard).fit(S, T)
            fits.append((_rms(gp.loo_residuals()), ard, gp))
    return fits[1] if fits[1][0] < fits[0][0] * (1.0 - 1e-6) else fits[0]


def gain_scale(W):
    """max(|w|, GAIN_FLOOR): the gain model's scale of each weight (as the C editor's)."""
    return np.maximum(np.abs(W), GAIN_FLOOR)


def _fit_models(W_in_keys, W_keys):
    """{model: (ard, gp, LOO-predicted edited weights before clipping)} for the two parametrisations."""
    out = {}
    _, ard, gp = _weight_gp(W_in_keys, W_keys, "identity")
    out["additive"] = (ard, gp, W_keys - gp.loo_residuals())
    sc = gain_scale(W_in_keys)
    R = (W_keys - W_in_keys) / sc
    _, ard, gp = _weight_gp(W_in_keys, R, "zero")
    out["gain"] = (ard, gp, W_in_keys + sc * (R - gp.loo_residuals()))
    return out


def learn(style, sequence, frames, edited, space, threads: int = 0, model: str | None = None) -> None:
    """Give `style` (just learnt on `sequence`'s key `frames` with their `edited` markers) its weight-space model
    when `sequence` is a rig sequence: the weight GP, the leave-one-out errors of the spaces and models and the
    space and model chosen (`space`, None = DEFAULT_SPACE; "auto" resolved here; `model` None: the lower
    leave-one-out error for that space, or "additive" / "gain"). Sets style.weight_* (saved with the style)."""
    space = check_space(space) or DEFAULT_SPACE
    if model is not None and model not in MODEL_CODES:
        raise InvalidArgumentError(f"model must be None or one of {list(MODEL_CODES)}, got {model!r}")
    if not is_rig_sequence(sequence):
        return
    rig = sequence.rig
    inv = rig._inverse()
    lo, hi = rig._bounds((0.0, 1.0))
    W_in = np.asarray(sequence.weights, dtype=np.float64)
    W_keys = rig.solve_weights(edited, threads=threads)  # the key frames' edited weights
    info = {"requested": space}
    try:
        fits = _fit_models(W_in[frames], W_keys)
    except Error as e:  # e.g. key frames with identical input weights: no weight-space model
        if space not in ("auto", "markers"):
            raise
        style._set_weight_space(None, "markers", list(rig.names), dict(info, note=f"weight-space GP not fitted: {e}"))
        return
    models = [model] if model is not None else list(MODEL_CODES)
    loo = None
    if len(frames) >= MIN_KEYS_AUTO:
        loo = _loo_errors(style, inv, edited, W_keys, fits, lo, hi, threads)
        info["loo_error"] = loo
    # the candidates (space, model) in order of simplicity (ties: the earlier)
    cands = [("markers", None)] + [(sp, m) for sp in ("weights", "both") for m in models]
    if space != "auto":
        cands = [c for c in cands if c[0] == space] or [("markers", None)]
    if loo is None:
        space, chosen = ("markers", None) if space == "auto" else cands[0]
    else:
        space, chosen = min(cands, key=lambda c: loo[c[0] if c[1] is None else f"{c[0]}_{c[1]}"])
    if chosen is None:  # the marker space: keep the model whose weight-space prediction is better, for overrides
        chosen = models[0] if loo is None else min(models, key=lambda m: loo[f"weights_{m}"])
    ard, gp, _ = fits[chosen]
    prior = PRIOR_WEIGHT if loo is None else loo["prior_weight"][chosen]
    info.update(weight_model=chosen, weight_gp_ard=bool(ard), weight_prior=prior)
    style._set_weight_space(gp, space, list(rig.names), info, model=chosen, prior=prior)


def _loo_errors(style, inv, edited, W_keys, fits, lo, hi, threads) -> dict:
    """RMS leave-one-out error of the key frames' edited weights for each space and model (see the module
    doc): "markers", "weights_<model>", "both_<model>" (at the best mu of PRIOR_WEIGHTS, in "prior_weight";
    every mu's in "both_<model>_by_prior"), and "weights" / "both" for the better model."""
    r = style.gp.loo_residuals()                        # (n, d): the style GP's, in its feature space
    _, J = style.region_model.decode_affine()           # decode(y) = offset + J y
    loo_markers = edited - (r @ np.asarray(J).T).reshape(edited.shape)
    W_m = inv.solve(loo_markers, 0.0, 0.0, 0, threads)[0]
    out = {"markers": _rms(W_m - W_keys), "n_keys": int(len(W_keys)), "prior_weight": {}}
    for m, (_, _, pred) in fits.items():
        loo_pred_w = np.clip(pred, lo, hi)
        out[f"weights_{m}"] = _rms(loo_pred_w - W_keys)
        by_mu = {mu: _rms(inv.solve_toward(loo_markers, loo_pred_w, mu, 0.0, threads)[0] - W_keys)
                 for mu in PRIOR_WEIGHTS}
        mu = min(by_mu, key=by_mu.get)  # dicts keep PRIOR_WEIGHTS' order: ties go to the earlier
        out[f"both_{m}"], out["prior_weight"][m] = by_mu[mu], mu
        out[f"both_{m}_by_prior"] = {str(k): v for k, v in by_mu.items()}
    for sp in ("weights", "both"):
        out[sp] = min(out[f"{sp}_{m}"] for m in fits)
    return out


def resolve(style, sequence, space) -> tuple[str, str | None]:
    """(the space an apply of `style` to rig sequence `sequence` edits in, a note when it is not the one asked
    for). space None: the style's saved one; "auto": the choice made when learning."""
    space = check_space(space)
    rig_names = list(sequence.rig.names)
    has_model = style.weight_gp is not None and style.weight_shapes == rig_names
    if space is None:
        if style.weight_space != "markers" and not has_model:
            return "markers", ("the style's weight-space model is for another rig's shapes" if style.weight_gp
                               is not None else "the style has no weight-space model")
        return style.weight_space, None
    if space == "auto":
        return (style.weight_space if has_model else "markers"), None
    if space != "markers" and not has_model:
        why = ("its weight-space model is for another rig's shapes" if style.weight_gp is not None else
               "it has no weight-space model (learnt without a rig, or saved before styles kept one)")
        raise InvalidArgumentError(f"space={space!r} needs the style's weight-space GP for this rig, but {why}")
    return space, None
