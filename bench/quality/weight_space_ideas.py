"""Weight space (issue 15): alternatives measured for the one (data, style) pair where the library's choice
misses the goal (ICT + FACEGOOD 2_01, exaggerate_open), on every pair, and not adopted. Not library code:
prototypes in numpy on the library's own pieces (its weight-space GP fits and their hyper-parameters, its style
GP's leave-one-out residuals, its C inverse rig), so that the numbers behind bench/results/quality.md's
"Why" paragraph can be re-run: `python -m bench.quality --weight-space-ideas` (about a minute), which writes
bench/results/quality_weight_space_ideas.md.

Each idea gives held-out weight rel (as bench/quality/weight_space.py: RMS(W_pred - W_true) / RMS(W_true - W)
on the frames not edited, N = 20 recommended key frames, predictions clipped to [0, 1]) and, in brackets, the
key frames' leave-one-out weight RMS an "auto" would have chosen it by (choices by leave-one-out only):
- library: the library's "auto" (cgp.weight_space).
- hetero(f, c): the gain GP (floor f in the ratio) fitted with a per-sample, per-output noise
  c * theta2 * (0.05 / max(|w|, 1e-3))^2 (heteroscedastic: a relative edit of a weight near 0 tells nothing),
  the fit's kernel kept; the prediction w + max(|w|, f) U(w).
- per-shape: additive or gain per output, whichever has the lower leave-one-out error on that output.
- stacked: the marker-space edit solved to weights (cold), plus a zero-mean GP of the residual the key frames
  leave (their leave-one-out markers solved to weights against their edited weights).
- features in: the GP (gain, with the floor 0.05) on the region features of the input frame and the input
  weights (each block divided by its RMS) instead of the weights alone.
- both(avg): the markers solved toward the mean of the additive and gain predictions (mu 1).
- On every 7th held-out frame (scipy's BVLS, so slower; "library 1/7" is auto on the same frames): the markers
  toward the additive GP with a per-shape prior weight mu_k = c mean(e^2) / (e_k^2 + 0.1 mean(e^2)), e_k the
  additive GP's leave-one-out error of shape k ("per-shape mu(c)"); and the marker misfit counted only in the
  span of the region model's decode (the only directions the marker-space edit moves; "span-J"), mu 1.
"""

from __future__ import annotations

import json
import time
import warnings

import numpy as np

import cgp

from . import libcgp_method, styles

N_KEYS = 20
IDEAS = ("library", "hetero(0.05,0.01)", "hetero(0.01,0.01)", "hetero(0.001,0.01)", "hetero(0.001,0.1)",
         "per-shape", "stacked", "features in", "both(avg)", "library 1/7", "per-shape mu(1)", "per-shape mu(10)",
         "span-J")


def _rms(x) -> float:
    return float(np.sqrt(np.mean(np.square(x))))


def _fit(S, T, mean):
    """The library's weight-space GP choice (isotropic or ARD by leave-one-out, cgp.weight_space)."""
    fits = []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for ard in (False, True):
            gp = cgp.GaussianProcess(mean=mean, ard=ard).fit(S, T)
            fits.append((_rms(gp.loo_residuals()), gp))
    return fits[1][1] if fits[1][0] < fits[0][0] * (1 - 1e-6) else fits[0][1]


def _kernel(A, B, gp):
    ls = np.broadcast_to(np.asarray(gp.lengthscale, float), (A.shape[1],))
    A, B = A / ls, B / ls
    d2 = (A * A).sum(1)[:, None] + (B * B).sum(1)[None] - 2 * A @ B.T
    return gp.magnitude * np.exp(-0.5 * np.maximum(d2, 0))


def _hetero(gp, S, R, noise, X):
    """A GP on gp's kernel with noise[i, k] per sample and output: (leave-one-out residuals, mean at X)."""
    Kt, Ks = _kernel(S, S, gp), _kernel(X, S, gp)
    loo, alpha = np.zeros_like(R), np.zeros_like(R)
    for k in range(R.shape[1]):
        Ai = np.linalg.pinv(Kt + np.diag(noise[:, k] + gp.jitter))
        alpha[:, k] = Ai @ R[:, k]
        loo[:, k] = alpha[:, k] / np.diag(Ai)
    return loo, Ks @ alpha


def pair(ctx, sname, sfn) -> dict:
    rig, W = ctx.rig, ctx.ds.W
    keys = ctx.keys[("recommended", N_KEYS)]
    held = np.setdiff1d(np.arange(len(W)), keys)
    Wt = sfn(W, ctx.names)
    truth = rig.markers(Wt)
    cons = [cgp.KeepSpeech(offset="style")] if sname == "sadder" else []
    session = cgp.EditSession(ctx.seq, region_model=ctx.model)
    auto, _, _ = libcgp_method.run(ctx.seq, keys, truth[keys], cons, session=session, space="auto")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        Mm = session.apply(cons, space="markers").markers
    style, inv = session.style, rig._inverse()
    frames = np.array(sorted(session.edits))
    edited = np.stack([session.edits[int(f)] for f in frames])
    _, J = style.region_model.decode_affine()
    loo_m = edited - (style.gp.loo_residuals() @ np.asarray(J).T).reshape(edited.shape)
    Wk = rig.solve_weights(edited)
    S = W[frames]
    den = _rms(Wt[held] - W[held])

    def rel(P):
        return _rms(np.clip(P[held], 0, 1) - Wt[held]) / den

    def loo_err(P_keys):
        return _rms(np.clip(P_keys, 0, 1) - Wk)

    out = {"library": (rel(auto.weights), auto.report["weight_space"]["loo_error"].get(
        auto.report["weight_space"]["space"]))}
    gpa = _fit(S, Wk, "identity")
    Pa, La = gpa.predict(W)[0], Wk - gpa.loo_residuals()
    sc = np.maximum(np.abs(S), 0.05)
    R = (Wk - S) / sc
    gpg = _fit(S, R, "zero")
    Pg, Lg = W + np.maximum(np.abs(W), 0.05) * gpg.predict(W)[0], S + sc * (R - gpg.loo_residuals())
    for f, c in ((0.05, 0.01), (0.01, 0.01), (0.001, 0.01), (0.001, 0.1)):
        s_tr = np.maximum(np.abs(S), f)
        Rf = (Wk - S) / s_tr
        gpf = _fit(S, Rf, "zero")
        noise = np.minimum(gpf.magnitude * c * (0.05 / np.maximum(np.abs(S), 1e-3)) ** 2, 1e6 * gpf.magnitude)
        loo, pred = _hetero(gpf, S, Rf, noise, W)
        out[f"hetero({f},{c})"] = (rel(W + np.maximum(np.abs(W), f) * pred), loo_err(S + s_tr * (Rf - loo)))
    pick = ((np.clip(Lg, 0, 1) - Wk) ** 2).sum(0) < ((np.clip(La, 0, 1) - Wk) ** 2).sum(0)
    out["per-shape"] = (rel(np.where(pick[None], Pg, Pa)), loo_err(np.where(pick[None], Lg, La)))
    Wm, Wm_loo = inv.solve(Mm)[0], inv.solve(loo_m)[0]
    gr = _fit(S, Wk - Wm_loo, "zero")
    out["stacked"] = (rel(Wm + gr.predict(W)[0]), loo_err(Wk - gr.loo_residuals()))
    X = ctx.X
    Z = np.c_[X / _rms(X), W / _rms(W)]
    gz = _fit(Z[frames], R, "zero")
    out["features in"] = (rel(W + np.maximum(np.abs(W), 0.05) * gz.predict(Z)[0]),
                          loo_err(S + sc * (R - gz.loo_residuals())))
    avg, avg_loo = np.clip(0.5 * (Pa + Pg), 0, 1), np.clip(0.5 * (La + Lg), 0, 1)
    out["both(avg)"] = (rel(inv.solve_toward(Mm, avg, 1.0)[0]), loo_err(inv.solve_toward(loo_m, avg_loo, 1.0)[0]))
    _bvls_ideas(out, rig, inv, W, Wt, held[::7], Wk, Mm, loo_m, np.clip(Pa, 0, 1), np.clip(La, 0, 1), auto, J)
    return out


def _bvls_ideas(out, rig, inv, W, Wt, sub, Wk, Mm, loo_m, Pa, La, auto, J):
    """The two solves the C inverse rig has no option for, with scipy's bounded least squares ([0, 1])."""
    from scipy.optimize import lsq_linear
    K = W.shape[1]
    b0 = rig.markers(np.zeros(K)).ravel()
    B = rig.markers(np.eye(K)).reshape(K, -1) - b0          # (K, 3M): shape k's markers minus the neutral's
    s = inv.scale                                           # the C solve's mu is relative to it
    den = _rms(Wt[sub] - W[sub])

    def solve(M, P, mu, Q=None):
        A_fit = B.T if Q is None else (B @ Q).T
        out_w = np.empty_like(P)
        for i in range(len(M)):
            r = M[i].ravel() - b0
            A = np.vstack([A_fit, np.diag(np.sqrt(s * mu))])
            y = np.r_[r if Q is None else Q.T @ r, np.sqrt(s * mu) * P[i]]
            out_w[i] = lsq_linear(A, y, bounds=(0, 1), method="bvls", tol=1e-12).x
        return out_w

    out["library 1/7"] = (_rms(np.clip(auto.weights[sub], 0, 1) - Wt[sub]) / den, None)
    e2 = ((La - Wk) ** 2).mean(0)
    for c in (1.0, 10.0):
        mu = c * e2.mean() / (e2 + 0.1 * e2.mean())
        out[f"per-shape mu({c:g})"] = (_rms(solve(Mm[sub], Pa[sub], mu) - Wt[sub]) / den,
                                       _rms(solve(loo_m, La, mu) - Wk))
    Q = np.linalg.qr(np.asarray(J))[0]
    out["span-J"] = (_rms(solve(Mm[sub], Pa[sub], np.ones(K), Q) - Wt[sub]) / den,
                     _rms(solve(loo_m, La, np.ones(K), Q) - Wk))


def main(data_mod, run_mod, results) -> None:
    t0 = time.perf_counter()
    rows = []
    for face, motion in [("ict", "facecap"), ("ict", "facegood_2_01"), ("facecap", "facecap")]:
        ctx = run_mod.Context(data_mod.load(face, motion, 3300), with_mesh=False)
        for sname, sfn in styles.STYLES.items():
            rows.append((ctx.ds.name, sname, pair(ctx, sname, sfn)))
            print(ctx.ds.name, sname, flush=True)
    lines = ["# Weight space (issue 15): alternatives measured and not adopted\n",
             (__doc__.split("\n\n", 1)[1]).strip() + "\n",
             "| data | style | " + " | ".join(IDEAS) + " |", "|" + "---|" * (2 + len(IDEAS))]
    for ds, st, out in rows:
        lines.append(f"| {ds} | {st} | " + " | ".join(
            f"{out[k][0]:.3f} ({out[k][1]:.4f})" if out[k][1] is not None else f"{out[k][0]:.3f}" for k in IDEAS)
            + " |")
    lines.append(f"\n{time.perf_counter() - t0:.0f} s.\n")
    text = "\n".join(lines)
    (results / "quality_weight_space_ideas.md").write_text(text)
    (results / "quality_weight_space_ideas.json").write_text(json.dumps(
        [{"dataset": ds, "style": st, **{k: list(v) for k, v in out.items()}} for ds, st, out in rows]))
    print(text)
