"""Weight space (issue 15): which gives better edited rig weights, editing in marker space and solving the
weights afterwards (libcgp's edit, then Rig.solve_weights: the C inverse rig, bounded least squares), or
learning and applying the style in weight space directly (a GP from the key frames' input weights to their
edited weights)? (Both at once, a weight-space GP on top of the marker-space result, learns nothing: the
marker-space result already reproduces the key frames, so its weights there equal the edited ones up to the
rig residual.) The truth is the style applied to the weights, so the edited weights are known on every frame.

Errors on the held-out frames (those not edited), N = 20 recommended key frames:
  weight rel = RMS(W_pred - W_true) / RMS(W_true - W)    (0 perfect, 1 as bad as not editing)
  marker rel = the same in marker space (the markers of W_pred through the rig; for the marker-space method
               also its own markers before the solve, which the inverse rig can only approach)
"""

from __future__ import annotations

import time
import warnings

import numpy as np

import cgp

from . import libcgp_method, metrics, styles

N_KEYS = 20
METHODS = ("marker_solve", "weight_gp")
LABEL = {"marker_solve": "marker-space edit + inverse rig", "weight_gp": "weight-space GP"}


def _rel(pred, truth, orig) -> float:
    den = float(np.sqrt(np.mean((truth - orig) ** 2)))
    return float(np.sqrt(np.mean((pred - truth) ** 2)) / den) if den > 0 else float("nan")


def _gp(S, T, X):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        gp = cgp.GaussianProcess(mean="identity").fit(S, T)
        U, _ = gp.predict(X)
    return np.clip(U, 0.0, 1.0)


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
        result, _, _ = libcgp_method.run(ctx.seq, keys, truth[keys], cons, model=ctx.model)
        Wa = result.weights  # solved by the C inverse rig (EditSession.apply on a rig sequence)
        t_marker = time.perf_counter() - t0
        t0 = time.perf_counter()
        Wb = _gp(W[keys], Wt[keys], W)
        t_weight = time.perf_counter() - t0
        preds = {"marker_solve": (Wa, t_marker), "weight_gp": (Wb, t_weight)}
        for m, (Wp, t) in preds.items():
            P = rig.markers(Wp)
            row = dict(dataset=ctx.ds.name, style=sname, N=N_KEYS, method=m, seconds=t,
                       weight_rel=_rel(Wp[held], Wt[held], W[held]),
                       marker_rel=metrics.relative(P[held], truth[held], ctx.orig[held]))
            if m == "marker_solve":
                row["marker_rel_before_solve"] = metrics.relative(result.markers[held], truth[held], ctx.orig[held])
                row["rig_residual_mm"] = float(np.sqrt(np.mean(result.report["rig_residual"] ** 2)))
            rows.append(row)


def section(rows: list) -> str:
    """The quality.md section."""
    if not rows:
        return ""
    out = ["## Weight space (issue 15): marker-space edit + inverse rig vs. learning in weight space\n",
           (__doc__.split("\n\n", 1)[1]).strip() + "\n",
           "| data | style | " + " | ".join(f"{LABEL[m]}: weight rel / marker rel" for m in METHODS)
           + " | marker-space method's own markers (before the solve) | its rig residual mm |",
           "|" + "---|" * (4 + len(METHODS))]
    ix = {(r["dataset"], r["style"], r["method"]): r for r in rows}
    for ds in dict.fromkeys(r["dataset"] for r in rows):
        for st in dict.fromkeys(r["style"] for r in rows):
            cells = [f"{ix[(ds, st, m)]['weight_rel']:.3f} / {ix[(ds, st, m)]['marker_rel']:.3f}" for m in METHODS]
            a = ix[(ds, st, "marker_solve")]
            out.append(f"| {ds} | {st} | " + " | ".join(cells)
                       + f" | {a['marker_rel_before_solve']:.3f} | {a['rig_residual_mm']:.3f} |")
    best = {}
    for r in rows:
        k = (r["dataset"], r["style"])
        if k not in best or r["weight_rel"] < best[k][1]:
            best[k] = (r["method"], r["weight_rel"])
    wins = {m: sum(1 for v in best.values() if v[0] == m) for m in METHODS}
    out.append("\nLowest weight error per (data, style): " + ", ".join(f"{LABEL[m]} {n}" for m, n in wins.items())
               + f" of {len(best)}.\n")
    return "\n".join(out) + "\n"
