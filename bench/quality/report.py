"""quality.md and the PNG plots from the results of bench.quality.run (the dict also saved as quality.json)."""

from __future__ import annotations

import pathlib
from collections import defaultdict

import numpy as np

from .run import LABELS, METHODS, NS

# the sadder-only variants of libcgp (KeepSpeech left out, or holding the speech features at input + the
# style's mean edit)
KEEP_VARIANTS = ("libcgp_no_keep_speech", "libcgp_keep_offset")

CORE = ("constant_offset", "time_interp", "ikemoto_gp", "global_ica", "libcgp_zero_mean", "libcgp")
SHORT = {"no_edit": "none", "constant_offset": "const", "time_interp": "time-interp", "ikemoto_gp": "Ikemoto GP",
         "global_ica": "global ICA", "libcgp_zero_mean": "cgp zero-mean", "libcgp": "cgp default",
         "libcgp_no_keep_speech": "cgp default, no KeepSpeech", "libcgp_keep_offset": "cgp, KeepSpeech+offset",
         "spacetime": "space-time",
         "libcgp_regions": "cgp + Regions", "truth": "truth", "unconstrained": "cgp, no constraint",
         "mesh_floor": "mesh floor"}


def _f(v, d=3):
    if v is None or (isinstance(v, float) and not np.isfinite(v)):
        return "-"
    return f"{v:.{d}f}"


def _table(header, rows):
    out = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    out += ["| " + " | ".join(str(c) for c in r) + " |" for r in rows]
    return "\n".join(out)


def _index(rows):
    ix = {}
    for r in rows:
        ix[(r["dataset"], r["style"], r["selection"], r["N"], r["method"])] = r
    return ix


def _datasets(rows):
    return list(dict.fromkeys(r["dataset"] for r in rows))


def _styles(rows):
    return list(dict.fromkeys(r["style"] for r in rows))


def summary_table(blob, sel="recommended", n=12, key="rel"):
    rows, ix = blob["rows"], _index(blob["rows"])
    methods = [m for m in METHODS if m != "no_edit"] + list(KEEP_VARIANTS)
    body = []
    for ds in _datasets(rows):
        for st in _styles(rows):
            r = [ds, st, _f(ix[(ds, st, sel, n, "no_edit")]["edit_mm"], 2)]
            for m in methods:
                x = ix.get((ds, st, sel, n, m))
                r.append(_f(x[key]) if x else "-")
            body.append(r)
    return _table(["data", "style", "edit RMS mm"] + [SHORT[m] for m in methods], body)


def vs_n_table(blob, ds, key="rel", extra=()):
    rows, ix = blob["rows"], _index(blob["rows"])
    body = []
    for st in _styles(rows):
        for m in METHODS + KEEP_VARIANTS + tuple(extra):
            if (ds, st, "even", 3, m) not in ix:
                continue
            body.append([st, SHORT[m]] + [_f(ix[(ds, st, sel, n, m)][key]) for sel in ("recommended", "even")
                                          for n in NS])
    hdr = ["style", "method"] + [f"rec N={n}" for n in NS] + [f"even N={n}" for n in NS]
    return _table(hdr, body)


def plots(blob, out: pathlib.Path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    rows, ix = blob["rows"], _index(blob["rows"])
    dss, sts = _datasets(rows), _styles(rows)
    colors = dict(zip(METHODS + KEEP_VARIANTS, plt.cm.tab10.colors))
    fig, axes = plt.subplots(len(dss), len(sts), figsize=(5 * len(sts), 3.6 * len(dss)), squeeze=False)
    for i, ds in enumerate(dss):
        for j, st in enumerate(sts):
            ax = axes[i][j]
            for m in METHODS:
                for sel, ls in (("recommended", "-"), ("even", ":")):
                    y = [ix[(ds, st, sel, n, m)]["rel"] for n in NS]
                    ax.plot(NS, y, ls, marker="o", ms=3, color=colors[m],
                            label=(LABELS[m] if sel == "recommended" else None))
            for m, col in zip(KEEP_VARIANTS, ("tab:pink", "tab:olive")):
                if (ds, st, "recommended", NS[0], m) in ix:
                    ax.plot(NS, [ix[(ds, st, "recommended", n, m)]["rel"] for n in NS], "--",
                            marker="x", ms=4, color=col, label=LABELS[m])
            ax.set_yscale("log")
            lo, hi = ax.get_ylim()
            ax.set_ylim(max(lo, 1e-3), hi)
            ax.axhline(1.0, color="k", lw=0.5)
            ax.set_title(f"{ds} / {st}", fontsize=9)
            ax.set_xticks(NS)
            ax.set_xlabel("edited frames N (solid: recommend_keyframes, dotted: evenly spaced)", fontsize=7)
            ax.set_ylabel("held-out rel. marker RMSE", fontsize=8)
    axes[0][0].legend(fontsize=6, loc="lower left")
    fig.tight_layout()
    fig.savefig(out / "quality_error_vs_n.png", dpi=80)
    plt.close(fig)

    curves = blob["curves"]
    keys = [k for k in curves if k.split("|")[1] in ("exaggerate_open", "brows_with_jaw")
            and k.split("|")[0] in ("ict+facegood_2_01", "ict+facecap")]
    fig, axes = plt.subplots(len(keys), 1, figsize=(12, 2.8 * len(keys)), squeeze=False)
    for ax, k in zip(axes[:, 0], keys):
        c = curves[k]
        for m in ("no_edit", "time_interp", "global_ica", "libcgp_zero_mean", "libcgp"):
            ax.plot(c["per_frame"][m], lw=0.7, color=colors[m], label=LABELS[m])
        for f in c["keys"]:
            ax.axvline(f, color="k", lw=0.4, alpha=0.5)
        ax.set_title(f"{k.replace('|', ' / ')}: per-frame marker RMSE (mm) to the truth, N = 12 recommended "
                     "key frames (vertical lines)", fontsize=9)
        if len(c["per_frame"]["libcgp"]) > 1200:
            ax.set_xlim(0, 1200)
            ax.set_title(ax.get_title() + " (first 1200 frames)", fontsize=9)
        ax.set_xlabel("frame")
        ax.set_ylabel("mm")
    axes[0][0].legend(fontsize=7, ncol=5, loc="upper right")
    fig.tight_layout()
    fig.savefig(out / "quality_per_frame.png", dpi=80)
    plt.close(fig)

    pics = blob["pictures"]
    names = ("truth", "libcgp_regions", "libcgp", "global_ica", "ikemoto_gp")
    fig, axes = plt.subplots(len(pics), len(names), figsize=(3.2 * len(names), 3.6 * len(pics)), squeeze=False)
    for i, (ds, p) in enumerate(pics.items()):
        rest = np.array(p["rest"])
        inside = np.array(p["inside"])
        vmax = max(max(p["disp"][m]) for m in names)
        for j, m in enumerate(names):
            ax = axes[i][j]
            d = np.array(p["disp"][m])
            ax.scatter(rest[:, 0], rest[:, 1], c=d, cmap="magma_r", vmin=0, vmax=vmax, s=28,
                       edgecolors=np.where(inside, "tab:blue", "none"), linewidths=0.8)
            ax.set_aspect("equal")
            ax.set_xticks([]), ax.set_yticks([])
            ax.set_title(f"{SHORT[m]}\n{ds} frame {p['frame']}", fontsize=8)
    fig.suptitle("Mouth-only edit (mouthFrown), N = 12: marker displacement from the original "
                 "(dark = large; blue rims = mouth region)", fontsize=9)
    fig.tight_layout()
    fig.savefig(out / "quality_region_leak.png", dpi=80)
    plt.close(fig)


def write(blob, out: pathlib.Path) -> str:
    out = pathlib.Path(out)
    plots(blob, out)
    rows, ix = blob["rows"], _index(blob["rows"])
    meta = blob["meta"]
    md = []
    md.append("# Quality against the paper's comparisons (issue 8)\n")
    md.append(f"Generated by `make quality` (`.venv/bin/python -m bench.quality`) in {meta['seconds']:.0f} s on "
              "this machine (2 shared cores). Raw numbers: `quality.json`. Deterministic except the run times.\n")
    md.append(METHOD_TEXT)
    ds_rows = [[k, v["frames"], f"{v['source_frames'][0]}..{v['source_frames'][1]}", v["markers"],
                v["region_features"], v["global_features"]] for k, v in meta["datasets"].items()]
    md.append(_table(["data (face+motion)", "frames", "source frames", "markers", "region features",
                      "global features"], ds_rows) + "\n")
    md.append("Key frames that catch the mouth open (inner-lip gap in the top 20% of the sequence's frames):\n")
    md.append(_table(["data"] + [f"{s} N={n}" for s in ("recommended", "even") for n in NS],
                     [[k] + [v["open_hits"][f"{s}_{n}"] for s in ("recommended", "even") for n in NS]
                      for k, v in meta["datasets"].items()]) + "\n")
    md.append("## Summary: held-out relative marker RMSE at N = 12 recommended key frames\n")
    md.append("rel = RMSE(prediction - truth) / RMSE(truth - original) over the frames that were not edited "
              "(0 perfect, 1 = as bad as no edit). `sadder` runs with KeepSpeech for every libcgp-based "
              "method (global ICA included); the last two columns are libcgp without it, and with "
              "KeepSpeech(offset='style') (the speech components keep the input's motion, shifted by the style's "
              "mean edit).\n")
    summ = summary_table(blob)
    md.append(summ + "\n")
    md.append("Same, evenly spaced key frames:\n")
    md.append(summary_table(blob, "even") + "\n")
    md.append("![error vs N](quality_error_vs_n.png)\n")
    md.append("## Error against N, per data set\n")
    for ds in _datasets(rows):
        md.append(f"### {ds}: relative held-out marker RMSE\n")
        md.append(vs_n_table(blob, ds) + "\n")
    md.append("### Held-out marker RMSE in mm\n")
    for ds in _datasets(rows):
        md.append(f"{ds}:\n")
        md.append(vs_n_table(blob, ds, "rmse_mm") + "\n")
    mesh = [r for r in rows if "mesh_rmse_mm" in r]
    if mesh:
        ds = mesh[0]["dataset"]
        md.append(f"## Mesh-vertex RMSE (mm) on {ds}\n")
        md.append("Every method's markers are turned into a mesh the same way as cgp.EditSession does for a mesh "
                  "sequence (each frame's own rig mesh plus the thin-shell deformation of the marker edit, "
                  "1,919 welded skin vertices); error against the rig's edited mesh on the held-out frames.\n")
        md.append("`mesh floor` = the true markers put through the same mesh path: the error no marker "
                  "prediction can go below with 90 markers and this deformer (the blendshapes' dense detail "
                  "between markers is not in the markers).\n")
        md.append(vs_n_table(blob, ds, "mesh_rmse_mm", extra=("mesh_floor",)) + "\n")
    md.append("## Lip sync (sadder, KeepSpeech on for the libcgp-based methods)\n")
    md.append("RMS difference (mm) of the inner-lip opening from the original's, held-out frames. The truth "
              "column is the style's own change of the opening (mouthFrown moves the lips a little), i.e. the "
              "lowest error a correct prediction would have against the *truth* is 0 but against the original it "
              "is this figure.\n")
    body = []
    for ds in _datasets(rows):
        for sel in ("recommended", "even"):
            for n in NS:
                r0 = ix[(ds, "sadder", sel, n, "libcgp")]
                body.append([ds, sel, n, _f(r0["truth_lipsync_mm"])] +
                            [_f(ix[(ds, "sadder", sel, n, m)]["lipsync_mm"])
                             for m in ("time_interp", "global_ica", "libcgp_zero_mean", "libcgp",
                                       "libcgp_no_keep_speech", "libcgp_keep_offset")])
    md.append(_table(["data", "keys", "N", "truth", "time-interp", "global ICA", "cgp zero-mean", "cgp default",
                      "cgp default, no KeepSpeech", "cgp, KeepSpeech(offset='style')"], body) + "\n")
    md.append("## Leakage outside an edit restricted with `Regions` (Fig. 3)\n")
    md.append("A mouth-only edit (mouthFrown +0.6) learnt from N = 12 recommended key frames. leak = RMS marker "
              "change outside the mouth region / inside it, held-out frames (the truth's own ratio is not 0: "
              "mouthFrown moves cheek and chin markers of other regions too). `cgp + Regions` applies "
              "Regions(['mouth']); global ICA cannot be restricted (its one region is the whole face).\n")
    md.append(_table(["data", "method", "leak", "outside change mm", "rel error", "s"],
                     [[r["dataset"], SHORT[r["method"]], _f(r["leak"]), _f(r["outside_mm"]), _f(r["rel"]),
                       _f(r["seconds"], 3)] for r in blob["leak"]]) + "\n")
    md.append("![region leak](quality_region_leak.png)\n")
    md.append("## Constraints: libcgp against the space-time method (Fig. 4, Eq. 8-11)\n")
    md.append("sadder learnt from 12 recommended key frames, then MouthWidth(scale=1.2) on every frame (target: "
              "1.2 x the original mouth-corner distance). space-time starts from libcgp's unconstrained "
              "prediction and solves Eq. 8-11 (a1 = 0.1, a2 = 5) on the marker trajectories. residual = RMS of "
              "(distance - target), also relative to the requested change; distances are marker RMSE; "
              "rig residual = RMS distance of the markers from the nearest face the blendshape rig can make "
              "(unbounded least squares; 0 for any blend of its shapes); jitter relative to the unconstrained "
              "prediction's.\n")
    md.append("local stretch = RMS change of the distances from each mouth corner to its 4 nearest markers, "
              "against the unconstrained prediction (how far the corners pull away from their neighbours).\n")
    md.append(_table(["data", "method", "residual mm", "residual / requested", "from unconstrained mm",
                      "from original mm", "local stretch mm", "rig residual mm", "jitter ratio", "s"],
                     [[r["dataset"], SHORT[r["method"]], _f(r["residual_mm"]), _f(r["residual_rel"]),
                       _f(r["from_unconstrained_mm"]), _f(r["from_original_mm"]), _f(r["local_stretch_mm"]),
                       _f(r["rig_residual_mm"]),
                       _f(r["jitter"], 2), _f(r["seconds"], 3)] for r in blob["constraint"]]) + "\n")
    if blob.get("units"):
        md.append("## The same in any unit (issue 13)\n")
        md.append("libcgp default, N = 12 recommended key frames: the same take and edits declared in mm, cm, m "
                  "and inches (the region model fitted anew in each unit); held-out relative error. Every length "
                  "constant is relative to the face size, so the rows must be identical.\n")
        units = list(dict.fromkeys(r["units"] for r in blob["units"]))
        by = {(r["dataset"], r["style"], r["units"]): r["rel"] for r in blob["units"]}
        keys = list(dict.fromkeys((r["dataset"], r["style"]) for r in blob["units"]))
        body = [[d, st] + [_f(by[(d, st, u)]) for u in units] +
                [f"{max(abs(by[(d, st, u)] - by[(d, st, units[0])]) for u in units):.1e}"] for d, st in keys]
        md.append(_table(["data", "style"] + units + ["largest difference"], body) + "\n")
    if blob.get("mid_constraints"):
        md.append("## Mid-level constraints: requested, achieved, missed (issue 13)\n")
        md.append("Each constraint alone, default weight, on top of the learnt `sadder` style (N = 12 recommended), "
                  "on every frame (MarkerPosition: one frame). requested = RMS over frames of the change the "
                  "constraint asks for (|C| at the GP mean), achieved = RMS of requested - residual, share missed = "
                  "residual / requested per frame (median and worst); the solver's Eq. 7 weights are read relative "
                  "to the GP prior's curvature, so the share is the same in mm and in m.\n")
        md.append(_table(["data", "constraint", "unit", "frames", "requested mm", "achieved mm",
                          "share missed (median)", "share missed (max)", "frames all met"],
                         [[r["dataset"], r["constraint"], r["units"], r["frames"], _f(r["requested_mm"]),
                           _f(r["achieved_mm"]), f"{r['share_missed_median']:.1e}", f"{r['share_missed_max']:.1e}",
                           _f(r["all_met"], 3)] for r in blob["mid_constraints"]]) + "\n")
    md.append("## Temporal jitter (mean squared second difference / the truth's), N = 12 recommended\n")
    md.append(summary_table(blob, key="jitter") + "\n")
    md.append("## Run time (median seconds per edit: learn + apply for every frame; set-up fits excluded)\n")
    tt = defaultdict(list)
    for r in rows:
        tt[(r["dataset"], r["method"])].append(r["seconds"])
    ms = list(METHODS) + list(KEEP_VARIANTS)
    md.append("The peer is the plain numpy/scipy GP (Ikemoto) measured in the same run; ratio = cgp default / "
              "peer (medians).\n")
    md.append(_table(["data"] + [SHORT[m] for m in ms] + ["ratio cgp default / Ikemoto GP"],
                     [[ds] + [_f(float(np.median(tt[(ds, m)])), 3) if tt[(ds, m)] else "-" for m in ms] +
                      [_f(float(np.median(tt[(ds, "libcgp")]) / np.median(tt[(ds, "ikemoto_gp")])), 2)]
                      for ds in _datasets(rows)]) + "\n")
    md.append("Fits once per sequence (s): " + "; ".join(
        f"{k}: region model {v['fit_seconds']['region_model']:.2f}, global {v['fit_seconds']['global_model']:.2f}"
        for k, v in meta["datasets"].items()) + ".\n")
    md.append("## Transfer 2_01 -> 2_02 (same performer)\n")
    tr = [r for r in blob["transfer"] if r.get("target", "ict+facegood_2_02") == "ict+facegood_2_02"]
    md.append("Style learnt on ict+facegood_2_01 (recommended key frames) and applied with StyleModel.apply to "
              "every frame of ict+facegood_2_02 (none of which was edited). `ratio` = transfer rel / the "
              "within-sequence held-out rel of the same method, style and N.\n")
    body = []
    for r in tr:
        m = r["method"]
        w = ix.get(("ict+facegood_2_01", r["style"], "recommended", r["N"], m))
        body.append([r["style"], r["N"], SHORT[m], "on" if r["guard"] else "off", _f(r["rel"]),
                     _f(w["rel"]) if w else "-", _f(r["rel"] / w["rel"], 2) if w and w["rel"] > 0 else "-"])
    md.append(_table(["style", "N", "method", "guard", "transfer rel", "within rel", "ratio"], body) + "\n")
    other = [r for r in blob["transfer"] if r.get("target") == "ict+facecap"]
    if other:
        md.append("## Transfer to another kind of motion: 2_01 -> facecap\n")
        md.append("The same styles (learnt on the FACEGOOD speech track 2_01) applied to the facecap take on the "
                  "same face: an expression / range-of-motion performance, so most frames are unlike anything the "
                  "style was learnt on (brows, eyes and cheeks move, which they never do in 2_01). The guard "
                  "(on by default for transfer) shrinks the edit there toward the style's constant part: toward "
                  "the mean edit when the training edits are nearly constant (sadder), toward no edit otherwise. "
                  "rel 1 = as bad as no edit.\n")
        body = [[r["style"], r["N"], SHORT[r["method"]], "on" if r["guard"] else "off", _f(r["rel"])]
                for r in other]
        md.append(_table(["style", "N", "method", "guard", "transfer rel"], body) + "\n")
    md.append("## Near and far frames (Fig. 7)\n")
    md.append("Mean held-out per-frame marker RMSE (mm) on the third of frames nearest to a key frame in "
              "region-feature space and on the farthest third, recommended key frames.\n")
    body = []
    for r in rows:
        if "near_mm" in r and r["selection"] == "recommended":
            body.append([r["dataset"], r["style"], r["N"], SHORT[r["method"]], _f(r["near_mm"]), _f(r["far_mm"]),
                         _f(r["far_mm"] / r["near_mm"], 1) if r["near_mm"] > 0 else "-"])
    md.append(_table(["data", "style", "N", "method", "near mm", "far mm", "far / near"], body) + "\n")
    from .weight_space import section as weight_space_section
    md.append(weight_space_section(blob.get("weight_space", [])))
    md.append(expectations(blob))
    md.append(NOTES)
    (out / "quality.md").write_text("\n".join(md))
    return "Held-out relative marker RMSE, N = 12 recommended key frames\n" + summ


def expectations(blob) -> str:
    rows, ix = blob["rows"], _index(blob["rows"])
    R = lambda ds, st, n, m, sel="recommended": ix[(ds, st, sel, n, m)]["rel"]
    A, B = "ict+facecap", "ict+facegood_2_01"
    lines = ["## The prototype's figures (expectations to check, not to force)\n",
             "Prototype = the issue's numpy prototype (90 markers on the ICT face, farthest-point key frames, "
             "no KeepSpeech stated). 'facecap' there is read as the ICT face driven by the facecap performance "
             "(ict+facecap here); FACEGOOD 2_01 is ict+facegood_2_01. Measured with recommend_keyframes.\n"]
    body = []

    def claim(text, proto, measured, ok):
        if isinstance(ok, (list, tuple)):   # several cases: met, partly (some) or not met
            v = "met" if all(ok) else ("partly (%d of %d)" % (sum(ok), len(ok)) if any(ok) else "**not met**")
        else:
            v = "met" if ok else "**not met**"
        body.append([text, proto, measured, v])

    for st, n, pa, pb in (("sadder", 12, 0.095, 0.010), ("sadder", 30, 0.05, 0.01),
                          ("brows_with_jaw", 12, 0.47, 0.09), ("exaggerate_open", 12, 0.48, 0.26)):
        for m in (("libcgp",) + KEEP_VARIANTS if st == "sadder" else ("libcgp",)):
            a, b = R(A, st, n, m), R(B, st, n, m)
            claim(f"{st}, N = {n}, {SHORT[m]}", f"{pa} / {pb}", f"{a:.3f} / {b:.3f}",
                  a <= pa * 1.05 and b <= pb * 1.05)
    tr = [r for r in blob["transfer"] if r.get("target", "ict+facegood_2_02") == "ict+facegood_2_02"]
    for st in ("sadder", "exaggerate_open", "brows_with_jaw"):
        got = {t["N"]: t["rel"] for t in tr if t["style"] == st and t["method"] == "libcgp" and t["guard"]}
        ratios = [got[n] / R(B, st, n, "libcgp") for n in NS]
        claim(f"transfer 2_01 -> 2_02, {st}, N = {', '.join(map(str, NS))} (guard on)",
              "within 1.3x of within-sequence",
              "ratios " + ", ".join(f"{r:.2f}" for r in ratios) + f" (N = 12: {got[12]:.3f} vs "
              f"{R(B, st, 12, 'libcgp'):.3f})", [r <= 1.3 for r in ratios])
    other = [r for r in blob["transfer"] if r.get("target") == "ict+facecap" and r["method"] == "libcgp"]
    if other:
        on = [r["rel"] for r in other if r["guard"]]
        off = [r["rel"] for r in other if not r["guard"]]
        claim("transfer 2_01 -> facecap (unfamiliar content), every style and N, guard on",
              "no worse than no edit (rel <= 1)", f"max {max(on):.3f} (guard off: max {max(off):.3f})",
              [x <= 1.01 for x in on])
    co = [R(ds, st, 12, "constant_offset") for ds in (A, B) for st in ("exaggerate_open", "brows_with_jaw")]
    claim("constant offset, context styles, N = 12", "about 0.98", ", ".join(f"{c:.2f}" for c in co),
          [0.7 < c < 1.3 for c in co])
    ti = [R(ds, st, 12, "time_interp") for ds in (A, B) for st in ("sadder", "exaggerate_open", "brows_with_jaw")]
    claim("time interpolation, N = 12 (all styles)", "0.5 - 2.4", f"{min(ti):.3f} - {max(ti):.2f}",
          [0.4 <= t <= 2.5 for t in ti])
    ev = [R(ds, st, n, "libcgp", "even") for ds in (A, B) for st in ("exaggerate_open", "brows_with_jaw")
          for n in (3, 12)]
    rc = [R(ds, st, n, "libcgp") for ds in (A, B) for st in ("exaggerate_open", "brows_with_jaw") for n in (3, 12)]
    claim("evenly spaced key frames fail at small N (cgp default, context styles, N = 3 and 12)",
          "even worse than recommended", f"even mean {np.mean(ev):.3f} vs recommended {np.mean(rc):.3f}",
          np.mean(ev) > np.mean(rc))
    g = [R(ds, st, 12, "global_ica") for ds in (A, B) for st in ("exaggerate_open", "brows_with_jaw")]
    c = [R(ds, st, 12, "libcgp") for ds in (A, B) for st in ("exaggerate_open", "brows_with_jaw")]
    claim("region ICA about as accurate as global ICA (context styles, N = 12)", "0.29 both",
          f"global {np.mean(g):.3f}, region {np.mean(c):.3f} (mean)", abs(np.mean(g) - np.mean(c)) < 0.1)
    lk = {(r["dataset"], r["method"]): r["leak"] for r in blob["leak"]}
    for ds in (A, B):
        claim(f"Regions removes leakage ({ds})", "locality shows in the leak measure",
              f"cgp + Regions {lk[(ds, 'libcgp_regions')]:.3f}, global ICA {lk[(ds, 'global_ica')]:.3f}, "
              f"truth {lk[(ds, 'truth')]:.3f}", lk[(ds, "libcgp_regions")] < 0.5 * lk[(ds, "global_ica")])
    z3 = [R(ds, st, 3, "libcgp_zero_mean") for ds in (A, B) for st in ("sadder", "exaggerate_open", "brows_with_jaw")]
    claim("zero-mean GP poor at N = 3 (3 styles x 2 data)", "rel > 1", ", ".join(f"{z:.2f}" for z in z3),
          [z > 1 for z in z3])
    fn = [r["far_mm"] / r["near_mm"] for r in rows if r["method"] == "libcgp_zero_mean" and r["N"] == 12
          and r["selection"] == "recommended" and r["near_mm"] > 0]
    fi = [r["far_mm"] / r["near_mm"] for r in rows if r["method"] == "libcgp" and r["N"] == 12
          and r["selection"] == "recommended" and r["near_mm"] > 0]
    claim("zero-mean GP: far frames many times worse than near ones (N = 12)", "many times",
          f"far/near median {np.median(fn):.1f} (cgp default {np.median(fi):.1f})", np.median(fn) >= 3)
    lines.append(_table(["claim", "prototype", "measured (ict+facecap / ict+facegood_2_01)", "verdict"], body))
    return "\n".join(lines) + "\n"


METHOD_TEXT = """## Method and data

Ground truth: a blendshape rig gives the original face of every frame (`neutral + W @ deltas`) and an
editing style changes the weights W, so the edited face is known on every frame. The edited markers of N
frames are given to each method; it predicts all the others. Errors are measured on the frames that were not
edited ("held out").

- Faces: the ICT-FaceKit crop (9,409 vertices, cm -> mm) with 90 markers placed by
  `cgp.place_markers(..., landmarks=...)`, and the facecap head's own mesh (welded skin part, 1,919 vertices,
  units x 10, called mm) with 90 markers by `cgp.place_markers(regions="openings", frame=...)`.
- Motion: the facecap performance (335 frames, ARKit names, mapped by name onto the ICT shapes) and the
  FACEGOOD speech tracks 2_01 (training/edit) and 2_02 (transfer) mapped with `facs_to_arkit.json`; every frame
  of each track is used (CGP_QUALITY_FRAMES caps them; default 3300, i.e. no cap). The facecap performance
  drives both faces (ict+facecap, facecap+facecap); FACEGOOD drives the ICT face.
- Styles (bench/quality/styles.py): `sadder` (constant: inner brows +0.6, mouthFrown +0.5, speech channels
  untouched; run with KeepSpeech), `exaggerate_open` (context-dependent: mouth*/jaw* weights x (1 + 0.8 o)
  with o a smoothstep of the jaw opening), `brows_with_jaw` (cross-region: brows += 1.2 jawOpen); the leak
  test uses `frown_mouth` (mouthFrown +0.6 alone).
- Key frames: N = 3, 12, 20, 30, by `EditSession.recommend_keyframes` on the unedited sequence (greedy order,
  so the N-frame set is the first N of the 30) and evenly spaced (`linspace(0, F - 1, N)`).
- Methods (one module each in bench/quality/): `no_edit`; `keyframe.constant_offset` (mean key displacement
  everywhere); `keyframe.multiresolution` (Kircher & Garland family: multilevel cubic B-spline interpolation of
  the marker displacement over time, coarse-to-fine down to 1 frame); `ikemoto` (plain zero-mean GP with an
  isotropic SE kernel fitted by marginal likelihood on global PCA features of the original + edited frames,
  99% variance, decoded directly, no constraints; numpy/scipy only); `global_ica` (cgp.RegionModel
  mode="global" given to cgp.EditSession: libcgp's GP, augmentation, delta decode and constraints on global
  features); `libcgp_method` with mean="zero" (the paper's GP) and the default (identity mean, ARD by
  leave-one-out); `spacetime` (Eq. 8-11; its docstring states exactly how the equations are read).
"""

NOTES = """
## Notes on the results, and why claims fail where they do

- **KeepSpeech as written (Eq. 5) costs accuracy on `sadder`; with the style's offset it does not.**
  mouthFrown moves the lips, and part of the true edit lies along the mouth components labelled as speech
  (on ict+facegood_2_01 the truth changes them about as much as the other mouth components), which Eq. 5
  holds at their input values. So about a quarter of the edit cannot be made there (rel ~0.23 on FACEGOOD at
  every N, flat in N), and on the facecap take (an expression / range-of-motion performance, not speech) it
  makes the lip-gap error *larger* (~0.4 vs ~0.25 mm). `KeepSpeech(offset="style")` holds those components
  at the input plus the style's mean edit instead: their motion, so the lip-sync, is the input's exactly, and
  the constant frown comes through. It meets the prototype's sadder figures wherever libcgp without
  KeepSpeech does (0.075 / 0.004 at N = 12) and its lip-gap error is the truth's own (~0.22 mm). For a style
  whose edit of the lips depends on what they do (exaggerate-while-open) a constant offset is the wrong
  model, and plain KeepSpeech, or none, is the right choice.
- **Constant offset / time interpolation outside the prototype's ranges:** the constant `sadder` edit on a
  speech track is literally the same displacement on every frame (FACEGOOD never moves the upper face), so
  both reproduce it almost exactly (rel 0.000 / 0.004); the prototype's 0.5-2.4 and ~0.98 describe the
  context-dependent styles, where the measured figures are in or near those ranges (constant offset is
  lower, ~0.7, for brows-with-jaw on the facecap take, whose jaw is open on many frames, so the mean edit is a
  fair guess there).
- **Zero-mean GP at N = 3:** worse than no edit (rel 2.7-9) on the facecap take, as the prototype said, but not
  on FACEGOOD (0.3-1.2): the speech track stays close to its mean face (mouth-only motion, 2 global / 13 region
  features), so regressing to the zero (mean) features far from the key frames costs little there. Its error
  far from every key frame is many times that near one (Fig. 7), and so is the identity-mean default's for the
  context styles: far frames are where the context (mouth open) was never shown.
- **Evenly spaced key frames fail at small N** on the context styles: 3 or 12 even frames catch the open mouth
  0-2 times (table above), so exaggerate-while-open / brows-with-jaw are barely learnt (rel ~1 on FACEGOOD
  at N = 3); recommend_keyframes catches it more often and wins on average.
- **Global ICA is about as accurate as region ICA**, as the prototype found; the value of regions is locality:
  with Regions(['mouth']) nothing outside the mouth moves (leak 0), which a global model cannot offer. The
  price is that the mouth-only edit's true motion outside the mouth region (mouthFrown also moves cheek and
  chin markers) is lost, so that run's relative error rises to ~0.54. Without Regions the region model
  reproduces the truth's own spread (leak 0.339 = the truth's); the plain global-PCA GP adds spurious motion
  elsewhere on the facecap take (leak 0.50, rel 1.3; see the picture).
- **Space-time (Eq. 8-11) meets the mouth-width constraint more closely** (about 4% of the requested change
  left) than libcgp's soft constraint (5-15% left, the same for the region and the global model, so it is
  set by the constraint weight against the GP term rather than by the basis), and it moves the face less,
  because it moves only the two corner markers. The paper's Fig. 4 point (space-time distorts, the feature
  space keeps the face plausible) is **not clearly shown** by these measures: the corners' local stretch
  against their neighbours is lower with libcgp on the two facecap-motion sets but higher on FACEGOOD (where
  the soft solve meets the constraint more fully by moving more), and both leave the rig's span by a similar
  amount (a 20% wider mouth on every frame is not a rig face either way). Global ICA stays in the span (rig
  residual 0: its basis is a linear projection of rig faces) but moves the whole face most.
- **Transfer 2_01 -> 2_02** is mostly within 1.3x of the within-sequence figures for libcgp, often better
  (2_02 is the same performer); the one miss (brows-with-jaw, N = 20: 1.65x) is
  between two small errors (rel ~0.06 within, ~0.09 transferred), and the transferred error is not monotone in
  N there (0.022 at N = 12). `guard` changes little here because
  2_02's frames are close to 2_01's.
- **The plain GP (Ikemoto) predicts the edited pose, not the edit**: far from the key frames it regresses to
  the key frames' mean pose, so on a long varied take it is worse than no edit for a small constant edit
  (rel > 1); the identity mean of libcgp's default exists for exactly this.
- **Mesh error has a floor** (`mesh floor` rows): 90 markers and a thin-shell deformer do not carry the
  blendshapes' dense detail, so even a perfect marker prediction leaves ~0.5 mm on the facecap head.
- Run times are medians over the runs of one `make quality` on 2 shared cores: noisy; compare within a row.
  The libcgp figures include learning (two GP fits for ARD="auto") and applying to every frame.
"""
