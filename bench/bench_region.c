/* Region model: fit time (500 and 5000 frames of 90 markers, six regions, the paper's 4/8/3/3/6/3 and the
 * 95 % variance rule) and per-frame encode/decode latency. Peer in the same run: encode/decode as one dense
 * BLAS dgemv with the full (d x 3M / 3M x d) matrices. scikit-learn's PCA + FastICA is in bench_region.py. */
#define _POSIX_C_SOURCE 200809L
#include "cgp/cgp.h"
#include "bench_common.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#define M 90
#define R 6
static const int region_size[R] = {14, 16, 14, 14, 20, 12}; /* the default layout's regions */

/* CPU time of the whole process (all threads): less sensitive than wall time to other jobs on the machine. */
static double cpu_now_us(void) {
    struct timespec ts;
    clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &ts);
    return (double)ts.tv_sec * 1e6 + (double)ts.tv_nsec * 1e-3;
}

static unsigned long long rng_state = 42; /* bench_common.h's PRNG */
static double uniform(void) { return bench_uniform(&rng_state); }
static double normal(void) { return bench_normal(&rng_state); }

/* Face-like data: each region moves along 10 source directions (a mix of syllable-rate sinusoids and
 * Laplacian noise, decreasing scale) plus 0.01 noise, around a random rest face. */
static void make_data(double *x, size_t F, int64_t *regions) {
    int m0 = 0;
    for (int r = 0; r < R; ++r) {
        for (int i = 0; i < region_size[r]; ++i) regions[m0 + i] = r;
        m0 += region_size[r];
    }
    double base[M * 3], dir[R][10][M * 3];
    for (int i = 0; i < M * 3; ++i) base[i] = 30 * normal();
    for (int r = 0; r < R; ++r)
        for (int k = 0; k < 10; ++k)
            for (int i = 0; i < M * 3; ++i) dir[r][k][i] = regions[i / 3] == r ? normal() / (1 + k) : 0;
    for (size_t t = 0; t < F; ++t) {
        double src[10];
        for (int k = 0; k < 10; ++k) {
            double u = uniform() - 0.5;
            src[k] = (k % 2) ? sin(0.4 * (double)t * (k + 1) / 10.0) : (u < 0 ? 1 : -1) * log(1 - 2 * fabs(u));
        }
        for (int i = 0; i < M * 3; ++i) {
            int r = (int)regions[i / 3];
            double v = base[i] + 0.01 * normal();
            for (int k = 0; k < 10; ++k) v += src[k] * dir[r][k][i];
            x[t * M * 3 + i] = v;
        }
    }
}

static void bench_fit(const double *x, size_t F, const int64_t *regions, const int64_t *comps, const char *what,
                      int runs) {
    cgp_region_model_opts o = cgp_region_model_opts_default();
    o.components = comps;
    if (getenv("CGP_BENCH_THREADS")) o.threads = atoi(getenv("CGP_BENCH_THREADS"));
    double *t = malloc((size_t)runs * sizeof(double)), *cpu = malloc((size_t)runs * sizeof(double));
    size_t d = 0;
    for (int i = 0; i < runs; ++i) {
        cgp_region_model *m = NULL;
        double c0 = cpu_now_us(), t0 = bench_now_us();
        cgp_status st = cgp_region_model_fit(x, F, M, regions, R, &o, &m, NULL);
        t[i] = bench_now_us() - t0;
        cpu[i] = cpu_now_us() - c0;
        if (st != CGP_OK) {
            printf("fit failed: %s\n", cgp_status_string(st));
            exit(1);
        }
        cgp_region_model_shape(m, NULL, NULL, &d, NULL);
        if (i == 0 && getenv("CGP_BENCH_VERBOSE"))
            for (int r = 0; r < R; ++r) {
                cgp_region_info info;
                cgp_region_model_region(m, (size_t)r, &info, NULL);
                printf("  region %d: k=%zu ica iterations %d converged %d\n", r, info.n_components,
                       info.ica_iterations, info.ica_converged);
            }
        cgp_region_model_destroy(m);
    }
    bench_stats s = bench_summarise(t, (size_t)runs), c = bench_summarise(cpu, (size_t)runs);
    printf("fit %-11s F=%-5zu d=%-3zu median %7.2f ms  p99 %7.2f ms  (process CPU median %7.2f ms; peer: "
           "scikit-learn, bench_region.py)\n", what, F, d, s.median / 1e3, s.p99 / 1e3, c.median / 1e3);
    free(t);
    free(cpu);
}

#define REPS 2000
#define INNER 20

int main(void) {
    size_t Fmax = 5000;
    double *x = malloc(Fmax * M * 3 * sizeof(double));
    int64_t regions[M];
    make_data(x, Fmax, regions);
    int64_t paper[R] = {4, 8, 3, 3, 6, 3};
    bench_fit(x, 500, regions, paper, "4/8/3/3/6/3", 21);
    bench_fit(x, 5000, regions, paper, "4/8/3/3/6/3", 9);
    bench_fit(x, 500, regions, NULL, "var 0.95", 21);
    bench_fit(x, 5000, regions, NULL, "var 0.95", 9);

    /* per-frame latency on the paper-count model */
    cgp_region_model_opts o = cgp_region_model_opts_default();
    o.components = paper;
    cgp_region_model *m = NULL;
    cgp_region_model_fit(x, 5000, M, regions, R, &o, &m, NULL);
    size_t d;
    cgp_region_model_shape(m, NULL, NULL, &d, NULL);
    double *J = malloc(M * 3 * d * sizeof(double)), *U = malloc(M * 3 * d * sizeof(double));
    double off[M * 3], y[64], xr[M * 3], dx[M * 3], e0[64], e1[64];
    cgp_region_model_decode_jacobian(m, J, off, NULL);
    /* the dense encode matrix, column by column (encode is affine) */
    cgp_region_model_encode(m, off, 1, M, e0, 1, NULL);
    for (int i = 0; i < M * 3; ++i) {
        memcpy(dx, off, sizeof dx);
        dx[i] += 1.0;
        cgp_region_model_encode(m, dx, 1, M, e1, 1, NULL);
        for (size_t j = 0; j < d; ++j) U[j * M * 3 + i] = e1[j] - e0[j];
    }
    double *t = malloc(REPS * sizeof(double)), *tp = malloc(REPS * sizeof(double));
    volatile double sink = 0;
    for (int rep = 0; rep < REPS; ++rep) {
        const double *xf = x + (size_t)(rep % 5000) * M * 3;
        double t0 = bench_now_us();
        for (int k = 0; k < INNER; ++k) cgp_region_model_encode(m, xf, 1, M, y, 1, NULL);
        t[rep] = (bench_now_us() - t0) / INNER;
        sink += y[0];
        /* peer: y = U (x - offset) as one dgemv (row-major U is column-major U^T) */
        int n3 = M * 3, dd = (int)d, one = 1;
        double a1 = 1.0, b0 = 0.0;
        t0 = bench_now_us();
        for (int k = 0; k < INNER; ++k) {
            for (int i = 0; i < M * 3; ++i) dx[i] = xf[i] - off[i];
            dgemv_("T", &n3, &dd, &a1, U, &n3, dx, &one, &b0, y, &one, 1);
        }
        tp[rep] = (bench_now_us() - t0) / INNER;
        sink += y[0];
    }
    bench_stats s = bench_summarise(t, REPS), p = bench_summarise(tp, REPS);
    printf("encode 1 frame d=%zu   median %6.3f us  p99 %6.3f us  peer dense dgemv median %6.3f us  ratio %.2f\n",
           d, s.median, s.p99, p.median, s.median / p.median);
    for (int rep = 0; rep < REPS; ++rep) {
        for (size_t j = 0; j < d; ++j) y[j] = 0.01 * (double)((rep + (int)j) % 17);
        double t0 = bench_now_us();
        for (int k = 0; k < INNER; ++k) cgp_region_model_decode(m, y, 1, d, xr, 1, NULL);
        t[rep] = (bench_now_us() - t0) / INNER;
        sink += xr[0];
        int n3 = M * 3, dd = (int)d, one = 1;
        double a1 = 1.0, b1 = 1.0;
        t0 = bench_now_us();
        for (int k = 0; k < INNER; ++k) {
            memcpy(xr, off, sizeof xr);
            dgemv_("T", &dd, &n3, &a1, J, &dd, y, &one, &b1, xr, &one, 1);
        }
        tp[rep] = (bench_now_us() - t0) / INNER;
        sink += xr[0];
    }
    s = bench_summarise(t, REPS);
    p = bench_summarise(tp, REPS);
    printf("decode 1 frame d=%zu   median %6.3f us  p99 %6.3f us  peer dense dgemv median %6.3f us  ratio %.2f\n",
           d, s.median, s.p99, p.median, s.median / p.median);
    (void)sink;
    free(t), free(tp), free(J), free(U), free(x);
    cgp_region_model_destroy(m);
    return 0;
}
