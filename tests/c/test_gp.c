/* Tests of the Gaussian process (gp.c): Eq. 1-3 against a naive reference written here, analytic gradients
 * against central finite differences, thread-count invariance, the length-scale bound, bad input; the same for the
 * Matern 5/2 kernel (opts.kernel), its serialisation and older sections read as the SE. */
#include "cgp/cgp.h"
#include "../../libcgp/src/gp.h"
#include "test_macros.h"
#include "test_progress.h"

#include <stdlib.h>

#define LOG2PI 1.8378770664093454836
/* cgp_gp_write's header (section version 3): version, noise, length scale, 5 u32 (mean, ard, learn_noise, max_iter,
 * n_starts), 2 f64 (min_lengthscale_rel, max_jitter), threads, kernel (at GP_KERNEL_AT), fitted; then n, d_in,
 * d_out (u64), theta, noise, jitter, the fit's length scale, S, Y, alpha, L's lower triangle by rows */
#define GP_KERNEL_AT (4 + 8 + 8 + 5 * 4 + 2 * 8 + 4)
#define GP_HEADER_BYTES (GP_KERNEL_AT + 4 + 4)

/* ---- naive reference: dense kernel, Cholesky by the textbook loops ---- */

static double ref_k(const double *a, const double *b, size_t d, const double *ls, int ard, double th2, int matern) {
    double r = 0;
    for (size_t j = 0; j < d; ++j) {
        double l = ard ? ls[j] : ls[0];
        r += (a[j] - b[j]) * (a[j] - b[j]) / (l * l);
    }
    if (matern) /* cgp.h: theta2 (1 + sqrt5 r + 5/3 r^2) exp(-sqrt5 r), r here the squared distance */
        return th2 * (1 + sqrt(5 * r) + 5.0 / 3.0 * r) * exp(-sqrt(5 * r));
    return th2 * exp(-0.5 * r); /* Eq. 2 */
}

/* Cholesky of a (n x n, overwritten with L lower); returns 0 on failure. */
static int ref_chol(double *a, size_t n) {
    for (size_t j = 0; j < n; ++j) {
        double s = a[j * n + j];
        for (size_t k = 0; k < j; ++k) s -= a[j * n + k] * a[j * n + k];
        if (s <= 0) return 0;
        a[j * n + j] = sqrt(s);
        for (size_t i = j + 1; i < n; ++i) {
            double t = a[i * n + j];
            for (size_t k = 0; k < j; ++k) t -= a[i * n + k] * a[j * n + k];
            a[i * n + j] = t / a[j * n + j];
        }
    }
    return 1;
}
/* Solves L L^T x = b in place. */
static void ref_solve(const double *L, size_t n, double *b) {
    for (size_t i = 0; i < n; ++i) {
        for (size_t k = 0; k < i; ++k) b[i] -= L[i * n + k] * b[k];
        b[i] /= L[i * n + i];
    }
    for (size_t i = n; i-- > 0;) {
        for (size_t k = i + 1; k < n; ++k) b[i] -= L[k * n + i] * b[k];
        b[i] /= L[i * n + i];
    }
}

typedef struct ref_model {
    size_t n, d, dout;
    int ard, ident;
    double ls[64], th2, noise;
    const double *S, *T;
    int matern; /* the Matern 5/2 kernel (0, the default of an initialiser: the SE) */
} ref_model;

static double ref_nlml(const ref_model *m) {
    size_t n = m->n;
    double *K = malloc(n * n * sizeof *K), *y = malloc(n * sizeof *y);
    for (size_t a = 0; a < n; ++a)
        for (size_t b = 0; b < n; ++b)
            K[a * n + b] = ref_k(m->S + a * m->d, m->S + b * m->d, m->d, m->ls, m->ard, m->th2, m->matern) +
                           (a == b ? m->noise : 0);
    if (!ref_chol(K, n)) return NAN;
    double logdet = 0;
    for (size_t i = 0; i < n; ++i) logdet += 2 * log(K[i * n + i]);
    double quad = 0;
    for (size_t j = 0; j < m->dout; ++j) {
        for (size_t i = 0; i < n; ++i) y[i] = m->T[i * m->dout + j] - (m->ident ? m->S[i * m->d + j] : 0);
        double *yc = malloc(n * sizeof *yc);
        memcpy(yc, y, n * sizeof *y);
        ref_solve(K, n, yc);
        for (size_t i = 0; i < n; ++i) quad += y[i] * yc[i];
        free(yc);
    }
    free(K);
    free(y);
    /* Eq. 1 summed over output columns */
    return 0.5 * (double)m->dout * logdet + 0.5 * quad + 0.5 * (double)(n * m->dout) * LOG2PI;
}

/* U (dout) and V at x (Eq. 3). */
static void ref_predict(const ref_model *m, const double *x, double *u, double *v) {
    size_t n = m->n;
    double *K = malloc(n * n * sizeof *K), *ks = malloc(n * sizeof *ks), *t = malloc(n * sizeof *t);
    for (size_t a = 0; a < n; ++a)
        for (size_t b = 0; b < n; ++b)
            K[a * n + b] = ref_k(m->S + a * m->d, m->S + b * m->d, m->d, m->ls, m->ard, m->th2, m->matern) +
                           (a == b ? m->noise : 0);
    ref_chol(K, n);
    for (size_t i = 0; i < n; ++i) ks[i] = ref_k(x, m->S + i * m->d, m->d, m->ls, m->ard, m->th2, m->matern);
    for (size_t j = 0; j < m->dout; ++j) {
        for (size_t i = 0; i < n; ++i) t[i] = m->T[i * m->dout + j] - (m->ident ? m->S[i * m->d + j] : 0);
        ref_solve(K, n, t);
        double s = m->ident ? x[j] : 0;
        for (size_t i = 0; i < n; ++i) s += ks[i] * t[i];
        u[j] = s;
    }
    memcpy(t, ks, n * sizeof *t);
    ref_solve(K, n, t);
    double q = 0;
    for (size_t i = 0; i < n; ++i) q += ks[i] * t[i];
    *v = m->th2 - q;
    free(K);
    free(ks);
    free(t);
}

/* ---- data ---- */

static unsigned long long seed_ = 42;

static void make_data(size_t n, size_t d, size_t dout, double *S, double *T) {
    for (size_t i = 0; i < n * d; ++i) S[i] = test_normal(&seed_);
    for (size_t i = 0; i < n; ++i)
        for (size_t j = 0; j < dout; ++j) {
            const double *s = S + i * d;
            T[i * dout + j] = s[j % d] + 0.3 * sin(s[(j + 1) % d]) + 0.2 * s[(j + 2) % d] * s[j % d] +
                              0.05 * test_normal(&seed_);
        }
}

/* The references take sigma^2 = 0.01 absolute: a length scale of 1 makes opts.noise exactly that. */
static cgp_gp *make_gp_kernel(cgp_gp_mean mean, int ard, int learn_noise, int kernel) {
    cgp_gp_opts o = cgp_gp_opts_default();
    o.noise = 0.01;
    o.length_scale = 1.0;
    o.mean = mean;
    o.ard = ard;
    o.learn_noise = learn_noise;
    o.kernel = kernel;
    cgp_gp *gp = NULL;
    cgp_error e;
    if (cgp_gp_create(&o, &gp, &e) != CGP_OK) return NULL;
    return gp;
}

static cgp_gp *make_gp(cgp_gp_mean mean, int ard, int learn_noise) {
    return make_gp_kernel(mean, ard, learn_noise, CGP_GP_KERNEL_SE);
}

static double rel_err(double a, double b) { return fabs(a - b) / fmax(1e-300, fmax(fabs(a), fabs(b))); }

static cgp_gp *make_matern_gp(cgp_gp_mean mean, int ard, int learn_noise); /* make_gp's, with the Matern kernel */

/* ---- tests ---- */

TEST(test_defaults) {
    cgp_gp_opts o = cgp_gp_opts_default();
    CHECK(o.guard == CGP_OPTS_GUARD);
    CHECK(o.noise == 2.5e-6 && o.length_scale == 0.0);
    CHECK(o.mean == CGP_GP_MEAN_IDENTITY);
    CHECK(o.max_iter == 100);
    CHECK(!o.ard && !o.learn_noise);
    cgp_gp *gp = NULL;
    cgp_error e;
    CHECK_STATUS(cgp_gp_create(NULL, &gp, &e), CGP_OK, e);
    CHECK(gp != NULL);
    CHECK(!cgp_gp_is_fitted(gp));
    CHECK(cgp_gp_n_theta(gp, 5) == 2);
    CHECK(cgp_gp_n(gp) == 0 && cgp_gp_train_inputs(gp) == NULL && isnan(cgp_gp_noise(gp)));
    cgp_gp_destroy(gp);
    cgp_gp_destroy(NULL);
    gp = make_gp(CGP_GP_MEAN_ZERO, 1, 1);
    CHECK(cgp_gp_n_theta(gp, 5) == 7);
    CHECK(cgp_gp_n_theta(gp, 0) == 0);
    cgp_gp_destroy(gp);
}

/* Eq. 1 and Eq. 3 at fixed theta against the naive reference, for each mean / ard combination. */
TEST(test_fixed_theta_matches_reference) {
    enum { N = 14, D = 4 };
    double S[N * D], T[N * D], X[5 * D];
    make_data(N, D, D, S, T);
    for (int i = 0; i < 5 * D; ++i) X[i] = 1.2 * test_normal(&seed_);
    for (int variant = 0; variant < 4; ++variant) {
        int ard = variant & 1, ident = (variant >> 1) & 1;
        cgp_gp *gp = make_gp(ident ? CGP_GP_MEAN_IDENTITY : CGP_GP_MEAN_ZERO, ard, 0);
        ref_model m = {N, D, D, ard, ident, {0}, 0.7, 0.01, S, T, 0};
        double theta[D + 1];
        size_t nl = ard ? D : 1;
        for (size_t j = 0; j < nl; ++j) theta[j] = m.ls[j] = 1.1 + 0.3 * (double)j;
        theta[nl] = m.th2;
        cgp_error e;
        CHECK_STATUS(cgp_gp_fit(gp, N, D, S, D, T, theta, 0, &e), CGP_OK, e);
        CHECK(cgp_gp_jitter(gp) == 0.0);
        double f = 0;
        CHECK_STATUS(cgp_gp_nlml(gp, NULL, &f, NULL, &e), CGP_OK, e);
        CHECK(rel_err(f, ref_nlml(&m)) <= 1e-10);
        double U[5 * D], V[5];
        CHECK_STATUS(cgp_gp_predict(gp, 5, X, U, V, 1, &e), CGP_OK, e);
        for (int i = 0; i < 5; ++i) {
            double u[D], v;
            ref_predict(&m, X + i * D, u, &v);
            for (int j = 0; j < D; ++j) CHECK_NEAR(U[i * D + j], u[j], 1e-10);
            CHECK(rel_err(V[i], v) <= 1e-10);
        }
        /* L_S (Eq. 3) against its formula on the reference U, V */
        double Y[5 * D], Ls[5];
        for (int i = 0; i < 5 * D; ++i) Y[i] = U[i] + 0.1 * test_normal(&seed_);
        CHECK_STATUS(cgp_gp_neg_log_prob(gp, 5, Y, X, Ls, NULL, 2, &e), CGP_OK, e);
        for (int i = 0; i < 5; ++i) {
            double u[D], v, r2 = 0;
            ref_predict(&m, X + i * D, u, &v);
            for (int j = 0; j < D; ++j) r2 += (Y[i * D + j] - u[j]) * (Y[i * D + j] - u[j]);
            CHECK(rel_err(Ls[i], r2 / (2 * v) + 0.5 * D * log(v)) <= 1e-9);
        }
        cgp_gp_destroy(gp);
    }
}

/* d NLML / d log theta against central differences, for iso, ard and learnt noise, both kernels. */
TEST(test_nlml_gradient) {
    enum { NMAX = 70, D = 3, DO = 2 };
    double S[NMAX * D], T[NMAX * DO];
    /* 12: Ky^-1 by the library's small-n loops; 70: by LAPACK's dpotri */
    for (int variant = 0; variant < 12; ++variant) {
        const size_t N = variant % 6 < 3 ? 12 : 70;
        make_data(N, D, DO, S, T);
        int ard = variant % 3 == 1, ln = variant % 3 == 2;
        cgp_gp *gp = variant < 6 ? make_gp(CGP_GP_MEAN_ZERO, ard, ln) : make_matern_gp(CGP_GP_MEAN_ZERO, ard, ln);
        size_t nt = cgp_gp_n_theta(gp, D);
        double theta[8] = {0}, g[8], tp[8];
        for (size_t i = 0; i < nt; ++i) theta[i] = 0.8 + 0.25 * (double)i;
        if (ln) theta[nt - 1] = 0.05;
        cgp_error e;
        CHECK_STATUS(cgp_gp_fit(gp, N, D, S, DO, T, theta, 0, &e), CGP_OK, e);
        double f;
        CHECK_STATUS(cgp_gp_nlml(gp, NULL, &f, g, &e), CGP_OK, e);
        for (size_t i = 0; i < nt; ++i) {
            const double h = 1e-5;
            double fp, fm;
            memcpy(tp, theta, sizeof tp);
            tp[i] = theta[i] * exp(h);
            cgp_gp_nlml(gp, tp, &fp, NULL, &e);
            tp[i] = theta[i] * exp(-h);
            cgp_gp_nlml(gp, tp, &fm, NULL, &e);
            double fd = (fp - fm) / (2 * h);
            CHECK(fabs(g[i] - fd) <= 1e-6 * fmax(1.0, fabs(fd)));
        }
        cgp_gp_destroy(gp);
    }
}

/* dL_S/dy against central differences. */
TEST(test_neg_log_prob_gradient) {
    enum { N = 10, D = 3 };
    double S[N * D], T[N * D];
    make_data(N, D, D, S, T);
    cgp_gp *gp = make_gp(CGP_GP_MEAN_IDENTITY, 0, 0);
    cgp_error e;
    CHECK_STATUS(cgp_gp_fit(gp, N, D, S, D, T, NULL, 1, &e), CGP_OK, e);
    double x[D] = {0.3, -0.2, 0.5}, y[D] = {0.1, 0.4, -0.3}, g[D], f;
    CHECK_STATUS(cgp_gp_neg_log_prob(gp, 1, y, x, &f, g, 1, &e), CGP_OK, e);
    for (int j = 0; j < D; ++j) {
        double yp[D], fp, fm, h = 1e-6;
        memcpy(yp, y, sizeof yp);
        yp[j] = y[j] + h;
        cgp_gp_neg_log_prob(gp, 1, yp, x, &fp, NULL, 1, &e);
        yp[j] = y[j] - h;
        cgp_gp_neg_log_prob(gp, 1, yp, x, &fm, NULL, 1, &e);
        double fd = (fp - fm) / (2 * h);
        CHECK(fabs(g[j] - fd) <= 1e-6 * fmax(1.0, fabs(fd)));
    }
    cgp_gp_destroy(gp);
}

/* A fitted GP's theta is a local optimum of the NLML: its gradient vanishes and no 5% step of one coordinate
 * is better. */
static void check_fit_is_an_optimum(const cgp_gp *gp, size_t D) {
    cgp_error e;
    size_t nt = cgp_gp_n_theta(gp, D);
    double th[8], g[8], f, tp[8];
    CHECK_STATUS(cgp_gp_get_theta(gp, th, nt, &e), CGP_OK, e);
    CHECK_STATUS(cgp_gp_nlml(gp, NULL, &f, g, &e), CGP_OK, e);
    for (size_t i = 0; i < nt; ++i) {
        CHECK(fabs(g[i]) <= 1e-3 * fmax(1.0, fabs(f)));
        for (int sgn = -1; sgn <= 1; sgn += 2) {
            memcpy(tp, th, sizeof tp);
            tp[i] *= exp(0.05 * sgn);
            double fp;
            CHECK_STATUS(cgp_gp_nlml(gp, tp, &fp, NULL, &e), CGP_OK, e);
            CHECK(fp >= f - 1e-9);
        }
    }
}

/* After fit: the optimum is no worse than the starts and than perturbations around it, and its gradient
 * vanishes on the free coordinates. */
TEST(test_fit_optimum) {
    enum { NMAX = 160, D = 5 };
    static double S[NMAX * D], T[NMAX * D];
    /* variants 0-2 at N = 30; 3-4 at N = 160, where the coarse runs use a subset of the frames */
    for (int variant = 0; variant < 5; ++variant) {
        const size_t N = variant < 3 ? 30 : 160;
        make_data(N, D, D, S, T);
        cgp_gp_opts o = cgp_gp_opts_default();
        o.ard = variant == 1 || variant == 4;
        o.learn_noise = variant == 2;
        o.min_lengthscale_rel = 0;
        o.max_iter = 200;
        cgp_gp *gp = NULL;
        cgp_error e;
        CHECK_STATUS(cgp_gp_create(&o, &gp, &e), CGP_OK, e);
        CHECK_STATUS(cgp_gp_fit(gp, N, D, S, D, T, NULL, 1, &e), CGP_OK, e);
        check_fit_is_an_optimum(gp, D);
        cgp_gp_destroy(gp);
    }
}

/* The median pairwise distance of the n rows of X (n x d), computed here by sorting (n <= 16): the reference
 * for the GP's start length-scale and for cgp_gp_median_distance. */
static double reference_median_distance(const double *X, int n, int d) {
    double dist[16 * 15 / 2];
    int np = 0;
    for (int a = 0; a < n; ++a)
        for (int b = 0; b < a; ++b) {
            double r = 0;
            for (int j = 0; j < d; ++j) r += (X[a * d + j] - X[b * d + j]) * (X[a * d + j] - X[b * d + j]);
            dist[np++] = sqrt(r);
        }
    for (int i = 0; i < np; ++i)
        for (int j = i + 1; j < np; ++j)
            if (dist[j] < dist[i]) {
                double t = dist[i];
                dist[i] = dist[j];
                dist[j] = t;
            }
    return (np % 2) ? dist[np / 2] : 0.5 * (dist[np / 2 - 1] + dist[np / 2]);
}

/* Few training frames, outputs unrelated to inputs: plain ML wants a tiny length-scale; the default bound
 * stops it at 0.5 x the median pairwise distance, and min_lengthscale_rel = 0 lets it go below. */
TEST(test_lengthscale_lower_bound) {
    enum { N = 12, D = 6 };
    double S[N * D], T[N * D];
    for (int i = 0; i < N * D; ++i) S[i] = test_normal(&seed_);
    for (int i = 0; i < N * D; ++i) T[i] = S[i] + 0.5 * test_normal(&seed_);
    const double med = reference_median_distance(S, N, D);
    cgp_gp *gp = make_gp(CGP_GP_MEAN_IDENTITY, 0, 0);
    cgp_error e;
    double th[2], th0[2];
    CHECK_STATUS(cgp_gp_fit(gp, N, D, S, D, T, NULL, 1, &e), CGP_OK, e);
    cgp_gp_get_theta(gp, th, 2, &e);
    CHECK(rel_err(th[0], 0.5 * med) <= 1e-9);
    cgp_gp_destroy(gp);

    cgp_gp_opts o = cgp_gp_opts_default();
    o.min_lengthscale_rel = 0;
    CHECK_STATUS(cgp_gp_create(&o, &gp, &e), CGP_OK, e);
    CHECK_STATUS(cgp_gp_fit(gp, N, D, S, D, T, NULL, 1, &e), CGP_OK, e);
    cgp_gp_get_theta(gp, th0, 2, &e);
    CHECK(th0[0] < 0.45 * med);
    /* and the unbounded optimum is at least as likely as the bounded one */
    double f0, f1;
    cgp_gp_nlml(gp, NULL, &f0, NULL, &e);
    cgp_gp_nlml(gp, th, &f1, NULL, &e);
    CHECK(f0 <= f1 + 1e-9);
    cgp_gp_destroy(gp);
}

/* Batch prediction is bit-identical for 1, 2 and 3 threads and equals frame-by-frame calls (batches run
 * GP_GROUP frames side by side, single frames one at a time: the same operations in the same order); also
 * with N above the stack-scratch limit, and for an isotropic zero-mean model with N not a multiple of 8. */
TEST(test_thread_invariance) {
    enum { D = 6, M = 301 };
    static const size_t ns[3] = {40, 1030, 37}; /* the second is above the stack-scratch limit */
    for (int c = 0; c < 3; ++c) {
        size_t N = ns[c];
        const int ard = c < 2;
        double *S = malloc(N * D * sizeof *S), *T = malloc(N * D * sizeof *T);
        make_data(N, D, D, S, T);
        double X[M * D], Y[M * D];
        for (int i = 0; i < M * D; ++i) X[i] = test_normal(&seed_), Y[i] = test_normal(&seed_);
        cgp_gp *gp = make_gp(ard ? CGP_GP_MEAN_IDENTITY : CGP_GP_MEAN_ZERO, ard, 0);
        double theta[D + 1] = {1.5, 1.6, 1.7, 1.8, 1.9, 2.0, 0.5};
        if (!ard) theta[1] = 0.7; /* isotropic: length scale, signal */
        cgp_error e;
        CHECK_STATUS(cgp_gp_fit(gp, N, D, S, D, T, theta, 0, &e), CGP_OK, e);
        static double U1[M * D], U2[M * D], U3[M * D], V1[M], V2[M], V3[M], L1[M], L2[M], G1[M * D], G2[M * D];
        CHECK_STATUS(cgp_gp_predict(gp, M, X, U1, V1, 1, &e), CGP_OK, e);
        CHECK_STATUS(cgp_gp_predict(gp, M, X, U2, V2, 2, &e), CGP_OK, e);
        CHECK_STATUS(cgp_gp_predict(gp, M, X, U3, V3, 3, &e), CGP_OK, e);
        CHECK(memcmp(U1, U2, sizeof U1) == 0 && memcmp(U1, U3, sizeof U1) == 0);
        CHECK(memcmp(V1, V2, sizeof V1) == 0 && memcmp(V1, V3, sizeof V1) == 0);
        int same = 1;
        for (int i = 0; i < M; ++i) {
            double u[D], v;
            cgp_gp_predict(gp, 1, X + i * D, u, &v, 1, &e);
            same &= memcmp(u, U1 + i * D, sizeof u) == 0 && v == V1[i];
        }
        CHECK(same);
        CHECK_STATUS(cgp_gp_neg_log_prob(gp, M, Y, X, L1, G1, 1, &e), CGP_OK, e);
        CHECK_STATUS(cgp_gp_neg_log_prob(gp, M, Y, X, L2, G2, 2, &e), CGP_OK, e);
        CHECK(memcmp(L1, L2, sizeof L1) == 0 && memcmp(G1, G2, sizeof G1) == 0);
        same = 1;
        for (int i = 0; i < M; i += 7) {
            double l, g[D];
            cgp_gp_neg_log_prob(gp, 1, Y + i * D, X + i * D, &l, g, 1, &e);
            same &= l == L1[i] && memcmp(g, G1 + i * D, sizeof g) == 0;
        }
        CHECK(same);
        /* var only / mean only give the same numbers */
        CHECK_STATUS(cgp_gp_predict(gp, M, X, NULL, V2, 2, &e), CGP_OK, e);
        CHECK_STATUS(cgp_gp_predict(gp, M, X, U2, NULL, 2, &e), CGP_OK, e);
        CHECK(memcmp(U1, U2, sizeof U1) == 0 && memcmp(V1, V2, sizeof V1) == 0);
        cgp_gp_destroy(gp);
        free(S);
        free(T);
    }
}

/* Predict's kernels at the shapes their edges come from: N not a multiple of 4 (padded tables), d_out below 4
 * (the buffered chunk), between 4 and 8 and above 16 (the chunk overlapping its neighbour, in the four-frame
 * and the one-frame kernel), d_in != d_out with the zero mean, frames in blocks of 4 and a remainder; against
 * the naive reference, and single frames, batches, threads and the portable and AVX2 kernels bit-identical. */
TEST(test_predict_shapes) {
    static const struct {
        size_t n, d, dout;
        int ident;
    } shapes[] = {{13, 7, 5, 0}, {9, 3, 2, 0}, {20, 37, 37, 1}, {6, 5, 5, 1}, {17, 19, 19, 1}, {4, 2, 9, 0},
                  {3, 1, 1, 1}, {11, 4, 23, 0}};
    enum { M = 11 };
    for (size_t cc = 0; cc < 2 * sizeof shapes / sizeof *shapes; ++cc) {
        /* each shape with the SE kernel, then with the Matern one (its own k*, the same mean and variance code) */
        const size_t c = cc % (sizeof shapes / sizeof *shapes);
        const int matern = cc >= sizeof shapes / sizeof *shapes;
        const size_t n = shapes[c].n, d = shapes[c].d, dout = shapes[c].dout;
        double *S = malloc(n * d * sizeof *S), *T = malloc(n * dout * sizeof *T), *X = malloc(M * d * sizeof *X);
        double *U = malloc(M * dout * sizeof *U), *U2 = malloc(M * dout * sizeof *U2), V[M], V2[M];
        double *u = malloc(dout * sizeof *u);
        make_data(n, d, dout, S, T);
        /* odd frames anywhere, even frames near a training input (k* large: V's cancellation) */
        for (size_t i = 0; i < M * d; ++i)
            X[i] = (i / d) % 2 ? 0.8 * test_normal(&seed_) : S[((i / d) % n) * d + i % d] + 0.2 * test_normal(&seed_);
        cgp_gp *gp = (matern ? make_matern_gp : make_gp)(shapes[c].ident ? CGP_GP_MEAN_IDENTITY : CGP_GP_MEAN_ZERO, 0, 0);
        ref_model m = {n, d, dout, 0, shapes[c].ident, {1.3}, 0.9, 0.01, S, T, matern};
        const double theta[2] = {1.3, 0.9};
        cgp_error e;
        CHECK_STATUS(cgp_gp_fit(gp, n, d, S, dout, T, theta, 0, &e), CGP_OK, e);
        CHECK_STATUS(cgp_gp_predict(gp, M, X, U, V, 1, &e), CGP_OK, e);
        double worst_u = 0, worst_v = 0;
        int same = 1;
        for (size_t i = 0; i < M; ++i) {
            double v, vr;
            ref_predict(&m, X + i * d, u, &vr);
            for (size_t j = 0; j < dout; ++j) worst_u = fmax(worst_u, fabs(U[i * dout + j] - u[j]));
            worst_v = fmax(worst_v, rel_err(V[i], vr));
            cgp_gp_predict(gp, 1, X + i * d, u, &v, 1, &e);
            same &= memcmp(u, U + i * dout, dout * sizeof *u) == 0 && v == V[i];
        }
        CHECK(worst_u <= 1e-12);
        CHECK(worst_v <= 1e-12);
        CHECK(same);
        CHECK_STATUS(cgp_gp_predict(gp, M, X, U2, V2, 2, &e), CGP_OK, e);
        CHECK(memcmp(U, U2, M * dout * sizeof *U) == 0 && memcmp(V, V2, sizeof V) == 0);
        /* the portable kernels (what a CPU without AVX2 and the engine runtime run): the same bits */
        cgp_gp *port = NULL;
        CHECK_STATUS(cgp_gp_copy(gp, NULL, &port, &e), CGP_OK, e);
        cgp_gp_use_portable_predict(port);
        CHECK_STATUS(cgp_gp_predict(port, M, X, U2, V2, 1, &e), CGP_OK, e);
        CHECK(memcmp(U, U2, M * dout * sizeof *U) == 0 && memcmp(V, V2, sizeof V) == 0);
        for (size_t i = 0; i < M; i += 5) {
            double v;
            cgp_gp_predict(port, 1, X + i * d, u, &v, 1, &e);
            CHECK(memcmp(u, U + i * dout, dout * sizeof *u) == 0 && v == V[i]);
        }
        cgp_gp_destroy(port);
        if (worst_u > 1e-12 || worst_v > 1e-12 || !same)
            fprintf(stderr, "  shape n=%zu d=%zu d'=%zu%s: U off by %g, V by %g, same %d\n", n, d, dout,
                    matern ? " (Matern)" : "", worst_u, worst_v, same);
        cgp_gp_destroy(gp);
        free(S), free(T), free(X), free(U), free(U2), free(u);
    }
}

/* Non-finite frames are refused naming the first bad value, wherever it falls in cgp_check_finite's blocks of
 * 512 (first block, past it, the very last value, NaN and Inf), by flat index and by frame and feature (attack
 * pass 9: the GP's X, Y, S and T, like the editor's and rig's takes), and nothing is written. */
TEST(test_predict_nonfinite_index) {
    enum { N = 6, D = 3, M = 400 }; /* 1200 values: three blocks */
    double S[N * D], T[N * D];
    make_data(N, D, D, S, T);
    cgp_gp *gp = make_gp(CGP_GP_MEAN_IDENTITY, 0, 0);
    const double theta[2] = {1.0, 1.0};
    cgp_error e;
    CHECK_STATUS(cgp_gp_fit(gp, N, D, S, D, T, theta, 0, &e), CGP_OK, e);
    static double X[M * D], U[M * D], V[M];
    static const struct {
        size_t first, second;
        double bad;
        const char *msg;
    } cases[] = {{7, 1100, NAN, "X[7] is NaN (frame 2, feature 1)"},
                 {600, 1100, INFINITY, "X[600] is Inf (frame 200, feature 0)"},
                 {1199, 1199, -INFINITY, "X[1199] is Inf (frame 399, feature 2)"},
                 {511, 512, NAN, "X[511] is NaN (frame 170, feature 1)"}};
    for (size_t c = 0; c < sizeof cases / sizeof *cases; ++c) {
        for (size_t i = 0; i < M * D; ++i) X[i] = 0.1 * (double)(i % 7);
        X[cases[c].second] = NAN; /* a later bad value (or the same) */
        X[cases[c].first] = cases[c].bad;
        V[0] = -1.0;
        CHECK_STATUS(cgp_gp_predict(gp, M, X, U, V, 1, &e), CGP_ERR_NONFINITE, e);
        CHECK(strstr(e.msg, cases[c].msg) != NULL);
        if (!strstr(e.msg, cases[c].msg)) fprintf(stderr, "  got \"%s\", want \"%s\"\n", e.msg, cases[c].msg);
        CHECK(V[0] == -1.0);
    }
    /* neg_log_prob's Y and fit's S and T (N x D): frame and feature too */
    static double Y[M * D], L[M];
    for (size_t i = 0; i < M * D; ++i) X[i] = Y[i] = 0.1 * (double)(i % 7);
    Y[3 * 250 + 2] = NAN;
    CHECK_STATUS(cgp_gp_neg_log_prob(gp, M, Y, X, L, NULL, 1, &e), CGP_ERR_NONFINITE, e);
    CHECK(strstr(e.msg, "Y[752] is NaN (frame 250, feature 2)") != NULL);
    S[3 * 4 + 1] = INFINITY;
    CHECK_STATUS(cgp_gp_fit(gp, N, D, S, D, T, theta, 0, &e), CGP_ERR_NONFINITE, e);
    CHECK(strstr(e.msg, "S[13] is Inf (frame 4, feature 1)") != NULL);
    S[3 * 4 + 1] = 0.5;
    T[3 * 5 + 2] = NAN;
    CHECK_STATUS(cgp_gp_fit(gp, N, D, S, D, T, theta, 0, &e), CGP_ERR_NONFINITE, e);
    CHECK(strstr(e.msg, "T[17] is NaN (frame 5, feature 2)") != NULL);
    /* attack pass 9: m x D values that fit size_t but not as bytes (2^61 x 3 doubles) are a size error, not a
     * scan past X (it found "X[1200] is NaN" beyond the array, or crashed) */
    T[3 * 5 + 2] = 0.5;
    CHECK_STATUS(cgp_gp_fit(gp, N, D, S, D, T, theta, 0, &e), CGP_OK, e);
    CHECK_STATUS(cgp_gp_predict(gp, (size_t)1 << 61, X, U, V, 1, &e), CGP_ERR_INVALID_ARG, e);
    CHECK(strstr(e.msg, "overflows") != NULL);
    cgp_gp_destroy(gp);
}

/* Attack pass 7: a frame so far from every training input that Eq. 2's expansion overflows (|x - c|^2 h = -inf
 * beside x_j cross_j = +inf: inf - inf) got a NaN exponent, which the clamp to [-708, 0] passed on, so predict
 * returned U = NaN (and V floored) with CGP_OK for finite X. k there is 0: U = m(x), V = theta2, as the naive
 * reference (|x - s|^2 = inf, exp(-inf) = 0) says, in the block and one-frame kernels, AVX2 and portable, for
 * odd sizes, with the huge frames among ordinary ones and a block's tail. */
TEST(test_predict_far_beyond_double_range) {
    static const struct {
        size_t n, d;
    } shapes[] = {{1, 1}, {2, 3}, {3, 1}, {5, 3}, {17, 37}};
    enum { MF = 7 };
    for (size_t c = 0; c < sizeof shapes / sizeof *shapes; ++c)
        for (int ident = 0; ident < 2; ++ident) {
            const size_t n = shapes[c].n, d = shapes[c].d;
            double *S = malloc(n * d * sizeof *S), *T = malloc(n * d * sizeof *T), *X = malloc(MF * d * sizeof *X);
            double *U = malloc(MF * d * sizeof *U), *u = malloc(d * sizeof *u), V[MF], v;
            make_data(n, d, d, S, T);
            /* frames 1, 4, 6 all coordinates +-1.7e308 (a block's second, the next block's first, the tail), frame
             * 3 one coordinate only, the others ordinary */
            for (size_t f = 0; f < MF; ++f)
                for (size_t j = 0; j < d; ++j) {
                    const int huge = f == 1 || f == 4 || f == 6 || (f == 3 && j == d / 2);
                    X[f * d + j] = huge ? (j % 2 ? -1.7e308 : 1.7e308) : 0.5 * test_normal(&seed_);
                }
            cgp_gp *gp = make_gp(ident ? CGP_GP_MEAN_IDENTITY : CGP_GP_MEAN_ZERO, 0, 0);
            const double theta[2] = {0.05, 0.9}; /* |cross| ~ 1 / l: x_j cross_j overflows */
            ref_model m = {n, d, d, 0, ident, {0.05}, 0.9, 0.01, S, T, 0};
            cgp_error e;
            CHECK_STATUS(cgp_gp_fit(gp, n, d, S, d, T, theta, 0, &e), CGP_OK, e);
            cgp_gp *port = NULL;
            CHECK_STATUS(cgp_gp_copy(gp, NULL, &port, &e), CGP_OK, e);
            cgp_gp_use_portable_predict(port);
            for (int which = 0; which < 2; ++which) {
                cgp_gp *g = which ? port : gp;
                CHECK_STATUS(cgp_gp_predict(g, MF, X, U, V, 1, &e), CGP_OK, e);
                int ok = 1;
                for (size_t f = 0; f < MF; ++f) {
                    double ur[64], vr;
                    ref_predict(&m, X + f * d, ur, &vr);
                    for (size_t j = 0; j < d; ++j)
                        ok &= isfinite(U[f * d + j]) && fabs(U[f * d + j] - ur[j]) <= 1e-12 * (1 + fabs(ur[j]));
                    ok &= rel_err(V[f], vr) <= 1e-9 || fabs(V[f] - vr) <= 1e-12 * m.th2;
                    CHECK_STATUS(cgp_gp_predict(g, 1, X + f * d, u, &v, 1, &e), CGP_OK, e);
                    ok &= memcmp(u, U + f * d, d * sizeof *u) == 0 && v == V[f];
                }
                CHECK(ok);
                if (!ok) fprintf(stderr, "  n=%zu d=%zu ident=%d %s: U[1*d] = %g, V[1] = %g\n", n, d, ident,
                                 which ? "portable" : "default", U[d], V[1]);
            }
            cgp_gp_destroy(port);
            cgp_gp_destroy(gp);
            free(S), free(T), free(X), free(U), free(u);
        }
}

/* Attack pass 7: a GP section whose values are finite but whose predict tables are not (theta_1 = 1e-200: 1 / l^2
 * overflows, an inf times a zero offset; two inputs at 1.7e308: their centre overflows; 1 / L_ii at 1e300 in two
 * rows: L^-1 overflows) loaded, and predict returned NaN from finite frames (a style's editor then failed in the
 * rig solve, "the free block of the normal equations is singular"). The fit refuses such a model; the reader now
 * does too, and the undamaged section and a huge length scale (1 / l^2 = 0: a flat kernel) still load. */
TEST(test_read_refuses_tables_out_of_range) {
    enum { N = 4, D = 3 };
    double S[N * D], T[N * D], X[D] = {0.1, -0.2, 0.3}, U[D], V;
    make_data(N, D, D, S, T);
    cgp_gp *gp = make_gp(CGP_GP_MEAN_IDENTITY, 0, 0);
    const double theta[2] = {1.3, 0.9};
    cgp_error e;
    CHECK_STATUS(cgp_gp_fit(gp, N, D, S, D, T, theta, 0, &e), CGP_OK, e);
    cgp_writer w;
    cgp_writer_init(&w, NULL);
    CHECK_STATUS(cgp_gp_write(gp, &w, &e), CGP_OK, e);
    /* the section's layout (GP_HEADER_BYTES): the header, n, d_in, d_out, then theta (2), noise, jitter, length
     * scale, S (N D), Y (N D), alpha (N D), L's lower triangle by rows */
    const size_t th_at = GP_HEADER_BYTES + 3 * 8, s_at = th_at + 5 * 8,
                 l_at = s_at + 3 * N * D * 8, l11_at = l_at + 2 * 8, l22_at = l_at + 5 * 8; /* 1 / L11, 1 / L22 */
    const struct {
        size_t at[2];
        double v;
        cgp_status want;
    } cases[] = {{{0, 0}, 0, CGP_OK},
                 {{th_at, th_at}, 1e-200, CGP_ERR_BAD_FORMAT},
                 {{s_at, s_at + D * 8}, 1.7e308, CGP_ERR_BAD_FORMAT},
                 {{l11_at, l22_at}, 1e300, CGP_ERR_BAD_FORMAT},
                 {{th_at, th_at}, 1e200, CGP_OK}};
    unsigned char *copy = malloc(w.size);
    for (size_t c = 0; c < sizeof cases / sizeof *cases; ++c) {
        memcpy(copy, w.data, w.size);
        if (cases[c].at[0])
            for (int k = 0; k < 2; ++k) memcpy(copy + cases[c].at[k], &cases[c].v, 8);
        cgp_reader r;
        cgp_reader_init(&r, copy, w.size, "GP section");
        cgp_gp *back = NULL;
        CHECK_STATUS(cgp_gp_read(&r, NULL, &back, &e), cases[c].want, e);
        if (back) {
            CHECK_STATUS(cgp_gp_predict(back, 1, X, U, &V, 1, &e), CGP_OK, e);
            CHECK(isfinite(U[0]) && isfinite(U[1]) && isfinite(U[2]) && isfinite(V));
        } else {
            CHECK(strstr(e.msg, "predict tables") != NULL);
        }
        cgp_gp_destroy(back);
    }
    free(copy);
    cgp_writer_free(&w);
    cgp_gp_destroy(gp);
}

/* The GP reproduces its training targets when the noise is small, and the identity mean returns x far away. */
TEST(test_properties) {
    enum { N = 8, D = 3 };
    double S[N * D], T[N * D];
    make_data(N, D, D, S, T);
    cgp_gp_opts o = cgp_gp_opts_default();
    o.noise = 1e-8;
    o.length_scale = 1.0;
    cgp_gp *gp = NULL;
    cgp_error e;
    cgp_gp_create(&o, &gp, &e);
    double theta[2] = {1.0, 1.0};
    CHECK_STATUS(cgp_gp_fit(gp, N, D, S, D, T, theta, 0, &e), CGP_OK, e);
    double U[N * D], V[N];
    cgp_gp_predict(gp, N, S, U, V, 0, &e);
    for (int i = 0; i < N * D; ++i) CHECK_NEAR(U[i], T[i], 1e-5);
    for (int i = 0; i < N; ++i) CHECK(V[i] < 1e-6 && V[i] > 0);
    double far[D] = {1e3, -1e3, 1e3}, u[D], v;
    cgp_gp_predict(gp, 1, far, u, &v, 1, &e);
    for (int j = 0; j < D; ++j) CHECK_NEAR(u[j], far[j], 1e-12);
    CHECK_NEAR(v, 1.0, 1e-12);
    const double *St = cgp_gp_train_inputs(gp);
    CHECK(St != NULL && St != S && memcmp(St, S, sizeof S) == 0);
    CHECK(cgp_gp_n(gp) == N && cgp_gp_d_in(gp) == D && cgp_gp_d_out(gp) == D && cgp_gp_noise(gp) == 1e-8);
    /* the mean edit of the training pairs, against a plain loop */
    double me[D], ref[D] = {0, 0, 0};
    for (int i = 0; i < N; ++i)
        for (int j = 0; j < D; ++j) ref[j] += (T[i * D + j] - S[i * D + j]) / N;
    CHECK_STATUS(cgp_gp_mean_edit(gp, me, D, &e), CGP_OK, e);
    for (int j = 0; j < D; ++j) CHECK_NEAR(me[j], ref[j], 1e-12);
    CHECK_STATUS(cgp_gp_mean_edit(gp, me, D - 1, &e), CGP_ERR_INVALID_ARG, e);
    CHECK_STATUS(cgp_gp_mean_edit(gp, NULL, D, &e), CGP_ERR_INVALID_ARG, e);
    cgp_gp_destroy(gp);
    cgp_gp_create(&o, &gp, &e);
    CHECK_STATUS(cgp_gp_mean_edit(gp, me, D, &e), CGP_ERR_BAD_STATE, e);
    cgp_gp_destroy(gp);
}

/* Duplicate frames with no noise: jitter escalation rescues it; without jitter it is NOT_POSDEF. */
TEST(test_conditioning) {
    enum { N = 6, D = 2 };
    double S[N * D] = {0, 0, 0, 0, 1, 0, 1, 0, 0, 1, 0, 1}, T[N * D];
    for (int i = 0; i < N * D; ++i) T[i] = S[i] + 0.1;
    cgp_gp_opts o = cgp_gp_opts_default();
    o.noise = 0;
    cgp_gp *gp = NULL;
    cgp_error e;
    cgp_gp_create(&o, &gp, &e);
    double theta[2] = {1.0, 1.0};
    CHECK_STATUS(cgp_gp_fit(gp, N, D, S, D, T, theta, 0, &e), CGP_OK, e);
    CHECK(cgp_gp_jitter(gp) > 0 && cgp_gp_jitter(gp) <= 1e-6);
    cgp_gp_destroy(gp);
    o.max_jitter = 0;
    cgp_gp_create(&o, &gp, &e);
    CHECK_STATUS(cgp_gp_fit(gp, N, D, S, D, T, theta, 0, &e), CGP_ERR_NOT_POSDEF, e);
    CHECK(!cgp_gp_is_fitted(gp));
    cgp_gp_destroy(gp);
}

/* Every bad-input case returns its status with a message and leaves the handle as it was. */
/* The fit's progress: after each likelihood evaluation, rising fractions ending at 1 once fitted, the same theta
 * bit for bit with a callback; a cancel at the first call returns CANCELLED and keeps the previous fit. */
TEST(test_fit_progress_and_cancel) {
    enum { N = 40, DI = 3 };
    double S[N * DI], T[N * DI], S2[N * DI], T2[N * DI], ref[8], th[8], th2[8];
    make_data(N, DI, DI, S, T);
    make_data(N, DI, DI, S2, T2);
    cgp_gp *a = make_gp(CGP_GP_MEAN_IDENTITY, 1, 1), *b = make_gp(CGP_GP_MEAN_IDENTITY, 1, 1);
    CHECK(a && b);
    if (!a || !b) return;
    cgp_error e;
    const size_t nt = cgp_gp_n_theta(a, DI);
    CHECK_STATUS(cgp_gp_fit(a, N, DI, S, DI, T, NULL, 1, &e), CGP_OK, e);
    CHECK_STATUS(cgp_gp_get_theta(a, ref, nt, &e), CGP_OK, e);
    progress_log log = progress_log_make(-1);
    CHECK_STATUS(cgp_gp_set_progress(b, progress_log_call, &log, &e), CGP_OK, e);
    CHECK_STATUS(cgp_gp_fit(b, N, DI, S, DI, T, NULL, 1, &e), CGP_OK, e);
    CHECK_STATUS(cgp_gp_get_theta(b, th, nt, &e), CGP_OK, e);
    CHECK(memcmp(ref, th, nt * sizeof(double)) == 0);
    CHECK(log.calls >= 3 && log.increasing && log.last == 1.0);
    /* cancelled at once: the handle keeps the fit it had */
    progress_log stop = progress_log_make(1);
    CHECK_STATUS(cgp_gp_set_progress(b, progress_log_call, &stop, &e), CGP_OK, e);
    CHECK_STATUS(cgp_gp_fit(b, N, DI, S2, DI, T2, NULL, 1, &e), CGP_ERR_CANCELLED, e);
    CHECK(stop.calls == 1 && stop.last < 1.0 && strstr(e.msg, "cancelled") != NULL);
    CHECK(cgp_gp_is_fitted(b));
    CHECK_STATUS(cgp_gp_get_theta(b, th2, nt, &e), CGP_OK, e);
    CHECK(memcmp(th2, ref, nt * sizeof(double)) == 0);
    /* fixed theta: no evaluations, one call at the end; cancelling there keeps the previous fit too */
    progress_log fixed = progress_log_make(-1);
    CHECK_STATUS(cgp_gp_set_progress(b, progress_log_call, &fixed, &e), CGP_OK, e);
    CHECK_STATUS(cgp_gp_fit(b, N, DI, S, DI, T, ref, 0, &e), CGP_OK, e);
    CHECK(fixed.calls == 1 && fixed.last == 1.0);
    cgp_gp *c = make_gp(CGP_GP_MEAN_IDENTITY, 1, 1);
    progress_log late = progress_log_make(1);
    CHECK_STATUS(cgp_gp_set_progress(c, progress_log_call, &late, &e), CGP_OK, e);
    CHECK_STATUS(cgp_gp_fit(c, N, DI, S, DI, T, ref, 0, &e), CGP_ERR_CANCELLED, e);
    CHECK(!cgp_gp_is_fitted(c));
    CHECK_STATUS(cgp_gp_set_progress(NULL, NULL, NULL, &e), CGP_ERR_INVALID_ARG, e);
    cgp_gp_destroy(a);
    cgp_gp_destroy(b);
    cgp_gp_destroy(c);
}

TEST(test_bad_input) {
    enum { N = 5, D = 2 };
    double S[N * D], T[N * D], T3[N * 3], theta[2] = {1, 1}, bad[2] = {1, -1}, nanv[2] = {1, NAN};
    make_data(N, D, D, S, T);
    for (int i = 0; i < N * 3; ++i) T3[i] = 0.1 * i;
    cgp_error e;
    cgp_gp *gp = NULL;
    cgp_gp_opts o = cgp_gp_opts_default();
    CHECK_STATUS(cgp_gp_create(&o, NULL, &e), CGP_ERR_INVALID_ARG, e);
    cgp_gp_opts z;
    memset(&z, 0, sizeof z);
    CHECK_STATUS(cgp_gp_create(&z, &gp, &e), CGP_ERR_UNINITIALIZED_OPTS, e);
    CHECK(gp == NULL);
    o.noise = -1;
    CHECK_STATUS(cgp_gp_create(&o, &gp, &e), CGP_ERR_INVALID_ARG, e);
    o = cgp_gp_opts_default();
    o.max_iter = 0;
    CHECK_STATUS(cgp_gp_create(&o, &gp, &e), CGP_ERR_INVALID_ARG, e);
    o = cgp_gp_opts_default();
    o.n_starts = 0;
    CHECK_STATUS(cgp_gp_create(&o, &gp, &e), CGP_ERR_INVALID_ARG, e);
    o = cgp_gp_opts_default();
    o.mean = (cgp_gp_mean)7;
    CHECK_STATUS(cgp_gp_create(&o, &gp, &e), CGP_ERR_INVALID_ARG, e);
    o = cgp_gp_opts_default();
    o.min_lengthscale_rel = NAN;
    CHECK_STATUS(cgp_gp_create(&o, &gp, &e), CGP_ERR_INVALID_ARG, e);
    o = cgp_gp_opts_default();
    o.noise = 0;
    o.learn_noise = 1;
    CHECK_STATUS(cgp_gp_create(&o, &gp, &e), CGP_ERR_INVALID_ARG, e);

    CHECK_STATUS(cgp_gp_create(NULL, &gp, &e), CGP_OK, e);
    double x[D] = {0, 0}, u[D], v, ls;
    /* before fit */
    CHECK_STATUS(cgp_gp_predict(gp, 1, x, u, &v, 1, &e), CGP_ERR_BAD_STATE, e);
    CHECK_STATUS(cgp_gp_neg_log_prob(gp, 1, x, x, &ls, NULL, 1, &e), CGP_ERR_BAD_STATE, e);
    CHECK_STATUS(cgp_gp_nlml(gp, NULL, &v, NULL, &e), CGP_ERR_BAD_STATE, e);
    CHECK_STATUS(cgp_gp_get_theta(gp, theta, 2, &e), CGP_ERR_BAD_STATE, e);
    /* fit */
    CHECK_STATUS(cgp_gp_fit(NULL, N, D, S, D, T, theta, 0, &e), CGP_ERR_INVALID_ARG, e);
    CHECK_STATUS(cgp_gp_fit(gp, N, D, NULL, D, T, theta, 0, &e), CGP_ERR_INVALID_ARG, e);
    CHECK_STATUS(cgp_gp_fit(gp, N, D, S, D, NULL, theta, 0, &e), CGP_ERR_INVALID_ARG, e);
    CHECK_STATUS(cgp_gp_fit(gp, 0, D, S, D, T, theta, 0, &e), CGP_ERR_INVALID_ARG, e);
    CHECK_STATUS(cgp_gp_fit(gp, N, 0, S, D, T, theta, 0, &e), CGP_ERR_INVALID_ARG, e);
    CHECK_STATUS(cgp_gp_fit(gp, N, D, S, 0, T, theta, 0, &e), CGP_ERR_INVALID_ARG, e);
    CHECK_STATUS(cgp_gp_fit(gp, N, D, S, 3, T3, theta, 0, &e), CGP_ERR_INVALID_ARG, e); /* identity: D' != D */
    CHECK_STATUS(cgp_gp_fit(gp, N, D, S, D, T, NULL, 0, &e), CGP_ERR_INVALID_ARG, e);
    CHECK_STATUS(cgp_gp_fit(gp, N, D, S, D, T, bad, 0, &e), CGP_ERR_INVALID_ARG, e);
    CHECK(strstr(e.msg, "theta") != NULL);
    CHECK_STATUS(cgp_gp_fit(gp, N, D, S, D, T, nanv, 1, &e), CGP_ERR_NONFINITE, e);
    double Sn[N * D];
    memcpy(Sn, S, sizeof Sn);
    Sn[3] = INFINITY;
    CHECK_STATUS(cgp_gp_fit(gp, N, D, Sn, D, T, theta, 0, &e), CGP_ERR_NONFINITE, e);
    CHECK(strstr(e.msg, "S") != NULL);
    double Tn[N * D];
    memcpy(Tn, T, sizeof Tn);
    Tn[0] = NAN;
    CHECK_STATUS(cgp_gp_fit(gp, N, D, S, D, Tn, theta, 0, &e), CGP_ERR_NONFINITE, e);
    CHECK(!cgp_gp_is_fitted(gp));

    /* a good fit, then failed calls leave it unchanged */
    CHECK_STATUS(cgp_gp_fit(gp, N, D, S, D, T, theta, 0, &e), CGP_OK, e);
    double u0[D], v0;
    cgp_gp_predict(gp, 1, x, u0, &v0, 1, &e);
    CHECK_STATUS(cgp_gp_fit(gp, N, D, Sn, D, T, theta, 0, &e), CGP_ERR_NONFINITE, e);
    CHECK_STATUS(cgp_gp_fit(gp, N, D, S, D, T, bad, 0, &e), CGP_ERR_INVALID_ARG, e);
    CHECK(cgp_gp_is_fitted(gp) && cgp_gp_n(gp) == N);
    cgp_gp_predict(gp, 1, x, u, &v, 1, &e);
    CHECK(memcmp(u, u0, sizeof u) == 0 && v == v0);

    /* predict / neg_log_prob / nlml / get_theta */
    double xn[D] = {0, NAN};
    CHECK_STATUS(cgp_gp_predict(NULL, 1, x, u, &v, 1, &e), CGP_ERR_INVALID_ARG, e);
    CHECK_STATUS(cgp_gp_predict(gp, 1, NULL, u, &v, 1, &e), CGP_ERR_INVALID_ARG, e);
    CHECK_STATUS(cgp_gp_predict(gp, 0, x, u, &v, 1, &e), CGP_ERR_INVALID_ARG, e);
    CHECK_STATUS(cgp_gp_predict(gp, 1, x, NULL, NULL, 1, &e), CGP_ERR_INVALID_ARG, e);
    CHECK_STATUS(cgp_gp_predict(gp, 1, xn, u, &v, 1, &e), CGP_ERR_NONFINITE, e);
    CHECK_STATUS(cgp_gp_neg_log_prob(gp, 1, NULL, x, &ls, NULL, 1, &e), CGP_ERR_INVALID_ARG, e);
    CHECK_STATUS(cgp_gp_neg_log_prob(gp, 1, x, x, NULL, NULL, 1, &e), CGP_ERR_INVALID_ARG, e);
    CHECK_STATUS(cgp_gp_neg_log_prob(gp, 1, xn, x, &ls, NULL, 1, &e), CGP_ERR_NONFINITE, e);
    CHECK(strstr(e.msg, "Y") != NULL);
    CHECK_STATUS(cgp_gp_neg_log_prob(gp, 1, x, xn, &ls, NULL, 1, &e), CGP_ERR_NONFINITE, e);
    CHECK_STATUS(cgp_gp_nlml(gp, NULL, NULL, NULL, &e), CGP_ERR_INVALID_ARG, e);
    CHECK_STATUS(cgp_gp_nlml(gp, bad, &v, NULL, &e), CGP_ERR_INVALID_ARG, e);
    CHECK_STATUS(cgp_gp_nlml(gp, nanv, &v, NULL, &e), CGP_ERR_NONFINITE, e);
    double th[3];
    CHECK_STATUS(cgp_gp_get_theta(gp, th, 3, &e), CGP_ERR_INVALID_ARG, e);
    CHECK_STATUS(cgp_gp_get_theta(gp, NULL, 2, &e), CGP_ERR_INVALID_ARG, e);
    /* a NULL cgp_error is allowed */
    CHECK(cgp_gp_predict(gp, 0, x, u, &v, 1, NULL) == CGP_ERR_INVALID_ARG);
    cgp_gp_destroy(gp);
}

/* Allocation failure at every allocation of create and fit: OUT_OF_MEMORY, nothing leaked (ASan checks). */
TEST(test_alloc_failure) {
    enum { N = 20, D = 3 };
    double S[N * D], T[N * D];
    make_data(N, D, D, S, T);
    int succeeded = 0;
    for (size_t budget = 0; budget < 40 && !succeeded; ++budget) {
        cgp_allocation_limit lim;
        cgp_allocator limited;
        cgp_gp_opts o = cgp_gp_opts_default();
        cgp_error e;
        CHECK_STATUS(cgp_allocator_limit(&lim, NULL, budget, CGP_NO_LIMIT, &limited, &e), CGP_OK, e);
        o.allocator = &limited;
        cgp_gp *gp = NULL;
        cgp_status st = cgp_gp_create(&o, &gp, &e);
        if (st == CGP_OK) {
            st = cgp_gp_fit(gp, N, D, S, D, T, NULL, 1, &e);
            if (st == CGP_OK) {
                double f;
                st = cgp_gp_nlml(gp, NULL, &f, NULL, &e);
            }
            if (st == CGP_OK) succeeded = 1;
        }
        CHECK(st == CGP_OK || (st == CGP_ERR_OUT_OF_MEMORY && lim.refused > 0));
        cgp_gp_destroy(gp);
        CHECK(lim.live_allocations == 0);
    }
    CHECK(succeeded);
}

/* cgp_gp_write / cgp_gp_read: a read model predicts bit-identically; every truncation and damage is refused. */
TEST(test_serial_round_trip) {
    enum { N = 9, D = 3, M = 7 };
    double S[N * D], T[N * D], X[M * D];
    make_data(N, D, D, S, T);
    for (int i = 0; i < M * D; ++i) X[i] = test_normal(&seed_);
    for (int variant = 0; variant < 3; ++variant) {
        cgp_gp_opts o = cgp_gp_opts_default();
        o.ard = variant == 1;
        o.learn_noise = variant == 1;
        o.mean = variant == 2 ? CGP_GP_MEAN_ZERO : CGP_GP_MEAN_IDENTITY;
        o.n_starts = 2;
        cgp_gp *gp = NULL, *back = NULL;
        cgp_error e;
        CHECK_STATUS(cgp_gp_create(&o, &gp, &e), CGP_OK, e);
        CHECK_STATUS(cgp_gp_fit(gp, N, D, S, D, T, NULL, 1, &e), CGP_OK, e);
        cgp_writer w;
        cgp_writer_init(&w, NULL);
        CHECK_STATUS(cgp_gp_write(gp, &w, &e), CGP_OK, e);
        /* through the file container, as a style file would */
        cgp_section sec = {CGP_GP_SECTION, CGP_GP_SECTION_VERSION, w.data, w.size};
        cgp_writer file;
        cgp_writer_init(&file, NULL);
        cgp_container_write(&file, CGP_FOURCC('T', 'E', 'S', 'T'), &sec, 1);
        cgp_section got[4];
        size_t ns = 0;
        CHECK_STATUS(cgp_container_parse(file.data, file.size, CGP_FOURCC('T', 'E', 'S', 'T'), got, 4, &ns, &e),
                     CGP_OK, e);
        const cgp_section *gs = cgp_find_section(got, ns, CGP_GP_SECTION);
        CHECK(gs != NULL);
        cgp_reader r;
        cgp_reader_init(&r, gs->data, gs->size, "GP section");
        CHECK_STATUS(cgp_gp_read(&r, NULL, &back, &e), CGP_OK, e);
        CHECK_STATUS(cgp_reader_finish(&r, &e), CGP_OK, e);
        CHECK(back != NULL && cgp_gp_is_fitted(back));
        size_t nt = cgp_gp_n_theta(gp, D);
        double th1[8], th2[8], U1[M * D], U2[M * D], V1[M], V2[M], f1, f2, g1[8], g2[8];
        cgp_gp_get_theta(gp, th1, nt, &e);
        CHECK_STATUS(cgp_gp_get_theta(back, th2, nt, &e), CGP_OK, e);
        CHECK(memcmp(th1, th2, nt * sizeof *th1) == 0);
        cgp_gp_predict(gp, M, X, U1, V1, 1, &e);
        CHECK_STATUS(cgp_gp_predict(back, M, X, U2, V2, 2, &e), CGP_OK, e);
        CHECK(memcmp(U1, U2, sizeof U1) == 0 && memcmp(V1, V2, sizeof V1) == 0);
        cgp_gp_nlml(gp, NULL, &f1, g1, &e);
        CHECK_STATUS(cgp_gp_nlml(back, NULL, &f2, g2, &e), CGP_OK, e);
        CHECK(f1 == f2 && memcmp(g1, g2, nt * sizeof *g1) == 0);
        CHECK(memcmp(cgp_gp_train_inputs(back), S, sizeof S) == 0);
        CHECK(cgp_gp_noise(back) == cgp_gp_noise(gp) && cgp_gp_jitter(back) == cgp_gp_jitter(gp));
        cgp_gp_destroy(back);
        back = NULL;

        /* every truncation is refused, nothing leaks */
        int refused = 1;
        for (size_t len = 0; len < w.size; ++len) {
            cgp_reader_init(&r, w.data, len, "GP section");
            cgp_status st = cgp_gp_read(&r, NULL, &back, &e);
            refused &= st == CGP_ERR_BAD_FORMAT && back == NULL;
            cgp_gp_destroy(back);
            back = NULL;
        }
        CHECK(refused);
        if (variant == 0) {
            /* damage: a negative factor diagonal (the last double), a NaN input, a newer version, bad options */
            unsigned char *copy = malloc(w.size);
            double bad = -1.0;
            memcpy(copy, w.data, w.size);
            memcpy(copy + w.size - 8, &bad, 8);
            cgp_reader_init(&r, copy, w.size, "GP section");
            CHECK_STATUS(cgp_gp_read(&r, NULL, &back, &e), CGP_ERR_BAD_FORMAT, e);
            memcpy(copy, w.data, w.size);
            uint32_t v2 = CGP_GP_SECTION_VERSION + 1;
            memcpy(copy, &v2, 4);
            cgp_reader_init(&r, copy, w.size, "GP section");
            CHECK_STATUS(cgp_gp_read(&r, NULL, &back, &e), CGP_ERR_UNSUPPORTED_VERSION, e);
            memcpy(copy, w.data, w.size);
            copy[20] = 9; /* the mean enum */
            cgp_reader_init(&r, copy, w.size, "GP section");
            CHECK_STATUS(cgp_gp_read(&r, NULL, &back, &e), CGP_ERR_BAD_FORMAT, e);
            memcpy(copy, w.data, w.size);
            double nanv = NAN;
            /* the header, then 3 u64 sizes, then theta (2) + 3 */
            memcpy(copy + GP_HEADER_BYTES + 24 + 5 * 8, &nanv, 8); /* S[0] */
            cgp_reader_init(&r, copy, w.size, "GP section");
            CHECK_STATUS(cgp_gp_read(&r, NULL, &back, &e), CGP_ERR_BAD_FORMAT, e);
            CHECK(back == NULL);
            CHECK_STATUS(cgp_gp_read(NULL, NULL, &back, &e), CGP_ERR_INVALID_ARG, e);
            free(copy);
        }
        cgp_writer_free(&w);
        cgp_writer_free(&file);
        cgp_gp_destroy(gp);
    }
    /* an unfitted GP round-trips as unfitted, with its options */
    cgp_gp_opts o = cgp_gp_opts_default();
    o.noise = 0.5;
    o.length_scale = 1.0;
    cgp_gp *gp = NULL, *back = NULL;
    cgp_error e;
    cgp_gp_create(&o, &gp, &e);
    cgp_writer w;
    cgp_writer_init(&w, NULL);
    CHECK_STATUS(cgp_gp_write(gp, &w, &e), CGP_OK, e);
    cgp_reader r;
    cgp_reader_init(&r, w.data, w.size, "GP section");
    CHECK_STATUS(cgp_gp_read(&r, NULL, &back, &e), CGP_OK, e);
    CHECK_STATUS(cgp_reader_finish(&r, &e), CGP_OK, e);
    CHECK(back && !cgp_gp_is_fitted(back));
    double th[2] = {1, 1};
    CHECK_STATUS(cgp_gp_fit(back, N, D, S, D, T, th, 0, &e), CGP_OK, e);
    CHECK(cgp_gp_noise(back) == 0.5);
    cgp_gp_destroy(back);
    cgp_gp_destroy(gp);
    cgp_writer_free(&w);
}

/* Unit-free: S and T scaled by s give theta scaled by (s, s^2), U by s, V by s^2, the same confidence, with the
 * default options (length scale from the data), isotropic and ARD; and inputs near the double range fit. */
TEST(test_scale_equivariance) {
    enum { N = 12, D = 3, P = 4 };
    double S[N * D], T[N * D], X[P * D];
    make_data(N, D, D, S, T);
    for (int i = 0; i < P * D; ++i) X[i] = 1.1 * test_normal(&seed_);
    const double scales[] = {1e-3, 1e-2, 1.0 / 25.4, 1e3, 1e100};
    for (int ard = 0; ard < 2; ++ard) {
        cgp_gp_opts o = cgp_gp_opts_default();
        o.ard = ard;
        cgp_gp *ref = NULL;
        cgp_error e;
        CHECK_STATUS(cgp_gp_create(&o, &ref, &e), CGP_OK, e);
        CHECK_STATUS(cgp_gp_fit(ref, N, D, S, D, T, NULL, 1, &e), CGP_OK, e);
        double th[D + 2], U0[P * D], V0[P];
        size_t nt = cgp_gp_n_theta(ref, D), nl = ard ? D : 1;
        CHECK_STATUS(cgp_gp_get_theta(ref, th, nt, &e), CGP_OK, e);
        CHECK_STATUS(cgp_gp_predict(ref, P, X, U0, V0, 1, &e), CGP_OK, e);
        for (size_t k = 0; k < sizeof scales / sizeof *scales; ++k) {
            double sc = scales[k], Ss[N * D], Ts[N * D], Xs[P * D], ths[D + 2], U[P * D], V[P];
            for (int i = 0; i < N * D; ++i) { Ss[i] = S[i] * sc; Ts[i] = T[i] * sc; }
            for (int i = 0; i < P * D; ++i) Xs[i] = X[i] * sc;
            cgp_gp *gp = NULL;
            CHECK_STATUS(cgp_gp_create(&o, &gp, &e), CGP_OK, e);
            CHECK_STATUS(cgp_gp_fit(gp, N, D, Ss, D, Ts, NULL, 1, &e), CGP_OK, e);
            CHECK_STATUS(cgp_gp_get_theta(gp, ths, nt, &e), CGP_OK, e);
            /* theta to the optimiser's own precision (a flat ARD direction moves by ~2e-9 with the last-bit
             * differences of S / L); the predictions, which are what a user sees, to 1e-9 */
            for (size_t j = 0; j < nt; ++j) CHECK(rel_err(ths[j], th[j] * (j < nl ? sc : sc * sc)) <= 1e-8);
            CHECK(rel_err(cgp_gp_noise(gp), cgp_gp_noise(ref) * sc * sc) <= 1e-9);
            CHECK(rel_err(cgp_gp_length_scale(gp), cgp_gp_length_scale(ref) * sc) <= 1e-12);
            CHECK_STATUS(cgp_gp_predict(gp, P, Xs, U, V, 1, &e), CGP_OK, e);
            for (int i = 0; i < P; ++i) {
                for (int j = 0; j < D; ++j) CHECK(fabs(U[i * D + j] - U0[i * D + j] * sc) <= 1e-9 * sc * (1 + fabs(U0[i * D + j])));
                /* confidence 1 - V / theta2 is unitless (with ARD, a flat length-scale direction is fixed only
                 * to the optimiser's tolerance: 1e-8) */
                CHECK(fabs((1 - V[i] / ths[nl]) - (1 - V0[i] / th[nl])) <= (ard ? 1e-8 : 1e-9));
            }
            cgp_gp_destroy(gp);
        }
        cgp_gp_destroy(ref);
    }
    /* lengths whose squares leave the double range are refused, promptly, with the range in the message */
    double Sb[N * D], Tb[N * D];
    for (int i = 0; i < N * D; ++i) { Sb[i] = S[i] * 1e160; Tb[i] = T[i] * 1e160; }
    cgp_gp *gp = make_gp(CGP_GP_MEAN_IDENTITY, 0, 0);
    cgp_gp_opts o = cgp_gp_opts_default();
    cgp_gp_destroy(gp);
    gp = NULL;
    cgp_error e;
    CHECK_STATUS(cgp_gp_create(&o, &gp, &e), CGP_OK, e);
    CHECK_STATUS(cgp_gp_fit(gp, N, D, Sb, D, Tb, NULL, 1, &e), CGP_ERR_INVALID_ARG, e);
    CHECK(strstr(e.msg, "length scale") != NULL && !cgp_gp_is_fitted(gp));
    cgp_gp_destroy(gp);
}

/* The section of w (version 3, nt hyper-parameters) as version 2 wrote it (no kernel: the u32 at GP_KERNEL_AT) or
 * as version 1 (neither the length scale at byte 12 nor the fit's after theta, noise and jitter), into out;
 * returns its size. */
static size_t older_gp_section(const cgp_writer *w, size_t nt, uint32_t version, unsigned char *out) {
    const size_t fit_ls = GP_HEADER_BYTES + 24 + 8 * (nt + 2);
    size_t k = 0;
    for (size_t i = 0; i < w->size; ++i) {
        const int kernel = i >= GP_KERNEL_AT && i < GP_KERNEL_AT + 4;
        const int lengths = (i >= 12 && i < 20) || (i >= fit_ls && i < fit_ls + 8);
        if (!kernel && !(version == 1 && lengths)) out[k++] = w->data[i];
    }
    memcpy(out, &version, 4);
    return k;
}

/* A GP section of version 1 (before unit-free constants: no length scales) still reads, with a length scale of
 * 1 (its noise was sigma^2 itself), and one of version 2 (before the Matern kernel) as it was written; both as the
 * SE kernel, predicting bit-identically to the same model written as version 3. */
TEST(test_reads_version_1_sections) {
    enum { N = 9, D = 3, P = 4 };
    double S[N * D], T[N * D], X[P * D];
    make_data(N, D, D, S, T);
    for (int i = 0; i < P * D; ++i) X[i] = test_normal(&seed_);
    cgp_gp *gp = make_gp(CGP_GP_MEAN_IDENTITY, 0, 0);
    cgp_error e;
    CHECK_STATUS(cgp_gp_fit(gp, N, D, S, D, T, NULL, 1, &e), CGP_OK, e);
    cgp_writer w;
    cgp_writer_init(&w, NULL);
    CHECK_STATUS(cgp_gp_write(gp, &w, &e), CGP_OK, e);
    unsigned char *old = malloc(w.size);
    for (uint32_t version = 1; version <= 2; ++version) {
        const size_t k = older_gp_section(&w, 2, version, old);
        cgp_reader r;
        cgp_gp *back = NULL;
        cgp_reader_init(&r, old, k, version == 1 ? "GP section v1" : "GP section v2");
        CHECK_STATUS(cgp_gp_read(&r, NULL, &back, &e), CGP_OK, e);
        CHECK_STATUS(cgp_reader_finish(&r, &e), CGP_OK, e);
        CHECK(cgp_gp_length_scale(back) == (version == 1 ? 1.0 : cgp_gp_length_scale(gp)) &&
              cgp_gp_noise(back) == cgp_gp_noise(gp));
        cgp_gp_opts o;
        CHECK_STATUS(cgp_gp_get_opts(back, &o, &e), CGP_OK, e);
        CHECK(o.kernel == CGP_GP_KERNEL_SE);
        double U1[P * D], U2[P * D], V1[P], V2[P];
        CHECK_STATUS(cgp_gp_predict(gp, P, X, U1, V1, 1, &e), CGP_OK, e);
        CHECK_STATUS(cgp_gp_predict(back, P, X, U2, V2, 1, &e), CGP_OK, e);
        CHECK(memcmp(U1, U2, sizeof U1) == 0 && memcmp(V1, V2, sizeof V1) == 0);
        cgp_gp_destroy(back);
    }
    free(old);
    cgp_writer_free(&w);
    cgp_gp_destroy(gp);
}

/* theta by name: cgp_gp_lengthscales / cgp_gp_magnitude / cgp_gp_is_ard against the layout of cgp_gp_get_theta
 * documented in cgp.h (length-scales, theta2, then sigma^2 with learn_noise), iso and ARD, and the refusals. */
TEST(test_named_theta) {
    enum { N = 8, DD = 3 };
    double S[N * DD], T[N * DD];
    for (int i = 0; i < N * DD; ++i) S[i] = sin(0.7 * i) + 0.1 * i, T[i] = S[i] + 0.2 * cos(1.3 * i);
    for (int ard = 0; ard <= 1; ++ard) {
        cgp_gp_opts o = cgp_gp_opts_default();
        o.ard = ard;
        o.learn_noise = 1;
        cgp_gp *gp = NULL;
        cgp_error e;
        CHECK_STATUS(cgp_gp_create(&o, &gp, &e), CGP_OK, e);
        double ls[DD], th[DD + 2];
        CHECK(cgp_gp_n_lengthscales(gp) == 0 && isnan(cgp_gp_magnitude(gp)) && cgp_gp_is_ard(gp) == ard);
        CHECK_STATUS(cgp_gp_lengthscales(gp, ls, 1, &e), CGP_ERR_BAD_STATE, e);
        CHECK_STATUS(cgp_gp_fit(gp, N, DD, S, DD, T, NULL, 1, &e), CGP_OK, e);
        const size_t nl = ard ? DD : 1, nt = cgp_gp_n_theta(gp, DD);
        CHECK(cgp_gp_n_lengthscales(gp) == nl && nt == nl + 2);
        CHECK_STATUS(cgp_gp_get_theta(gp, th, nt, &e), CGP_OK, e);
        CHECK_STATUS(cgp_gp_lengthscales(gp, ls, nl, &e), CGP_OK, e);
        for (size_t j = 0; j < nl; ++j) CHECK(ls[j] == th[j]);
        CHECK(cgp_gp_magnitude(gp) == th[nl] && cgp_gp_noise(gp) == th[nl + 1]);
        CHECK_STATUS(cgp_gp_lengthscales(gp, ls, nl + 1, &e), CGP_ERR_INVALID_ARG, e);
        CHECK_STATUS(cgp_gp_lengthscales(gp, NULL, nl, &e), CGP_ERR_INVALID_ARG, e);
        cgp_gp_destroy(gp);
    }
    CHECK(cgp_gp_is_ard(NULL) == 0 && cgp_gp_n_lengthscales(NULL) == 0 && isnan(cgp_gp_magnitude(NULL)));
}

/* cgp_gp_copy: an independent handle with the same options that predicts bit-identically; the original may go. */
TEST(test_copy) {
    enum { N = 9, DD = 4 };
    double S[N * DD], T[N * DD], X[3 * DD], U0[3 * DD], U1[3 * DD], V0[3], V1[3];
    for (int i = 0; i < N * DD; ++i) S[i] = cos(0.9 * i) + 0.05 * i, T[i] = S[i] + 0.3 * sin(0.4 * i);
    for (int i = 0; i < 3 * DD; ++i) X[i] = 0.5 * sin(1.1 * i);
    cgp_gp_opts o = cgp_gp_opts_default();
    o.ard = 1;
    o.n_starts = 2;
    cgp_gp *gp = NULL, *cp = NULL, *ucp = NULL;
    cgp_error e;
    CHECK_STATUS(cgp_gp_create(&o, &gp, &e), CGP_OK, e);
    CHECK_STATUS(cgp_gp_copy(gp, NULL, &ucp, &e), CGP_OK, e); /* unfitted: options only */
    CHECK(ucp && !cgp_gp_is_fitted(ucp) && cgp_gp_is_ard(ucp));
    CHECK_STATUS(cgp_gp_fit(gp, N, DD, S, DD, T, NULL, 1, &e), CGP_OK, e);
    CHECK_STATUS(cgp_gp_predict(gp, 3, X, U0, V0, 1, &e), CGP_OK, e);
    CHECK_STATUS(cgp_gp_copy(gp, NULL, &cp, &e), CGP_OK, e);
    cgp_gp_destroy(gp);
    CHECK_STATUS(cgp_gp_predict(cp, 3, X, U1, V1, 1, &e), CGP_OK, e);
    CHECK(memcmp(U0, U1, sizeof U0) == 0 && memcmp(V0, V1, sizeof V0) == 0);
    cgp_gp_opts got;
    CHECK_STATUS(cgp_gp_get_opts(cp, &got, &e), CGP_OK, e);
    CHECK(got.ard == 1 && got.n_starts == 2 && got.noise == o.noise && got.mean == o.mean);
    cgp_gp_destroy(cp);
    CHECK_STATUS(cgp_gp_copy(NULL, NULL, &cp, &e), CGP_ERR_INVALID_ARG, e);
    CHECK(cp == NULL);
    CHECK_STATUS(cgp_gp_get_opts(NULL, &got, &e), CGP_ERR_INVALID_ARG, e);
    cgp_gp_destroy(ucp);
}

/* cgp_gp_median_distance against the median of the pairwise distances written out (odd and even pair counts),
 * its fallbacks (one row, coinciding rows: 1) and every refused argument */
static void test_median_distance(void) {
    enum { D = 3, NMAX = 7 };
    double X[NMAX * D], med = 0;
    cgp_error e;
    for (int i = 0; i < NMAX * D; ++i) X[i] = sin(1.7 * i + 0.3) * 40.0 + (i % 5);
    for (int n = 2; n <= NMAX; ++n) { /* 1, 3, 6, 10, 15, 21 pairs: odd and even counts */
        CHECK_STATUS(cgp_gp_median_distance((size_t)n, X, D, NULL, &med, &e), CGP_OK, e);
        CHECK(rel_err(med, reference_median_distance(X, n, D)) <= 1e-15);
    }
    CHECK_STATUS(cgp_gp_median_distance(1, X, D, NULL, &med, &e), CGP_OK, e);
    CHECK(med == 1.0);
    const double same[2 * D] = {1, 2, 3, 1, 2, 3};
    CHECK_STATUS(cgp_gp_median_distance(2, same, D, NULL, &med, &e), CGP_OK, e);
    CHECK(med == 1.0);
    double bad[2 * D] = {1, 2, 3, 1, NAN, 3};
    CHECK_STATUS(cgp_gp_median_distance(2, bad, D, NULL, &med, &e), CGP_ERR_NONFINITE, e);
    CHECK_STATUS(cgp_gp_median_distance(2, X, 0, NULL, &med, &e), CGP_ERR_INVALID_ARG, e);
    CHECK_STATUS(cgp_gp_median_distance(2, NULL, D, NULL, &med, &e), CGP_ERR_INVALID_ARG, e);
    CHECK_STATUS(cgp_gp_median_distance(2, X, D, NULL, NULL, &e), CGP_ERR_INVALID_ARG, e);
    CHECK_STATUS(cgp_gp_median_distance(SIZE_MAX, X, D, NULL, &med, &e), CGP_ERR_INVALID_ARG, e);
}

/* cgp_gp_kernel_matrix against Eq. 2 written with libm's exp (the GP's exp is within 2 ulp), iso and ARD, and
 * every refused argument */
static void test_kernel_matrix(void) {
    enum { M = 4, N = 3, D = 2 };
    const double A[M * D] = {0, 0, 1, 0, 0.3, -2, 5, 5}, B[N * D] = {0, 0, -1, 0.5, 2, 2};
    const double iso[1] = {0.7}, ard[D] = {0.7, 1.9};
    double K[M * N];
    cgp_error e;
    for (int pass = 0; pass < 2; ++pass) {
        const double *ell = pass ? ard : iso;
        CHECK_STATUS(cgp_gp_kernel_matrix(M, A, N, B, D, ell, pass ? D : 1, 2.5, K, M * N, &e), CGP_OK, e);
        for (int a = 0; a < M; ++a)
            for (int b = 0; b < N; ++b) {
                double r = 0;
                for (int j = 0; j < D; ++j) {
                    double t = (A[a * D + j] - B[b * D + j]) / ell[pass ? j : 0];
                    r += t * t;
                }
                CHECK(rel_err(K[a * N + b], 2.5 * exp(-0.5 * r)) <= 1e-13);
            }
    }
    CHECK(K[0] == 2.5); /* identical points: the magnitude exactly */
    /* bad input: status and no write past out */
    const double nan_ = NAN, zero = 0.0;
    CHECK_STATUS(cgp_gp_kernel_matrix(M, A, N, B, D, iso, 1, 1.0, K, M * N - 1, &e), CGP_ERR_INVALID_ARG, e);
    CHECK_STATUS(cgp_gp_kernel_matrix(M, A, N, B, D, iso, 3, 1.0, K, M * N, &e), CGP_ERR_INVALID_ARG, e);
    CHECK_STATUS(cgp_gp_kernel_matrix(M, A, N, B, 0, iso, 1, 1.0, K, M * N, &e), CGP_ERR_INVALID_ARG, e);
    CHECK_STATUS(cgp_gp_kernel_matrix(M, A, N, B, D, &zero, 1, 1.0, K, M * N, &e), CGP_ERR_INVALID_ARG, e);
    CHECK_STATUS(cgp_gp_kernel_matrix(M, A, N, B, D, &nan_, 1, 1.0, K, M * N, &e), CGP_ERR_INVALID_ARG, e);
    CHECK_STATUS(cgp_gp_kernel_matrix(M, A, N, B, D, iso, 1, -1.0, K, M * N, &e), CGP_ERR_INVALID_ARG, e);
    CHECK_STATUS(cgp_gp_kernel_matrix(M, NULL, N, B, D, iso, 1, 1.0, K, M * N, &e), CGP_ERR_INVALID_ARG, e);
    CHECK_STATUS(cgp_gp_kernel_matrix(M, A, N, B, D, NULL, 1, 1.0, K, M * N, &e), CGP_ERR_INVALID_ARG, e);
    CHECK_STATUS(cgp_gp_kernel_matrix(M, A, N, B, D, iso, 1, 1.0, NULL, M * N, &e), CGP_ERR_INVALID_ARG, e);
    CHECK_STATUS(cgp_gp_kernel_matrix(SIZE_MAX, A, 2, B, D, iso, 1, 1.0, K, M * N, &e), CGP_ERR_INVALID_ARG, e);
    double Abad[M * D];
    memcpy(Abad, A, sizeof A);
    Abad[3] = INFINITY;
    CHECK_STATUS(cgp_gp_kernel_matrix(M, Abad, N, B, D, iso, 1, 1.0, K, M * N, &e), CGP_ERR_NONFINITE, e);
    CHECK_STATUS(cgp_gp_kernel_matrix(0, NULL, 0, NULL, D, iso, 1, 1.0, K, 0, &e), CGP_OK, e);
}

/* Attack pass 11: a GP section (in a CRC-valid style file) whose magnitude theta2 was made 2e307 read back (every
 * value finite, every predict table finite) and predict then returned CGP_OK with an Inf mean, so the editor's
 * frames came out Inf. The read now refuses a magnitude whose predictions overflow (theta2 sum_i |alpha_i|). */
TEST(test_read_refuses_overflowing_magnitude) {
    enum { N = 9, D = 3 };
    double S[N * D], T[N * D];
    make_data(N, D, D, S, T);
    cgp_gp *gp = NULL, *back = NULL;
    cgp_error e;
    CHECK_STATUS(cgp_gp_create(NULL, &gp, &e), CGP_OK, e);
    CHECK_STATUS(cgp_gp_fit(gp, N, D, S, D, T, NULL, 1, &e), CGP_OK, e);
    double th[4];
    CHECK_STATUS(cgp_gp_get_theta(gp, th, 2, &e), CGP_OK, e); /* (length-scale, theta2) */
    cgp_writer w;
    cgp_writer_init(&w, NULL);
    CHECK_STATUS(cgp_gp_write(gp, &w, &e), CGP_OK, e);
    size_t at = SIZE_MAX;
    for (size_t p = 0; p + 8 <= w.size && at == SIZE_MAX; ++p)
        if (memcmp(w.data + p, &th[1], 8) == 0) at = p;
    CHECK(at != SIZE_MAX);
    if (at != SIZE_MAX) {
        const double huge = 2e307;
        memcpy(w.data + at, &huge, 8);
        cgp_reader r;
        cgp_reader_init(&r, w.data, w.size, "GP section");
        CHECK_STATUS(cgp_gp_read(&r, NULL, &back, &e), CGP_ERR_BAD_FORMAT, e);
        CHECK(back == NULL && strstr(e.msg, "magnitude") != NULL);
        if (back) { /* before: it read, and predicted an Inf mean with CGP_OK */
            double x[D] = {0.1, 0.2, 0.3}, u[D], v;
            CHECK_STATUS(cgp_gp_predict(back, 1, x, u, &v, 1, &e), CGP_OK, e);
            for (int j = 0; j < D; ++j) CHECK(isfinite(u[j]));
        }
    }
    cgp_gp_destroy(back);
    cgp_writer_free(&w);
    cgp_gp_destroy(gp);
}

/* ---- the Matern 5/2 kernel (opts.kernel) ---- */

static cgp_gp *make_matern_gp(cgp_gp_mean mean, int ard, int learn_noise) {
    return make_gp_kernel(mean, ard, learn_noise, CGP_GP_KERNEL_MATERN52);
}

/* Eq. 1 and Eq. 3 with the Matern kernel at fixed theta against the naive reference (its kernel written with
 * libm), iso and ARD, both means; and an SE model of the same theta predicts differently (the option is used). */
TEST(test_matern_matches_reference) {
    enum { N = 14, D = 4, P = 6 };
    double S[N * D], T[N * D], X[P * D];
    make_data(N, D, D, S, T);
    for (int i = 0; i < P * D; ++i) X[i] = i < D ? S[i] : 1.2 * test_normal(&seed_); /* frame 0 on a training input */
    for (int variant = 0; variant < 4; ++variant) {
        int ard = variant & 1, ident = (variant >> 1) & 1;
        cgp_gp *gp = make_matern_gp(ident ? CGP_GP_MEAN_IDENTITY : CGP_GP_MEAN_ZERO, ard, 0);
        ref_model m = {N, D, D, ard, ident, {0}, 0.7, 0.01, S, T, 1};
        double theta[D + 1];
        size_t nl = ard ? D : 1;
        for (size_t j = 0; j < nl; ++j) theta[j] = m.ls[j] = 1.1 + 0.3 * (double)j;
        theta[nl] = m.th2;
        cgp_error e;
        CHECK_STATUS(cgp_gp_fit(gp, N, D, S, D, T, theta, 0, &e), CGP_OK, e);
        double f = 0;
        CHECK_STATUS(cgp_gp_nlml(gp, NULL, &f, NULL, &e), CGP_OK, e);
        CHECK(rel_err(f, ref_nlml(&m)) <= 1e-10);
        double U[P * D], V[P], Use[P * D], Vse[P];
        CHECK_STATUS(cgp_gp_predict(gp, P, X, U, V, 1, &e), CGP_OK, e);
        for (int i = 0; i < P; ++i) {
            double u[D], v;
            ref_predict(&m, X + i * D, u, &v);
            for (int j = 0; j < D; ++j) CHECK_NEAR(U[i * D + j], u[j], 1e-10);
            CHECK(rel_err(V[i], v) <= 1e-9);
        }
        cgp_gp *se = make_gp(ident ? CGP_GP_MEAN_IDENTITY : CGP_GP_MEAN_ZERO, ard, 0);
        CHECK_STATUS(cgp_gp_fit(se, N, D, S, D, T, theta, 0, &e), CGP_OK, e);
        CHECK_STATUS(cgp_gp_predict(se, P, X, Use, Vse, 1, &e), CGP_OK, e);
        CHECK(fabs(Use[D] - U[D]) > 1e-6 && fabs(Vse[1] - V[1]) > 1e-6);
        cgp_gp_destroy(se);
        cgp_gp_destroy(gp);
    }
}

/* A Matern fit (multi-start; at N = 160 the coarse runs use the 128-frame subset): its gradient vanishes and no
 * perturbation is better; predictions bit-identical for 1 and 2 threads, batch and single frames, the portable
 * and AVX2 kernels, mean only and variance only. */
TEST(test_matern_fit_and_threads) {
    enum { NMAX = 160, D = 5, M = 45 };
    static double S[NMAX * D], T[NMAX * D];
    double X[M * D];
    for (int variant = 0; variant < 3; ++variant) {
        const size_t N = variant < 2 ? 30 : 160;
        make_data(N, D, D, S, T);
        for (int i = 0; i < M * D; ++i) X[i] = test_normal(&seed_);
        cgp_gp_opts o = cgp_gp_opts_default();
        o.kernel = CGP_GP_KERNEL_MATERN52;
        o.ard = variant == 1;
        o.min_lengthscale_rel = 0;
        o.max_iter = 200;
        cgp_gp *gp = NULL;
        cgp_error e;
        CHECK_STATUS(cgp_gp_create(&o, &gp, &e), CGP_OK, e);
        CHECK_STATUS(cgp_gp_fit(gp, N, D, S, D, T, NULL, 1, &e), CGP_OK, e);
        check_fit_is_an_optimum(gp, D);
        static double U1[M * D], U2[M * D], V1[M], V2[M];
        CHECK_STATUS(cgp_gp_predict(gp, M, X, U1, V1, 1, &e), CGP_OK, e);
        CHECK_STATUS(cgp_gp_predict(gp, M, X, U2, V2, 2, &e), CGP_OK, e);
        CHECK(memcmp(U1, U2, sizeof U1) == 0 && memcmp(V1, V2, sizeof V1) == 0);
        int same = 1;
        for (int i = 0; i < M; ++i) {
            double u[D], v;
            cgp_gp_predict(gp, 1, X + i * D, u, &v, 1, &e);
            same &= memcmp(u, U1 + i * D, sizeof u) == 0 && v == V1[i];
        }
        CHECK(same);
        CHECK_STATUS(cgp_gp_predict(gp, M, X, NULL, V2, 2, &e), CGP_OK, e);
        CHECK_STATUS(cgp_gp_predict(gp, M, X, U2, NULL, 2, &e), CGP_OK, e);
        CHECK(memcmp(U1, U2, sizeof U1) == 0 && memcmp(V1, V2, sizeof V1) == 0);
        cgp_gp *port = NULL;
        CHECK_STATUS(cgp_gp_copy(gp, NULL, &port, &e), CGP_OK, e);
        cgp_gp_use_portable_predict(port);
        CHECK_STATUS(cgp_gp_predict(port, M, X, U2, V2, 2, &e), CGP_OK, e);
        CHECK(memcmp(U1, U2, sizeof U1) == 0 && memcmp(V1, V2, sizeof V1) == 0);
        /* neg_log_prob: the same bits for 1 and 2 threads */
        static double Y[M * D], L1[M], L2[M], G1[M * D], G2[M * D];
        for (int i = 0; i < M * D; ++i) Y[i] = U1[i] + 0.1 * test_normal(&seed_);
        CHECK_STATUS(cgp_gp_neg_log_prob(gp, M, Y, X, L1, G1, 1, &e), CGP_OK, e);
        CHECK_STATUS(cgp_gp_neg_log_prob(gp, M, Y, X, L2, G2, 2, &e), CGP_OK, e);
        CHECK(memcmp(L1, L2, sizeof L1) == 0 && memcmp(G1, G2, sizeof G1) == 0);
        cgp_gp_destroy(port);
        cgp_gp_destroy(gp);
    }
}

/* A frame far beyond the double range: the Matern kernel stays at its value at a = sqrt5 r = 708 (~5e-303 theta2,
 * as the SE's at e^-708 theta2) rather than its polynomial (inf) times the exp held at e^-708: U = m(x) to ~1e-300,
 * V = theta2, finite. And a frame on a training input against the reference. */
TEST(test_matern_far_frames) {
    enum { N = 5, D = 3 };
    double S[N * D], T[N * D], X[2 * D] = {1.7e308, -1.7e308, 1.7e308}, U[2 * D], V[2];
    make_data(N, D, D, S, T);
    memcpy(X + D, S, D * sizeof *S);
    const double theta[2] = {0.05, 0.9};
    for (int ident = 0; ident < 2; ++ident) {
        cgp_gp *gp = make_matern_gp(ident ? CGP_GP_MEAN_IDENTITY : CGP_GP_MEAN_ZERO, 0, 0);
        cgp_error e;
        CHECK_STATUS(cgp_gp_fit(gp, N, D, S, D, T, theta, 0, &e), CGP_OK, e);
        CHECK_STATUS(cgp_gp_predict(gp, 2, X, U, V, 1, &e), CGP_OK, e);
        for (int j = 0; j < D; ++j) CHECK(isfinite(U[j]) && fabs(U[j] - (ident ? X[j] : 0.0)) <= 1e-290);
        CHECK(V[0] == 0.9);
        ref_model m = {N, D, D, 0, ident, {0.05}, 0.9, 0.01, S, T, 1};
        double u[D], v;
        ref_predict(&m, X + D, u, &v);
        for (int j = 0; j < D; ++j) CHECK_NEAR(U[D + j], u[j], 1e-12);
        CHECK(rel_err(V[1], v) <= 1e-9);
        cgp_gp_destroy(gp);
    }
}

/* The kernel option is checked, kept by cgp_gp_get_opts and cgp_gp_copy, written and read back (bit-identical
 * predictions; every truncation refused); a section of version 2 (before the option) reads as the SE; an unknown
 * kernel id is refused as damage, naming it. */
TEST(test_matern_options_and_serialisation) {
    enum { N = 9, D = 3, M = 7 };
    double S[N * D], T[N * D], X[M * D];
    make_data(N, D, D, S, T);
    for (int i = 0; i < M * D; ++i) X[i] = test_normal(&seed_);
    cgp_gp_opts o = cgp_gp_opts_default();
    CHECK(o.kernel == CGP_GP_KERNEL_SE);
    cgp_gp *gp = NULL, *back = NULL;
    cgp_error e;
    const int bad[3] = {2, -1, 1000};
    for (int i = 0; i < 3; ++i) {
        o.kernel = bad[i];
        CHECK_STATUS(cgp_gp_create(&o, &gp, &e), CGP_ERR_INVALID_ARG, e);
        CHECK(gp == NULL && strstr(e.msg, "opts.kernel") != NULL);
    }
    for (int ard = 0; ard < 2; ++ard) {
        o = cgp_gp_opts_default();
        o.kernel = CGP_GP_KERNEL_MATERN52;
        o.ard = ard;
        o.learn_noise = ard;
        o.n_starts = 2;
        CHECK_STATUS(cgp_gp_create(&o, &gp, &e), CGP_OK, e);
        CHECK_STATUS(cgp_gp_fit(gp, N, D, S, D, T, NULL, 1, &e), CGP_OK, e);
        cgp_gp_opts got;
        CHECK_STATUS(cgp_gp_get_opts(gp, &got, &e), CGP_OK, e);
        CHECK(got.kernel == CGP_GP_KERNEL_MATERN52);
        double U1[M * D], U2[M * D], V1[M], V2[M];
        CHECK_STATUS(cgp_gp_predict(gp, M, X, U1, V1, 1, &e), CGP_OK, e);
        CHECK_STATUS(cgp_gp_copy(gp, NULL, &back, &e), CGP_OK, e);
        CHECK_STATUS(cgp_gp_get_opts(back, &got, &e), CGP_OK, e);
        CHECK(got.kernel == CGP_GP_KERNEL_MATERN52);
        CHECK_STATUS(cgp_gp_predict(back, M, X, U2, V2, 2, &e), CGP_OK, e);
        CHECK(memcmp(U1, U2, sizeof U1) == 0 && memcmp(V1, V2, sizeof V1) == 0);
        cgp_gp_destroy(back);
        back = NULL;

        cgp_writer w;
        cgp_writer_init(&w, NULL);
        CHECK_STATUS(cgp_gp_write(gp, &w, &e), CGP_OK, e);
        uint32_t word;
        memcpy(&word, w.data, 4);
        CHECK(word == CGP_GP_SECTION_VERSION && CGP_GP_SECTION_VERSION == 3);
        memcpy(&word, w.data + GP_KERNEL_AT, 4);
        CHECK(word == CGP_GP_KERNEL_MATERN52);
        cgp_reader r;
        cgp_reader_init(&r, w.data, w.size, "GP section");
        CHECK_STATUS(cgp_gp_read(&r, NULL, &back, &e), CGP_OK, e);
        CHECK_STATUS(cgp_reader_finish(&r, &e), CGP_OK, e);
        CHECK_STATUS(cgp_gp_get_opts(back, &got, &e), CGP_OK, e);
        CHECK(got.kernel == CGP_GP_KERNEL_MATERN52);
        CHECK_STATUS(cgp_gp_predict(back, M, X, U2, V2, 1, &e), CGP_OK, e);
        CHECK(memcmp(U1, U2, sizeof U1) == 0 && memcmp(V1, V2, sizeof V1) == 0);
        double f1, f2, g1[8], g2[8];
        const size_t nt = cgp_gp_n_theta(gp, D);
        cgp_gp_nlml(gp, NULL, &f1, g1, &e);
        CHECK_STATUS(cgp_gp_nlml(back, NULL, &f2, g2, &e), CGP_OK, e);
        CHECK(f1 == f2 && memcmp(g1, g2, nt * sizeof *g1) == 0);
        cgp_gp_destroy(back);
        back = NULL;
        int refused = 1;
        for (size_t len = 0; len < w.size; ++len) {
            cgp_reader_init(&r, w.data, len, "GP section");
            refused &= cgp_gp_read(&r, NULL, &back, &e) == CGP_ERR_BAD_FORMAT && back == NULL;
            cgp_gp_destroy(back);
            back = NULL;
        }
        CHECK(refused);

        /* version 2 had no kernel: the same model's section without it reads as the SE */
        unsigned char *copy = malloc(w.size);
        const size_t k = older_gp_section(&w, nt, 2, copy);
        cgp_reader_init(&r, copy, k, "GP section v2");
        CHECK_STATUS(cgp_gp_read(&r, NULL, &back, &e), CGP_OK, e);
        CHECK_STATUS(cgp_reader_finish(&r, &e), CGP_OK, e);
        CHECK_STATUS(cgp_gp_get_opts(back, &got, &e), CGP_OK, e);
        CHECK(got.kernel == CGP_GP_KERNEL_SE);
        cgp_gp_destroy(back);
        back = NULL;

        /* unknown kernel ids */
        const uint32_t ids[3] = {2, 7, 0xffffffffu};
        for (int i = 0; i < 3; ++i) {
            memcpy(copy, w.data, w.size);
            memcpy(copy + GP_KERNEL_AT, &ids[i], 4);
            cgp_reader_init(&r, copy, w.size, "GP section");
            CHECK_STATUS(cgp_gp_read(&r, NULL, &back, &e), CGP_ERR_BAD_FORMAT, e);
            CHECK(back == NULL && strstr(e.msg, "kernel") != NULL && strstr(e.msg, "GP section") != NULL);
        }
        CHECK(strstr(e.msg, "kernel is unknown") != NULL);
        free(copy);
        cgp_writer_free(&w);
        cgp_gp_destroy(gp);
    }
}

/* cgp_gp_kernel_matrix_ex with the Matern kernel against its formula written with libm, iso and ARD; the SE through
 * it is cgp_gp_kernel_matrix bit for bit; an unknown kernel is refused; a Matern GP's training kernel is the one its
 * fit factorised (its predictions at the training inputs, noise-free, reproduce the targets). */
TEST(test_matern_kernel_matrix) {
    enum { M = 4, N = 3, D = 2 };
    const double A[M * D] = {0, 0, 1, 0, 0.3, -2, 5, 5}, B[N * D] = {0, 0, -1, 0.5, 2, 2};
    const double iso[1] = {0.7}, ard[D] = {0.7, 1.9};
    double K[M * N], K2[M * N];
    cgp_error e;
    for (int pass = 0; pass < 2; ++pass) {
        const double *ell = pass ? ard : iso;
        const size_t nl = pass ? D : 1;
        CHECK_STATUS(cgp_gp_kernel_matrix_ex(CGP_GP_KERNEL_MATERN52, M, A, N, B, D, ell, nl, 2.5, K, M * N, &e),
                     CGP_OK, e);
        for (int a = 0; a < M; ++a)
            for (int b = 0; b < N; ++b) {
                double r2 = 0;
                for (int j = 0; j < D; ++j) {
                    double t = (A[a * D + j] - B[b * D + j]) / ell[pass ? j : 0];
                    r2 += t * t;
                }
                const double r = sqrt(r2);
                CHECK(rel_err(K[a * N + b], 2.5 * (1 + sqrt(5.0) * r + 5.0 / 3.0 * r2) * exp(-sqrt(5.0) * r)) <= 1e-13);
            }
        CHECK(K[0] == 2.5);
        CHECK_STATUS(cgp_gp_kernel_matrix_ex(CGP_GP_KERNEL_SE, M, A, N, B, D, ell, nl, 2.5, K, M * N, &e), CGP_OK, e);
        CHECK_STATUS(cgp_gp_kernel_matrix(M, A, N, B, D, ell, nl, 2.5, K2, M * N, &e), CGP_OK, e);
        CHECK(memcmp(K, K2, sizeof K) == 0);
        /* a set with itself: the mirrored lower triangle */
        double KA[M * M];
        CHECK_STATUS(cgp_gp_kernel_matrix_ex(CGP_GP_KERNEL_MATERN52, M, A, M, A, D, ell, nl, 1.0, KA, M * M, &e),
                     CGP_OK, e);
        for (int a = 0; a < M; ++a)
            for (int b = 0; b < M; ++b) CHECK(KA[a * M + b] == KA[b * M + a] && (a != b || KA[a * M + a] == 1.0));
    }
    CHECK_STATUS(cgp_gp_kernel_matrix_ex(2, M, A, N, B, D, iso, 1, 1.0, K, M * N, &e), CGP_ERR_INVALID_ARG, e);
    CHECK(strstr(e.msg, "kernel") != NULL);
    CHECK_STATUS(cgp_gp_kernel_matrix_ex(-1, M, A, N, B, D, iso, 1, 1.0, K, M * N, &e), CGP_ERR_INVALID_ARG, e);
}

/* The first likelihood each run of a fit evaluates, and where (test_matern_subset_runs): the minimiser of
 * cgp_gp_fit_with, recording before it runs libcgp's own. */
static struct {
    int runs;
    double x[4][8], f[4];
} seen_;
static cgp_status recording_minimizer(size_t n, double *x, cgp_lbfgs_fn fn, void *user, const cgp_lbfgs_opts *opts,
                                      const cgp_allocator *alloc, cgp_lbfgs_result *result, cgp_error *err) {
    if (seen_.runs < 4 && n <= 8) {
        double g[8];
        int stop = 0;
        memcpy(seen_.x[seen_.runs], x, n * sizeof *x);
        seen_.f[seen_.runs++] = fn(x, g, user, &stop);
    }
    return cgp_lbfgs_minimize(n, x, fn, user, opts, alloc, result, err);
}

/* With N > 128 a fit's coarse runs (one per start) evaluate the likelihood on 128 evenly spaced frames, and those
 * must be the Matern kernel's too: each run's first value is a Matern GP's NLML on those frames at that theta (not
 * the SE's), and the polishing run's is the whole data's. */
TEST(test_matern_subset_runs) {
    enum { N = 160, D = 3, SUB = 128 };
    static double S[N * D], T[N * D], Ss[SUB * D], Ts[SUB * D];
    make_data(N, D, D, S, T);
    for (size_t i = 0; i < SUB; ++i) {
        memcpy(Ss + i * D, S + (i * N / SUB) * D, D * sizeof *S);
        memcpy(Ts + i * D, T + (i * N / SUB) * D, D * sizeof *T);
    }
    for (int ard = 0; ard < 2; ++ard) {
        cgp_gp *gp = make_matern_gp(CGP_GP_MEAN_IDENTITY, ard, 0), *sub = make_matern_gp(CGP_GP_MEAN_IDENTITY, ard, 0);
        cgp_gp *se = make_gp(CGP_GP_MEAN_IDENTITY, ard, 0);
        cgp_error e;
        memset(&seen_, 0, sizeof seen_);
        CHECK_STATUS(cgp_gp_fit_with(gp, N, D, S, D, T, NULL, 1, recording_minimizer, &e), CGP_OK, e);
        CHECK(seen_.runs == 4); /* 3 coarse runs (n_starts), then the polish */
        const size_t nt = cgp_gp_n_theta(gp, D);
        for (int run = 0; run < seen_.runs; ++run) {
            double th[8], f, fse;
            for (size_t i = 0; i < nt; ++i) th[i] = exp(seen_.x[run][i]);
            const int polish = run == 3;
            CHECK_STATUS(cgp_gp_fit(sub, polish ? N : SUB, D, polish ? S : Ss, D, polish ? T : Ts, th, 0, &e), CGP_OK,
                         e);
            CHECK_STATUS(cgp_gp_nlml(sub, NULL, &f, NULL, &e), CGP_OK, e);
            CHECK(rel_err(seen_.f[run], f) <= 1e-10);
            if (!(rel_err(seen_.f[run], f) <= 1e-10))
                fprintf(stderr, "  ard %d run %d: the fit saw %.12g, the Matern NLML there is %.12g\n", ard, run,
                        seen_.f[run], f);
            CHECK_STATUS(cgp_gp_fit(se, polish ? N : SUB, D, polish ? S : Ss, D, polish ? T : Ts, th, 0, &e), CGP_OK,
                         e);
            CHECK_STATUS(cgp_gp_nlml(se, NULL, &fse, NULL, &e), CGP_OK, e);
            CHECK(rel_err(fse, f) > 1e-6); /* the two kernels' likelihoods differ here */
        }
        cgp_gp_destroy(gp);
        cgp_gp_destroy(sub);
        cgp_gp_destroy(se);
    }
}

int main(void) {
    RUN(test_defaults);
    RUN(test_named_theta);
    RUN(test_copy);
    RUN(test_scale_equivariance);
    RUN(test_reads_version_1_sections);
    RUN(test_fixed_theta_matches_reference);
    RUN(test_nlml_gradient);
    RUN(test_neg_log_prob_gradient);
    RUN(test_fit_optimum);
    RUN(test_lengthscale_lower_bound);
    RUN(test_thread_invariance);
    RUN(test_predict_shapes);
    RUN(test_predict_nonfinite_index);
    RUN(test_predict_far_beyond_double_range);
    RUN(test_properties);
    RUN(test_conditioning);
    RUN(test_bad_input);
    RUN(test_alloc_failure);
    RUN(test_serial_round_trip);
    RUN(test_read_refuses_overflowing_magnitude);
    RUN(test_read_refuses_tables_out_of_range);
    RUN(test_kernel_matrix);
    RUN(test_median_distance);
    RUN(test_fit_progress_and_cancel);
    RUN(test_matern_matches_reference);
    RUN(test_matern_fit_and_threads);
    RUN(test_matern_subset_runs);
    RUN(test_matern_far_frames);
    RUN(test_matern_options_and_serialisation);
    RUN(test_matern_kernel_matrix);
    return test_summary();
}

