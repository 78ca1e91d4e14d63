/* The scene both sides of the runtime test run (tests/runtime): make_runtime_fixture (full library) fits a
 * style and makes faces, saves them, and writes what fixture_apply gives; test_runtime_apply
 * (libcgp_runtime) loads the files, runs the same fixture_apply and compares bit for bit. Only calls of
 * cgp_runtime.h are made here. */
#ifndef CGP_RUNTIME_FIXTURE_H
#define CGP_RUNTIME_FIXTURE_H

#include "cgp/cgp_runtime.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

enum { FX_F = 48, FX_M = 12, FX_GW = 12, FX_NV = FX_GW * FX_GW, FX_KS = 5, FX_FL = 150 };

/* Input performance: FX_F frames of FX_M markers. */
static void fixture_markers(double *m) {
    for (int f = 0; f < FX_F; ++f)
        for (int i = 0; i < FX_M; ++i)
            for (int c = 0; c < 3; ++c)
                m[(f * FX_M + i) * 3 + c] = i + 0.1 * c + sin(0.3 * f * (1 + i % 3) + c) * (1 + 0.2 * i) +
                                             0.3 * cos(0.11 * f * (c + 1)) + 2.0 * sin(1.7 * i * (c + 1));
}

/* A 12 x 12 grid sheet; marker i's handle is vertex 13 i. */
static size_t fixture_mesh(double *V, int64_t *F, int64_t *mverts) {
    for (int r = 0; r < FX_GW; ++r)
        for (int c = 0; c < FX_GW; ++c) {
            double *v = V + 3 * (r * FX_GW + c);
            v[0] = c;
            v[1] = r;
            v[2] = 0.1 * sin(r + c);
        }
    size_t nf = 0;
    for (int r = 0; r + 1 < FX_GW; ++r)
        for (int c = 0; c + 1 < FX_GW; ++c) {
            int64_t a = r * FX_GW + c, b = a + 1, cc = a + FX_GW, dd = cc + 1;
            int64_t *t = F + 3 * nf;
            t[0] = a, t[1] = b, t[2] = dd, t[3] = a, t[4] = dd, t[5] = cc;
            nf += 2;
        }
    for (int i = 0; i < FX_M; ++i) mverts[i] = 13 * i;
    return nf;
}

/* Three constraints: a marker position, a relative marker distance, and keep-speech on frames [10, 30). */
static int fixture_constraints(const double *markers, cgp_constraints **out, cgp_error *e) {
    if (cgp_constraints_create(NULL, out, e) != CGP_OK) return 1;
    cgp_constraint_params p = cgp_constraint_params_default();
    double target[3] = {markers[3 * 4] + 0.3, markers[3 * 4 + 1], markers[3 * 4 + 2] - 0.2};
    if (cgp_constraints_add_marker_position(*out, 4, target, &p, e) != CGP_OK) return 1;
    if (cgp_constraints_add_marker_distance(*out, 1, 9, 1.1, CGP_DISTANCE_RELATIVE, &p, e) != CGP_OK) return 1;
    cgp_constraint_params q = cgp_constraint_params_default();
    q.frame_begin = 10;
    q.frame_end = 30;
    return cgp_constraints_add_keep_speech(*out, &q, e) != CGP_OK;
}

/* Everything compared, in one buffer per output. */
typedef struct fixture_out {
    double markers_plain[FX_F * FX_M * 3];     /* no constraints, sequence */
    float verts_f32[FX_F * FX_NV * 3];         /* the mesh (float32 face), sequence */
    double markers_c3[FX_F * FX_M * 3];        /* 3 constraints, frame by frame */
    double verts_f64[FX_F * FX_NV * 3];        /* the mesh (float64 face), frame by frame */
    double conf[FX_F];
    double weights[FX_F * FX_KS];              /* the weights path */
    double weights_chunked[FX_FL * FX_KS];     /* its warm starts over three rig chunks (CGP_RIG_CHUNK) */
    double weights_smooth[FX_FL * FX_KS];      /* and with smooth > 0 (the rig's two passes) */
    double markers_retarget[FX_F * FX_M * 3];  /* another face's neutral (retarget, SVD) */
    double sim[13];                            /* cgp_similarity_fit: R, s, t */
} fixture_out;

#define FX_TRY(call)                                                                                     \
    do {                                                                                                 \
        if ((call) != CGP_OK) {                                                                          \
            fprintf(stderr, "%s:%d: %s: %s\n", __FILE__, __LINE__, #call, e.msg);                        \
            goto fail;                                                                                   \
        }                                                                                                \
    } while (0)

/* Applies the style with both faces, every path; 0 on success. */
static int fixture_apply(const cgp_style *style, const cgp_face *face32, const cgp_face *face64, fixture_out *o) {
    static double m[FX_F * FX_M * 3], tgt[FX_M * 3], D[FX_KS * FX_M * 3], Win[FX_F * FX_KS], Wl[FX_FL * FX_KS];
    cgp_error e;
    cgp_editor *ed = NULL, *ed64 = NULL, *edr = NULL;
    cgp_constraints *c = NULL;
    cgp_rig *rig = NULL;
    int rc = 1;
    memset(o, 0, sizeof *o);
    fixture_markers(m);
    cgp_editor_opts eo = cgp_editor_opts_default();
    eo.vertex_type = CGP_VERTEX_F32;
    eo.threads = 1;
    FX_TRY(cgp_editor_create_face(style, face32, NULL, &eo, &ed, &e));
    FX_TRY(cgp_editor_edit_sequence(ed, 0, FX_F, m, o->markers_plain, o->verts_f32, NULL, NULL, 1, &e));
    eo.vertex_type = CGP_VERTEX_F64;
    FX_TRY(cgp_editor_create_face(style, face64, NULL, &eo, &ed64, &e));
    if (fixture_constraints(m, &c, &e)) goto fail;
    FX_TRY(cgp_editor_set_constraints(ed64, c, &e));
    for (int f = 0; f < FX_F; ++f)
        FX_TRY(cgp_editor_edit_frame(ed64, f, m + f * FX_M * 3, o->markers_c3 + f * FX_M * 3,
                                     o->verts_f64 + (size_t)f * FX_NV * 3, o->conf + f, NULL, &e));
    /* weights: a rig of frame differences */
    for (int k = 0; k < FX_KS; ++k)
        for (int j = 0; j < FX_M * 3; ++j) D[k * FX_M * 3 + j] = m[(7 * k + 5) * FX_M * 3 + j] - m[j];
    for (int f = 0; f < FX_F; ++f)
        for (int k = 0; k < FX_KS; ++k) Win[f * FX_KS + k] = 0.5 + 0.45 * sin(0.2 * f + k);
    FX_TRY(cgp_rig_create(FX_KS, FX_M, D, m, NULL, NULL, NULL, &rig, &e));
    FX_TRY(cgp_editor_set_constraints(ed64, NULL, &e));
    FX_TRY(cgp_editor_set_rig(ed64, rig, NULL, &e));
    FX_TRY(cgp_editor_edit_sequence_weights(ed64, 0, FX_F, Win, o->weights, NULL, NULL, NULL, NULL, NULL, 1, &e));
    for (int f = 0; f < FX_FL; ++f)
        for (int k = 0; k < FX_KS; ++k) Wl[f * FX_KS + k] = 0.5 + 0.45 * sin(0.2 * f + k) + 0.05 * sin(2.9 * f * (k + 1));
    FX_TRY(cgp_editor_edit_sequence_weights(ed64, 7, FX_FL, Wl, o->weights_chunked, NULL, NULL, NULL, NULL, NULL, 1, &e));
    cgp_rig_solve_opts smooth = cgp_rig_solve_opts_default();
    smooth.smooth = 0.3;
    FX_TRY(cgp_editor_set_rig(ed64, rig, &smooth, &e));
    FX_TRY(cgp_editor_edit_sequence_weights(ed64, 7, FX_FL, Wl, o->weights_smooth, NULL, NULL, NULL, NULL, NULL, 1, &e));
    /* retarget to a rotated, scaled copy of the source neutral with a small per-marker change */
    const double *src = cgp_style_source_neutral(style);
    const double ang = 0.3, cs = cos(ang), sn = sin(ang);
    for (int i = 0; i < FX_M; ++i) {
        const double *p = src + 3 * i;
        tgt[3 * i] = 1.7 * (cs * p[0] - sn * p[1]) + 0.4 + 0.01 * sin(i);
        tgt[3 * i + 1] = 1.7 * (sn * p[0] + cs * p[1]) - 0.2;
        tgt[3 * i + 2] = 1.7 * p[2] + 0.01 * cos(3.0 * i);
    }
    FX_TRY(cgp_editor_create(style, 0, NULL, 0, NULL, NULL, tgt, &eo, &edr, &e));
    FX_TRY(cgp_editor_edit_sequence(edr, 0, FX_F, m, o->markers_retarget, NULL, NULL, NULL, 1, &e));
    FX_TRY(cgp_similarity_fit(FX_M, src, tgt, o->sim, o->sim + 9, o->sim + 10, &e));
    rc = 0;
fail:
    cgp_editor_destroy(ed);
    cgp_editor_destroy(ed64);
    cgp_editor_destroy(edr);
    cgp_constraints_destroy(c);
    cgp_rig_destroy(rig);
    return rc;
}


/* A style whose GP has the Matern kernel (make_runtime_fixture's style_matern.cgps), frame by frame through the
 * float32 face: the runtime's Matern predict (one frame at a time, as its editor runs) against the full library's. */
typedef struct fixture_matern_out {
    double markers[FX_F * FX_M * 3];
    float verts[FX_F * FX_NV * 3];
    double conf[FX_F];
} fixture_matern_out;

static int fixture_apply_matern(const cgp_style *style, const cgp_face *face32, fixture_matern_out *o) {
    static double m[FX_F * FX_M * 3];
    cgp_error e;
    cgp_editor *ed = NULL;
    int rc = 1;
    memset(o, 0, sizeof *o);
    fixture_markers(m);
    cgp_editor_opts eo = cgp_editor_opts_default();
    eo.vertex_type = CGP_VERTEX_F32;
    eo.threads = 1;
    FX_TRY(cgp_editor_create_face(style, face32, NULL, &eo, &ed, &e));
    for (int f = 0; f < FX_F; ++f)
        FX_TRY(cgp_editor_edit_frame(ed, f, m + f * FX_M * 3, o->markers + f * FX_M * 3,
                                     o->verts + (size_t)f * FX_NV * 3, o->conf + f, NULL, &e));
    rc = 0;
fail:
    cgp_editor_destroy(ed);
    return rc;
}

/* Bad input through the runtime's entry points: statuses and messages, which must equal the full library's. */
enum { FX_BAD = 10 };
typedef struct fixture_bad {
    int status[FX_BAD];
    char msg[FX_BAD][CGP_ERROR_MSG_SIZE];
} fixture_bad;

static void fixture_bad_calls(const cgp_style *style, cgp_face *face32, fixture_bad *b) {
    static double m[FX_M * 3], out[FX_M * 3], Vx[FX_NV * 3];
    static float vf[FX_NV * 3];
    static int64_t Fx[2 * (FX_GW - 1) * (FX_GW - 1) * 3], mv[FX_M];
    cgp_error e;
    int k = 0;
    memset(b, 0, sizeof *b);
    fixture_markers(m);
    const size_t nf = fixture_mesh(Vx, Fx, mv);
    cgp_editor *ed = NULL;
    cgp_editor_opts eo = cgp_editor_opts_default();
    eo.vertex_type = CGP_VERTEX_F32;
#define FX_BADCALL(call)                                                                                 \
    do {                                                                                                 \
        e.status = CGP_OK;                                                                               \
        e.msg[0] = '\0';                                                                                 \
        b->status[k] = (int)(call);                                                                      \
        memcpy(b->msg[k], e.msg, sizeof e.msg);                                                          \
        ++k;                                                                                             \
    } while (0)
    FX_BADCALL(cgp_editor_create_face(style, NULL, NULL, &eo, &ed, &e));
    FX_BADCALL(cgp_editor_create_face(style, face32, NULL, &eo, &ed, &e)); /* ok */
    m[7] = NAN;
    FX_BADCALL(cgp_editor_edit_frame(ed, 0, m, out, vf, NULL, NULL, &e));
    m[7] = 0.5;
    FX_BADCALL(cgp_editor_edit_sequence(ed, -1, 1, m, out, vf, NULL, NULL, 1, &e));
    FX_BADCALL(cgp_editor_edit_frame(ed, 0, NULL, out, vf, NULL, NULL, &e));
    Vx[5] += 1e-9;
    FX_BADCALL(cgp_face_check_mesh(face32, FX_NV, Vx, nf, Fx, mv, &e));
    Vx[5] -= 1e-9;
    mv[3] += 1;
    FX_BADCALL(cgp_face_check_mesh(face32, FX_NV, Vx, nf, Fx, mv, &e));
    mv[3] -= 1;
    Fx[4] = Fx[5];
    FX_BADCALL(cgp_face_check_mesh(face32, FX_NV, Vx, nf, Fx, mv, &e));
    FX_BADCALL(cgp_deformer_deform_f32(cgp_face_deformer(face32), NULL, vf, &e));
    FX_BADCALL(cgp_style_load_memory(m, sizeof m, NULL, NULL, &e));
#undef FX_BADCALL
    cgp_editor_destroy(ed);
}

#endif
