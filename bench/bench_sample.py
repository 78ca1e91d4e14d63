"""Benchmark of the built-in sample (face, rig, performance) and of marker placement.

One line per case: median and p99 wall time over the repeats, the peer measured in the same run, the ratio.
Budget of the issue: face + 500-frame sequence <= 2 s.
"""
import pathlib
import time

import numpy as np

import cgp
from cgp import sample

REPO = pathlib.Path(__file__).resolve().parents[1]
ICT = REPO.parent / "shared" / "data" / "ict" / "blendshapes.npz"


def timeit(fn, repeats):
    fn()                                                   # warm-up (imports, caches)
    t = np.empty(repeats)
    for i in range(repeats):
        t0 = time.perf_counter()
        fn()
        t[i] = time.perf_counter() - t0
    return np.median(t), np.percentile(t, 99)


def line(case, ours, peer_name, peer):
    med, p99 = ours
    if peer is None:
        print(f"{case:44s} median {med * 1e3:8.2f} ms  p99 {p99 * 1e3:8.2f} ms  | peer {peer_name}: n/a")
        return
    print(f"{case:44s} median {med * 1e3:8.2f} ms  p99 {p99 * 1e3:8.2f} ms  | peer {peer_name}: median "
          f"{peer[0] * 1e3:8.2f} ms  p99 {peer[1] * 1e3:8.2f} ms  | ratio {med / peer[0]:6.2f}")


def plain_fps(V, k):
    """Peer of place_markers: plain Euclidean farthest-point sampling of k vertices over the whole mesh."""
    mind = np.full(V.shape[0], np.inf)
    i, out = 0, []
    for _ in range(k):
        out.append(i)
        mind = np.minimum(mind, np.sum((V - V[i]) ** 2, axis=1))
        i = int(np.argmax(mind))
    return out


def main():
    f = sample.face(0)
    perf = sample.performance(0, 500, 30)
    print(f"# sample face: {f.n_vertices} vertices, {f.faces.shape[0]} triangles, {f.rig.n_shapes} shapes; "
          f"performance {perf.weights.shape[0]} frames")

    ict = (lambda: tuple(np.load(ICT)[k] for k in ("neutral", "faces", "deltas"))) if ICT.is_file() else None
    line("sample.face(0)", timeit(lambda: sample.face(0), 15),
         "np.load ICT neutral+faces+deltas (9409 v, 53 shapes)", timeit(ict, 15) if ict else None)
    both = timeit(lambda: sample.sequence(0, 500, 30), 15)
    line("sample.sequence(0, 500) incl. face", both, "budget 2 s", (2.0, 2.0))
    line("sample.performance(0, 500)", timeit(lambda: sample.performance(0, 500, 30), 30),
         "sample.face(0)", timeit(lambda: sample.face(0), 15))
    W = perf.weights
    line("rig.markers(W 500x15)", timeit(lambda: f.rig.markers(W), 30),
         "rig.mesh(W)[:, marker_vertices]", timeit(lambda: f.rig.mesh(W)[:, f.marker_vertices], 10))
    line("rig.mesh(W 500x15) (BLAS matmul)", timeit(lambda: f.rig.mesh(W), 10),
         "np.einsum('fk,kvc->fvc') + neutral",
         timeit(lambda: np.einsum("fk,kvc->fvc", W, f.rig.deltas) + f.rig.neutral, 10))
    lab = f.region_of_vertex
    line("place_markers(sample, labels, 90)", timeit(lambda: cgp.place_markers(f.vertices, f.faces, lab), 10),
         "plain FPS of 90 vertices", timeit(lambda: plain_fps(f.vertices, 90), 10))
    if ICT.is_file():
        d = np.load(ICT)
        V, F, lm = d["neutral"].astype(np.float64), d["faces"], d["landmarks"]
        line("place_markers(ICT, landmarks, 90)", timeit(lambda: cgp.place_markers(V, F, landmarks=lm), 10),
             "plain FPS of 90 vertices", timeit(lambda: plain_fps(V, 90), 10))


if __name__ == "__main__":
    main()
