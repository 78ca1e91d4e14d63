/* Shared by the benchmarks: monotonic clock, median / p99 of repeated runs, the PRNG of their synthetic data,
 * and the BLAS / LAPACK prototypes of their peers (libcgp/src/blas.h, the library's own copy). */
#ifndef CGP_BENCH_COMMON_H
#define CGP_BENCH_COMMON_H

#include <math.h>
#include <stdlib.h>
#include <time.h>

#include "../libcgp/src/blas.h"

static inline double bench_now_us(void) {
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec * 1e6 + (double)ts.tv_nsec * 1e-3;
}

static int bench_cmp_double_(const void *a, const void *b) {
    double x = *(const double *)a, y = *(const double *)b;
    return (x > y) - (x < y);
}

typedef struct bench_stats {
    double min, median, p99;
} bench_stats;

/* Sorts t[0..n) in place and returns min, median and 99th percentile. */
static inline bench_stats bench_summarise(double *t, size_t n) {
    bench_stats s = {0, 0, 0};
    if (n == 0) return s;
    qsort(t, n, sizeof *t, bench_cmp_double_);
    s.min = t[0];
    s.median = (n % 2) ? t[n / 2] : 0.5 * (t[n / 2 - 1] + t[n / 2]);
    size_t k = (size_t)(0.99 * (double)(n - 1) + 0.5);
    s.p99 = t[k];
    return s;
}

#include "../tests/c/splitmix.h" /* the PRNG of the tests' and benchmarks' data */
static inline double bench_uniform(unsigned long long *state) { return splitmix_uniform(state); }
static inline double bench_normal(unsigned long long *state) { return splitmix_normal(state); }

#endif
