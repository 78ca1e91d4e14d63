/* The inverse rig: blendshape weights from markers by bounded least squares on the K x K normal equations
 * (an exact primal active-set method; see the rig section of cgp.h). */
#include "internal.h"
#include "rig_internal.h"

#include <float.h>
#include <math.h>
#include <stdio.h>
#include <string.h>

/* CGP_RIG_NO_SIMD: build only the portable kernels (they give the same results bit for bit). */
#if (defined(__x86_64__) || defined(__i386__)) && (defined(__GNUC__) || defined(__clang__)) && !defined(CGP_RIG_NO_SIMD)
#  define CGP_RIG_X86 1
#  include <immintrin.h>
#else
#  define CGP_RIG_X86 0
#endif

enum { FREE = 0, AT_LOWER = -1, AT_UPPER = 1 };

struct cgp_rig {
    cgp_allocator alloc;
    size_t K, M;
    double *D;       /* K x 3M: shape k's marker deltas, contiguous */
    double *neutral; /* 3M */
    double *G;       /* K x K: D D^T, plus rho s on the diagonal of each dependent shape */
    double *Lfull;   /* K x K: Cholesky of G + rho s I (every shape free: the cold start), or NULL */
    double *lower, *upper;
    double scale;    /* s = trace(G) / K */
    double rho;      /* relative Tikhonov weight (0 or CGP_RIG_RIDGE) */
    double wscale;   /* max |bound|, at least 1: the weights' own scale for tolerances */
    int nonneg;      /* every lower bound >= 0: the L1 term is linear */
    size_t n_dep;
    size_t *dep;
    int threads;
    cgp_parallel_for pf;       /* opts.parallel_for: executor of solve_sequence (run NULL: libcgp's) */
    cgp_progress_fn progress;  /* of the public sequence solves, between blocks (NULL: none) */
    void *progress_user;
    int avx2;        /* the CPU runs the AVX2 kernels (runtime check; same results as the portable ones) */
    int pdas;        /* well-conditioned at the markers: solves start with the primal-dual phase (pdas_phase) */
};

struct cgp_rig_scratch {
    cgp_allocator alloc;
    long long bad;             /* solve_pass: this lane's lowest failing frame (-1: none) and its error */
    cgp_error bad_err;
    const cgp_rig *rig;
    double *L;                 /* K x K: Cholesky of the free block */
    double *c, *w, *z, *t;     /* K */
    double *dinv;              /* K: 1 / diag(L), for the triangular solves */
    double *u, *v;             /* K: the first round's projection test (projection_descends), pdas_phase's point */
    double *b;                 /* 3M */
    int *state;                /* K */
    size_t *fidx;              /* K: the free shapes in factor order */
    unsigned char *in_factor;  /* K */
    unsigned char *viol;       /* K: violates KKT this round */
    unsigned char *released_mark; /* K: released together in the last round */
    size_t *bidx;              /* K: the shapes with non-zero weight */
    size_t nf;                 /* size of the factor */
    double fdiag;              /* the diagonal term the factor was made with */
    int valid;                 /* the factor matches fidx[0..nf) (reset by a failed solve) */
};

cgp_rig_opts cgp_rig_opts_default(void) {
    cgp_rig_opts o;
    memset(&o, 0, sizeof o);
    o.guard = CGP_OPTS_GUARD;
    return o;
}

cgp_rig_solve_opts cgp_rig_solve_opts_default(void) {
    cgp_rig_solve_opts o;
    memset(&o, 0, sizeof o);
    o.guard = CGP_OPTS_GUARD;
    return o;
}

void cgp_rig_destroy(cgp_rig *r) {
    if (r == NULL) return;
    cgp_allocator a = r->alloc;
    cgp_free(&a, r->D);
    cgp_free(&a, r->neutral);
    cgp_free(&a, r->G);
    cgp_free(&a, r->Lfull);
    cgp_free(&a, r->lower);
    cgp_free(&a, r->upper);
    cgp_free(&a, r->dep);
    cgp_free(&a, r);
}

/* The primal-dual phase runs on rigs whose every kept shape has more than this fraction of its squared norm
 * outside the span of the kept shapes before it (a relative, unit-free measure of conditioning at the markers:
 * 7e-3 on the real ARKit rig of the benchmark, 5e-8 on its synthetic one, where the phase cycles on most frames
 * and the primal method alone is faster). */
#define RIG_PDAS_MIN_PIVOT 1e-5 /* (a dependent shape that moves markers counts as 0; one that moves none is apart) */

/* Greedy Cholesky of the Gram matrix in shape order: shape k is dependent when its squared distance from the
 * span of the kept shapes before it is below CGP_RIG_DEPENDENT_TOL of its squared norm. */
static cgp_status find_dependent(cgp_rig *r, cgp_error *err) {
    size_t K = r->K;
    double *L = cgp_calloc_array(&r->alloc, K * K, sizeof *L);
    size_t *kept = cgp_alloc_array(&r->alloc, K, sizeof *kept);
    r->dep = cgp_alloc_array(&r->alloc, K, sizeof *r->dep);
    if (!L || !kept || !r->dep) {
        cgp_free(&r->alloc, L);
        cgp_free(&r->alloc, kept);
        return cgp_fail(err, CGP_ERR_OUT_OF_MEMORY, "cgp_rig_create: out of memory (dependency check)");
    }
    size_t nk = 0;
    double min_pivot = 1.0; /* the least fraction of a kept shape's squared norm outside the kept ones before it */
    r->n_dep = 0;
    for (size_t k = 0; k < K; ++k) {
        /* row nk of L for column k against the kept shapes: L[nk][j] = (G[k][kept_j] - sum_p L[nk][p] L[j][p]) / L[j][j] */
        double *row = L + nk * K;
        double rem = r->G[k * K + k];
        for (size_t j = 0; j < nk; ++j) {
            double v = r->G[k * K + kept[j]];
            for (size_t p = 0; p < j; ++p) v -= row[p] * L[j * K + p];
            row[j] = v / L[j * K + j];
            rem -= row[j] * row[j];
        }
        if (!(r->G[k * K + k] > 0) || rem <= CGP_RIG_DEPENDENT_TOL * r->G[k * K + k]) {
            r->dep[r->n_dep++] = k;
            if (r->G[k * K + k] > 0) min_pivot = 0.0; /* in the others' span: ill-conditioned but for the ridge */
            continue;
        }
        row[nk] = sqrt(rem);
        kept[nk++] = k;
        if (rem < min_pivot * r->G[k * K + k]) min_pivot = rem / r->G[k * K + k];
    }
    r->pdas = min_pivot > RIG_PDAS_MIN_PIVOT;
    cgp_free(&r->alloc, L);
    cgp_free(&r->alloc, kept);
    return CGP_OK;
}

static int factor_add(const cgp_rig *r, cgp_rig_scratch *s, size_t k, double diag);

/* The Cholesky factor of the whole regularised Gram matrix, the cold start's factor: every shape added to the
 * factor of a scratch in turn (the solve's own arithmetic). Left NULL when a pivot is not positive, or without
 * the memory (the cold start then builds its own). */
static void full_factor(cgp_rig *r) {
    cgp_rig_scratch *s = NULL;
    if (cgp_rig_scratch_create(r, &s, NULL) != CGP_OK) return;
    size_t k = 0;
    s->nf = 0;
    while (k < r->K && factor_add(r, s, k, 0.0) == 0) ++k;
    if (k == r->K) {
        r->Lfull = s->L;
        s->L = NULL;
    }
    cgp_rig_scratch_destroy(s);
}

CGP_COLD
cgp_status cgp_rig_create(size_t K, size_t M, const double *deltas, const double *neutral, const double *lower,
                          const double *upper, const cgp_rig_opts *opts, cgp_rig **out, cgp_error *err) {
    CGP_CHECK_NOT_NULL(err, out, "out");
    *out = NULL;
    CGP_CHECK_NOT_NULL(err, deltas, "deltas");
    CGP_CHECK_NOT_NULL(err, neutral, "neutral");
    cgp_rig_opts o = cgp_rig_opts_default();
    if (opts) {
        CGP_TRY(cgp_check_guard(opts->guard, "opts", err));
        o = *opts;
    }
    if (o.threads < 0) return cgp_fail(err, CGP_ERR_INVALID_ARG, "opts.threads = %d must be >= 0", o.threads);
    if (K == 0 || M == 0)
        return cgp_fail(err, CGP_ERR_INVALID_ARG, "a rig needs n_shapes >= 1 and n_markers >= 1 (got %zu, %zu)", K, M);
    if (K > 4096) return cgp_fail(err, CGP_ERR_INVALID_ARG, "n_shapes = %zu is above the limit of 4096", K);
    size_t n3, nd;
    CGP_TRY(cgp_check_mul(M, 3, &n3, "n_markers", err));
    CGP_TRY(cgp_check_mul(K, n3, &nd, "deltas", err));
    CGP_TRY(cgp_check_finite(deltas, nd, "deltas", err));
    CGP_TRY(cgp_check_finite(neutral, n3, "neutral", err));
    if (lower) CGP_TRY(cgp_check_finite(lower, K, "lower", err));
    if (upper) CGP_TRY(cgp_check_finite(upper, K, "upper", err));
    for (size_t k = 0; k < K; ++k) {
        double lo = lower ? lower[k] : 0.0, hi = upper ? upper[k] : 1.0;
        if (!(lo <= hi))
            return cgp_fail(err, CGP_ERR_INVALID_ARG, "shape %zu: lower bound %g is above the upper bound %g", k, lo, hi);
    }
    cgp_allocator a = cgp_allocator_or_default(o.allocator);
    cgp_rig *r = cgp_calloc_array(&a, 1, sizeof *r);
    if (!r) return cgp_fail(err, CGP_ERR_OUT_OF_MEMORY, "cgp_rig_create: out of memory");
    r->alloc = a;
    r->K = K;
    r->M = M;
    r->threads = o.threads;
    r->pf = o.parallel_for;
    r->D = cgp_alloc_array(&a, nd, sizeof(double));
    r->neutral = cgp_alloc_array(&a, n3, sizeof(double));
    r->G = cgp_alloc_array(&a, K * K, sizeof(double));
    r->lower = cgp_alloc_array(&a, K, sizeof(double));
    r->upper = cgp_alloc_array(&a, K, sizeof(double));
    if (!r->D || !r->neutral || !r->G || !r->lower || !r->upper) {
        cgp_rig_destroy(r);
        return cgp_fail(err, CGP_ERR_OUT_OF_MEMORY, "cgp_rig_create: out of memory");
    }
    memcpy(r->D, deltas, nd * sizeof(double));
    memcpy(r->neutral, neutral, n3 * sizeof(double));
    r->nonneg = 1;
    r->wscale = 1.0;
    for (size_t k = 0; k < K; ++k) {
        r->lower[k] = lower ? lower[k] : 0.0;
        r->upper[k] = upper ? upper[k] : 1.0;
        if (r->lower[k] < 0) r->nonneg = 0;
        r->wscale = fmax(r->wscale, fmax(fabs(r->lower[k]), fabs(r->upper[k])));
    }
    double tr = 0;
    for (size_t i = 0; i < K; ++i)
        for (size_t j = 0; j <= i; ++j) {
            const double *di = r->D + i * n3, *dj = r->D + j * n3;
            double v = 0;
            for (size_t p = 0; p < n3; ++p) v += di[p] * dj[p];
            r->G[i * K + j] = r->G[j * K + i] = v;
            if (i == j) tr += v;
        }
    r->scale = tr / (double)K;
    for (size_t i = 0; i < K * K; ++i)
        if (!isfinite(r->G[i])) {
            cgp_rig_destroy(r);
            return cgp_fail(err, CGP_ERR_INVALID_ARG, "deltas: too large (their products overflow double precision)");
        }
    if (!(r->scale > 0) || !isfinite(r->scale)) {
        cgp_rig_destroy(r);
        return cgp_fail(err, CGP_ERR_INVALID_ARG, "deltas: no shape moves any marker (the rig is all zero at the markers)");
    }
    cgp_status st = find_dependent(r, err);
    if (st != CGP_OK) {
        cgp_rig_destroy(r);
        return st;
    }
    r->rho = r->n_dep ? CGP_RIG_RIDGE : 0.0;
    /* Tikhonov on the dependent shapes only: the rest of the solution is untouched (exact), and the
     * regularised normal matrix is positive definite (every null vector of G has a dependent component) */
    for (size_t i = 0; i < r->n_dep; ++i) r->G[r->dep[i] * K + r->dep[i]] += r->rho * r->scale;
#if CGP_RIG_X86
    r->avx2 = (cgp_cpu_simd() & CGP_CPU_AVX2) != 0;
#endif
    full_factor(r);
    *out = r;
    cgp_ok(err);
    return CGP_OK;
}

size_t cgp_rig_n_shapes(const cgp_rig *r) { return r ? r->K : 0; }
size_t cgp_rig_n_markers(const cgp_rig *r) { return r ? r->M : 0; }
double cgp_rig_regularisation(const cgp_rig *r) { return r ? r->rho : 0.0; }
double cgp_rig_scale(const cgp_rig *r) { return r ? r->scale : 0.0; }


size_t cgp_rig_dependent(const cgp_rig *r, size_t *indices, size_t capacity) {
    if (!r) return 0;
    if (indices)
        for (size_t i = 0; i < r->n_dep && i < capacity; ++i) indices[i] = r->dep[i];
    return r->n_dep;
}

void cgp_rig_scratch_destroy(cgp_rig_scratch *s) {
    if (s == NULL) return;
    cgp_allocator a = s->alloc;
    cgp_free(&a, s->L);
    cgp_free(&a, s->c);
    cgp_free(&a, s->w);
    cgp_free(&a, s->z);
    cgp_free(&a, s->t);
    cgp_free(&a, s->u);
    cgp_free(&a, s->dinv);
    cgp_free(&a, s->v);
    cgp_free(&a, s->b);
    cgp_free(&a, s->state);
    cgp_free(&a, s->fidx);
    cgp_free(&a, s->in_factor);
    cgp_free(&a, s->viol);
    cgp_free(&a, s->released_mark);
    cgp_free(&a, s->bidx);
    cgp_free(&a, s);
}

cgp_status cgp_rig_scratch_create(const cgp_rig *r, cgp_rig_scratch **out, cgp_error *err) {
    CGP_CHECK_NOT_NULL(err, out, "out");
    *out = NULL;
    CGP_CHECK_NOT_NULL(err, r, "rig");
    cgp_allocator a = r->alloc;
    cgp_rig_scratch *s = cgp_calloc_array(&a, 1, sizeof *s);
    if (!s) return cgp_fail(err, CGP_ERR_OUT_OF_MEMORY, "cgp_rig_scratch_create: out of memory");
    s->alloc = a;
    s->rig = r;
    size_t K = r->K;
    s->L = cgp_alloc_array(&a, K * K, sizeof(double));
    s->c = cgp_alloc_array(&a, K, sizeof(double));
    s->w = cgp_alloc_array(&a, K, sizeof(double));
    s->z = cgp_alloc_array(&a, K, sizeof(double));
    s->t = cgp_alloc_array(&a, K, sizeof(double));
    s->u = cgp_alloc_array(&a, K, sizeof(double));
    s->dinv = cgp_alloc_array(&a, K, sizeof(double));
    s->v = cgp_alloc_array(&a, K, sizeof(double));
    s->b = cgp_alloc_array(&a, 3 * r->M, sizeof(double));
    s->state = cgp_alloc_array(&a, K, sizeof(int));
    s->fidx = cgp_alloc_array(&a, K, sizeof(size_t));
    s->in_factor = cgp_calloc_array(&a, K, 1);
    s->viol = cgp_calloc_array(&a, K, 1);
    s->released_mark = cgp_calloc_array(&a, K, 1);
    s->bidx = cgp_alloc_array(&a, K, sizeof(size_t));
    if (!s->L || !s->c || !s->w || !s->z || !s->t || !s->u || !s->v || !s->dinv || !s->b || !s->state || !s->fidx || !s->in_factor || !s->viol ||
        !s->released_mark || !s->bidx) {
        cgp_rig_scratch_destroy(s);
        return cgp_fail(err, CGP_ERR_OUT_OF_MEMORY, "cgp_rig_scratch_create: out of memory");
    }
    *out = s;
    cgp_ok(err);
    return CGP_OK;
}

cgp_status cgp_rig_markers(const cgp_rig *r, size_t frames, const double *W, double *out, cgp_error *err) {
    CGP_CHECK_NOT_NULL(err, r, "rig");
    CGP_CHECK_NOT_NULL(err, W, "weights");
    CGP_CHECK_NOT_NULL(err, out, "markers_out");
    size_t n;
    CGP_TRY(cgp_check_mul(frames, r->K, &n, "weights", err));
    CGP_TRY(cgp_check_finite_rows(W, frames, r->K, 1, 0, "weights", "shape", err));
    for (size_t f = 0; f < frames; ++f) cgp_rig_forward(r, W + f * r->K, out + f * 3 * r->M);
    /* finite weights far beyond the bounds (1e308) overflow a marker: NONFINITE, not Inf returned as CGP_OK */
    CGP_TRY(cgp_check_finite_rows(out, frames, r->M, 3, 0, "markers_out", "marker", err));
    cgp_ok(err);
    return CGP_OK;
}

void cgp_rig_forward(const cgp_rig *r, const double *w, double *m) {
    size_t n3 = 3 * r->M;
    memcpy(m, r->neutral, n3 * sizeof(double));
    for (size_t k = 0; k < r->K; ++k) {
        double wk = w[k];
        if (wk == 0.0) continue;
        const double *d = r->D + k * n3;
        for (size_t p = 0; p < n3; ++p) m[p] += wk * d[p];
    }
}

/* ---------------------------------------------------------------- the active-set solve */

/* x . y with four partial sums (instruction-level parallelism; the order is fixed, so results do not depend
 * on anything but the inputs). */
static inline double dot(const double *x, const double *y, size_t n) {
    double a0 = 0, a1 = 0, a2 = 0, a3 = 0;
    size_t i = 0;
    for (; i + 4 <= n; i += 4) {
        a0 += x[i] * y[i];
        a1 += x[i + 1] * y[i + 1];
        a2 += x[i + 2] * y[i + 2];
        a3 += x[i + 3] * y[i + 3];
    }
    for (; i < n; ++i) a0 += x[i] * y[i];
    return (a0 + a1) + (a2 + a3);
}

/* y += a x */
static inline void axpy(double *restrict y, double a, const double *restrict x, size_t n) {
    for (size_t i = 0; i < n; ++i) y[i] += a * x[i];
}

/* The two products with the shapes' deltas D (K x 3M) that every frame makes: c = D b (the right-hand side)
 * and |b - D^T w|^2 (the residual in the report). The AVX2 kernels do the portable ones' arithmetic in the
 * same order (a 4-lane accumulator is dot()'s four partial sums; multiply then add, no FMA), so the weights
 * do not depend on the CPU; they win by running four rows of D at once (dot() is bound by its add latency)
 * and by keeping a block of the residual in registers. */
#if CGP_RIG_X86
__attribute__((target("avx2"))) static double dot_finish_avx2(__m256d acc, const double *x, const double *y,
                                                              size_t i, size_t n) {
    double a[4];
    _mm256_storeu_pd(a, acc);
    for (; i < n; ++i) a[0] += x[i] * y[i];
    return (a[0] + a[1]) + (a[2] + a[3]);
}

__attribute__((target("avx2"))) static void products_avx2(const double *D, size_t K, size_t n, const double *b,
                                                          double *c) {
    size_t k = 0;
    for (; k + 4 <= K; k += 4) {
        const double *x0 = D + k * n, *x1 = x0 + n, *x2 = x1 + n, *x3 = x2 + n;
        __m256d a0 = _mm256_setzero_pd(), a1 = a0, a2 = a0, a3 = a0;
        size_t i = 0;
        for (; i + 4 <= n; i += 4) {
            __m256d y = _mm256_loadu_pd(b + i);
            a0 = _mm256_add_pd(a0, _mm256_mul_pd(_mm256_loadu_pd(x0 + i), y));
            a1 = _mm256_add_pd(a1, _mm256_mul_pd(_mm256_loadu_pd(x1 + i), y));
            a2 = _mm256_add_pd(a2, _mm256_mul_pd(_mm256_loadu_pd(x2 + i), y));
            a3 = _mm256_add_pd(a3, _mm256_mul_pd(_mm256_loadu_pd(x3 + i), y));
        }
        c[k] = dot_finish_avx2(a0, x0, b, i, n);
        c[k + 1] = dot_finish_avx2(a1, x1, b, i, n);
        c[k + 2] = dot_finish_avx2(a2, x2, b, i, n);
        c[k + 3] = dot_finish_avx2(a3, x3, b, i, n);
    }
    for (; k < K; ++k) c[k] = dot(D + k * n, b, n);
}

/* |b - sum_q w_q D_idx[q]|^2 with the products subtracted in the order of idx (see residual_ss): 32
 * coordinates at a time, eight independent subtraction chains */
__attribute__((target("avx2"))) static double residual_avx2(const double *D, size_t n, const double *b,
                                                            const size_t *idx, const double *w, size_t nz) {
    double ss = 0, acc[32];
    size_t p0 = 0;
    for (; p0 + 32 <= n; p0 += 32) {
        __m256d r[8];
        for (int j = 0; j < 8; ++j) r[j] = _mm256_loadu_pd(b + p0 + 4 * j);
        for (size_t q = 0; q < nz; ++q) {
            __m256d wk = _mm256_set1_pd(w[idx[q]]);
            const double *d = D + idx[q] * n + p0;
            for (int j = 0; j < 8; ++j) r[j] = _mm256_sub_pd(r[j], _mm256_mul_pd(wk, _mm256_loadu_pd(d + 4 * j)));
        }
        for (int j = 0; j < 8; ++j) _mm256_storeu_pd(acc + 4 * j, r[j]);
        for (size_t i = 0; i < 32; ++i) ss += acc[i] * acc[i];
    }
    for (; p0 < n; ++p0) {
        double v = b[p0];
        for (size_t q = 0; q < nz; ++q) v -= w[idx[q]] * D[idx[q] * n + p0];
        ss += v * v;
    }
    return ss;
}

/* y += sum_q a_q G_idx[q] over rows of G (length K), the terms added in the order of q: see gram_rows */
__attribute__((target("avx2"))) static void gram_rows_avx2(double *y, const double *G, size_t K, const size_t *idx,
                                                           const double *a, size_t nz) {
    size_t k0 = 0;
    for (; k0 + 16 <= K; k0 += 16) {
        __m256d r[4];
        for (int j = 0; j < 4; ++j) r[j] = _mm256_loadu_pd(y + k0 + 4 * j);
        for (size_t q = 0; q < nz; ++q) {
            __m256d aq = _mm256_set1_pd(a[q]);
            const double *g = G + idx[q] * K + k0;
            for (int j = 0; j < 4; ++j) r[j] = _mm256_add_pd(r[j], _mm256_mul_pd(aq, _mm256_loadu_pd(g + 4 * j)));
        }
        for (int j = 0; j < 4; ++j) _mm256_storeu_pd(y + k0 + 4 * j, r[j]);
    }
    for (; k0 < K; ++k0) {
        double v = y[k0];
        for (size_t q = 0; q < nz; ++q) v += a[q] * G[idx[q] * K + k0];
        y[k0] = v;
    }
}
#endif

/* y += sum_q a_q G_idx[q] (G symmetric: the columns of the shapes in idx), the terms added in the order of q, so
 * each entry equals a gathered row-times-vector sum; one pass over y per block of entries, not per term. */
static void gram_rows(const cgp_rig *r, double *y, const size_t *idx, const double *a, size_t nz) {
    size_t K = r->K;
#if CGP_RIG_X86
    if (r->avx2) {
        gram_rows_avx2(y, r->G, K, idx, a, nz);
        return;
    }
#endif
    for (size_t q = 0; q < nz; ++q) axpy(y, a[q], r->G + idx[q] * K, K);
}

static void rig_products(const cgp_rig *r, const double *b, double *c) {
    size_t n3 = 3 * r->M;
#if CGP_RIG_X86
    if (r->avx2) {
        products_avx2(r->D, r->K, n3, b, c);
        return;
    }
#endif
    for (size_t k = 0; k < r->K; ++k) c[k] = dot(r->D + k * n3, b, n3);
}

/* Triangular solves with the row-major factor L (leading dimension K, rows 0..n), in place on x. They are
 * the per-round cost (the solve, and factor_add's new row), bound by latency when written row by row: one
 * row's dot() waits on its adds, and the backward axpys pass x through memory once per row. So four rows go at
 * once (the backward solve with each entry's arithmetic and order those of the row-by-row form; the AVX2
 * kernels do the portable code's arithmetic in its order, no FMA, so results do not depend on the CPU). */
#if defined(__GNUC__) || defined(__clang__)
#  define CGP_RIG_INLINE static inline __attribute__((always_inline)) /* into the AVX2 clones */
#else
#  define CGP_RIG_INLINE static inline
#endif

/* The 4 x 4 corner of a block of rows i..i+3 of the forward solve, after the block's dots over [0, i) (lane
 * l of a[q]: row q's partial sum l): each row subtracts its dot, then its products with the block's earlier
 * x one at a time, so the chain from one x to the next is one multiply, one subtraction and the multiply by
 * 1 / L_ii (dot()'s tail and reduction, and a division, would all be on that chain). */
CGP_RIG_INLINE void forward_corner(const double *const rw[4], const double a[4][4], size_t i, double *x,
                                   const double *dinv) {
    for (int q = 0; q < 4; ++q) {
        double y = x[i + q] - ((a[q][0] + a[q][1]) + (a[q][2] + a[q][3]));
        for (size_t j = i; j < i + (size_t)q; ++j) y -= rw[q][j] * x[j];
        x[i + q] = y * dinv[i + q];
    }
}

/* L x = b: x_i = (x_i - L_i,<i x_<i) / L_ii. Rows i..i+3 from a multiple of 4 take their dots over [0, i)
 * together (four independent chains of dot()'s four partial sums), then their corner. */
CGP_RIG_INLINE void forward_body(const double *L, size_t K, size_t n, double *x, const double *dinv) {
    size_t i = 0;
    for (; i + 4 <= n; i += 4) {
        const double *rw[4] = {L + i * K, L + (i + 1) * K, L + (i + 2) * K, L + (i + 3) * K};
        double a[4][4] = {{0}};
        for (size_t j = 0; j < i; j += 4)
            for (int q = 0; q < 4; ++q)
                for (int l = 0; l < 4; ++l) a[q][l] += rw[q][j + l] * x[j + l];
        forward_corner(rw, (const double(*)[4])a, i, x, dinv);
    }
    for (; i < n; ++i) x[i] = (x[i] - dot(L + i * K, x, i)) * dinv[i];
}

/* L^T x = y by rows of L: x_i = x_i / L_ii, then x_p -= L_ip x_i for p < i. Four rows at a time: their 4 x 4
 * corner first, then one pass over x_p subtracting the four products in row order. */
CGP_RIG_INLINE void backward_body(const double *L, size_t K, size_t n, double *x, const double *dinv) {
    size_t i = n;
    for (; i >= 4; i -= 4) {
        const double *r0 = L + (i - 1) * K, *r1 = L + (i - 2) * K, *r2 = L + (i - 3) * K, *r3 = L + (i - 4) * K;
        double x0 = x[i - 1] * dinv[i - 1];
        double x1 = (x[i - 2] - r0[i - 2] * x0) * dinv[i - 2];
        double x2 = ((x[i - 3] - r0[i - 3] * x0) - r1[i - 3] * x1) * dinv[i - 3];
        double x3 = (((x[i - 4] - r0[i - 4] * x0) - r1[i - 4] * x1) - r2[i - 4] * x2) * dinv[i - 4];
        x[i - 1] = x0;
        x[i - 2] = x1;
        x[i - 3] = x2;
        x[i - 4] = x3;
        for (size_t p = 0; p + 4 < i; ++p) x[p] = (((x[p] - r0[p] * x0) - r1[p] * x1) - r2[p] * x2) - r3[p] * x3;
    }
    for (; i-- > 0;) {
        const double *ri = L + i * K;
        double xi = x[i] * dinv[i];
        x[i] = xi;
        for (size_t p = 0; p < i; ++p) x[p] -= ri[p] * xi;
    }
}

/* dinv = 1 / diag(L) for rows 0..n: the divisions are independent of each other here, off the solves' chains
 * of dependent operations, which then multiply */
static void reciprocal_diagonal(const double *L, size_t K, size_t n, double *dinv) {
    for (size_t i = 0; i < n; ++i) dinv[i] = 1.0 / L[i * K + i];
}

static void forward_generic(const double *L, size_t K, size_t n, double *x, const double *dinv) {
    forward_body(L, K, n, x, dinv);
}
static void backward_generic(const double *L, size_t K, size_t n, double *x, const double *dinv) {
    backward_body(L, K, n, x, dinv);
}
#if CGP_RIG_X86
/* forward_body on 4-lane accumulators (lane l = dot()'s partial sum l), written out: the compiler does not
 * map the 4 x 4 accumulator array of the portable code onto registers */
__attribute__((target("avx2"))) static void forward_avx2(const double *L, size_t K, size_t n, double *x,
                                                         const double *dinv) {
    size_t i = 0;
    for (; i + 4 <= n; i += 4) {
        const double *rw[4] = {L + i * K, L + (i + 1) * K, L + (i + 2) * K, L + (i + 3) * K};
        __m256d a0 = _mm256_setzero_pd(), a1 = a0, a2 = a0, a3 = a0;
        for (size_t j = 0; j < i; j += 4) {
            __m256d xv = _mm256_loadu_pd(x + j);
            a0 = _mm256_add_pd(a0, _mm256_mul_pd(_mm256_loadu_pd(rw[0] + j), xv));
            a1 = _mm256_add_pd(a1, _mm256_mul_pd(_mm256_loadu_pd(rw[1] + j), xv));
            a2 = _mm256_add_pd(a2, _mm256_mul_pd(_mm256_loadu_pd(rw[2] + j), xv));
            a3 = _mm256_add_pd(a3, _mm256_mul_pd(_mm256_loadu_pd(rw[3] + j), xv));
        }
        double a[4][4];
        _mm256_storeu_pd(a[0], a0);
        _mm256_storeu_pd(a[1], a1);
        _mm256_storeu_pd(a[2], a2);
        _mm256_storeu_pd(a[3], a3);
        forward_corner(rw, (const double(*)[4])a, i, x, dinv);
    }
    for (; i < n; ++i) x[i] = (x[i] - dot(L + i * K, x, i)) * dinv[i];
}
__attribute__((target("avx2"))) static void backward_avx2(const double *L, size_t K, size_t n, double *x,
                                                          const double *dinv) {
    backward_body(L, K, n, x, dinv);
}
#endif

static void forward_subst(const cgp_rig *r, const double *L, size_t n, double *x, const double *dinv) {
#if CGP_RIG_X86
    if (r->avx2) {
        forward_avx2(L, r->K, n, x, dinv);
        return;
    }
#endif
    forward_generic(L, r->K, n, x, dinv);
}

static void backward_subst(const cgp_rig *r, const double *L, size_t n, double *x, const double *dinv) {
#if CGP_RIG_X86
    if (r->avx2) {
        backward_avx2(L, r->K, n, x, dinv);
        return;
    }
#endif
    backward_generic(L, r->K, n, x, dinv);
}

/* The Cholesky factor L L^T = H_FF of the free block, kept up to date as shapes enter and leave the free set
 * (O(nf^2) per change instead of a new O(nf^3) factorisation per round), and kept from one frame to the next
 * in the scratch: a warm start from the previous frame's weights starts from that frame's free set, so a
 * frame usually costs a few updates. s->fidx[0..nf) lists the free shapes in factor order; L is row-major
 * with leading dimension K. */

/* Appends shape k: row nf of L from L y = H_F,k, l = sqrt(H_kk - |y|^2). -1 when that is not positive. */
static int factor_add(const cgp_rig *r, cgp_rig_scratch *s, size_t k, double diag) {
    size_t K = r->K, nf = s->nf;
    const double *Gk = r->G + k * K;
    double *row = s->L + nf * K, d = Gk[k] + diag;
    for (size_t j = 0; j < nf; ++j) row[j] = Gk[s->fidx[j]];
    reciprocal_diagonal(s->L, K, nf, s->dinv);
    forward_subst(r, s->L, nf, row, s->dinv); /* L row = H_F,k */
    d -= dot(row, row, nf);
    /* relative pivot floor: below it the shape is (numerically) in the span of the free ones */
    if (!(d > 1e-14 * (Gk[k] + diag))) return -1;
    row[nf] = sqrt(d);
    s->fidx[nf] = k;
    s->in_factor[k] = 1;
    s->nf = nf + 1;
    return 0;
}

/* Removes the shape at factor position q: drop its row, then restore the trailing block by the rank-one
 * update L' L'^T = L_TT L_TT^T + v v^T with v its old column below the diagonal (Givens rotations). Each
 * rotated entry is written straight to its place in the shrunk factor (one row up, one column left), so the
 * trailing block is not copied a second time; every column is read only by its own rotation, and its targets
 * were read by the rotation before, so nothing is overwritten before it is used. */
static void factor_remove(const cgp_rig *r, cgp_rig_scratch *s, size_t q) {
    size_t K = r->K, nf = s->nf;
    double *L = s->L, *v = s->z; /* z is free here */
    s->in_factor[s->fidx[q]] = 0;
    size_t m = nf - 1 - q;
    for (size_t i = 0; i < m; ++i) v[i] = L[(q + 1 + i) * K + q];
    /* the columns before q of rows q+1.. move up one row unchanged */
    for (size_t i = 0; i < m; ++i) memcpy(L + (q + i) * K, L + (q + 1 + i) * K, q * sizeof(double));
    for (size_t i = 0; i < m; ++i) {
        size_t ri = q + 1 + i; /* trailing row/column i sits at row ri, column ri of L; it moves to ri - 1 */
        double lii = L[ri * K + ri];
        /* sqrt, not hypot: l^2 + v^2 is at most the shape's diagonal of G, finite by construction; and one
         * division per rotation, not one per entry (the divisions bound the downdate's time) */
        double h = sqrt(lii * lii + v[i] * v[i]), c = h / lii, ic = lii / h, sn = v[i] / lii;
        L[(ri - 1) * K + ri - 1] = h;
        for (size_t j = i + 1; j < m; ++j) {
            double lji = (L[(q + 1 + j) * K + ri] + sn * v[j]) * ic;
            L[(q + j) * K + ri - 1] = lji;
            v[j] = c * v[j] - sn * lji;
        }
    }
    for (size_t i = q; i + 1 < nf; ++i) s->fidx[i] = s->fidx[i + 1];
    s->nf = nf - 1;
}

static void factor_solve(const cgp_rig_scratch *s, double *x) {
    reciprocal_diagonal(s->L, s->rig->K, s->nf, s->dinv);
    forward_subst(s->rig, s->L, s->nf, x, s->dinv);
    backward_subst(s->rig, s->L, s->nf, x, s->dinv);
}

/* Brings the factor to the free set of s->state: from scratch (cold start, or a factor made for another
 * diagonal), else by removing the shapes that left and adding those that joined. */
static int factor_sync(const cgp_rig *r, cgp_rig_scratch *s, double diag, int reuse) {
    size_t K = r->K;
    if (!reuse || !s->valid || s->fdiag != diag) {
        s->nf = 0;
        for (size_t k = 0; k < K; ++k) s->in_factor[k] = 0;
    } else {
        for (size_t q = s->nf; q-- > 0;)
            if (s->state[s->fidx[q]] != FREE) factor_remove(r, s, q);
    }
    s->valid = 0;
    for (size_t k = 0; k < K; ++k)
        if (s->state[k] == FREE && !s->in_factor[k] && factor_add(r, s, k, diag) != 0) return -1;
    s->fdiag = diag;
    s->valid = 1;
    return 0;
}

/* Takes the shapes that became bound out of the factor (nf: its size before): by downdates, or by a new
 * factorisation when many left (cheaper than the downdates then). */
static int factor_drop_bound(const cgp_rig *r, cgp_rig_scratch *s, size_t nf, double diag) {
    size_t n_out = 0;
    for (size_t a = 0; a < nf; ++a) n_out += s->state[s->fidx[a]] != FREE;
    if (4 * n_out > nf) return factor_sync(r, s, diag, 0);
    for (size_t q = nf; q-- > 0;)
        if (s->state[s->fidx[q]] != FREE) factor_remove(r, s, q);
    return 0;
}

void cgp_rig_scratch_forget(cgp_rig_scratch *s) { s->valid = 0; }

static double residual_ss(const cgp_rig *r, cgp_rig_scratch *s);

void cgp_rig_clip_report(const cgp_rig *r, cgp_rig_scratch *s, double *w, const double *markers,
                         cgp_rig_report *rep) {
    const size_t K = r->K;
    for (size_t k = 0; k < K; ++k) w[k] = w[k] < r->lower[k] ? r->lower[k] : (w[k] > r->upper[k] ? r->upper[k] : w[k]);
    if (!rep) return;
    memset(rep, 0, sizeof *rep);
    for (size_t k = 0; k < K; ++k) {
        if (w[k] <= r->lower[k]) ++rep->n_lower;
        else if (w[k] >= r->upper[k]) ++rep->n_upper;
        else ++rep->n_free;
    }
    if (markers) { /* else the scratch's own: the solve just made */
        for (size_t p = 0; p < 3 * r->M; ++p) s->b[p] = markers[p] - r->neutral[p];
        memcpy(s->w, w, K * sizeof(double));
    }
    rep->residual = sqrt(residual_ss(r, s) / (double)r->M);
}

static cgp_status singular(cgp_rig_scratch *s, cgp_error *err) {
    s->valid = 0;
    return cgp_fail(err, CGP_ERR_NOT_POSDEF, "cgp_rig_solve: the free block of the normal equations is singular");
}

/* |b - D^T w|^2, the residual computed directly (no cancellation), in blocks of RES_BLOCK coordinates held in
 * registers while the shapes with a non-zero weight are subtracted in shape order (the same arithmetic per
 * coordinate as one pass over b per shape, without its load-store chain through memory). */
enum { RES_BLOCK = 8 };
static double residual_ss(const cgp_rig *r, cgp_rig_scratch *s) {
    size_t K = r->K, n3 = 3 * r->M, nz = 0, p0 = 0;
    for (size_t k = 0; k < K; ++k) {
        s->bidx[nz] = k;
        nz += s->w[k] != 0.0;
    }
#if CGP_RIG_X86
    if (r->avx2) return residual_avx2(r->D, n3, s->b, s->bidx, s->w, nz);
#endif
    double ss = 0;
    for (; p0 + RES_BLOCK <= n3; p0 += RES_BLOCK) {
        double acc[RES_BLOCK];
        for (size_t i = 0; i < RES_BLOCK; ++i) acc[i] = s->b[p0 + i];
        for (size_t q = 0; q < nz; ++q) {
            double wk = s->w[s->bidx[q]];
            const double *d = r->D + s->bidx[q] * n3 + p0;
            for (size_t i = 0; i < RES_BLOCK; ++i) acc[i] -= wk * d[i];
        }
        for (size_t i = 0; i < RES_BLOCK; ++i) ss += acc[i] * acc[i];
    }
    for (; p0 < n3; ++p0) { /* the last n3 mod RES_BLOCK coordinates */
        double v = s->b[p0];
        for (size_t q = 0; q < nz; ++q) v -= s->w[s->bidx[q]] * r->D[s->bidx[q] * n3 + p0];
        ss += v * v;
    }
    return ss;
}

/* g = H x - c = (diag x - c) + G x, the terms of G x over the shapes with a non-zero x added in shape order (axpys
 * over contiguous rows of G, for every shape at once); coef (K) holds those x meanwhile, s->bidx their shapes. */
static void gradient_at(const cgp_rig *r, cgp_rig_scratch *s, const double *x, double diag, double *g, double *coef) {
    size_t nz = 0;
    for (size_t k = 0; k < r->K; ++k) {
        g[k] = diag * x[k] - s->c[k];
        s->bidx[nz] = k;
        coef[nz] = x[k];
        nz += x[k] != 0.0;
    }
    gram_rows(r, g, s->bidx, coef, nz);
}

/* Whether projecting z (the free block's minimiser) onto the bounds lowers the objective at least as much as
 * the step of length alpha toward it. With d = z - w on the free block and e = clip(z) - z, and z the free
 * block's minimiser: f(w + alpha d) - f(w) = (alpha^2 / 2 - alpha) d'Hd and f(z + e) - f(w) = (e'He - d'Hd) / 2,
 * so the projection is no worse when e'He <= (1 - alpha)^2 d'Hd (e has few entries). */
static int projection_descends(const cgp_rig *r, cgp_rig_scratch *s, double alpha, double diag) {
    size_t K = r->K, nf = s->nf, ne = 0;
    const double *lo = r->lower, *hi = r->upper;
    /* d'Hd = -d' g_F, g = H w - c the gradient at w (H_FF z = c_F - H_FB w_B, so H_FF d = -g_F) */
    gradient_at(r, s, s->w, diag, s->v, s->u);
    double dHd = 0;
    for (size_t a = 0; a < nf; ++a) dHd -= (s->z[a] - s->w[s->fidx[a]]) * s->v[s->fidx[a]];
    for (size_t a = 0; a < nf; ++a) {
        size_t k = s->fidx[a];
        double z = s->z[a], p = z < lo[k] ? lo[k] : (z > hi[k] ? hi[k] : z);
        if (p != z) {
            s->bidx[ne] = k;
            s->u[ne++] = p - z;
        }
    }
    double eHe = 0;
    for (size_t p = 0; p < ne; ++p) {
        const double *Gp = r->G + s->bidx[p] * K;
        double v = diag * s->u[p];
        for (size_t q = 0; q < ne; ++q) v += Gp[s->bidx[q]] * s->u[q];
        eHe += s->u[p] * v;
    }
    return eHe <= (1.0 - alpha) * (1.0 - alpha) * dHd;
}

/* Step 1 of a round: z (s->z[0..nf), in factor order) = the free block's minimiser with the bound shapes held,
 * H_FF z = c_F - H_FB w_B (only the bound shapes held at a non-zero value contribute); s->t = c - H_:B w_B.
 * -1 when z is not finite (a singular block). */
#if defined(__GNUC__) || defined(__clang__)
__attribute__((noinline)) /* one copy for both methods (the engine runtime's size) */
#endif
static int free_block_minimiser(const cgp_rig *r, cgp_rig_scratch *s) {
    size_t K = r->K, nf = s->nf, nbz = 0;
    for (size_t j = 0; j < K; ++j) { /* branch-free: which shapes pass is unpredictable */
        s->bidx[nbz] = j;
        nbz += s->state[j] != FREE && s->w[j] != 0.0;
    }
    /* t = c - G_:B w_B for every shape, as axpys over contiguous rows of G (symmetric), in the order of B: each
     * entry sums in the same order as a gathered row-times-vector, but the loop vectorises */
    memcpy(s->t, s->c, K * sizeof(double));
    for (size_t q = 0; q < nbz; ++q) s->z[q] = -s->w[s->bidx[q]]; /* z: the coefficients, until overwritten */
    gram_rows(r, s->t, s->bidx, s->z, nbz);
    for (size_t a = 0; a < nf; ++a) s->z[a] = s->t[s->fidx[a]];
    factor_solve(s, s->z);
    for (size_t a = 0; a < nf; ++a)
        if (!isfinite(s->z[a])) return -1;
    return 0;
}

/* The primal-dual phase's limits: rounds, shapes changed in one round (more: it is far from the answer, and
 * each change costs a factor update), rounds that change no fewer shapes than the round before. On the
 * benchmark's real take it converged on every frame within 5 rounds; on an ill-conditioned rig it mostly cycles
 * (which RIG_PDAS_MIN_PIVOT keeps it off), and these limits keep what a cycling frame costs small. */
enum { PDAS_ROUNDS = 6, PDAS_NO_PROGRESS = 1 };
#define PDAS_MAX_CHANGES(K) ((K) / 4 + 1)

/* The primal-dual active-set phase (Hintermueller, Ito and Kunisch 2002: a semismooth Newton method on the KKT
 * conditions). Each round solves the free block, then at once fixes every free shape whose minimiser left its
 * bounds at that bound and frees every bound shape whose multiplier (-g at a lower bound, g at an upper, g the
 * gradient there) is negative. The primal method changes one bound per blocked step: a frame whose active set
 * moved by several shapes took it up to 13 rounds, this phase two or three. It is neither monotone nor sure to
 * converge (it cycles on ill-conditioned rigs), so it gives up at the limits above and the primal method then
 * solves from the frame's start. Returns 1 at a KKT point (no change: the minimiser inside the bounds, every
 * multiplier >= -tol; s->w is the answer), 0 when it gave up, -1 when a factor is singular. */
static int pdas_phase(const cgp_rig *r, cgp_rig_scratch *s, double diag, double tol, int *it, int max_it) {
    const size_t K = r->K;
    const double *lo = r->lower, *hi = r->upper;
    double *x = s->u; /* the minimiser on the free shapes, the held values elsewhere (maybe out of bounds) */
    size_t last_changes = K + 1;
    int no_progress = 0;
    for (int round = 0; round < PDAS_ROUNDS && *it < max_it; ++round) {
        ++*it;
        if (free_block_minimiser(r, s) != 0) return -1;
        const size_t nf = s->nf;
        memcpy(x, s->w, K * sizeof(double));
        for (size_t a = 0; a < nf; ++a) x[s->fidx[a]] = s->z[a];
        size_t changes = 0;
        for (size_t k = 0; k < K; ++k) { /* the multipliers, before any state below changes */
            if (s->state[k] == FREE || lo[k] == hi[k]) continue;
            double g = (diag * x[k] - s->c[k]) + dot(r->G + k * K, x, K); /* the bound shapes' rows only */
            if ((s->state[k] == AT_LOWER ? -g : g) > tol) {
                s->state[k] = FREE;
                s->viol[k] = 1; /* enters the factor once the shapes leaving it are out */
                ++changes;
            }
        }
        for (size_t a = 0; a < nf; ++a) {
            size_t k = s->fidx[a];
            double zk = s->z[a];
            if (zk < lo[k] || zk > hi[k]) {
                s->state[k] = zk < lo[k] ? AT_LOWER : AT_UPPER;
                zk = zk < lo[k] ? lo[k] : hi[k];
                ++changes;
            }
            s->w[k] = zk;
        }
        if (changes == 0) return 1;
        if (changes > PDAS_MAX_CHANGES(K) || (changes >= last_changes && ++no_progress > PDAS_NO_PROGRESS)) return 0;
        last_changes = changes;
        if (factor_drop_bound(r, s, nf, diag) != 0) return -1;
        for (size_t k = 0; k < K; ++k) {
            if (!s->viol[k]) continue;
            s->viol[k] = 0;
            if (!s->in_factor[k] && factor_add(r, s, k, diag) != 0) return -1;
        }
    }
    return 0;
}

/* Whether a solve starts cold with every shape free (at its bound nearest 0) and the precomputed factor: the
 * first round then steps toward the unconstrained minimiser, so every shape it would push out of its bounds is
 * fixed at once. */
static int all_free_start(const cgp_rig *r, const double *warm, double diag) {
    if (warm || !r->Lfull || diag != 0.0) return 0;
    for (size_t k = 0; k < r->K; ++k)
        if (r->lower[k] == r->upper[k]) return 0;
    return 1;
}

/* The start's weights and states: warm clipped into the bounds (NULL: each at its bound nearest 0), every shape
 * free with all_free. */
static void start_weights(const cgp_rig *r, cgp_rig_scratch *s, const double *warm, int all_free) {
    const double *lo = r->lower, *hi = r->upper;
    for (size_t k = 0; k < r->K; ++k) {
        double v = warm ? warm[k] : 0.0;
        if (lo[k] == hi[k] || v <= lo[k]) {
            s->state[k] = AT_LOWER;
            s->w[k] = lo[k];
        } else if (v >= hi[k]) {
            s->state[k] = AT_UPPER;
            s->w[k] = hi[k];
        } else {
            s->state[k] = FREE;
            s->w[k] = v;
        }
        if (all_free) s->state[k] = FREE;
    }
    memset(s->viol, 0, r->K);
    memset(s->released_mark, 0, r->K);
}

/* The start of a solve: its weights and the factor of their free block. -1 when a pivot is not positive. */
static int solve_start(const cgp_rig *r, cgp_rig_scratch *s, const double *warm, double diag, int all_free) {
    const size_t K = r->K;
    start_weights(r, s, warm, all_free);
    if (!all_free) return factor_sync(r, s, diag, warm != NULL);
    for (size_t k = 0; k < K; ++k) {
        s->fidx[k] = k;
        s->in_factor[k] = 1;
    }
    memcpy(s->L, r->Lfull, K * K * sizeof(double));
    s->nf = K;
    s->fdiag = diag;
    s->valid = 1;
    return 0;
}

cgp_status cgp_rig_solve_core(const cgp_rig *r, cgp_rig_scratch *s, const double *markers, const double *warm,
                              const double *target, const cgp_rig_solve_opts *o, double *w_out,
                              cgp_rig_report *rep, cgp_error *err) {
    size_t K = r->K, n3 = 3 * r->M;
    const double *lo = r->lower, *hi = r->upper, *G = r->G;
    double mu = target ? o->smooth * r->scale : 0.0;
    double diag = mu; /* the dependent shapes' ridge is in G */
    double l1 = o->sparsity * r->scale;
    for (size_t p = 0; p < n3; ++p) s->b[p] = markers[p] - r->neutral[p];
    /* c = D (m - n) + mu t - lambda s 1: the objective is 1/2 w^T H w - c^T w with H = G + mu I */
    double cmax = 0;
    rig_products(r, s->b, s->c);
    for (size_t k = 0; k < K; ++k) {
        double v = s->c[k];
        if (target) v += mu * target[k];
        v -= l1;
        s->c[k] = v;
        cmax = fmax(cmax, fabs(v));
    }
    if (!isfinite(cmax))
        return cgp_fail(err, CGP_ERR_NONFINITE, "cgp_rig_solve: the normal equations overflow (markers too far "
                                                "from the rig for double precision)");
    /* KKT tolerance: relative to the gradient's own scale (|H| |w| + |c|) */
    double tol = 1e-11 * ((r->scale + diag) * r->wscale * (double)K + cmax);
    const int all_free = all_free_start(r, warm, diag);
    int max_it = o->max_iterations > 0 ? o->max_iterations : (int)(20 * K + 100);
    int it = 0, single_release = 0, done = 0;
    /* the primal-dual phase from a warm start's free set (a cold start's first primal round already fixes every
     * shape the unconstrained minimiser pushes out of its bounds, and it was no faster there); when it gives up,
     * the primal method from the start */
    for (int pdas = r->pdas && !all_free; !done; pdas = 0) {
        if (solve_start(r, s, warm, diag, all_free) != 0) return singular(s, err);
        if (!pdas) break;
        done = pdas_phase(r, s, diag, tol, &it, max_it);
        if (done < 0) return singular(s, err);
    }
    const int first = it + 1; /* the primal method's first round */
    size_t released = K; /* the shape freed by the last round's KKT step (K: none, K + 1: several) */
    while (!done && it < max_it) {
        ++it;
        size_t nf = s->nf;
        /* Step 1: the free block's minimiser z with the bound shapes held. */
        if (free_block_minimiser(r, s) != 0) return singular(s, err);
        /* Step 2: the longest feasible step from w toward z; a bound met on the way fixes that shape. */
        double alpha = 1.0;
        size_t block = K;
        for (size_t a = 0; a < nf; ++a) {
            size_t k = s->fidx[a];
            double wk = s->w[k], zk = s->z[a], t = 1.0;
            if (zk < lo[k]) t = (wk - lo[k]) / (wk - zk);
            else if (zk > hi[k]) t = (hi[k] - wk) / (zk - wk);
            else continue;
            if (!(t < 1.0)) t = 1.0; /* rounding (z barely outside): still a blocked step, landing on the bound */
            if (block == K || t < alpha) {
                alpha = t;
                block = k;
            }
        }
        if (block < K && it == first && warm && projection_descends(r, s, alpha, diag)) {
            /* First round only: project z onto the bounds instead of stepping toward it. A step stops at the
             * first bound met and fixes one shape a round, and a warm start's z (the previous frame's free
             * set on this frame's markers) often crosses several; the projection fixes them all at once. It
             * is taken when its objective is no higher than the step's, so the method stays monotone; a shape
             * fixed wrongly is released by the KKT step. */
            for (size_t a = 0; a < nf; ++a) {
                size_t k = s->fidx[a];
                double zk = s->z[a];
                if (zk <= lo[k]) {
                    s->state[k] = AT_LOWER;
                    zk = lo[k];
                } else if (zk >= hi[k]) {
                    s->state[k] = AT_UPPER;
                    zk = hi[k];
                }
                s->w[k] = zk;
            }
            if (factor_drop_bound(r, s, nf, diag) != 0) return singular(s, err);
            continue;
        }
        if (block < K && alpha == 0.0 && released == K + 1 && s->released_mark[block]) {
            /* several were released and some cannot move inward: the zero-length step below fixes those
             * again and keeps the others free; the next KKT round frees only the most violating shape (for
             * which inward motion is guaranteed), so the rounds cannot cycle */
            single_release = 1;
        }
        if (block < K && alpha == 0.0 && block == released) {
            /* the freed shape cannot move inward: its multiplier's sign was rounding noise; keep it bound */
            s->state[block] = s->w[block] <= lo[block] ? AT_LOWER : AT_UPPER;
            for (size_t q = s->nf; q-- > 0;)
                if (s->fidx[q] == block) factor_remove(r, s, q);
            done = 1;
            break;
        }
        if (released == K + 1)
            for (size_t k = 0; k < K; ++k) s->released_mark[k] = 0;
        released = K;
        if (block < K) {
            for (size_t a = 0; a < nf; ++a) {
                size_t k = s->fidx[a];
                double v = s->w[k] + alpha * (s->z[a] - s->w[k]);
                if (k == block) v = s->z[a] < lo[k] ? lo[k] : hi[k];
                /* a shape reaching a bound it moves toward is fixed there; one at a bound moving inward stays */
                if (v <= lo[k] && s->z[a] < lo[k]) {
                    s->state[k] = AT_LOWER;
                    v = lo[k];
                } else if (v >= hi[k] && s->z[a] > hi[k]) {
                    s->state[k] = AT_UPPER;
                    v = hi[k];
                }
                v = v < lo[k] ? lo[k] : (v > hi[k] ? hi[k] : v);
                s->w[k] = v;
            }
            if (factor_drop_bound(r, s, nf, diag) != 0) return singular(s, err);
            continue;
        }
        for (size_t a = 0; a < nf; ++a) s->w[s->fidx[a]] = s->z[a];
        /* Step 3: KKT at the bound shapes (g = H w - c over the non-zero weights). Every violating shape is
         * released at once (fewer rounds than one at a time: the step toward the new block minimiser is still
         * a descent direction, and a released shape that would leave its bound is caught by step 2); after a
         * round that released several, a blocked step at alpha = 0 on a just-released shape falls back to
         * releasing only the most violating one, for which inward motion is guaranteed. */
        size_t worst = K, n_viol = 0;
        double worst_v = 0;
        gradient_at(r, s, s->w, diag, s->t, s->z);
        for (size_t k = 0; k < K; ++k) {
            if (s->state[k] == FREE || lo[k] == hi[k]) continue;
            const double *Gk = G + k * K;
            double g = s->t[k];
            double viol = s->state[k] == AT_LOWER ? -g : g;
            if (viol <= tol) continue;
            s->viol[k] = 1;
            ++n_viol;
            viol /= sqrt(Gk[k] + diag);
            if (viol > worst_v) {
                worst_v = viol;
                worst = k;
            }
        }
        if (worst == K) {
            done = 1;
            break;
        }
        int many = !single_release && n_viol > 1;
        for (size_t k = 0; k < K; ++k) {
            if (!s->viol[k]) continue;
            s->viol[k] = 0;
            if (many || k == worst) {
                s->state[k] = FREE;
                s->released_mark[k] = (unsigned char)many;
                if (factor_add(r, s, k, diag) != 0) return singular(s, err);
            }
        }
        released = many ? K + 1 : worst; /* K + 1: several */
        single_release = 0;
    }
    if (!done) {
        s->valid = 0;
        return cgp_fail(err, CGP_ERR_NO_CONVERGENCE, "cgp_rig_solve: no KKT point within %d active-set rounds", max_it);
    }
    memcpy(w_out, s->w, K * sizeof(double));
    if (rep) {
        cgp_rig_clip_report(r, s, s->w, NULL, rep); /* s->b and s->w are this solve's; the clip leaves w */
        rep->iterations = it;
    }
    return CGP_OK;
}

cgp_status cgp_rig_check_solve_opts(const cgp_rig *r, const cgp_rig_solve_opts *in, cgp_rig_solve_opts *o,
                                    cgp_error *err) {
    *o = cgp_rig_solve_opts_default();
    if (in) {
        CGP_TRY(cgp_check_guard(in->guard, "opts", err));
        *o = *in;
    }
    if (!(o->smooth >= 0) || !isfinite(o->smooth))
        return cgp_fail(err, CGP_ERR_INVALID_ARG, "opts.smooth = %g must be finite and >= 0", o->smooth);
    if (!(o->sparsity >= 0) || !isfinite(o->sparsity))
        return cgp_fail(err, CGP_ERR_INVALID_ARG, "opts.sparsity = %g must be finite and >= 0", o->sparsity);
    if (o->sparsity > 0 && !r->nonneg)
        return cgp_fail(err, CGP_ERR_INVALID_ARG, "opts.sparsity > 0 needs every lower bound >= 0 (the L1 term is "
                                                  "linear only on non-negative weights)");
    if (o->max_iterations < 0)
        return cgp_fail(err, CGP_ERR_INVALID_ARG, "opts.max_iterations = %d must be >= 0", o->max_iterations);
    return CGP_OK;
}

cgp_status cgp_rig_solve_frame(const cgp_rig *r, cgp_rig_scratch *s, const double *markers, const double *warm,
                               const double *target, const cgp_rig_solve_opts *opts, double *w_out,
                               cgp_rig_report *rep, cgp_error *err) {
    CGP_CHECK_NOT_NULL(err, r, "rig");
    CGP_CHECK_NOT_NULL(err, s, "scratch");
    CGP_CHECK_NOT_NULL(err, markers, "markers");
    CGP_CHECK_NOT_NULL(err, w_out, "weights_out");
    if (s->rig != r) return cgp_fail(err, CGP_ERR_INVALID_ARG, "scratch was made for another rig");
    cgp_rig_solve_opts o;
    CGP_TRY(cgp_rig_check_solve_opts(r, opts, &o, err));
    CGP_TRY(cgp_check_finite(markers, 3 * r->M, "markers", err));
    if (warm) CGP_TRY(cgp_check_finite(warm, r->K, "warm", err));
    if (target) CGP_TRY(cgp_check_finite(target, r->K, "target", err));
    CGP_TRY(cgp_rig_solve_core(r, s, markers, warm, target, &o, w_out, rep, err));
    cgp_ok(err);
    return CGP_OK;
}

/* Pass 1 over chunks of CGP_RIG_CHUNK frames, or (targets != NULL) pass 2 where frame f is pulled toward the
 * mean of its neighbours in `targets` and warm-started from its own entry there. */
typedef struct pass_ctx {
    const cgp_rig *r;
    cgp_rig_scratch **scr;
    size_t frames;
    const double *markers, *targets;
    const double *prior; /* toward-prior pass: frame f pulled toward (and warm-started from) prior_f */
    const cgp_rig_solve_opts *o;
    double *W;
    cgp_rig_report *reps;
    size_t c0;            /* the block's first chunk */
    const struct rig_progress *pg; /* NULL: the whole pass at once, no callback */
    cgp_rig_exec ex;      /* the executor, and the frame number of frame 0 in messages */
} pass_ctx;

/* Progress of a public sequence solve: work units (frames of every pass) done before this pass, and in all. */
typedef struct rig_progress {
    cgp_progress_fn fn;
    void *user;
    size_t done, total;
} rig_progress;

/* Chunks per progress block: about 256 frames between callbacks. */
#define RIG_PROGRESS_CHUNKS ((256 + CGP_RIG_CHUNK - 1) / CGP_RIG_CHUNK)

static void pass_chunks(void *vctx, int lane, size_t c0, size_t c1) {
    const pass_ctx *cx = vctx;
    const cgp_rig *r = cx->r;
    const size_t K = r->K, n3 = 3 * r->M, frames = cx->frames;
    const double *targets = cx->targets;
    cgp_rig_scratch *s = cx->scr[lane];
    for (size_t ch = cx->c0 + c0; ch < cx->c0 + c1; ++ch) {
        cgp_error e;
        size_t f0 = ch * CGP_RIG_CHUNK, f1 = f0 + CGP_RIG_CHUNK < frames ? f0 + CGP_RIG_CHUNK : frames;
        cgp_rig_scratch_forget(s); /* each chunk starts from a fresh factor: thread-count independent */
        for (size_t f = f0; f < f1; ++f) {
            const double *warm = NULL, *tgt = NULL;
            if (cx->prior) {
                warm = tgt = cx->prior + f * K;
            } else if (targets) {
                const double *prev = targets + (f > 0 ? f - 1 : f + 1) * K;
                const double *next = targets + (f + 1 < frames ? f + 1 : (f > 0 ? f - 1 : f)) * K;
                for (size_t k = 0; k < K; ++k) s->t[k] = 0.5 * (prev[k] + next[k]);
                tgt = s->t;
                warm = targets + f * K;
            } else if (f > f0) {
                warm = cx->W + (f - 1) * K;
            }
            cgp_status st = cgp_rig_solve_core(r, s, cx->markers + f * n3, warm, tgt, cx->o, cx->W + f * K,
                                               cx->reps ? cx->reps + f : NULL, &e);
            if (st != CGP_OK) {
                if (s->bad < 0 || (long long)f < s->bad) {
                    s->bad = (long long)f;
                    s->bad_err = e;
                }
                break;
            }
        }
    }
}

static cgp_status run_pass(pass_ctx *cx, int nt, cgp_error *err);

static cgp_status solve_pass(const cgp_rig *r, cgp_rig_scratch **scr, int nt, size_t frames, const double *markers,
                             const cgp_rig_solve_opts *o, const double *targets, double *W, cgp_rig_report *reps,
                             rig_progress *pg, const cgp_rig_exec *ex, cgp_error *err) {
    pass_ctx cx = {.r = r, .scr = scr, .frames = frames, .markers = markers, .targets = targets, .o = o, .W = W,
                   .reps = reps, .pg = pg, .ex = *ex};
    return run_pass(&cx, nt, err);
}

/* Chunks [cx->c0, cx->c0 + n) of a pass; the first failing frame's error. */
static cgp_status run_chunks(const pass_ctx *cx, size_t n, int nt, cgp_error *err) {
    cgp_rig_scratch **scr = cx->scr;
    for (int t = 0; t < nt; ++t) scr[t]->bad = -1;
    cgp_parallel_chunks(cx->ex.pf, cx->ex.team, nt, n, 1, pass_chunks, (void *)cx);
    long long bad = -1;
    int bt = 0;
    for (int t = 0; t < nt; ++t)
        if (scr[t]->bad >= 0 && (bad < 0 || scr[t]->bad < bad)) {
            bad = scr[t]->bad;
            bt = t;
        }
    if (bad >= 0)
        return cgp_fail(err, scr[bt]->bad_err.status, "frame %lld: %s", (long long)cx->ex.first_frame + bad,
                        scr[bt]->bad_err.msg);
    return CGP_OK;
}

/* One pass over chunks of CGP_RIG_CHUNK frames: all at once, or (with progress) in blocks of
 * RIG_PROGRESS_CHUNKS chunks with the callback between them. Chunks are independent (each starts from a fresh
 * factor), so the blocks change no result. */
static cgp_status run_pass(pass_ctx *cx, int nt, cgp_error *err) {
    const size_t chunks = (cx->frames + CGP_RIG_CHUNK - 1) / CGP_RIG_CHUNK;
    rig_progress *pg = (rig_progress *)cx->pg;
    if (!pg) return run_chunks(cx, chunks, nt, err);
    for (size_t c0 = 0; c0 < chunks; c0 += RIG_PROGRESS_CHUNKS) {
        const size_t n = chunks - c0 < RIG_PROGRESS_CHUNKS ? chunks - c0 : RIG_PROGRESS_CHUNKS;
        cx->c0 = c0;
        CGP_TRY(run_chunks(cx, n, nt, err));
        const size_t f1 = (c0 + n) * CGP_RIG_CHUNK < cx->frames ? (c0 + n) * CGP_RIG_CHUNK : cx->frames;
        if (pg->fn(pg->user, (double)(pg->done + f1) / (double)pg->total))
            return cgp_fail(err, CGP_ERR_CANCELLED,
                            "rig sequence solve: cancelled by the progress callback after %zu of %zu frames%s", f1,
                            cx->frames, pg->total > cx->frames ? " of a pass" : "");
    }
    pg->done += cx->frames;
    return CGP_OK;
}

/* Both passes (smooth > 0: pass 1 without smoothing into pass1, then pass 2 toward its neighbours). */
static cgp_status solve_frames(const cgp_rig *r, cgp_rig_scratch **scr, int nt, size_t frames, const double *markers,
                               const cgp_rig_solve_opts *o, double *pass1, double *W, cgp_rig_report *reps,
                               rig_progress *pg, const cgp_rig_exec *ex, cgp_error *err) {
    if (o->smooth > 0 && frames > 1) {
        cgp_rig_solve_opts o1 = *o;
        o1.smooth = 0.0;
        if (pg) pg->total += frames; /* the second pass */
        CGP_TRY(solve_pass(r, scr, nt, frames, markers, &o1, NULL, pass1, NULL, pg, ex, err));
        return solve_pass(r, scr, nt, frames, markers, o, pass1, W, reps, pg, ex, err);
    }
    return solve_pass(r, scr, nt, frames, markers, o, NULL, W, reps, pg, ex, err);
}

cgp_status cgp_rig_solve_frames(const cgp_rig *r, cgp_rig_scratch **scr, int nt, size_t frames, const double *markers,
                                const cgp_rig_solve_opts *o, double *pass1, double *W, cgp_rig_report *reps,
                                const cgp_rig_exec *ex, cgp_error *err) {
    rig_progress pg = {.fn = ex->progress, .user = ex->progress_user, .done = ex->units_before,
                       .total = ex->units_before + frames + ex->units_after};
    return solve_frames(r, scr, nt, frames, markers, o, pass1, W, reps, ex->progress ? &pg : NULL, ex, err);
}

cgp_status cgp_rig_set_progress(cgp_rig *r, cgp_progress_fn progress, void *user, cgp_error *err) {
    CGP_CHECK_NOT_NULL(err, r, "rig");
    r->progress = progress;
    r->progress_user = progress ? user : NULL;
    cgp_ok(err);
    return CGP_OK;
}

/* The arguments of the sequence solves (cgp_rig_solve_sequence and _toward): handles, counts, opts (into *o)
 * and the markers' values; *nw = frames x K, the size of the weight arrays. */
static cgp_status check_sequence_call(const cgp_rig *r, size_t frames, const double *markers, const double *W,
                                      int threads, const cgp_rig_solve_opts *opts, cgp_rig_solve_opts *o,
                                      size_t *nw, cgp_error *err) {
    CGP_CHECK_NOT_NULL(err, r, "rig");
    CGP_CHECK_NOT_NULL(err, markers, "markers");
    CGP_CHECK_NOT_NULL(err, W, "weights_out");
    if (frames == 0) return cgp_fail(err, CGP_ERR_INVALID_ARG, "frames must be > 0");
    if (threads < 0) return cgp_fail(err, CGP_ERR_INVALID_ARG, "threads = %d must be >= 0", threads);
    CGP_TRY(cgp_rig_check_solve_opts(r, opts, o, err));
    size_t n;
    CGP_TRY(cgp_check_mul(frames, 3 * r->M, &n, "markers", err));
    CGP_TRY(cgp_check_mul(frames, r->K, nw, "weights_out", err));
    return cgp_check_finite_rows(markers, frames, r->M, 3, 0, "markers", "marker", err);
}

cgp_status cgp_rig_solve_sequence(const cgp_rig *r, size_t frames, const double *markers,
                                  const cgp_rig_solve_opts *opts, double *W, cgp_rig_report *reps, int threads,
                                  cgp_error *err) {
    cgp_rig_solve_opts o;
    size_t nw;
    CGP_TRY(check_sequence_call(r, frames, markers, W, threads, opts, &o, &nw, err));
    size_t chunks = (frames + CGP_RIG_CHUNK - 1) / CGP_RIG_CHUNK;
    int nt = cgp_thread_count(threads ? threads : r->threads, chunks);
    cgp_allocator a = r->alloc;
    cgp_rig_scratch **scr = cgp_calloc_array(&a, (size_t)nt, sizeof *scr);
    double *pass1 = o.smooth > 0 && frames > 1 ? cgp_alloc_array(&a, nw, sizeof(double)) : NULL;
    cgp_status st = CGP_OK;
    if (!scr || (o.smooth > 0 && frames > 1 && !pass1))
        st = cgp_fail(err, CGP_ERR_OUT_OF_MEMORY, "cgp_rig_solve_sequence: out of memory");
    for (int t = 0; st == CGP_OK && t < nt; ++t) st = cgp_rig_scratch_create(r, &scr[t], err);
    rig_progress pg = {.fn = r->progress, .user = r->progress_user, .done = 0, .total = frames};
    const cgp_rig_exec own = {.pf = &r->pf, .team = NULL, .first_frame = 0};
    if (st == CGP_OK)
        st = solve_frames(r, scr, nt, frames, markers, &o, pass1, W, reps, r->progress ? &pg : NULL, &own, err);
    if (scr)
        for (int t = 0; t < nt; ++t) cgp_rig_scratch_destroy(scr[t]);
    cgp_free(&a, scr);
    cgp_free(&a, pass1);
    if (st == CGP_OK) cgp_ok(err);
    return st;
}

#if !CGP_RUNTIME /* authoring library only (see cgp.h) */
/* ---------------------------------------------------------------- toward prior weights (the weights-space edit) */

/* Frame f pulled toward its own prior_f (and warm-started from it), in chunks as solve_pass: each chunk starts
 * from a fresh factor and runs in order, so the result does not depend on the thread count. */
static cgp_status solve_toward_pass(const cgp_rig *r, cgp_rig_scratch **scr, int nt, size_t frames,
                                    const double *markers, const double *prior, const cgp_rig_solve_opts *o,
                                    double *W, cgp_rig_report *reps, cgp_error *err) {
    rig_progress pg = {.fn = r->progress, .user = r->progress_user, .done = 0, .total = frames};
    pass_ctx cx = {.r = r, .scr = scr, .frames = frames, .markers = markers, .prior = prior, .o = o, .W = W,
                   .reps = reps, .pg = r->progress ? &pg : NULL, .ex = {.pf = &r->pf, .team = NULL, .first_frame = 0}};
    return run_pass(&cx, nt, err);
}

cgp_status cgp_rig_solve_sequence_toward(const cgp_rig *r, size_t frames, const double *markers, const double *prior,
                                         const cgp_rig_solve_opts *opts, double *W, cgp_rig_report *reps, int threads,
                                         cgp_error *err) {
    CGP_CHECK_NOT_NULL(err, prior, "prior");
    cgp_rig_solve_opts o;
    size_t nw;
    CGP_TRY(check_sequence_call(r, frames, markers, W, threads, opts, &o, &nw, err));
    CGP_TRY(cgp_check_finite(prior, nw, "prior", err));
    size_t chunks = (frames + CGP_RIG_CHUNK - 1) / CGP_RIG_CHUNK;
    int nt = cgp_thread_count(threads ? threads : r->threads, chunks);
    cgp_allocator a = r->alloc;
    cgp_rig_scratch **scr = cgp_calloc_array(&a, (size_t)nt, sizeof *scr);
    cgp_status st = scr ? CGP_OK : cgp_fail(err, CGP_ERR_OUT_OF_MEMORY, "cgp_rig_solve_sequence_toward: out of memory");
    for (int t = 0; st == CGP_OK && t < nt; ++t) st = cgp_rig_scratch_create(r, &scr[t], err);
    if (st == CGP_OK) st = solve_toward_pass(r, scr, nt, frames, markers, prior, &o, W, reps, err);
    if (scr)
        for (int t = 0; t < nt; ++t) cgp_rig_scratch_destroy(scr[t]);
    cgp_free(&a, scr);
    if (st == CGP_OK) cgp_ok(err);
    return st;
}
#endif /* !CGP_RUNTIME */
