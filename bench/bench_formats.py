"""Benchmark of cgp.formats: read/write times per format, each next to a plain peer timed in the same run
(numpy/ezc3d/pygltflib doing the bare I/O without cgp's validation, naming and atomic rename).

One line per case: median and p99 over the repeats (ms), the peer's median, and the ratio cgp / peer.
Sizes: 500 frames x 90 markers (a demo-length marker take), a 61-column Live Link CSV of 500 rows, and a
mesh animation of 60 frames x 10,000 vertices for .glb and OBJ.
"""
import os
import tempfile
import time

import numpy as np

import cgp
from cgp import formats as fm

REPEATS = int(os.environ.get("CGP_BENCH_REPEATS", "9"))


def timeit(fn, repeats=REPEATS):
    fn()  # warm-up (imports, page cache)
    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    ts = np.array(ts) * 1e3
    return float(np.median(ts)), float(np.percentile(ts, 99))


def line(case, fn, peer_name, peer, repeats=REPEATS):
    med, p99 = timeit(fn, repeats)
    pmed, _ = timeit(peer, repeats)
    print(f"{case:<34s} median {med:9.2f} ms  p99 {p99:9.2f} ms   peer {peer_name:<22s} {pmed:9.2f} ms   "
          f"ratio {med / pmed:6.2f}", flush=True)


def main():
    rng = np.random.default_rng(0)
    lay = cgp.MarkerLayout.default()
    F, M = 500, len(lay)
    seq = cgp.Sequence(rng.normal(size=(F, M, 3)) * 30 + 100, lay, 30.0, units="mm")
    with tempfile.TemporaryDirectory() as d:
        p = os.path.join(d, "s.npz")
        q = os.path.join(d, "peer.npz")
        line("npz save 500x90", lambda: seq.save(p), "np.savez", lambda: np.savez(q, markers=seq.markers))
        line("npz load 500x90", lambda: cgp.load_sequence(p), "np.load", lambda: np.load(q)["markers"])

        p = os.path.join(d, "s.csv")
        q = os.path.join(d, "peer.csv")
        flat = np.column_stack([np.arange(F), seq.markers.reshape(F, -1)])
        line("marker csv save 500x90", lambda: seq.save(p), "np.savetxt %.17g",
             lambda: np.savetxt(q, flat, fmt="%.17g", delimiter=","), repeats=5)
        line("marker csv load 500x90", lambda: cgp.load_sequence(p), "np.loadtxt",
             lambda: np.loadtxt(p, delimiter=",", comments="#", skiprows=5), repeats=5)

        try:
            import ezc3d
        except ImportError:
            print("c3d: ezc3d not installed, skipped")
        else:
            p = os.path.join(d, "s.c3d")
            line("c3d save 500x90", lambda: seq.save(p), "ezc3d write (no rename)",
                 lambda: _ezc3d_write(ezc3d, seq, os.path.join(d, "peer.c3d")))
            line("c3d load 500x90", lambda: cgp.load_sequence(p), "ezc3d.c3d(path)", lambda: ezc3d.c3d(p))

        p = os.path.join(d, "take.csv")
        names = [f"Shape{k}" for k in range(61)]
        rows = [f"00:00:{i // 60:02d}:{i % 60:02d}.000,61," + ",".join("%.6f" % v for v in rng.uniform(size=61))
                for i in range(F)]
        with open(p, "w") as f:
            f.write("Timecode,BlendShapeCount," + ",".join(names) + "\n" + "\n".join(rows) + "\n")
        line("arkit csv read 500x61", lambda: fm.read_arkit_csv(p), "np.loadtxt",
             lambda: np.loadtxt(p, delimiter=",", skiprows=1, usecols=range(2, 63)))

        n, Fm = 10000, 60
        base = rng.normal(size=(n, 3)) * 8
        modes = rng.normal(size=(6, n, 3))
        V = base + np.einsum("fk,knc->fnc", rng.normal(size=(Fm, 6)), modes)
        faces = rng.integers(0, n, size=(2 * n, 3))
        try:
            import pygltflib  # noqa: F401
        except ImportError:
            print("glb: pygltflib not installed, skipped")
        else:
            p = os.path.join(d, "a.glb")
            line("glb save 60x10k (PCA, exact)", lambda: fm.save_glb(p, V, faces, fps=30), "np.savez raw V",
                 lambda: np.savez(os.path.join(d, "v.npz"), V=V.astype(np.float32)), repeats=5)
            line("glb load 60x10k", lambda: fm.load_glb(p), "np.load raw V",
                 lambda: np.load(os.path.join(d, "v.npz"))["V"], repeats=5)
        od = os.path.join(d, "objs")
        line("obj save 60x10k (one per frame)", lambda: fm.save_mesh_sequence(od, V, faces), "np.savetxt v lines",
             lambda: [np.savetxt(os.path.join(d, "peer.obj"), V[i], fmt="v %.9g %.9g %.9g") for i in range(Fm)],
             repeats=3)


def _ezc3d_write(ezc3d, seq, path):
    c = ezc3d.c3d()
    c["parameters"]["POINT"]["RATE"]["value"] = np.array([seq.fps])
    c["parameters"]["POINT"]["LABELS"]["value"] = list(seq.layout.names)
    pts = np.ones((4, seq.n_markers, seq.n_frames))
    pts[:3] = np.transpose(seq.markers, (2, 1, 0))
    c["data"]["points"] = pts
    c.write(path)


if __name__ == "__main__":
    main()
