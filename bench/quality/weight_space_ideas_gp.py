"""Weight space (issue 15), session 7: alternatives for the weight-space GP itself (its inputs, its outputs, its
hyper-parameters) measured on every pair and not adopted, for ICT + FACEGOOD 2_01 exaggerate_open. Prototypes
in numpy on the library's pieces (its GP with fixed or fitted hyper-parameters, its closed-form leave-one-out,
its C inverse rig), run by `python -m bench.quality --weight-space-ideas` after weight_space_ideas.py; the
table is appended to bench/results/quality_weight_space_ideas.md.

Every idea is a prediction of the edited weights on all frames and of the key frames' leave-one-out edited
weights, used as "weights" (clipped to [0, 1]) and as "both" (the marker-space edit's markers solved toward it
by the C inverse rig, mu from cgp.weight_space.PRIOR_WEIGHTS by leave-one-out, as the library's "both"); the
cell is the one of the two with the lower leave-one-out error: held-out weight rel, that error in brackets, w
or b for which. "additive": a zero-mean GP of the edit w' - w; "gain": of (w' - w) / max(|w|, 0.05) (as
cgp.weight_space); isotropic or ARD by the lower leave-one-out error unless said.
- pca-in(v): the GP's input the take's input weights (all frames, no labels) in their first d principal
  directions, d the fewest explaining the share v of the variance (the paper's recipe for markers, Sec. 3.2).
- pca-in(loo): d in 1..15, 20, 25, 30 by the leave-one-out error of the prediction.
- out-pca: the key frames' edits (or gains) in their own principal directions, one GP per direction, each
  with its own hyper-parameters.
- loo-hp: the fitted length-scale(s) and magnitude scaled by factors on a grid (1/8..8 x 0.01..100) chosen by
  the leave-one-out error of the edited weights instead of the marginal likelihood (noise fixed, as the fit's).
- ls-bound(0.1): the length-scale's lower bound (GaussianProcess min_lengthscale_rel) 0.1 instead of 0.5 (the
  ARD fits on this pair sit at the bound for jawOpen and the lip shapes).
- per-output: each shape's edit its own GP (own hyper-parameters).
- se+lin: the kernel a SE + b (x.x' + c) (a linear trend beside the SE), all by the marginal likelihood.
- markers-in: the GP's input the markers of the input frame (the rig's forward of the weights).
- span: "both" with the weights restricted to the prior plus the span of the take's principal directions
  (99.9%) and the key frames' edits (unbounded least squares, clipped), the additive GP as the prior, the ridge
  mu in 1e-4..1 by leave-one-out.
- auto+pca-in: the library's five candidates and pca-in(0.99) (additive, gain; weights, both), the lowest
  leave-one-out error; auto+all: every candidate of the table (the library's "auto" is the first column).
"""

from __future__ import annotations

import warnings

import numpy as np

import cgp
from cgp import weight_space as lib_weight_space

IDEAS = ("pca-in(0.99) add", "pca-in(0.99) gain", "pca-in(loo) add", "pca-in(loo) gain", "out-pca add",
         "out-pca gain", "loo-hp add", "loo-hp gain", "ls-bound(0.1) add", "per-output add", "se+lin add",
         "markers-in gain", "span")
PCA_DIMS = tuple(range(1, 16)) + (20, 25, 30)
LS_FACTORS, MAG_FACTORS = np.geomspace(1 / 8, 8, 19), np.geomspace(1e-2, 1e2, 9)
SPAN_MUS = (1e-4, 1e-2, 0.1, 1.0)


def _rms(x) -> float:
    return float(np.sqrt(np.mean(np.square(x))))


def _gp(S, T, mean="zero", ard=None, **opts):
    """The library's GP, isotropic or ARD by the lower leave-one-out error (ard None) as cgp.weight_space."""
    fits = []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for a in ((False, True) if ard is None else (ard,)):
            gp = cgp.GaussianProcess(mean=mean, ard=a, **opts).fit(S, T)
            fits.append((_rms(gp.loo_residuals()), gp))
    return fits[1][1] if len(fits) == 2 and fits[1][0] < fits[0][0] * (1 - 1e-6) else fits[0][1]


class Model:
    """The additive or gain parametrisation: targets of the key frames and predictions back to weights."""

    def __init__(self, kind, S, Wk):
        self.kind, self.S = kind, S
        self.sc = np.ones_like(S) if kind == "add" else lib_weight_space.gain_scale(S)
        self.T = (Wk - S) / self.sc

    def weights(self, W, U):
        """Edited weights at inputs W from the GP's output U."""
        return W + (1.0 if self.kind == "add" else lib_weight_space.gain_scale(W)) * U

    def loo(self, loo_residuals):
        """The key frames' leave-one-out edited weights from the GP's leave-one-out residuals of T."""
        return self.S + self.sc * (self.T - loo_residuals)


def _predict(m, Sz, Xz, W, gp_fn=_gp):
    g = gp_fn(Sz, m.T)
    return m.weights(W, g.predict(Xz)[0]), m.loo(g.loo_residuals())


def pca_coords(W, d):
    """The take's weights in their first d principal directions (centred)."""
    mu = W.mean(0)
    Vt = np.linalg.svd(W - mu, full_matrices=False)[2]
    return (W - mu) @ Vt[:d].T


def pca_dims(W, share):
    ev = np.linalg.svd(W - W.mean(0), compute_uv=False) ** 2
    return int(np.searchsorted(np.cumsum(ev) / ev.sum(), share) + 1)


def _out_pca(m, S, W):
    """One GP per principal direction of the key frames' targets (its own hyper-parameters)."""
    s, Vt = np.linalg.svd(m.T, full_matrices=False)[1:]
    U, L = np.zeros((len(W), m.T.shape[1])), np.zeros_like(m.T)
    for v in Vt[s > 1e-9 * max(s[0], 1e-300)]:
        g = _gp(S, (m.T @ v)[:, None])
        U += g.predict(W)[0] @ v[None]
        L += g.loo_residuals() @ v[None]
    return m.weights(W, U), m.loo(L)


def _loo_hp(m, S, W, loo_err):
    """The ML fit's hyper-parameters scaled on a grid, the pair with the lowest leave-one-out weight error."""
    best = None
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for ard in (False, True):
            th0 = np.array(cgp.GaussianProcess(mean="zero", ard=ard).fit(S, m.T).theta, float)
            for f in LS_FACTORS:
                for gm in MAG_FACTORS:
                    th = th0 * np.r_[np.full(len(th0) - 1, f), gm]
                    try:
                        g = cgp.GaussianProcess(mean="zero", ard=ard).fit(S, m.T, theta=th, optimize=False)
                    except cgp.Error:
                        continue
                    L = m.loo(g.loo_residuals())
                    e = loo_err(L)
                    if best is None or e < best[0]:
                        best = (e, g, L)
    return m.weights(W, best[1].predict(W)[0]), best[2]


def _per_output(m, S, W):
    U, L = np.zeros((len(W), m.T.shape[1])), np.zeros_like(m.T)
    for k in np.where(np.ptp(m.T, axis=0) > 0)[0]:
        g = _gp(S, m.T[:, k:k + 1])
        U[:, k], L[:, k] = g.predict(W)[0][:, 0], g.loo_residuals()[:, 0]
    return m.weights(W, U), m.loo(L)


def _se_lin(m, S, W):
    """k = a exp(-|x - x'|^2 / 2 l^2) + b (x.x' + c) + noise, by the marginal likelihood (scipy), inputs and
    targets over the inputs' RMS radius (unit-free, as the library's GP)."""
    from scipy.optimize import minimize
    Ls = np.sqrt(np.mean(np.sum((S - S.mean(0)) ** 2, 1)))
    Sn, Wn, Tn = S / Ls, W / Ls, m.T / Ls
    n, D = Tn.shape

    def kern(th, A, B):
        a, ls, b, c = np.exp(th[:4])
        d2 = np.maximum((A * A).sum(1)[:, None] + (B * B).sum(1)[None] - 2 * A @ B.T, 0)
        return a * np.exp(-0.5 * d2 / ls ** 2) + b * (A @ B.T + c)

    def gram(th):
        return kern(th, Sn, Sn) + (np.exp(th[4]) + 1e-10) * np.eye(n)

    def nlml(th):
        try:
            C = np.linalg.cholesky(gram(th))
        except np.linalg.LinAlgError:
            return 1e10
        alpha = np.linalg.solve(C.T, np.linalg.solve(C, Tn))
        return 0.5 * np.sum(Tn * alpha) + D * np.sum(np.log(np.diag(C)))

    v = np.var(Tn) + 1e-12
    bounds = [(-30, 10), (np.log(0.1), 5), (-30, 10), (-10, 5), (-25, 5)]
    best = min((minimize(nlml, np.log([v, l0, v, 1.0, 1e-4 * v]), method="L-BFGS-B", bounds=bounds)
                for l0 in (0.5, 1.0, 2.0)), key=lambda r: r.fun)
    Ki = np.linalg.inv(gram(best.x))
    alpha = Ki @ Tn
    return m.weights(W, kern(best.x, Wn, Sn) @ alpha * Ls), m.loo(alpha / np.diag(Ki)[:, None] * Ls)


def _orth_rows(A, tol=1e-6):
    s, Vt = np.linalg.svd(A, full_matrices=False)[1:]
    return Vt[s > tol * max(s[0], 1e-300)]


def _span_basis(p):
    """Orthonormal rows spanning the take's principal directions (99.9% of the variance) and the key edits."""
    W = p.W
    return _orth_rows(np.vstack([np.linalg.svd(W - W.mean(0), full_matrices=False)[2][:pca_dims(W, 0.999)],
                                 p.Wk - p.S]))


def _span_solve(rig, inv, M, P, Q, mu):
    """w = P + c Q minimising |markers(w) - M|^2 + s mu |c|^2 (s: the C solve's scale), clipped to [0, 1]."""
    K = P.shape[1]
    b0 = rig.markers(np.zeros(K)).ravel()
    A = Q @ (rig.markers(np.eye(K)).reshape(K, -1) - b0)
    R = M.reshape(len(M), -1) - b0 - (rig.markers(P).reshape(len(P), -1) - b0)
    C = np.linalg.solve(A @ A.T + inv.scale * mu * np.eye(len(Q)), A @ R.T).T
    return np.clip(P + C @ Q, 0, 1)


def _cand(p, P, L):
    """(held-out weight rel, leave-one-out weight RMS, "w" / "b") of the prediction P (all frames) with the key
    frames' leave-one-out L, alone or as the prior of "both", whichever has the lower leave-one-out error."""
    P, L = np.clip(P, 0, 1), np.clip(L, 0, 1)
    w = (p.rel(P), p.loo_err(L), "w")
    by_mu = {mu: p.loo_err(p.inv.solve_toward(p.loo_m, L, mu)[0]) for mu in lib_weight_space.PRIOR_WEIGHTS}
    mu = min(by_mu, key=by_mu.get)
    b = (p.rel(p.inv.solve_toward(p.Mm, P, mu)[0]), by_mu[mu], "b")
    return b if b[1] < w[1] else w


def _auto_with(p, cands):
    """The library's "auto" with more candidates: the lowest leave-one-out error (ties: the library's)."""
    best = (p.auto_rel, p.auto_loo, "library")
    for name, c in cands.items():
        if c[1] < best[1] * (1 - 1e-6):
            best = (c[0], c[1], name)
    return best


def _pca_in(p, models):
    Z = pca_coords(p.W, pca_dims(p.W, 0.99))
    return {f"pca-in(0.99) {k}": _cand(p, *_predict(m, Z[p.frames], Z, p.W)) for k, m in models.items()}


def auto_pca_in(p):
    """auto+pca-in's held-out weight rel (the one candidate that passes the adoption rule on the N_KEYS
    recommended key frames), for the check on other key sets."""
    return _auto_with(p, _pca_in(p, {k: Model(k, p.S, p.Wk) for k in ("add", "gain")}))[0]


def pair(p) -> dict:
    """{idea: (held-out weight rel, leave-one-out weight RMS, "w" or "b")} and "auto+pca-in", "auto+all" for
    one pair's setup `p` (weight_space_ideas.Setup)."""
    W, S, Wk, frames = p.W, p.S, p.Wk, p.frames
    models = {k: Model(k, S, Wk) for k in ("add", "gain")}
    out = _pca_in(p, models)
    for k, m in models.items():
        by_d = [_cand(p, *_predict(m, Zd[frames], Zd, W)) for Zd in (pca_coords(W, d) for d in PCA_DIMS
                                                                     if d <= W.shape[1])]
        out[f"pca-in(loo) {k}"] = min(by_d, key=lambda c: c[1])
        out[f"out-pca {k}"] = _cand(p, *_out_pca(m, S, W))
        out[f"loo-hp {k}"] = _cand(p, *_loo_hp(m, S, W, p.loo_err))
    add = models["add"]
    out["ls-bound(0.1) add"] = _cand(p, *_predict(add, S, W, W, lambda a, b: _gp(a, b, min_lengthscale_rel=0.1)))
    out["per-output add"] = _cand(p, *_per_output(add, S, W))
    out["se+lin add"] = _cand(p, *_se_lin(add, S, W))
    Mk = p.rig.markers(W).reshape(len(W), -1)
    out["markers-in gain"] = _cand(p, *_predict(models["gain"], Mk[frames], Mk, W))
    Pa, La = (np.clip(x, 0, 1) for x in _predict(add, S, W, W))
    Q = _span_basis(p)
    span = [(p.rel(_span_solve(p.rig, p.inv, p.Mm, Pa, Q, mu)),
             p.loo_err(_span_solve(p.rig, p.inv, p.loo_m, La, Q, mu)), "b") for mu in SPAN_MUS]
    out["span"] = min(span, key=lambda c: c[1])
    out["auto+pca-in"] = _auto_with(p, {k: out[k] for k in ("pca-in(0.99) add", "pca-in(0.99) gain")})
    out["auto+all"] = _auto_with(p, {k: out[k] for k in IDEAS})
    return out


def jaw_bins(p, P, bins=((-1, 0.01), (0.01, 0.05), (0.05, 0.1), (0.1, 0.2), (0.2, 0.3), (0.3, 0.5), (0.5, 2))):
    """The share of the held-out squared weight error of prediction P in each jawOpen bin (frames, share)."""
    jaw = p.W[p.held, p.names.index("jawOpen")]
    e2 = np.sum((np.clip(P[p.held], 0, 1) - p.Wt[p.held]) ** 2, 1)
    return [(int(m.sum()), float(e2[m].sum() / e2.sum())) for m in ((jaw > lo) & (jaw <= hi) for lo, hi in bins)]


def shape_shares(p, P, top=6):
    """The shapes with the largest shares of prediction P's held-out squared weight error: [(name, share)]."""
    e2 = np.sum((np.clip(P[p.held], 0, 1) - p.Wt[p.held]) ** 2, 0)
    return [(p.names[k], float(e2[k] / e2.sum())) for k in np.argsort(-e2)[:top]]


def span_notes(p) -> str:
    """Why "span" cannot help: the rig at the markers restricted to the span is still ill-conditioned, and the
    marker-space edit's markers solved in it (ridge 1e-4, from the input weights) stay far off, while the truth's
    own markers are solved almost exactly."""
    W, K = p.W, p.W.shape[1]
    B = p.rig.markers(np.eye(K)).reshape(K, -1) - p.rig.markers(np.zeros(K)).ravel()
    Q = _span_basis(p)
    sv, sv_q = np.linalg.svd(B, compute_uv=False), np.linalg.svd(Q @ B, compute_uv=False)
    edit = p.rel(_span_solve(p.rig, p.inv, p.Mm, W, Q, 1e-4))
    truth = p.rel(_span_solve(p.rig, p.inv, p.rig.markers(p.Wt), W, Q, 1e-4))
    return (f"the span has {len(Q)} dimensions; the rig's smallest / largest singular value at the markers"
            f" {sv_q[-1] / sv_q[0]:.4f} in it ({sv[-1] / sv[0]:.4f} over all {K} shapes); the marker-space edit's"
            f" markers solved in it from the input weights (ridge 1e-4): held-out weight rel {edit:.3f}, the truth's"
            f" markers {truth:.3f}")


def table(rows) -> str:
    """rows: (dataset, style, library's (rel, loo), pair's dict)."""
    cols = ("library",) + IDEAS + ("auto+pca-in", "auto+all")
    lines = ["| data | style | " + " | ".join(cols) + " |", "|" + "---|" * (2 + len(cols))]
    for ds, st, lib, out in rows:
        cells = [f"{lib[0]:.3f} ({lib[1]:.4f})"] + [f"{out[c][0]:.3f} ({out[c][1]:.4f}) {out[c][2]}"
                                                   for c in cols[1:]]
        lines.append(f"| {ds} | {st} | " + " | ".join(cells) + " |")
    return "\n".join(lines)
