/* The novelty measure of a style's guard (section 4.2's transfer): how far a frame's features are from the
 * source performance the style was learnt on, in per-feature scales, against the source's own spread. Built
 * with the style (style_file.c), read by the editor's guard (editor.c). */
#include "gp.h"

#include <math.h>
#include <string.h>

/* The smallest sum_j ((x_j - row_j) inv_j)^2 over rows [0, n) except [skip_lo, skip_hi); a row stops early
 * once it is beaten. INFINITY when every row is skipped. */
static inline double nearest_sq(const double *x, const double *rows, size_t n, size_t d, const double *inv,
                                size_t skip_lo, size_t skip_hi) {
    double best = INFINITY;
    for (size_t f = 0; f < n; ++f) {
        if (f >= skip_lo && f < skip_hi) continue;
        const double *row = rows + f * d;
        double acc = 0.0;
        size_t j = 0;
        for (; j < d && acc < best; ++j) {
            double t = (x[j] - row[j]) * inv[j];
            acc += t * t;
        }
        if (j == d && acc < best) best = acc;
    }
    return best;
}

double cgp_style_novelty_distance(const cgp_style_novelty *nv, const double *x) {
    return sqrt(nearest_sq(x, nv->features, nv->n, nv->d, nv->inv_scale, 0, 0) / (double)nv->d);
}

/* The novelty data from a source performance (n_src x d features at fps; section 4.2's transfer) and the GP:
 * up to CGP_STYLE_MAX_SOURCE rows kept (every stride-th), per-feature scales s_j = max(std_j, 0.01 RMS std),
 * the radius R = the largest distance from a kept frame to its nearest kept frame at least one second away
 * (how far apart the source's own content gets), and the fallback the guard shrinks toward: the mean
 * training edit when the edits are nearly constant (|mean|^2 >= 0.9 mean |e_i|^2), else none. */
cgp_status cgp_novelty_build(const cgp_allocator *a, const double *src, size_t n_src, size_t d, double fps,
                             const cgp_gp *gp, cgp_style_novelty *out, cgp_error *err) {
    size_t stride = (n_src + CGP_STYLE_MAX_SOURCE - 1) / CGP_STYLE_MAX_SOURCE, n = (n_src + stride - 1) / stride;
    double *F = cgp_alloc_array(a, n * d, sizeof(double));
    double *sc = cgp_alloc_array(a, d, sizeof(double)), *fb = cgp_alloc_array(a, d, sizeof(double));
    double *inv = cgp_alloc_array(a, d, sizeof(double));
    if (!F || !sc || !fb || !inv) {
        cgp_free(a, F), cgp_free(a, sc), cgp_free(a, fb), cgp_free(a, inv);
        return cgp_fail(err, CGP_ERR_OUT_OF_MEMORY, "cgp_style_create: out of memory for the source features");
    }
    for (size_t f = 0; f < n; ++f) memcpy(F + f * d, src + f * stride * d, d * sizeof(double));
    double ms = 0.0;
    for (size_t j = 0; j < d; ++j) {
        double m = 0.0, v = 0.0;
        for (size_t f = 0; f < n; ++f) m += F[f * d + j];
        m /= (double)n;
        for (size_t f = 0; f < n; ++f) v += (F[f * d + j] - m) * (F[f * d + j] - m);
        sc[j] = sqrt(v / (double)n);
        ms += sc[j] * sc[j];
    }
    double floor_s = 0.01 * sqrt(ms / (double)d);
    if (!(floor_s > 0)) floor_s = 1e-12; /* a still source: every change is new */
    for (size_t j = 0; j < d; ++j) {
        if (sc[j] < floor_s) sc[j] = floor_s;
        inv[j] = 1.0 / sc[j];
    }
    /* frames at least one second apart, in kept rows; a short source compares every other frame */
    size_t gap = (size_t)ceil(fps / (double)stride);
    if (gap >= n) gap = 1;
    double R2 = 0.0; /* in squared sums: R = sqrt(R2 / d) */
    for (size_t f = 0; f < n; ++f) {
        double best = nearest_sq(F + f * d, F, n, d, inv, f + 1 > gap ? f + 1 - gap : 0, f + gap);
        if (isfinite(best) && best > R2) R2 = best;
    }
    double R = sqrt(R2 / (double)d);
    if (!(R > 1e-6)) R = 1e-6;
    double msq = 0.0;
    cgp_status st = cgp_gp_edit_moments(gp, fb, d, &msq, err);
    if (st == CGP_OK) {
        double mn = 0.0;
        for (size_t j = 0; j < d; ++j) mn += fb[j] * fb[j];
        if (!(mn >= 0.9 * msq)) memset(fb, 0, d * sizeof(double));
    }
    if (st != CGP_OK) {
        cgp_free(a, F), cgp_free(a, sc), cgp_free(a, fb), cgp_free(a, inv);
        return st;
    }
    *out = (cgp_style_novelty){n, d, F, sc, inv, fb, R};
    return CGP_OK;
}
