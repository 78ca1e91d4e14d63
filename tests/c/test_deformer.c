/* Tests of the linear thin-shell deformer (deformer.c) against an independent dense solve of the same energy. */
#include "cgp/cgp.h"
#include "test_macros.h"
#include "grid_mesh.h"
#include "test_progress.h"

#include <stdint.h>
#include <stdlib.h>
#include <string.h>

/* Independent reference: dense L (cotangent), barycentric M, A = ks(-L) + kb L M^-1 L, and a dense
 * Gaussian elimination of A_ff d_f = -A_fc d_c; returns rest + d. */
static double cotan(const double *p, const double *q, const double *r) { /* cot of the angle at p */
    double u[3] = {q[0] - p[0], q[1] - p[1], q[2] - p[2]}, w[3] = {r[0] - p[0], r[1] - p[1], r[2] - p[2]};
    double cx = u[1] * w[2] - u[2] * w[1], cy = u[2] * w[0] - u[0] * w[2], cz = u[0] * w[1] - u[1] * w[0];
    return (u[0] * w[0] + u[1] * w[1] + u[2] * w[2]) / sqrt(cx * cx + cy * cy + cz * cz);
}

static void reference(const mesh *g, size_t h, const int64_t *handles, const double *P, double ks, double kb,
                      double *out) {
    size_t n = g->n;
    double *L = calloc(n * n, sizeof(double)), *M = calloc(n, sizeof(double)), *A = calloc(n * n, sizeof(double));
    for (size_t f = 0; f < g->m; ++f) {
        const int64_t *t = g->F + 3 * f;
        const double *a = g->V + 3 * t[0], *b = g->V + 3 * t[1], *c = g->V + 3 * t[2];
        double ca = cotan(a, b, c), cb = cotan(b, c, a), cc = cotan(c, a, b);
        /* edge bc opposite a, ca opposite b, ab opposite c */
        int64_t e[3][2] = {{t[1], t[2]}, {t[2], t[0]}, {t[0], t[1]}};
        double w[3] = {0.5 * ca, 0.5 * cb, 0.5 * cc};
        for (int k = 0; k < 3; ++k) {
            size_t i = (size_t)e[k][0], j = (size_t)e[k][1];
            L[i * n + j] += w[k];
            L[j * n + i] += w[k];
            L[i * n + i] -= w[k];
            L[j * n + j] -= w[k];
        }
        double u[3] = {b[0] - a[0], b[1] - a[1], b[2] - a[2]}, v[3] = {c[0] - a[0], c[1] - a[1], c[2] - a[2]};
        double cx = u[1] * v[2] - u[2] * v[1], cy = u[2] * v[0] - u[0] * v[2], cz = u[0] * v[1] - u[1] * v[0];
        double area = 0.5 * sqrt(cx * cx + cy * cy + cz * cz);
        for (int k = 0; k < 3; ++k) M[t[k]] += area / 3.0;
    }
    /* M divided by its mean vertex area (cgp.h): the deformation does not depend on the length unit */
    double mbar = 0;
    for (size_t k = 0; k < n; ++k) mbar += M[k] / (double)n;
    for (size_t i = 0; i < n; ++i)
        for (size_t j = 0; j < n; ++j) {
            double s = 0;
            for (size_t k = 0; k < n; ++k) s += L[i * n + k] * L[k * n + j] / (M[k] / mbar);
            A[i * n + j] = -ks * L[i * n + j] + kb * s;
        }
    int *is_h = calloc(n, sizeof(int));
    double *dc = calloc(3 * n, sizeof(double));
    for (size_t k = 0; k < h; ++k) {
        is_h[handles[k]] = 1;
        for (int c = 0; c < 3; ++c) dc[3 * handles[k] + c] = P[3 * k + c] - g->V[3 * handles[k] + c];
    }
    /* augmented system over free rows: A_ff x = -A_fc d_c, 3 RHS; Gaussian elimination with pivoting */
    size_t *fr = malloc(n * sizeof(size_t)), nf = 0;
    for (size_t i = 0; i < n; ++i)
        if (!is_h[i]) fr[nf++] = i;
    double *S = malloc(nf * (nf + 3) * sizeof(double));
    size_t ld = nf + 3;
    for (size_t r = 0; r < nf; ++r) {
        for (size_t q = 0; q < nf; ++q) S[r * ld + q] = A[fr[r] * n + fr[q]];
        for (int c = 0; c < 3; ++c) {
            double s = 0;
            for (size_t j = 0; j < n; ++j)
                if (is_h[j]) s -= A[fr[r] * n + j] * dc[3 * j + c];
            S[r * ld + nf + c] = s;
        }
    }
    for (size_t col = 0; col < nf; ++col) {
        size_t piv = col;
        for (size_t r = col + 1; r < nf; ++r)
            if (fabs(S[r * ld + col]) > fabs(S[piv * ld + col])) piv = r;
        if (piv != col)
            for (size_t q = 0; q < ld; ++q) {
                double t = S[col * ld + q];
                S[col * ld + q] = S[piv * ld + q];
                S[piv * ld + q] = t;
            }
        for (size_t r = col + 1; r < nf; ++r) {
            double f = S[r * ld + col] / S[col * ld + col];
            for (size_t q = col; q < ld; ++q) S[r * ld + q] -= f * S[col * ld + q];
        }
    }
    for (size_t rr = nf; rr-- > 0;)
        for (int c = 0; c < 3; ++c) {
            double s = S[rr * ld + nf + c];
            for (size_t q = rr + 1; q < nf; ++q) s -= S[rr * ld + q] * S[q * ld + nf + c];
            S[rr * ld + nf + c] = s / S[rr * ld + rr];
        }
    for (size_t r = 0; r < nf; ++r)
        for (int c = 0; c < 3; ++c) dc[3 * fr[r] + c] = S[r * ld + nf + c];
    for (size_t i = 0; i < 3 * n; ++i) out[i] = g->V[i] + dc[i];
    free(L); free(M); free(A); free(is_h); free(dc); free(fr); free(S);
}

static const int64_t HANDLES[] = {0, 9, 45, 90, 99, 33, 66, 12};
#define NH (sizeof HANDLES / sizeof HANDLES[0])

static void handle_targets(const mesh *g, unsigned long long seed, double *P) {
    unsigned long long st = seed;
    for (size_t k = 0; k < NH; ++k)
        for (int c = 0; c < 3; ++c) P[3 * k + c] = g->V[3 * HANDLES[k] + c] + 0.3 * (test_uniform(&st) - 0.5);
}

static cgp_deformer *make(const mesh *g, int mode, int precision, int factor, double ks, double kb) {
    cgp_deformer_opts o = cgp_deformer_opts_default();
    o.mode = mode;
    o.precision = precision;
    o.factor = factor;
    o.stretch = ks;
    o.bend = kb;
    cgp_deformer *d = NULL;
    cgp_error e;
    cgp_status s = cgp_deformer_create(g->n, g->V, g->m, g->F, NH, HANDLES, &o, &d, &e);
    if (s != CGP_OK) fprintf(stderr, "create failed: %s\n", e.msg);
    return d;
}

static double max_abs_diff(const double *a, const double *b, size_t n) {
    double m = 0;
    for (size_t i = 0; i < n; ++i) m = fmax(m, fabs(a[i] - b[i]));
    return m;
}

TEST(matches_dense_reference) {
    mesh g = make_grid(10, 10, 7);
    double P[3 * NH], *ref = malloc(3 * g.n * sizeof(double)), *out = malloc(3 * g.n * sizeof(double));
    handle_targets(&g, 3, P);
    const double ks[3] = {1.0, 0.0, 2.0}, kb[3] = {1.0, 1.0, 0.0};
    const int factors[3] = {CGP_DEFORMER_FACTOR_AUTO, CGP_DEFORMER_FACTOR_SIMPLICIAL, CGP_DEFORMER_FACTOR_SUPERNODAL};
    for (int w = 0; w < 3; ++w) {
        reference(&g, NH, HANDLES, P, ks[w], kb[w], ref);
        for (int fk = 0; fk < 3; ++fk) {
            cgp_deformer *d = make(&g, CGP_DEFORMER_MODE_SOLVE, CGP_DEFORMER_FLOAT64, factors[fk], ks[w], kb[w]);
            CHECK(d != NULL);
            if (!d) continue;
            cgp_error e;
            CHECK_STATUS(cgp_deformer_deform(d, P, out, &e), CGP_OK, e);
            CHECK(max_abs_diff(out, ref, 3 * g.n) < 1e-8);
            cgp_deformer_destroy(d);
        }
        cgp_deformer *d = make(&g, CGP_DEFORMER_MODE_BASIS, CGP_DEFORMER_FLOAT64, 0, ks[w], kb[w]);
        CHECK(d != NULL);
        if (d) {
            cgp_error e;
            CHECK_STATUS(cgp_deformer_deform(d, P, out, &e), CGP_OK, e);
            CHECK(max_abs_diff(out, ref, 3 * g.n) < 1e-8);
            cgp_deformer_destroy(d);
        }
    }
    free(ref); free(out);
    free_mesh(&g);
}

TEST(handles_rest_and_translation) {
    mesh g = make_grid(12, 9, 7);
    double P[3 * NH], *out = malloc(3 * g.n * sizeof(double));
    const int modes[3][2] = {{CGP_DEFORMER_MODE_SOLVE, CGP_DEFORMER_FLOAT64},
                             {CGP_DEFORMER_MODE_BASIS, CGP_DEFORMER_FLOAT64},
                             {CGP_DEFORMER_MODE_BASIS, CGP_DEFORMER_FLOAT32}};
    for (int q = 0; q < 3; ++q) {
        cgp_deformer *d = make(&g, modes[q][0], modes[q][1], 0, 1.0, 1.0);
        CHECK(d != NULL);
        if (!d) continue;
        CHECK(cgp_deformer_mode_in_use(d) == modes[q][0]);
        cgp_error e;
        /* handles land exactly where asked */
        handle_targets(&g, 11, P);
        CHECK_STATUS(cgp_deformer_deform(d, P, out, &e), CGP_OK, e);
        double hm = 0;
        for (size_t k = 0; k < NH; ++k)
            for (int c = 0; c < 3; ++c) hm = fmax(hm, fabs(out[3 * HANDLES[k] + c] - P[3 * k + c]));
        CHECK(hm <= 1e-12);
        /* zero offsets: the rest mesh */
        for (size_t k = 0; k < NH; ++k)
            for (int c = 0; c < 3; ++c) P[3 * k + c] = g.V[3 * HANDLES[k] + c];
        CHECK_STATUS(cgp_deformer_deform(d, P, out, &e), CGP_OK, e);
        CHECK(max_abs_diff(out, g.V, 3 * g.n) <= 1e-12);
        /* a common translation moves the mesh rigidly */
        const double t[3] = {0.7, -1.3, 2.1};
        for (size_t k = 0; k < NH; ++k)
            for (int c = 0; c < 3; ++c) P[3 * k + c] = g.V[3 * HANDLES[k] + c] + t[c];
        CHECK_STATUS(cgp_deformer_deform(d, P, out, &e), CGP_OK, e);
        double tm = 0;
        for (size_t v = 0; v < g.n; ++v)
            for (int c = 0; c < 3; ++c) tm = fmax(tm, fabs(out[3 * v + c] - g.V[3 * v + c] - t[c]));
        CHECK(tm <= (modes[q][1] == CGP_DEFORMER_FLOAT32 ? 1e-5 : 1e-9));
        cgp_deformer_destroy(d);
    }
    free(out);
    free_mesh(&g);
}

TEST(basis_equals_solve_and_threads) {
    mesh g = make_grid(40, 30, 7); /* > one row block */
    const size_t F = 7;
    double *H = malloc(F * 3 * NH * sizeof(double));
    for (size_t f = 0; f < F; ++f) handle_targets(&g, 100 + f, H + f * 3 * NH);
    size_t N = F * 3 * g.n;
    double *ref = malloc(N * sizeof(double)), *o1 = malloc(N * sizeof(double)), *o2 = malloc(N * sizeof(double));
    cgp_error e;
    cgp_deformer *ds = make(&g, CGP_DEFORMER_MODE_SOLVE, CGP_DEFORMER_FLOAT64, 0, 1.0, 1.0);
    CHECK(ds != NULL);
    if (!ds) return;
    for (size_t f = 0; f < F; ++f)
        CHECK_STATUS(cgp_deformer_deform(ds, H + f * 3 * NH, ref + f * 3 * g.n, &e), CGP_OK, e);
    CHECK_STATUS(cgp_deformer_deform_batch(ds, F, H, o1, 1, &e), CGP_OK, e);
    CHECK_STATUS(cgp_deformer_deform_batch(ds, F, H, o2, 2, &e), CGP_OK, e);
    CHECK(memcmp(o1, ref, N * sizeof(double)) == 0);
    CHECK(memcmp(o2, ref, N * sizeof(double)) == 0);
    const int precs[2] = {CGP_DEFORMER_FLOAT32, CGP_DEFORMER_FLOAT64};
    const double tols[2] = {1e-5, 1e-10};
    for (int p = 0; p < 2; ++p) {
        cgp_deformer *db = make(&g, CGP_DEFORMER_MODE_BASIS, precs[p], 0, 1.0, 1.0);
        CHECK(db != NULL);
        if (!db) continue;
        CHECK(cgp_deformer_precision_in_use(db) == precs[p]);
        CHECK_STATUS(cgp_deformer_deform_batch(db, F, H, o1, 1, &e), CGP_OK, e);
        CHECK_STATUS(cgp_deformer_deform_batch(db, F, H, o2, 2, &e), CGP_OK, e);
        CHECK(memcmp(o1, o2, N * sizeof(double)) == 0);
        CHECK(max_abs_diff(o1, ref, N) <= tols[p]);
        for (size_t f = 0; f < F; ++f) {
            CHECK_STATUS(cgp_deformer_deform(db, H + f * 3 * NH, o2 + f * 3 * g.n, &e), CGP_OK, e);
        }
        CHECK(memcmp(o1, o2, N * sizeof(double)) == 0);
        /* float32 entry points agree with the double ones to float precision */
        float *H32 = malloc(F * 3 * NH * sizeof(float)), *f1 = malloc(N * sizeof(float)), *f2 = malloc(N * sizeof(float));
        for (size_t q = 0; q < F * 3 * NH; ++q) H32[q] = (float)H[q];
        CHECK_STATUS(cgp_deformer_deform_batch_f32(db, F, H32, f1, 2, &e), CGP_OK, e);
        CHECK_STATUS(cgp_deformer_deform_f32(db, H32, f2, &e), CGP_OK, e);
        CHECK(memcmp(f1, f2, 3 * g.n * sizeof(float)) == 0);
        double fm = 0;
        for (size_t q = 0; q < N; ++q) fm = fmax(fm, fabs((double)f1[q] - ref[q]));
        CHECK(fm <= 1e-5);
        /* the basis: W rows of handles are unit rows; rows of free vertices sum to one (translation) */
        double *W = malloc(g.n * NH * sizeof(double));
        CHECK_STATUS(cgp_deformer_basis(db, W, &e), CGP_OK, e);
        double rs = 0;
        for (size_t v = 0; v < g.n; ++v) {
            double s = 0;
            for (size_t k = 0; k < NH; ++k) s += W[v * NH + k];
            rs = fmax(rs, fabs(s - 1.0));
        }
        CHECK(rs <= (p == 0 ? 1e-5 : 1e-10));
        CHECK(W[HANDLES[2] * NH + 2] == 1.0 && W[HANDLES[2] * NH + 3] == 0.0);
        float *W32 = malloc(g.n * NH * sizeof(float));
        CHECK_STATUS(cgp_deformer_basis_f32(db, W32, &e), CGP_OK, e);
        int same = 1;
        for (size_t q = 0; q < g.n * NH; ++q) same &= W32[q] == (float)W[q];
        CHECK(same);
        free(W32);
        free(W); free(H32); free(f1); free(f2);
        cgp_deformer_destroy(db);
    }
    double *W = malloc(g.n * NH * sizeof(double));
    CHECK_STATUS(cgp_deformer_basis(ds, W, &e), CGP_ERR_BAD_STATE, e);
    free(W);
    cgp_deformer_info info;
    CHECK_STATUS(cgp_deformer_info_get(ds, &info, &e), CGP_OK, e);
    CHECK(info.factor_nnz > 0 && info.basis_bytes == 0);
    cgp_deformer_destroy(ds);
    free(H); free(ref); free(o1); free(o2);
    free_mesh(&g);
}

TEST(voronoi_mass_differs_and_is_valid) {
    mesh g = make_grid(10, 10, 7);
    cgp_deformer_opts o = cgp_deformer_opts_default();
    o.mass = CGP_DEFORMER_MASS_VORONOI;
    o.mode = CGP_DEFORMER_MODE_SOLVE;
    cgp_deformer *d = NULL;
    cgp_error e;
    CHECK_STATUS(cgp_deformer_create(g.n, g.V, g.m, g.F, NH, HANDLES, &o, &d, &e), CGP_OK, e);
    double P[3 * NH], *out = malloc(3 * g.n * sizeof(double)), *ref = malloc(3 * g.n * sizeof(double));
    handle_targets(&g, 5, P);
    reference(&g, NH, HANDLES, P, 1.0, 1.0, ref);
    CHECK_STATUS(cgp_deformer_deform(d, P, out, &e), CGP_OK, e);
    double diff = max_abs_diff(out, ref, 3 * g.n);
    CHECK(diff > 1e-9 && diff < 0.2); /* close to, but not equal to, the barycentric result */
    cgp_deformer_destroy(d);
    free(out); free(ref);
    free_mesh(&g);
}

/* The batch calls' progress: blocks of 256 frames, rising fractions ending at 1, no bit of the result changed
 * (any thread count, both modes), and a cancel at the first call leaves every frame after the block untouched. */
TEST(batch_progress_and_cancel) {
    enum { BIG = 600 };
    mesh g = make_grid(10, 10, 7);
    const size_t N = (size_t)BIG * 3 * g.n;
    double *H = malloc((size_t)BIG * 3 * NH * sizeof(double)), *ref = malloc(N * sizeof(double)),
           *out = malloc(N * sizeof(double));
    float *H32 = malloc((size_t)BIG * 3 * NH * sizeof(float)), *r32 = malloc(N * sizeof(float)),
          *o32 = malloc(N * sizeof(float));
    for (int f = 0; f < BIG; ++f) handle_targets(&g, (unsigned long long)f + 1, H + (size_t)f * 3 * NH);
    for (size_t q = 0; q < (size_t)BIG * 3 * NH; ++q) H32[q] = (float)H[q];
    const cgp_deformer_mode modes[2] = {CGP_DEFORMER_MODE_BASIS, CGP_DEFORMER_MODE_SOLVE};
    for (int mi = 0; mi < 2; ++mi) {
        cgp_deformer_opts o = cgp_deformer_opts_default();
        o.mode = modes[mi];
        cgp_deformer *d = NULL;
        cgp_error e;
        CHECK_STATUS(cgp_deformer_create(g.n, g.V, g.m, g.F, NH, HANDLES, &o, &d, &e), CGP_OK, e);
        if (!d) continue;
        CHECK_STATUS(cgp_deformer_deform_batch(d, BIG, H, ref, 2, &e), CGP_OK, e);
        CHECK_STATUS(cgp_deformer_deform_batch_f32(d, BIG, H32, r32, 2, &e), CGP_OK, e);
        for (int threads = 1; threads <= 2; ++threads) {
            progress_log log = progress_log_make(-1);
            CHECK_STATUS(cgp_deformer_set_progress(d, progress_log_call, &log, &e), CGP_OK, e);
            CHECK_STATUS(cgp_deformer_deform_batch(d, BIG, H, out, threads, &e), CGP_OK, e);
            CHECK(memcmp(out, ref, N * sizeof(double)) == 0);
            CHECK(log.calls == 3 && log.increasing && log.last == 1.0);
            CHECK_STATUS(cgp_deformer_deform_batch_f32(d, BIG, H32, o32, threads, &e), CGP_OK, e);
            CHECK(memcmp(o32, r32, N * sizeof(float)) == 0);
            CHECK(log.calls == 6);
        }
        progress_log stop = progress_log_make(1);
        CHECK_STATUS(cgp_deformer_set_progress(d, progress_log_call, &stop, &e), CGP_OK, e);
        for (size_t q = 0; q < N; ++q) out[q] = -7.0;
        CHECK_STATUS(cgp_deformer_deform_batch(d, BIG, H, out, 2, &e), CGP_ERR_CANCELLED, e);
        CHECK(stop.calls == 1 && strstr(e.msg, "256 of 600") != NULL);
        const size_t done = (size_t)256 * 3 * g.n;
        CHECK(memcmp(out, ref, done * sizeof(double)) == 0);
        int untouched = 1;
        for (size_t q = done; q < N; ++q) untouched &= out[q] == -7.0;
        CHECK(untouched);
        /* a single frame never reports */
        CHECK_STATUS(cgp_deformer_deform(d, H, out, &e), CGP_OK, e);
        CHECK(stop.calls == 1);
        CHECK_STATUS(cgp_deformer_set_progress(d, NULL, NULL, &e), CGP_OK, e);
        CHECK_STATUS(cgp_deformer_deform_batch(d, BIG, H, out, 1, &e), CGP_OK, e);
        CHECK(memcmp(out, ref, N * sizeof(double)) == 0);
        cgp_deformer_destroy(d);
    }
    cgp_error e;
    CHECK_STATUS(cgp_deformer_set_progress(NULL, NULL, NULL, &e), CGP_ERR_INVALID_ARG, e);
    free(H); free(ref); free(out); free(H32); free(r32); free(o32);
    free_mesh(&g);
}

TEST(bad_input) {
    mesh g = make_grid(6, 6, 7);
    cgp_deformer *d = NULL;
    cgp_error e;
    int64_t hh[3] = {0, 5, 35};
    CHECK_STATUS(cgp_deformer_create(g.n, g.V, g.m, g.F, 3, hh, NULL, &d, &e), CGP_OK, e);
    cgp_deformer_destroy(d);
    d = NULL;
    CHECK_STATUS(cgp_deformer_create(g.n, NULL, g.m, g.F, 3, hh, NULL, &d, &e), CGP_ERR_INVALID_ARG, e);
    CHECK_STATUS(cgp_deformer_create(g.n, g.V, g.m, g.F, 3, hh, NULL, NULL, &e), CGP_ERR_INVALID_ARG, e);
    CHECK_STATUS(cgp_deformer_create(g.n, g.V, g.m, g.F, 0, hh, NULL, &d, &e), CGP_ERR_INVALID_ARG, e);
    cgp_deformer_opts o;
    memset(&o, 0, sizeof o);
    CHECK_STATUS(cgp_deformer_create(g.n, g.V, g.m, g.F, 3, hh, &o, &d, &e), CGP_ERR_UNINITIALIZED_OPTS, e);
    o = cgp_deformer_opts_default();
    o.stretch = -1;
    CHECK_STATUS(cgp_deformer_create(g.n, g.V, g.m, g.F, 3, hh, &o, &d, &e), CGP_ERR_INVALID_ARG, e);
    CHECK(strstr(e.msg, "stretch") != NULL);
    o = cgp_deformer_opts_default();
    o.mode = 7;
    CHECK_STATUS(cgp_deformer_create(g.n, g.V, g.m, g.F, 3, hh, &o, &d, &e), CGP_ERR_INVALID_ARG, e);
    /* handles out of range, repeated */
    int64_t bad_h[3] = {0, 36, 4};
    CHECK_STATUS(cgp_deformer_create(g.n, g.V, g.m, g.F, 3, bad_h, NULL, &d, &e), CGP_ERR_INVALID_ARG, e);
    CHECK(strstr(e.msg, "handles[1]") != NULL);
    int64_t rep_h[3] = {3, 7, 3};
    CHECK_STATUS(cgp_deformer_create(g.n, g.V, g.m, g.F, 3, rep_h, NULL, &d, &e), CGP_ERR_INVALID_ARG, e);
    CHECK(strstr(e.msg, "handles[0] and handles[2]") != NULL);
    /* bad face indices */
    int64_t *F2 = malloc(3 * (g.m + 1) * sizeof(int64_t));
    memcpy(F2, g.F, 3 * g.m * sizeof(int64_t));
    F2[3 * 4 + 1] = -2;
    CHECK_STATUS(cgp_deformer_create(g.n, g.V, g.m, F2, 3, hh, NULL, &d, &e), CGP_ERR_INVALID_ARG, e);
    CHECK(strstr(e.msg, "F[4]") != NULL);
    memcpy(F2, g.F, 3 * g.m * sizeof(int64_t));
    F2[3 * 2 + 2] = F2[3 * 2];
    CHECK_STATUS(cgp_deformer_create(g.n, g.V, g.m, F2, 3, hh, NULL, &d, &e), CGP_ERR_INVALID_ARG, e);
    CHECK(strstr(e.msg, "repeats") != NULL);
    /* non-manifold edge: a third face on the edge of face 0 */
    memcpy(F2, g.F, 3 * g.m * sizeof(int64_t));
    F2[3 * g.m] = g.F[1]; F2[3 * g.m + 1] = g.F[2]; F2[3 * g.m + 2] = 20; /* (1, 6) is interior */
    CHECK_STATUS(cgp_deformer_create(g.n, g.V, g.m + 1, F2, 3, hh, NULL, &d, &e), CGP_ERR_INVALID_ARG, e);
    CHECK(strstr(e.msg, "non-manifold") != NULL);
    /* NaN positions */
    double *V2 = malloc(3 * g.n * sizeof(double));
    memcpy(V2, g.V, 3 * g.n * sizeof(double));
    V2[3 * 8 + 1] = NAN;
    CHECK_STATUS(cgp_deformer_create(g.n, V2, g.m, g.F, 3, hh, NULL, &d, &e), CGP_ERR_NONFINITE, e);
    CHECK(strstr(e.msg, "V[25]") != NULL);
    /* a degenerate (collinear) triangle: reported, or dropped with a tolerance */
    int64_t Fd[3 * 3] = {0, 1, 2, 0, 2, 3, 1, 4, 3};
    double Vd[3 * 5] = {0, 0, 0, 1, 0, 0, 2, 0, 0, 1, 1, 0, 2, 1, 0};
    int64_t hd[2] = {0, 3};
    CHECK_STATUS(cgp_deformer_create(5, Vd, 3, Fd, 2, hd, NULL, &d, &e), CGP_ERR_INVALID_ARG, e);
    CHECK(strstr(e.msg, "F[0]") != NULL && strstr(e.msg, "degenerate") != NULL);
    o = cgp_deformer_opts_default();
    o.degenerate_area_tol = 0.0; /* drop it */
    CHECK_STATUS(cgp_deformer_create(5, Vd, 3, Fd, 2, hd, &o, &d, &e), CGP_OK, e);
    CHECK(d && cgp_deformer_dropped_faces(d) == 1);
    cgp_deformer_destroy(d);
    d = NULL;
    /* dropping a large tolerance leaves vertices in no triangle */
    o.degenerate_area_tol = 10.0;
    CHECK_STATUS(cgp_deformer_create(5, Vd, 3, Fd, 2, hd, &o, &d, &e), CGP_ERR_INVALID_ARG, e);
    CHECK(strstr(e.msg, "in no triangle") != NULL);
    /* a connected component without a handle: two grids side by side */
    size_t n2 = 2 * g.n, m2 = 2 * g.m;
    double *VV = malloc(3 * n2 * sizeof(double));
    int64_t *FF = malloc(3 * m2 * sizeof(int64_t));
    memcpy(VV, g.V, 3 * g.n * sizeof(double));
    for (size_t q = 0; q < 3 * g.n; ++q) VV[3 * g.n + q] = g.V[q] + (q % 3 == 0 ? 3.0 : 0.0);
    memcpy(FF, g.F, 3 * g.m * sizeof(int64_t));
    for (size_t q = 0; q < 3 * g.m; ++q) FF[3 * g.m + q] = g.F[q] + (int64_t)g.n;
    CHECK_STATUS(cgp_deformer_create(n2, VV, m2, FF, 3, hh, NULL, &d, &e), CGP_ERR_INVALID_ARG, e);
    CHECK(strstr(e.msg, "component 1") != NULL && strstr(e.msg, "36 vertices") != NULL);
    int64_t hh2[2] = {0, 40};
    CHECK_STATUS(cgp_deformer_create(n2, VV, m2, FF, 2, hh2, NULL, &d, &e), CGP_OK, e);
    cgp_deformer_destroy(d);
    d = NULL;
    /* deform: NaN handle positions, NULLs; a failed call leaves the deformer usable */
    CHECK_STATUS(cgp_deformer_create(g.n, g.V, g.m, g.F, 3, hh, NULL, &d, &e), CGP_OK, e);
    double P[9], *out = malloc(3 * g.n * sizeof(double));
    for (int k = 0; k < 3; ++k)
        for (int c = 0; c < 3; ++c) P[3 * k + c] = g.V[3 * hh[k] + c];
    P[4] = INFINITY;
    CHECK_STATUS(cgp_deformer_deform(d, P, out, &e), CGP_ERR_NONFINITE, e);
    CHECK(strstr(e.msg, "handle_positions[4]") != NULL);
    P[4] = g.V[3 * hh[1] + 1];
    CHECK_STATUS(cgp_deformer_deform(d, NULL, out, &e), CGP_ERR_INVALID_ARG, e);
    CHECK_STATUS(cgp_deformer_deform(d, P, NULL, &e), CGP_ERR_INVALID_ARG, e);
    CHECK_STATUS(cgp_deformer_deform_batch(d, 1, P, out, -1, &e), CGP_ERR_INVALID_ARG, e);
    CHECK_STATUS(cgp_deformer_deform(d, P, out, &e), CGP_OK, e);
    CHECK(max_abs_diff(out, g.V, 3 * g.n) < 1e-12);
    cgp_deformer_destroy(d);
    cgp_deformer_destroy(NULL);
    free(out); free(V2); free(F2); free(VV); free(FF);
    free_mesh(&g);
}

/* The opts allocator serves the deformer's own allocations; all are returned at destroy. Every allocation
 * failing in turn (cgp_allocation_limit) gives OUT_OF_MEMORY and leaks nothing. */
TEST(allocator_and_failure_injection) {
    mesh g = make_grid(10, 10, 7);
    cgp_allocation_limit lim;
    cgp_allocator a;
    cgp_error e;
    CHECK_STATUS(cgp_allocator_limit(&lim, NULL, CGP_NO_LIMIT, CGP_NO_LIMIT, &a, &e), CGP_OK, e);
    cgp_deformer_opts o = cgp_deformer_opts_default();
    o.allocator = &a;
    cgp_deformer *d = NULL;
    CHECK_STATUS(cgp_deformer_create(g.n, g.V, g.m, g.F, NH - 3, HANDLES, &o, &d, &e), CGP_OK, e);
    CHECK(lim.live_allocations > 0);
    size_t total = lim.allocations;
    cgp_deformer_destroy(d);
    CHECK(lim.live_allocations == 0);
    for (size_t k = 0; k < total; ++k) {
        CHECK_STATUS(cgp_allocator_limit(&lim, NULL, k, CGP_NO_LIMIT, &a, &e), CGP_OK, e);
        d = NULL;
        cgp_status s = cgp_deformer_create(g.n, g.V, g.m, g.F, NH - 3, HANDLES, &o, &d, &e);
        CHECK(s == CGP_ERR_OUT_OF_MEMORY && e.status == CGP_ERR_OUT_OF_MEMORY && d == NULL && lim.refused > 0);
        CHECK(lim.live_allocations == 0);
    }
    free_mesh(&g);
}

/* The basis solve is split over threads by groups of W's columns: W must be bit-identical for any thread count,
 * also when the groups split unevenly (13 handles: groups of 4, 4, 4, 1), and must match the solve mode. */
TEST(basis_same_for_any_thread_count) {
    mesh g = make_grid(40, 30, 7);
    enum { H = 13 };
    int64_t hs[H];
    for (size_t k = 0; k < H; ++k) hs[k] = (int64_t)((k * 97 + 5) % g.n);
    double *W[4] = {NULL, NULL, NULL, NULL};
    const int threads[4] = {1, 2, 3, 0};
    cgp_error e;
    for (int q = 0; q < 4; ++q) {
        cgp_deformer_opts o = cgp_deformer_opts_default();
        o.mode = CGP_DEFORMER_MODE_BASIS;
        o.precision = CGP_DEFORMER_FLOAT64;
        o.threads = threads[q];
        cgp_deformer *d = NULL;
        CHECK_STATUS(cgp_deformer_create(g.n, g.V, g.m, g.F, H, hs, &o, &d, &e), CGP_OK, e);
        if (!d) continue;
        W[q] = malloc(g.n * H * sizeof(double));
        CHECK_STATUS(cgp_deformer_basis(d, W[q], &e), CGP_OK, e);
        cgp_deformer_destroy(d);
    }
    for (int q = 1; q < 4; ++q)
        CHECK(W[0] && W[q] && memcmp(W[0], W[q], g.n * H * sizeof(double)) == 0);
    /* column k of W is the solve mode's response to a unit offset of handle k along x */
    cgp_deformer_opts o = cgp_deformer_opts_default();
    o.mode = CGP_DEFORMER_MODE_SOLVE;
    cgp_deformer *ds = NULL;
    CHECK_STATUS(cgp_deformer_create(g.n, g.V, g.m, g.F, H, hs, &o, &ds, &e), CGP_OK, e);
    double P[3 * H], *out = malloc(3 * g.n * sizeof(double)), worst = 0;
    for (size_t k = 0; ds && W[0] && k < H; ++k) {
        for (size_t j = 0; j < H; ++j)
            for (int c = 0; c < 3; ++c) P[3 * j + c] = g.V[3 * hs[j] + c] + (j == k && c == 0);
        CHECK_STATUS(cgp_deformer_deform(ds, P, out, &e), CGP_OK, e);
        for (size_t v = 0; v < g.n; ++v) worst = fmax(worst, fabs(out[3 * v] - g.V[3 * v] - W[0][v * H + k]));
    }
    CHECK(worst < 1e-10);
    cgp_deformer_destroy(ds);
    for (int q = 0; q < 4; ++q) free(W[q]);
    free(out);
    free_mesh(&g);
}

/* Attack pass 11: a float32 (or float16) basis rounds the handle offsets to float32 and accumulates in float32,
 * so handles more than 3.4e38 from their rest positions (a mesh in a unit 1e39 times too large) gave CGP_OK with
 * every vertex Inf / NaN; a face file with a weight or rest position near 1e306 (CRC fixed) did the same with
 * ordinary handles. Such calls now check their output and refuse an overflow (CGP_ERR_NONFINITE), naming the
 * frame and vertex; ordinary frames give the same bits as before. */
TEST(overflowing_frames_are_refused) {
    mesh g = make_grid(8, 8, 77);
    int64_t handles[6] = {0, 9, 20, 35, 50, 63};
    double *Vs = malloc(3 * g.n * sizeof(double)), H[6 * 3], out[64 * 3], out2[2 * 64 * 3], H2[2 * 6 * 3];
    float Hf[6 * 3], outf[64 * 3];
    for (int prec = 0; prec < 3; ++prec)
        for (int big = 0; big < 2; ++big) {
            const double sc = big ? 1e39 : 1e30; /* 1e30: checked, and finite */
            for (size_t i = 0; i < 3 * g.n; ++i) Vs[i] = sc * g.V[i];
            cgp_deformer_opts o = cgp_deformer_opts_default();
            o.mode = CGP_DEFORMER_MODE_BASIS;
            o.precision = prec == 0 ? CGP_DEFORMER_FLOAT32 : prec == 1 ? CGP_DEFORMER_FLOAT64 : CGP_DEFORMER_FLOAT16;
            cgp_deformer *d = NULL;
            cgp_error e;
            CHECK_STATUS(cgp_deformer_create(g.n, Vs, g.m, g.F, 6, handles, &o, &d, &e), CGP_OK, e);
            if (!d) continue;
            for (int k = 0; k < 6; ++k)
                for (int c = 0; c < 3; ++c) H[3 * k + c] = Vs[3 * handles[k] + c] + sc * (0.6 + 0.2 * sin(k + c));
            memcpy(H2, H, sizeof H);
            memcpy(H2 + 18, H, sizeof H);
            const cgp_status want = big && prec != 1 ? CGP_ERR_NONFINITE : CGP_OK;
            CHECK_STATUS(cgp_deformer_deform(d, H, out, &e), want, e);
            if (want != CGP_OK) CHECK(strstr(e.msg, "frame 0, vertex") != NULL && strstr(e.msg, "float32") != NULL);
            CHECK_STATUS(cgp_deformer_deform_batch(d, 2, H2, out2, 1, &e), want, e);
            if (want == CGP_OK) {
                for (size_t i = 0; i < 3 * g.n; ++i) CHECK(isfinite(out[i]) && out2[i] == out[i]);
            }
            /* float32 handles and vertices: 1e39 is beyond float32 itself, whatever the basis (refused as input) */
            for (int q = 0; q < 18; ++q) Hf[q] = (float)H[q];
            CHECK_STATUS(cgp_deformer_deform_f32(d, Hf, outf, &e), big ? CGP_ERR_NONFINITE : CGP_OK, e);
            for (size_t i = 0; !big && i < 3 * g.n; ++i) CHECK(isfinite(outf[i]));
            cgp_deformer_destroy(d);
        }
    free(Vs);
    free(g.V);
    free(g.F);
}

int main(void) {
    RUN(matches_dense_reference);
    RUN(handles_rest_and_translation);
    RUN(basis_equals_solve_and_threads);
    RUN(basis_same_for_any_thread_count);
    RUN(voronoi_mass_differs_and_is_valid);
    RUN(bad_input);
    RUN(batch_progress_and_cancel);
    RUN(allocator_and_failure_injection);
    RUN(overflowing_frames_are_refused);
    return test_summary();
}
