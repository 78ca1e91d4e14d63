"""Inverse-rig benchmark: per-frame weight solves (52 shapes x 90 markers) by libcgp's C cgp_rig against
scipy.optimize.lsq_linear(method='bvls') in the same run, with the same answers checked (max |dw|).

Data: the real three.js Face Cap head of ../shared/data/facecap (52 ARKit targets, a 335-frame real
performance), 90 markers at the moving vertices (farthest-point sampled), marker noise of 1 % of the rig's
RMS shape motion so bounds bind and the fit is not exact; a synthetic 52 x 90 rig when the data is absent.

Cases, one core:
  C binary   : bench/bench_rig.c (build-bench/bench/bench_rig, built by `make bench`) on the same problem:
               cgp_rig_solve_frame with no Python in the timed loop, warm-started and cold, over 5 repeats
               (and each frame's fastest of the 5: the solve's own cost with the shared machine's preemptions,
               which dominate the p99 of all samples under load, filtered out); with
               CGP_BENCH_RIG_PEER=path/to/another/bench_rig (e.g. built from an older commit) that one too,
               right after, with the ratio of the medians
  C sequence : cgp_rig_solve_sequence, threads=1 (warm starts within chunks): total time / frames
  C frame    : cgp_rig_solve_frame per frame through the binding, warm-started from the previous frame
               (median / p99 include the ~1-2 us Python call overhead: an upper bound for the C call)
  C cold     : the same with no warm start
  scipy bvls : lsq_linear(A, b, bounds=(0, 1), method='bvls') per frame
"""
import os
import pathlib
import subprocess
import sys
import tempfile
import time
import warnings

import numpy as np
from scipy.optimize import lsq_linear

import cgp

BINARY = os.environ.get("CGP_BENCH_RIG", str(pathlib.Path(__file__).resolve().parents[1] / "build-bench" / "bench"
                                               / "bench_rig"))
PEER = os.environ.get("CGP_BENCH_RIG_PEER")  # optional: a peer bench_rig binary, run on the same dump
DATA = pathlib.Path(os.environ.get("CGP_SHARED_DATA", pathlib.Path(__file__).resolve().parents[2] / "shared" / "data"))
M = 90


def farthest_points(P, k):
    idx = [int(np.argmax(np.linalg.norm(P - P.mean(0), axis=1)))]
    d = np.linalg.norm(P - P[idx[0]], axis=1)
    for _ in range(k - 1):
        idx.append(int(np.argmax(d)))
        d = np.minimum(d, np.linalg.norm(P - P[idx[-1]], axis=1))
    return np.array(idx)


def problem():
    p = DATA / "facecap" / "facecap.npz"
    if p.is_file():
        z = np.load(p)
        V, F, D, W = (z[k].astype(np.float64) for k in ("neutral", "faces", "deltas", "weights"))
        F = F.astype(np.int64)
        names = [str(n) for n in z["names"]]
        motion = np.linalg.norm(D, axis=2).max(0)
        moving = np.flatnonzero(motion > 0.05 * motion.max())
        mv = moving[farthest_points(V[moving], M)]
        src = f"facecap ({len(names)} shapes, {W.shape[0]} real frames)"
    else:
        rng = np.random.default_rng(0)
        V = rng.normal(size=(400, 3)) * 50
        F = np.array([[i, i + 1, i + 2] for i in range(398)])
        c = rng.integers(0, 400, 52)
        D = np.exp(-np.linalg.norm(V[None] - V[c][:, None], axis=2) ** 2 / 2000)[..., None] * rng.normal(size=(52, 1, 3)) * 5
        t = np.arange(335)[:, None] / 30.0
        W = np.clip(0.8 * np.sin(t * rng.uniform(0.5, 3, 52) + rng.uniform(0, 6, 52)) - 0.1, 0, 1)
        names = [f"s{k}" for k in range(52)]
        mv = np.arange(M)
        src = "synthetic (../shared/data absent)"
    layout = cgp.MarkerLayout([f"m{i}" for i in range(M)])
    rig = cgp.Rig(V, F, names, D, marker_vertices=mv, layout=layout)
    markers = rig.markers(W)
    rms = np.sqrt((rig.deltas[:, mv] ** 2).sum(2).mean())
    markers = markers + 0.01 * rms * np.random.default_rng(1).normal(size=markers.shape)
    return rig, markers, src


def stats(ts):
    ts = np.asarray(ts) * 1e6
    return float(np.median(ts)), float(np.percentile(ts, 99))


def main():
    rig, markers, src = problem()
    Fr = markers.shape[0]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        inv = rig._inverse()
    dep = set(inv.dependent)
    keep = [k for k in range(rig.n_shapes) if k not in dep]
    mv = rig.marker_vertices
    A = rig.deltas[:, mv, :].reshape(rig.n_shapes, -1).T
    n0 = rig.neutral[mv].ravel()
    print(f"# bench_rig: {src}, K={rig.n_shapes}, M={len(mv)}, one core; dependent at the markers: "
          f"{[rig.names[k] for k in dep] or 'none'}")
    if os.path.isfile(BINARY):
        with tempfile.TemporaryDirectory() as tmp:
            dump = os.path.join(tmp, "rig.bin")
            with open(dump, "wb") as f:
                np.array([rig.n_shapes, len(mv), Fr], dtype=np.int64).tofile(f)
                np.ascontiguousarray(rig.deltas[:, mv]).tofile(f)
                np.ascontiguousarray(rig.neutral[mv]).tofile(f)
                np.ascontiguousarray(markers).tofile(f)
            out = subprocess.run([BINARY, dump], capture_output=True, text=True, check=True).stdout
            print(out.rstrip())
            if PEER:  # another build of bench_rig (e.g. of an older libcgp) on the same problem, in the same run
                peer = subprocess.run([PEER, dump], capture_output=True, text=True, check=True).stdout
                print("\n".join("peer " + line for line in peer.rstrip().splitlines()))
                med = [float(line.split("median")[1].split()[0]) for line in (out + peer).splitlines()
                       if "median" in line and "fastest" not in line]
                if len(med) == 4:
                    print(f"peer/this median: warm x{med[2] / med[0]:.2f}, cold x{med[3] / med[1]:.2f}")
    else:
        print(f"(C binary {BINARY} not built: `make bench` builds it)")
    # C sequence (threads=1)
    reps = []
    for _ in range(7):
        t = time.perf_counter()
        W_seq, rep = inv.solve(markers, 0.0, 0.0, 0, 1)
        reps.append((time.perf_counter() - t) / Fr)
    seq_us = float(np.median(reps)) * 1e6
    # C per frame, warm and cold, in separate passes: a cold solve replaces the factor the object's scratch keeps
    # between frames, so one between two warm frames would make the second a warm start without its factor
    warm_t, cold_t = [], []
    for _ in range(3):
        prev = None
        for f in range(Fr):
            t = time.perf_counter()
            w, _ = inv.solve_frame(markers[f], prev)
            warm_t.append(time.perf_counter() - t)
            prev = w
        for f in range(Fr):
            t = time.perf_counter()
            inv.solve_frame(markers[f])
            cold_t.append(time.perf_counter() - t)
    # scipy peer
    sp_t, dw, dobj = [], 0.0, 0.0
    for f in range(Fr):
        b = markers[f].ravel() - n0
        t = time.perf_counter()
        x = lsq_linear(A, b, bounds=(0.0, 1.0), method="bvls").x
        sp_t.append(time.perf_counter() - t)
        dw = max(dw, float(np.abs(x - W_seq[f])[keep].max()))
        fc, fs = (float(((A @ v - b) ** 2).sum()) for v in (W_seq[f], x))
        dobj = max(dobj, (fc - fs) / fs)
    sp_med, sp_p99 = stats(sp_t)
    print(f"C sequence (threads=1)  per frame {seq_us:8.2f} us   (x{sp_med / seq_us:.0f} faster than scipy's median)")
    for name, ts in (("C frame, warm", warm_t), ("C frame, cold", cold_t)):
        med, p99 = stats(ts)
        print(f"{name:22s}  median {med:8.2f} us  p99 {p99:8.2f} us   (scipy/C median x{sp_med / med:.0f})")
    print(f"{'scipy lsq_linear bvls':22s}  median {sp_med:8.2f} us  p99 {sp_p99:8.2f} us")
    print(f"max |w_C - w_scipy| over {Fr} frames (independent shapes): {dw:.2e}, max (|r_C|^2 - |r_scipy|^2) / |r_scipy|^2 = {dobj:.1e}; mean active-set rounds {rep['rig_iterations'].mean():.2f}, "
          f"weights at a bound {100 * (rep['rig_lower'] + rep['rig_upper']).mean() / rig.n_shapes:.0f} %")


if __name__ == "__main__":
    sys.exit(main())
