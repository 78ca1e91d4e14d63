/* Deterministic pseudo-random numbers for the tests' and the benchmarks' data: splitmix64 over a state the
 * caller keeps (each test or benchmark its own seed, so its data stay as measured); uniform in [0, 1) with 53
 * bits, normal by Box-Muller. One copy: tests/c/test_macros.h and bench/bench_common.h both include it. */
#ifndef CGP_SPLITMIX_H
#define CGP_SPLITMIX_H

#include <math.h>

static inline double splitmix_uniform(unsigned long long *state) {
    unsigned long long z = (*state += 0x9E3779B97F4A7C15ull);
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
    z ^= z >> 31;
    return (double)(z >> 11) * (1.0 / 9007199254740992.0);
}

static inline double splitmix_normal(unsigned long long *state) {
    double u1 = splitmix_uniform(state), u2 = splitmix_uniform(state);
    if (u1 < 1e-300) u1 = 1e-300;
    return sqrt(-2.0 * log(u1)) * cos(6.283185307179586 * u2);
}

#endif
