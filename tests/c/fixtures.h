/* The 12-marker scene of the C editor, style and fuzz-seed tests, written once: 12 markers in 3 regions
 * (marker i in region i / 4) moving along a few smooth curves over FIX_F frames, a region model fitted on
 * them, and a GP fitted on FIX_NE edited frames (frame 10 k, coordinate j moved by 0.2 sin(0.5 j + k)).
 * Header-only (static functions) like tests/runtime/runtime_fixture.h, so each test program links nothing
 * more; only public calls are made. */
#ifndef CGP_TEST_FIXTURES_H
#define CGP_TEST_FIXTURES_H

#include "cgp/cgp.h"

#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <string.h>

enum { FIX_F = 60, FIX_M = 12, FIX_R = 3, FIX_NE = 6, FIX_EDIT_STRIDE = 10 };

typedef struct fixture12 {
    double markers[FIX_F * FIX_M * 3];             /* frame-major, (x, y, z) per marker */
    int64_t regions[FIX_M];
    double before[FIX_NE * FIX_M * 3], after[FIX_NE * FIX_M * 3]; /* the edited frames, before and after */
    cgp_region_model *model;                       /* fitted on markers, FIX_R regions */
    cgp_gp *gp;                                    /* fitted on encode(before) -> encode(after) */
    size_t d;                                      /* the model's feature size */
} fixture12;

static void fixture12_markers(double *m) {
    for (int f = 0; f < FIX_F; ++f)
        for (int i = 0; i < FIX_M; ++i)
            for (int c = 0; c < 3; ++c)
                m[(f * FIX_M + i) * 3 + c] = i + 0.1 * c + sin(0.3 * f * (1 + i % 3) + c) * (1 + 0.2 * i) +
                                              0.3 * cos(0.11 * f * (c + 1)) + 2.0 * sin(1.7 * i * (c + 1));
}

/* Fills *fx (markers, regions, edits) and fits its model and GP (threads 1, default options). On failure
 * prints the step and message and returns non-zero; fixture12_free releases what was made either way. */
static int fixture12_make(fixture12 *fx) {
    memset(fx, 0, sizeof *fx);
    fixture12_markers(fx->markers);
    for (int i = 0; i < FIX_M; ++i) fx->regions[i] = i / 4;
    for (int k = 0; k < FIX_NE; ++k)
        for (int j = 0; j < FIX_M * 3; ++j) {
            fx->before[k * FIX_M * 3 + j] = fx->markers[(k * FIX_EDIT_STRIDE) * FIX_M * 3 + j];
            fx->after[k * FIX_M * 3 + j] = fx->before[k * FIX_M * 3 + j] + 0.2 * sin(0.5 * j + k);
        }
    cgp_error e;
    const char *step = "region model fit";
    double S[FIX_NE * FIX_M * 3], T[FIX_NE * FIX_M * 3]; /* d <= 3 M */
    if (cgp_region_model_fit(fx->markers, FIX_F, FIX_M, fx->regions, FIX_R, NULL, &fx->model, &e) != CGP_OK)
        goto fail;
    step = "encode";
    if (cgp_region_model_shape(fx->model, NULL, NULL, &fx->d, &e) != CGP_OK || fx->d > FIX_M * 3 ||
        cgp_region_model_encode(fx->model, fx->before, FIX_NE, FIX_M, S, 1, &e) != CGP_OK ||
        cgp_region_model_encode(fx->model, fx->after, FIX_NE, FIX_M, T, 1, &e) != CGP_OK)
        goto fail;
    step = "gp fit";
    if (cgp_gp_create(NULL, &fx->gp, &e) != CGP_OK || cgp_gp_fit(fx->gp, FIX_NE, fx->d, S, fx->d, T, NULL, 1, &e) != CGP_OK)
        goto fail;
    return 0;
fail:
    fprintf(stderr, "fixture12: %s: %s\n", step, e.msg);
    return 1;
}

static void fixture12_free(fixture12 *fx) {
    cgp_gp_destroy(fx->gp);
    cgp_region_model_destroy(fx->model);
    fx->gp = NULL;
    fx->model = NULL;
}

#endif
