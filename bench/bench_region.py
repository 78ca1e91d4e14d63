"""Region model fit and per-frame encode/decode against scikit-learn's PCA + FastICA pipeline, same data, same
run (runs interleaved so both see the same machine load; one BLAS thread each). One line per case: median,
p99, peer, ratio, and process CPU time (less sensitive to other jobs on the machine)."""
import time
import warnings

import numpy as np
from threadpoolctl import threadpool_limits
from sklearn.decomposition import PCA, FastICA

import cgp
from cgp import _cgp

PAPER = (4, 8, 3, 3, 6, 3)


def face_like(F, rng):
    """90 markers of the default layout; each region moves along 10 source directions (syllable-rate
    sinusoids and Laplacian noise, decreasing scale) plus 0.01 noise."""
    layout = cgp.MarkerLayout.default()
    X = np.repeat(rng.normal(size=(len(layout), 3))[None] * 30, F, axis=0)
    t = np.arange(F)
    for r in layout.region_names:
        idx = layout.region_indices(r)
        S = np.stack([np.sin(0.04 * t * (k + 1)) if k % 2 else rng.laplace(size=F) for k in range(10)], 1)
        D = rng.normal(size=(10, len(idx), 3)) / (1 + np.arange(10))[:, None, None]
        X[:, idx] += np.einsum("fk,kmc->fmc", S, D) + 0.01 * rng.normal(size=(F, len(idx), 3))
    return X, layout


def sklearn_fit(X, layout, counts):
    out = []
    for r, k in zip(layout.region_names, counts):
        idx = layout.region_indices(r)
        Xr = X[:, idx].reshape(len(X), -1)
        pca = PCA(n_components=k, svd_solver="full").fit(Xr)
        ica = FastICA(n_components=k, algorithm="parallel", fun="logcosh", whiten="unit-variance",
                      random_state=0, max_iter=200, tol=1e-4).fit(pca.transform(Xr))
        out.append((idx, pca, ica))
    return out


def sklearn_encode(models, x):
    return np.concatenate([ica.transform(pca.transform(x[idx].reshape(1, -1)))[0] for idx, pca, ica in models])


def stats(t):
    t = np.sort(np.asarray(t))
    return np.median(t), t[min(len(t) - 1, int(round(0.99 * (len(t) - 1))))]


def main():
    # One BLAS thread for everybody (numpy's, scikit-learn's and libcgp's OpenBLAS): on this shared 2-core
    # machine idle-spinning BLAS threads of one library otherwise steal the cores of the next measurement.
    with threadpool_limits(limits=1):
        run()


def run():
    rng = np.random.default_rng(0)
    X5000, layout = face_like(5000, rng)
    region_of = {r: i for i, r in enumerate(layout.region_names)}
    marker_regions = np.array([region_of[r] for r in layout.regions])
    warnings.simplefilter("ignore")
    for F, runs in ((500, 15), (5000, 7)):
        X = X5000[:F]
        ours, full, peer, ours_cpu, peer_cpu = [], [], [], [], []
        for _ in range(runs):
            c0, t0 = time.process_time(), time.perf_counter()
            _cgp.RegionModel.fit(X, marker_regions, 6, components=np.array(PAPER))
            ours.append(time.perf_counter() - t0)
            ours_cpu.append(time.process_time() - c0)
            t0 = time.perf_counter()
            cgp.RegionModel.fit(X, layout, components=PAPER)
            full.append(time.perf_counter() - t0)
            c0, t0 = time.process_time(), time.perf_counter()
            sklearn_fit(X, layout, PAPER)
            peer.append(time.perf_counter() - t0)
            peer_cpu.append(time.process_time() - c0)
        (om, op), (fm, fp), (pm, pp) = stats(ours), stats(full), stats(peer)
        oc, pc = np.median(ours_cpu), np.median(peer_cpu)
        print(f"fit F={F:<5} 4/8/3/3/6/3  C median {om * 1e3:7.2f} ms p99 {op * 1e3:7.2f} ms | "
              f"cgp.RegionModel.fit (with labels) median {fm * 1e3:7.2f} ms | "
              f"scikit-learn median {pm * 1e3:7.2f} ms p99 {pp * 1e3:7.2f} ms | ratio C/sklearn {om / pm:.3f} | "
              f"process CPU: C {oc * 1e3:.2f} ms, sklearn {pc * 1e3:.2f} ms, ratio {oc / pc:.3f}")
    model = cgp.RegionModel.fit(X5000, layout, components=PAPER)
    sk = sklearn_fit(X5000, layout, PAPER)
    x = X5000[123]
    y = model.encode(x)
    ours, peer, dec = [], [], []
    for i in range(300):
        t0 = time.perf_counter()
        model.encode(x)
        ours.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        model.decode(y)
        dec.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        sklearn_encode(sk, x)
        peer.append(time.perf_counter() - t0)
    (om, op), (dm, dp), (pm, pp) = stats(ours), stats(dec), stats(peer)
    print(f"encode 1 frame from Python  median {om * 1e6:7.2f} us p99 {op * 1e6:7.2f} us | scikit-learn transform "
          f"median {pm * 1e6:7.2f} us p99 {pp * 1e6:7.2f} us | ratio {om / pm:.4f}")
    print(f"decode 1 frame from Python  median {dm * 1e6:7.2f} us p99 {dp * 1e6:7.2f} us "
          f"(C-level per-frame latency: bench_region binary)")


if __name__ == "__main__":
    main()
