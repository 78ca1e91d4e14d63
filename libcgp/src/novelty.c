/* The novelty measure of a style's guard (section 4.2's transfer): how far a frame's features are from the
 * source performance the style was learnt on, in per-feature scales, against the source's own spread. Built
 * with the style (style_file.c), read by the editor's guard (editor.c). */
#include "gp.h"

#include <math.h>
#include <string.h>

/* Row f's sum_j ((x_j - row_j) inv_j)^2 when it is below *best (then *best and *arg become it and f). The
 * terms are added in order j = 0, 1, ... and the sum is compared with *best every 4 terms: a row stops once it
 * is beaten (the partial sums only grow, so the minimum found is the exact one), and checking in steps of 4
 * makes the usual outcome, beaten within the first few terms, a branch the CPU predicts. */
__attribute__((noinline)) static void try_row(const double *x, const double *row, size_t d, const double *inv, size_t f,
                           double *best, size_t *arg) {
    double acc = 0.0;
    size_t j = 0;
    for (; j + 4 <= d; j += 4) {
        double t0 = (x[j] - row[j]) * inv[j], t1 = (x[j + 1] - row[j + 1]) * inv[j + 1];
        double t2 = (x[j + 2] - row[j + 2]) * inv[j + 2], t3 = (x[j + 3] - row[j + 3]) * inv[j + 3];
        acc += t0 * t0;
        acc += t1 * t1;
        acc += t2 * t2;
        acc += t3 * t3;
        if (!(acc < *best)) return;
    }
    for (; j < d; ++j) {
        double t = (x[j] - row[j]) * inv[j];
        acc += t * t;
    }
    if (acc < *best) *best = acc, *arg = f;
}

/* Lanes [0, LANES) of block q's sums, features [j0, j1) added to acc in order. */
static inline void add_block_terms(const double *x, const double *q, const double *inv, size_t j0, size_t j1,
                                   double *acc) {
    for (size_t j = j0; j < j1; ++j) {
        const double xj = x[j], ij = inv[j];
        const double *qj = q + j * CGP_NOVELTY_LANES;
#pragma omp simd
        for (int l = 0; l < CGP_NOVELTY_LANES; ++l) {
            double t = (xj - qj[l]) * ij;
            acc[l] += t * t;
        }
    }
}

/* The smallest sum over the source frames outside [skip_lo, skip_hi) (the build's frames near the one it
 * measures; an engine's search skips none), and its frame in *hint (unchanged when every frame is skipped:
 * INFINITY). The hint frame and the one after it first (a take's next frame is often near the next source
 * frame: the style applied to its own take), then every frame, four side by side (nv->blocks), a block left as
 * soon as all four are beaten: after its first 4 features, then every 8 (a check after every feature took
 * twice as long: it stops the lanes' loop from running ahead). Each frame's sum adds its terms in the order
 * j = 0, 1, ... whichever way it is reached, so the minimum is the same bits as a plain scan's, whatever the
 * hint. A skipped frame only ever keeps a block from being left early: it is never taken. */
static double nearest_sq(const cgp_style_novelty *nv, const double *x, size_t skip_lo, size_t skip_hi,
                         size_t *hint) {
    const size_t n = nv->n, d = nv->d, L = CGP_NOVELTY_LANES;
    const double *inv = nv->inv_scale;
    double best = INFINITY;
    size_t arg = *hint;
    const size_t first = *hint < n ? *hint : 0, second = first + 1 < n ? first + 1 : 0;
    if (!(first >= skip_lo && first < skip_hi)) try_row(x, nv->features + first * d, d, inv, first, &best, &arg);
    if (second != first && !(second >= skip_lo && second < skip_hi))
        try_row(x, nv->features + second * d, d, inv, second, &best, &arg);
    for (size_t b = 0; b * L < n; ++b) {
        const double *q = nv->blocks + b * d * L;
        double acc[CGP_NOVELTY_LANES] = {0};
        size_t j = 0;
        int beaten = 0;
        for (size_t step = 4; j + step <= d && !beaten; j += step, step = 8) {
            add_block_terms(x, q, inv, j, j + step, acc);
            beaten = 1;
            for (size_t l = 0; l < L; ++l) beaten &= !(acc[l] < best);
        }
        if (beaten) continue;
        add_block_terms(x, q, inv, j, d, acc);
        for (size_t l = 0, f = b * L; l < L && f < n; ++l, ++f)
            if (acc[l] < best && !(f >= skip_lo && f < skip_hi)) best = acc[l], arg = f;
    }
    *hint = arg;
    return best;
}

double cgp_style_novelty_distance(const cgp_style_novelty *nv, const double *x, size_t *hint) {
    return sqrt(nearest_sq(nv, x, 0, 0, hint) / (double)nv->d);
}

/* cold (here and the build): once per style, so built for size (the engine runtime's budget) */
CGP_COLD
cgp_status cgp_novelty_make_blocks(const cgp_allocator *a, cgp_style_novelty *nv, cgp_error *err) {
    const size_t n = nv->n, d = nv->d, L = CGP_NOVELTY_LANES, nb = (n + L - 1) / L;
    double *B = cgp_alloc_array(a, nb * L * d, sizeof(double));
    if (!B) return cgp_fail(err, CGP_ERR_OUT_OF_MEMORY, "the style's novelty guard: out of memory");
    for (size_t f = 0; f < nb * L; ++f) {
        const double *row = nv->features + (f < n ? f : n - 1) * d; /* padding: the last frame again */
        for (size_t j = 0; j < d; ++j) B[((f / L) * d + j) * L + f % L] = row[j];
    }
    nv->blocks = B;
    return CGP_OK;
}

/* The novelty data from a source performance (n_src x d features at fps; section 4.2's transfer) and the GP:
 * up to CGP_STYLE_MAX_SOURCE rows kept (every stride-th), per-feature scales s_j = max(std_j, 0.01 RMS std),
 * the radius R = the largest distance from a kept frame to its nearest kept frame at least one second away
 * (how far apart the source's own content gets), and the fallback the guard shrinks toward: the mean
 * training edit when the edits are nearly constant (|mean|^2 >= 0.9 mean |e_i|^2), else none. */
CGP_COLD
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
        if (!isfinite(sc[j])) { /* a spread (or the scales' mean square) beyond the double range: 1 / s_j = 0 */
            cgp_free(a, F), cgp_free(a, sc), cgp_free(a, fb), cgp_free(a, inv);
            return cgp_fail(err, CGP_ERR_INVALID_ARG, "opts.source_features: feature %zu's spread overflows "
                            "(values beyond ~1e150)", j);
        }
    }
    cgp_style_novelty nv = {n, d, F, sc, inv, fb, 0.0, NULL};
    cgp_status st = cgp_novelty_make_blocks(a, &nv, err);
    double msq = 0.0;
    if (st == CGP_OK) st = cgp_gp_edit_moments(gp, fb, d, &msq, err);
    if (st != CGP_OK) {
        cgp_free(a, F), cgp_free(a, sc), cgp_free(a, fb), cgp_free(a, inv), cgp_free(a, (void *)nv.blocks);
        return st;
    }
    double mn = 0.0;
    for (size_t j = 0; j < d; ++j) mn += fb[j] * fb[j];
    if (!(mn >= 0.9 * msq)) memset(fb, 0, d * sizeof(double));
    /* frames at least one second apart, in kept rows (the guard's own search, the frames near f skipped); a
     * source shorter than a second compares its frames farthest apart (not its neighbours: R fell to the
     * frame-to-frame step as the rate rose past the take's length, the guard shrinking familiar content) */
    size_t gap = (size_t)ceil(fps / (double)stride);
    if (gap >= n) gap = n > 1 ? n - 1 : 1;
    double R2 = 0.0; /* in squared sums: R = sqrt(R2 / d) */
    size_t hint = 0; /* the previous frame's nearest first: near this frame's too */
    for (size_t f = 0; f < n; ++f) {
        double best = nearest_sq(&nv, F + f * d, f + 1 > gap ? f + 1 - gap : 0, f + gap, &hint);
        if (isfinite(best) && best > R2) R2 = best;
    }
    nv.radius = sqrt(R2 / (double)d);
    if (!(nv.radius > 1e-6)) nv.radius = 1e-6;
    *out = nv;
    return CGP_OK;
}
