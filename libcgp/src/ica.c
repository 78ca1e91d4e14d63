/* FastICA (Hyvarinen), symmetric with logcosh, the region model's ICA stage (paper section 3.2): own loops
 * only, so it runs inside the fit's parallel region (no BLAS there) and gives the same bits on any thread.
 * Authoring library only (the runtime never fits). */
#include "ica.h"

#include <float.h>
#include <math.h>
#include <string.h>

/* Symmetric decorrelation W <- (W W^T)^{-1/2} W (k x k); scratch holds 4 k^2 + k doubles. */
static void sym_decorrelate(double *W, size_t k, double *scratch) {
    double *M = scratch, *V = M + k * k, *T = V + k * k, *W2 = T + k * k, *w = W2 + k * k;
    for (size_t i = 0; i < k; ++i)
        for (size_t j = 0; j < k; ++j) {
            double s = 0;
            for (size_t l = 0; l < k; ++l) s += W[i * k + l] * W[j * k + l];
            M[i * k + j] = s;
        }
    cgp_jacobi_eig(M, k, w, V);
    for (size_t i = 0; i < k; ++i) w[i] = 1.0 / sqrt(fmax(w[i], DBL_MIN));
    /* T = V diag(w) V^T */
    for (size_t i = 0; i < k; ++i)
        for (size_t j = 0; j < k; ++j) {
            double s = 0;
            for (size_t l = 0; l < k; ++l) s += V[i * k + l] * w[l] * V[j * k + l];
            T[i * k + j] = s;
        }
    for (size_t i = 0; i < k; ++i)
        for (size_t j = 0; j < k; ++j) {
            double s = 0;
            for (size_t l = 0; l < k; ++l) s += T[i * k + l] * W[l * k + j];
            W2[i * k + j] = s;
        }
    memcpy(W, W2, k * k * sizeof(double));
}

static uint64_t splitmix64(uint64_t *s) {
    uint64_t z = (*s += 0x9E3779B97F4A7C15ull);
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
    return z ^ (z >> 31);
}

static double gauss(uint64_t *s) {
    double u1 = ((double)(splitmix64(s) >> 11) + 0.5) * (1.0 / 9007199254740992.0);
    double u2 = (double)(splitmix64(s) >> 11) * (1.0 / 9007199254740992.0);
    return sqrt(-2.0 * log(u1)) * cos(6.283185307179586 * u2);
}

/* tanh through one exp (glibc's tanh is several times slower; the error is a few ulps). */
static inline double fast_tanh(double x) {
    double e = exp(-2.0 * fabs(x));
    double t = (1.0 - e) / (1.0 + e);
    return x < 0 ? -t : t;
}

/* Symmetric FastICA with logcosh (g = tanh) on whitened data Z (F columns of k contiguous values), from a
 * random start. W (k x k) receives the unmixing matrix (rows orthonormal); scratch: 6 k^2 + 3 k doubles.
 * damped: Hyvarinen's stabilised variant, W <- W + mu (W_fixed_point - W) with the rows' signs aligned and
 * mu halved (down to 0.05) whenever a step is not 10 % smaller than the one before. Returns the last step's
 * max_i | |<w_i new, w_i old>| - 1 |. */
static double fastica_start(const double *Z, size_t F, size_t k, uint64_t seed, int max_iter, double tol,
                            int damped, double *W, double *scratch, int *iters, int *converged) {
    double *W1 = scratch, *GZ = W1 + k * k, *gp = GZ + k * k, *u = gp + k, *dec = u + k;
    uint64_t st = seed;
    for (size_t i = 0; i < k * k; ++i) W[i] = gauss(&st);
    sym_decorrelate(W, k, dec);
    *iters = 0;
    *converged = 0;
    double last = INFINITY, mu = 1.0;
    for (int it = 0; it < max_iter; ++it) {
        memset(GZ, 0, k * k * sizeof(double));
        memset(gp, 0, k * sizeof(double));
        for (size_t t = 0; t < F; ++t) {
            const double *z = Z + t * k;
            for (size_t a = 0; a < k; ++a) {
                double s = 0;
                const double *wa = W + a * k;
                for (size_t b = 0; b < k; ++b) s += wa[b] * z[b];
                u[a] = fast_tanh(s);
            }
            for (size_t a = 0; a < k; ++a) {
                double g = u[a];
                gp[a] += 1.0 - g * g;
                double *ga = GZ + a * k;
                for (size_t b = 0; b < k; ++b) ga[b] += g * z[b];
            }
        }
        double invF = 1.0 / (double)F;
        for (size_t a = 0; a < k; ++a)
            for (size_t b = 0; b < k; ++b) W1[a * k + b] = GZ[a * k + b] * invF - gp[a] * invF * W[a * k + b];
        sym_decorrelate(W1, k, dec);
        if (damped) {
            for (size_t a = 0; a < k; ++a) {
                double s = 0;
                for (size_t b = 0; b < k; ++b) s += W1[a * k + b] * W[a * k + b];
                double sg = s < 0 ? -1.0 : 1.0;
                for (size_t b = 0; b < k; ++b)
                    W1[a * k + b] = W[a * k + b] + mu * (sg * W1[a * k + b] - W[a * k + b]);
            }
            sym_decorrelate(W1, k, dec);
        }
        double lim = 0;
        for (size_t a = 0; a < k; ++a) {
            double s = 0;
            for (size_t b = 0; b < k; ++b) s += W1[a * k + b] * W[a * k + b];
            lim = fmax(lim, fabs(fabs(s) - 1.0));
        }
        memcpy(W, W1, k * k * sizeof(double));
        *iters = it + 1;
        if (damped && lim > 0.9 * last) mu = fmax(0.5 * mu, 0.05);
        last = lim;
        if (lim < tol) {
            *converged = 1;
            break;
        }
    }
    return last;
}

/* FastICA: the plain fixed-point iteration first; from some starts it never converges (on the built-in
 * sample's nose region 8 of 20 random starts wander at a step of ~0.04 for good, for seed 2 98 of 100, in
 * numpy as in scikit-learn's algorithm), and then the stabilised variant from the same start, which
 * converged from all 100 there (median 6 iterations). Regions that converge plainly are unchanged by the
 * fallback. If neither converges, the run whose last step was smaller is kept (re-run: no extra memory). */
void cgp_fastica(const double *Z, size_t F, size_t k, uint64_t seed, int max_iter, double tol, double *W,
                 double *scratch, int *iters, int *converged) {
    double plain = fastica_start(Z, F, k, seed, max_iter, tol, 0, W, scratch, iters, converged);
    if (*converged) return;
    double damped = fastica_start(Z, F, k, seed, max_iter, tol, 1, W, scratch, iters, converged);
    if (!*converged && plain < damped) fastica_start(Z, F, k, seed, max_iter, tol, 0, W, scratch, iters, converged);
}
