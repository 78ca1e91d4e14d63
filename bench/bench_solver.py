"""Per-frame solve latency through the Python bindings (median, p99) with 0, 1 and 3 constraints at d = 27 for
each method, and a 500-frame sequence on 2 threads, against scipy.optimize.minimize(method="SLSQP") with numpy
callbacks on the same objective (Eq. 6 with the fixed weights w = u * P of one round), in the same run.
ratio = scipy median / cgp median. Run: .venv/bin/python bench/bench_solver.py"""
import os
import pathlib
import sys
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # numpy's BLAS: no thread pool fighting the 2 cores

import numpy as np
from scipy.optimize import minimize

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1] / "tests" / "python"))
import cgp  # noqa: E402
from cgp import _cgp  # noqa: E402
from cgp.constraints import build_c_list  # noqa: E402
from test_solver import AffineModel, FakeGP, numpy_gradient, numpy_objective  # noqa: E402


def stats(ts):
    ts = np.sort(np.asarray(ts))
    return np.median(ts), ts[min(len(ts) - 1, int(round(0.99 * (len(ts) - 1))))]


def constraint_sets(model, x, U):
    L = model.layout
    Px = model.decode(x)
    a, b = L.role("mouth_corner_left"), L.role("mouth_corner_right")
    c, e = L.role("brow_left"), L.role("eye_upper_left")
    m = L.index("nose_tip")
    t = model.decode(U)[m] + np.array([0.8, -0.5, 0.3])
    one = ([cgp.MouthWidth(scale=1.15)], [("dist", a, b, 1.15 * dist(Px, a, b))])
    three = ([cgp.MouthWidth(scale=1.15), cgp.BrowHeight("left", scale=1.2), cgp.MarkerPosition(m, t)],
             [("dist", a, b, 1.15 * dist(Px, a, b)), ("dist", c, e, 1.2 * dist(Px, c, e)), ("pos", m, t)])
    return {0: ([], []), 1: one, 3: three}


def dist(P, a, b):
    return float(np.linalg.norm(P[a] - P[b]))


def main():
    rng = np.random.default_rng(7)
    model = AffineModel(rng)
    gp = FakeGP(rng, model.n_features)
    F = 500
    X = rng.normal(size=(F, model.n_features))
    Ug, Vg = gp.predict(X)
    offset, J = model.decode_affine()
    labels = (model.labels == "expression").astype(np.int64)
    print(f"bench_solver.py: d={model.n_features}, {model.layout.n_markers} markers; per frame through "
          f"_cgp.Solver.solve (binding + C), peer scipy SLSQP (numpy callbacks) on the same objective")
    print(f"{'case':44s} {'median_us':>10s} {'p99_us':>10s} {'scipy_median_us':>16s} {'ratio':>8s}")
    n_frames = 200
    for n, (cons, _) in constraint_sets(model, X[0], Ug[0]).items():
        # scipy on the fixed-weight objective, same frames
        ts_scipy = []
        for f in range(-3, n_frames // 4):  # f < 0: warm-up, not timed
            f = max(f, 0)
            x, U, V = X[f], Ug[f], float(Vg[f])
            _, parts = constraint_sets(model, x, U)[n]
            w = [50.0 * c.weight for c in constraint_sets(model, x, U)[n][0]]
            t0 = time.perf_counter()
            minimize(lambda v: numpy_objective(model, x, U, V, v, w, parts), U, method="SLSQP",
                     jac=lambda v: numpy_gradient(model, x, U, V, v, w, parts),
                     options={"ftol": 1e-12, "maxiter": 500})
            if len(ts_scipy) < n_frames // 4 + 3:
                ts_scipy.append((time.perf_counter() - t0) * 1e6)
        ts_scipy = ts_scipy[3:]
        sc_med, _ = stats(ts_scipy)
        for method, kw in (("lm", {}), ("lm", {"max_rounds": 1}), ("slsqp", {}), ("slsqp", {"max_rounds": 1}),
                           ("hard", {})):
            solver = _cgp.Solver(offset, J, labels, model.feature_regions, model.marker_regions,
                                 len(model.region_names), method=method, **kw)
            clists = [build_c_list(constraint_sets(model, X[f], Ug[f])[n][0], model) for f in range(n_frames)]
            ts = []
            for f in range(n_frames):
                U, V, x = Ug[f], float(Vg[f]), X[f]
                t0 = time.perf_counter()
                solver.solve(clists[f], -1, U, V, x)
                ts.append((time.perf_counter() - t0) * 1e6)
            med, p99 = stats(ts)
            name = f"{n} constraint(s), {method}" + (", 1 round (= scipy's objective)" if kw else "")
            print(f"{name:44s} {med:10.1f} {p99:10.1f} {sc_med:16.1f} {sc_med / med:8.1f}")
    # 500-frame sequence, 3 constraints (targets fixed across frames: MarkerPosition from frame 0)
    cons, parts0 = constraint_sets(model, X[0], Ug[0])[3]
    solver_lm = _cgp.Solver(offset, J, labels, model.feature_regions, model.marker_regions, len(model.region_names))
    solver_sq = _cgp.Solver(offset, J, labels, model.feature_regions, model.marker_regions, len(model.region_names),
                            method="slsqp")
    clist = build_c_list(cons, model)
    out = {}
    for name, s in (("lm", solver_lm), ("slsqp", solver_sq)):
        ts = []
        for _ in range(7):
            t0 = time.perf_counter()
            s.solve_sequence(clist, Ug, Vg, X, 2)
            ts.append((time.perf_counter() - t0) * 1e3)
        out[name] = stats(ts)
    t0 = time.perf_counter()
    Px_all = [model.decode(x) for x in X]
    for f in range(F):
        x, U, V = X[f], Ug[f], float(Vg[f])
        P = Px_all[f]
        a, b = parts0[0][1], parts0[0][2]
        c, e = parts0[1][1], parts0[1][2]
        parts = [("dist", a, b, 1.15 * dist(P, a, b)), ("dist", c, e, 1.2 * dist(P, c, e)), parts0[2]]
        minimize(lambda v: numpy_objective(model, x, U, V, v, [50.0, 50.0, 50.0], parts), U, method="SLSQP",
                 jac=lambda v: numpy_gradient(model, x, U, V, v, [50.0, 50.0, 50.0], parts),
                 options={"ftol": 1e-12, "maxiter": 500})
    scipy_ms = (time.perf_counter() - t0) * 1e3
    print(f"{'sequence (500 frames, 3 constraints)':44s} {'median_ms':>10s} {'p99_ms':>10s} {'scipy_ms (1x)':>16s} "
          f"{'ratio':>8s}")
    for name, (med, p99) in out.items():
        print(f"{name + ', 2 threads':44s} {med:10.2f} {p99:10.2f} {scipy_ms:16.1f} {scipy_ms / med:8.1f}")


if __name__ == "__main__":
    main()
