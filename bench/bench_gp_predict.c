/* GP predict of a batch at the style model's shape (issue 16): N = 20 training frames, D = D' = 37, 500 frames,
 * timed in C alone (no Python call, no output allocation). Printed per case: median and p99 of the call, and in
 * the same run
 *   - a plain BLAS implementation of Eq. 2-3 (dgemm for the exponents and the mean, dtrsm for the variance) on
 *     the same fitted model, single-threaded: the peer, and the ratio to it;
 *   - the FLOP floor: the multiply-adds of the exponents (N D), the mean (N D') and the forward substitution
 *     (N^2 / 2) per frame at one core's dgemm rate measured here (1024^3), exp not counted;
 *   - the variance alone (mean_out NULL) and one frame, to split the batch's time.
 * Usage: bench_gp_predict [N [D [frames]]]. OpenBLAS runs single-threaded (the program re-executes itself with
 * OPENBLAS_NUM_THREADS=1 unless it is set). */
#define _POSIX_C_SOURCE 200809L
#include "cgp/cgp.h"
#include "bench_common.h"
#include "gp_blas_peer.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

static unsigned long long seed = 11; /* bench_common.h's PRNG */

static void line(const char *name, bench_stats a, bench_stats peer_, const char *peer_name) {
    printf("  %-30s median %8.2f us  p99 %8.2f us | %-16s median %8.2f us  p99 %8.2f us | ratio %5.2f\n", name,
           a.median, a.p99, peer_name, peer_.median, peer_.p99, a.median / peer_.median);
}

int main(int argc, char **argv) {
    if (!getenv("OPENBLAS_NUM_THREADS")) {
        setenv("OPENBLAS_NUM_THREADS", "1", 1);
        execv("/proc/self/exe", argv);
    }
    const int n = argc > 1 ? atoi(argv[1]) : 20, d = argc > 2 ? atoi(argv[2]) : 37;
    const int M = argc > 3 ? atoi(argv[3]) : 500;
    if (n < 2 || d < 1 || M < 1 || n > 4096 || d > 4096 || M > 100000) {
        fprintf(stderr, "usage: bench_gp_predict [N [D [frames]]]\n");
        return 1;
    }
    /* the training "before" features: unit normals; "after": a smooth edit of them */
    double *S = malloc(sizeof(double) * n * d), *T = malloc(sizeof(double) * n * d);
    double *X = malloc(sizeof(double) * M * d), *U = malloc(sizeof(double) * M * d), *V = malloc(sizeof(double) * M);
    double *U2 = malloc(sizeof(double) * M * d), *V2 = malloc(sizeof(double) * M);
    for (int i = 0; i < n * d; ++i) S[i] = bench_normal(&seed);
    for (int i = 0; i < n * d; ++i) T[i] = S[i] + 0.3 * tanh(S[i] + 0.5 * S[(i + 1) % (n * d)]);
    for (int i = 0; i < M * d; ++i) X[i] = bench_normal(&seed);
    cgp_gp *gp = NULL;
    cgp_error e;
    if (cgp_gp_create(NULL, &gp, &e) != CGP_OK || cgp_gp_fit(gp, (size_t)n, (size_t)d, S, (size_t)d, T, NULL, 1, &e)) {
        fprintf(stderr, "fit failed: %s\n", e.msg);
        return 1;
    }
    double th[2];
    cgp_gp_get_theta(gp, th, 2, &e);
    gp_peer p;
    gp_peer_init(&p, n, d, S, T, th[0], th[1], cgp_gp_noise(gp) + cgp_gp_jitter(gp), M);
    cgp_gp_predict(gp, (size_t)M, X, U, V, 1, &e);
    gp_peer_predict(&p, M, X, U2, V2);
    double du = 0, dv = 0, su = 0;
    for (int i = 0; i < M * d; ++i) du = fmax(du, fabs(U[i] - U2[i])), su = fmax(su, fabs(U2[i]));
    for (int i = 0; i < M; ++i) dv = fmax(dv, fabs(V[i] - V2[i]) / th[1]);
    if (du > 1e-9 * su || dv > 1e-9) fprintf(stderr, "warning: the BLAS peer differs: U %g, V %g\n", du, dv);

    /* one core's dgemm rate, for the floor */
    enum { G = 1024 };
    double *A = malloc(sizeof(double) * G * G), *C = malloc(sizeof(double) * G * G);
    for (int i = 0; i < G * G; ++i) A[i] = bench_normal(&seed);
    double best = 1e300;
    for (int r = 0; r < 5; ++r) {
        const int g = G;
        const double one = 1.0, zero = 0.0;
        double t0 = bench_now_us();
        dgemm_("N", "N", &g, &g, &g, &one, A, &g, A, &g, &zero, C, &g, 1, 1);
        best = fmin(best, bench_now_us() - t0);
    }
    const double rate = 2.0 * G * G * (double)G / (best * 1e-6);
    const double flops = 2.0 * M * n * (d + d + n / 2.0), floor_us = flops / rate * 1e6;

    char host[64] = "?";
    FILE *la = fopen("/proc/loadavg", "r");
    if (la) {
        if (!fgets(host, sizeof host, la)) host[0] = 0;
        host[strcspn(host, "\n")] = 0;
        fclose(la);
    }
    printf("bench_gp_predict (C): N = %d, D = D' = %d, %d frames; load average %s\n", n, d, M, host);
    printf("  floor: %.2f MFLOP at one core's dgemm %.1f GFLOP/s (1024^3) = %.2f us\n", flops / 1e6, rate / 1e9,
           floor_us);
    enum { R = 2001 };
    double *ta = malloc(sizeof(double) * R), *tb = malloc(sizeof(double) * R);
    /* the cases alternate with the peer rep by rep, so that both see the same load */
    const struct {
        const char *name;
        int frames, threads, mean;
    } cases[] = {{"predict batch, threads=1", M, 1, 1}, {"predict batch, default threads", M, 0, 1},
                 {"predict batch, variance only", M, 1, 0}, {"predict 1 frame", 1, 1, 1}};
    for (size_t c = 0; c < sizeof cases / sizeof *cases; ++c) {
        for (int r = 0; r < R; ++r) {
            double t0 = bench_now_us();
            cgp_gp_predict(gp, (size_t)cases[c].frames, X + (size_t)(r % M) * d * (cases[c].frames == 1),
                           cases[c].mean ? U : NULL, V, cases[c].threads, &e);
            ta[r] = bench_now_us() - t0;
            t0 = bench_now_us();
            gp_peer_predict(&p, cases[c].frames, X, U2, V2);
            tb[r] = bench_now_us() - t0;
        }
        bench_stats a = bench_summarise(ta, R), b = bench_summarise(tb, R);
        line(cases[c].name, a, b, "BLAS peer");
        if (cases[c].frames == M && cases[c].mean)
            printf("  %-30s %.2fx the floor\n", "", a.median / floor_us);
    }
    cgp_gp_destroy(gp);
    free(S), free(T), free(X), free(U), free(V), free(U2), free(V2), free(A), free(C), free(ta), free(tb);
    gp_peer_free(&p);
    return 0;
}
