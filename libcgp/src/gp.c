/* Gaussian process from "before" to "after" features: paper sections 3.4 (Eq. 1, 2) and 3.5.1 (Eq. 3).
 * See the gp section of cgp.h for the model, the bounds and the conventions. */
#include "gp.h"
#include "internal.h"
#include "lbfgs.h"

#include <float.h>
#include <stdatomic.h>
#ifdef CGP_GP_TRACE
#include <stdio.h>
#endif
#include <stdlib.h>
#include <string.h>

#define GP_LOG_2PI 1.8378770664093454836
#define GP_STACK_DOUBLES 1027 /* predict's stack scratch: one frame's when N + D' <= 1024 (round4(N) + D') */
#define GP_SERIAL_WORK 1.2e7   /* predict batches below this many multiply-adds (about 1 ms on one thread) run on one */
/* ... unless the handle's team is free: its helper sleeps between calls, so waking it costs a few us, not a
 * thread's start (see predict_batch) */
#define GP_TEAM_WORK 2e5
#define GP_VAR_FLOOR 1e-12   /* V(x) >= GP_VAR_FLOOR * theta2 */
#define GP_JITTER_START 1e-10
#define GP_SUBSET_N 128      /* fit: coarse runs use this many evenly spaced frames when n is larger */
#define GP_SMALL_INV 48       /* likelihood gradient: Ky^-1 by plain loops up to this n, dpotri above */
#define GP_COARSE_EVALS 5    /* evaluations of each start's coarse run (see cgp_gp_fit) */
/* sigma^2 / L^2: with L the face size (63 mm on the ICT and facecap faces in mm, the editing session's scale) this is the
 * 0.01 mm^2 the paper's setting and every measurement before unit-free constants used. */
#define GP_DEFAULT_NOISE_REL 2.5e-6
/* Data lengths whose squares (the variances, with the 1e8 headroom of the theta2 bound) stay in the double range */
#define GP_MIN_LENGTH_SCALE 1e-140
#define GP_MAX_LENGTH_SCALE 1e140
#define GP_MAX_NONFINITE_EVALS 8 /* fit: consecutive non-finite likelihoods before a run is stopped */
/* predict's kernels also in a copy for AVX2 (x86-64, GCC; not in the size-capped engine runtime) */
#if defined(__GNUC__) && !defined(__clang__) && defined(__x86_64__) && !CGP_RUNTIME
#define GP_HAVE_AVX2 1
#else
#define GP_HAVE_AVX2 0
#endif

struct cgp_gp {
    cgp_gp_opts opts;
    cgp_allocator alloc;
    cgp_progress_fn progress; /* of cgp_gp_fit, between likelihood evaluations (NULL: none; cgp_gp_set_progress) */
    void *progress_user;
    int fitted;
    size_t n, d_in, d_out, n_theta;
    double *S;      /* n x d_in training inputs */
    double *Y;      /* n x d_out regressed targets T - m(S) */
    double *tables; /* predict's tables (prepare_predict; predict_table_doubles of them, layout in gp_tables) */
    double *alpha;  /* n x d_out: Ky^-1 Y */
    double *Lt;     /* n x n row-major: L(i, j) for j < i, L the lower Cholesky factor of Ky; the diagonal holds
                     * 1 / L(i, i); zero above */
    double *theta;  /* n_theta natural values */
    double *inv_l2; /* d_in values 1/l_j^2 (the same value repeated when isotropic) */
    double theta2, noise, jitter;
    double length_scale; /* L of the fit: theta, noise and jitter are in data units, the fit ran on data / L */
    int predict_avx2;    /* predict runs its AVX2 kernels (the CPU has them; prepare_predict) */
    /* batch predicts' helper threads, asleep between calls: made at the first batch worth splitting, used by one
     * call at a time (team_busy; a call that finds it busy runs as if there were none: it never waits) */
    _Atomic(cgp_team *) team;
    atomic_flag team_busy;
    cgp_frame_policy policy; /* a batch alone or with the team, by its time per frame lately (held with team_busy) */
};

/* ---- options, create, destroy, accessors ---- */

cgp_gp_opts cgp_gp_opts_default(void) {
    cgp_gp_opts o;
    memset(&o, 0, sizeof o);
    o.guard = CGP_OPTS_GUARD;
    o.noise = GP_DEFAULT_NOISE_REL;
    o.length_scale = 0.0;
    o.mean = CGP_GP_MEAN_IDENTITY;
    o.ard = 0;
    o.learn_noise = 0;
    o.max_iter = 100;
    o.n_starts = 3;
    o.min_lengthscale_rel = 0.5;
    o.max_jitter = 1e-6;
    o.threads = 0;
    o.kernel = CGP_GP_KERNEL_SE;
    return o;
}

static cgp_status check_opts(const cgp_gp_opts *o, cgp_error *err) {
    CGP_TRY(cgp_check_guard(o->guard, "opts", err));
    if (!isfinite(o->noise) || o->noise < 0)
        return cgp_fail(err, CGP_ERR_INVALID_ARG, "opts.noise must be finite and >= 0, got %g", o->noise);
    if (!isfinite(o->length_scale) || o->length_scale < 0)
        return cgp_fail(err, CGP_ERR_INVALID_ARG, "opts.length_scale must be finite and >= 0 (0: from the data), got %g",
                        o->length_scale);
    if (o->learn_noise && !(o->noise > 0))
        return cgp_fail(err, CGP_ERR_INVALID_ARG, "opts.noise must be > 0 when opts.learn_noise is set");
    if (o->mean != CGP_GP_MEAN_ZERO && o->mean != CGP_GP_MEAN_IDENTITY)
        return cgp_fail(err, CGP_ERR_INVALID_ARG, "opts.mean must be CGP_GP_MEAN_ZERO or CGP_GP_MEAN_IDENTITY");
    if (o->max_iter < 1)
        return cgp_fail(err, CGP_ERR_INVALID_ARG, "opts.max_iter must be >= 1, got %d", o->max_iter);
    if (o->n_starts < 1 || o->n_starts > 64)
        return cgp_fail(err, CGP_ERR_INVALID_ARG, "opts.n_starts must be in [1, 64], got %d", o->n_starts);
    if (!isfinite(o->min_lengthscale_rel) || o->min_lengthscale_rel < 0 || o->min_lengthscale_rel >= 1e3)
        return cgp_fail(err, CGP_ERR_INVALID_ARG, "opts.min_lengthscale_rel must be in [0, 1000), got %g",
                        o->min_lengthscale_rel);
    if (!isfinite(o->max_jitter) || o->max_jitter < 0 || o->max_jitter > 1)
        return cgp_fail(err, CGP_ERR_INVALID_ARG, "opts.max_jitter must be in [0, 1], got %g", o->max_jitter);
    if (o->threads < 0)
        return cgp_fail(err, CGP_ERR_INVALID_ARG, "opts.threads must be >= 0, got %d", o->threads);
    if ((unsigned)o->kernel > CGP_GP_KERNEL_MATERN52) /* also a negative one */
        return cgp_fail(err, CGP_ERR_INVALID_ARG,
                        "opts.kernel must be CGP_GP_KERNEL_SE (0) or CGP_GP_KERNEL_MATERN52 (1), got %d", o->kernel);
    return CGP_OK;
}

cgp_status cgp_gp_create(const cgp_gp_opts *opts, cgp_gp **out, cgp_error *err) {
    CGP_CHECK_NOT_NULL(err, out, "out");
    *out = NULL;
    cgp_gp_opts o = opts ? *opts : cgp_gp_opts_default();
    CGP_TRY(check_opts(&o, err));
    cgp_allocator a = cgp_allocator_or_default(o.allocator);
    cgp_gp *gp = cgp_alloc(&a, sizeof *gp);
    if (!gp) return cgp_fail(err, CGP_ERR_OUT_OF_MEMORY, "cgp_gp_create: out of memory");
    memset(gp, 0, sizeof *gp);
    atomic_init(&gp->team, NULL);
    atomic_flag_clear(&gp->team_busy);
    gp->opts = o;
    gp->alloc = a;
    gp->opts.allocator = &gp->alloc; /* the caller's struct need not outlive the call */
    *out = gp;
    cgp_ok(err);
    return CGP_OK;
}

static void free_fit(const cgp_allocator *a, cgp_gp *g) {
    cgp_free(a, g->S);
    cgp_free(a, g->Y);
    cgp_free(a, g->tables);
    cgp_free(a, g->alpha);
    cgp_free(a, g->Lt);
    cgp_free(a, g->theta);
    cgp_free(a, g->inv_l2);
    g->S = g->Y = g->tables = g->alpha = g->Lt = g->theta = g->inv_l2 = NULL;
}

void cgp_gp_destroy(cgp_gp *gp) {
    if (!gp) return;
    cgp_allocator a = gp->alloc;
    cgp_team_free(atomic_load(&gp->team));
    free_fit(&a, gp);
    cgp_free(&a, gp);
}

size_t cgp_gp_n_theta(const cgp_gp *gp, size_t d_in) {
    if (!gp || d_in == 0) return 0;
    return (gp->opts.ard ? d_in : 1) + 1 + (gp->opts.learn_noise ? 1 : 0);
}

int cgp_gp_is_fitted(const cgp_gp *gp) { return gp && gp->fitted; }
size_t cgp_gp_n(const cgp_gp *gp) { return gp && gp->fitted ? gp->n : 0; }
size_t cgp_gp_d_in(const cgp_gp *gp) { return gp && gp->fitted ? gp->d_in : 0; }
size_t cgp_gp_d_out(const cgp_gp *gp) { return gp && gp->fitted ? gp->d_out : 0; }
double cgp_gp_noise(const cgp_gp *gp) { return gp && gp->fitted ? gp->noise : NAN; }
double cgp_gp_jitter(const cgp_gp *gp) { return gp && gp->fitted ? gp->jitter : NAN; }
double cgp_gp_length_scale(const cgp_gp *gp) { return gp && gp->fitted ? gp->length_scale : NAN; }
const double *cgp_gp_train_inputs(const cgp_gp *gp) { return gp && gp->fitted ? gp->S : NULL; }
cgp_status cgp_gp_get_opts(const cgp_gp *gp, cgp_gp_opts *out, cgp_error *err) {
    CGP_CHECK_NOT_NULL(err, gp, "gp");
    CGP_CHECK_NOT_NULL(err, out, "out");
    *out = gp->opts;
    cgp_ok(err);
    return CGP_OK;
}

cgp_status cgp_gp_copy(const cgp_gp *gp, const cgp_allocator *allocator, cgp_gp **out, cgp_error *err) {
    CGP_CHECK_NOT_NULL(err, out, "out");
    *out = NULL;
    CGP_CHECK_NOT_NULL(err, gp, "gp");
    /* through the serialised form: the copy predicts bit-identically, as a GP read back from a file */
    cgp_allocator a = cgp_allocator_or_default(allocator);
    cgp_writer w;
    cgp_writer_init(&w, &a);
    cgp_status st = cgp_gp_write(gp, &w, err);
    if (st == CGP_OK) st = cgp_writer_status(&w, err);
    if (st == CGP_OK) {
        cgp_reader r;
        cgp_reader_init(&r, w.data, w.size, "GP copy");
        st = cgp_gp_read(&r, &a, out, err);
        if (st == CGP_OK) st = cgp_reader_finish(&r, err);
        if (st != CGP_OK) {
            cgp_gp_destroy(*out);
            *out = NULL;
        }
    }
    cgp_writer_free(&w);
    if (st == CGP_OK) cgp_ok(err);
    return st;
}

/* theta by name: the one place its layout (length-scales, theta2, sigma^2) is decoded for callers */
int cgp_gp_is_ard(const cgp_gp *gp) { return gp && gp->opts.ard ? 1 : 0; }
size_t cgp_gp_n_lengthscales(const cgp_gp *gp) { return gp && gp->fitted ? (gp->opts.ard ? gp->d_in : 1) : 0; }
double cgp_gp_magnitude(const cgp_gp *gp) { return gp && gp->fitted ? gp->theta2 : NAN; }
cgp_status cgp_gp_lengthscales(const cgp_gp *gp, double *out, size_t len, cgp_error *err) {
    CGP_CHECK_NOT_NULL(err, gp, "gp");
    CGP_CHECK_NOT_NULL(err, out, "out");
    if (!gp->fitted) return cgp_fail(err, CGP_ERR_BAD_STATE, "cgp_gp_lengthscales: the GP is not fitted");
    const size_t nl = gp->opts.ard ? gp->d_in : 1;
    if (len != nl) return cgp_fail(err, CGP_ERR_INVALID_ARG, "len = %zu must be %zu (cgp_gp_n_lengthscales)", len, nl);
    memcpy(out, gp->theta, nl * sizeof *out);
    cgp_ok(err);
    return CGP_OK;
}

cgp_status cgp_gp_mean_edit(const cgp_gp *gp, double *out, size_t len, cgp_error *err) {
    return cgp_gp_edit_moments(gp, out, len, NULL, err);
}

cgp_status cgp_gp_edit_moments(const cgp_gp *gp, double *out, size_t len, double *mean_sq_norm, cgp_error *err) {
    CGP_CHECK_NOT_NULL(err, gp, "gp");
    CGP_CHECK_NOT_NULL(err, out, "out");
    if (!gp->fitted) return cgp_fail(err, CGP_ERR_BAD_STATE, "gp: not fitted (call cgp_gp_fit first)");
    if (gp->d_in != gp->d_out)
        return cgp_fail(err, CGP_ERR_INVALID_ARG, "gp: the mean edit needs d_in == d_out (%zu, %zu)", gp->d_in,
                        gp->d_out);
    if (len != gp->d_out)
        return cgp_fail(err, CGP_ERR_INVALID_ARG, "gp: len = %zu, expected d_out = %zu", len, gp->d_out);
    /* Y holds T - m(S): the edit itself with the identity mean, T with the zero mean */
    int identity = gp->opts.mean == CGP_GP_MEAN_IDENTITY;
    double sq = 0.0;
    for (size_t j = 0; j < len; ++j) out[j] = 0.0;
    for (size_t i = 0; i < gp->n; ++i)
        for (size_t j = 0; j < len; ++j) {
            double e = gp->Y[i * gp->d_out + j] - (identity ? 0.0 : gp->S[i * gp->d_in + j]);
            out[j] += e;
            sq += e * e;
        }
    for (size_t j = 0; j < len; ++j) out[j] /= (double)gp->n;
    if (mean_sq_norm) *mean_sq_norm = sq / (double)gp->n;
    cgp_ok(err);
    return CGP_OK;
}

/* Rasmussen & Williams (2006) Eq. 5.12: the residual of training pair i predicted from the others is
 * [Ky^-1 Y]_i / [Ky^-1]_ii. [Ky^-1]_ii = |L^-1 e_i|^2, by one forward substitution per i (O(n^3) in all, n is the
 * number of edited frames); Lt holds L below its diagonal and 1 / L(i, i) on it. */
cgp_status cgp_gp_loo_residuals(const cgp_gp *gp, double *out, size_t len, cgp_error *err) {
    CGP_CHECK_NOT_NULL(err, gp, "gp");
    CGP_CHECK_NOT_NULL(err, out, "out");
    if (!gp->fitted) return cgp_fail(err, CGP_ERR_BAD_STATE, "gp: not fitted (call cgp_gp_fit first)");
    const size_t n = gp->n, dout = gp->d_out;
    if (len != n * dout) return cgp_fail(err, CGP_ERR_INVALID_ARG, "out: length %zu, expected n x d_out = %zu", len, n * dout);
    double *z = cgp_alloc_array(&gp->alloc, n, sizeof *z);
    if (!z) return cgp_fail(err, CGP_ERR_OUT_OF_MEMORY, "cgp_gp_loo_residuals: out of memory (n = %zu)", n);
    for (size_t i = 0; i < n; ++i) {
        double kii = 0.0;
        for (size_t j = i; j < n; ++j) { /* z = L^-1 e_i: zero above i */
            const double *lj = gp->Lt + j * n;
            double t = j == i ? 1.0 : 0.0;
            for (size_t k = i; k < j; ++k) t -= lj[k] * z[k];
            z[j] = t * lj[j];
            kii += z[j] * z[j];
        }
        for (size_t c = 0; c < dout; ++c) out[i * dout + c] = gp->alpha[i * dout + c] / kii;
    }
    cgp_free(&gp->alloc, z);
    cgp_ok(err);
    return CGP_OK;
}

cgp_status cgp_gp_get_theta(const cgp_gp *gp, double *theta_out, size_t len, cgp_error *err) {
    CGP_CHECK_NOT_NULL(err, gp, "gp");
    CGP_CHECK_NOT_NULL(err, theta_out, "theta_out");
    if (!gp->fitted) return cgp_fail(err, CGP_ERR_BAD_STATE, "gp: not fitted (call cgp_gp_fit first)");
    if (len != gp->n_theta)
        return cgp_fail(err, CGP_ERR_INVALID_ARG, "theta_out: length %zu, expected %zu", len, gp->n_theta);
    memcpy(theta_out, gp->theta, len * sizeof *theta_out);
    cgp_ok(err);
    return CGP_OK;
}

#if !CGP_RUNTIME /* the likelihood and the fit are not in the engine runtime (no LAPACK, no nlopt) */
/* ---- the likelihood (Eq. 1) and its gradient ---- */

/* Everything one likelihood evaluation needs: the data, the layout of theta and N^2 workspaces. */
typedef struct gp_problem {
    size_t n, d_in, d_out, n_l; /* n_l: number of length-scales */
    int learn_noise;
    int kernel;         /* CGP_GP_KERNEL_* */
    double noise_fixed; /* sigma^2 when not learnt */
    double max_jitter;  /* relative */
    const double *S;    /* n x d_in */
    const double *Ycm;  /* n x d_out regressed targets, column-major */
    const double *D2;   /* n x n squared distances (isotropic only; NULL with ard) */
    double *Kf;         /* n x n kernel without noise, row-major lower; with the Matern kernel its strict upper
                         * triangle holds the pairs' length-scale derivative factors (matern_dk_row) */
    double *A;          /* n x n Ky, then its factor (row-major lower) */
    double *W;          /* n x n workspace for the gradient */
    double *Li;         /* n x n workspace for small_inverse (n <= GP_SMALL_INV only, else NULL) */
    double *alpha;      /* n x d_out column-major: Ky^-1 Y of the last evaluation */
    double *grad_l;     /* n_l scratch */
    double jitter;      /* absolute jitter used by the last factorisation */
    /* optimiser bookkeeping */
    double best_f;
    double *best_x;
    int evals;
} gp_problem;
#endif /* !CGP_RUNTIME */

/* exp(x) for the kernel (x <= 0; arguments below -708 give exp(-708) ~ 3e-308 instead of a subnormal or 0;
 * gp_exp_core takes x already in [-708, 0], as predict's kernels clamp it with their vectors' min and max):
 * x = k ln2 + r with |r| <= ln2/2, exp(r) by its Taylor series to degree 13 (truncation < 1e-17), scaled by
 * 2^k through the exponent bits. Within 2 ulp of libm's exp; plain IEEE operations only, so it vectorises
 * under `omp simd` and gives the same bits in every vector width. */
/* `omp simd` for the loops over gp_exp: GCC vectorises them; clang cannot (it warns), so it gets none. */
#if defined(__clang__)
#define GP_SIMD_EXP
#else
#define GP_SIMD_EXP _Pragma("omp simd")
#endif
#if defined(__GNUC__)
__attribute__((always_inline))
#endif
static inline double gp_exp_core(double x) { /* x in [-708, 0] */
    const double shifter = 0x1.8p52;
    double kd = x * 1.4426950408889634 + shifter;
    uint64_t ki;
    memcpy(&ki, &kd, sizeof ki);
    kd -= shifter;
    const double r = (x - kd * 6.93147180369123816490e-01) - kd * 1.90821492927058770002e-10; /* fdlibm split */
    /* the degree-13 Taylor polynomial of e^r, |r| <= ln2 / 2, by Estrin's scheme: a dependency chain of 8
     * operations instead of Horner's 26, so that the vectorised loops calling this run at the adders' throughput
     * rather than their latency */
    const double r2 = r * r, r4 = r2 * r2, r8 = r4 * r4;
    const double p01 = 1.0 + r, p23 = 0.5 + r * (1.0 / 6.0), p45 = 1.0 / 24.0 + r * (1.0 / 120.0),
                 p67 = 1.0 / 720.0 + r * (1.0 / 5040.0), p89 = 1.0 / 40320.0 + r * (1.0 / 362880.0),
                 p1011 = 1.0 / 3628800.0 + r * (1.0 / 39916800.0), p1213 = 1.0 / 479001600.0 + r * (1.0 / 6227020800.0);
    const double q03 = p01 + r2 * p23, q47 = p45 + r2 * p67, q811 = p89 + r2 * p1011;
    double q = (q03 + r4 * q47) + r8 * (q811 + r4 * p1213);
    uint64_t qi;
    memcpy(&qi, &q, sizeof qi);
    qi += ki << 52;
    memcpy(&q, &qi, sizeof q);
    return q;
}
#if !CGP_RUNTIME /* the fit's and cgp_gp_kernel_matrix's kernels (predict's are in gp_predict_kernel.h) */
#if defined(__GNUC__)
__attribute__((always_inline))
#endif
static inline double gp_exp(double x) {
    {   /* x = max(x, -708) without a branch, so that the loops calling this vectorise */
        const double lo = -708.0;
        uint64_t xb, lb;
        memcpy(&xb, &x, sizeof xb);
        memcpy(&lb, &lo, sizeof lb);
        const uint64_t m = (uint64_t)0 - (uint64_t)(x < lo);
        xb = (xb & ~m) | (lb & m);
        memcpy(&x, &xb, sizeof x);
    }
    return gp_exp_core(x);
}

/* Matern 5/2 (cgp.h) of r^2 = sum_j (a_j - b_j)^2 / l_j^2 at magnitude theta2: (theta2 e^-a) (1 + a + a^2 / 3),
 * a = sqrt(5 r^2); and, when dk is not NULL, the factor of its length-scale derivative, d k / d log l_j = dk (a_j -
 * b_j)^2 / l_j^2 (isotropic: times r^2): (theta2 e^-a) 5/3 (1 + a). a stops at 708 (a NaN a too: 0 * inf, a zero
 * 1 / l^2 times an infinite offset), where gp_exp stops: the kernel stays at ~5e-303 theta2 beyond, as the SE's at
 * e^-708 theta2, rather than its polynomial growing to inf against an exp held at e^-708. Predict's copy
 * (gp_predict_kernel.h) computes the same operations. Plain IEEE operations (sqrt is correctly rounded), so the
 * same bits in any vector width. */
#if defined(__GNUC__)
__attribute__((always_inline))
#endif
static inline double gp_matern52(double r2, double theta2, double *dk) {
    double a = sqrt(5.0 * r2);
    a = a < 708.0 ? a : 708.0;
    const double te = theta2 * gp_exp_core(-a);
    if (dk) *dk = te * ((5.0 / 3.0) * (1.0 + a));
    return te * (1.0 + a + a * a / 3.0);
}
#endif

/* Predict's tables, made once per model (at the fit and at a read) so that a frame re-does nothing of the
 * training side; one allocation of predict_table_doubles(n, d_in, d_out), as gp_tables lays it out. The
 * training-side dimensions are padded with zeros to a multiple of 4 (n4, o4), so that predict's kernels run in
 * whole four-wide vectors along them. */
typedef struct gp_tables {
    const double *cross;  /* d_in x n4: (s_ij - c_j) / l_j^2, row j for training frame i (the expansion below) */
    const double *sq;     /* n4: sum_j h_j (s_ij - c_j)^2, h_j = -1 / (2 l_j^2) */
    const double *centre; /* d_in: c, the training inputs' mean */
    const double *h;      /* d_in: h_j */
    const double *alpha;  /* n x o4: Ky^-1 Y, row-major */
    const double *linv;   /* n x n4: column j of L^-1 (L the Cholesky factor of Ky) at j * n4, zero above the
                           * diagonal */
    size_t n4, o4;
} gp_tables;

static size_t round4(size_t x) { return (x + 3) & ~(size_t)3; }

/* the tables' size in doubles; SIZE_MAX when it overflows (the allocation then fails) */
static size_t predict_table_doubles(size_t n, size_t d_in, size_t d_out) {
    const size_t n4 = round4(n), o4 = round4(d_out), parts[4][2] = {{d_in, n4}, {n, o4}, {n, n4}, {1, n4}};
    size_t total = 2 * d_in;
    for (int p = 0; p < 4; ++p) {
        if (parts[p][0] != 0 && parts[p][1] > SIZE_MAX / parts[p][0]) return SIZE_MAX;
        const size_t s = parts[p][0] * parts[p][1];
        if (s > SIZE_MAX - total) return SIZE_MAX;
        total += s;
    }
    return total;
}

static gp_tables tables_of(const cgp_gp *gp) {
    gp_tables t;
    t.n4 = round4(gp->n);
    t.o4 = round4(gp->d_out);
    t.cross = gp->tables;
    t.sq = t.cross + gp->d_in * t.n4;
    t.centre = t.sq + t.n4;
    t.h = t.centre + gp->d_in;
    t.alpha = t.h + gp->d_in;
    t.linv = t.alpha + gp->n * t.o4;
    return t;
}

/* Fills the tables from S, inv_l2, alpha and Lt.
 * Cross kernel (Eq. 2 between a frame x and the training inputs s_i): the exponent sum_j h_j (x_j - s_ij)^2 =
 * sum_j h_j x_j^2 + sum_j h_j s_ij^2 + sum_j x_j (-2 h_j s_ij), a product with a fixed matrix plus two norms:
 * two flops per term instead of four, and no per-frame re-work of the training side. The expansion rounds
 * relative to |x|^2 + |s|^2, so both are taken from the training inputs' centre c (the kernel depends on x - s
 * only); its error is then ~1e-16 of the data's own spread over the length scale, not of the data's distance
 * from the origin.
 * Variance (Eq. 3): V = k(x,x) - |L^-1 k*|^2 with L^-1 formed here, column by column by forward substitution
 * on the unit vectors, so that per frame it is a product (independent sums, vectorised along the rows) rather
 * than a substitution (each row waiting for the previous one). */
static void prepare_predict(cgp_gp *gp) {
    const size_t n = gp->n, d = gp->d_in, dout = gp->d_out;
    const gp_tables t = tables_of(gp);
#if GP_HAVE_AVX2
    __builtin_cpu_init();
    gp->predict_avx2 = __builtin_cpu_supports("avx2");
#endif
    double *cross = gp->tables, *sq = cross + d * t.n4, *c = sq + t.n4, *h = c + d, *al = h + d, *li = al + n * t.o4;
    for (size_t j = 0; j < d; ++j) {
        double m = 0.0;
        for (size_t i = 0; i < n; ++i) m += gp->S[i * d + j];
        c[j] = m / (double)n;
        h[j] = -0.5 * gp->inv_l2[j];
    }
    memset(cross, 0, d * t.n4 * sizeof *cross);
    memset(sq, 0, t.n4 * sizeof *sq);
    for (size_t i = 0; i < n; ++i) {
        double acc = 0.0;
        for (size_t j = 0; j < d; ++j) {
            const double sij = gp->S[i * d + j] - c[j];
            cross[j * t.n4 + i] = sij * gp->inv_l2[j];
            acc += h[j] * (sij * sij);
        }
        sq[i] = acc;
    }
    for (size_t i = 0; i < n; ++i)
        for (size_t j = 0; j < t.o4; ++j) al[i * t.o4 + j] = j < dout ? gp->alpha[i * dout + j] : 0.0;
    /* Lt holds L(i, m) below the diagonal and 1 / L(i, i) on it */
    memset(li, 0, n * t.n4 * sizeof *li);
    for (size_t j = 0; j < n; ++j) {
        double *w = li + j * t.n4;
        w[j] = gp->Lt[j * n + j];
        for (size_t i = j + 1; i < n; ++i) {
            const double *Li = gp->Lt + i * n;
            double s = 0.0;
            for (size_t m = j; m < i; ++m) s += Li[m] * w[m];
            w[i] = -s * Li[i];
        }
    }
}

#if !CGP_RUNTIME /* key-frame recommendation (authoring library only) */
/* The Eq. 2 kernel (or the Matern one) as a matrix, with the GP's own exp (gp_exp) so that every caller
 * (key-frame recommendation) scores with the numbers the fit and the prediction use. */
cgp_status cgp_gp_kernel_matrix(size_t m, const double *A, size_t n, const double *B, size_t d,
                                const double *lengthscales, size_t n_lengthscales, double magnitude, double *out,
                                size_t len, cgp_error *err) {
    return cgp_gp_kernel_matrix_ex(CGP_GP_KERNEL_SE, m, A, n, B, d, lengthscales, n_lengthscales, magnitude, out,
                                   len, err);
}

cgp_status cgp_gp_kernel_matrix_ex(int kernel, size_t m, const double *A, size_t n, const double *B, size_t d,
                                   const double *lengthscales, size_t n_lengthscales, double magnitude, double *out,
                                   size_t len, cgp_error *err) {
    if ((unsigned)kernel > CGP_GP_KERNEL_MATERN52)
        return cgp_fail(err, CGP_ERR_INVALID_ARG,
                        "kernel must be CGP_GP_KERNEL_SE (0) or CGP_GP_KERNEL_MATERN52 (1), got %d", kernel);
    CGP_CHECK_NOT_NULL(err, lengthscales, "lengthscales");
    CGP_CHECK_NOT_NULL(err, out, "out");
    if (d == 0) return cgp_fail(err, CGP_ERR_INVALID_ARG, "d: must be >= 1");
    if (n_lengthscales != 1 && n_lengthscales != d)
        return cgp_fail(err, CGP_ERR_INVALID_ARG, "lengthscales: %zu values, expected 1 (isotropic) or d = %zu (ARD)",
                        n_lengthscales, d);
    size_t na, nb, nk;
    cgp_status st;
    if ((st = cgp_check_mul(m, d, &na, "A", err)) || (st = cgp_check_mul(n, d, &nb, "B", err)) ||
        (st = cgp_check_mul(m, n, &nk, "out", err)))
        return st;
    if (len != nk) return cgp_fail(err, CGP_ERR_INVALID_ARG, "out: length %zu, expected m x n = %zu", len, nk);
    if (m && !A) return cgp_fail(err, CGP_ERR_INVALID_ARG, "A: NULL with m = %zu rows", m);
    if (n && !B) return cgp_fail(err, CGP_ERR_INVALID_ARG, "B: NULL with n = %zu rows", n);
    if ((st = cgp_check_finite(A, na, "A", err)) || (st = cgp_check_finite(B, nb, "B", err))) return st;
    for (size_t j = 0; j < n_lengthscales; ++j)
        if (!(lengthscales[j] > 0.0) || !isfinite(lengthscales[j]))
            return cgp_fail(err, CGP_ERR_INVALID_ARG, "lengthscales[%zu]: %g, must be positive and finite", j,
                            lengthscales[j]);
    if (!(magnitude > 0.0) || !isfinite(magnitude))
        return cgp_fail(err, CGP_ERR_INVALID_ARG, "magnitude: %g, must be positive and finite", magnitude);
    /* the squared scaled distances of a row first, then its exps in one vectorised loop; a kernel of a set
     * with itself (A == B) computes the lower triangle and mirrors it */
    const int iso = n_lengthscales == 1, same = A == B && m == n;
    const double h = iso ? -0.5 / (lengthscales[0] * lengthscales[0]) : -0.5;
    for (size_t a = 0; a < m; ++a) {
        const double *xa = A + a * d;
        double *ka = out + a * n;
        const size_t row_len = same ? a + 1 : n;
        for (size_t b = 0; b < row_len; ++b) {
            const double *xb = B + b * d;
            double r = 0.0;
            if (iso) {
                for (size_t j = 0; j < d; ++j) {
                    const double t = xa[j] - xb[j];
                    r += t * t;
                }
            } else {
                for (size_t j = 0; j < d; ++j) {
                    const double t = (xa[j] - xb[j]) / lengthscales[j];
                    r += t * t;
                }
            }
            ka[b] = r;
        }
        if (kernel == CGP_GP_KERNEL_SE) {
GP_SIMD_EXP
            for (size_t b = 0; b < row_len; ++b) ka[b] = magnitude * gp_exp(h * ka[b]); /* Eq. 2 */
        } else { /* r^2 = -2 h ka: ka / l^2 when isotropic, ka itself (h = -1/2) with ARD */
            const double s2 = -2.0 * h;
GP_SIMD_EXP
            for (size_t b = 0; b < row_len; ++b) ka[b] = gp_matern52(s2 * ka[b], magnitude, NULL);
        }
        if (same)
            for (size_t b = 0; b < a; ++b) out[b * n + a] = ka[b];
    }
    cgp_ok(err);
    return CGP_OK;
}
#endif

#if !CGP_RUNTIME /* the fit (Eq. 1 and its gradient, LAPACK and nlopt): authoring library only */
/* Row a's derivative factors (pairs b < a, gp_problem.Kf): in row n - 1 - a past its diagonal, columns n - a ..
 * n - 1, so that each row of pairs is contiguous; the strict upper triangle holds exactly these a values per row. */
static double *matern_dk_row(double *Kf, size_t n, size_t a) { return Kf + (n - 1 - a) * n + (n - a); }

/* The Matern kernel's Kf (gp_problem): per row the pairs' r^2 first, then their kernels and derivative factors
 * in one loop (sqrt and gp_exp vectorise with the same bits). */
static void build_kernel_matern(gp_problem *p, const double *lt, double theta2) {
    const size_t n = p->n, d = p->d_in;
    double *il = p->grad_l; /* borrow as 1/l^2 scratch (ARD), as the SE's */
    const double s = exp(-2.0 * lt[0]);
    if (!p->D2)
        for (size_t j = 0; j < d; ++j) il[j] = exp(-2.0 * lt[j]);
    for (size_t a = 0; a < n; ++a) {
        double *ka = p->Kf + a * n, *ga = matern_dk_row(p->Kf, n, a);
        if (p->D2) {
            const double *d2 = p->D2 + a * n;
            for (size_t b = 0; b < a; ++b) ka[b] = s * d2[b];
        } else {
            const double *sa = p->S + a * d;
            for (size_t b = 0; b < a; ++b) {
                const double *sb = p->S + b * d;
                double r = 0;
                for (size_t j = 0; j < d; ++j) {
                    double t = sa[j] - sb[j];
                    r += t * t * il[j];
                }
                ka[b] = r;
            }
        }
GP_SIMD_EXP
        for (size_t b = 0; b < a; ++b) {
            double g;
            ka[b] = gp_matern52(ka[b], theta2, &g);
            ga[b] = g;
        }
        ka[a] = theta2; /* r = 0 */
    }
}

/* Kf = theta2 exp(-0.5 * scaled squared distance), lower triangle incl. diagonal (Eq. 2); or the Matern kernel,
 * with its length-scale derivative's factors above the diagonal. */
#if defined(__GNUC__) && !defined(__clang__) && defined(__x86_64__) && !defined(__SANITIZE_ADDRESS__)
__attribute__((target_clones("avx2", "default"))) /* the exp loop vectorises with AVX2 (same bits) */
#endif
static void build_kernel(gp_problem *p, const double *lt) {
    const size_t n = p->n, d = p->d_in;
    const double theta2 = exp(lt[p->n_l]);
    if (p->kernel == CGP_GP_KERNEL_MATERN52) {
        build_kernel_matern(p, lt, theta2);
    } else if (p->D2) {
        const double s = exp(-2.0 * lt[0]);
        const double h = -0.5 * s;
        for (size_t a = 0; a < n; ++a) {
            const double *d2 = p->D2 + a * n;
            double *ka = p->Kf + a * n;
            const size_t len = a + 1;
GP_SIMD_EXP
            for (size_t b = 0; b < len; ++b) ka[b] = theta2 * gp_exp(h * d2[b]);
        }
    } else {
        double *il = p->grad_l; /* borrow as 1/l^2 scratch */
        for (size_t j = 0; j < d; ++j) il[j] = exp(-2.0 * lt[j]);
        for (size_t a = 0; a < n; ++a) {
            const double *sa = p->S + a * d;
            for (size_t b = 0; b <= a; ++b) {
                const double *sb = p->S + b * d;
                double r = 0;
                for (size_t j = 0; j < d; ++j) {
                    double t = sa[j] - sb[j];
                    r += t * t * il[j];
                }
                p->Kf[a * n + b] = theta2 * gp_exp(-0.5 * r);
            }
        }
    }
}

/* Factorises A = Kf + (noise + jitter) I into A (row-major lower), escalating the jitter when the
 * factorisation fails or is too badly conditioned. Sets p->jitter. */
static cgp_status factorise(size_t n, const double *Kf, double noise, double max_jitter,
                            double *A, double *jitter_out, cgp_error *err) {
    double mean_diag = 0;
    for (size_t i = 0; i < n; ++i) mean_diag += Kf[i * n + i];
    mean_diag /= (double)n;
    double jitter = 0;
    const int ni = (int)n;
    for (;;) {
        double maxd = 0;
        for (size_t a = 0; a < n; ++a) {
            memcpy(A + a * n, Kf + a * n, (a + 1) * sizeof *A);
            A[a * n + a] += noise + jitter;
            if (A[a * n + a] > maxd) maxd = A[a * n + a];
        }
        int info = 0;
        /* Row-major lower = column-major upper: LAPACK's U with K = U^T U is our L with K = L L^T. */
        dpotrf_("U", &ni, A, &ni, &info, 1);
        int ok = info == 0;
        if (ok) {
            double thr = (double)n * DBL_EPSILON * maxd;
            for (size_t i = 0; i < n && ok; ++i) {
                double l = A[i * n + i];
                if (!(l * l > thr) || !isfinite(l)) ok = 0;
            }
        }
        if (ok) {
            *jitter_out = jitter;
            return CGP_OK;
        }
        double next = jitter == 0 ? GP_JITTER_START * mean_diag : jitter * 10;
        if (!(mean_diag > 0) || max_jitter <= 0 || next > max_jitter * mean_diag * (1 + 1e-9))
            return cgp_fail(err, CGP_ERR_NOT_POSDEF,
                            "kernel matrix K + sigma^2 I is not positive definite (or too badly conditioned) "
                            "even with a diagonal jitter of %g (opts.max_jitter = %g relative)",
                            jitter, max_jitter);
        jitter = next;
    }
}

/* Ky^-1 from its row-major lower factor L (n <= GP_SMALL_INV): Li = L^-1, then W = Li^T Li, lower triangle.
 * OpenBLAS's dpotri starts its thread pool even at these sizes, which costs several times the arithmetic. */
static void small_inverse(size_t n, const double *L, double *Li, double *W) {
    for (size_t i = 0; i < n; ++i) {
        const double *li = L + i * n;
        const double inv = 1.0 / li[i];
        double *mi = Li + i * n;
        for (size_t j = 0; j < i; ++j) {
            double t = 0;
            for (size_t k = j; k < i; ++k) t += li[k] * Li[k * n + j];
            mi[j] = -t * inv;
        }
        mi[i] = inv;
    }
    for (size_t a = 0; a < n; ++a)
        for (size_t b = 0; b <= a; ++b) {
            double t = 0;
            for (size_t k = a; k < n; ++k) t += Li[k * n + a] * Li[k * n + b];
            W[a * n + b] = t;
        }
}

/* NLML (Eq. 1) at log-theta lt; grad (n_theta, wrt log theta) when non-NULL. Uses p's workspaces.
 * fixed_jitter >= 0: use exactly that jitter (no escalation); < 0: escalate as needed. */
static cgp_status eval_nlml(gp_problem *p, const double *lt, double fixed_jitter, double *f, double *grad,
                            cgp_error *err) {
    const size_t n = p->n, dout = p->d_out, nl = p->n_l;
    const int ni = (int)n, di = (int)dout;
    const double noise = p->learn_noise ? exp(lt[nl + 1]) : p->noise_fixed;
    build_kernel(p, lt);
    if (fixed_jitter >= 0) {
        for (size_t a = 0; a < n; ++a) {
            memcpy(p->A + a * n, p->Kf + a * n, (a + 1) * sizeof *p->A);
            p->A[a * n + a] += noise + fixed_jitter;
        }
        int info = 0;
        dpotrf_("U", &ni, p->A, &ni, &info, 1);
        if (info != 0)
            return cgp_fail(err, CGP_ERR_NOT_POSDEF, "theta: K + sigma^2 I is not positive definite");
        p->jitter = fixed_jitter;
    } else {
        CGP_TRY(factorise(n, p->Kf, noise, p->max_jitter, p->A, &p->jitter, err));
    }
    double logdet = 0;
    for (size_t i = 0; i < n; ++i) logdet += log(p->A[i * n + i]);
    logdet *= 2;
    /* alpha = Ky^-1 Y, column-major n x d_out: by the factor for a value, or by the explicit inverse (which
     * the gradient needs anyway, and a symmetric product is cheaper than two triangular solves). */
    int info = 0;
    if (!grad) {
        memcpy(p->alpha, p->Ycm, n * dout * sizeof *p->alpha);
        dpotrs_("U", &ni, &di, p->A, &ni, p->alpha, &ni, &info, 1);
        if (info != 0) return cgp_fail(err, CGP_ERR_INTERNAL, "dpotrs failed (info %d)", info);
    } else {
        if (n <= GP_SMALL_INV) {
            small_inverse(n, p->A, p->Li, p->W);
        } else {
            memcpy(p->W, p->A, n * n * sizeof *p->W);
            dpotri_("U", &ni, p->W, &ni, &info, 1);
            if (info != 0) return cgp_fail(err, CGP_ERR_NOT_POSDEF, "Ky is singular (dpotri info %d)", info);
        }
        const double one = 1.0, zero = 0.0;
        if (n <= GP_SMALL_INV) {
            /* dgemm stays single-threaded at these sizes (dsymm does not): mirror W first */
            for (size_t a = 0; a < n; ++a)
                for (size_t b = a + 1; b < n; ++b) p->W[a * n + b] = p->W[b * n + a];
            dgemm_("N", "N", &ni, &di, &ni, &one, p->W, &ni, p->Ycm, &ni, &zero, p->alpha, &ni, 1, 1);
        } else {
            dsymm_("L", "U", &ni, &di, &one, p->W, &ni, p->Ycm, &ni, &zero, p->alpha, &ni, 1, 1);
        }
    }
    double quad = 0;
    for (size_t i = 0; i < n * dout; ++i) quad += p->Ycm[i] * p->alpha[i];
    /* Eq. 1 summed over the D' output columns */
    *f = 0.5 * (double)dout * logdet + 0.5 * quad + 0.5 * (double)(n * dout) * GP_LOG_2PI;
    if (!grad) return CGP_OK;

    /* W = D' Ky^-1 - alpha alpha^T; d NLML / d p = 1/2 sum(W o dK/dp). */
    {
        const double dd = (double)dout;
        for (size_t a = 0; a < n; ++a)
            for (size_t b = 0; b <= a; ++b) p->W[a * n + b] *= dd;
        const double one = 1.0, minus = -1.0;
        if (n <= GP_SMALL_INV) /* the full product, single-threaded at these sizes, unlike dsyrk */
            dgemm_("N", "T", &ni, &ni, &di, &minus, p->alpha, &ni, p->alpha, &ni, &one, p->W, &ni, 1, 1);
        else
            dsyrk_("U", "N", &ni, &di, &minus, p->alpha, &ni, &one, p->W, &ni, 1, 1);
    }
    double g_mag = 0, g_noise = 0, g_iso = 0;
    for (size_t j = 0; j < nl; ++j) p->grad_l[j] = 0;
    const double *D2 = p->D2;
    const int matern = p->kernel == CGP_GP_KERNEL_MATERN52;
    for (size_t a = 0; a < n; ++a) {
        const double *wa = p->W + a * n, *ka = p->Kf + a * n, *ga = matern ? matern_dk_row(p->Kf, n, a) : NULL;
        g_noise += wa[a];
        g_mag += wa[a] * ka[a];
        for (size_t b = 0; b < a; ++b) {
            double wk = 2.0 * wa[b] * ka[b];
            g_mag += wk;
            /* d k / d log l = (this factor) x (a_j - b_j)^2 / l_j^2: k itself for the SE */
            const double wl = ga ? 2.0 * wa[b] * ga[b] : wk;
            if (D2) {
                g_iso += wl * D2[a * n + b];
            } else {
                const double *sa = p->S + a * p->d_in, *sb = p->S + b * p->d_in;
                for (size_t j = 0; j < nl; ++j) {
                    double t = sa[j] - sb[j];
                    p->grad_l[j] += wl * t * t;
                }
            }
        }
    }
    if (D2) {
        grad[0] = 0.5 * g_iso * exp(-2.0 * lt[0]);
    } else {
        for (size_t j = 0; j < nl; ++j) grad[j] = 0.5 * p->grad_l[j] * exp(-2.0 * lt[j]);
    }
    grad[nl] = 0.5 * g_mag;
    if (p->learn_noise) grad[nl + 1] = 0.5 * g_noise * noise;
    return CGP_OK;
}

/* ---- helpers for fit ---- */

static int cmp_double(const void *a, const void *b) {
    double x = *(const double *)a, y = *(const double *)b;
    return (x > y) - (x < y);
}

/* k-th smallest of v[0..m) (reorders v). */
static double select_kth(double *v, size_t m, size_t k) {
    size_t lo = 0, hi = m - 1;
    while (hi > lo + 16) {
        /* median of three pivot */
        size_t mid = lo + (hi - lo) / 2;
        double a = v[lo], b = v[mid], c = v[hi];
        double piv = (a < b) ? ((b < c) ? b : (a < c ? c : a)) : ((a < c) ? a : (b < c ? c : b));
        size_t i = lo, j = hi;
        while (i <= j) {
            while (v[i] < piv) ++i;
            while (v[j] > piv) --j;
            if (i <= j) {
                double t = v[i];
                v[i] = v[j];
                v[j] = t;
                ++i;
                if (j == 0) break;
                --j;
            }
        }
        if (k <= j) hi = j;
        else if (k >= i) lo = i;
        else return v[k];
    }
    qsort(v + lo, hi - lo + 1, sizeof *v, cmp_double);
    return v[k];
}

/* The median distance from np squared pairwise distances (reorders dist): the square root of their median, the
 * mean of the two middle ones' roots for an even count (as numpy.median of the distances); 1 when there are
 * none or they are all 0 (rows that coincide), so a length-scale taken from it is always usable. */
static double median_of_squared_distances(double *dist, size_t np) {
    double med = 0;
    if (np > 0) {
        med = select_kth(dist, np, np / 2);
        if (np % 2 == 0) {
            double lo = dist[0];
            for (size_t i = 1; i < np / 2; ++i)
                if (dist[i] > lo) lo = dist[i];
            med = 0.5 * (sqrt(lo) + sqrt(med));
        } else {
            med = sqrt(med);
        }
    }
    return (med > 0 && isfinite(med)) ? med : 1.0;
}

cgp_status cgp_gp_median_distance(size_t n, const double *X, size_t d, const cgp_allocator *allocator,
                                  double *median, cgp_error *err) {
    CGP_CHECK_NOT_NULL(err, median, "median");
    *median = NAN;
    if (d == 0) return cgp_fail(err, CGP_ERR_INVALID_ARG, "d: must be >= 1");
    size_t nx, np = 0;
    cgp_status st;
    if ((st = cgp_check_mul(n, d, &nx, "X", err))) return st;
    if (n > 1 && (st = cgp_check_mul(n, n - 1, &np, "the row pairs", err))) return st;
    np /= 2; /* n (n - 1) / 2 pairs */
    if (n && !X) return cgp_fail(err, CGP_ERR_INVALID_ARG, "X: NULL with n = %zu rows", n);
    if ((st = cgp_check_finite(X, nx, "X", err))) return st;
    cgp_allocator a = cgp_allocator_or_default(allocator);
    double *dist = np ? cgp_alloc_array(&a, np, sizeof *dist) : NULL;
    if (np && !dist)
        return cgp_fail(err, CGP_ERR_OUT_OF_MEMORY, "cgp_gp_median_distance: out of memory (%zu pairs)", np);
    size_t k = 0;
    for (size_t i = 0; i < n; ++i)
        for (size_t j = 0; j < i; ++j) {
            double r = 0;
            for (size_t c = 0; c < d; ++c) {
                double t = X[i * d + c] - X[j * d + c];
                r += t * t;
            }
            dist[k++] = r;
        }
    *median = median_of_squared_distances(dist, np);
    cgp_free(&a, dist);
    return CGP_OK;
}

typedef struct gp_opt_ctx {
    gp_problem *p;
    size_t n_theta;
    int nonfinite_run; /* consecutive evaluations without a finite likelihood */
    /* progress: evaluations done / the fit's evaluation budget (every run's max_evals), asked after each */
    cgp_progress_fn progress;
    void *progress_user;
    double evals_before, evals_total; /* budget of the finished runs; of all runs */
    int cancelled;
} gp_opt_ctx;

/* The fit's objective for the minimiser (cgp_gp_minimizer): the NLML and its gradient in log theta. */
static double fit_objective(const double *x, double *grad, void *data, int *stop) {
    gp_opt_ctx *c = data;
    gp_problem *p = c->p;
    const size_t nx = c->n_theta;
    double f = HUGE_VAL;
    ++p->evals;
    if (eval_nlml(p, x, -1.0, &f, grad, NULL) != CGP_OK || !isfinite(f)) {
        if (grad)
            for (size_t i = 0; i < nx; ++i) grad[i] = 0;
        /* a flat, infinite objective gives L-BFGS nothing to follow: stop the run rather than let its line
         * search spin (the best finite point so far, if any, is kept) */
        if (++c->nonfinite_run >= GP_MAX_NONFINITE_EVALS) *stop = 1;
        return HUGE_VAL;
    }
    c->nonfinite_run = 0;
    if (grad)
        for (size_t i = 0; i < nx; ++i)
            if (!isfinite(grad[i])) grad[i] = 0;
    if (f < p->best_f) {
        p->best_f = f;
        memcpy(p->best_x, x, nx * sizeof *x);
    }
    if (c->progress) { /* after the evaluation's bookkeeping: a cancel keeps nothing of the run anyway */
        /* of evals_total + 1: the final factorisation is the last step, reported as exactly 1 */
        double done = fmin(c->evals_before + (double)p->evals, c->evals_total);
        if (c->progress(c->progress_user, done / (c->evals_total + 1.0))) {
            c->cancelled = 1;
            *stop = 1;
        }
    }
    return f;
}

static cgp_status check_theta(const double *theta, size_t nt, const char *name, cgp_error *err) {
    CGP_TRY(cgp_check_finite(theta, nt, name, err));
    for (size_t i = 0; i < nt; ++i)
        if (!(theta[i] > 0))
            return cgp_fail(err, CGP_ERR_INVALID_ARG, "%s[%zu] = %g: hyper-parameters must be > 0", name, i,
                            theta[i]);
    return CGP_OK;
}

/* ---- fit ---- */

/* The fit in named steps: the workspace (fit_ws_alloc, one block), the regressed targets and the model arrays
 * (fit_model_alloc), the squared distances and their median (distance_median), the likelihood problem on all
 * frames (problem_init) and on an evenly spaced subset for the coarse runs (subset_problem), the multi-start
 * search (optimise_theta), and the final factorisation stored in the handle (store_fit). */

typedef struct fit_ws {
    double *D2, *Ycm, *A, *alpha_cm, *Kf, *W, *Li, *grad_l, *best_x, *dist;
    double *lt, *lb, *ub, *x0; /* nt each: the chosen log theta, bounds, a start */
    double *sub;               /* the subset problem's arrays (NULL without one) */
    void *block;
} fit_ws;

/* Doubles of the subset problem of m frames (see subset_problem). */
static size_t subset_doubles(size_t m, size_t d_in, size_t d_out, size_t nt) {
    return m * d_in + m * d_out + 5 * m * m + m * d_out + d_in + nt;
}

/* Everything the fit needs beyond the model, zeroed, from one allocation. */
static int fit_ws_alloc(const cgp_allocator *al, size_t n, size_t d_in, size_t d_out, size_t nt, int with_subset,
                        fit_ws *w) {
    memset(w, 0, sizeof *w);
    const size_t nn = n * n, m = GP_SUBSET_N;
    const size_t sizes[] = {nn, n * d_out, nn, n * d_out, nn, nn, n <= GP_SMALL_INV ? nn : 0, d_in, nt,
                            n * (n - 1) / 2 + 1, 4 * nt, with_subset ? subset_doubles(m, d_in, d_out, nt) : 0};
    double **dst[] = {&w->D2, &w->Ycm, &w->A, &w->alpha_cm, &w->Kf, &w->W, &w->Li, &w->grad_l, &w->best_x,
                      &w->dist, &w->lt, &w->sub};
    size_t total = 0;
    for (size_t i = 0; i < sizeof sizes / sizeof sizes[0]; ++i) {
        if (sizes[i] > (SIZE_MAX / sizeof(double)) - total) return 0;
        total += sizes[i];
    }
    double *base = cgp_calloc_array(al, total, sizeof(double));
    if (!base) return 0;
    w->block = base;
    for (size_t i = 0, at = 0; i < sizeof sizes / sizeof sizes[0]; ++i) {
        *dst[i] = sizes[i] ? base + at : NULL;
        at += sizes[i];
    }
    w->lb = w->lt + nt;
    w->ub = w->lt + 2 * nt;
    w->x0 = w->lt + 3 * nt;
    return 1;
}

/* The arrays the fitted handle will own (swapped in by store_fit), with S and the regressed targets
 * Y = T - m(S) filled in. */
static int fit_model_alloc(const cgp_gp *gp, size_t n, size_t d_in, const double *S, size_t d_out, const double *T,
                           size_t nt, cgp_gp *nw) {
    const cgp_allocator *al = &gp->alloc;
    memset(nw, 0, sizeof *nw);
    nw->S = cgp_alloc_array(al, n * d_in, sizeof(double));
    nw->tables = cgp_alloc_array(al, predict_table_doubles(n, d_in, d_out), sizeof(double));
    nw->alpha = cgp_alloc_array(al, n * d_out, sizeof(double));
    nw->Lt = cgp_calloc_array(al, n * n, sizeof(double));
    nw->theta = cgp_alloc_array(al, nt, sizeof(double));
    nw->inv_l2 = cgp_alloc_array(al, d_in, sizeof(double));
    nw->Y = cgp_alloc_array(al, n * d_out, sizeof(double));
    if (!nw->S || !nw->tables || !nw->alpha || !nw->Lt || !nw->theta || !nw->inv_l2 || !nw->Y) return 0;
    memcpy(nw->S, S, n * d_in * sizeof(double));
    for (size_t i = 0; i < n * d_out; ++i) nw->Y[i] = T[i] - (gp->opts.mean == CGP_GP_MEAN_IDENTITY ? S[i] : 0.0);
    return 1;
}

/* Squared distances of the rows of S (lower triangle of D2) and the median distance (the length-scale unit;
 * 1 when there is none). dist: n (n - 1) / 2 doubles of scratch. */
static double distance_median(const double *S, size_t n, size_t d_in, double *D2, double *dist) {
    size_t np = 0;
    for (size_t a = 0; a < n; ++a) {
        D2[a * n + a] = 0;
        for (size_t b = 0; b < a; ++b) {
            double r = 0;
            for (size_t j = 0; j < d_in; ++j) {
                double t = S[a * d_in + j] - S[b * d_in + j];
                r += t * t;
            }
            D2[a * n + b] = r;
            dist[np++] = r;
        }
    }
    return median_of_squared_distances(dist, np);
}

/* The mean squared regressed target (floored at 1e-12): the scale of theta2's bounds and start. */
static double target_power(const double *Y, size_t count) {
    double s2 = 0;
    for (size_t i = 0; i < count; ++i) s2 += Y[i] * Y[i];
    s2 /= (double)count;
    return s2 > 1e-12 ? s2 : 1e-12;
}

static void problem_init(const cgp_gp *gp, const cgp_gp *nw, size_t n, size_t d_in, size_t d_out, fit_ws *w,
                         gp_problem *p) {
    const int ard = gp->opts.ard != 0;
    memset(p, 0, sizeof *p);
    p->n = n;
    p->d_in = d_in;
    p->d_out = d_out;
    p->n_l = ard ? d_in : 1;
    p->learn_noise = gp->opts.learn_noise != 0;
    p->noise_fixed = gp->opts.noise;
    p->kernel = gp->opts.kernel;
    p->max_jitter = gp->opts.max_jitter;
    p->S = nw->S;
    for (size_t i = 0; i < n; ++i)
        for (size_t j = 0; j < d_out; ++j) w->Ycm[j * n + i] = nw->Y[i * d_out + j];
    p->Ycm = w->Ycm;
    p->D2 = ard ? NULL : w->D2;
    p->A = w->A;
    p->alpha = w->alpha_cm;
    p->Kf = w->Kf;
    p->W = w->W;
    p->Li = w->Li;
    p->grad_l = w->grad_l;
    p->best_x = w->best_x;
}

/* GP_SUBSET_N evenly spaced training frames for the coarse runs (cheaper by (n / GP_SUBSET_N)^3); the
 * polishing run uses all of them. */
static void subset_problem(const gp_problem *p, const double *D2, double *buf, int ard, gp_problem *q) {
    const size_t m = GP_SUBSET_N, n = p->n, d_in = p->d_in, d_out = p->d_out;
    double *Sq = buf, *Yq = Sq + m * d_in, *D2q = Yq + m * d_out;
    *q = *p;
    q->n = m;
    q->S = Sq;
    q->Ycm = Yq;
    q->D2 = ard ? NULL : D2q;
    q->Kf = D2q + m * m;
    q->A = q->Kf + m * m;
    q->W = q->A + m * m;
    q->Li = m <= GP_SMALL_INV ? q->W + m * m : NULL;
    q->alpha = q->W + 2 * m * m;
    q->grad_l = q->alpha + m * d_out;
    q->best_x = q->grad_l + d_in;
    for (size_t i = 0; i < m; ++i) {
        const size_t r = i * n / m;
        memcpy(Sq + i * d_in, p->S + r * d_in, d_in * sizeof(double));
        for (size_t j = 0; j < d_out; ++j) Yq[j * m + i] = p->Ycm[j * n + r];
        for (size_t k = 0; k <= i; ++k) {
            const size_t c = k * n / m;
            D2q[i * m + k] = D2[r * n + c];
        }
    }
}

/* The maximum-likelihood search (Eq. 1) in log theta within bounds scaled by the median distance med and
 * the target power s2. Two phases: with several starts, a coarse L-BFGS run (at most GP_COARSE_EVALS
 * evaluations, on the subset q when given) from each; then the best point (or the single start) is polished
 * on all the data with tight tolerances, at most opts.max_iter evaluations. The answer goes to w->lt. */
static cgp_status optimise_theta(const cgp_gp *gp, gp_problem *p, gp_problem *q, const double *theta, double med,
                                 double s2, size_t nt, fit_ws *w, cgp_gp_minimizer minimize, cgp_error *err) {
    const size_t nl = p->n_l;
    double *lt = w->lt, *lb = w->lb, *ub = w->ub, *x0 = w->x0;
    double lmin = gp->opts.min_lengthscale_rel > 1e-6 ? gp->opts.min_lengthscale_rel : 1e-6;
    for (size_t j = 0; j < nl; ++j) { /* bounds in log space (see cgp.h) */
        lb[j] = log(lmin * med);
        ub[j] = log(1e3 * med);
    }
    lb[nl] = log(1e-8 * s2);
    ub[nl] = log(1e8 * s2);
    if (p->learn_noise) {
        lb[nl + 1] = log(1e-8 * s2);
        ub[nl + 1] = log(1e2 * s2);
    }
    const int starts = theta ? 1 : gp->opts.n_starts;
    gp_opt_ctx ctx = {p, nt, 0, gp->progress, gp->progress_user, 0.0, 0.0, 0};
    {   /* the evaluation budget of every run below: `starts` coarse runs (when more than one), then the polish */
        const int coarse = gp->opts.max_iter < GP_COARSE_EVALS ? gp->opts.max_iter : GP_COARSE_EVALS;
        ctx.evals_total = (starts > 1 ? (double)starts * coarse : 0.0) + gp->opts.max_iter;
    }
    cgp_lbfgs_opts lo = {lb, ub, 1, 0.0, 0.0, 0};
    double overall_best = HUGE_VAL, coarse_best = HUGE_VAL;
    for (int s = 0; s <= starts; ++s) {
        const int polish = s == starts;
        if (polish) {
            if (starts > 1 && !isfinite(overall_best)) break;
            memcpy(x0, lt, nt * sizeof *x0);
        } else {
            if (theta) {
                for (size_t i = 0; i < nt; ++i) x0[i] = log(theta[i]);
            } else {
                /* length-scale multiples 1, 2, 0.5, 4, 0.25, ... of the median distance */
                double c = (s == 0) ? 1.0 : ((s % 2) ? pow(2.0, (s + 1) / 2) : pow(0.5, s / 2));
                for (size_t j = 0; j < nl; ++j) x0[j] = log(c * med);
                x0[nl] = log(s2);
                if (p->learn_noise) x0[nl + 1] = log(gp->opts.noise);
            }
            for (size_t i = 0; i < nt; ++i) x0[i] = fmin(fmax(x0[i], lb[i]), ub[i]);
            if (starts == 1) { /* a single start goes straight to the tight run */
                memcpy(lt, x0, nt * sizeof *lt);
                continue;
            }
        }
        gp_problem *cur = (polish || !q) ? p : q;
        ctx.p = cur;
        if (polish) { /* the polished point replaces the coarse one (kept if polishing finds nothing finite) */
            coarse_best = overall_best;
            overall_best = HUGE_VAL;
        }
        lo.max_evals = polish ? gp->opts.max_iter
                              : (gp->opts.max_iter < GP_COARSE_EVALS ? gp->opts.max_iter : GP_COARSE_EVALS);
        lo.ftol_rel = polish ? 1e-12 : 1e-4;
        lo.xtol_rel = polish ? 1e-10 : 1e-3;
        cur->best_f = HUGE_VAL;
        cur->evals = 0;
        ctx.nonfinite_run = 0;
        cgp_lbfgs_result rr;
        CGP_TRY(minimize(nt, x0, fit_objective, &ctx, &lo, &gp->alloc, &rr, err));
        if (ctx.cancelled)
            return cgp_fail(err, CGP_ERR_CANCELLED,
                            "cgp_gp_fit: cancelled by the progress callback after %.0f of at most %.0f likelihood "
                            "evaluations", ctx.evals_before + cur->evals, ctx.evals_total);
        ctx.evals_before += lo.max_evals;
#ifdef CGP_GP_TRACE
        fprintf(stderr, "start %d stop %d evals %d best %.12g ls %g\n", s, (int)rr.reason, cur->evals, cur->best_f,
                exp(cur->best_x[0]));
#endif
        /* a run may end on a line-search stall or its evaluation budget; the best point evaluated so far is
         * still a valid answer, so keep it whatever the reason. */
        if (cur->best_f < overall_best) {
            overall_best = cur->best_f;
            memcpy(lt, cur->best_x, nt * sizeof *lt);
        }
    }
    if (!isfinite(overall_best)) overall_best = coarse_best;
    if (!isfinite(overall_best))
        return cgp_fail(err, CGP_ERR_NO_CONVERGENCE,
                        "cgp_gp_fit: no start gave a finite likelihood (check the scale of S and T)");
    return CGP_OK;
}

/* The fit at the chosen theta into nw (prediction layouts: alpha row-major, L by columns; the cross-kernel
 * tables are made once in data units by prepare_predict, from cgp_gp_fit), then
 * swapped into the handle (its previous fit freed). p: evaluated at theta, so its factor and alpha are current. */
static void store_fit(cgp_gp *gp, cgp_gp *nw, const gp_problem *p, const double *theta_nat) {
    const size_t n = p->n, d_in = p->d_in, d_out = p->d_out, nl = p->n_l, nt = cgp_gp_n_theta(gp, d_in);
    const int ard = gp->opts.ard != 0;
    for (size_t i = 0; i < nt; ++i) nw->theta[i] = theta_nat[i];
    for (size_t j = 0; j < d_in; ++j) nw->inv_l2[j] = 1.0 / (nw->theta[ard ? j : 0] * nw->theta[ard ? j : 0]);
    nw->theta2 = nw->theta[nl];
    nw->noise = p->learn_noise ? nw->theta[nl + 1] : gp->opts.noise;
    nw->jitter = p->jitter;
    for (size_t i = 0; i < n; ++i)
        for (size_t j = 0; j < d_out; ++j) nw->alpha[i * d_out + j] = p->alpha[j * n + i];
    for (size_t i = 0; i < n; ++i)
        for (size_t j = 0; j <= i; ++j) nw->Lt[i * n + j] = i == j ? 1.0 / p->A[i * n + i] : p->A[i * n + j];
    free_fit(&gp->alloc, gp);
    gp->S = nw->S;
    gp->Y = nw->Y;
    gp->tables = nw->tables;
    gp->alpha = nw->alpha;
    gp->Lt = nw->Lt;
    gp->theta = nw->theta;
    gp->inv_l2 = nw->inv_l2;
    gp->n = n;
    gp->d_in = d_in;
    gp->d_out = d_out;
    gp->n_theta = nt;
    gp->theta2 = nw->theta2;
    gp->noise = nw->noise;
    gp->jitter = nw->jitter;
    gp->fitted = 1;
    memset(nw, 0, sizeof *nw);
}

/* The maximum-likelihood fit proper, on data already divided by the length scale L (so that every constant
 * and tolerance below is unit-free); theta, when given, is in the same units. Arguments are validated by
 * cgp_gp_fit. On success the handle holds the fit in those normalised units (see rescale_fit). */
static cgp_status fit_normalised(cgp_gp *gp, size_t n, size_t d_in, const double *S, size_t d_out, const double *T,
                                 const double *theta, int optimize, cgp_gp_minimizer minimize, cgp_error *err) {
    const size_t nt = cgp_gp_n_theta(gp, d_in);
    const int use_subset = optimize && (theta ? 1 : gp->opts.n_starts) > 1 && n > GP_SUBSET_N;
    cgp_gp nw;
    fit_ws w;
    memset(&nw, 0, sizeof nw); /* free_fit below frees whatever fit_model_alloc got */
    cgp_status st = CGP_OK;
    if (!fit_ws_alloc(&gp->alloc, n, d_in, d_out, nt, use_subset, &w) ||
        !fit_model_alloc(gp, n, d_in, S, d_out, T, nt, &nw)) {
        st = cgp_fail(err, CGP_ERR_OUT_OF_MEMORY, "cgp_gp_fit: out of memory (n = %zu)", n);
        goto done;
    }
    double med = distance_median(S, n, d_in, w.D2, w.dist), s2 = target_power(nw.Y, n * d_out);
    gp_problem p, q;
    problem_init(gp, &nw, n, d_in, d_out, &w, &p);
    if (use_subset) subset_problem(&p, w.D2, w.sub, gp->opts.ard != 0, &q);
    if (!optimize) {
        for (size_t i = 0; i < nt; ++i) w.lt[i] = log(theta[i]);
    } else {
        st = optimise_theta(gp, &p, use_subset ? &q : NULL, theta, med, s2, nt, &w, minimize, err);
        if (st != CGP_OK) goto done;
    }
    /* final factorisation and alpha at the chosen theta */
    double f = 0;
    st = eval_nlml(&p, w.lt, -1.0, &f, NULL, err);
    if (st == CGP_OK && !isfinite(f)) st = cgp_fail(err, CGP_ERR_NOT_POSDEF, "theta: the likelihood is not finite");
    if (st != CGP_OK) goto done;
    for (size_t i = 0; i < nt; ++i) w.x0[i] = optimize ? exp(w.lt[i]) : theta[i]; /* x0: free by now */
    if (gp->progress && gp->progress(gp->progress_user, 1.0)) { /* the last chance to keep the previous fit */
        st = cgp_fail(err, CGP_ERR_CANCELLED, "cgp_gp_fit: cancelled by the progress callback at the end");
        goto done;
    }
    store_fit(gp, &nw, &p, w.x0);
    cgp_ok(err);
done:
    free_fit(&gp->alloc, &nw);
    cgp_free(&gp->alloc, w.block);
    return st;
}

/* RMS of the rows' distance from their mean, sqrt(mean_i |A_i - mean(A)|^2), or with centre = 0 the rows' RMS
 * norm; computed on A / max|A| so that values near the double range do not overflow when squared. */
static double rms_row_spread(const double *A, size_t n, size_t d, int centre) {
    double mx = 0.0;
    for (size_t i = 0; i < n * d; ++i) mx = fmax(mx, fabs(A[i]));
    if (!(mx > 0.0)) return 0.0;
    double acc = 0.0;
    for (size_t j = 0; j < d; ++j) {
        double mean = 0.0;
        if (centre) {
            for (size_t i = 0; i < n; ++i) mean += A[i * d + j] / mx;
            mean /= (double)n;
        }
        for (size_t i = 0; i < n; ++i) {
            double t = A[i * d + j] / mx - mean;
            acc += t * t;
        }
    }
    return mx * sqrt(acc / (double)n);
}

/* The length scale L of a fit: opts.length_scale, else the spread of the training inputs (their rows' RMS
 * distance from their mean), else their RMS norm, else that of T, else 1. Every input length is divided by it
 * before the fit, which makes the fit unit-free: S and T scaled by s give theta scaled by (s, s^2, s^2). */
static double fit_length_scale(const cgp_gp *gp, size_t n, size_t d_in, const double *S, size_t d_out,
                               const double *T) {
    if (gp->opts.length_scale > 0) return gp->opts.length_scale;
    double L = n > 1 ? rms_row_spread(S, n, d_in, 1) : 0.0;
    if (!(L > 0) || !isfinite(L)) L = rms_row_spread(S, n, d_in, 0);
    if (!(L > 0) || !isfinite(L)) L = rms_row_spread(T, n, d_out, 0);
    return L > 0 && isfinite(L) ? L : 1.0;
}

/* Turns a fit made on S / L, T / L into the same model in data units: lengths x L, variances x L^2, so that
 * prediction needs no rescaling. S is taken from the caller's data as given. */
static void rescale_fit(cgp_gp *gp, double L, const double *S) {
    const size_t n = gp->n, d_in = gp->d_in, d_out = gp->d_out, nl = gp->opts.ard ? d_in : 1;
    const double L2 = L * L;
    memcpy(gp->S, S, n * d_in * sizeof(double));
    for (size_t i = 0; i < n * d_out; ++i) {
        gp->Y[i] *= L;     /* Y = T - m(S) */
        gp->alpha[i] /= L; /* Ky^-1 Y: Ky ~ L^2, Y ~ L */
    }
    for (size_t i = 0; i < n; ++i) {
        for (size_t j = 0; j < i; ++j) gp->Lt[i * n + j] *= L; /* chol(Ky) ~ L */
        gp->Lt[i * n + i] /= L;                                /* stored as 1 / L(i, i) */
    }
    for (size_t j = 0; j < nl; ++j) gp->theta[j] *= L;
    for (size_t j = nl; j < gp->n_theta; ++j) gp->theta[j] *= L2; /* theta2, and sigma^2 when learnt */
    /* as cgp_gp_read computes them, so that a saved model predicts bit-identically */
    for (size_t j = 0; j < d_in; ++j) gp->inv_l2[j] = 1.0 / (gp->theta[gp->opts.ard ? j : 0] * gp->theta[gp->opts.ard ? j : 0]);
    gp->theta2 *= L2;
    gp->noise *= L2;
    gp->jitter *= L2;
    gp->length_scale = L;
}

cgp_status cgp_gp_set_progress(cgp_gp *gp, cgp_progress_fn progress, void *user, cgp_error *err) {
    CGP_CHECK_NOT_NULL(err, gp, "gp");
    gp->progress = progress;
    gp->progress_user = progress ? user : NULL;
    cgp_ok(err);
    return CGP_OK;
}

cgp_status cgp_gp_fit(cgp_gp *gp, size_t n, size_t d_in, const double *S, size_t d_out, const double *T,
                      const double *theta, int optimize, cgp_error *err) {
    return cgp_gp_fit_with(gp, n, d_in, S, d_out, T, theta, optimize, cgp_lbfgs_minimize, err);
}

cgp_status cgp_gp_fit_with(cgp_gp *gp, size_t n, size_t d_in, const double *S, size_t d_out, const double *T,
                           const double *theta, int optimize, cgp_gp_minimizer minimize, cgp_error *err) {
    CGP_CHECK_NOT_NULL(err, gp, "gp");
    CGP_CHECK_NOT_NULL(err, minimize, "minimize");
    CGP_CHECK_NOT_NULL(err, S, "S");
    CGP_CHECK_NOT_NULL(err, T, "T");
    if (n == 0) return cgp_fail(err, CGP_ERR_INVALID_ARG, "S: need at least one training frame (n = 0)");
    if (d_in == 0) return cgp_fail(err, CGP_ERR_INVALID_ARG, "S: d_in must be >= 1");
    if (d_out == 0) return cgp_fail(err, CGP_ERR_INVALID_ARG, "T: d_out must be >= 1");
    if (gp->opts.mean == CGP_GP_MEAN_IDENTITY && d_out != d_in)
        return cgp_fail(err, CGP_ERR_INVALID_ARG,
                        "T: d_out = %zu must equal d_in = %zu with the identity mean", d_out, d_in);
    if (n > (size_t)INT32_MAX || d_in > (size_t)INT32_MAX || d_out > (size_t)INT32_MAX)
        return cgp_fail(err, CGP_ERR_INVALID_ARG, "S, T: sizes too large");
    size_t tmp;
    CGP_TRY(cgp_check_mul(n, d_in, &tmp, "S", err));
    CGP_TRY(cgp_check_mul(n, d_out, &tmp, "T", err));
    CGP_TRY(cgp_check_mul(n, n * sizeof(double), &tmp, "kernel matrix", err));
    CGP_TRY(cgp_check_finite_rows(S, n, d_in, 1, 0, "S", "feature", err));
    CGP_TRY(cgp_check_finite_rows(T, n, d_out, 1, 0, "T", "feature", err));
    const size_t nt = cgp_gp_n_theta(gp, d_in);
    if (theta) CGP_TRY(check_theta(theta, nt, "theta", err));
    else if (!optimize)
        return cgp_fail(err, CGP_ERR_INVALID_ARG, "theta must not be NULL when optimize is 0");

    /* Step 1: divide every length by L (theta: length-scales by L, variances by L^2). */
    const double L = fit_length_scale(gp, n, d_in, S, d_out, T), L2 = L * L;
    if (!(L >= GP_MIN_LENGTH_SCALE && L <= GP_MAX_LENGTH_SCALE))
        return cgp_fail(err, CGP_ERR_INVALID_ARG,
                        "S, T: their length scale %g is outside [%g, %g]: the fitted variances (~L^2) would leave the "
                        "double range; express the data in another unit", L, GP_MIN_LENGTH_SCALE, GP_MAX_LENGTH_SCALE);
    const size_t nl = gp->opts.ard ? d_in : 1;
    const cgp_allocator *al = &gp->alloc;
    double *Sn = cgp_alloc_array(al, n * d_in, sizeof(double));
    double *Tn = cgp_alloc_array(al, n * d_out, sizeof(double));
    double *thn = theta ? cgp_alloc_array(al, nt, sizeof(double)) : NULL;
    cgp_status st = CGP_OK;
    if (!Sn || !Tn || (theta && !thn)) {
        st = cgp_fail(err, CGP_ERR_OUT_OF_MEMORY, "cgp_gp_fit: out of memory (n = %zu)", n);
        goto done;
    }
    for (size_t i = 0; i < n * d_in; ++i) Sn[i] = S[i] / L;
    for (size_t i = 0; i < n * d_out; ++i) Tn[i] = T[i] / L;
    if (theta) {
        for (size_t j = 0; j < nt; ++j) thn[j] = theta[j] / (j < nl ? L : L2);
        if (check_theta(thn, nt, "theta / length_scale", err) != CGP_OK) {
            st = cgp_fail(err, CGP_ERR_INVALID_ARG, "theta: out of range once divided by the length scale %g", L);
            goto done;
        }
    }
    /* Step 2: the fit on unit-free data; step 3: back to data units. */
    st = fit_normalised(gp, n, d_in, Sn, d_out, Tn, thn, optimize, minimize, err);
    if (st == CGP_OK) {
        rescale_fit(gp, L, S);
        if (!optimize) { /* keep the caller's theta exactly, not theta / L * L */
            memcpy(gp->theta, theta, nt * sizeof *theta);
            for (size_t j = 0; j < d_in; ++j) gp->inv_l2[j] = 1.0 / (theta[gp->opts.ard ? j : 0] * theta[gp->opts.ard ? j : 0]);
            gp->theta2 = theta[nl];
            if (gp->opts.learn_noise) gp->noise = theta[nl + 1];
        }
        prepare_predict(gp);
    }
done:
    cgp_free(al, Sn);
    cgp_free(al, Tn);
    cgp_free(al, thn);
    return st;
}

/* ---- NLML of a fitted model ---- */

cgp_status cgp_gp_nlml(const cgp_gp *gp, const double *theta, double *value, double *grad, cgp_error *err) {
    CGP_CHECK_NOT_NULL(err, gp, "gp");
    CGP_CHECK_NOT_NULL(err, value, "value");
    if (!gp->fitted) return cgp_fail(err, CGP_ERR_BAD_STATE, "gp: not fitted (call cgp_gp_fit first)");
    const size_t n = gp->n, nt = gp->n_theta, d_in = gp->d_in, d_out = gp->d_out;
    const int ard = gp->opts.ard != 0;
    if (theta) CGP_TRY(check_theta(theta, nt, "theta", err));
    const cgp_allocator *al = &gp->alloc;
    gp_problem p;
    memset(&p, 0, sizeof p);
    double *D2 = ard ? NULL : cgp_alloc_array(al, n * n, sizeof(double));
    double *lt = cgp_alloc_array(al, nt, sizeof(double));
    double *Ycm = cgp_alloc_array(al, n * d_out, sizeof(double));
    double *g = cgp_alloc_array(al, nt, sizeof(double));
    p.Kf = cgp_calloc_array(al, n * n, sizeof(double));
    p.A = cgp_calloc_array(al, n * n, sizeof(double));
    p.W = grad ? cgp_calloc_array(al, n * n, sizeof(double)) : NULL;
    p.Li = grad && n <= GP_SMALL_INV ? cgp_calloc_array(al, n * n, sizeof(double)) : NULL;
    p.alpha = cgp_alloc_array(al, n * d_out, sizeof(double));
    p.grad_l = cgp_alloc_array(al, d_in, sizeof(double));
    cgp_status st = CGP_OK;
    if ((!ard && !D2) || !lt || !Ycm || !g || !p.Kf || !p.A || (grad && !p.W) ||
        (grad && n <= GP_SMALL_INV && !p.Li) || !p.alpha || !p.grad_l) {
        st = cgp_fail(err, CGP_ERR_OUT_OF_MEMORY, "cgp_gp_nlml: out of memory (n = %zu)", n);
        goto done;
    }
    if (D2)
        for (size_t a = 0; a < n; ++a)
            for (size_t b = 0; b <= a; ++b) {
                double r = 0;
                for (size_t j = 0; j < d_in; ++j) {
                    double t = gp->S[a * d_in + j] - gp->S[b * d_in + j];
                    r += t * t;
                }
                D2[a * n + b] = r;
            }
    p.n = n;
    p.d_in = d_in;
    p.d_out = d_out;
    p.n_l = ard ? d_in : 1;
    p.learn_noise = gp->opts.learn_noise != 0;
    p.noise_fixed = gp->noise;
    p.kernel = gp->opts.kernel;
    p.max_jitter = gp->opts.max_jitter;
    p.S = gp->S;
    for (size_t i = 0; i < n; ++i)
        for (size_t j = 0; j < d_out; ++j) Ycm[j * n + i] = gp->Y[i * d_out + j];
    p.Ycm = Ycm;
    p.D2 = D2;
    for (size_t i = 0; i < nt; ++i) lt[i] = log(theta ? theta[i] : gp->theta[i]);
    st = eval_nlml(&p, lt, gp->jitter, value, grad ? g : NULL, err);
    if (st == CGP_OK) {
        if (grad) memcpy(grad, g, nt * sizeof *g);
        cgp_ok(err);
    }
done:
    cgp_free(al, D2);
    cgp_free(al, Ycm);
    cgp_free(al, lt);
    cgp_free(al, g);
    cgp_free(al, p.Kf);
    cgp_free(al, p.A);
    cgp_free(al, p.W);
    cgp_free(al, p.Li);
    cgp_free(al, p.alpha);
    cgp_free(al, p.grad_l);
    return st;
}

#endif /* !CGP_RUNTIME: the fit */

/* ---- prediction (Eq. 3) ---- */

/* the small fixed loops of the kernels (frames of a block, vectors of a chunk): unrolled, so that their
 * accumulators stay in registers */
#if defined(__clang__)
#define GP_UNROLL _Pragma("clang loop unroll(full)")
#elif defined(__GNUC__)
#define GP_UNROLL _Pragma("GCC unroll 8")
#else
#define GP_UNROLL
#endif
#if defined(__GNUC__)
#define GP_INLINE __attribute__((always_inline)) inline
#define GP_NOINLINE __attribute__((noinline))
#else
#define GP_INLINE inline
#define GP_NOINLINE
#endif
/* The Matern kernel's passes over k* (gp_predict_kernel.h): out of line, and cold in the engine runtime, so built for
 * size there (the library must stay within its 200 KB; the SE, the default, stays the path it is optimised for) */
#if CGP_RUNTIME
#define GP_MATERN_K CGP_COLD GP_NOINLINE
#else
#define GP_MATERN_K GP_NOINLINE
#endif

/* Predict runs in blocks of GP_BLOCK_FRAMES frames (the batch) or one frame (a batch's last few, the per-frame
 * call, the engine runtime). Every frame's numbers come from its own data by the same operations in the same
 * order whatever the block, the thread or the executor: the kernels vectorise along the training side (training
 * frames, outputs, rows of L^-1), never across frames or along a sum, and a block only shares the tables' loads
 * between its frames. Sums run in order, except |x - c|^2_h and |L^-1 k*|^2, which run in four lanes (fixed
 * by the index modulo 4) added as (0 + 1) + (2 + 3) at the end. */
#define GP_BLOCK_FRAMES 4

/* The kernels, in gp_predict_kernel.h: on x86-64 with GCC a copy compiled for AVX2 as well as the portable one,
 * chosen per model at prepare_predict (cpuid); both give the same bits (no FMA contraction in either). The
 * engine runtime (200 KB stripped at most) keeps only the portable one-frame kernel: its editor predicts a frame
 * at a time. */
#if GP_HAVE_AVX2
#pragma GCC push_options
#pragma GCC target("avx2")
#define GP_WIDE 1
#define GP_K(name) name##_avx2
#include "gp_predict_kernel.h"
#undef GP_K
#undef GP_WIDE
#pragma GCC pop_options
#endif
#define GP_WIDE 0
#define GP_K(name) name##_portable
#include "gp_predict_kernel.h"
#undef GP_K
#undef GP_WIDE

static void predict_one(const cgp_gp *gp, const double *x, double *u, double *v, double *k) {
#if GP_HAVE_AVX2
    if (gp->predict_avx2) {
        predict_one_avx2(gp, x, u, v, k);
        return;
    }
#endif
    predict_one_portable(gp, x, u, v, k);
}
#if !CGP_RUNTIME
static void predict_four(const cgp_gp *gp, const double *X, double *const *u_rows, double *v, double *xc,
                         double *k) {
#if GP_HAVE_AVX2
    if (gp->predict_avx2) {
        predict_four_avx2(gp, X, u_rows, v, xc, k);
        return;
    }
#endif
    predict_four_portable(gp, X, u_rows, v, xc, k);
}
#endif

void cgp_gp_use_portable_predict(cgp_gp *gp) {
    if (gp) gp->predict_avx2 = 0;
}

static cgp_status check_predict_args(const cgp_gp *gp, size_t m, const double *X, cgp_error *err) {
    CGP_CHECK_NOT_NULL(err, gp, "gp");
    if (!gp->fitted) return cgp_fail(err, CGP_ERR_BAD_STATE, "gp: not fitted (call cgp_gp_fit first)");
    CGP_CHECK_NOT_NULL(err, X, "X");
    if (m == 0) return cgp_fail(err, CGP_ERR_INVALID_ARG, "X: need at least one frame (m = 0)");
    size_t tmp;
    CGP_TRY(cgp_check_mul(m, gp->d_in, &tmp, "X", err));
    CGP_TRY(cgp_check_mul(m, gp->d_out, &tmp, "output", err));
    CGP_TRY(cgp_check_finite_rows(X, m, gp->d_in, 1, 0, "X", "feature", err));
    return CGP_OK;
}

/* Runs predict_block (and optionally L_S) over m frames, threaded. Frames are handed out in chunks of 16 that
 * nobody has started, so a thread the OS starts late on a busy machine finds less work instead of holding
 * up the others; which lane computes a frame never changes its result. Scratch lives on each lane's stack when
 * it fits in GP_STACK_DOUBLES, else in one allocation per call. */
typedef struct predict_ctx {
    const cgp_gp *gp;
    const double *X, *Y;
    double *mean_out, *var_out, *ls_out, *grad_y, *heap;
    size_t per;
    int need_u, on_stack, blocks; /* blocks: GP_BLOCK_FRAMES frames at a time where a chunk has them */
} predict_ctx;

/* Eq. 3's L_S and its gradient for frame i from its U (u) and V (vv) */
static void frame_neg_log_prob(const predict_ctx *cx, size_t i, const double *u, double vv) {
    const size_t dout = cx->gp->d_out;
    /* Eq. 3: L_S(y|x) = |y - U|^2 / (2V) + (D'/2) log V, gradient (y - U) / V */
    const double *y = cx->Y + i * dout;
    double r2 = 0;
    const double iv = 1.0 / vv;
    for (size_t j = 0; j < dout; ++j) {
        double t = y[j] - u[j];
        r2 += t * t;
        if (cx->grad_y) cx->grad_y[i * dout + j] = t * iv;
    }
    cx->ls_out[i] = 0.5 * r2 * iv + 0.5 * (double)dout * log(vv);
}

/* scratch of one lane for `frames` at a time: k, the U rows when the caller wants no mean (neg_log_prob), and
 * for a block xc */
static size_t predict_scratch_doubles(const cgp_gp *gp, size_t frames, int u_scratch) {
    return frames * (round4(gp->n) + (u_scratch ? gp->d_out : 0) + (frames > 1 ? gp->d_in : 0));
}

static void predict_frames(void *vctx, int lane, size_t i0, size_t i1) {
    const predict_ctx *cx = vctx;
    const cgp_gp *gp = cx->gp;
    const size_t din = gp->d_in, dout = gp->d_out;
    double local[GP_STACK_DOUBLES];
    const size_t frames = cx->blocks ? GP_BLOCK_FRAMES : 1;
    double *k = cx->on_stack ? local : cx->heap + (size_t)lane * cx->per, *us = k + frames * round4(gp->n);
    double *xc = us + (cx->need_u && !cx->mean_out ? frames * dout : 0);
    for (size_t i = i0; i < i1;) {
        const size_t nf = cx->blocks && i1 - i >= GP_BLOCK_FRAMES ? GP_BLOCK_FRAMES : 1;
        double *rows[GP_BLOCK_FRAMES], vb[GP_BLOCK_FRAMES];
        for (size_t f = 0; f < nf; ++f)
            rows[f] = cx->mean_out ? cx->mean_out + (i + f) * dout : (cx->need_u ? us + f * dout : NULL);
        double *vp = cx->var_out || cx->Y ? vb : NULL;
#if CGP_RUNTIME
        (void)xc;
        predict_one(gp, cx->X + i * din, rows[0], vp, k);
#else
        if (nf == 1)
            predict_one(gp, cx->X + i * din, rows[0], vp, k);
        else
            predict_four(gp, cx->X + i * din, rows[0] ? rows : NULL, vp, xc, k);
#endif
        for (size_t f = 0; f < nf; ++f) {
            if (cx->var_out) cx->var_out[i + f] = vb[f];
            if (cx->Y) frame_neg_log_prob(cx, i + f, rows[f], vb[f]);
        }
        i += nf;
    }
}

#if !CGP_RUNTIME
/* The handle's team for a batch of m frames, made on first use (NULL: none, a one-core machine; or busy with
 * another call, which then runs as if there were none rather than wait), and in *nth its lanes. The team, its
 * flag and the policy are the handle's only mutable state, the team set atomically and the policy changed only
 * by the call holding the flag: predict stays const and thread-safe. The caller releases it (team_busy). */
static cgp_team *take_team(const cgp_gp *gp, int threads, size_t m, int *nth) {
    cgp_gp *g = (cgp_gp *)gp;
    const int lanes = cgp_thread_count(threads, (m + 15) / 16);
    if (lanes < 2) return NULL;
    cgp_team *t = atomic_load_explicit(&g->team, memory_order_acquire);
    if (!t) {
        cgp_team *mine = cgp_team_create(&g->alloc, cgp_thread_count(0, SIZE_MAX) - 1);
        if (!mine) return NULL;
        if (!atomic_compare_exchange_strong(&g->team, &t, mine)) cgp_team_free(mine); /* another call made it */
        else t = mine;
    }
    if (atomic_flag_test_and_set_explicit(&g->team_busy, memory_order_acquire)) return NULL;
    *nth = lanes < cgp_team_size(t) ? lanes : cgp_team_size(t);
    return t;
}
#endif

static cgp_status predict_batch(const cgp_gp *gp, size_t m, const double *X, const double *Y, double *mean_out,
                                double *var_out, double *ls_out, double *grad_y, int threads, cgp_error *err) {
    const size_t n = gp->n;
    /* a helper thread costs ~50-100 us to start and join on a quiet machine, and a time slice when the OS runs
     * something else on its core; below ~1 ms of work one thread is faster (bench_gp_predict, ~90 ns per 1000
     * of these: 500 frames at N = 100, D = 27, 5.2e6 of them, 0.45 ms on one thread and 0.72 on two at load 8;
     * at N = 300, D = 37, 3.4e7: 3.1 against 7.9 ms) */
    const double work = (double)m * (double)n * (double)(gp->d_in + gp->d_out + n / 2);
    int nth = work < GP_SERIAL_WORK ? 1 : cgp_thread_count(threads, (m + 15) / 16);
    /* smaller batches on the handle's sleeping team instead, the way whichever of alone and with the team has
     * been faster per frame lately (cgp_frame_policy, as the deformer's frame: beside a busy core the team is
     * slower and stalls, and then batches run alone) */
    cgp_team *team = NULL;
    int way = 0;
    double t0 = 0.0;
#if !CGP_RUNTIME
    if (nth == 1 && work >= GP_TEAM_WORK && threads != 1 && !gp->opts.parallel_for.run && m > 16) {
        int lanes = 1;
        team = take_team(gp, threads, m, &lanes);
        if (team) {
            way = cgp_frame_policy_choose(&((cgp_gp *)gp)->policy);
            nth = way ? lanes : 1;
            t0 = cgp_seconds();
        }
    }
#endif
    const int need_u = mean_out != NULL || Y != NULL;
    /* blocks of frames for a batch (the engine runtime keeps only the one-frame kernel) */
    const int blocks = !CGP_RUNTIME && m >= GP_BLOCK_FRAMES;
    const size_t per = predict_scratch_doubles(gp, blocks ? GP_BLOCK_FRAMES : 1, need_u && !mean_out);
    const int on_stack = per <= GP_STACK_DOUBLES;
    double *heap = NULL;
    if (!on_stack) {
        heap = cgp_alloc_array(&gp->alloc, (size_t)nth * per, sizeof(double));
        if (!heap) {
            if (team) atomic_flag_clear_explicit(&((cgp_gp *)gp)->team_busy, memory_order_release);
            return cgp_fail(err, CGP_ERR_OUT_OF_MEMORY, "predict: out of memory (n = %zu)", n);
        }
    }
    predict_ctx cx = {.gp = gp, .X = X, .Y = Y, .mean_out = mean_out, .var_out = var_out, .ls_out = ls_out,
                      .grad_y = grad_y, .heap = heap, .per = per, .need_u = need_u, .on_stack = on_stack,
                      .blocks = blocks};
    cgp_parallel_chunks(&gp->opts.parallel_for, way ? team : NULL, nth, m, 16, predict_frames, &cx);
#if !CGP_RUNTIME
    if (team) {
        cgp_frame_policy_record(&((cgp_gp *)gp)->policy, way, 1e6 * (cgp_seconds() - t0) / (double)m);
        atomic_flag_clear_explicit(&((cgp_gp *)gp)->team_busy, memory_order_release);
    }
#endif
    cgp_free(&gp->alloc, heap);
    return CGP_OK;
}

cgp_status cgp_gp_predict(const cgp_gp *gp, size_t m, const double *X, double *mean_out, double *var_out,
                          int threads, cgp_error *err) {
    CGP_TRY(check_predict_args(gp, m, X, err));
    if (!mean_out && !var_out)
        return cgp_fail(err, CGP_ERR_INVALID_ARG, "mean_out and var_out must not both be NULL");
    CGP_TRY(predict_batch(gp, m, X, NULL, mean_out, var_out, NULL, NULL, threads, err));
    cgp_ok(err);
    return CGP_OK;
}

cgp_status cgp_gp_neg_log_prob(const cgp_gp *gp, size_t m, const double *Y, const double *X, double *out,
                               double *grad_y, int threads, cgp_error *err) {
    CGP_TRY(check_predict_args(gp, m, X, err));
    CGP_CHECK_NOT_NULL(err, Y, "Y");
    CGP_CHECK_NOT_NULL(err, out, "out");
    CGP_TRY(cgp_check_finite_rows(Y, m, gp->d_out, 1, 0, "Y", "feature", err));
    CGP_TRY(predict_batch(gp, m, X, Y, NULL, NULL, out, grad_y, threads, err));
    cgp_ok(err);
    return CGP_OK;
}

/* ---- serialisation (gp.h) ---- */

cgp_status cgp_gp_write(const cgp_gp *gp, cgp_writer *w, cgp_error *err) {
    CGP_CHECK_NOT_NULL(err, gp, "gp");
    CGP_CHECK_NOT_NULL(err, w, "w");
    const cgp_gp_opts *o = &gp->opts;
    cgp_write_u32(w, CGP_GP_SECTION_VERSION);
    cgp_write_f64(w, o->noise);
    cgp_write_f64(w, o->length_scale); /* version 2 */
    cgp_write_u32(w, (uint32_t)o->mean);
    cgp_write_u32(w, o->ard ? 1u : 0u);
    cgp_write_u32(w, o->learn_noise ? 1u : 0u);
    cgp_write_u32(w, (uint32_t)o->max_iter);
    cgp_write_u32(w, (uint32_t)o->n_starts);
    cgp_write_f64(w, o->min_lengthscale_rel);
    cgp_write_f64(w, o->max_jitter);
    cgp_write_u32(w, (uint32_t)o->threads);
    cgp_write_u32(w, (uint32_t)o->kernel); /* version 3 */
    cgp_write_u32(w, gp->fitted ? 1u : 0u);
    if (gp->fitted) {
        const size_t n = gp->n;
        cgp_write_u64(w, (uint64_t)n);
        cgp_write_u64(w, (uint64_t)gp->d_in);
        cgp_write_u64(w, (uint64_t)gp->d_out);
        cgp_write_f64s(w, gp->theta, gp->n_theta);
        cgp_write_f64(w, gp->noise);
        cgp_write_f64(w, gp->jitter);
        cgp_write_f64(w, gp->length_scale); /* version 2 */
        cgp_write_f64s(w, gp->S, n * gp->d_in);
        cgp_write_f64s(w, gp->Y, n * gp->d_out);
        cgp_write_f64s(w, gp->alpha, n * gp->d_out);
        for (size_t i = 0; i < n; ++i) cgp_write_f64s(w, gp->Lt + i * n, i + 1); /* lower triangle by rows */
    }
    return cgp_writer_status(w, err);
}

/* A read model's tables are finite (the fit's always are: it refuses lengths whose squares leave the double range),
 * else predict would return NaN from finite frames: 1 / l^2 overflowing (an inf times a zero offset), the inputs'
 * centre overflowing, L^-1 overflowing from a tiny pivot. sq may be -inf (a length scale far below the inputs'
 * spread): that only makes k 0, as for a far frame. */
static int predict_tables_finite(const cgp_gp *gp) {
    const gp_tables t = tables_of(gp);
    const size_t d = gp->d_in, n = gp->n;
    const struct { const double *p; size_t len; } parts[] = {
        {gp->inv_l2, d}, {t.cross, d * t.n4}, {t.centre, 2 * d} /* centre and h */,
        {t.alpha, n * (t.o4 + t.n4)} /* alpha and linv */};
    for (size_t i = 0; i < sizeof parts / sizeof *parts; ++i)
        if (cgp_check_finite(parts[i].p, parts[i].len, "", NULL) != CGP_OK) return 0;
    /* the mean's sum over training frames, theta2 sum_i e_i alpha_i with e_i <= 1, stays in range for every
     * frame (a magnitude theta2 of 2e307 made predict return CGP_OK with an Inf mean) */
    for (size_t j = 0; j < gp->d_out; ++j) {
        double s = 0.0;
        for (size_t i = 0; i < n; ++i) s += fabs(gp->alpha[i * gp->d_out + j]);
        if (!(gp->theta2 * s <= 0x1p1000)) return 0;
    }
    return 1;
}

static cgp_status read_fail(cgp_reader *r, cgp_error *err, const char *what) {
    r->failed = 1;
    return cgp_fail(err, CGP_ERR_BAD_FORMAT, "%s: Gaussian process %s", r->what ? r->what : "input", what);
}

CGP_COLD
cgp_status cgp_gp_read(cgp_reader *r, const cgp_allocator *allocator, cgp_gp **out, cgp_error *err) {
    CGP_CHECK_NOT_NULL(err, out, "out");
    *out = NULL;
    CGP_CHECK_NOT_NULL(err, r, "r");
    uint32_t version = cgp_read_u32(r);
    CGP_TRY(cgp_reader_status(r, err));
    if (version == 0 || version > CGP_GP_SECTION_VERSION) {
        if (version > CGP_GP_SECTION_VERSION)
            return cgp_fail(err, CGP_ERR_UNSUPPORTED_VERSION, "%s: Gaussian process format %u is newer than %u",
                            r->what ? r->what : "input", version, CGP_GP_SECTION_VERSION);
        return read_fail(r, err, "format version is invalid");
    }
    cgp_gp_opts o = cgp_gp_opts_default();
    o.noise = cgp_read_f64(r);
    /* version 1 (before unit-free constants): noise was sigma^2 itself, i.e. relative to a length scale of 1 */
    o.length_scale = version >= 2 ? cgp_read_f64(r) : 1.0;
    uint32_t mean = cgp_read_u32(r), ard = cgp_read_u32(r), ln = cgp_read_u32(r);
    uint32_t max_iter = cgp_read_u32(r), n_starts = cgp_read_u32(r);
    o.min_lengthscale_rel = cgp_read_f64(r);
    o.max_jitter = cgp_read_f64(r);
    uint32_t threads = cgp_read_u32(r);
    /* versions 1 and 2 (before the Matern kernel) are the SE's */
    const uint32_t kernel = version >= 3 ? cgp_read_u32(r) : (uint32_t)CGP_GP_KERNEL_SE;
    uint32_t fitted = cgp_read_u32(r);
    CGP_TRY(cgp_reader_status(r, err));
    if (kernel > CGP_GP_KERNEL_MATERN52) /* a libcgp with more kernels would have written a newer version */
        return read_fail(r, err, "kernel is unknown (a damaged file)");
    o.kernel = (int)kernel;
    if (mean > 1 || ard > 1 || ln > 1 || fitted > 1 || max_iter > INT32_MAX || n_starts > INT32_MAX ||
        threads > INT32_MAX)
        return read_fail(r, err, "options are out of range");
    o.mean = (cgp_gp_mean)mean;
    o.ard = (int)ard;
    o.learn_noise = (int)ln;
    o.max_iter = (int)max_iter;
    o.n_starts = (int)n_starts;
    o.threads = (int)threads;
    o.allocator = allocator;
    cgp_error sub;
    if (check_opts(&o, &sub) != CGP_OK) return read_fail(r, err, "options are invalid");
    cgp_gp *gp = NULL;
    CGP_TRY(cgp_gp_create(&o, &gp, err));
    if (!fitted) {
        *out = gp;
        cgp_ok(err);
        return CGP_OK;
    }
    cgp_status st = CGP_OK;
    const size_t n = cgp_read_count(r, (uint64_t)INT32_MAX, sizeof(double));
    const size_t d_in = cgp_read_count(r, (uint64_t)INT32_MAX, sizeof(double));
    const size_t d_out = cgp_read_count(r, (uint64_t)INT32_MAX, sizeof(double));
    if ((st = cgp_reader_status(r, err)) != CGP_OK) goto fail;
    if (n == 0 || d_in == 0 || d_out == 0 || (o.mean == CGP_GP_MEAN_IDENTITY && d_out != d_in)) {
        st = read_fail(r, err, "sizes are inconsistent");
        goto fail;
    }
    {
        /* everything that follows must fit in what is left, before anything is allocated */
        const size_t nt = cgp_gp_n_theta(gp, d_in), left = (r->size - r->pos) / sizeof(double);
        size_t a, b, c;
        if (cgp_check_mul(n, d_in, &a, "S", NULL) != CGP_OK || cgp_check_mul(n, d_out, &b, "Y", NULL) != CGP_OK ||
            cgp_check_mul(n, n + 1, &c, "L", NULL) != CGP_OK || a > left || b > left || c / 2 > left ||
            nt + (version >= 2 ? 3u : 2u) + a + 2 * b + c / 2 > left) {
            st = read_fail(r, err, "is truncated");
            goto fail;
        }
        const cgp_allocator *al = &gp->alloc;
        gp->S = cgp_alloc_array(al, a, sizeof(double));
        gp->Y = cgp_alloc_array(al, b, sizeof(double));
        gp->tables = cgp_alloc_array(al, predict_table_doubles(n, d_in, d_out), sizeof(double));
        gp->alpha = cgp_alloc_array(al, b, sizeof(double));
        gp->Lt = cgp_calloc_array(al, n * n, sizeof(double));
        gp->theta = cgp_alloc_array(al, nt, sizeof(double));
        gp->inv_l2 = cgp_alloc_array(al, d_in, sizeof(double));
        if (!gp->S || !gp->Y || !gp->tables || !gp->alpha || !gp->Lt || !gp->theta || !gp->inv_l2) {
            st = cgp_fail(err, CGP_ERR_OUT_OF_MEMORY, "cgp_gp_read: out of memory (n = %zu)", n);
            goto fail;
        }
        cgp_read_f64s(r, gp->theta, nt);
        gp->noise = cgp_read_f64(r);
        gp->jitter = cgp_read_f64(r);
        gp->length_scale = version >= 2 ? cgp_read_f64(r) : 1.0;
        cgp_read_f64s(r, gp->S, a);
        cgp_read_f64s(r, gp->Y, b);
        cgp_read_f64s(r, gp->alpha, b);
        for (size_t i = 0; i < n; ++i) cgp_read_f64s(r, gp->Lt + i * n, i + 1);
        if ((st = cgp_reader_status(r, err)) != CGP_OK) goto fail;
        int ok = isfinite(gp->noise) && gp->noise >= 0 && isfinite(gp->jitter) && gp->jitter >= 0 &&
                 isfinite(gp->length_scale) && gp->length_scale > 0;
        for (size_t i = 0; i < nt && ok; ++i) ok = isfinite(gp->theta[i]) && gp->theta[i] > 0;
        if (ok && o.learn_noise) ok = gp->noise == gp->theta[nt - 1];
        for (size_t i = 0; i < a && ok; ++i) ok = isfinite(gp->S[i]);
        for (size_t i = 0; i < b && ok; ++i) ok = isfinite(gp->Y[i]) && isfinite(gp->alpha[i]);
        for (size_t i = 0; i < n && ok; ++i) {
            for (size_t j = 0; j < i && ok; ++j) ok = isfinite(gp->Lt[i * n + j]);
            ok = ok && isfinite(gp->Lt[i * n + i]) && gp->Lt[i * n + i] > 0;
        }
        if (!ok) {
            st = read_fail(r, err, "holds non-finite or non-positive values");
            goto fail;
        }
        const size_t nl = o.ard ? d_in : 1;
        for (size_t j = 0; j < d_in; ++j)
            gp->inv_l2[j] = 1.0 / (gp->theta[o.ard ? j : 0] * gp->theta[o.ard ? j : 0]);
        gp->theta2 = gp->theta[nl];
        gp->n = n;
        gp->d_in = d_in;
        gp->d_out = d_out;
        gp->n_theta = nt;
        prepare_predict(gp);
        if (!predict_tables_finite(gp)) {
            st = read_fail(r, err, "holds values whose predict tables leave the double range (a length scale "
                                   "too small for its inputs, inputs near the double's limit, or a magnitude whose "
                                   "predictions overflow)");
            goto fail;
        }
        gp->fitted = 1;
    }
    *out = gp;
    cgp_ok(err);
    return CGP_OK;
fail:
    cgp_gp_destroy(gp);
    return st;
}
