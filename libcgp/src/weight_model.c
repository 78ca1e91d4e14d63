/* The low-rank weight models' factorisation (issue 15; CGP_WEIGHT_MODEL_LOWRANK_*): the key frames' edits of
 * K rig shapes as a few shared latent curves times per-shape loadings, D ~ P o (U A^T). Authoring library only:
 * an engine applies the saved model (editor.c, weight_space_prior); only learning factorises. */
#include "internal.h"

#include <math.h>
#include <string.h>

#define FACTOR_MAX_ROUNDS 5000 /* ALS converges linearly, slowly where shapes barely move: bounded anyway */
#define SUBSPACE_ROUNDS 60

/* x (r values) = N^-1 b for a small symmetric positive semi-definite N (r x r, overwritten), with a ridge of
 * 1e-12 of its mean diagonal so that a direction nothing observed pins stays 0, plus `floor` (see
 * ridge_floor). 0 when N is 0 (x = 0). */
static int solve_small(size_t r, double *N, const double *b, double *x, double floor) {
    double tr = 0;
    for (size_t j = 0; j < r; ++j) tr += N[j * r + j];
    if (!(tr > 0)) {
        for (size_t j = 0; j < r; ++j) x[j] = 0;
        return 0;
    }
    for (size_t j = 0; j < r; ++j) N[j * r + j] += 1e-12 * tr / (double)r + floor;
    for (size_t j = 0; j < r; ++j) { /* Cholesky, lower, in place */
        for (size_t k = 0; k < j; ++k) {
            double t = N[j * r + k];
            for (size_t m = 0; m < k; ++m) t -= N[j * r + m] * N[k * r + m];
            N[j * r + k] = t / N[k * r + k];
        }
        double t = N[j * r + j];
        for (size_t m = 0; m < j; ++m) t -= N[j * r + m] * N[j * r + m];
        N[j * r + j] = sqrt(t > 0 ? t : 1e-300);
    }
    for (size_t j = 0; j < r; ++j) {
        double t = b[j];
        for (size_t m = 0; m < j; ++m) t -= N[j * r + m] * x[m];
        x[j] = t / N[j * r + j];
    }
    for (size_t j = r; j-- > 0;) {
        double t = x[j];
        for (size_t m = j + 1; m < r; ++m) t -= N[m * r + j] * x[m];
        x[j] = t / N[j * r + j];
    }
    return 1;
}

/* Q (K x r, row-major) = the leading r right singular vectors of Dm (n x K: the observed edits the model can
 * explain, others 0) by subspace iteration on Dm^T Dm, applied as Dm^T (Dm Q) (never K x K), from the unit
 * vectors of the r most edited shapes: deterministic, no LAPACK. T: K x r, Y: n x r scratch. */
static void leading_directions(size_t n, size_t K, size_t r, const double *Dm, double *Q, double *T, double *Y) {
    memset(Q, 0, K * r * sizeof *Q);
    for (size_t j = 0; j < r; ++j) { /* e_k for the j-th largest column norm not yet taken */
        size_t best = K;
        double best_sq = -1;
        for (size_t k = 0; k < K; ++k) {
            int taken = 0;
            for (size_t m = 0; m < j; ++m) taken |= Q[k * r + m] != 0;
            double sq = 0;
            for (size_t i = 0; i < n; ++i) sq += Dm[i * K + k] * Dm[i * K + k];
            if (!taken && sq > best_sq) best = k, best_sq = sq;
        }
        if (best < K) Q[best * r + j] = 1;
    }
    for (int round = 0; round < SUBSPACE_ROUNDS; ++round) {
        for (size_t i = 0; i < n; ++i) /* Y = Dm Q */
            for (size_t j = 0; j < r; ++j) {
                double t = 0;
                for (size_t k = 0; k < K; ++k) t += Dm[i * K + k] * Q[k * r + j];
                Y[i * r + j] = t;
            }
        for (size_t k = 0; k < K; ++k) /* T = Dm^T Y */
            for (size_t j = 0; j < r; ++j) {
                double t = 0;
                for (size_t i = 0; i < n; ++i) t += Dm[i * K + k] * Y[i * r + j];
                T[k * r + j] = t;
            }
        for (size_t j = 0; j < r; ++j) { /* Gram-Schmidt, twice for the last bits of orthogonality */
            for (int pass = 0; pass < 2; ++pass)
                for (size_t m = 0; m < j; ++m) {
                    double dot = 0;
                    for (size_t k = 0; k < K; ++k) dot += T[k * r + j] * T[k * r + m];
                    for (size_t k = 0; k < K; ++k) T[k * r + j] -= dot * T[k * r + m];
                }
            double nrm = 0;
            for (size_t k = 0; k < K; ++k) nrm += T[k * r + j] * T[k * r + j];
            nrm = sqrt(nrm);
            for (size_t k = 0; k < K; ++k) T[k * r + j] = nrm > 0 ? T[k * r + j] / nrm : 0;
        }
        memcpy(Q, T, K * r * sizeof *Q);
    }
}

typedef struct factor_problem {
    size_t n, K, r;
    const double *D, *P; /* n x K: the edits and their multipliers (P NULL: 1) */
    const unsigned char *observed; /* n x K */
} factor_problem;

static double multiplier(const factor_problem *p, size_t i, size_t k) { return p->P ? p->P[i * p->K + k] : 1.0; }

/* 1e-16 (rounding, squared: a bias of 1e-12 where multipliers are 0.01) of the largest normal matrix's mean
 * diagonal any row could have (|multiplier| <= 1 once scaled): rows of `count` x r. A shape whose every observed entry has a multiplier of ~0 where the latent values are not
 * (a weight at 0 on the edited keys, its rounding noise of 1e-16 where nothing was edited) got a loading of
 * noise / noise, often the largest, which normalise made 1: a shape never edited was then edited wildly
 * wherever its weight is not 0. Relative to the whole factor, such a row stays ~0. */
static double ridge_floor(const double *X, size_t count, size_t r) {
    double s = 0;
    for (size_t i = 0; i < count * r; ++i) s += X[i] * X[i];
    return 1e-16 * s / (double)r;
}

/* One half-round's row: by_key, row `fixed` of U from A (over the shapes); else row `fixed` of A from U (over
 * the keys). floor: ridge_floor of the other factor. */
static void update_row(const factor_problem *p, int by_key, size_t fixed, const double *other, double *out,
                       double *N, double *b, double floor) {
    const size_t r = p->r, count = by_key ? p->K : p->n;
    memset(N, 0, r * r * sizeof *N);
    memset(b, 0, r * sizeof *b);
    for (size_t j = 0; j < count; ++j) {
        const size_t i = by_key ? fixed : j, k = by_key ? j : fixed;
        if (!p->observed[i * p->K + k]) continue;
        const double f = multiplier(p, i, k), d = p->D[i * p->K + k], *o = other + j * r;
        for (size_t a = 0; a < r; ++a) {
            b[a] += f * d * o[a];
            for (size_t c = 0; c < r; ++c) N[a * r + c] += f * f * o[a] * o[c];
        }
    }
    solve_small(r, N, b, out, floor);
}

static double residual_sq(const factor_problem *p, const double *U, const double *A) {
    double s = 0;
    for (size_t i = 0; i < p->n; ++i)
        for (size_t k = 0; k < p->K; ++k) {
            if (!p->observed[i * p->K + k]) continue;
            double m = 0;
            for (size_t a = 0; a < p->r; ++a) m += U[i * p->r + a] * A[k * p->r + a];
            double e = p->D[i * p->K + k] - multiplier(p, i, k) * m;
            s += e * e;
        }
    return s;
}

/* Each column of A scaled so that its largest |entry| (the first of equals) is 1, U inversely: the product is
 * unchanged and the factors are unique up to the rotation within a rank > 1. */
static void normalise(size_t n, size_t K, size_t r, double *U, double *A) {
    for (size_t j = 0; j < r; ++j) {
        size_t best = 0;
        for (size_t k = 1; k < K; ++k)
            if (fabs(A[k * r + j]) > fabs(A[best * r + j])) best = k;
        const double s = A[best * r + j];
        if (s == 0) continue;
        for (size_t k = 0; k < K; ++k) A[k * r + j] /= s;
        for (size_t i = 0; i < n; ++i) U[i * r + j] *= s;
    }
}

static cgp_status check_factor_args(size_t n, size_t K, const double *w_in, const double *w_ed, const double *lo,
                                    const double *hi, int model, size_t rank, const double *U, const double *A,
                                    cgp_error *err) {
    CGP_CHECK_NOT_NULL(err, w_in, "weights_in");
    CGP_CHECK_NOT_NULL(err, w_ed, "weights_edited");
    CGP_CHECK_NOT_NULL(err, U, "latent_out");
    CGP_CHECK_NOT_NULL(err, A, "loadings_out");
    if (model != CGP_WEIGHT_MODEL_LOWRANK_ADDITIVE && model != CGP_WEIGHT_MODEL_LOWRANK_GAIN)
        return cgp_fail(err, CGP_ERR_INVALID_ARG, "model %d: not a CGP_WEIGHT_MODEL_LOWRANK_*", model);
    if (n == 0 || K == 0) return cgp_fail(err, CGP_ERR_INVALID_ARG, "n = %zu, K = %zu: both must be > 0", n, K);
    if (rank < 1 || rank > CGP_WEIGHT_MAX_RANK || rank > n || rank > K)
        return cgp_fail(err, CGP_ERR_INVALID_ARG, "rank %zu: must be in [1, min(%d, n = %zu, K = %zu)]", rank,
                        CGP_WEIGHT_MAX_RANK, n, K);
    size_t nk = 0;
    CGP_TRY(cgp_check_mul(n, K, &nk, "n x K", err));
    CGP_TRY(cgp_check_finite_rows(w_in, n, K, 1, 0, "weights_in", "shape", err));
    CGP_TRY(cgp_check_finite_rows(w_ed, n, K, 1, 0, "weights_edited", "shape", err));
    if (lo) CGP_TRY(cgp_check_finite(lo, K, "lower", err));
    if (hi) CGP_TRY(cgp_check_finite(hi, K, "upper", err));
    for (size_t k = 0; k < K; ++k)
        if (!((lo ? lo[k] : 0.0) < (hi ? hi[k] : 1.0)))
            return cgp_fail(err, CGP_ERR_INVALID_ARG, "shape %zu: lower bound %g is not below the upper %g", k,
                            lo ? lo[k] : 0.0, hi ? hi[k] : 1.0);
    return CGP_OK;
}

/* An entry is observed unless the edit moved it onto a bound (censored: it wanted at least that much). */
static void observed_entries(size_t n, size_t K, const double *w_in, const double *w_ed, const double *lo,
                             const double *hi, double *D, unsigned char *obs) {
    for (size_t i = 0; i < n; ++i)
        for (size_t k = 0; k < K; ++k) {
            const double l = lo ? lo[k] : 0.0, h = hi ? hi[k] : 1.0, tol = 1e-9 * (h - l);
            const double e = w_ed[i * K + k], d = e - w_in[i * K + k];
            D[i * K + k] = d;
            obs[i * K + k] = (e > l + tol && e < h - tol) || fabs(d) <= tol;
        }
}

/* e with max |x_i| = m 2^e, m in [0.5, 1) (0 when every x_i is 0). */
static int max_exponent(const double *x, size_t count) {
    double m = 0;
    for (size_t i = 0; i < count; ++i) m = fmax(m, fabs(x[i]));
    int e = 0;
    if (m > 0) frexp(m, &e);
    return e;
}

cgp_status cgp_weight_factor(size_t n, size_t K, const double *weights_in, const double *weights_edited,
                             const double *lower, const double *upper, int model, size_t rank, double *latent_out,
                             double *loadings_out, unsigned char *determined_out, cgp_error *err) {
    CGP_TRY(check_factor_args(n, K, weights_in, weights_edited, lower, upper, model, rank, latent_out, loadings_out,
                              err));
    const size_t r = rank;
    cgp_allocator a = cgp_allocator_or_default(NULL);
    double *D = cgp_alloc_array(&a, n * K, sizeof *D);
    double *Dm = cgp_alloc_array(&a, n * K, sizeof *Dm);
    double *T = cgp_alloc_array(&a, K * r, sizeof *T);
    double *Y = cgp_alloc_array(&a, n * r, sizeof *Y);
    unsigned char *obs = cgp_alloc_array(&a, n * K, 1);
    const int gain = model == CGP_WEIGHT_MODEL_LOWRANK_GAIN;
    double *P = gain ? cgp_alloc_array(&a, n * K, sizeof *P) : NULL;
    cgp_status st = CGP_OK;
    if (!D || !Dm || !T || !Y || !obs || (gain && !P)) {
        st = cgp_fail(err, CGP_ERR_OUT_OF_MEMORY, "cgp_weight_factor: out of memory");
        goto done;
    }
    observed_entries(n, K, weights_in, weights_edited, lower, upper, D, obs);
    /* unit-free: D and P scaled by powers of two to a largest |entry| in [0.5, 1) (exact), U scaled back at the
     * end; the start's subspace iteration squares D twice and under/overflowed beyond ~1e+-77 (A = 0) */
    const int eD = max_exponent(D, n * K), eP = gain ? max_exponent(weights_in, n * K) : 0;
    for (size_t i = 0; i < n * K; ++i) D[i] = ldexp(D[i], -eD);
    if (gain)
        for (size_t i = 0; i < n * K; ++i) P[i] = ldexp(weights_in[i], -eP);
    factor_problem p = {n, K, r, D, P, obs};
    /* the start: the leading directions of the observed edits (the multiplier's zeros left out) */
    for (size_t i = 0; i < n * K; ++i) Dm[i] = obs[i] && multiplier(&p, i / K, i % K) != 0 ? D[i] : 0.0;
    leading_directions(n, K, r, Dm, loadings_out, T, Y);
    double N[CGP_WEIGHT_MAX_RANK * CGP_WEIGHT_MAX_RANK], b[CGP_WEIGHT_MAX_RANK];
    double prev = INFINITY, total = 0;
    for (size_t i = 0; i < n * K; ++i) total += obs[i] ? D[i] * D[i] : 0.0;
    for (int round = 0; round < FACTOR_MAX_ROUNDS; ++round) {
        const double fa = ridge_floor(loadings_out, K, r);
        for (size_t i = 0; i < n; ++i) update_row(&p, 1, i, loadings_out, latent_out + i * r, N, b, fa);
        const double fu = ridge_floor(latent_out, n, r);
        for (size_t k = 0; k < K; ++k) update_row(&p, 0, k, latent_out, loadings_out + k * r, N, b, fu);
        const double res = residual_sq(&p, latent_out, loadings_out);
        /* converged: no progress (ALS never increases it but by rounding), or exact to rounding */
        if (!(res < prev * (1 - 1e-12)) || res <= 1e-28 * total) break;
        prev = res;
    }
    const double fa = ridge_floor(loadings_out, K, r);
    for (size_t i = 0; i < n; ++i) update_row(&p, 1, i, loadings_out, latent_out + i * r, N, b, fa); /* U matches A */
    normalise(n, K, r, latent_out, loadings_out);
    for (size_t i = 0; i < n * r; ++i) latent_out[i] = ldexp(latent_out[i], eD - eP);
    for (size_t i = 0; i < n * r; ++i)
        if (!isfinite(latent_out[i])) { /* a gain of edits ~1e300 on weights ~1e-300 */
            st = cgp_fail(err, CGP_ERR_NONFINITE, "cgp_weight_factor: the latent values overflow");
            goto done;
        }
    if (determined_out) { /* a key frame's u is pinned when every latent direction meets an observed entry */
        double top = 0;
        for (size_t i = 0; i < n; ++i) {
            double info = INFINITY;
            for (size_t j = 0; j < r; ++j) {
                double t = 0;
                for (size_t k = 0; k < K; ++k) {
                    const double f = multiplier(&p, i, k) * loadings_out[k * r + j];
                    if (obs[i * K + k]) t += f * f;
                }
                info = fmin(info, t);
            }
            D[i] = info; /* D is no longer needed: row i's information */
            top = fmax(top, info);
        }
        for (size_t i = 0; i < n; ++i) determined_out[i] = top > 0 && D[i] > 1e-6 * top;
    }
done:
    cgp_free(&a, D);
    cgp_free(&a, Dm);
    cgp_free(&a, T);
    cgp_free(&a, Y);
    cgp_free(&a, obs);
    cgp_free(&a, P);
    if (st == CGP_OK) cgp_ok(err);
    return st;
}
