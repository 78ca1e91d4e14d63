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


WHY = """Why: a style's edit of the K rig shapes is, on all three styles, one shared curve: a constant offset
of a few shapes (sadder), the brows raised with the jaw (brows_with_jaw), every mouth shape scaled by a
smoothstep of the jaw's opening (exaggerate_open). The low-rank models learn exactly that from the key frames:
the C factorisation (cgp_weight_factor) finds the curve's value on each key frame and each shape's loading, and
one GP (Matern 5/2) learns the curve from the input weights that lower its leave-one-out error most (jawOpen
here). One GP per shape (the additive and gain models) must learn the same curve K times, each from the few
key frames where that shape moves. The additive low-rank model is exact on the additive styles (0.000); the
gain low-rank model wins on exaggerate_open, where the per-shape models stopped at 0.13-0.31.
ICT + FACEGOOD 2_01 exaggerate_open, the pair the goal was missed on until this model (auto 0.234 then, the
ideas measured against it in quality_weight_space_ideas.md): the marker-space edit is good in markers (0.09)
but at these 90 markers mouthPucker, mouthFunnel and mouthLowerDown_L/R are nearly interchangeable, so its
solved weights are 0.42 off; the low-rank gain learns the smoothstep from the 6 key frames at its onset. Three
things make it work together (a numpy prototype on this pair, the low-rank gain alone, held-out weight rel):
(1) one curve for all shapes; (2) an edited weight clipped at its bound counted as censored (two of the 20 key
frames clip at 1 and would bend the curve); (3) the Matern 5/2 kernel. With the squared exponential and no
censoring 0.096, Matern alone 0.094, censoring alone 0.138 (the squared exponential rings around the onset the
censoring leaves sharp; no length-scale of it does better than 0.10), both 0.076. Its auto
estimate is a nested leave-one-out (the factorisation and the choice of inputs redone without each key frame):
the closed-form one, blind to the choice of inputs, picked it on ICT + Face Cap exaggerate_open where it then
lost (0.224 against the gain GP's 0.133). The rest of this pair's error is information the key frames do not
hold: mouthPress_L/R and mouthRollUpper/Lower are 0 on every key frame with the jaw open, so nothing can learn
that the edit scales them too; left unedited with every other shape exact, the error would be 0.076.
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
