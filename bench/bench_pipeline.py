"""End-to-end pipeline benchmark (issue 6): 500 frames, 90 markers, the ~10k-vertex built-in sample face,
learning from 20 edits, applying with 0 and 3 constraints, mesh output included; plus the re-learn and
re-apply after one more edit that an interactive drag needs. The peer is the equivalent Python stack measured
in the same run: scikit-learn's GP, scipy's SLSQP per frame and a scipy sparse solve per frame for the mesh
(measured on 40 frames and scaled to 500, since it takes seconds). Medians over repeats."""
import time
import warnings

import numpy as np

import cgp
from cgp import sample

warnings.simplefilter("ignore")
REPEATS = 7


def median_ms(fn, repeats=REPEATS):
    fn()  # warm-up
    ts = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t)
    ts = np.sort(ts)
    return 1e3 * float(np.median(ts)), 1e3 * float(ts[min(len(ts) - 1, int(0.99 * len(ts)))])


def main():
    face = sample.face(0)
    perf = sample.performance(0, 500)
    seq = face.rig.sequence(perf.weights, perf.fps, mesh="rest")
    names = list(perf.names)
    w = perf.weights.copy()
    w[:, names.index("browInnerUp")] += 0.6
    w[:, names.index("mouthFrown_L")] += 0.5
    w[:, names.index("mouthFrown_R")] += 0.5
    truth = face.rig.markers(np.clip(w, 0, 1))
    keys = cgp.EditSession(seq).recommend_keyframes(21)
    session = cgp.EditSession(seq)
    for f in keys[:20]:
        session.edit(int(f), truth[f])
    session.apply()  # fits the region model and builds the deformer once, as an open session has
    three = [cgp.KeepSpeech(), cgp.MouthWidth(scale=1.0), cgp.EyeOpenness("left", scale=1.0)]

    print(f"bench_pipeline: {seq.n_frames} frames, {seq.n_markers} markers, {face.n_vertices} vertices, "
          f"20 edits")
    rows = {}
    rows["learn (20 edits)"] = median_ms(lambda: session.learn())
    style = session.learn()
    rows["apply, 0 constraints, mesh"] = median_ms(lambda: session.apply())
    rows["apply, 3 constraints, mesh"] = median_ms(lambda: session.apply(three))
    # the markers alone with the apply's settings (the style's guard, on since issue 14; the key frames kept),
    # and with the guard off as this row was measured before issue 14
    rows["markers only, 0 constraints"] = median_ms(
        lambda: style._apply_features(seq, [], guard=None, threads=None, retarget=None, mesh_fn=lambda m: None,
                                      key_frames=True))
    rows["markers only, 0 constraints, guard off"] = median_ms(
        lambda: style._apply_features(seq, [], guard=False, threads=None, retarget=None, mesh_fn=lambda m: None))

    def one_more_edit():
        session.edit(int(keys[20]), truth[keys[20]])
        session.learn()
        session.apply()
        session.remove(int(keys[20]))
    rows["one more edit: learn + apply + mesh"] = median_ms(one_more_edit)
    for name, (med, p99) in rows.items():
        print(f"  libcgp  {name:38s} median {med:8.2f} ms   p99 {p99:8.2f} ms")

    # ---- peer: scikit-learn GP + scipy SLSQP + scipy sparse solve, on the same features
    from scipy.optimize import minimize
    from scipy.sparse.linalg import splu
    from sklearn.gaussian_process import GaussianProcessRegressor
    from sklearn.gaussian_process.kernels import RBF, ConstantKernel
    model = style.region_model
    X = model.encode(seq.markers)
    S, T = model.encode(seq.markers[keys[:20]]), model.encode(truth[keys[:20]])
    t = time.perf_counter()
    sk = GaussianProcessRegressor(ConstantKernel() * RBF(), alpha=0.01, n_restarts_optimizer=2,
                                  random_state=0).fit(S, T - S)
    peer_learn = time.perf_counter() - t
    offset, J = model.decode_affine()
    lay = seq.layout
    a, b = lay.role("mouth_corner_left"), lay.role("mouth_corner_right")
    n = 40
    t = time.perf_counter()
    mean, std = sk.predict(X[:n], return_std=True)
    U = X[:n] + mean
    V = np.maximum(std, 1e-6) ** 2
    for i in range(n):
        x, u, v = X[i], U[i], float(np.mean(V[i]))
        m0 = (offset + J @ x).reshape(-1, 3)
        target = np.linalg.norm(m0[a] - m0[b])

        def f(y):
            m = (offset + J @ y).reshape(-1, 3)
            c = np.linalg.norm(m[a] - m[b]) - target
            return float(np.sum((y - u) ** 2) / (2 * v) + 50 * c * c)
        minimize(f, u, method="SLSQP", options={"maxiter": 100})
    peer_solve = (time.perf_counter() - t) / n
    # mesh: a scipy sparse LU solve of the same thin-shell system per frame (bench_deformer's assembly)
    import sys
    from pathlib import Path
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from bench_deformer import system
    Aff, Afh, free = system(seq.rest_vertices, seq.faces, seq.marker_vertices)
    lu = splu(Aff)
    rest_h = seq.rest_vertices[seq.marker_vertices]
    t = time.perf_counter()
    for i in range(n):
        disp = seq.markers[i] - rest_h
        lu.solve(-(Afh @ disp))
    peer_mesh = (time.perf_counter() - t) / n
    peer_total = 1e3 * (peer_learn + 500 * (peer_solve + peer_mesh))
    ours = rows["apply, 3 constraints, mesh"][0] + rows["learn (20 edits)"][0]
    print(f"  peer    scikit-learn GP fit                     {1e3 * peer_learn:8.2f} ms")
    print(f"  peer    predict + scipy SLSQP, per frame        {1e3 * peer_solve:8.3f} ms")
    print(f"  peer    per-frame sparse solve for the mesh     {1e3 * peer_mesh:8.3f} ms")
    print(f"  peer    500 frames, learn + 3 constraints + mesh {peer_total:8.1f} ms")
    print(f"  ratio   libcgp / peer (learn + apply 3 constraints + mesh): {ours / peer_total:.4f}"
          f"  ({ours:.1f} ms vs {peer_total:.1f} ms)")


if __name__ == "__main__":
    main()
