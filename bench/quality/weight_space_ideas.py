"""Weight space (issue 15): alternatives measured for the one (data, style) pair where the library's choice
misses the goal (ICT + FACEGOOD 2_01, exaggerate_open), on every pair, and not adopted. Not library code:
prototypes in numpy on the library's own pieces (its weight-space GP fits and their hyper-parameters, its style
GP's leave-one-out residuals, its C inverse rig), so that the numbers behind bench/results/quality.md's
"Why" paragraph can be re-run: `python -m bench.quality --weight-space-ideas` (about 1.5 minutes), which writes
bench/results/quality_weight_space_ideas.md; its second table (session 7: the GP's inputs, outputs and
hyper-parameters) comes from weight_space_ideas_gp.py, with checks of its one candidate that passes the rule on
other key-frame sets.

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

from . import libcgp_method, styles, weight_space_ideas_gp

N_KEYS = 20
#: the pair where "auto" misses the goal
HARD = ("ict+facegood_2_01", "exaggerate_open")
#: the numbers of key frames the adopted-or-not candidate is also checked at on HARD
OTHER_N = (12, 30)
#: random key-frame sets per data set for the same check
N_RANDOM_KEY_SETS = 5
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


class Setup:
    """One (data, style) pair: the library's "auto" on N_KEYS recommended key frames and the pieces the ideas
    are built from (the marker-space edit's markers, the key frames' leave-one-out markers and edited weights)."""

    def __init__(self, ctx, sname, sfn, keys=None):
        rig, W = ctx.rig, ctx.ds.W
        keys = ctx.keys[("recommended", N_KEYS)] if keys is None else keys
        self.rig, self.W, self.names, self.X = rig, W, ctx.names, ctx.X
        self.held = np.setdiff1d(np.arange(len(W)), keys)
        self.Wt = sfn(W, ctx.names)
        truth = rig.markers(self.Wt)
        self.cons = [cgp.KeepSpeech(offset="style")] if sname == "sadder" else []
        session = cgp.EditSession(ctx.seq, region_model=ctx.model)
        self.auto, _, _ = libcgp_method.run(ctx.seq, keys, truth[keys], self.cons, session=session, space="auto")
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            self.Mm = session.apply(self.cons, space="markers").markers
        self.style, self.inv = session.style, rig._inverse()
        self.frames = np.array(sorted(session.edits))
        self.edited = np.stack([session.edits[int(f)] for f in self.frames])
        _, self.J = self.style.region_model.decode_affine()
        self.loo_m = self.edited - (self.style.gp.loo_residuals() @ np.asarray(self.J).T).reshape(self.edited.shape)
        self.Wk = rig.solve_weights(self.edited)
        self.S = W[self.frames]
        self.den = _rms(self.Wt[self.held] - W[self.held])
        ws = self.auto.report["weight_space"]
        self.auto_rel, self.auto_loo = self.rel(self.auto.weights), ws["loo_error"].get(ws["space"])
        if ws["space"] != "markers":  # the chosen candidate's own error (space and model)
            self.auto_loo = ws["loo_error"][f"{ws['space']}_{ws['weight_model']}"]

    def rel(self, P):
        """Held-out weight rel of a prediction on all frames (clipped to [0, 1])."""
        return _rms(np.clip(P[self.held], 0, 1) - self.Wt[self.held]) / self.den

    def loo_err(self, P_keys):
        """Leave-one-out weight RMS of a prediction of the key frames' edited weights (clipped)."""
        return _rms(np.clip(P_keys, 0, 1) - self.Wk)


def pair(p: Setup) -> dict:
    rig, inv, W, Wt, held, Wk, Mm, loo_m, J = p.rig, p.inv, p.W, p.Wt, p.held, p.Wk, p.Mm, p.loo_m, p.J
    auto, frames, S, rel, loo_err = p.auto, p.frames, p.S, p.rel, p.loo_err
    out = {"library": (p.auto_rel, p.auto_loo)}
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
    X = p.X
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
    rows, rows_gp, bins, shapes, span, by_n, random_rows = [], [], [], [], "", [], []
    rng = np.random.default_rng(7)
    for face, motion in [("ict", "facecap"), ("ict", "facegood_2_01"), ("facecap", "facecap")]:
        ctx = run_mod.Context(data_mod.load(face, motion, 3300), with_mesh=False)
        random_keys = [np.sort(rng.choice(len(ctx.ds.W), N_KEYS, replace=False)) for _ in range(N_RANDOM_KEY_SETS)]
        for sname, sfn in styles.STYLES.items():
            p = Setup(ctx, sname, sfn)
            rows.append((ctx.ds.name, sname, pair(p)))
            rows_gp.append((ctx.ds.name, sname, (p.auto_rel, p.auto_loo), weight_space_ideas_gp.pair(p)))
            if (ctx.ds.name, sname) == HARD:
                bins = weight_space_ideas_gp.jaw_bins(p, p.auto.weights)
                shapes = weight_space_ideas_gp.shape_shares(p, p.auto.weights)
                span = weight_space_ideas_gp.span_notes(p)
                by_n = [(n, (q.auto_rel, weight_space_ideas_gp.auto_pca_in(q)))
                        for n, q in ((n, Setup(ctx, sname, sfn, ctx.keys[("recommended", n)])) for n in OTHER_N)]
            for keys in random_keys:
                q = Setup(ctx, sname, sfn, keys)
                random_rows.append((ctx.ds.name, sname, q.auto_rel, weight_space_ideas_gp.auto_pca_in(q)))
            print(ctx.ds.name, sname, flush=True)
    lines = ["# Weight space (issue 15): alternatives measured and not adopted\n",
             (__doc__.split("\n\n", 1)[1]).strip() + "\n",
             "| data | style | " + " | ".join(IDEAS) + " |", "|" + "---|" * (2 + len(IDEAS))]
    for ds, st, out in rows:
        lines.append(f"| {ds} | {st} | " + " | ".join(
            f"{out[k][0]:.3f} ({out[k][1]:.4f})" if out[k][1] is not None else f"{out[k][0]:.3f}" for k in IDEAS)
            + " |")
    lines += ["\n## The weight-space GP's inputs, outputs and hyper-parameters (session 7)\n",
              (weight_space_ideas_gp.__doc__.split("\n\n", 1)[1]).strip() + "\n",
              weight_space_ideas_gp.table(rows_gp),
              f"\n{HARD[0]} {HARD[1]}, the library's auto: held-out frames and share of its squared weight error by"
              " jawOpen in (-, 0.01], (0.01, 0.05], (0.05, 0.1], (0.1, 0.2], (0.2, 0.3], (0.3, 0.5], (0.5, -): "
              + ", ".join(f"{n} / {sh:.2f}" for n, sh in bins) + "; by shape: "
              + ", ".join(f"{nm} {sh:.2f}" for nm, sh in shapes) + ". For \"span\": " + span
              + ". The library's auto / auto+pca-in with other numbers of recommended key frames: "
              + ", ".join(f"N = {n}: {a:.3f} / {b:.3f}" for n, (a, b) in by_n) + ".",
              f"\nThe library's auto / auto+pca-in on {N_RANDOM_KEY_SETS} random sets of {N_KEYS} key frames per data"
              " set (seed 7), every style: they differ in "
              f"{sum(abs(a - b) > 5e-4 for *_, a, b in random_rows)} of {len(random_rows)}: "
              + (", ".join(f"{ds} {st} {a:.3f} -> {b:.3f}" for ds, st, a, b in random_rows if abs(a - b) > 5e-4)
                 or "none") + "."]
    lines.append(f"\n{time.perf_counter() - t0:.0f} s.\n")
    text = "\n".join(lines)
    (results / "quality_weight_space_ideas.md").write_text(text)
    (results / "quality_weight_space_ideas.json").write_text(json.dumps(
        [{"dataset": ds, "style": st, **{k: list(v) for k, v in out.items()}} for ds, st, out in rows]
        + [{"dataset": ds, "style": st, "part": "gp", **{k: list(v) for k, v in out.items()}}
           for ds, st, _, out in rows_gp]))
    print(text)
