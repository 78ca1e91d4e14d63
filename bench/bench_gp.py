"""Gaussian-process benchmark through the Python API: cgp.GaussianProcess against scikit-learn's
GaussianProcessRegressor (ConstantKernel * RBF, alpha = sigma^2), measured in the same run on the same data.

Fit for N = 10, 30, 100, 300 and predict 1 / 500 frames, D = D' = 27. libcgp fits with its defaults (3 starts,
identity mean); scikit-learn with its default single start on T - S (the same model). Both use one BLAS thread
(OPENBLAS_NUM_THREADS=1 unless set: on this shared 2-core machine a BLAS thread pool only adds noise, and
libcgp's fit is sequential by design). Prints median and p99 per call and the ratio libcgp / sklearn
(below 1: libcgp is faster), plus both optima's negative log marginal likelihood.
"""
import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import sys  # noqa: E402
import time  # noqa: E402
import warnings  # noqa: E402

import numpy as np  # noqa: E402

import cgp  # noqa: E402

try:
    from sklearn.exceptions import ConvergenceWarning
    from sklearn.gaussian_process import GaussianProcessRegressor
    from sklearn.gaussian_process.kernels import RBF, ConstantKernel
except ImportError:  # pragma: no cover
    print("bench_gp.py: scikit-learn is not installed; nothing to compare with")
    sys.exit(0)

D = 27


def make_data(rng, n):
    """A smooth synthetic edit: T = S + 0.3 tanh(S W) + small noise (the same recipe as bench_gp.c)."""
    W = np.random.default_rng(99).normal(size=(D, D)) / np.sqrt(D)
    S = rng.normal(size=(n, D))
    return S, S + 0.3 * np.tanh(S @ W) + 0.01 * rng.normal(size=(n, D))


def timed(fn, reps):
    t = np.empty(reps)
    for i in range(reps):
        t0 = time.perf_counter()
        fn()
        t[i] = time.perf_counter() - t0
    return np.median(t), np.percentile(t, 99)


def fmt(sec):
    return f"{sec * 1e3:9.3f} ms" if sec >= 1e-3 else f"{sec * 1e6:9.1f} us"


def line(name, ours, peer, extra=""):
    print(f"{name:<20} libcgp median {fmt(ours[0])} p99 {fmt(ours[1])} | sklearn median {fmt(peer[0])} "
          f"p99 {fmt(peer[1])} | ratio {ours[0] / peer[0]:7.4f}{extra}")


def sk_model(noise=0.01):
    return GaussianProcessRegressor(ConstantKernel(1.0, (1e-5, 1e5)) * RBF(1.0, (1e-5, 1e5)), alpha=noise)


def main():
    rng = np.random.default_rng(2009)
    print(f"bench_gp.py: D = D' = {D}, OPENBLAS_NUM_THREADS={os.environ['OPENBLAS_NUM_THREADS']}, "
          f"libcgp {cgp.__version__}")
    warnings.simplefilter("ignore", ConvergenceWarning)
    models = {}
    for n, reps, sk_reps in ((10, 40, 10), (30, 30, 7), (100, 10, 3), (300, 5, 3)):
        S, T = make_data(rng, n)
        gp = cgp.GaussianProcess()
        ours = timed(lambda: gp.fit(S, T), reps)
        sk = sk_model()
        peer = timed(lambda: sk.fit(S, T - S), sk_reps)
        nl_ours = gp.neg_log_marginal_likelihood()
        nl_sk = -sk.log_marginal_likelihood_value_
        line(f"fit N={n}", ours, peer, f" | NLML libcgp {nl_ours:.6f} sklearn {nl_sk:.6f}")
        models[n] = (gp, sk)

    for n in (30, 100):
        gp, sk = models[n]
        X = rng.normal(size=(500, D))
        x1 = X[:1]
        ours = timed(lambda: gp.predict(x1), 3000)
        peer = timed(lambda: sk.predict(x1, return_std=True), 300)
        line(f"predict 1 N={n}", ours, peer)
        for threads in (1, 2):
            gp.threads = threads
            ours = timed(lambda: gp.predict(X), 500)
            peer = timed(lambda: sk.predict(X, return_std=True), 100)
            line(f"predict 500 N={n} t{threads}", ours, peer)
        gp.threads = 0
        U, V = gp.predict(X)
        Us, std = sk.predict(X, return_std=True)
        # different optima, so only a sanity check of scale, not an equality
        print(f"{'':<20} (max |U - U_sklearn| = {np.abs(U - (Us + X)).max():.3g} between the two fitted models)")


if __name__ == "__main__":
    main()
