"""The experiments of issue 8. `main()` runs them all, writes bench/results/quality.md, quality.json and the
PNG plots, and prints the summary table.

Environment: CGP_QUALITY_FRAMES caps the frames per track (default 3300: the whole FACEGOOD tracks; the
facecap performance has 335); CGP_SHARED_DATA points at the data folder (default ../shared/data).
"""

from __future__ import annotations

import json
import os
import pathlib
import time
import warnings

import numpy as np

import cgp

from . import data, global_ica, ikemoto, keyframe, libcgp_method, metrics, no_edit, spacetime, styles, weight_space

RESULTS = data.REPO / "bench" / "results"
NS = (3, 12, 20, 30)
SELECTIONS = ("recommended", "even")
METHODS = ("no_edit", "constant_offset", "time_interp", "ikemoto_gp", "global_ica", "libcgp_zero_mean",
           "libcgp")
LABELS = {"no_edit": "no edit", "constant_offset": "constant offset",
          "time_interp": "key-frame propagation (multires. time interp.)",
          "ikemoto_gp": "plain GP, global PCA (Ikemoto 2009)", "global_ica": "global ICA + GP + constraints",
          "libcgp_zero_mean": "libcgp, zero-mean GP (paper)", "libcgp": "libcgp default (identity mean)",
          "libcgp_no_keep_speech": "libcgp default without KeepSpeech",
          "libcgp_keep_offset": "libcgp default, KeepSpeech(offset='style')", "spacetime": "space-time Eq. 8-11",
          "libcgp_regions": "libcgp + Regions(['mouth'])", "truth": "ground truth",
          "mesh_floor": "true markers through the mesh path"}


class Context:
    """One dataset with everything fitted once: the sequence, its region and global models, the key frames."""

    def __init__(self, ds: data.Dataset, with_mesh: bool):
        self.ds = ds
        self.rig = ds.rig
        self.names = ds.names
        self.seq = ds.sequence()
        self.orig = self.seq.markers
        self.layout = self.seq.layout
        t0 = time.perf_counter()
        self.model = libcgp_method.fit_model(self.seq)
        t1 = time.perf_counter()
        self.gmodel = global_ica.fit_model(self.seq)
        self.fit_times = {"region_model": t1 - t0, "global_model": time.perf_counter() - t1}
        F = len(self.orig)
        rec = cgp.EditSession(self.seq, region_model=self.model).recommend_keyframes(max(NS))
        self.keys = {}
        for n in NS:   # greedy choice order: the first n of the 30 are the n-frame recommendation
            self.keys[("recommended", n)] = np.sort(rec[:n])
            self.keys[("even", n)] = np.unique(np.round(np.linspace(0, F - 1, n)).astype(np.int64))
        self.X = self.model.encode(self.orig)
        # which key frames catch the mouth open (the top 20% of the inner-lip gap)
        gap = metrics.lip_gap(self.orig, self.layout)
        self.open_frames = gap >= np.quantile(gap, 0.8)
        self.open_hits = {f"{s}_{n}": int(self.open_frames[k].sum()) for (s, n), k in self.keys.items()}
        self.mesher = None
        if with_mesh:
            mv = self.rig.marker_vertices
            self.mesher = cgp.ThinShellDeformer(self.rig.neutral, self.rig.faces, mv)
            self.orig_mesh = self.rig.mesh(ds.W)

    def mesh(self, markers):
        """The edited mesh of a marker prediction: each frame's own mesh plus the thin-shell deformation of the
        marker edit (the path cgp.EditSession uses for a mesh sequence, with the rig's neutral face as the rest
        mesh), the same for every method."""
        mv = self.rig.marker_vertices
        rest_h = self.rig.neutral[mv]
        disp = self.mesher.deform_sequence(rest_h[None] + (markers - self.orig)) - self.rig.neutral[None]
        return self.orig_mesh + disp


def predict_all(ctx: Context, keys, edited, constraints, with_extra=True):
    """Every method's (F, M, 3) prediction and run time for one edit."""
    out = {}

    def timed(name, fn):
        t0 = time.perf_counter()
        out[name] = (fn(), time.perf_counter() - t0)

    timed("no_edit", lambda: no_edit.predict(ctx.orig, keys, edited))
    timed("constant_offset", lambda: keyframe.constant_offset(ctx.orig, keys, edited))
    timed("time_interp", lambda: keyframe.multiresolution(ctx.orig, keys, edited))
    timed("ikemoto_gp", lambda: ikemoto.predict(ctx.orig, keys, edited))
    r, _, t = libcgp_method.run(ctx.seq, keys, edited, constraints, model=ctx.gmodel)
    out["global_ica"] = (r.markers, t)
    r, _, t = libcgp_method.run(ctx.seq, keys, edited, constraints, mean="zero", model=ctx.model)
    out["libcgp_zero_mean"] = (r.markers, t)
    r, style, t = libcgp_method.run(ctx.seq, keys, edited, constraints, model=ctx.model)
    out["libcgp"] = (r.markers, t)
    if with_extra and constraints:
        r, _, t = libcgp_method.run(ctx.seq, keys, edited, (), model=ctx.model)
        out["libcgp_no_keep_speech"] = (r.markers, t)
        shifted = [cgp.KeepSpeech(offset="style") if type(c) is cgp.KeepSpeech else c for c in constraints]
        r, _, t = libcgp_method.run(ctx.seq, keys, edited, shifted, model=ctx.model)
        out["libcgp_keep_offset"] = (r.markers, t)
    return out, style


def near_far(ctx, keys, err_frames, held):
    """Mean held-out error on the third of frames nearest to a key frame in feature space / on the farthest
    third (the paper's Fig. 7 effect)."""
    X = ctx.X
    d = np.min(np.linalg.norm(X[held][:, None, :] - X[keys][None], axis=-1), axis=1)
    q1, q2 = np.quantile(d, [1 / 3, 2 / 3])
    near, far = err_frames[d <= q1].mean(), err_frames[d >= q2].mean()
    return float(near), float(far)


def main_experiment(ctx: Context, rows: list, curves: dict):
    ds = ctx.ds
    for sname, sfn in styles.STYLES.items():
        Wt = sfn(ds.W, ctx.names)
        truth = ctx.rig.markers(Wt)
        truth_mesh = ctx.rig.mesh(Wt) if ctx.mesher is not None else None
        constraints = [cgp.KeepSpeech()] if sname == "sadder" else []
        for sel in SELECTIONS:
            for n in NS:
                keys = ctx.keys[(sel, n)]
                held = np.setdiff1d(np.arange(len(truth)), keys)
                preds, _ = predict_all(ctx, keys, truth[keys], constraints)
                for m, (P, t) in preds.items():
                    row = dict(dataset=ds.name, style=sname, selection=sel, N=int(n), method=m, seconds=t,
                               rmse_mm=metrics.rmse(P[held], truth[held]),
                               edit_mm=metrics.rmse(truth[held], ctx.orig[held]),
                               rel=metrics.relative(P[held], truth[held], ctx.orig[held]),
                               jitter=metrics.jitter_ratio(P, truth))
                    if sname == "sadder":
                        row["lipsync_mm"] = metrics.lip_sync_error(P[held], ctx.orig[held], ctx.layout)
                        row["truth_lipsync_mm"] = metrics.lip_sync_error(truth[held], ctx.orig[held], ctx.layout)
                    if m in ("libcgp", "libcgp_zero_mean"):
                        row["near_mm"], row["far_mm"] = near_far(ctx, keys,
                                                                 metrics.per_frame_rmse(P[held], truth[held]), held)
                    if truth_mesh is not None and m != "no_edit":
                        row["mesh_rmse_mm"] = metrics.rmse(ctx.mesh(P)[held], truth_mesh[held])
                    elif truth_mesh is not None:
                        row["mesh_rmse_mm"] = metrics.rmse(ctx.orig_mesh[held], truth_mesh[held])
                    rows.append(row)
                if truth_mesh is not None:   # a perfect marker prediction through the same mesh path
                    rows.append(dict(dataset=ds.name, style=sname, selection=sel, N=int(n), method="mesh_floor",
                                     seconds=0.0, rel=0.0, mesh_rmse_mm=metrics.rmse(ctx.mesh(truth)[held],
                                                                                    truth_mesh[held])))
                if sel == "recommended" and n == 12:
                    curves[(ds.name, sname)] = {
                        "keys": keys.tolist(),
                        "per_frame": {m: np.round(metrics.per_frame_rmse(P, truth), 3).tolist()
                                      for m, (P, _) in preds.items()}}
                rel = {r["method"]: r["rel"] for r in rows if r["dataset"] == ds.name and r["style"] == sname
                       and r["selection"] == sel and r["N"] == n}
                print(f"  {ds.name:22s} {sname:16s} {sel:11s} N={n:2d}  " + "  ".join(
                    f"{m}={rel[m]:.3f}" for m in ("time_interp", "ikemoto_gp", "global_ica", "libcgp_zero_mean",
                                                  "libcgp")), flush=True)


def leak_experiment(ctx: Context, leak_rows: list, pictures: dict, n: int = 12):
    """Fig. 3: an edit of the mouth alone (mouthFrown), restricted with Regions(['mouth']) or not."""
    ds = ctx.ds
    truth = ctx.rig.markers(styles.frown_mouth(ds.W, ctx.names))
    keys = ctx.keys[("recommended", n)]
    held = np.setdiff1d(np.arange(len(truth)), keys)
    inside = np.array([r == "mouth" for r in ctx.layout.regions])
    preds, _ = predict_all(ctx, keys, truth[keys], [], with_extra=False)
    r, _, t = libcgp_method.run(ctx.seq, keys, truth[keys], [cgp.Regions(["mouth"])], model=ctx.model)
    preds["libcgp_regions"] = (r.markers, t)
    preds["truth"] = (truth, 0.0)
    for m, (P, t) in preds.items():
        if m == "no_edit":
            continue
        leak_rows.append(dict(dataset=ds.name, method=m, N=n, seconds=t,
                              leak=metrics.leakage(P[held], ctx.orig[held], inside),
                              outside_mm=float(np.sqrt(np.sum((P[held] - ctx.orig[held]) ** 2, -1)[:, ~inside].mean())),
                              rel=metrics.relative(P[held], truth[held], ctx.orig[held])
                              if m != "truth" else 0.0))
    # the held-out frame with the largest true edit, for the picture
    f = int(held[np.argmax(metrics.per_frame_rmse(truth[held], ctx.orig[held]))])
    pictures[ds.name] = {"frame": f, "rest": np.round(ctx.orig[f], 3).tolist(), "inside": inside.tolist(),
                         "disp": {m: np.round(np.linalg.norm(preds[m][0][f] - ctx.orig[f], axis=-1), 4).tolist()
                                  for m in ("truth", "libcgp_regions", "libcgp", "global_ica", "ikemoto_gp")}}


def constraint_experiment(ctx: Context, con_rows: list, n: int = 12, scale: float = 1.2):
    """Fig. 4: a mouth-width constraint (scale x the original width on every frame) on top of a learnt style
    (sadder, n recommended key frames): libcgp's soft-constrained solve in feature space against the
    space-time method of Eq. 8-11 on the marker trajectories, started from the same unconstrained prediction."""
    ds = ctx.ds
    truth = ctx.rig.markers(styles.sadder(ds.W, ctx.names))
    keys = ctx.keys[("recommended", n)]
    a, b = ctx.layout.role("mouth_corner_left"), ctx.layout.role("mouth_corner_right")
    target = scale * np.linalg.norm(ctx.orig[:, a] - ctx.orig[:, b], axis=-1)
    want = (scale - 1.0) * np.linalg.norm(ctx.orig[:, a] - ctx.orig[:, b], axis=-1)   # the requested change
    base, _, t_base = libcgp_method.run(ctx.seq, keys, truth[keys], (), model=ctx.model)
    P0 = base.markers
    res = {"unconstrained": (P0, t_base)}
    r, _, t = libcgp_method.run(ctx.seq, keys, truth[keys], [cgp.MouthWidth(scale=scale)], model=ctx.model)
    res["libcgp"] = (r.markers, t)
    r, _, t = libcgp_method.run(ctx.seq, keys, truth[keys], [cgp.MouthWidth(scale=scale)], model=ctx.gmodel)
    res["global_ica"] = (r.markers, t)
    t0 = time.perf_counter()
    Y, _, info = spacetime.solve(P0, [(a, b, target, 1.0)])
    res["spacetime"] = (Y, time.perf_counter() - t0)
    for m, (P, t) in res.items():
        resid = metrics.distance_residual(P, a, b, target)
        con_rows.append(dict(dataset=ds.name, method=m, seconds=t,
                             residual_mm=float(np.sqrt(np.mean(resid ** 2))),
                             residual_rel=float(np.sqrt(np.mean(resid ** 2)) / np.sqrt(np.mean(want ** 2))),
                             from_unconstrained_mm=metrics.rmse(P, P0), from_original_mm=metrics.rmse(P, ctx.orig),
                             rig_residual_mm=metrics.rig_residual(P, ctx.rig),
                             local_stretch_mm=metrics.local_stretch(P, P0, (a, b), ctx.orig[ctx.seq.neutral]),
                             jitter=metrics.jitter_ratio(P, P0)))


UNITS = {"mm": 1.0, "cm": 0.1, "m": 1e-3, "in": 1 / 25.4}


def units_experiment(ctx: Context, unit_rows: list, n: int = 12):
    """The N = 12 summary of libcgp (default) with the same take and edits declared in m, cm, mm and inches:
    the relative error must be the same in every unit (issue 13). The region model is fitted anew in each."""
    ds = ctx.ds
    keys = ctx.keys[("recommended", n)]
    held = np.setdiff1d(np.arange(len(ctx.orig)), keys)
    for sname, sfn in styles.STYLES.items():
        truth = ctx.rig.markers(sfn(ds.W, ctx.names))
        constraints = [cgp.KeepSpeech()] if sname == "sadder" else []
        for unit, f in UNITS.items():
            seq = ctx.seq.to_units(unit) if unit != ctx.seq.units else ctx.seq
            r, _, t = libcgp_method.run(seq, keys, truth[keys] * f, constraints, model=None)
            unit_rows.append(dict(dataset=ds.name, style=sname, units=unit, seconds=t,
                                  rel=metrics.relative(r.markers[held] / f, truth[held], ctx.orig[held])))


#: The mid-level constraints of issue 13, each asked on every frame on top of the learnt "sadder" style.
def _mid_constraints(layout, orig):
    return [("MouthWidth(scale=1.05)", cgp.MouthWidth(scale=1.05)),
            ("MouthHeight(scale=1.2)", cgp.MouthHeight(scale=1.2)),
            ("EyeOpenness('left', scale=0.8)", cgp.EyeOpenness("left", scale=0.8)),
            ("BrowHeight('left', scale=1.1)", cgp.BrowHeight("left", scale=1.1))]


def _position_constraint(layout, orig, keys, f):
    """MarkerPosition on the first frame that is not a key: the left mouth corner 1 mm (x f) up from its input."""
    frame = int(np.setdiff1d(np.arange(len(orig)), keys)[0])
    m = layout.role("mouth_corner_left")
    return ("MarkerPosition(mouth corner +1 mm, 1 frame)",
            cgp.MarkerPosition(m, (orig[frame, m] + np.array([0.0, 1.0, 0.0])) * f, frames=(frame, frame + 1)))


def mid_constraint_experiment(ctx: Context, rows: list, n: int = 12):
    """Each mid-level constraint alone with the default weight on a learnt style (sadder, N = 12 recommended):
    the change each frame asked for (|C| at the GP mean), what was achieved and the share missed (residual /
    requested), from the solver's own report; in mm and in m (the shares must agree)."""
    ds = ctx.ds
    truth = ctx.rig.markers(styles.sadder(ds.W, ctx.names))
    keys = ctx.keys[("recommended", n)]
    for unit, f in (("mm", 1.0), ("m", 1e-3)):
        seq = ctx.seq.to_units(unit) if unit != ctx.seq.units else ctx.seq
        for name, c in _mid_constraints(ctx.layout, ctx.orig) + [_position_constraint(ctx.layout, ctx.orig, keys, f)]:
            r, _, t = libcgp_method.run(seq, keys, truth[keys] * f, [c], model=None)
            reps = [fr for fr in r.report["frames"] if fr.active[0] and fr.requested[0] > 0]
            req = np.array([fr.requested[0] for fr in reps]) / f
            res = np.array([fr.residual[0] for fr in reps]) / f
            share = res / req
            rows.append(dict(dataset=ds.name, constraint=name, units=unit, frames=len(reps), seconds=t,
                             requested_mm=float(np.sqrt(np.mean(req ** 2))),
                             achieved_mm=float(np.sqrt(np.mean((req - res) ** 2))),
                             share_missed_median=float(np.median(share)), share_missed_max=float(share.max()),
                             all_met=float(np.mean([fr.all_met for fr in r.report["frames"]]))))


def transfer_experiment(src: Context, dst: Context, tr_rows: list):
    """Styles learnt on one track (recommended key frames) applied to another track of the same performer."""
    for sname, sfn in styles.STYLES.items():
        truth_src = src.rig.markers(sfn(src.ds.W, src.names))
        truth = dst.rig.markers(sfn(dst.ds.W, dst.names))
        constraints = [cgp.KeepSpeech()] if sname == "sadder" else []
        for n in NS:
            keys = src.keys[("recommended", n)]
            for mean in ("identity", "zero"):
                s = cgp.EditSession(src.seq, region_model=src.model)
                for f in keys:
                    s.edit(int(f), truth_src[f])
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")
                    style = s.learn(mean=mean)
                    for guard in (True, False):
                        t0 = time.perf_counter()
                        P = style.apply(dst.seq, constraints, guard=guard).markers
                        tr_rows.append(dict(source=src.ds.name, target=dst.ds.name, style=sname, N=int(n),
                                            method="libcgp" if mean == "identity" else "libcgp_zero_mean",
                                            guard=guard, seconds=time.perf_counter() - t0,
                                            rel=metrics.relative(P, truth, dst.orig),
                                            rmse_mm=metrics.rmse(P, truth)))
                    if mean == "identity" and constraints:  # KeepSpeech holding the input + the style's offset
                        shifted = [cgp.KeepSpeech(offset="style") if type(c) is cgp.KeepSpeech else c
                                   for c in constraints]
                        t0 = time.perf_counter()
                        P = style.apply(dst.seq, shifted, guard=True).markers
                        tr_rows.append(dict(source=src.ds.name, target=dst.ds.name, style=sname, N=int(n),
                                            method="libcgp_keep_offset", guard=True,
                                            seconds=time.perf_counter() - t0,
                                            rel=metrics.relative(P, truth, dst.orig), rmse_mm=metrics.rmse(P, truth)))
            P = ikemoto_transfer(src, dst, keys, truth_src[keys])
            tr_rows.append(dict(source=src.ds.name, target=dst.ds.name, style=sname, N=int(n), method="ikemoto_gp",
                                guard=False, seconds=0.0, rel=metrics.relative(P, truth, dst.orig),
                                rmse_mm=metrics.rmse(P, truth)))


def ikemoto_transfer(src, dst, keys, edited):
    pca = ikemoto.GlobalPCA(np.concatenate([src.orig, edited]))
    gp = ikemoto.PlainGP().fit(pca.encode(src.orig[keys]), pca.encode(edited))
    return pca.decode(gp.predict(pca.encode(dst.orig)), dst.orig.shape[1:])


def main():
    if not data.available():
        raise SystemExit(f"bench.quality needs the real face data under {data.SHARED} (see its README)")
    np.seterr(all="ignore")
    t_start = time.perf_counter()
    max_frames = int(os.environ.get("CGP_QUALITY_FRAMES", "3300"))
    RESULTS.mkdir(parents=True, exist_ok=True)
    rows, curves, leak_rows, pictures, con_rows, tr_rows, ws_rows = [], {}, [], {}, [], [], []
    unit_rows, mid_rows = [], []
    setups = [("ict", "facecap", False), ("ict", "facegood_2_01", False), ("facecap", "facecap", True)]
    ctxs = {}
    for face, motion, mesh in setups:
        t0 = time.perf_counter()
        ctx = Context(data.load(face, motion, max_frames), with_mesh=mesh)
        ctxs[ctx.ds.name] = ctx
        print(f"== {ctx.ds.name}: {len(ctx.orig)} frames, {ctx.orig.shape[1]} markers, "
              f"{ctx.model.n_features} region features, {ctx.gmodel.n_features} global features "
              f"(set-up {time.perf_counter() - t0:.1f} s)", flush=True)
        main_experiment(ctx, rows, curves)
        if face == "ict":
            leak_experiment(ctx, leak_rows, pictures)
        constraint_experiment(ctx, con_rows)
        units_experiment(ctx, unit_rows)
        mid_constraint_experiment(ctx, mid_rows)
        weight_space.experiment(ctx, ws_rows)
    dst = Context(data.load("ict", "facegood_2_02", max_frames), with_mesh=False)
    print(f"== transfer {ctxs['ict+facegood_2_01'].ds.name} -> {dst.ds.name} ({len(dst.orig)} frames)", flush=True)
    transfer_experiment(ctxs["ict+facegood_2_01"], dst, tr_rows)
    # and to another kind of motion on the same face: a speech track's style on an expression take, whose
    # frames are mostly unlike anything the style was learnt on (the guard's case)
    print(f"== transfer ict+facegood_2_01 -> ict+facecap", flush=True)
    transfer_experiment(ctxs["ict+facegood_2_01"], ctxs["ict+facecap"], tr_rows)
    total = time.perf_counter() - t_start
    meta = {"max_frames": max_frames, "seconds": total,
            "datasets": {k: {"frames": len(c.orig), "source_frames": [int(c.ds.frames[0]), int(c.ds.frames[-1])],
                             "markers": int(c.orig.shape[1]), "region_features": int(c.model.n_features),
                             "global_features": int(c.gmodel.n_features), "fit_seconds": c.fit_times,
                             "open_hits": c.open_hits,
                             "keys": {f"{s}_{n}": c.keys[(s, n)].tolist() for s, n in c.keys}}
                         for k, c in list(ctxs.items()) + [(dst.ds.name, dst)]}}
    blob = {"meta": meta, "rows": rows, "leak": leak_rows, "constraint": con_rows, "transfer": tr_rows,
            "units": unit_rows, "mid_constraints": mid_rows,
            "weight_space": ws_rows,
            "curves": {f"{a}|{b}": v for (a, b), v in curves.items()}, "pictures": pictures}
    (RESULTS / "quality.json").write_text(json.dumps(blob, separators=(",", ":")))
    from . import report
    summary = report.write(blob, RESULTS)
    print(summary)
    print(f"total {time.perf_counter() - t_start:.0f} s")


def main_weight_space():
    """Only the weight-space experiment (issue 15), its rows replacing those of the last full run's
    quality.json; quality.md rewritten from it (the other sections unchanged)."""
    if not data.available():
        raise SystemExit(f"bench.quality needs the real face data under {data.SHARED} (see its README)")
    path = RESULTS / "quality.json"
    if not path.exists():
        raise SystemExit(f"{path} not found: run the whole harness first (make quality)")
    np.seterr(all="ignore")
    t_start = time.perf_counter()
    max_frames = int(os.environ.get("CGP_QUALITY_FRAMES", "3300"))
    ws_rows = []
    for face, motion, mesh in [("ict", "facecap", False), ("ict", "facegood_2_01", False), ("facecap", "facecap", True)]:
        t0 = time.perf_counter()
        ctx = Context(data.load(face, motion, max_frames), with_mesh=mesh)
        print(f"== {ctx.ds.name}: {len(ctx.orig)} frames (set-up {time.perf_counter() - t0:.1f} s)", flush=True)
        weight_space.experiment(ctx, ws_rows)
    blob = json.loads(path.read_text())
    blob["weight_space"] = ws_rows
    blob["meta"]["weight_space_seconds"] = time.perf_counter() - t_start
    path.write_text(json.dumps(blob, separators=(",", ":")))
    from . import report
    report.write(blob, RESULTS)
    print(weight_space.section(ws_rows))
    print(f"total {time.perf_counter() - t_start:.0f} s")

