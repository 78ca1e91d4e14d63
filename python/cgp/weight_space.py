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
  by the jaw) is smooth in them as a gain, a product of two inputs as an edit. And two low-rank ones
  (CGP_WEIGHT_MODEL_LOWRANK_*): the key frames' edits of all K shapes factorised in C (cgp_weight_factor) as
  one shared latent curve times per-shape loadings, "lowrank_additive" (w' = w + A u) or "lowrank_gain"
  (w' = w + w A u), an edited weight at its bound counted as censored; the curve u a zero-mean GP with the
  Matern 5/2 kernel (LOWRANK_KERNEL) of the few input weights (at most LOWRANK_MAX_INPUTS) that lower its
  leave-one-out error most, chosen greedily. A style is usually a few such curves (the mouth scaled by the
  jaw's opening; the brows raised with it; a constant frown), which 20 key frames pin down where one GP per
  shape cannot: on ICT + FACEGOOD exaggerate_open the held-out weight error drops from 0.23 to 0.09.
- "both": the marker-space edit's markers solved toward the weight-space prediction as a prior (weight mu,
  chosen from PRIOR_WEIGHTS by the same leave-one-out error, PRIOR_WEIGHT without one): the markers fix the
  weight directions the rig resolves at the markers, the prior the rest (shapes the markers barely tell
  apart, e.g. mouthPucker and mouthFunnel at 90 markers); how hard to pull depends on how good the prior is
  against how good the edited markers are, which only the key frames can tell.
- "auto": the one of the three with the lowest leave-one-out error of the key frames' edited weights, from the
  C GP's closed-form leave-one-out residuals (cgp_gp_loo_residuals, Rasmussen & Williams Eq. 5.12): for the
  weight space directly; for the marker space the style GP's residuals decoded to markers (the region model's
  decode is affine) and solved by the inverse rig; for "both" those two combined as above; each of "weights"
  and "both" with any of the four parametrisations (nine candidates). The low-rank models' estimate is a
  nested leave-one-out (factorisation, choice of inputs and fit redone without each key frame): a closed-form
  one would not count the choice of inputs, and picked them where they then failed. Constraints are left out
  of the estimate (they act on every frame alike). Fewer than MIN_KEYS_AUTO key frames: "markers"; the
  low-rank models need more than MIN_KEYS_AUTO.

The default, everywhere: ``EditSession.learn(space=None)`` on a rig sequence means DEFAULT_SPACE ("auto":
better than "markers" on 9 of 9 (data, style) pairs of bench/results/quality.md, never worse than the best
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

from . import _cgp
from .errors import Error, InvalidArgumentError
from .gp import GaussianProcess

SPACES = ("auto", "markers", "weights", "both")
#: the one default of `space` (see the module doc)
DEFAULT_SPACE = "auto"
#: the C editor's codes (CGP_WEIGHT_SPACE_*)
SPACE_CODES = {"markers": 0, "weights": 1, "both": 2}
#: the weight-space GP's parametrisations (CGP_WEIGHT_MODEL_*)
MODEL_CODES = {"additive": 0, "gain": 1, "lowrank_additive": 2, "lowrank_gain": 3}
LOWRANK_MODELS = ("lowrank_additive", "lowrank_gain")
#: the low-rank models' rank: one shared curve (rank 2 was worse held out on every pair of bench/quality)
LOWRANK_RANK = 1
#: at most this many input weights feed a low-rank model's GP, each one lowering its leave-one-out error by at
#: least LOWRANK_MIN_GAIN (relative)
LOWRANK_MAX_INPUTS = 4
LOWRANK_MIN_GAIN = 0.03
#: the low-rank curve's kernel: an animator's curve often has a sharp onset (a smoothstep of the jaw), which the
#: squared exponential rings around (held-out 0.14 against 0.08 on ICT + FACEGOOD exaggerate_open)
LOWRANK_KERNEL = "matern52"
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


class LowRankModel:
    """A low-rank weight model (CGP_WEIGHT_MODEL_LOWRANK_*): the GP `gp` of the input weights `inputs` (d,
    increasing) to one latent value per rank, and the loadings (K, rank). `predict` is the C editor's formula
    (editor.c, weight_space_prior), for choosing only: edited weights are made in C."""

    def __init__(self, model: str, inputs, loadings, gp):
        self.model, self.inputs, self.loadings, self.gp = model, np.asarray(inputs, np.int64), loadings, gp

    def predict(self, W):
        W = np.asarray(W, dtype=np.float64)
        edit = self.gp.predict(W[:, self.inputs])[0] @ self.loadings.T
        return W + (W * edit if self.model == "lowrank_gain" else edit)


def _lowrank_gp(X, U):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return GaussianProcess(mean="zero", kernel=LOWRANK_KERNEL).fit(X, U)


def lowrank_fit(W_in, W_edited, lo, hi, model: str):
    """The low-rank model `model` of key frames (input weights W_in, edited W_edited, both (n, K); the rig's
    bounds lo, hi (K,)), or None when nothing can be learnt (too few key frames pinned, no edit, no input that
    helps). The inputs are chosen greedily by the leave-one-out error of the key frames' edited weights."""
    U, A, det = _cgp.weight_factor(W_in, W_edited, lo, hi, MODEL_CODES[model], LOWRANK_RANK)
    if det.sum() < MIN_KEYS_AUTO or not np.any(U[det]):
        return None
    S, Ud, Wd = W_in[det], U[det], W_edited[det]
    phi = S if model == "lowrank_gain" else np.ones_like(S)

    def score(cols):
        gp = _lowrank_gp(S[:, cols], Ud)
        pred = S + phi * ((Ud - gp.loo_residuals()) @ A.T)
        return _rms(np.clip(pred, lo, hi) - Wd), gp

    best, chosen, best_gp = _rms(np.clip(S, lo, hi) - Wd), [], None
    candidates = [c for c in range(S.shape[1]) if np.ptp(S[:, c]) > 0]
    for _ in range(LOWRANK_MAX_INPUTS):
        trials = []
        for c in candidates:
            if c in chosen:
                continue
            try:
                trials.append((*score(sorted(chosen + [c])), c))
            except Error:  # e.g. a kernel matrix that will not factorise: not a candidate
                continue
        if not trials:
            break
        err, gp, c = min(trials, key=lambda t: (t[0], t[2]))
        if not err < best * (1.0 - LOWRANK_MIN_GAIN):
            break
        chosen.append(c)
        best, best_gp = err, gp
    if not chosen:
        return None
    return LowRankModel(model, sorted(chosen), A, best_gp)  # the winning trial's fit, on the sorted inputs


def _lowrank_loo(W_in, W_edited, lo, hi, model: str):
    """Each key frame's edited weights predicted by the model learnt from the others (nested leave-one-out:
    the factorisation and the choice of inputs too), unclipped; None when the model cannot be learnt."""
    out = np.empty_like(W_edited)
    for i in range(len(W_in)):
        keep = np.arange(len(W_in)) != i
        m = lowrank_fit(W_in[keep], W_edited[keep], lo, hi, model)
        out[i] = W_in[i] if m is None else m.predict(W_in[i:i + 1])[0]
    return out


def _fit_models(W_in_keys, W_keys, lo=None, hi=None, models=None):
    """{model: (ard, gp, LOO-predicted edited weights before clipping)} for the parametrisations (`models`, None:
    all; the low-rank ones need the bounds and have a LowRankModel for gp, and are left out where they cannot
    be learnt)."""
    out = {}
    _, ard, gp = _weight_gp(W_in_keys, W_keys, "identity")
    out["additive"] = (ard, gp, W_keys - gp.loo_residuals())
    sc = gain_scale(W_in_keys)
    R = (W_keys - W_in_keys) / sc
    _, ard, gp = _weight_gp(W_in_keys, R, "zero")
    out["gain"] = (ard, gp, W_in_keys + sc * (R - gp.loo_residuals()))
    if lo is not None and len(W_in_keys) > MIN_KEYS_AUTO:
        for m in LOWRANK_MODELS:
            if models is not None and m not in models:
                continue
            try:
                lr = lowrank_fit(W_in_keys, W_keys, lo, hi, m)
                if lr is not None:
                    out[m] = (False, lr, _lowrank_loo(W_in_keys, W_keys, lo, hi, m))
            except Error:  # the low-rank models are extra candidates: one that cannot be fitted is left out
                continue
    return out


def learn(style, sequence, frames, edited, space, threads: int = 0, model: str | None = None) -> None:
    """Give `style` (just learnt on `sequence`'s key `frames` with their `edited` markers) its weight-space model
    when `sequence` is a rig sequence: the weight GP, the leave-one-out errors of the spaces and models and the
    space and model chosen (`space`, None = DEFAULT_SPACE; "auto" resolved here; `model` None: the lower
    leave-one-out error for that space, or "additive" / "gain"). Sets style.weight_* (saved with the style)."""
    space = check_space(space) or DEFAULT_SPACE
    if model is not None and not (isinstance(model, str) and model in MODEL_CODES):  # (a list is unhashable)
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
        fits = _fit_models(W_in[frames], W_keys, lo, hi, None if model is None else [model])
    except Error as e:  # e.g. key frames with identical input weights: no weight-space model
        if space not in ("auto", "markers"):
            raise
        style._set_weight_space(None, "markers", list(rig.names), dict(info, note=f"weight-space GP not fitted: {e}"))
        return
    if model is not None and model not in fits:
        raise InvalidArgumentError(f"model={model!r} cannot be learnt from these key frames (too few of them pin "
                                   "its curve, or no input weight explains it)")
    models = [model] if model is not None else [m for m in MODEL_CODES if m in fits]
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
    if isinstance(gp, LowRankModel):
        info["weight_inputs"] = [str(rig.names[i]) for i in gp.inputs]
        style._set_weight_space(gp.gp, space, list(rig.names), info, model=chosen, prior=prior, inputs=gp.inputs,
                                loadings=gp.loadings)
    else:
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
