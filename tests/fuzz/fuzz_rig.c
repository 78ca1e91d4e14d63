/* libFuzzer target: the inverse rig (cgp_rig_create, cgp_rig_solve_frame, cgp_rig_solve_sequence) on
 * (and cgp_rig_solve_sequence_toward, priors from the input too) on
 * arbitrary sizes, bounds and values (raw doubles: NaN, Inf, huge, tiny) must never crash, hang or return
 * weights outside their bounds; a call either fails with a status or gives finite weights in bounds. */
#include "cgp/cgp.h"

#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

static double take(const uint8_t **p, size_t *n) {
    double v = 0;
    if (*n >= 8) {
        memcpy(&v, *p, 8);
        *p += 8;
        *n -= 8;
    } else if (*n > 0) { /* short tail: a small value */
        v = (double)(int8_t)**p / 16.0;
        *p += 1;
        *n -= 1;
    }
    return v;
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size) {
    if (size < 3) return 0;
    size_t K = 1 + data[0] % 8, M = 1 + data[1] % 6, F = 1 + data[2] % 4;
    int bounded = data[0] & 0x80;
    const uint8_t *p = data + 3;
    size_t n = size - 3;
    double D[8 * 6 * 3], nt[6 * 3], lo[8], hi[8], mk[4 * 6 * 3], W[4 * 8], w[8], prior[4 * 8];
    for (size_t i = 0; i < K * M * 3; ++i) D[i] = take(&p, &n);
    for (size_t i = 0; i < M * 3; ++i) nt[i] = take(&p, &n);
    for (size_t k = 0; k < K; ++k) {
        lo[k] = bounded ? take(&p, &n) : 0.0;
        hi[k] = bounded ? take(&p, &n) : 1.0;
    }
    for (size_t i = 0; i < F * M * 3; ++i) mk[i] = take(&p, &n);
    cgp_rig_solve_opts o = cgp_rig_solve_opts_default();
    o.sparsity = fabs(take(&p, &n));
    o.smooth = fabs(take(&p, &n));
    for (size_t i = 0; i < F * K; ++i) prior[i] = take(&p, &n);
    cgp_error e;
    cgp_rig *rig = NULL;
    if (cgp_rig_create(K, M, D, nt, lo, hi, NULL, &rig, &e) != CGP_OK) return 0;
    cgp_rig_scratch *s = NULL;
    if (cgp_rig_scratch_create(rig, &s, &e) == CGP_OK) {
        for (size_t f = 0; f < F; ++f) {
            if (cgp_rig_solve_frame(rig, s, mk + f * M * 3, f ? W : NULL, f ? W : NULL, &o, w, NULL, &e) == CGP_OK) {
                for (size_t k = 0; k < K; ++k)
                    if (!(w[k] >= lo[k] && w[k] <= hi[k])) abort();
                memcpy(W, w, K * sizeof *w);
            }
        }
        cgp_rig_report rep[4];
        if (cgp_rig_solve_sequence(rig, F, mk, &o, W, rep, 1, &e) == CGP_OK)
            for (size_t i = 0; i < F * K; ++i)
                if (!(W[i] >= lo[i % K] && W[i] <= hi[i % K])) abort();
        if (cgp_rig_solve_sequence_toward(rig, F, mk, prior, &o, W, rep, 1, &e) == CGP_OK)
            for (size_t i = 0; i < F * K; ++i)
                if (!(W[i] >= lo[i % K] && W[i] <= hi[i % K])) abort();
        cgp_rig_scratch_destroy(s);
    }
    cgp_rig_destroy(rig);
    return 0;
}
