/* Input validation shared by every entry point: finiteness, guards, index ranges, size overflow. */
#include "internal.h"

#include <stdint.h>

cgp_status cgp_check_finite(const double *x, size_t n, const char *name, cgp_error *err) {
    for (size_t i = 0; i < n; ++i)
        if (!isfinite(x[i]))
            return cgp_fail(err, CGP_ERR_NONFINITE, "%s[%zu] is %s", name, i, isnan(x[i]) ? "NaN" : "Inf");
    return CGP_OK;
}

cgp_status cgp_check_finite_f(const float *x, size_t n, const char *name, cgp_error *err) {
    for (size_t i = 0; i < n; ++i)
        if (!isfinite(x[i]))
            return cgp_fail(err, CGP_ERR_NONFINITE, "%s[%zu] is %s", name, i, isnan(x[i]) ? "NaN" : "Inf");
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
