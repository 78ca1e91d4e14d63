"""Weight space (issue 15): which gives better edited rig weights, editing in marker space and solving the
weights afterwards, learning and applying the style in weight space directly, or both (the marker-space edit
solved toward the weight-space prediction as a prior), with the weight-space model additive, a gain, or one of
the two low-rank models (one shared curve of a few input weights times per-shape loadings)? Each is the
library's own path, EditSession.apply(space=...) on a style learnt with that space and model
(cgp.weight_space: the C GP, its leave-one-out, the C factorisation, the C inverse rig and the C editor's
weights path), and "auto" is the library's choice among the nine by the leave-one-out error of the key frames'
weights. The truth is the style applied to the weights, so the edited weights are known on every frame.

Errors on the held-out frames (those not edited), N = 20 recommended key frames:
  weight rel = RMS(W_pred - W_true) / RMS(W_true - W)    (0 perfect, 1 as bad as not editing)
  marker rel = the same in marker space (the markers of W_pred through the rig; for the marker-space method
               also its own markers before the solve, which the inverse rig can only approach)
The goal (issue 15): the weight error of the library's choice ("auto") no larger than the marker-space
edit's own marker error, for every style.
"""

from __future__ import annotations

import time
import warnings

import numpy as np

import cgp

from cgp import weight_space as lib_weight_space

from . import libcgp_method, metrics, styles

N_KEYS = 20
METHODS = ("markers", "weights_additive", "weights_gain", "weights_lowrank_additive", "weights_lowrank_gain",
           "both_additive", "both_gain", "both_lowrank_additive", "both_lowrank_gain", "auto")
LABEL = {"markers": "marker-space edit + inverse rig", "weights_additive": "weight-space GP, additive",
         "weights_gain": "weight-space GP, gain", "weights_lowrank_additive": "low-rank, additive",
         "weights_lowrank_gain": "low-rank, gain", "both_additive": "markers toward the additive GP",
         "both_gain": "markers toward the gain GP", "both_lowrank_additive": "markers toward the low-rank additive",
         "both_lowrank_gain": "markers toward the low-rank gain", "auto": "auto (leave-one-out)"}


WHY = """Why: the additive weight-space GP wins where the edit is a smooth function of the input weights that
the key frames pin down (sadder: constant; brows_with_jaw: brows linear in jawOpen), because the marker-space
route loses accuracy twice there (the region features, then an inverse rig whose 90 markers barely tell some
shapes apart). The gain GP (the relative edit (w' - w) / max(|w|, 0.05), zero mean: cgp.weight_space) wins on
exaggerate_open where the mouth opens often (ICT + Face Cap, Face Cap): every mouth weight times a function of
jawOpen is, as a gain, a function of jawOpen alone; it loses on additive edits (sadder), and the leave-one-out
error of the key frames (computed in C) tells the two apart there. "both" (the markers toward a GP prior)
wins where the marker-space edit knows what the weight-space GP cannot learn from 20 frames.
Where the goal is missed (ICT + FACEGOOD 2_01, exaggerate_open): the marker-space edit is good in markers
(0.09) but at these 90 markers mouthPucker, mouthFunnel and mouthLowerDown_L/R are nearly interchangeable
(the rig's 10 smallest singular values at the markers are 0.3-1.5% of its largest), so its solved weights are
off by 0.42; the additive GP cannot learn the product from 20 key frames (0.28), and the markers toward it
reach 0.234 (auto's choice). The key frames' edited weights are exact (the truth markers solved back: 2e-15),
so the loss is all generalisation: 81% of the error sits on frames with jawOpen in [0.05, 0.3), the
smoothstep's onset, and 79% on mouthPucker, mouthLowerDown_L/R, mouthUpperUp_L/R and mouthFunnel. Measured and not adopted (bench/quality/weight_space_ideas.py, `python -m bench.quality
--weight-space-ideas`, results in quality_weight_space_ideas.md; held-out weight rel on this pair, leave-one-
out weight RMS in brackets, auto's 0.0108): a heteroscedastic gain GP (per-sample noise large where |w| is
tiny; floor 0.001-0.05) 0.239-0.342 (0.0146-0.0156), and it breaks the additive styles (sadder 0.21-0.93);
the gain with the floor 0.02 / 0.1 / 0.2: 0.36 / 0.30 / 0.27 alone, 0.29 / 0.23 / 0.24 toward the markers
(0.05 is the best for auto over the 9 pairs); additive or gain per shape by leave-one-out 0.287 (0.0116); the
marker-space edit's weights plus a GP of their leave-one-out residual 0.394 (0.0180); the region features as
GP inputs beside the weights 0.295 (0.0135); the markers toward the mean of the two GPs 0.230 (0.0106); per
shape prior weights from each shape's leave-one-out error 0.227-0.254 (0.0105-0.0109) and a marker misfit
counted only in the region model's decode span 0.229 (0.0109) (both with scipy's BVLS on every 7th held-out
frame, where auto scores 0.228); the markers toward the input weights (no edit where the rig cannot tell)
0.42-0.62 (measured by hand with Rig._inverse().solve_toward, mu 0.1-10). With the truth's own markers toward
the additive GP: 0.15 (mu 0.1) / 0.19 (mu 1), so the prior, not only the marker-space edit, limits it. More
key frames narrow it without closing it: 30
recommended key frames give 0.203 against a marker-space 0.069 (30 evenly spaced: 0.273 against 0.232).
The weight-space GP itself (the ideas file's second table; the better of the idea alone and the markers toward
it, by leave-one-out): its input the take's input weights in their principal directions (all frames, no
labels; 99% of the variance, 7 of 53 dimensions here, or d by leave-one-out) 0.229 (0.0097), with the gain 0.249
(an isotropic kernel is blind to the rotation: the change is ARD along the principal directions). It is the one
idea that passes the adoption rule on the 20 recommended key frames (auto with it 0.229 here, the 8 other pairs
unchanged; N = 12: 0.494 -> 0.489, N = 30: unchanged) but not on random key sets (5 per data set: this pair
0.014-0.048 better in 3, ICT + Face Cap brows_with_jaw 0.206 -> 0.318 in one), so not adopted. The key edits in
their own principal directions, one GP each: 0.260 additive, 0.340 gain at the lowest leave-one-out error of
all (0.0090: its leave-one-out error misleads); hyper-parameters by leave-one-out instead of the evidence 0.267
/ 0.257 (and ICT + Face Cap brows_with_jaw 0.163); the length-scale bound 0.1 instead of 0.5 (the ARD fits sit
at it for jawOpen and the lip shapes) 0.244; each shape its own hyper-parameters 0.260 (0.0102, so auto would
take it); an SE plus linear kernel 0.281; the input frame's markers as the input 0.325; the markers toward the
additive GP with the weights kept in the span of the take's motion and the key edits 0.233: at the markers the
rig is still ill-conditioned in that span (smallest / largest singular value 0.020; 0.0028 over all shapes),
and the marker-space edit's markers solved in it stay 0.43 off where the truth's give 0.004.
Kept: the prior weight mu of "both" chosen by leave-one-out from cgp.weight_space.PRIOR_WEIGHTS (Face Cap
brows_with_jaw 0.102 -> 0.080; the others unchanged). Open: this pair needs a model of the edit that 20 key
frames of speech pin down, e.g. a gain shared across shapes, which is a style-specific assumption.
"""


def _rel(pred, truth, orig) -> float:
    den = float(np.sqrt(np.mean((truth - orig) ** 2)))
    return float(np.sqrt(np.mean((pred - truth) ** 2)) / den) if den > 0 else float("nan")


def experiment(ctx, rows: list) -> None:
    """Every style on one dataset (a run.Context whose sequence came from its rig)."""
    rig, W = ctx.rig, ctx.ds.W
    keys = ctx.keys[("recommended", N_KEYS)]
    held = np.setdiff1d(np.arange(len(W)), keys)
    for sname, sfn in styles.STYLES.items():
        Wt = sfn(W, ctx.names)
        truth = rig.markers(Wt)
        cons = [cgp.KeepSpeech(offset="style")] if sname == "sadder" else []
        t0 = time.perf_counter()
        session = cgp.EditSession(ctx.seq, region_model=ctx.model)
        result, _, _ = libcgp_method.run(ctx.seq, keys, truth[keys], cons, session=session, space="auto")
        t_auto = time.perf_counter() - t0
        chosen = result.report["weight_space"]
        W_auto, res_auto = result.weights, result.report["rig_residual"]
        frames = np.array(sorted(session.edits))
        edited = np.stack([session.edits[int(f)] for f in frames])
        for m in METHODS:
            t0 = time.perf_counter()
            if m == "auto":
                Wp, res, t = W_auto, res_auto, t_auto
            else:  # the same learnt style with that space and model, its weights by the library's path
                space, _, model = m.partition("_")
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")
                    try:
                        if model:
                            lib_weight_space.learn(session.style, ctx.seq, frames, edited, space, model=model)
                    except cgp.errors.InvalidArgumentError:  # a low-rank model these key frames cannot pin
                        rows.append(dict(dataset=ctx.ds.name, style=sname, N=N_KEYS, method=m, seconds=0.0,
                                         weight_rel=float("nan"), marker_rel=float("nan"),
                                         rig_residual_mm=float("nan")))
                        continue
                    r = session.apply(cons, space=space)
                Wp, res, t = r.weights, r.report["rig_residual"], time.perf_counter() - t0
            P = rig.markers(Wp)
            row = dict(dataset=ctx.ds.name, style=sname, N=N_KEYS, method=m, seconds=t,
                       weight_rel=_rel(Wp[held], Wt[held], W[held]),
                       marker_rel=metrics.relative(P[held], truth[held], ctx.orig[held]),
                       rig_residual_mm=float(np.sqrt(np.mean(np.asarray(res) ** 2))))
            if m == "auto":
                row["chosen"] = chosen["space"] + ("" if chosen["space"] == "markers" else
                                                   f" ({chosen.get('weight_model')})")
                row["loo_error"] = chosen.get("loo_error")
                row["marker_rel_before_solve"] = metrics.relative(result.markers[held], truth[held], ctx.orig[held])
            rows.append(row)


def section(rows: list) -> str:
    """The quality.md section."""
    if not rows:
        return ""
    out = ["## Weight space (issue 15): marker-space edit + inverse rig vs. learning in weight space\n",
           (__doc__.split("\n\n", 1)[1]).strip() + "\n",
           "| data | style | " + " | ".join(f"{LABEL[m]}: weight rel / marker rel" for m in METHODS)
           + " | auto chose (leave-one-out weight RMS, in the columns' order) | marker-space edit's own markers"
           " (the goal) | goal met |",
           "|" + "---|" * (5 + len(METHODS))]
    ix = {(r["dataset"], r["style"], r["method"]): r for r in rows}
    met = 0
    pairs = [(ds, st) for ds in dict.fromkeys(r["dataset"] for r in rows) for st in dict.fromkeys(r["style"] for r in rows)]
    for ds, st in pairs:
        cells = [("-" if np.isnan(ix[(ds, st, m)]["weight_rel"]) else
                  f"{ix[(ds, st, m)]['weight_rel']:.3f} / {ix[(ds, st, m)]['marker_rel']:.3f}") for m in METHODS]
        a = ix[(ds, st, "auto")]
        loo = a.get("loo_error") or {}
        why = (f"{a['chosen']} (" + " / ".join(f"{loo[k]:.4f}" for k in METHODS[:-1] if k in loo) + ")"
               if loo else a["chosen"])
        ok = a["weight_rel"] <= a["marker_rel_before_solve"]
        met += ok
        out.append(f"| {ds} | {st} | " + " | ".join(cells) + f" | {why} | {a['marker_rel_before_solve']:.3f} | "
                   + ("yes" if ok else "**no**") + " |")
    best = {}
    for r in rows:
        k = (r["dataset"], r["style"])
        if r["method"] != "auto" and not np.isnan(r["weight_rel"]) and (k not in best or r["weight_rel"] < best[k][1]):
            best[k] = (r["method"], r["weight_rel"])
    wins = {m: sum(1 for v in best.values() if v[0] == m) for m in METHODS[:-1]}
    def _method(chosen):  # "both (gain)" -> "both_gain"
        sp, _, rest = chosen.partition(" (")
        return sp if not rest else f"{sp}_{rest.rstrip(')')}"
    picked = sum(1 for (ds, st) in pairs if _method(ix[(ds, st, "auto")]["chosen"]) == best[(ds, st)][0])
    out.append("\nLowest held-out weight error per (data, style): " + ", ".join(f"{LABEL[m]} {n}" for m, n in wins.items())
               + f" of {len(best)}; auto picked that space in {picked} of {len(pairs)}. Goal (auto's weight error <= the"
               f" marker-space edit's own marker error) met in {met} of {len(pairs)}.\n")
    gap = max(ix[(ds, st, "auto")]["weight_rel"] - best[(ds, st)][1] for ds, st in pairs)
    out.append(f"Largest held-out weight error of auto's choice above the best space: {gap:.3f}.\n")
    out.append(WHY)
    return "\n".join(out) + "\n"
