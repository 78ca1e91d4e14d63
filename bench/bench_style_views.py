"""Loading a style with borrowed views of its region model and GP (issue 14) against the copies made before
(cgp_region_model_copy + cgp_gp_copy on every load, as StyleModel.load did), in the same run: load, load +
apply (markers only), and the resident memory of 20 loaded styles (each variant in a fresh interpreter).
The style: the built-in sample face, 500 frames, 90 markers, 20 edits. Medians and p99 over interleaved
repeats (A, B, A, B, ...: the machine is shared)."""
import os
import subprocess
import sys
import tempfile
import time

import numpy as np

import cgp
from cgp import sample

REPEATS = 41
N_HELD = 20


def make_style(path):
    face = sample.face(0)
    perf = sample.performance(0, 500)
    seq = face.rig.sequence(perf.weights, perf.fps, mesh=None)
    names = list(perf.names)
    w = perf.weights.copy()
    w[:, names.index("browInnerUp")] += 0.6
    truth = face.rig.markers(np.clip(w, 0, 1))
    s = cgp.EditSession(seq)
    for f in s.recommend_keyframes(20):
        s.edit(int(f), truth[f])
    s.learn().save(path)
    return seq


def load_views(path):
    return cgp.StyleModel.load(path)


def load_copies(path):
    """What StyleModel.load did before the views: the loaded C style plus a copy of each of its models."""
    st = cgp.StyleModel.load(path)
    st.region_model, st.gp = st.region_model.copy(), st.gp.copy()
    return st


VARIANTS = {"views": load_views, "copies (before)": load_copies}


def rss_kb():
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") // 1024


def held_rss(path, variant):
    """RSS growth (KB) of holding N_HELD styles loaded by `variant`, in this (fresh) interpreter."""
    VARIANTS[variant](path)  # the first load's one-time costs (imports, caches) out of the figure
    before = rss_kb()
    held = [VARIANTS[variant](path) for _ in range(N_HELD)]
    after = rss_kb()
    assert len(held) == N_HELD
    return after - before


def stats(ts):
    ts = np.sort(np.asarray(ts) * 1e3)
    return float(np.median(ts)), float(ts[min(len(ts) - 1, int(0.99 * len(ts)))])


def main():
    if len(sys.argv) == 4 and sys.argv[1] == "--rss":
        print(held_rss(sys.argv[2], sys.argv[3]))
        return
    tmp = tempfile.mkdtemp()
    path = os.path.join(tmp, "style.cgp")
    seq = make_style(path)
    st = cgp.StyleModel.load(path)
    print(f"bench_style_views: style of {st.n_edits} edits, {st.region_model.n_features} features, "
          f"{seq.n_markers} markers, {os.path.getsize(path)} bytes; apply on {seq.n_frames} frames, markers only; "
          f"load avg {os.getloadavg()[0]:.2f}")
    times = {(k, op): [] for k in VARIANTS for op in ("load", "load+apply")}
    for k, fn in VARIANTS.items():  # warm-up
        fn(path).apply(seq, mesh=False)
    for _ in range(REPEATS):
        for k, fn in VARIANTS.items():
            t = time.perf_counter()
            fn(path)
            times[(k, "load")].append(time.perf_counter() - t)
            t = time.perf_counter()
            fn(path).apply(seq, mesh=False)
            times[(k, "load+apply")].append(time.perf_counter() - t)
    print(f"{'':28s} {'median ms':>10s} {'p99 ms':>8s}")
    for op in ("load", "load+apply"):
        for k in VARIANTS:
            med, p99 = stats(times[(k, op)])
            print(f"{op + ', ' + k:28s} {med:10.3f} {p99:8.3f}")
        a, b = stats(times[("views", op)])[0], stats(times[("copies (before)", op)])[0]
        print(f"{op + ': views / copies':28s} {a / b:10.3f}")
    rss = {k: int(subprocess.run([sys.executable, __file__, "--rss", path, k], capture_output=True, text=True,
                                 check=True).stdout) for k in VARIANTS}
    for k, kb in rss.items():
        print(f"RSS of {N_HELD} loaded styles, {k}: {kb} KB ({kb / N_HELD:.0f} KB each)")
    print(f"memory views / copies: {rss['views'] / max(rss['copies (before)'], 1):.3f}")


if __name__ == "__main__":
    main()
