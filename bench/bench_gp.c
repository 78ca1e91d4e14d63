/* Gaussian-process benchmark (C level): fit for N = 10, 30, 100, 300 and predict 1 / 500 frames, D = D' = 27.
 * Peers measured in the same run:
 *   fit     - one factorisation at fixed theta (cgp_gp_fit with optimize = 0): the ratio is the fit's cost in
 *             "likelihood evaluations";
 *   predict - a plain BLAS implementation of Eq. 3 (dgemm for the cross kernel and the mean, dtrsm for the
 *             variance) on the same fitted model, single-threaded.
 * scikit-learn is the peer of bench/bench_gp.py. Nothing is allocated inside the timed loops.
 * OpenBLAS runs single-threaded unless OPENBLAS_NUM_THREADS is set (the program re-executes itself with it):
 * the fit is sequential by design, and on this shared 2-core machine OpenBLAS's pool only adds noise. */
#define _POSIX_C_SOURCE 200809L
#include "cgp/cgp.h"
#include "bench_common.h"
#include "gp_blas_peer.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

enum { D = 27 };

static unsigned long long seed = 7; /* bench_common.h's PRNG */
static double uniform(void) { return bench_uniform(&seed); }
static double normal(void) { return bench_normal(&seed); }

/* A smooth synthetic edit: T = S + 0.3 tanh(S W) + small noise. */
static void make_data(size_t n, double *S, double *T, const double *W) {
    for (size_t i = 0; i < n * D; ++i) S[i] = normal();
    for (size_t i = 0; i < n; ++i)
        for (size_t j = 0; j < D; ++j) {
            double t = 0;
            for (size_t k = 0; k < D; ++k) t += S[i * D + k] * W[k * D + j];
            T[i * D + j] = S[i * D + j] + 0.3 * tanh(t) + 0.01 * normal();
        }
}

static void line(const char *name, bench_stats a, bench_stats peer, const char *peer_name) {
    printf("%-26s median %10.2f us  p99 %10.2f us | %-22s median %10.2f us  p99 %10.2f us | ratio %6.2f\n", name,
           a.median, a.p99, peer_name, peer.median, peer.p99, a.median / peer.median);
}

int main(int argc, char **argv) {
    (void)argc;
    if (!getenv("OPENBLAS_NUM_THREADS")) {
        setenv("OPENBLAS_NUM_THREADS", "1", 1);
        execv("/proc/self/exe", argv);
    }
    static const int ns[4] = {10, 30, 100, 300};
    static const int reps[4] = {200, 100, 20, 7};
    double *W = malloc(sizeof(double) * D * D);
    for (int i = 0; i < D * D; ++i) W[i] = normal() / sqrt((double)D);
    double *times = malloc(sizeof(double) * 20000), *ptimes = malloc(sizeof(double) * 20000);
    printf("bench_gp (C): D = D' = %d, default options (3 starts, max_iter 100), OPENBLAS_NUM_THREADS=%s, times "
           "per call\n", D, getenv("OPENBLAS_NUM_THREADS"));
    for (int c = 0; c < 4; ++c) {
        int n = ns[c];
        double *S = malloc(sizeof(double) * n * D), *T = malloc(sizeof(double) * n * D);
        make_data((size_t)n, S, T, W);
        cgp_gp *gp = NULL;
        cgp_error e;
        if (cgp_gp_create(NULL, &gp, &e) != CGP_OK) return 1;
        double th[2];
        for (int r = 0; r < reps[c]; ++r) {
            double t0 = bench_now_us();
            if (cgp_gp_fit(gp, (size_t)n, D, S, D, T, NULL, 1, &e) != CGP_OK) {
                fprintf(stderr, "fit failed: %s\n", e.msg);
                return 1;
            }
            times[r] = bench_now_us() - t0;
        }
        cgp_gp_get_theta(gp, th, 2, &e);
        for (int r = 0; r < reps[c]; ++r) {
            double t0 = bench_now_us();
            cgp_gp_fit(gp, (size_t)n, D, S, D, T, th, 0, &e);
            ptimes[r] = bench_now_us() - t0;
        }
        char name[64];
        snprintf(name, sizeof name, "fit N=%d", n);
        line(name, bench_summarise(times, (size_t)reps[c]), bench_summarise(ptimes, (size_t)reps[c]),
             "fixed-theta fit");

        if (n == 30 || n == 100) {
            enum { M = 500 };
            double *X = malloc(sizeof(double) * M * D), *U = malloc(sizeof(double) * M * D);
            double *V = malloc(sizeof(double) * M);
            for (int i = 0; i < M * D; ++i) X[i] = normal();
            gp_peer p;
            gp_peer_init(&p, n, D, S, T, th[0], th[1], cgp_gp_noise(gp) + cgp_gp_jitter(gp), M);
            /* sanity: the peer agrees with libcgp */
            double *U2 = malloc(sizeof(double) * M * D), *V2 = malloc(sizeof(double) * M), md = 0;
            cgp_gp_predict(gp, M, X, U, V, 1, &e);
            gp_peer_predict(&p, M, X, U2, V2);
            for (int i = 0; i < M * D; ++i) md = fmax(md, fabs(U[i] - U2[i]));
            for (int i = 0; i < M; ++i) md = fmax(md, fabs(V[i] - V2[i]));
            if (md > 1e-8) fprintf(stderr, "warning: BLAS peer differs from libcgp by %g\n", md);
            const int R1 = 20000, RB = 1000;
            for (int r = 0; r < R1; ++r) {
                const double *x = X + (size_t)(r % M) * D;
                double t0 = bench_now_us();
                cgp_gp_predict(gp, 1, x, U, V, 1, &e);
                times[r] = bench_now_us() - t0;
                t0 = bench_now_us();
                gp_peer_predict(&p, 1, x, U2, V2);
                ptimes[r] = bench_now_us() - t0;
            }
            snprintf(name, sizeof name, "predict 1 frame N=%d", n);
            line(name, bench_summarise(times, R1), bench_summarise(ptimes, R1), "BLAS peer");
            for (int th_ = 1; th_ <= 2; ++th_) {
                for (int r = 0; r < RB; ++r) {
                    double t0 = bench_now_us();
                    cgp_gp_predict(gp, M, X, U, V, th_, &e);
                    times[r] = bench_now_us() - t0;
                    t0 = bench_now_us();
                    gp_peer_predict(&p, M, X, U2, V2);
                    ptimes[r] = bench_now_us() - t0;
                }
                snprintf(name, sizeof name, "predict 500 N=%d %dthr", n, th_);
                line(name, bench_summarise(times, RB), bench_summarise(ptimes, RB), "BLAS peer (1 thr)");
            }
            free(X);
            free(U);
            free(V);
            free(U2);
            free(V2);
            gp_peer_free(&p);
        }
        cgp_gp_destroy(gp);
        free(S);
        free(T);
    }
    free(W);
    free(times);
    free(ptimes);
    return 0;
}
