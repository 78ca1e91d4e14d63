/* The inverse rig (rig.c): the KKT conditions of the bounded least squares checked on random rigs at length
 * scales 1e-3..1e3, exact recovery of in-bound weights, dependent shapes named and regularised, sequence
 * solves bit-identical for any thread count, no allocation per frame, bad input refused. */
#include "cgp/cgp.h"
#include "test_alloc.h"
#include "test_macros.h"
#include "test_progress.h"

#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

enum { K = 12, M = 20, N3 = 3 * M, FR = 150 };

static uint64_t rng_state = 88172645463325252ull;
static double urand(void) { /* xorshift64*: [0, 1) */
    rng_state ^= rng_state >> 12;
    rng_state ^= rng_state << 25;
    rng_state ^= rng_state >> 27;
    return (double)((rng_state * 2685821657736338717ull) >> 11) / 9007199254740992.0;
}


static void random_rig(double scale, double *D, double *n) {
    for (int i = 0; i < K * N3; ++i) D[i] = scale * (urand() - 0.5);
    for (int i = 0; i < N3; ++i) n[i] = scale * 10.0 * (urand() - 0.5);
}

/* Checks the KKT conditions of min 1/2 |D w - b|^2 on [lo, hi]: g = D^T (D w - b); g_k ~ 0 where w_k is inside,
 * >= 0 at the lower bound, <= 0 at the upper. Tolerance relative to |D|^2 (the gradient's scale). */
static void check_kkt(const double *D, const double *n, const double *m, const double *w, const double *lo,
                      const double *hi, double rel) {
    double r[N3], g2 = 0;
    for (int p = 0; p < N3; ++p) {
        double v = n[p] - m[p];
        for (int k = 0; k < K; ++k) v += w[k] * D[k * N3 + p];
        r[p] = v;
    }
    for (int i = 0; i < K * N3; ++i) g2 += D[i] * D[i];
    double tol = rel * g2 / K;
    for (int k = 0; k < K; ++k) {
        double g = 0;
        for (int p = 0; p < N3; ++p) g += D[k * N3 + p] * r[p];
        CHECK(w[k] >= lo[k] && w[k] <= hi[k]);
        if (w[k] > lo[k] && w[k] < hi[k]) CHECK(fabs(g) <= tol);
        else if (w[k] == lo[k]) CHECK(g >= -tol);
        else CHECK(g <= tol);
    }
}

TEST(kkt_at_every_scale) {
    static double D[K * N3], n[N3], m[N3], wt[K], w[K], lo[K], hi[K];
    for (int k = 0; k < K; ++k) {
        lo[k] = k == 3 ? -1.0 : 0.0;
        hi[k] = 1.0;
    }
    double scales[] = {1e-3, 1.0, 1e3};
    for (int si = 0; si < 3; ++si) {
        random_rig(scales[si], D, n);
        cgp_rig *rig = NULL;
        cgp_rig_scratch *s = NULL;
        cgp_error e;
        CHECK_STATUS(cgp_rig_create(K, M, D, n, lo, hi, NULL, &rig, &e), CGP_OK, e);
        CHECK_STATUS(cgp_rig_scratch_create(rig, &s, &e), CGP_OK, e);
        CHECK(cgp_rig_dependent(rig, NULL, 0) == 0);
        CHECK(cgp_rig_regularisation(rig) == 0.0);
        for (int trial = 0; trial < 50; ++trial) {
            for (int k = 0; k < K; ++k) wt[k] = 2.4 * urand() - 0.7; /* many outside [0, 1] */
            CHECK_STATUS(cgp_rig_markers(rig, 1, wt, m, &e), CGP_OK, e);
            for (int p = 0; p < N3; ++p) m[p] += 0.3 * scales[si] * (urand() - 0.5);
            cgp_rig_report rep;
            CHECK_STATUS(cgp_rig_solve_frame(rig, s, m, trial % 2 ? wt : NULL, NULL, NULL, w, &rep, &e), CGP_OK, e);
            check_kkt(D, n, m, w, lo, hi, 1e-9);
            CHECK(rep.n_free + rep.n_lower + rep.n_upper == K);
            CHECK(rep.iterations >= 1);
        }
        cgp_rig_scratch_destroy(s);
        cgp_rig_destroy(rig);
    }
}

/* Warm starts near the answer (a smooth take: the primal-dual phase finds the active set) and far from it (a
 * jump to other weights every 8th frame, warm-started from the frame before: the phase gives up and the primal
 * method solves from the start), on a well-conditioned rig of 40 shapes: the KKT conditions every frame, and
 * the cold start's answer. */
TEST(warm_starts_near_and_far) {
    enum { K2 = 40, M2 = 40, N2 = 3 * M2, F2 = 64 };
    static double D[K2 * N2], n[N2], m[N2], wt[K2], w[F2][K2], wc[K2], r[N2];
    for (int i = 0; i < K2 * N2; ++i) D[i] = urand() - 0.5;
    for (int i = 0; i < N2; ++i) n[i] = urand() - 0.5;
    cgp_rig *rig = NULL;
    cgp_rig_scratch *s = NULL, *sc = NULL;
    cgp_error e;
    CHECK_STATUS(cgp_rig_create(K2, M2, D, n, NULL, NULL, NULL, &rig, &e), CGP_OK, e);
    CHECK_STATUS(cgp_rig_scratch_create(rig, &s, &e), CGP_OK, e);
    CHECK_STATUS(cgp_rig_scratch_create(rig, &sc, &e), CGP_OK, e);
    double g2 = 0;
    for (int i = 0; i < K2 * N2; ++i) g2 += D[i] * D[i];
    for (int f = 0; f < F2; ++f) {
        for (int k = 0; k < K2; ++k) /* about a third below 0 and a sixth above 1 */
            wt[k] = f % 8 == 7 ? 2.0 * urand() - 0.6 : 0.5 + 0.9 * sin(0.15 * f + 0.7 * k);
        CHECK_STATUS(cgp_rig_markers(rig, 1, wt, m, &e), CGP_OK, e);
        for (int p = 0; p < N2; ++p) m[p] += 0.05 * (urand() - 0.5);
        CHECK_STATUS(cgp_rig_solve_frame(rig, s, m, f ? w[f - 1] : NULL, NULL, NULL, w[f], NULL, &e), CGP_OK, e);
        CHECK_STATUS(cgp_rig_solve_frame(rig, sc, m, NULL, NULL, NULL, wc, NULL, &e), CGP_OK, e);
        for (int p = 0; p < N2; ++p) {
            double v = n[p] - m[p];
            for (int k = 0; k < K2; ++k) v += w[f][k] * D[k * N2 + p];
            r[p] = v;
        }
        for (int k = 0; k < K2; ++k) {
            double g = 0, tol = 1e-9 * g2 / K2;
            for (int p = 0; p < N2; ++p) g += D[k * N2 + p] * r[p];
            CHECK(w[f][k] >= 0.0 && w[f][k] <= 1.0);
            if (w[f][k] > 0.0 && w[f][k] < 1.0) CHECK(fabs(g) <= tol);
            else if (w[f][k] == 0.0) CHECK(g >= -tol);
            else CHECK(g <= tol);
            CHECK_NEAR(w[f][k], wc[k], 1e-9);
        }
    }
    cgp_rig_scratch_destroy(sc);
    cgp_rig_scratch_destroy(s);
    cgp_rig_destroy(rig);
}

TEST(recovers_inbound_weights_exactly) {
    static double D[K * N3], n[N3], m[N3], wt[K], w[K];
    random_rig(2.0, D, n);
    cgp_rig *rig = NULL;
    cgp_rig_scratch *s = NULL;
    cgp_error e;
    CHECK_STATUS(cgp_rig_create(K, M, D, n, NULL, NULL, NULL, &rig, &e), CGP_OK, e);
    CHECK_STATUS(cgp_rig_scratch_create(rig, &s, &e), CGP_OK, e);
    for (int k = 0; k < K; ++k) wt[k] = k % 3 == 0 ? 0.0 : (k % 5 == 0 ? 1.0 : 0.1 + 0.8 * urand());
    cgp_rig_markers(rig, 1, wt, m, &e);
    cgp_rig_report rep;
    CHECK_STATUS(cgp_rig_solve_frame(rig, s, m, NULL, NULL, NULL, w, &rep, &e), CGP_OK, e);
    for (int k = 0; k < K; ++k) CHECK_NEAR(w[k], wt[k], 1e-10);
    CHECK(rep.residual < 1e-10);
    cgp_rig_scratch_destroy(s);
    cgp_rig_destroy(rig);
}

TEST(sparsity_and_smoothness) {
    static double D[K * N3], n[N3], m[N3], wt[K], w0[K], w1[K], w2[K], tgt[K];
    random_rig(1.0, D, n);
    cgp_rig *rig = NULL;
    cgp_rig_scratch *s = NULL;
    cgp_error e;
    CHECK_STATUS(cgp_rig_create(K, M, D, n, NULL, NULL, NULL, &rig, &e), CGP_OK, e);
    CHECK_STATUS(cgp_rig_scratch_create(rig, &s, &e), CGP_OK, e);
    for (int k = 0; k < K; ++k) wt[k] = 0.5 * urand();
    cgp_rig_markers(rig, 1, wt, m, &e);
    cgp_rig_solve_opts o = cgp_rig_solve_opts_default();
    CHECK_STATUS(cgp_rig_solve_frame(rig, s, m, NULL, NULL, &o, w0, NULL, &e), CGP_OK, e);
    o.sparsity = 0.05;
    CHECK_STATUS(cgp_rig_solve_frame(rig, s, m, NULL, NULL, &o, w1, NULL, &e), CGP_OK, e);
    double s0 = 0, s1 = 0;
    for (int k = 0; k < K; ++k) {
        s0 += w0[k];
        s1 += w1[k];
    }
    CHECK(s1 < s0);
    /* KKT of the sparse problem: g_k + lambda s = 0 inside, >= 0 at 0 */
    double sc = cgp_rig_scale(rig), r[N3];
    for (int p = 0; p < N3; ++p) {
        r[p] = n[p] - m[p];
        for (int k = 0; k < K; ++k) r[p] += w1[k] * D[k * N3 + p];
    }
    for (int k = 0; k < K; ++k) {
        double g = o.sparsity * sc;
        for (int p = 0; p < N3; ++p) g += D[k * N3 + p] * r[p];
        if (w1[k] > 0 && w1[k] < 1) CHECK(fabs(g) < 1e-9 * sc);
        else if (w1[k] == 0) CHECK(g > -1e-9 * sc);
    }
    /* smoothness toward a target: a huge weight lands on the target (clipped), zero weight changes nothing */
    for (int k = 0; k < K; ++k) tgt[k] = 0.25;
    o.sparsity = 0;
    o.smooth = 1e9;
    CHECK_STATUS(cgp_rig_solve_frame(rig, s, m, NULL, tgt, &o, w2, NULL, &e), CGP_OK, e);
    for (int k = 0; k < K; ++k) CHECK_NEAR(w2[k], 0.25, 1e-6);
    o.smooth = 0;
    CHECK_STATUS(cgp_rig_solve_frame(rig, s, m, NULL, tgt, &o, w2, NULL, &e), CGP_OK, e);
    for (int k = 0; k < K; ++k) CHECK(w2[k] == w0[k]);
    cgp_rig_scratch_destroy(s);
    cgp_rig_destroy(rig);
}

/* The weights-space solve toward per-frame priors: the KKT point of 1/2 |D w - b|^2 + 1/2 mu s |w - p_f|^2 on
 * [0, 1] at every frame (checked against the gradient formula), bit-identical for 1 and 3 threads, weight 0 =
 * the plain solve, and bad priors refused. */
TEST(solve_toward_prior) {
    static double D[K * N3], n[N3], Wt[FR * K], Mk[FR * N3], P[FR * K], W1[FR * K], W3[FR * K], W0[FR * K],
        Wp[FR * K];
    random_rig(0.01, D, n);
    cgp_rig *rig = NULL;
    cgp_error e;
    CHECK_STATUS(cgp_rig_create(K, M, D, n, NULL, NULL, NULL, &rig, &e), CGP_OK, e);
    for (int i = 0; i < FR * K; ++i) {
        Wt[i] = 1.2 * urand() - 0.1;
        P[i] = urand();
    }
    CHECK_STATUS(cgp_rig_markers(rig, FR, Wt, Mk, &e), CGP_OK, e);
    cgp_rig_solve_opts o = cgp_rig_solve_opts_default();
    o.smooth = 0.2;
    CHECK_STATUS(cgp_rig_solve_sequence_toward(rig, FR, Mk, P, &o, W1, NULL, 1, &e), CGP_OK, e);
    CHECK_STATUS(cgp_rig_solve_sequence_toward(rig, FR, Mk, P, &o, W3, NULL, 3, &e), CGP_OK, e);
    CHECK(memcmp(W1, W3, sizeof W1) == 0);
    double sc = cgp_rig_scale(rig), moved = 0;
    for (int f = 0; f < FR; ++f) {
        const double *w = W1 + f * K, *m = Mk + f * N3, *p = P + f * K;
        double r[N3];
        for (int q = 0; q < N3; ++q) {
            r[q] = n[q] - m[q];
            for (int k = 0; k < K; ++k) r[q] += w[k] * D[k * N3 + q];
        }
        for (int k = 0; k < K; ++k) {
            double g = o.smooth * sc * (w[k] - p[k]);
            for (int q = 0; q < N3; ++q) g += D[k * N3 + q] * r[q];
            CHECK(w[k] >= 0 && w[k] <= 1);
            if (w[k] > 0 && w[k] < 1) CHECK(fabs(g) < 1e-9 * sc);
            else if (w[k] == 0) CHECK(g > -1e-9 * sc);
            else CHECK(g < 1e-9 * sc);
            moved = fmax(moved, fabs(w[k] - Wt[f * K + k]));
        }
    }
    CHECK(moved > 1e-3); /* the prior pulled */
    o.smooth = 0;
    CHECK_STATUS(cgp_rig_solve_sequence_toward(rig, FR, Mk, P, &o, W0, NULL, 2, &e), CGP_OK, e);
    CHECK_STATUS(cgp_rig_solve_sequence(rig, FR, Mk, &o, Wp, NULL, 2, &e), CGP_OK, e);
    for (int i = 0; i < FR * K; ++i) CHECK_NEAR(W0[i], Wp[i], 1e-9);
    P[17] = NAN;
    CHECK_STATUS(cgp_rig_solve_sequence_toward(rig, FR, Mk, P, &o, W0, NULL, 1, &e), CGP_ERR_NONFINITE, e);
    CHECK_STATUS(cgp_rig_solve_sequence_toward(rig, FR, Mk, NULL, &o, W0, NULL, 1, &e), CGP_ERR_INVALID_ARG, e);
    CHECK_STATUS(cgp_rig_solve_sequence_toward(rig, 0, Mk, P, &o, W0, NULL, 1, &e), CGP_ERR_INVALID_ARG, e);
    o.smooth = -1;
    P[17] = 0.5;
    CHECK_STATUS(cgp_rig_solve_sequence_toward(rig, FR, Mk, P, &o, W0, NULL, 1, &e), CGP_ERR_INVALID_ARG, e);
    cgp_rig_destroy(rig);
}

TEST(dependent_shapes_named_and_regularised) {
    static double D[K * N3], n[N3], m[N3], w[K], wt[K];
    random_rig(1.0, D, n);
    for (int p = 0; p < N3; ++p) {
        D[5 * N3 + p] = D[2 * N3 + p];                     /* shape 5 duplicates shape 2 */
        D[9 * N3 + p] = 0.5 * D[0 * N3 + p] + D[1 * N3 + p]; /* shape 9 is a combination */
        D[11 * N3 + p] = 0.0;                              /* shape 11 moves no marker */
    }
    cgp_rig *rig = NULL;
    cgp_rig_scratch *s = NULL;
    cgp_error e;
    CHECK_STATUS(cgp_rig_create(K, M, D, n, NULL, NULL, NULL, &rig, &e), CGP_OK, e);
    size_t dep[K];
    CHECK(cgp_rig_dependent(rig, dep, K) == 3);
    CHECK(dep[0] == 5 && dep[1] == 9 && dep[2] == 11);
    CHECK(cgp_rig_regularisation(rig) == CGP_RIG_RIDGE);
    CHECK_STATUS(cgp_rig_scratch_create(rig, &s, &e), CGP_OK, e);
    for (int k = 0; k < K; ++k) wt[k] = 0.2;
    wt[2] = 0.6;
    wt[5] = 0.0;
    cgp_rig_markers(rig, 1, wt, m, &e);
    CHECK_STATUS(cgp_rig_solve_frame(rig, s, m, NULL, NULL, NULL, w, NULL, &e), CGP_OK, e);
    /* the ridge is on the dependent shapes only: the copy (5) and the combination (9) take ~nothing, the
     * earlier shapes carry the motion, the zero shape stays at 0 */
    CHECK_NEAR(w[2], 0.6, 1e-6);
    CHECK_NEAR(w[5], 0.0, 1e-6);
    CHECK_NEAR(w[0], 0.3, 1e-6);
    CHECK_NEAR(w[1], 0.4, 1e-6);
    CHECK_NEAR(w[9], 0.0, 1e-6);
    CHECK_NEAR(w[11], 0.0, 1e-12);
    double r2 = 0;
    double mm[N3];
    cgp_rig_markers(rig, 1, w, mm, &e);
    for (int p = 0; p < N3; ++p) r2 += (mm[p] - m[p]) * (mm[p] - m[p]);
    CHECK(sqrt(r2 / M) < 1e-6);
    cgp_rig_scratch_destroy(s);
    cgp_rig_destroy(rig);
}

/* The sequence solves' progress: blocks of 256 frames (both passes with smooth > 0), rising fractions ending at
 * 1, the same bits with and without a callback for any thread count, and a cancel at the first call leaves the
 * frames after the first block untouched. */
TEST(sequence_progress_and_cancel) {
    enum { BIG = 600 };
    static double D[K * N3], n[N3], Wt[BIG * K], Mk[BIG * N3], ref[BIG * K], W[BIG * K];
    random_rig(1.0, D, n);
    cgp_rig *rig = NULL;
    cgp_error e;
    CHECK_STATUS(cgp_rig_create(K, M, D, n, NULL, NULL, NULL, &rig, &e), CGP_OK, e);
    if (!rig) return;
    for (int f = 0; f < BIG; ++f)
        for (int k = 0; k < K; ++k) Wt[f * K + k] = 0.5 + 0.7 * sin(0.05 * f * (k + 1) + k);
    CHECK_STATUS(cgp_rig_markers(rig, BIG, Wt, Mk, &e), CGP_OK, e);
    cgp_rig_solve_opts o = cgp_rig_solve_opts_default();
    o.sparsity = 0.001;
    for (int smooth = 0; smooth <= 1; ++smooth) {
        o.smooth = smooth ? 0.2 : 0.0;
        CHECK_STATUS(cgp_rig_solve_sequence(rig, BIG, Mk, &o, ref, NULL, 2, &e), CGP_OK, e);
        for (int threads = 1; threads <= 3; threads += 2) {
            progress_log log = progress_log_make(-1);
            CHECK_STATUS(cgp_rig_set_progress(rig, progress_log_call, &log, &e), CGP_OK, e);
            CHECK_STATUS(cgp_rig_solve_sequence(rig, BIG, Mk, &o, W, NULL, threads, &e), CGP_OK, e);
            CHECK(memcmp(W, ref, sizeof W) == 0);
            CHECK(log.calls == (smooth ? 6 : 3) && log.increasing && log.last == 1.0);
            CHECK_STATUS(cgp_rig_set_progress(rig, NULL, NULL, &e), CGP_OK, e);
        }
        progress_log stop = progress_log_make(1);
        CHECK_STATUS(cgp_rig_set_progress(rig, progress_log_call, &stop, &e), CGP_OK, e);
        for (int q = 0; q < BIG * K; ++q) W[q] = -7.0;
        CHECK_STATUS(cgp_rig_solve_sequence(rig, BIG, Mk, &o, W, NULL, 2, &e), CGP_ERR_CANCELLED, e);
        CHECK(stop.calls == 1 && strstr(e.msg, "256 of 600") != NULL);
        const int done = smooth ? 0 : 256 * K; /* smooth: cancelled in the first pass, nothing final yet */
        CHECK(memcmp(W, ref, sizeof(double) * (size_t)done) == 0);
        int untouched = 1;
        for (int q = done; q < BIG * K; ++q) untouched &= W[q] == -7.0;
        CHECK(untouched);
        CHECK_STATUS(cgp_rig_set_progress(rig, NULL, NULL, &e), CGP_OK, e);
    }
    /* toward prior weights: the same blocks */
    o.smooth = 0.1;
    CHECK_STATUS(cgp_rig_solve_sequence_toward(rig, BIG, Mk, Wt, &o, ref, NULL, 2, &e), CGP_OK, e);
    progress_log log = progress_log_make(-1);
    CHECK_STATUS(cgp_rig_set_progress(rig, progress_log_call, &log, &e), CGP_OK, e);
    CHECK_STATUS(cgp_rig_solve_sequence_toward(rig, BIG, Mk, Wt, &o, W, NULL, 1, &e), CGP_OK, e);
    CHECK(memcmp(W, ref, sizeof W) == 0);
    CHECK(log.calls == 3 && log.increasing && log.last == 1.0);
    progress_log stop = progress_log_make(2);
    CHECK_STATUS(cgp_rig_set_progress(rig, progress_log_call, &stop, &e), CGP_OK, e);
    CHECK_STATUS(cgp_rig_solve_sequence_toward(rig, BIG, Mk, Wt, &o, W, NULL, 2, &e), CGP_ERR_CANCELLED, e);
    CHECK(stop.calls == 2 && strstr(e.msg, "512 of 600") != NULL);
    CHECK_STATUS(cgp_rig_set_progress(NULL, NULL, NULL, &e), CGP_ERR_INVALID_ARG, e);
    cgp_rig_destroy(rig);
}

TEST(sequence_thread_independent_and_allocation_free) {
    static double D[K * N3], n[N3], Wt[FR * K], Mk[FR * N3], W1[FR * K], W2[FR * K], W3[FR * K], w[K];
    random_rig(1.0, D, n);
    cgp_rig_opts ro = cgp_rig_opts_default();
    ro.allocator = &counting;
    cgp_rig *rig = NULL;
    cgp_rig_scratch *s = NULL;
    cgp_error e;
    CHECK_STATUS(cgp_rig_create(K, M, D, n, NULL, NULL, &ro, &rig, &e), CGP_OK, e);
    for (int f = 0; f < FR; ++f)
        for (int k = 0; k < K; ++k) Wt[f * K + k] = 0.5 + 0.7 * sin(0.05 * f * (k + 1) + k);
    CHECK_STATUS(cgp_rig_markers(rig, FR, Wt, Mk, &e), CGP_OK, e);
    cgp_rig_solve_opts o = cgp_rig_solve_opts_default();
    o.sparsity = 0.001;
    cgp_rig_report reps[FR];
    CHECK_STATUS(cgp_rig_solve_sequence(rig, FR, Mk, &o, W1, reps, 1, &e), CGP_OK, e);
    CHECK_STATUS(cgp_rig_solve_sequence(rig, FR, Mk, &o, W2, NULL, 2, &e), CGP_OK, e);
    CHECK_STATUS(cgp_rig_solve_sequence(rig, FR, Mk, &o, W3, NULL, 5, &e), CGP_OK, e);
    CHECK(memcmp(W1, W2, sizeof W1) == 0);
    CHECK(memcmp(W1, W3, sizeof W1) == 0);
    /* each frame equals the per-frame solve warm-started from the one before in its chunk */
    CHECK_STATUS(cgp_rig_scratch_create(rig, &s, &e), CGP_OK, e);
    long before = n_allocs;
    int same = 1;
    for (int f = 0; f < FR; ++f) {
        const double *warm = f % CGP_RIG_CHUNK ? W1 + (f - 1) * K : NULL;
        cgp_rig_solve_frame(rig, s, Mk + f * N3, warm, NULL, &o, w, NULL, &e);
        for (int k = 0; k < K; ++k) same &= fabs(w[k] - W1[f * K + k]) <= 1e-12;
    }
    CHECK(same);
    CHECK(n_allocs == before);
    /* smoothing: thread independent, and it shrinks the frame-to-frame variation of a noisy track */
    for (int i = 0; i < FR * N3; ++i) Mk[i] += 0.05 * (urand() - 0.5);
    o.sparsity = 0;
    CHECK_STATUS(cgp_rig_solve_sequence(rig, FR, Mk, &o, W1, NULL, 1, &e), CGP_OK, e);
    o.smooth = 2.0;
    CHECK_STATUS(cgp_rig_solve_sequence(rig, FR, Mk, &o, W2, NULL, 1, &e), CGP_OK, e);
    CHECK_STATUS(cgp_rig_solve_sequence(rig, FR, Mk, &o, W3, NULL, 3, &e), CGP_OK, e);
    CHECK(memcmp(W2, W3, sizeof W2) == 0);
    double v1 = 0, v2 = 0;
    for (int f = 1; f + 1 < FR; ++f)
        for (int k = 0; k < K; ++k) {
            double a = W1[(f + 1) * K + k] - 2 * W1[f * K + k] + W1[(f - 1) * K + k];
            double b = W2[(f + 1) * K + k] - 2 * W2[f * K + k] + W2[(f - 1) * K + k];
            v1 += a * a;
            v2 += b * b;
        }
    CHECK(v2 < 0.8 * v1);
    cgp_rig_scratch_destroy(s);
    cgp_rig_destroy(rig);
}

TEST(bad_input) {
    static double D[K * N3], n[N3], m[N3], w[K], lo[K], hi[K];
    random_rig(1.0, D, n);
    cgp_rig *rig = NULL;
    cgp_rig_scratch *s = NULL;
    cgp_error e;
    CHECK_STATUS(cgp_rig_create(0, M, D, n, NULL, NULL, NULL, &rig, &e), CGP_ERR_INVALID_ARG, e);
    CHECK_STATUS(cgp_rig_create(K, M, NULL, n, NULL, NULL, NULL, &rig, &e), CGP_ERR_INVALID_ARG, e);
    for (int k = 0; k < K; ++k) {
        lo[k] = 0;
        hi[k] = 1;
    }
    lo[4] = 2;
    CHECK_STATUS(cgp_rig_create(K, M, D, n, lo, hi, NULL, &rig, &e), CGP_ERR_INVALID_ARG, e);
    lo[4] = -1;
    D[7] = NAN;
    CHECK_STATUS(cgp_rig_create(K, M, D, n, lo, hi, NULL, &rig, &e), CGP_ERR_NONFINITE, e);
    D[7] = 0.1;
    static double Z[K * N3];
    CHECK_STATUS(cgp_rig_create(K, M, Z, n, NULL, NULL, NULL, &rig, &e), CGP_ERR_INVALID_ARG, e);
    cgp_rig_opts bad = cgp_rig_opts_default();
    bad.guard = 0;
    CHECK_STATUS(cgp_rig_create(K, M, D, n, NULL, NULL, &bad, &rig, &e), CGP_ERR_UNINITIALIZED_OPTS, e);
    CHECK_STATUS(cgp_rig_create(K, M, D, n, lo, hi, NULL, &rig, &e), CGP_OK, e);
    CHECK_STATUS(cgp_rig_scratch_create(rig, &s, &e), CGP_OK, e);
    memcpy(m, n, sizeof m);
    cgp_rig_solve_opts o = cgp_rig_solve_opts_default();
    o.sparsity = 0.1; /* shape 4 has a negative lower bound */
    CHECK_STATUS(cgp_rig_solve_frame(rig, s, m, NULL, NULL, &o, w, NULL, &e), CGP_ERR_INVALID_ARG, e);
    o.sparsity = 0;
    o.smooth = -1;
    CHECK_STATUS(cgp_rig_solve_frame(rig, s, m, NULL, NULL, &o, w, NULL, &e), CGP_ERR_INVALID_ARG, e);
    o.smooth = NAN;
    CHECK_STATUS(cgp_rig_solve_frame(rig, s, m, NULL, NULL, &o, w, NULL, &e), CGP_ERR_INVALID_ARG, e);
    m[3] = INFINITY;
    CHECK_STATUS(cgp_rig_solve_frame(rig, s, m, NULL, NULL, NULL, w, NULL, &e), CGP_ERR_NONFINITE, e);
    CHECK_STATUS(cgp_rig_solve_sequence(rig, 1, m, NULL, w, NULL, 0, &e), CGP_ERR_NONFINITE, e);
    CHECK_STATUS(cgp_rig_solve_sequence(rig, 0, m, NULL, w, NULL, 0, &e), CGP_ERR_INVALID_ARG, e);
    m[3] = 0;
    cgp_rig *other = NULL;
    CHECK_STATUS(cgp_rig_create(K, M, D, n, NULL, NULL, NULL, &other, &e), CGP_OK, e);
    CHECK_STATUS(cgp_rig_solve_frame(other, s, m, NULL, NULL, NULL, w, NULL, &e), CGP_ERR_INVALID_ARG, e);
    o = cgp_rig_solve_opts_default();
    o.max_iterations = 1; /* too few rounds for a cold start far from the answer: a status, not a hang */
    for (int p = 0; p < N3; ++p) m[p] = n[p] + 3.0 * D[p] + 2.0 * D[N3 + p] + D[2 * N3 + p];
    cgp_status st = cgp_rig_solve_frame(rig, s, m, NULL, NULL, &o, w, NULL, &e);
    CHECK(st == CGP_ERR_NO_CONVERGENCE);
    cgp_rig_destroy(other);
    cgp_rig_scratch_destroy(s);
    cgp_rig_destroy(rig);
    cgp_rig_destroy(NULL);
    cgp_rig_scratch_destroy(NULL);
}

/* Attack pass 11: cgp_rig_markers took finite weights far beyond the bounds (1e308, which it accepts: the forward
 * rig is not clipped) and returned CGP_OK with Inf markers; now the overflow is CGP_ERR_NONFINITE naming the frame
 * and marker, and weights of 1e300 (no overflow) still go through. */
TEST(markers_overflow_refused) {
    static double D[K * N3], n[N3], W[2 * K], Mk[2 * N3];
    random_rig(1.0, D, n);
    cgp_rig *rig = NULL;
    cgp_error e;
    CHECK_STATUS(cgp_rig_create(K, M, D, n, NULL, NULL, NULL, &rig, &e), CGP_OK, e);
    if (!rig) return;
    for (int i = 0; i < 2 * K; ++i) W[i] = 0.5;
    W[K + 3] = 1e300;
    CHECK_STATUS(cgp_rig_markers(rig, 2, W, Mk, &e), CGP_OK, e);
    for (int i = 0; i < 2 * N3; ++i) CHECK(isfinite(Mk[i]));
    for (int k = 0; k < K; ++k) W[K + k] = 1.7e308; /* D in [-0.5, 0.5]: some marker's sum is beyond DBL_MAX */
    CHECK_STATUS(cgp_rig_markers(rig, 2, W, Mk, &e), CGP_ERR_NONFINITE, e);
    CHECK(strstr(e.msg, "markers_out") != NULL && strstr(e.msg, "frame 1, marker") != NULL);
    cgp_rig_destroy(rig);
}

int main(void) {
    RUN(kkt_at_every_scale);
    RUN(recovers_inbound_weights_exactly);
    RUN(warm_starts_near_and_far);
    RUN(sparsity_and_smoothness);
    RUN(dependent_shapes_named_and_regularised);
    RUN(sequence_thread_independent_and_allocation_free);
    RUN(bad_input);
    RUN(solve_toward_prior);
    RUN(sequence_progress_and_cancel);
    RUN(markers_overflow_refused);
    return test_summary();
}
