"""Weight space (issue 15): which gives better edited rig weights, editing in marker space and solving the
weights afterwards, learning and applying the style in weight space directly, or both (the marker-space edit
solved toward the weight-space prediction as a prior)? Each is the library's own path,
EditSession.apply(space=...) (cgp.weight_space: the C GP, its closed-form leave-one-out and the C inverse
rig), and "auto" is the library's choice among the three by the leave-one-out error of the key frames'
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

from . import libcgp_method, metrics, styles

N_KEYS = 20
METHODS = ("markers", "weights", "both", "auto")
LABEL = {"markers": "marker-space edit + inverse rig", "weights": "weight-space GP",
         "both": "markers toward the weight-space GP", "auto": "auto (leave-one-out)"}


WHY = """Why: "weights" wins where the edit is a smooth function of the input weights that the key frames pin
down (sadder: constant; brows_with_jaw: brows linear in jawOpen), because the marker-space route loses
accuracy twice there (the region features, then an inverse rig whose 90 markers barely tell some shapes
apart). "both" wins where the marker-space edit knows what the weight-space GP cannot learn from 20 frames
(exaggerate_open multiplies every mouth weight by a function of jawOpen, a product in 53 dimensions): the
markers fix the weight directions the rig resolves, the GP prior the rest. The leave-one-out error of the
key frames (computed in C) ranks the three spaces as the held-out error does in most cases (the largest
gap between its choice and the best is given above).
Where the goal is missed (ICT + FACEGOOD 2_01, exaggerate_open): the marker-space edit is good in markers
(0.09) but at these 90 markers mouthPucker, mouthFunnel and mouthLowerDown_L/R are nearly interchangeable,
so its solved weights are off by 0.42; the weight-space GP cannot learn the product from 20 key frames
(0.28 with ARD; measured outside the harness, the same GP needs ~200 random key frames to reach 0.09), and
the prior-weighted combination reaches 0.235. Closing it needs a weight-space model with more structure
than a GP over all 53 weights (open).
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
        for m in METHODS:
            t0 = time.perf_counter()
            if m == "auto":
                Wp, res, t = W_auto, res_auto, t_auto
            else:  # the same learnt style, its weights by the library's path for that space
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")
                    r = session.apply(cons, space=m)
                Wp, res, t = r.weights, r.report["rig_residual"], time.perf_counter() - t0
            P = rig.markers(Wp)
            row = dict(dataset=ctx.ds.name, style=sname, N=N_KEYS, method=m, seconds=t,
                       weight_rel=_rel(Wp[held], Wt[held], W[held]),
                       marker_rel=metrics.relative(P[held], truth[held], ctx.orig[held]),
                       rig_residual_mm=float(np.sqrt(np.mean(np.asarray(res) ** 2))))
            if m == "auto":
                row["chosen"] = chosen["space"]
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
           + " | auto chose (leave-one-out weight RMS: markers / weights / both) | marker-space edit's own markers"
           " (the goal) | goal met |",
           "|" + "---|" * (5 + len(METHODS))]
    ix = {(r["dataset"], r["style"], r["method"]): r for r in rows}
    met = 0
    pairs = [(ds, st) for ds in dict.fromkeys(r["dataset"] for r in rows) for st in dict.fromkeys(r["style"] for r in rows)]
    for ds, st in pairs:
        cells = [f"{ix[(ds, st, m)]['weight_rel']:.3f} / {ix[(ds, st, m)]['marker_rel']:.3f}" for m in METHODS]
        a = ix[(ds, st, "auto")]
        loo = a.get("loo_error") or {}
        why = (f"{a['chosen']} ({loo['markers']:.4f} / {loo['weights']:.4f} / {loo['both']:.4f})" if loo
               else a["chosen"])
        ok = a["weight_rel"] <= a["marker_rel_before_solve"]
        met += ok
        out.append(f"| {ds} | {st} | " + " | ".join(cells) + f" | {why} | {a['marker_rel_before_solve']:.3f} | "
                   + ("yes" if ok else "**no**") + " |")
    best = {}
    for r in rows:
        k = (r["dataset"], r["style"])
        if r["method"] != "auto" and (k not in best or r["weight_rel"] < best[k][1]):
            best[k] = (r["method"], r["weight_rel"])
    wins = {m: sum(1 for v in best.values() if v[0] == m) for m in METHODS[:-1]}
    picked = sum(1 for (ds, st) in pairs if ix[(ds, st, "auto")]["chosen"] == best[(ds, st)][0])
    out.append("\nLowest held-out weight error per (data, style): " + ", ".join(f"{LABEL[m]} {n}" for m, n in wins.items())
               + f" of {len(best)}; auto picked that space in {picked} of {len(pairs)}. Goal (auto's weight error <= the"
               f" marker-space edit's own marker error) met in {met} of {len(pairs)}.\n")
    gap = max(ix[(ds, st, "auto")]["weight_rel"] - best[(ds, st)][1] for ds, st in pairs)
    out.append(f"Largest held-out weight error of auto's choice above the best space: {gap:.3f}.\n")
    out.append(WHY)
    return "\n".join(out) + "\n"
