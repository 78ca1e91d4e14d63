/* Tests of the guard's novelty distance (novelty.c): its early-exit search gives the plain frame-by-frame
 * minimum bit for bit, for any frame and feature count; a kept frame is at 0, NaN is near no frame. */
#include "cgp/cgp.h"
#include "../../libcgp/src/internal.h" /* cgp_style_novelty, cgp_style_novelty_distance */
#include "test_macros.h"

#include <stdlib.h>

/* The reference: min over frames of the scaled squared distance, each frame's features summed in order. */
static double reference_distance(const double *rows, size_t n, size_t d, const double *inv, const double *x) {
    double best = INFINITY;
    for (size_t f = 0; f < n; ++f) {
        double acc = 0.0;
        for (size_t j = 0; j < d; ++j) {
            double t = (x[j] - rows[f * d + j]) * inv[j];
            acc += t * t;
        }
        if (acc < best) best = acc;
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
            cgp_style_novelty nv = {n, d, rows, sc, inv, fb, 1.0};
            int same = 1;
            for (int trial = 0; trial < 20; ++trial) {
                for (size_t j = 0; j < d; ++j) x[j] = (1.0 + 0.2 * trial) * test_normal(&seed) * sc[j];
                same &= cgp_style_novelty_distance(&nv, x) == reference_distance(rows, n, d, inv, x);
            }
            CHECK(same);
            /* a kept frame itself is at distance 0 exactly; far values scale the distance, NaN gives no frame */
            const size_t f = n / 2;
            for (size_t j = 0; j < d; ++j) x[j] = rows[f * d + j];
            CHECK(cgp_style_novelty_distance(&nv, x) == 0.0);
            for (size_t j = 0; j < d; ++j) x[j] = 1e150 * sc[j];
            CHECK(cgp_style_novelty_distance(&nv, x) == reference_distance(rows, n, d, inv, x));
            x[d - 1] = NAN;
            CHECK(isinf(cgp_style_novelty_distance(&nv, x)));
            free(rows);
        }
}

int main(void) {
    RUN(distance_is_the_frame_by_frame_minimum);
    return test_summary();
}
