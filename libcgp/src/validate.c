/* Input validation shared by every entry point: finiteness, guards, index ranges, size overflow. */
#include "internal.h"

#include <stdint.h>
#include <string.h>

/* A value is non-finite when its exponent bits are all set, i.e. when adding one to its exponent field carries
 * into the sign bit. The scan ORs those sums in blocks with no early exit inside, integer operations only, so
 * that it vectorises (a test and branch per element took 10% of a 500-frame GP predict, 18,500 values), and
 * only a block found bad is searched again for the first bad index. */
#define FINITE_BLOCK 512
/* x86-64 GCC: an AVX2 clone as well, chosen at load time (twice the values per instruction) */
#if defined(__GNUC__) && !defined(__clang__) && defined(__x86_64__) && !defined(__SANITIZE_ADDRESS__) && !CGP_RUNTIME
#define FINITE_CLONES __attribute__((target_clones("avx2", "default")))
#else
#define FINITE_CLONES
#endif

FINITE_CLONES cgp_status cgp_check_finite(const double *x, size_t n, const char *name, cgp_error *err) {
    const uint64_t exp_bits = 0x7ff0000000000000u;
    for (size_t b0 = 0; b0 < n; b0 += FINITE_BLOCK) {
        const size_t b1 = n - b0 < FINITE_BLOCK ? n : b0 + FINITE_BLOCK;
        uint64_t carry = 0;
#pragma omp simd reduction(| : carry)
        for (size_t i = b0; i < b1; ++i) {
            uint64_t bits;
            memcpy(&bits, x + i, sizeof bits);
            carry |= (bits & exp_bits) + ((uint64_t)1 << 52);
        }
        if (carry >> 63)
            for (size_t i = b0; i < b1; ++i)
                if (!isfinite(x[i]))
                    return cgp_fail(err, CGP_ERR_NONFINITE, "%s[%zu] is %s", name, i, isnan(x[i]) ? "NaN" : "Inf");
    }
    return CGP_OK;
}

FINITE_CLONES cgp_status cgp_check_finite_f(const float *x, size_t n, const char *name, cgp_error *err) {
    const uint32_t exp_bits = 0x7f800000u;
    for (size_t b0 = 0; b0 < n; b0 += FINITE_BLOCK) {
        const size_t b1 = n - b0 < FINITE_BLOCK ? n : b0 + FINITE_BLOCK;
        uint32_t carry = 0;
#pragma omp simd reduction(| : carry)
        for (size_t i = b0; i < b1; ++i) {
            uint32_t bits;
            memcpy(&bits, x + i, sizeof bits);
            carry |= (bits & exp_bits) + ((uint32_t)1 << 23);
        }
        if (carry >> 31)
            for (size_t i = b0; i < b1; ++i)
                if (!isfinite(x[i]))
                    return cgp_fail(err, CGP_ERR_NONFINITE, "%s[%zu] is %s", name, i, isnan(x[i]) ? "NaN" : "Inf");
    }
    return CGP_OK;
}

cgp_status cgp_check_guard(uint32_t guard, const char *name, cgp_error *err) {
    if (guard != CGP_OPTS_GUARD)
        return cgp_fail(err, CGP_ERR_UNINITIALIZED_OPTS,
                        "%s was not initialised by its *_opts_default() function", name);
    return CGP_OK;
}

cgp_status cgp_check_indices(const int64_t *idx, size_t n, int64_t bound, const char *name, cgp_error *err) {
    for (size_t i = 0; i < n; ++i)
        if (idx[i] < 0 || idx[i] >= bound)
            return cgp_fail(err, CGP_ERR_INVALID_ARG, "%s[%zu] = %lld is outside [0, %lld)", name, i,
                            (long long)idx[i], (long long)bound);
    return CGP_OK;
}

cgp_status cgp_check_mul(size_t count, size_t size, size_t *out, const char *what, cgp_error *err) {
    if (size != 0 && count > SIZE_MAX / size)
        return cgp_fail(err, CGP_ERR_INVALID_ARG, "%s: size %zu x %zu overflows", what, count, size);
    *out = count * size;
    return CGP_OK;
}
