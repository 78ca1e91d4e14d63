"""The Eq. 2 kernel matrix of key-frame recommendation (EditSession.recommend_keyframes scores F x F
candidates, F <= 4000): cgp.gp.kernel_matrix (C, cgp_gp_kernel_matrix) against the numpy formula it replaced
(BLAS Gram matrix + np.exp), measured in the same run on the same data, isotropic and ARD, d = 24 features.
One BLAS thread (OPENBLAS_NUM_THREADS=1 unless set; the C call is single-threaded). Prints median and p99
per call and the ratio C / numpy (below 1: C is faster), and the largest relative difference (the numpy
Gram-matrix form |x|^2 + |y|^2 - 2 x.y loses ~1e-8 to cancellation; C sums the differences)."""
import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import time  # noqa: E402

import numpy as np  # noqa: E402

from cgp.gp import kernel_matrix  # noqa: E402


def numpy_kernel(X, ell, magnitude):
    """The formula recommend_frames held before it called C."""
    ell = np.atleast_1d(ell)
    Xs = X / ell if ell.size > 1 else X
    sq = (Xs * Xs).sum(1)
    D2 = np.maximum(sq[:, None] + sq[None, :] - 2 * Xs @ Xs.T, 0.0)
    return magnitude * (np.exp(-0.5 * D2) if ell.size > 1 else np.exp(-D2 / (2 * float(ell[0]) ** 2)))


def timed(fn, reps):
    ts = []
    for _ in range(reps):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    return np.median(ts), np.percentile(ts, 99)


def main():
    rng = np.random.default_rng(0)
    print(f"load average {os.getloadavg()[0]:.2f}")
    for F in (1000, 4000):
        X = np.cumsum(rng.normal(size=(F, 24)), axis=0)
        for name, ell in (("iso", 3.0), ("ard", np.linspace(2.0, 5.0, 24))):
            reps = 15 if F <= 1000 else 7
            c = timed(lambda: kernel_matrix(X, X, ell, 1.0), reps)
            n = timed(lambda: numpy_kernel(X, ell, 1.0), reps)
            K, R = kernel_matrix(X, X, ell, 1.0), numpy_kernel(X, ell, 1.0)
            rel = float(np.max(np.abs(K - R) / np.maximum(R, 1e-300)) * (R > 1e-200).any())
            print(f"F={F:5d} {name}: C median {c[0] * 1e3:7.1f} ms p99 {c[1] * 1e3:7.1f} | numpy median "
                  f"{n[0] * 1e3:7.1f} ms p99 {n[1] * 1e3:7.1f} | C/numpy {c[0] / n[0]:.2f} | max rel diff {rel:.1e}")
    print(f"load average {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
