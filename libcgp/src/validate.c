/* Input validation shared by every entry point: finiteness, guards, index ranges, size overflow. */
#include "internal.h"

#include <stdint.h>
#include <stdio.h>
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

/* cgp_check_finite(_f) of rows x items x per values; on a bad one, its frame and item appended to the message:
 * " (frame 6, shape 40)", " (frame 4, marker 41, y)"; rows numbered from `first`, none named for one row (its
 * caller's frame is the one). */
static cgp_status finite_rows(const void *x, int f32, size_t rows, size_t items, size_t per, int64_t first,
                              const char *name, const char *item_what, cgp_error *err) {
    const size_t n = rows * items * per; /* the caller has checked the product (cgp_check_mul) */
    cgp_status st = f32 ? cgp_check_finite_f(x, n, name, err) : cgp_check_finite(x, n, name, err);
    if (st == CGP_OK || !err) return st;
    size_t i = 0;
    while (i < n && (f32 ? isfinite(((const float *)x)[i]) : isfinite(((const double *)x)[i]))) ++i;
    char frame[32] = "";
    if (rows > 1) snprintf(frame, sizeof frame, "frame %lld, ", (long long)(first + (int64_t)(i / (items * per))));
    const size_t used = strlen(err->msg);
    snprintf(err->msg + used, sizeof err->msg - used, " (%s%s %zu%s%.1s)", frame, item_what, (i / per) % items,
             per == 3 ? ", " : "", per == 3 ? "xyz" + i % 3 : "");
    return st;
}

cgp_status cgp_check_finite_rows(const double *x, size_t rows, size_t items, size_t per, int64_t first,
                                 const char *name, const char *item_what, cgp_error *err) {
    return finite_rows(x, 0, rows, items, per, first, name, item_what, err);
}

cgp_status cgp_check_finite_rows_f(const float *x, size_t rows, size_t items, size_t per, int64_t first,
                                   const char *name, const char *item_what, cgp_error *err) {
    return finite_rows(x, 1, rows, items, per, first, name, item_what, err);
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
    /* as bytes of 8-byte values too: a count that fits size_t but whose array does not (2^59 frames x 24) */
    if (size != 0 && count > SIZE_MAX / sizeof(double) / size)
        return cgp_fail(err, CGP_ERR_INVALID_ARG, "%s: size %zu x %zu overflows", what, count, size);
    *out = count * size;
    return CGP_OK;
}

/* The bounding box lo/hi (3 each) of M points and its diagonal. */
static double bounding_box(const double *p, size_t M, double *lo, double *hi) {
    for (int c = 0; c < 3; ++c) lo[c] = hi[c] = M ? p[c] : 0.0;
    for (size_t i = 1; i < M; ++i)
        for (int c = 0; c < 3; ++c) {
            lo[c] = fmin(lo[c], p[3 * i + c]);
            hi[c] = fmax(hi[c], p[3 * i + c]);
        }
    return sqrt((hi[0] - lo[0]) * (hi[0] - lo[0]) + (hi[1] - lo[1]) * (hi[1] - lo[1]) +
                (hi[2] - lo[2]) * (hi[2] - lo[2]));
}

cgp_status cgp_check_edit_reach(const double *face, size_t M, const double *edits, size_t n_edits,
                                const int64_t *frames, const char *what, cgp_status bad, cgp_error *err) {
    double lo[3], hi[3];
    const double size = bounding_box(face, M, lo, hi), reach = CGP_EDIT_REACH * size;
    if (!(size > 0)) return CGP_OK;
    for (size_t k = 0; k < n_edits; ++k)
        for (size_t i = 0; i < M; ++i) {
            const double *x = edits + 3 * (k * M + i);
            double d2 = 0;
            for (int c = 0; c < 3; ++c) { /* distance to the box: 0 inside it along c */
                const double out = fmax(fmax(lo[c] - x[c], x[c] - hi[c]), 0.0);
                d2 += out * out;
            }
            if (d2 > reach * reach)
                return cgp_fail(err, bad,
                                "%sframe %lld, marker %zu is %.3g from the face, more than %g times its size "
                                "(%.3g, the diagonal of its markers' bounding box): an edit that far is a "
                                "mistake (a drag in the wrong units?)",
                                what, (long long)(frames ? frames[k] : (int64_t)k), i, sqrt(d2), CGP_EDIT_REACH,
                                size);
        }
    return CGP_OK;
}

#if !CGP_RUNTIME /* authoring library only (an engine's key frames are checked by cgp_editor_set_key_frames) */
cgp_status cgp_check_edits(size_t n_markers, const double *face, size_t n_edits, const int64_t *frames,
                           const double *edited, cgp_error *err) {
    CGP_CHECK_NOT_NULL(err, face, "face");
    if (n_edits == 0) {
        cgp_ok(err);
        return CGP_OK;
    }
    CGP_CHECK_NOT_NULL(err, edited, "edited");
    size_t per = 0, count = 0;
    CGP_TRY(cgp_check_mul(n_markers, 3, &per, "face", err));
    CGP_TRY(cgp_check_mul(n_edits, per, &count, "edited", err));
    CGP_TRY(cgp_check_finite(face, per, "face", err));
    CGP_TRY(cgp_check_finite(edited, count, "edited", err));
    CGP_TRY(cgp_check_edit_reach(face, n_markers, edited, n_edits, frames, "", CGP_ERR_INVALID_ARG, err));
    cgp_ok(err);
    return CGP_OK;
}
#endif
