/* Tests of the guard's novelty distance (novelty.c): its early-exit search gives the plain frame-by-frame
 * minimum bit for bit, for any frame and feature count and whichever frame it is told to try first (the hint),
 * and hands back the nearest frame as the next hint; a kept frame is at 0, NaN is near no frame. */
#include "cgp/cgp.h"
#include "../../libcgp/src/internal.h" /* cgp_style_novelty, cgp_style_novelty_distance */
#include "test_macros.h"

#include <stdlib.h>

/* The reference: min over frames of the scaled squared distance, each frame's features summed in order. */
static double reference_distance(const double *rows, size_t n, size_t d, const double *inv, const double *x,
                                 size_t *nearest) {
    double best = INFINITY;
    for (size_t f = 0; f < n; ++f) {
        double acc = 0.0;
        for (size_t j = 0; j < d; ++j) {
            double t = (x[j] - rows[f * d + j]) * inv[j];
            acc += t * t;
        }
        if (acc < best) best = acc, *nearest = f;
    }
    return sqrt(best / (double)d);
}

TEST(distance_is_the_frame_by_frame_minimum) {
    static const size_t ns[] = {1, 2, 63, 64, 65, 129, 500, CGP_STYLE_MAX_SOURCE}, ds[] = {1, 5, 37};
    unsigned long long seed = 7;
    for (size_t a = 0; a < sizeof ns / sizeof *ns; ++a)
        for (size_t b = 0; b < sizeof ds / sizeof *ds; ++b) {
            const size_t n = ns[a], d = ds[b];
            double *rows = malloc(n * d * sizeof(double));
            double inv[64], sc[64], fb[64] = {0}, x[64];
            for (size_t j = 0; j < d; ++j) {
                sc[j] = 0.1 + test_uniform(&seed);
                inv[j] = 1.0 / sc[j];
            }
            for (size_t f = 0; f < n; ++f)
                for (size_t j = 0; j < d; ++j) rows[f * d + j] = test_normal(&seed) * sc[j];
            cgp_style_novelty nv = {n, d, rows, sc, inv, fb, 1.0, NULL};
            const cgp_allocator a = cgp_allocator_or_default(NULL);
            cgp_error e;
            CHECK(cgp_novelty_make_blocks(&a, &nv, &e) == CGP_OK);
            int same = 1, found = 1;
            size_t walk = 0; /* the hint handed on from trial to trial, as the editor's frames do */
            for (int trial = 0; trial < 20; ++trial) {
                for (size_t j = 0; j < d; ++j) x[j] = (1.0 + 0.2 * trial) * test_normal(&seed) * sc[j];
                size_t nearest = n;
                const double ref = reference_distance(rows, n, d, inv, x, &nearest);
                /* hints: none useful (0), a random frame, out of range, the nearest itself, the last answer */
                size_t hints[5] = {0, (size_t)(test_uniform(&seed) * (double)n) % n, n + 3, nearest, walk};
                for (int h = 0; h < 5; ++h) {
                    same &= cgp_style_novelty_distance(&nv, x, &hints[h]) == ref;
                    size_t one = 0;
                    found &= hints[h] < n && reference_distance(rows + hints[h] * d, 1, d, inv, x, &one) == ref;
                }
                same &= cgp_style_novelty_distance(&nv, x, &walk) == ref;
            }
            CHECK(same);
            CHECK(found); /* the hint handed back is a nearest frame (ties: any of them) */
            /* a kept frame itself is at distance 0 exactly; far values scale the distance, NaN gives no frame */
            const size_t f = n / 2;
            for (size_t j = 0; j < d; ++j) x[j] = rows[f * d + j];
            size_t hint = 0;
            CHECK(cgp_style_novelty_distance(&nv, x, &hint) == 0.0);
            for (size_t j = 0; j < d; ++j) x[j] = 1e150 * sc[j];
            CHECK(cgp_style_novelty_distance(&nv, x, &hint) == reference_distance(rows, n, d, inv, x, &(size_t){0}));
            x[d - 1] = NAN;
            hint = f;
            CHECK(isinf(cgp_style_novelty_distance(&nv, x, &hint))); /* the hint frame too: NaN is near none */
            cgp_free(&a, (double *)nv.blocks);
            free(rows);
        }
}

int main(void) {
    RUN(distance_is_the_frame_by_frame_minimum);
    return test_summary();
}
