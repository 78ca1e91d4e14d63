/* The C editor (editor.c): each frame against the pipeline recomputed through the public calls (decode(U) -
 * decode(x) rather than the editor's J (y - x)), retargeting checked by a face that is an exact similarity
 * transform of the source, thread independence, no allocation per frame, bad input. */
#include "cgp/cgp.h"
#include "fixtures.h"
#include "test_alloc.h"
#include "test_executor.h" /* counted_pf: a caller's parallel-for */
#include "test_macros.h"

#include <math.h>
#include <stdint.h>
#include <stdlib.h>

enum { F = FIX_F, M = FIX_M, NE = FIX_NE, GW = 6, NV = GW * GW };
static fixture12 fx; /* the 12-marker scene (fixtures.h) */
static double *const markers = fx.markers;
static int64_t *const regions = fx.regions;
static cgp_region_model *model;
static cgp_gp *gp;
static cgp_style *style;
static size_t d;
static double Vrest[NV * 3];
static int64_t faces[2 * (GW - 1) * (GW - 1) * 3], mverts[M];
static size_t n_faces;

/* Counting allocator (test_alloc.h): the editor's and the style's allocations. */

static void make_fixture(void) {
    if (fixture12_make(&fx) != 0) exit(1);
    model = fx.model;
    gp = fx.gp;
    d = fx.d;
    cgp_error e;
    cgp_style_opts so = cgp_style_opts_default();
    so.allocator = &counting;
    if (cgp_style_create(model, gp, M, markers, "{}", 30.0, &so, &style, &e) != CGP_OK) exit(1);
    /* A 6 x 6 grid sheet; the markers' handles are 12 of its vertices. */
    for (int r = 0; r < GW; ++r)
        for (int c = 0; c < GW; ++c) {
            double *v = Vrest + 3 * (r * GW + c);
            v[0] = c;
            v[1] = r;
            v[2] = 0.1 * sin(r + c);
        }
    n_faces = 0;
    for (int r = 0; r + 1 < GW; ++r)
        for (int c = 0; c + 1 < GW; ++c) {
            int64_t a = r * GW + c, b = a + 1, cc = a + GW, dd = cc + 1;
            int64_t *t = faces + 3 * n_faces;
            t[0] = a, t[1] = b, t[2] = dd, t[3] = a, t[4] = dd, t[5] = cc;
            n_faces += 2;
        }
    for (int i = 0; i < M; ++i) mverts[i] = 3 * i;
}

/* The pipeline through public calls: x = encode(m); U, V = GP(x); guard; out = m + decode(U) - decode(x). */
static void reference_frame(const double *m, int guard, double *out, double *conf) {
    cgp_error e;
    double x[64], U[64], V, dx[M * 3], dU[M * 3], theta[8];
    cgp_region_model_encode(model, m, 1, M, x, 1, &e);
    cgp_gp_predict(gp, 1, x, U, &V, 1, &e);
    cgp_gp_get_theta(gp, theta, cgp_gp_n_theta(gp, d), &e);
    double c = fmin(1.0, fmax(0.0, 1.0 - V / theta[1]));
    if (guard)
        for (size_t j = 0; j < d; ++j) U[j] = x[j] + c * c * (3 - 2 * c) * (U[j] - x[j]);
    cgp_region_model_decode(model, x, 1, d, dx, 1, &e);
    cgp_region_model_decode(model, U, 1, d, dU, 1, &e);
    for (int j = 0; j < M * 3; ++j) out[j] = m[j] + (dU[j] - dx[j]);
    *conf = c;
}

TEST(similarity_fit_recovers_transform) {
    /* R0 = rotation about (1, 2, 2)/3 by 0.7 rad, s0 = 1.3, t0 = (5, -2, 1). */
    double ax[3] = {1.0 / 3, 2.0 / 3, 2.0 / 3}, th = 0.7, cs = cos(th), sn = sin(th), R0[9];
    for (int r = 0; r < 3; ++r)
        for (int c = 0; c < 3; ++c)
            R0[3 * r + c] = (r == c ? cs : 0) + (1 - cs) * ax[r] * ax[c] +
                            sn * (r == 0 ? (c == 1 ? -ax[2] : c == 2 ? ax[1] : 0)
                                         : r == 1 ? (c == 0 ? ax[2] : c == 2 ? -ax[0] : 0)
                                                  : (c == 0 ? -ax[1] : c == 1 ? ax[0] : 0));
    double src[M * 3], dst[M * 3], t0[3] = {5, -2, 1};
    memcpy(src, markers, sizeof src);
    for (int i = 0; i < M; ++i)
        for (int r = 0; r < 3; ++r) {
            double v = 0;
            for (int c = 0; c < 3; ++c) v += R0[3 * r + c] * src[3 * i + c];
            dst[3 * i + r] = 1.3 * v + t0[r];
        }
    double R[9], s, t[3];
    cgp_error e;
    CHECK_STATUS(cgp_similarity_fit(M, src, dst, R, &s, t, &e), CGP_OK, e);
    for (int k = 0; k < 9; ++k) CHECK_NEAR(R[k], R0[k], 1e-12);
    CHECK_NEAR(s, 1.3, 1e-12);
    for (int k = 0; k < 3; ++k) CHECK_NEAR(t[k], t0[k], 1e-11);
    CHECK_STATUS(cgp_similarity_fit(2, src, dst, R, &s, t, &e), CGP_ERR_INVALID_ARG, e);
    double same[M * 3];
    for (int k = 0; k < M * 3; ++k) same[k] = 1.0;
    CHECK_STATUS(cgp_similarity_fit(M, same, dst, R, &s, t, &e), CGP_ERR_INVALID_ARG, e);
}

static double det3_rowmajor(const double *A) {
    return A[0] * (A[4] * A[8] - A[5] * A[7]) - A[1] * (A[3] * A[8] - A[5] * A[6]) + A[2] * (A[3] * A[7] - A[4] * A[6]);
}

/* cgp_rigid_fit: recovers a rotation + translation exactly; a mirrored target still gives a proper rotation;
 * coincident source points give a rotation and the centroid shift; its rotation is the similarity fit's */
TEST(rigid_fit_recovers_transform) {
    const double th = 0.9, cs = cos(th), sn = sin(th);
    const double R0[9] = {cs, -sn, 0, sn, cs, 0, 0, 0, 1}, t0[3] = {-3, 0.5, 7};
    double src[M * 3], dst[M * 3];
    memcpy(src, markers, sizeof src);
    for (int i = 0; i < M; ++i)
        for (int r = 0; r < 3; ++r) {
            double v = 0;
            for (int c = 0; c < 3; ++c) v += R0[3 * r + c] * src[3 * i + c];
            dst[3 * i + r] = v + t0[r];
        }
    double R[9], t[3], Rs[9], s, ts[3];
    cgp_error e;
    CHECK_STATUS(cgp_rigid_fit(M, src, dst, R, t, &e), CGP_OK, e);
    for (int k = 0; k < 9; ++k) CHECK_NEAR(R[k], R0[k], 1e-12);
    for (int k = 0; k < 3; ++k) CHECK_NEAR(t[k], t0[k], 1e-11);
    for (int i = 0; i < M; ++i) dst[3 * i] *= 2.0; /* stretched: the rigid rotation equals the similarity's */
    CHECK_STATUS(cgp_rigid_fit(M, src, dst, R, t, &e), CGP_OK, e);
    CHECK_STATUS(cgp_similarity_fit(M, src, dst, Rs, &s, ts, &e), CGP_OK, e);
    for (int k = 0; k < 9; ++k) CHECK(R[k] == Rs[k]);
    for (int i = 0; i < M; ++i) dst[3 * i] *= -0.5; /* mirrored: still a proper rotation */
    CHECK_STATUS(cgp_rigid_fit(M, src, dst, R, t, &e), CGP_OK, e);
    CHECK_NEAR(det3_rowmajor(R), 1.0, 1e-12);
    double same[M * 3];
    for (int k = 0; k < M * 3; ++k) same[k] = 1.0;
    CHECK_STATUS(cgp_rigid_fit(M, same, dst, R, t, &e), CGP_OK, e);
    CHECK_NEAR(det3_rowmajor(R), 1.0, 1e-12);
    CHECK_STATUS(cgp_rigid_fit(2, src, dst, R, t, &e), CGP_ERR_INVALID_ARG, e);
    CHECK_STATUS(cgp_rigid_fit(M, NULL, dst, R, t, &e), CGP_ERR_INVALID_ARG, e);
    CHECK_STATUS(cgp_rigid_fit(M, src, dst, NULL, t, &e), CGP_ERR_INVALID_ARG, e);
    dst[4] = NAN;
    CHECK_STATUS(cgp_rigid_fit(M, src, dst, R, t, &e), CGP_ERR_NONFINITE, e);
}

TEST(frames_match_reference) {
    cgp_error e;
    for (int guard = 0; guard <= 1; ++guard) {
        cgp_editor_opts o = cgp_editor_opts_default();
        o.use_guard = guard;
        cgp_editor *ed = NULL;
        CHECK_STATUS(cgp_editor_create(style, 0, NULL, 0, NULL, NULL, NULL, &o, &ed, &e), CGP_OK, e);
        if (!ed) return;
        CHECK(cgp_editor_guard_in_use(ed) == guard);
        double maxdiff = 0, maxedit = 0;
        for (int f = 0; f < F; f += 3) {
            double out[M * 3], ref[M * 3], c = -1, cr;
            cgp_editor_report rep;
            CHECK_STATUS(cgp_editor_edit_frame(ed, f, markers + f * M * 3, out, NULL, &c, &rep, &e), CGP_OK, e);
            reference_frame(markers + f * M * 3, guard, ref, &cr);
            for (int j = 0; j < M * 3; ++j) {
                maxdiff = fmax(maxdiff, fabs(out[j] - ref[j]));
                maxedit = fmax(maxedit, fabs(out[j] - markers[f * M * 3 + j]));
            }
            CHECK_NEAR(c, cr, 1e-13);
            CHECK(rep.confidence == c && rep.solve.method == CGP_SOLVER_NONE);
        }
        CHECK(maxdiff < 1e-10);
        CHECK(maxedit > 0.05); /* the style really edits */
        cgp_editor_destroy(ed);
    }
}

TEST(retarget_similar_face) {
    /* The target face is the source face moved by a similarity T0 (x -> 0.8 Rz x + t): the editor maps it to
     * the source exactly, so its output must be T0 of the source's output, and k_r = 1. */
    double th = 0.4, s0 = 0.8, t0[3] = {3, 1, -2};
    double R0[9] = {cos(th), -sin(th), 0, sin(th), cos(th), 0, 0, 0, 1};
    static double tgt[F * M * 3];
    for (int k = 0; k < F * M; ++k)
        for (int r = 0; r < 3; ++r) {
            double v = 0;
            for (int c = 0; c < 3; ++c) v += R0[3 * r + c] * markers[3 * k + c];
            tgt[3 * k + r] = s0 * v + t0[r];
        }
    cgp_error e;
    cgp_editor *src_ed = NULL, *tgt_ed = NULL;
    CHECK_STATUS(cgp_editor_create(style, 0, NULL, 0, NULL, NULL, NULL, NULL, &src_ed, &e), CGP_OK, e);
    CHECK_STATUS(cgp_editor_create(style, 0, NULL, 0, NULL, NULL, tgt, NULL, &tgt_ed, &e), CGP_OK, e);
    if (!src_ed || !tgt_ed) return;
    double R[9], s, k[M];
    CHECK_STATUS(cgp_editor_retarget(tgt_ed, R, &s, k, &e), CGP_OK, e);
    for (int r = 0; r < 3; ++r)
        for (int c = 0; c < 3; ++c) CHECK_NEAR(R[3 * r + c], R0[3 * c + r], 1e-12); /* R = R0^T */
    CHECK_NEAR(s, 1 / s0, 1e-12);
    for (int i = 0; i < M; ++i) CHECK_NEAR(k[i], 1.0, 1e-12);
    double maxdiff = 0;
    for (int f = 1; f < F; f += 5) {
        double a[M * 3], b[M * 3];
        CHECK_STATUS(cgp_editor_edit_frame(src_ed, f, markers + f * M * 3, a, NULL, NULL, NULL, &e), CGP_OK, e);
        CHECK_STATUS(cgp_editor_edit_frame(tgt_ed, f, tgt + f * M * 3, b, NULL, NULL, NULL, &e), CGP_OK, e);
        for (int i = 0; i < M; ++i)
            for (int r = 0; r < 3; ++r) {
                double v = 0;
                for (int c = 0; c < 3; ++c) v += R0[3 * r + c] * a[3 * i + c];
                maxdiff = fmax(maxdiff, fabs(s0 * v + t0[r] - b[3 * i + r]));
            }
    }
    CHECK(maxdiff < 1e-9);
    cgp_editor_destroy(src_ed);
    cgp_editor_destroy(tgt_ed);
}

TEST(sequence_threads_mesh_no_alloc) {
    cgp_error e;
    cgp_editor_opts o = cgp_editor_opts_default();
    o.threads = 2;
    o.allocator = &counting;
    cgp_editor *ed = NULL;
    CHECK_STATUS(cgp_editor_create(style, NV, Vrest, n_faces, faces, mverts, NULL, &o, &ed, &e), CGP_OK, e);
    if (!ed) return;
    CHECK(cgp_editor_n_vertices(ed) == NV && cgp_editor_n_markers(ed) == M);
    cgp_constraints *c = NULL;
    cgp_constraints_create(NULL, &c, &e);
    double target[3] = {markers[3 * 5] + 0.5, markers[3 * 5 + 1], markers[3 * 5 + 2]};
    cgp_constraints_add_marker_position(c, 5, target, NULL, &e);
    cgp_constraints_add_marker_distance(c, 0, 4, 1.05, CGP_DISTANCE_RELATIVE, NULL, &e);
    cgp_constraints_add_keep_speech(c, NULL, &e);
    CHECK_STATUS(cgp_editor_set_constraints(ed, c, &e), CGP_OK, e);
    static double m1[F * M * 3], m2[F * M * 3], v1[F * NV * 3], v2[F * NV * 3], c1[F], c2[F];
    static cgp_editor_report r1[F];
    CHECK_STATUS(cgp_editor_edit_sequence(ed, 0, F, markers, m1, v1, c1, r1, 1, &e), CGP_OK, e);
    long before = n_allocs;
    CHECK_STATUS(cgp_editor_edit_sequence(ed, 0, F, markers, m2, v2, c2, NULL, 2, &e), CGP_OK, e);
    CHECK(memcmp(m1, m2, sizeof m1) == 0 && memcmp(v1, v2, sizeof v1) == 0 && memcmp(c1, c2, sizeof c1) == 0);
    int frames_ok = 1, met = 1;
    for (int f = 0; f < F; ++f) {
        double m[M * 3], v[NV * 3], cf;
        cgp_editor_edit_frame(ed, f, markers + f * M * 3, m, v, &cf, NULL, &e);
        if (memcmp(m, m1 + f * M * 3, sizeof m) || memcmp(v, v1 + f * NV * 3, sizeof v) || cf != c1[f]) frames_ok = 0;
        if (!r1[f].solve.all_met || r1[f].solve.n_constraints != 3) met = 0;
    }
    CHECK(frames_ok);
    CHECK(met);
    CHECK(n_allocs == before); /* nothing allocated per frame (LM solver) */
    /* The marker-position constraint holds on every frame within the solver's tolerance, on the decoded edited
     * features: decode(y) = out - (in - decode(encode(in))) (the delta decode keeps the residual in - decode(x)). */
    double worst = 0;
    for (int f = 0; f < F; ++f) {
        double x[64], dx[M * 3], dist = 0;
        cgp_region_model_encode(model, markers + f * M * 3, 1, M, x, 1, &e);
        cgp_region_model_decode(model, x, 1, d, dx, 1, &e);
        for (int r = 0; r < 3; ++r) {
            double p = m1[(f * M + 5) * 3 + r] - markers[(f * M + 5) * 3 + r] + dx[5 * 3 + r];
            dist += pow(p - target[r], 2);
        }
        worst = fmax(worst, sqrt(dist));
    }
    CHECK(worst <= 0.0101);
    /* The mesh is the deformer's, with the handles exactly at the edited markers. */
    cgp_deformer *df = NULL;
    cgp_deformer_opts dopts = cgp_deformer_opts_default();
    dopts.mode = CGP_DEFORMER_MODE_BASIS;
    CHECK_STATUS(cgp_deformer_create(NV, Vrest, n_faces, faces, M, mverts, &dopts, &df, &e), CGP_OK, e);
    double vd[NV * 3];
    cgp_deformer_deform(df, m1 + 7 * M * 3, vd, &e);
    CHECK(memcmp(vd, v1 + 7 * NV * 3, sizeof vd) == 0);
    for (int i = 0; i < M; ++i)
        for (int r = 0; r < 3; ++r) CHECK(v1[(7 * NV + mverts[i]) * 3 + r] == m1[(7 * M + i) * 3 + r]);
    cgp_deformer_destroy(df);
    /* A bad list (marker 99) is refused and the previous one stays. */
    cgp_constraints *bad = NULL;
    cgp_constraints_create(NULL, &bad, &e);
    cgp_constraints_add_marker_position(bad, 99, target, NULL, &e);
    CHECK_STATUS(cgp_editor_set_constraints(ed, bad, &e), CGP_ERR_INVALID_ARG, e);
    double m[M * 3];
    cgp_editor_edit_frame(ed, 3, markers + 3 * M * 3, m, NULL, NULL, NULL, &e);
    CHECK(memcmp(m, m1 + 3 * M * 3, sizeof m) == 0);
    /* Bad input. */
    double nanm[M * 3];
    memcpy(nanm, markers, sizeof nanm);
    nanm[4] = NAN;
    CHECK_STATUS(cgp_editor_edit_frame(ed, 0, nanm, m, NULL, NULL, NULL, &e), CGP_ERR_NONFINITE, e);
    CHECK(strstr(e.msg, "markers_in") != NULL);
    CHECK_STATUS(cgp_editor_edit_frame(ed, 0, NULL, m, NULL, NULL, NULL, &e), CGP_ERR_INVALID_ARG, e);
    CHECK_STATUS(cgp_editor_edit_sequence(ed, -1, 2, markers, m1, NULL, NULL, NULL, 0, &e), CGP_ERR_INVALID_ARG, e);
    CHECK_STATUS(cgp_editor_edit_sequence(ed, 0, 0, markers, m1, NULL, NULL, NULL, 0, &e), CGP_ERR_INVALID_ARG, e);
    cgp_constraints_destroy(bad);
    cgp_constraints_destroy(c);
    cgp_editor_destroy(ed);
}

TEST(float32_and_create_errors) {
    cgp_error e;
    cgp_editor_opts o = cgp_editor_opts_default();
    o.vertex_type = CGP_VERTEX_F32;
    cgp_editor *ed = NULL;
    CHECK_STATUS(cgp_editor_create(style, NV, Vrest, n_faces, faces, mverts, NULL, &o, &ed, &e), CGP_OK, e);
    if (ed) {
        float v[NV * 3];
        double m[M * 3], m64[M * 3], v64[NV * 3];
        CHECK_STATUS(cgp_editor_edit_frame(ed, 2, markers + 2 * M * 3, m, v, NULL, NULL, &e), CGP_OK, e);
        cgp_editor *e64 = NULL;
        cgp_editor_create(style, NV, Vrest, n_faces, faces, mverts, NULL, NULL, &e64, &e);
        cgp_editor_edit_frame(e64, 2, markers + 2 * M * 3, m64, v64, NULL, NULL, &e);
        CHECK(memcmp(m, m64, sizeof m) == 0);
        double md = 0;
        for (int k = 0; k < NV * 3; ++k) md = fmax(md, fabs(v[k] - v64[k]));
        CHECK(md < 1e-4);
        /* the sequence's float32 meshes (one batch over frames) equal the frame calls' bit for bit, any threads */
        enum { SF = 5 };
        static float vs[SF][NV * 3], vf[SF][NV * 3];
        static double ms[SF][M * 3], mf[M * 3];
        for (int f = 0; f < SF; ++f) {
            CHECK_STATUS(cgp_editor_edit_frame(ed, f, markers + f * M * 3, mf, vf[f], NULL, NULL, &e), CGP_OK, e);
        }
        for (int threads = 1; threads <= 2; ++threads) {
            memset(vs, 0, sizeof vs);
            CHECK_STATUS(cgp_editor_edit_sequence(ed, 0, SF, markers, &ms[0][0], &vs[0][0], NULL, NULL, threads, &e),
                         CGP_OK, e);
            CHECK(memcmp(vs, vf, sizeof vs) == 0);
        }
        cgp_editor_destroy(e64);
        cgp_editor_destroy(ed);
    }
    cgp_editor *none = NULL;
    double m[M * 3], v[NV * 3];
    CHECK_STATUS(cgp_editor_create(style, 0, NULL, 0, NULL, NULL, NULL, NULL, &none, &e), CGP_OK, e);
    CHECK_STATUS(cgp_editor_edit_frame(none, 0, markers, m, v, NULL, NULL, &e), CGP_ERR_INVALID_ARG, e);
    CHECK(strstr(e.msg, "vertices_out") != NULL);
    cgp_editor_destroy(none);
    cgp_editor *x = (cgp_editor *)1;
    CHECK_STATUS(cgp_editor_create(NULL, 0, NULL, 0, NULL, NULL, NULL, NULL, &x, &e), CGP_ERR_INVALID_ARG, e);
    CHECK(x == NULL);
    int64_t badmv[M];
    memcpy(badmv, mverts, sizeof badmv);
    badmv[3] = NV + 4;
    CHECK_STATUS(cgp_editor_create(style, NV, Vrest, n_faces, faces, badmv, NULL, NULL, &x, &e), CGP_ERR_INVALID_ARG, e);
    CHECK(strstr(e.msg, "marker_vertices") != NULL);
    CHECK_STATUS(cgp_editor_create(style, NV, Vrest, n_faces, faces, NULL, NULL, NULL, &x, &e), CGP_ERR_INVALID_ARG, e);
    double tn[M * 3];
    memcpy(tn, markers, sizeof tn);
    tn[0] = INFINITY;
    CHECK_STATUS(cgp_editor_create(style, 0, NULL, 0, NULL, NULL, tn, NULL, &x, &e), CGP_ERR_NONFINITE, e);
    o = cgp_editor_opts_default();
    o.guard = 0;
    CHECK_STATUS(cgp_editor_create(style, 0, NULL, 0, NULL, NULL, NULL, &o, &x, &e), CGP_ERR_UNINITIALIZED_OPTS, e);
    o = cgp_editor_opts_default();
    o.use_guard = 3;
    CHECK_STATUS(cgp_editor_create(style, 0, NULL, 0, NULL, NULL, NULL, &o, &x, &e), CGP_ERR_INVALID_ARG, e);
    cgp_editor_destroy(NULL);
}

/* The novelty guard: a style made with its source performance keeps it through save/load; on a source frame
 * the novelty confidence is 1 (the plain guard), on a frame far outside the source it is ~0 and the edit
 * falls back to the constant part b (here the edits vary, so b = 0: no edit). */
TEST(novelty_guard) {
    cgp_error e;
    double X[F * 64];
    CHECK_STATUS(cgp_region_model_encode(model, markers, F, M, X, 1, &e), CGP_OK, e);
    cgp_style_opts so = cgp_style_opts_default();
    so.source_features = X;
    so.n_source_frames = F;
    cgp_style *sv = NULL;
    CHECK_STATUS(cgp_style_create(model, gp, M, markers, "{}", 30.0, &so, &sv, &e), CGP_OK, e);
    CHECK(cgp_style_n_source_frames(sv) == F && cgp_style_n_source_frames(style) == 0);
    unsigned char *buf = NULL;
    size_t size = 0;
    CHECK_STATUS(cgp_style_save_memory(sv, &buf, &size, &e), CGP_OK, e);
    cgp_style *back = NULL;
    CHECK_STATUS(cgp_style_load_memory(buf, size, NULL, &back, &e), CGP_OK, e);
    cgp_style_free_buffer(sv, buf);
    CHECK(cgp_style_n_source_frames(back) == F);
    so.n_source_frames = 0;
    cgp_style *bad = NULL;
    CHECK_STATUS(cgp_style_create(model, gp, M, markers, "{}", 30.0, &so, &bad, &e), CGP_ERR_INVALID_ARG, e);
    so.n_source_frames = F;
    X[7] = NAN;
    CHECK_STATUS(cgp_style_create(model, gp, M, markers, "{}", 30.0, &so, &bad, &e), CGP_ERR_NONFINITE, e);
    CHECK(bad == NULL);
    cgp_editor_opts o = cgp_editor_opts_default();
    o.use_guard = 1;
    cgp_editor *plain = NULL, *nov = NULL;
    CHECK_STATUS(cgp_editor_create(style, 0, NULL, 0, NULL, NULL, NULL, &o, &plain, &e), CGP_OK, e);
    CHECK_STATUS(cgp_editor_create(back, 0, NULL, 0, NULL, NULL, NULL, &o, &nov, &e), CGP_OK, e);
    double out1[M * 3], out2[M * 3], far[M * 3], c1, c2;
    cgp_editor_report r1, r2;
    const double *m = markers + 25 * M * 3; /* a source frame: the plain guard */
    CHECK_STATUS(cgp_editor_edit_frame(plain, 25, m, out1, NULL, &c1, &r1, &e), CGP_OK, e);
    CHECK_STATUS(cgp_editor_edit_frame(nov, 25, m, out2, NULL, &c2, &r2, &e), CGP_OK, e);
    CHECK(r2.novelty == 1.0 && r1.novelty == 1.0 && c1 == c2);
    for (int j = 0; j < M * 3; ++j) CHECK_NEAR(out2[j], out1[j], 1e-12);
    for (int j = 0; j < M * 3; ++j) far[j] = markers[j] + 12.0 * (m[j] - markers[j]); /* far beyond the source */
    CHECK_STATUS(cgp_editor_edit_frame(nov, 25, far, out2, NULL, &c2, &r2, &e), CGP_OK, e);
    CHECK(r2.novelty < 1e-3 && r2.guard_factor < 1e-5);
    for (int j = 0; j < M * 3; ++j) CHECK_NEAR(out2[j], far[j], 1e-3);
    /* part way out, the style as made and as loaded give the same novelty and edit, bit for bit */
    cgp_editor *made = NULL;
    CHECK_STATUS(cgp_editor_create(sv, 0, NULL, 0, NULL, NULL, NULL, &o, &made, &e), CGP_OK, e);
    int between = 0, same = 1;
    for (double k = 1.1; k < 4.0; k += 0.15) {
        cgp_editor_report rm;
        for (int j = 0; j < M * 3; ++j) far[j] = markers[j] + k * (m[j] - markers[j]);
        CHECK_STATUS(cgp_editor_edit_frame(nov, 25, far, out2, NULL, NULL, &r2, &e), CGP_OK, e);
        CHECK_STATUS(cgp_editor_edit_frame(made, 25, far, out1, NULL, NULL, &rm, &e), CGP_OK, e);
        same &= rm.novelty == r2.novelty && memcmp(out1, out2, sizeof out1) == 0;
        between += r2.novelty > 0.01 && r2.novelty < 0.99;
    }
    CHECK(same && between > 0);
    cgp_editor_destroy(made);
    cgp_editor_destroy(plain);
    cgp_editor_destroy(nov);
    cgp_style_destroy(back);
    cgp_style_destroy(sv);
}


/* The weights path: a rig whose neutral is frame 0's markers and whose shapes are frame differences; each
 * frame's output equals the public calls chained (forward -> edit_frame -> cold rig solve), a sequence equals
 * the rig's sequence solve of its edited markers bit for bit for any thread count and the frames to rounding,
 * nothing is allocated per frame, and misuse is refused. */
TEST(weights_path) {
    enum { KS = 5, FW = 150 }; /* three rig chunks (CGP_RIG_CHUNK) */
    static double D[KS * M * 3], Win[FW * KS], Wout[FW * KS], Wout3[FW * KS], Mout[FW * M * 3], mk[M * 3],
        ed_m[M * 3], ref[KS], w1[KS], conf[FW];
    for (int k = 0; k < KS; ++k)
        for (int j = 0; j < M * 3; ++j) D[k * M * 3 + j] = markers[(7 * k + 5) * M * 3 + j] - markers[j];
    cgp_error e;
    cgp_rig *rig = NULL;
    cgp_rig_scratch *rs = NULL;
    CHECK_STATUS(cgp_rig_create(KS, M, D, markers, NULL, NULL, NULL, &rig, &e), CGP_OK, e);
    CHECK_STATUS(cgp_rig_scratch_create(rig, &rs, &e), CGP_OK, e);
    cgp_editor_opts o = cgp_editor_opts_default();
    o.allocator = &counting;
    o.threads = 3;
    cgp_editor *ed = NULL;
    CHECK_STATUS(cgp_editor_create(style, NV, Vrest, n_faces, faces, mverts, NULL, &o, &ed, &e), CGP_OK, e);
    CHECK_STATUS(cgp_editor_edit_frame_weights(ed, 0, Win, Wout, NULL, NULL, NULL, NULL, NULL, &e),
                 CGP_ERR_BAD_STATE, e);
    CHECK_STATUS(cgp_editor_set_rig(ed, rig, NULL, &e), CGP_OK, e);
    for (int f = 0; f < FW; ++f)
        for (int k = 0; k < KS; ++k) Win[f * KS + k] = 0.5 + 0.45 * sin(0.2 * f + k);
    Win[3] = 1.3; /* outside the bounds: used as given */
    long before = n_allocs;
    int same = 1;
    double dmax = 0;
    for (int f = 0; f < FW; ++f) {
        cgp_rig_report rr;
        CHECK_STATUS(cgp_editor_edit_frame_weights(ed, f, Win + f * KS, w1, Mout + f * M * 3, NULL, conf + f, NULL,
                                                   &rr, &e), CGP_OK, e);
        cgp_rig_markers(rig, 1, Win + f * KS, mk, &e);
        cgp_editor_edit_frame(ed, f, mk, ed_m, NULL, NULL, NULL, &e);
        cgp_rig_solve_frame(rig, rs, ed_m, NULL, NULL, NULL, ref, NULL, &e);
        for (int k = 0; k < KS; ++k) {
            same &= w1[k] == ref[k];
            CHECK(w1[k] >= 0 && w1[k] <= 1);
            dmax = fmax(dmax, fabs(w1[k] - Win[f * KS + k]));
        }
        for (int j = 0; j < M * 3; ++j) same &= Mout[f * M * 3 + j] == ed_m[j];
    }
    CHECK(same);
    CHECK(dmax > 1e-3); /* the style did edit the weights */
    CHECK(n_allocs == before);
    static double V1[FW * NV * 3];
    CHECK_STATUS(cgp_editor_edit_sequence_weights(ed, 0, FW, Win, Wout, Mout, V1, NULL, NULL, NULL, 1, &e), CGP_OK, e);
    CHECK_STATUS(cgp_editor_edit_sequence_weights(ed, 0, FW, Win, Wout3, NULL, NULL, NULL, NULL, NULL, 3, &e), CGP_OK, e);
    CHECK(n_allocs == before);
    CHECK(memcmp(Wout, Wout3, sizeof Wout) == 0);
    /* the sequence's weights are the rig's sequence solve of its edited markers (warm starts within chunks),
     * bit for bit; its first frame starts cold as a frame call does, and every frame reaches the frame call's
     * KKT point (the same answer up to the solver's rounding) */
    static double Wseq[FW * KS], Wframe[FW * KS];
    CHECK_STATUS(cgp_rig_solve_sequence(rig, FW, Mout, NULL, Wseq, NULL, 2, &e), CGP_OK, e);
    CHECK(memcmp(Wseq, Wout, sizeof Wout) == 0);
    double dframe = 0;
    for (int f = 0; f < FW; ++f) {
        cgp_editor_edit_frame_weights(ed, f, Win + f * KS, Wframe + f * KS, NULL, NULL, NULL, NULL, NULL, &e);
        for (int k = 0; k < KS; ++k) dframe = fmax(dframe, fabs(Wframe[f * KS + k] - Wout[f * KS + k]));
    }
    CHECK(memcmp(Wframe, Wout, KS * sizeof(double)) == 0);
    CHECK(dframe < 1e-12);
    CHECK_STATUS(cgp_editor_edit_sequence_weights(ed, 0, FW, Win, Wout, NULL, V1, NULL, NULL, NULL, 1, &e),
                 CGP_ERR_INVALID_ARG, e);
    Win[7] = NAN;
    CHECK_STATUS(cgp_editor_edit_sequence_weights(ed, 0, FW, Win, Wout, NULL, NULL, NULL, NULL, NULL, 1, &e),
                 CGP_ERR_NONFINITE, e);
    cgp_rig *small = NULL;
    CHECK_STATUS(cgp_rig_create(KS, M - 1, D, markers, NULL, NULL, NULL, &small, &e), CGP_OK, e);
    CHECK_STATUS(cgp_editor_set_rig(ed, small, NULL, &e), CGP_ERR_INVALID_ARG, e);
    CHECK_STATUS(cgp_editor_set_rig(ed, NULL, NULL, &e), CGP_OK, e);
    cgp_editor_destroy(ed);
    cgp_rig_destroy(small);
    cgp_rig_scratch_destroy(rs);
    cgp_rig_destroy(rig);
}

/* The weights path's smooth and sparsity options: the sequence call with smooth > 0 equals the rig's own
 * sequence solve of the edited markers bit for bit (any thread count); the per-frame call with the engine's
 * previous weights equals a warm, pulled rig solve (to rounding: the scratch keeps its factor) and allocates
 * nothing; sparsity reaches the per-frame solve exactly. */
TEST(weights_path_smooth_sparsity) {
    enum { KS = 5, FW = 150 };
    static double D[KS * M * 3], Win[FW * KS], W1[FW * KS], W3[FW * KS], Wref[FW * KS], Mk[FW * M * 3],
        Med[FW * M * 3], w1[KS], ref[KS];
    for (int k = 0; k < KS; ++k)
        for (int j = 0; j < M * 3; ++j) D[k * M * 3 + j] = markers[(7 * k + 5) * M * 3 + j] - markers[j];
    for (int f = 0; f < FW; ++f)
        for (int k = 0; k < KS; ++k) Win[f * KS + k] = 0.5 + 0.45 * sin(0.2 * f + k) + 0.05 * sin(2.9 * f * (k + 1));
    cgp_error e;
    cgp_rig *rig = NULL;
    cgp_rig_scratch *rs = NULL;
    CHECK_STATUS(cgp_rig_create(KS, M, D, markers, NULL, NULL, NULL, &rig, &e), CGP_OK, e);
    CHECK_STATUS(cgp_rig_scratch_create(rig, &rs, &e), CGP_OK, e);
    cgp_editor_opts o = cgp_editor_opts_default();
    o.allocator = &counting;
    o.threads = 3;
    cgp_editor *ed = NULL;
    CHECK_STATUS(cgp_editor_create(style, NV, Vrest, n_faces, faces, mverts, NULL, &o, &ed, &e), CGP_OK, e);
    cgp_rig_solve_opts so = cgp_rig_solve_opts_default();
    so.smooth = 0.3;
    CHECK_STATUS(cgp_editor_set_rig(ed, rig, &so, &e), CGP_OK, e);
    CHECK_STATUS(cgp_editor_edit_sequence_weights(ed, 0, FW, Win, W1, Med, NULL, NULL, NULL, NULL, 1, &e), CGP_OK, e);
    CHECK_STATUS(cgp_editor_edit_sequence_weights(ed, 0, FW, Win, W3, NULL, NULL, NULL, NULL, NULL, 3, &e), CGP_OK, e);
    CHECK(memcmp(W1, W3, sizeof W1) == 0);
    /* the reference: edit the rig's markers frame by frame, then the rig's smoothed sequence solve */
    CHECK_STATUS(cgp_rig_markers(rig, FW, Win, Mk, &e), CGP_OK, e);
    static double Mref[FW * M * 3];
    CHECK_STATUS(cgp_editor_edit_sequence(ed, 0, FW, Mk, Mref, NULL, NULL, NULL, 2, &e), CGP_OK, e);
    CHECK(memcmp(Mref, Med, sizeof Med) == 0);
    CHECK_STATUS(cgp_rig_solve_sequence(rig, FW, Mref, &so, Wref, NULL, 2, &e), CGP_OK, e);
    CHECK(memcmp(Wref, W1, sizeof W1) == 0);
    /* smoothness is on: the unsmoothed solve differs */
    cgp_rig_solve_opts plain = cgp_rig_solve_opts_default();
    CHECK_STATUS(cgp_rig_solve_sequence(rig, FW, Mref, &plain, Wref, NULL, 2, &e), CGP_OK, e);
    double diff = 0;
    for (int i = 0; i < FW * KS; ++i) diff = fmax(diff, fabs(Wref[i] - W1[i]));
    CHECK(diff > 1e-6);
    /* per frame with the previous output: warm + pulled toward it, no allocation */
    long before = n_allocs;
    double dev = 0;
    const double *prev = NULL;
    static double Wf[FW * KS];
    for (int f = 0; f < FW; ++f) {
        CHECK_STATUS(cgp_editor_edit_frame_weights_from(ed, f, Win + f * KS, prev, Wf + f * KS, NULL, NULL, NULL, NULL,
                                                        NULL, &e), CGP_OK, e);
        CHECK_STATUS(cgp_rig_solve_frame(rig, rs, Mref + f * M * 3, prev, prev, prev ? &so : &plain, ref, NULL, &e),
                     CGP_OK, e);
        for (int k = 0; k < KS; ++k) dev = fmax(dev, fabs(Wf[f * KS + k] - ref[k]));
        prev = Wf + f * KS;
    }
    CHECK(n_allocs == before);
    CHECK(dev < 1e-9);
    double nanw[KS] = {0, 0, NAN, 0, 0};
    CHECK_STATUS(cgp_editor_edit_frame_weights_from(ed, 0, Win, nanw, w1, NULL, NULL, NULL, NULL, NULL, &e),
                 CGP_ERR_NONFINITE, e);
    /* sparsity: exactly the rig's sparse cold solve */
    cgp_rig_solve_opts sp = cgp_rig_solve_opts_default();
    sp.sparsity = 0.05;
    CHECK_STATUS(cgp_editor_set_rig(ed, rig, &sp, &e), CGP_OK, e);
    int zeros_sparse = 0, zeros_plain = 0;
    for (int f = 0; f < FW; ++f) {
        CHECK_STATUS(cgp_editor_edit_frame_weights(ed, f, Win + f * KS, w1, NULL, NULL, NULL, NULL, NULL, &e), CGP_OK, e);
        CHECK_STATUS(cgp_rig_solve_frame(rig, rs, Mref + f * M * 3, NULL, NULL, &sp, ref, NULL, &e), CGP_OK, e);
        CHECK(memcmp(w1, ref, sizeof w1) == 0);
        CHECK_STATUS(cgp_rig_solve_frame(rig, rs, Mref + f * M * 3, NULL, NULL, &plain, ref, NULL, &e), CGP_OK, e);
        for (int k = 0; k < KS; ++k) {
            zeros_sparse += w1[k] == 0.0;
            zeros_plain += ref[k] == 0.0;
        }
    }
    CHECK(zeros_sparse > zeros_plain);
    sp.sparsity = -1;
    CHECK_STATUS(cgp_editor_set_rig(ed, rig, &sp, &e), CGP_ERR_INVALID_ARG, e);
    cgp_editor_destroy(ed);
    cgp_rig_scratch_destroy(rs);
    cgp_rig_destroy(rig);
}

/* Attack pass 7: the smooth weights path's rig passes (edit_sequence_weights_smooth) ran on the rig's executor
 * (threads started per pass) instead of the editor's opts.parallel_for, and a failing frame there was named by
 * its index from 0 ("frame 8" for the call's frame 508) where every other failure of the call names
 * first_frame + i. Here both passes go through the editor's executor (2 blocks of 256 frames + 2 rig passes),
 * never the rig's, with the rig's sequence solve's weights bit for bit, and the failure names the call's frame. */
TEST(weights_path_smooth_uses_the_editors_executor_and_frame_numbers) {
    enum { KS = 5, FW = 300, FIRST = 500 };
    static double D[KS * M * 3], Win[FW * KS], W[FW * KS], Wref[FW * KS], Med[FW * M * 3];
    for (int k = 0; k < KS; ++k)
        for (int j = 0; j < M * 3; ++j) D[k * M * 3 + j] = markers[(7 * k + 5) * M * 3 + j] - markers[j];
    for (int f = 0; f < FW; ++f)
        for (int k = 0; k < KS; ++k) Win[f * KS + k] = 0.5 + 0.45 * sin(0.2 * f + k) + 0.05 * sin(2.9 * f * (k + 1));
    cgp_error e;
    counted_pf rig_pf = {0}, ed_pf = {0};
    cgp_rig_opts ro = cgp_rig_opts_default();
    ro.parallel_for.run = counted_pf_run;
    ro.parallel_for.user = &rig_pf;
    cgp_rig *rig = NULL;
    CHECK_STATUS(cgp_rig_create(KS, M, D, markers, NULL, NULL, &ro, &rig, &e), CGP_OK, e);
    cgp_editor_opts o = cgp_editor_opts_default();
    o.threads = 2;
    o.parallel_for.run = counted_pf_run;
    o.parallel_for.user = &ed_pf;
    cgp_editor *ed = NULL;
    CHECK_STATUS(cgp_editor_create(style, 0, NULL, 0, NULL, NULL, NULL, &o, &ed, &e), CGP_OK, e);
    cgp_rig_solve_opts so = cgp_rig_solve_opts_default();
    so.smooth = 0.3;
    CHECK_STATUS(cgp_editor_set_rig(ed, rig, &so, &e), CGP_OK, e);
    CHECK_STATUS(cgp_editor_edit_sequence_weights(ed, FIRST, FW, Win, W, Med, NULL, NULL, NULL, NULL, 2, &e), CGP_OK, e);
    CHECK(rig_pf.calls == 0);
    CHECK(ed_pf.calls == 4);
    CHECK_STATUS(cgp_rig_solve_sequence(rig, FW, Med, &so, Wref, NULL, 1, &e), CGP_OK, e);
    CHECK(memcmp(W, Wref, sizeof W) == 0);
    /* one active-set round: frames fail in the second pass; the rig names its lowest failing frame from 0 */
    so.max_iterations = 1;
    CHECK_STATUS(cgp_editor_set_rig(ed, rig, &so, &e), CGP_OK, e);
    CHECK_STATUS(cgp_editor_edit_sequence_weights(ed, FIRST, FW, Win, W, Med, NULL, NULL, NULL, NULL, 2, &e),
                 CGP_ERR_NO_CONVERGENCE, e);
    char msg[sizeof e.msg];
    memcpy(msg, e.msg, sizeof msg);
    CHECK_STATUS(cgp_rig_solve_sequence(rig, FW, Med, &so, Wref, NULL, 1, &e), CGP_ERR_NO_CONVERGENCE, e);
    long long bad = -1, named = -1;
    CHECK(sscanf(e.msg, "frame %lld:", &bad) == 1 && sscanf(msg, "frame %lld:", &named) == 1);
    CHECK(bad >= 0 && named == FIRST + bad);
    CHECK(strcmp(strchr(msg, ':'), strchr(e.msg, ':')) == 0);
    cgp_editor_destroy(ed);
    cgp_rig_destroy(rig);
}


/* The weight spaces of the weights path (issue 15): a style carrying a weight-space GP saves and loads it (the
 * 'WSPC' section; a style without one writes none), WEIGHTS returns that GP's prediction clipped to the rig's
 * bounds, BOTH the rig solve toward it (cgp_rig_solve_frame with target = warm = the prediction, smooth = the
 * style's prior weight), frames equal sequences bit for bit for any thread count, nothing is allocated per
 * frame, and misuse is refused. */
TEST(weights_path_weight_spaces) {
    enum { KS = 5, FW = 40, NK = 8 };
    static double D[KS * M * 3], Win[FW * KS], W1[FW * KS], W3[FW * KS], Mout[FW * M * 3], w1[KS], ref[KS],
        pred[KS], Sk[NK * KS], Tk[NK * KS], Wb[FW * KS];
    for (int k = 0; k < KS; ++k)
        for (int j = 0; j < M * 3; ++j) D[k * M * 3 + j] = markers[(7 * k + 5) * M * 3 + j] - markers[j];
    for (int f = 0; f < FW; ++f)
        for (int k = 0; k < KS; ++k) Win[f * KS + k] = 0.5 + 0.45 * sin(0.2 * f + k);
    for (int i = 0; i < NK; ++i) /* the weight-space edit: shape 1 follows shape 0, shape 4 pushed past 1 */
        for (int k = 0; k < KS; ++k) {
            const double *w = Win + (5 * i) * KS;
            Sk[i * KS + k] = w[k];
            Tk[i * KS + k] = k == 1 ? w[1] + 0.6 * w[0] : (k == 4 ? w[4] + 0.7 : w[k]);
        }
    cgp_error e;
    cgp_gp_opts go = cgp_gp_opts_default();
    go.mean = CGP_GP_MEAN_IDENTITY;
    cgp_gp *wgp = NULL;
    CHECK_STATUS(cgp_gp_create(&go, &wgp, &e), CGP_OK, e);
    CHECK_STATUS(cgp_gp_fit(wgp, NK, KS, Sk, KS, Tk, NULL, 1, &e), CGP_OK, e);
    cgp_rig *rig = NULL, *k4 = NULL;
    cgp_rig_scratch *rs = NULL;
    CHECK_STATUS(cgp_rig_create(KS, M, D, markers, NULL, NULL, NULL, &rig, &e), CGP_OK, e);
    CHECK_STATUS(cgp_rig_create(KS - 1, M, D, markers, NULL, NULL, NULL, &k4, &e), CGP_OK, e);
    CHECK_STATUS(cgp_rig_scratch_create(rig, &rs, &e), CGP_OK, e);
    cgp_style_opts so = cgp_style_opts_default();
    CHECK(so.weight_gp == NULL && so.weight_space == CGP_WEIGHT_SPACE_MARKERS && so.weight_prior == 1.0);
    so.weight_space = CGP_WEIGHT_SPACE_BOTH; /* needs a GP */
    cgp_style *ws = NULL, *back = NULL;
    CHECK_STATUS(cgp_style_create(model, gp, M, markers, "{}", 30.0, &so, &ws, &e), CGP_ERR_INVALID_ARG, e);
    so.weight_gp = wgp;
    so.weight_prior = 0.0;
    CHECK_STATUS(cgp_style_create(model, gp, M, markers, "{}", 30.0, &so, &ws, &e), CGP_ERR_INVALID_ARG, e);
    so.weight_prior = 0.7;
    so.weight_space = 3;
    CHECK_STATUS(cgp_style_create(model, gp, M, markers, "{}", 30.0, &so, &ws, &e), CGP_ERR_INVALID_ARG, e);
    so.weight_space = CGP_WEIGHT_SPACE_WEIGHTS;
    CHECK_STATUS(cgp_style_create(model, gp, M, markers, "{}", 30.0, &so, &ws, &e), CGP_OK, e);
    /* the file round trip: the section is there, bit-identical predictions after the load */
    unsigned char *buf = NULL, *plain_buf = NULL;
    size_t size = 0, plain_size = 0;
    CHECK_STATUS(cgp_style_save_memory(ws, &buf, &size, &e), CGP_OK, e);
    CHECK_STATUS(cgp_style_save_memory(style, &plain_buf, &plain_size, &e), CGP_OK, e);
    CHECK(size > plain_size);
    CHECK_STATUS(cgp_style_load_memory(buf, size, NULL, &back, &e), CGP_OK, e);
    CHECK(cgp_style_weight_space(back) == CGP_WEIGHT_SPACE_WEIGHTS && cgp_style_weight_prior(back) == 0.7);
    CHECK(cgp_style_weight_gp(back) != NULL && cgp_gp_d_in(cgp_style_weight_gp(back)) == KS);
    CHECK(cgp_style_weight_gp(style) == NULL && cgp_style_weight_space(style) == CGP_WEIGHT_SPACE_MARKERS);
    cgp_style_free_buffer(ws, buf);
    cgp_style_free_buffer(style, plain_buf);

    cgp_editor_opts o = cgp_editor_opts_default();
    o.allocator = &counting;
    o.threads = 3;
    cgp_editor *ed = NULL, *plain = NULL;
    CHECK_STATUS(cgp_editor_create(back, NV, Vrest, n_faces, faces, mverts, NULL, &o, &ed, &e), CGP_OK, e);
    CHECK_STATUS(cgp_editor_create(style, NV, Vrest, n_faces, faces, mverts, NULL, &o, &plain, &e), CGP_OK, e);
    CHECK(cgp_editor_weight_space(ed) == CGP_WEIGHT_SPACE_WEIGHTS && cgp_editor_weight_space(plain) == 0);
    CHECK_STATUS(cgp_editor_set_rig(ed, k4, NULL, &e), CGP_ERR_INVALID_ARG, e); /* K disagrees with the GP */
    CHECK_STATUS(cgp_editor_set_weight_space(plain, CGP_WEIGHT_SPACE_BOTH, &e), CGP_ERR_BAD_STATE, e);
    CHECK_STATUS(cgp_editor_set_weight_space(plain, 7, &e), CGP_ERR_INVALID_ARG, e);
    CHECK_STATUS(cgp_editor_set_rig(ed, rig, NULL, &e), CGP_OK, e);
    CHECK_STATUS(cgp_editor_set_rig(plain, rig, NULL, &e), CGP_OK, e);
    long before = n_allocs;
    /* WEIGHTS: the GP's prediction clipped into [0, 1]; the markers are the marker-space edit */
    int same = 1, clipped = 0;
    for (int f = 0; f < FW; ++f) {
        cgp_rig_report rr;
        CHECK_STATUS(cgp_editor_edit_frame_weights(ed, f, Win + f * KS, w1, Mout + f * M * 3, NULL, NULL, NULL, &rr,
                                                   &e), CGP_OK, e);
        CHECK_STATUS(cgp_gp_predict(wgp, 1, Win + f * KS, pred, NULL, 1, &e), CGP_OK, e);
        for (int k = 0; k < KS; ++k) {
            double c = pred[k] < 0 ? 0 : (pred[k] > 1 ? 1 : pred[k]);
            same &= w1[k] == c;
            clipped += pred[k] > 1;
        }
        double mk[M * 3], ss = 0;
        cgp_rig_markers(rig, 1, w1, mk, &e);
        for (int j = 0; j < M * 3; ++j) ss += (mk[j] - Mout[f * M * 3 + j]) * (mk[j] - Mout[f * M * 3 + j]);
        CHECK_NEAR(rr.residual, sqrt(ss / M), 1e-12 * (1 + rr.residual));
        CHECK(rr.n_free + rr.n_lower + rr.n_upper == KS && rr.iterations == 0);
    }
    CHECK(same && clipped > 0);
    static double Mref[FW * M * 3];
    CHECK_STATUS(cgp_editor_edit_sequence_weights(plain, 0, FW, Win, W1, Mref, NULL, NULL, NULL, NULL, 1, &e), CGP_OK, e);
    CHECK(memcmp(Mref, Mout, sizeof Mout) == 0);
    CHECK_STATUS(cgp_editor_edit_sequence_weights(ed, 0, FW, Win, W1, NULL, NULL, NULL, NULL, NULL, 1, &e), CGP_OK, e);
    CHECK_STATUS(cgp_editor_edit_sequence_weights(ed, 0, FW, Win, W3, NULL, NULL, NULL, NULL, NULL, 3, &e), CGP_OK, e);
    CHECK(memcmp(W1, W3, sizeof W1) == 0);
    /* BOTH: the KKT point toward the prediction, equal to the rig's own solve toward it */
    CHECK_STATUS(cgp_editor_set_weight_space(ed, CGP_WEIGHT_SPACE_BOTH, &e), CGP_OK, e);
    CHECK(cgp_editor_weight_space(ed) == CGP_WEIGHT_SPACE_BOTH);
    cgp_rig_solve_opts toward = cgp_rig_solve_opts_default();
    toward.smooth = 0.7;
    same = 1;
    double moved = 0;
    for (int f = FW; f-- > 0;) { /* backwards: nothing carries over from the frame before */
        CHECK_STATUS(cgp_editor_edit_frame_weights(ed, f, Win + f * KS, w1, NULL, NULL, NULL, NULL, NULL, &e),
                     CGP_OK, e);
        cgp_gp_predict(wgp, 1, Win + f * KS, pred, NULL, 1, &e);
        for (int k = 0; k < KS; ++k) pred[k] = pred[k] < 0 ? 0 : (pred[k] > 1 ? 1 : pred[k]);
        cgp_rig_scratch_destroy(rs); /* a fresh factor, as the editor's */
        CHECK_STATUS(cgp_rig_scratch_create(rig, &rs, &e), CGP_OK, e);
        CHECK_STATUS(cgp_rig_solve_frame(rig, rs, Mout + f * M * 3, pred, pred, &toward, ref, NULL, &e), CGP_OK, e);
        for (int k = 0; k < KS; ++k) {
            same &= w1[k] == ref[k];
            moved = fmax(moved, fabs(w1[k] - pred[k]));
        }
        memcpy(Wb + f * KS, w1, sizeof w1);
    }
    CHECK(same && moved > 1e-6);
    CHECK_STATUS(cgp_editor_edit_sequence_weights(ed, 0, FW, Win, W1, NULL, NULL, NULL, NULL, NULL, 1, &e), CGP_OK, e);
    CHECK_STATUS(cgp_editor_edit_sequence_weights(ed, 0, FW, Win, W3, NULL, NULL, NULL, NULL, NULL, 3, &e), CGP_OK, e);
    CHECK(memcmp(W1, W3, sizeof W1) == 0);
    /* the sequence: the rig's sequence solve toward the priors (a chunk keeps its factor from frame to frame),
     * bit for bit; the frames above reach the same KKT points */
    {
        static double P[FW * KS], Wt[FW * KS];
        cgp_gp_predict(wgp, FW, Win, P, NULL, 1, &e);
        for (int i = 0; i < FW * KS; ++i) P[i] = P[i] < 0 ? 0 : (P[i] > 1 ? 1 : P[i]);
        CHECK_STATUS(cgp_rig_solve_sequence_toward(rig, FW, Mout, P, &toward, Wt, NULL, 2, &e), CGP_OK, e);
        CHECK(memcmp(W1, Wt, sizeof W1) == 0);
        double d = 0;
        for (int i = 0; i < FW * KS; ++i) d = fmax(d, fabs(W1[i] - Wb[i]));
        CHECK(d < 1e-12 && memcmp(W1, Wb, KS * sizeof(double)) == 0);
    }
    CHECK(n_allocs == before);
    /* the GAIN model: w' = w + max(|w|, f) U(w), U a zero-mean GP of the relative edit, then clipped */
    {
        cgp_gp_opts gz = cgp_gp_opts_default();
        gz.mean = CGP_GP_MEAN_ZERO;
        static double Rk[NK * KS];
        const double f = 0.2;
        for (int i = 0; i < NK * KS; ++i) Rk[i] = (Tk[i] - Sk[i]) / fmax(fabs(Sk[i]), f);
        cgp_gp *ggp = NULL;
        CHECK_STATUS(cgp_gp_create(&gz, &ggp, &e), CGP_OK, e);
        CHECK_STATUS(cgp_gp_fit(ggp, NK, KS, Sk, KS, Rk, NULL, 1, &e), CGP_OK, e);
        cgp_style_opts go2 = cgp_style_opts_default();
        CHECK(go2.weight_model == CGP_WEIGHT_MODEL_ADDITIVE && go2.weight_gain_floor == CGP_WEIGHT_GAIN_FLOOR_DEFAULT);
        go2.weight_gp = ggp;
        go2.weight_space = CGP_WEIGHT_SPACE_WEIGHTS;
        go2.weight_model = 4; /* no such model */
        cgp_style *gs = NULL, *gback = NULL;
        CHECK_STATUS(cgp_style_create(model, gp, M, markers, "{}", 30.0, &go2, &gs, &e), CGP_ERR_INVALID_ARG, e);
        go2.weight_model = CGP_WEIGHT_MODEL_GAIN;
        go2.weight_gain_floor = -1;
        CHECK_STATUS(cgp_style_create(model, gp, M, markers, "{}", 30.0, &go2, &gs, &e), CGP_ERR_INVALID_ARG, e);
        go2.weight_gain_floor = f;
        CHECK_STATUS(cgp_style_create(model, gp, M, markers, "{}", 30.0, &go2, &gs, &e), CGP_OK, e);
        unsigned char *gb = NULL;
        size_t gsize = 0;
        CHECK_STATUS(cgp_style_save_memory(gs, &gb, &gsize, &e), CGP_OK, e);
        CHECK_STATUS(cgp_style_load_memory(gb, gsize, NULL, &gback, &e), CGP_OK, e);
        cgp_style_free_buffer(gs, gb);
        CHECK(cgp_style_weight_model(gback) == CGP_WEIGHT_MODEL_GAIN && cgp_style_weight_gain_floor(gback) == f);
        cgp_editor *ged = NULL;
        CHECK_STATUS(cgp_editor_create(gback, NV, Vrest, n_faces, faces, mverts, NULL, &o, &ged, &e), CGP_OK, e);
        CHECK_STATUS(cgp_editor_set_rig(ged, rig, NULL, &e), CGP_OK, e);
        int gsame = 1;
        double gmax = 0;
        for (int fr = 0; fr < FW; ++fr) {
            const double *wi = Win + fr * KS;
            CHECK_STATUS(cgp_editor_edit_frame_weights(ged, fr, wi, w1, NULL, NULL, NULL, NULL, NULL, &e), CGP_OK, e);
            cgp_gp_predict(ggp, 1, wi, pred, NULL, 1, &e);
            for (int k = 0; k < KS; ++k) {
                double v = wi[k] + fmax(fabs(wi[k]), f) * pred[k];
                v = v < 0 ? 0 : (v > 1 ? 1 : v);
                gsame &= w1[k] == v;
                gmax = fmax(gmax, fabs(w1[k] - wi[k]));
            }
        }
        CHECK(gsame && gmax > 0.1);
        cgp_editor_destroy(ged);
        cgp_style_destroy(gback);
        cgp_style_destroy(gs);
        cgp_gp_destroy(ggp);
    }
    /* the LOWRANK_GAIN model: the key edits factorised (cgp_weight_factor) into one curve of shape 0's weight
     * times per-shape loadings, w' = w + w (A u(w_0)), then clipped; WSPC v2 round trip; misuse refused */
    {
        static double Ug[NK], Ag[KS], Ek[NK * KS];
        unsigned char det[NK];
        for (int i = 0; i < NK; ++i) /* every shape x (1 + 0.5 w_0), shape 3 not at all */
            for (int k = 0; k < KS; ++k) Ek[i * KS + k] = Sk[i * KS + k] * (k == 3 ? 1.0 : 1.0 + 0.5 * Sk[i * KS]);
        CHECK_STATUS(cgp_weight_factor(NK, KS, Sk, Ek, NULL, NULL, CGP_WEIGHT_MODEL_GAIN, 1, Ug, Ag, det, &e),
                     CGP_ERR_INVALID_ARG, e);
        CHECK_STATUS(cgp_weight_factor(NK, KS, Sk, Ek, NULL, NULL, CGP_WEIGHT_MODEL_LOWRANK_GAIN, 0, Ug, Ag, det, &e),
                     CGP_ERR_INVALID_ARG, e);
        CHECK_STATUS(cgp_weight_factor(NK, KS, Sk, Ek, NULL, NULL, CGP_WEIGHT_MODEL_LOWRANK_GAIN, 1, Ug, Ag, det, &e),
                     CGP_OK, e);
        double ferr = 0;
        for (int i = 0; i < NK; ++i) {
            CHECK(det[i]);
            ferr = fmax(ferr, fabs(Ug[i] - 0.5 * Sk[i * KS]));
        }
        for (int k = 0; k < KS; ++k) ferr = fmax(ferr, fabs(Ag[k] - (k == 3 ? 0.0 : 1.0)));
        CHECK(ferr < 1e-10);
        static double X0[NK];
        for (int i = 0; i < NK; ++i) X0[i] = Sk[i * KS];
        cgp_gp_opts gz = cgp_gp_opts_default();
        gz.mean = CGP_GP_MEAN_ZERO;
        cgp_gp *lgp = NULL;
        CHECK_STATUS(cgp_gp_create(&gz, &lgp, &e), CGP_OK, e);
        CHECK_STATUS(cgp_gp_fit(lgp, NK, 1, X0, 1, Ug, NULL, 1, &e), CGP_OK, e);
        cgp_style_opts lo = cgp_style_opts_default();
        const uint32_t inputs[1] = {0}, bad_inputs[2] = {1, 1};
        lo.weight_gp = lgp;
        lo.weight_space = CGP_WEIGHT_SPACE_WEIGHTS;
        lo.weight_model = CGP_WEIGHT_MODEL_LOWRANK_GAIN;
        cgp_style *ls = NULL, *lback = NULL;
        CHECK_STATUS(cgp_style_create(model, gp, M, markers, "{}", 30.0, &lo, &ls, &e), CGP_ERR_INVALID_ARG, e);
        lo.weight_inputs = inputs;
        lo.weight_n_inputs = 1;
        lo.weight_loadings = Ag;
        lo.weight_n_shapes = KS;
        const size_t n_in_bad[3] = {2, 1, 1};
        const uint32_t out_of_range[1] = {KS};
        const uint32_t *in_bad[3] = {bad_inputs, out_of_range, inputs};
        for (int t = 0; t < 3; ++t) { /* inputs not increasing (and the GP's d_in 1), index >= K, NaN loading */
            cgp_style_opts b = lo;
            b.weight_inputs = in_bad[t];
            b.weight_n_inputs = n_in_bad[t];
            double nan_load[KS];
            memcpy(nan_load, Ag, sizeof nan_load);
            nan_load[2] = NAN;
            if (t == 2) b.weight_loadings = nan_load;
            CHECK_STATUS(cgp_style_create(model, gp, M, markers, "{}", 30.0, &b, &ls, &e), CGP_ERR_INVALID_ARG, e);
        }
        CHECK_STATUS(cgp_style_create(model, gp, M, markers, "{}", 30.0, &lo, &ls, &e), CGP_OK, e);
        unsigned char *lb = NULL;
        size_t lsize = 0;
        CHECK_STATUS(cgp_style_save_memory(ls, &lb, &lsize, &e), CGP_OK, e);
        CHECK_STATUS(cgp_style_load_memory(lb, lsize, NULL, &lback, &e), CGP_OK, e);
        cgp_style_free_buffer(ls, lb);
        size_t nin = 0, Kl = 0, rl = 0;
        const uint32_t *in_back = cgp_style_weight_inputs(lback, &nin);
        const double *A_back = cgp_style_weight_loadings(lback, &Kl, &rl);
        CHECK(cgp_style_weight_model(lback) == CGP_WEIGHT_MODEL_LOWRANK_GAIN && nin == 1 && in_back[0] == 0);
        CHECK(Kl == KS && rl == 1 && memcmp(A_back, Ag, sizeof Ag) == 0);
        CHECK(cgp_style_weight_inputs(style, &nin) == NULL && nin == 0);
        cgp_editor *led = NULL;
        CHECK_STATUS(cgp_editor_create(lback, NV, Vrest, n_faces, faces, mverts, NULL, &o, &led, &e), CGP_OK, e);
        CHECK_STATUS(cgp_editor_set_rig(led, k4, NULL, &e), CGP_ERR_INVALID_ARG, e); /* K disagrees */
        CHECK_STATUS(cgp_editor_set_rig(led, rig, NULL, &e), CGP_OK, e);
        long lbefore = n_allocs;
        int lsame = 1;
        double lmax = 0;
        for (int fr = 0; fr < FW; ++fr) {
            const double *wi = Win + fr * KS;
            double u = 0;
            CHECK_STATUS(cgp_editor_edit_frame_weights(led, fr, wi, w1, NULL, NULL, NULL, NULL, NULL, &e), CGP_OK, e);
            cgp_gp_predict(lgp, 1, wi, &u, NULL, 1, &e); /* the GP reads w_0 only: wi's first value */
            for (int k = 0; k < KS; ++k) {
                double v = wi[k] + wi[k] * (Ag[k] * u);
                v = v < 0 ? 0 : (v > 1 ? 1 : v);
                lsame &= w1[k] == v;
                lmax = fmax(lmax, fabs(w1[k] - wi[k]));
            }
        }
        CHECK(lsame && lmax > 0.05 && n_allocs == lbefore);
        CHECK_STATUS(cgp_editor_edit_sequence_weights(led, 0, FW, Win, W1, NULL, NULL, NULL, NULL, NULL, 1, &e), CGP_OK,
                     e);
        CHECK_STATUS(cgp_editor_edit_sequence_weights(led, 0, FW, Win, W3, NULL, NULL, NULL, NULL, NULL, 3, &e), CGP_OK,
                     e);
        CHECK(memcmp(W1, W3, sizeof W1) == 0);
        cgp_editor_destroy(led);
        cgp_style_destroy(lback);
        cgp_style_destroy(ls);
        cgp_gp_destroy(lgp);
    }
    /* back to the style's choice, then MARKERS: the plain editor's weights */
    CHECK_STATUS(cgp_editor_set_weight_space(ed, CGP_WEIGHT_SPACE_STYLE, &e), CGP_OK, e);
    CHECK(cgp_editor_weight_space(ed) == CGP_WEIGHT_SPACE_WEIGHTS);
    CHECK_STATUS(cgp_editor_set_weight_space(ed, CGP_WEIGHT_SPACE_MARKERS, &e), CGP_OK, e);
    CHECK_STATUS(cgp_editor_edit_sequence_weights(ed, 0, FW, Win, W1, NULL, NULL, NULL, NULL, NULL, 2, &e), CGP_OK, e);
    CHECK_STATUS(cgp_editor_edit_sequence_weights(plain, 0, FW, Win, W3, NULL, NULL, NULL, NULL, NULL, 2, &e), CGP_OK, e);
    CHECK(memcmp(W1, W3, sizeof W1) == 0);
    cgp_editor_destroy(ed);
    cgp_editor_destroy(plain);
    cgp_style_destroy(back);
    cgp_style_destroy(ws);
    cgp_rig_scratch_destroy(rs);
    cgp_rig_destroy(rig);
    cgp_rig_destroy(k4);
    cgp_gp_destroy(wgp);
}

typedef struct progress_log { int calls, stop_at; double last; int increasing; } progress_log;
static int log_progress(void *user, double fraction) {
    progress_log *p = user;
    if (fraction <= p->last) p->increasing = 0;
    p->last = fraction;
    return ++p->calls == p->stop_at;
}

/* The progress callback runs between blocks of 256 frames with rising fractions ending at 1, changes no bit of
 * the result, and a non-zero return cancels the call. */
TEST(sequence_progress_and_cancel) {
    enum { BIG = 600 };
    static double big[BIG * M * 3], ref[BIG * M * 3], out[BIG * M * 3];
    for (int f = 0; f < BIG; ++f) memcpy(big + f * M * 3, markers + (f % F) * M * 3, M * 3 * sizeof(double));
    cgp_error e;
    cgp_editor *ed = NULL;
    CHECK_STATUS(cgp_editor_create(style, 0, NULL, 0, NULL, NULL, NULL, NULL, &ed, &e), CGP_OK, e);
    if (!ed) return;
    CHECK_STATUS(cgp_editor_edit_sequence(ed, 0, BIG, big, ref, NULL, NULL, NULL, 2, &e), CGP_OK, e);
    progress_log log = {0, -1, 0.0, 1};
    CHECK_STATUS(cgp_editor_set_progress(ed, log_progress, &log, &e), CGP_OK, e);
    CHECK_STATUS(cgp_editor_edit_sequence(ed, 0, BIG, big, out, NULL, NULL, NULL, 2, &e), CGP_OK, e);
    CHECK(memcmp(ref, out, sizeof ref) == 0);
    CHECK(log.calls == 3 && log.increasing && log.last == 1.0);
    progress_log stop = {0, 1, 0.0, 1};
    CHECK_STATUS(cgp_editor_set_progress(ed, log_progress, &stop, &e), CGP_OK, e);
    CHECK_STATUS(cgp_editor_edit_sequence(ed, 0, BIG, big, out, NULL, NULL, NULL, 2, &e), CGP_ERR_CANCELLED, e);
    CHECK(stop.calls == 1 && strstr(e.msg, "256 of 600") != NULL);
    CHECK_STATUS(cgp_editor_set_progress(ed, NULL, NULL, &e), CGP_OK, e);
    CHECK_STATUS(cgp_editor_edit_sequence(ed, 0, BIG, big, out, NULL, NULL, NULL, 1, &e), CGP_OK, e);
    CHECK(memcmp(ref, out, sizeof ref) == 0);
    CHECK_STATUS(cgp_editor_set_progress(NULL, NULL, NULL, &e), CGP_ERR_INVALID_ARG, e);
    cgp_editor_destroy(ed);
}

/* A progress callback that calls back into its own editor (attack pass 6): every non-const call is refused
 * with CGP_ERR_BAD_STATE while the sequence runs (before: set_rig(NULL) freed the rig buffers of the running
 * call and the next block crashed), the running call finishes with the same bits as without the callback. */
typedef struct reentry_probe {
    cgp_editor *ed;
    const cgp_rig *rig;
    const double *frame_in;
    int calls, refused, asked;
} reentry_probe;
static int reenter_editor(void *user, double fraction) {
    (void)fraction;
    reentry_probe *p = user;
    static double out[3 * M];
    cgp_error e;
    cgp_status st[8];
    int n = 0;
    st[n++] = cgp_editor_set_rig(p->ed, NULL, NULL, &e);
    st[n++] = cgp_editor_set_rig(p->ed, p->rig, NULL, &e);
    st[n++] = cgp_editor_set_progress(p->ed, NULL, NULL, &e);
    st[n++] = cgp_editor_set_weight_space(p->ed, CGP_WEIGHT_SPACE_MARKERS, &e);
    st[n++] = cgp_editor_set_key_frames(p->ed, 0, NULL, NULL, &e);
    st[n++] = cgp_editor_set_constraints(p->ed, NULL, &e);
    st[n++] = cgp_editor_edit_frame(p->ed, 0, p->frame_in, out, NULL, NULL, NULL, &e);
    st[n++] = cgp_editor_edit_sequence(p->ed, 0, 1, p->frame_in, out, NULL, NULL, NULL, 1, &e);
    p->asked += n;
    for (int i = 0; i < n; ++i) p->refused += st[i] == CGP_ERR_BAD_STATE;
    if (!strstr(e.msg, "progress callback")) p->refused = -1000;
    p->calls++;
    return 0;
}

/* The progress tests' fixture: a rig of ks shapes made of marker differences (shape k: frame 5k + 3 minus
 * frame 0), `frames` smooth weights for it in Win, and a markers-only editor of the style. 0 on a failure. */
static int progress_rig_fixture(int ks, int frames, double *D, double *Win, cgp_rig **rig, cgp_editor **ed) {
    for (int k = 0; k < ks; ++k)
        for (int j = 0; j < M * 3; ++j) D[k * M * 3 + j] = markers[(5 * k + 3) * M * 3 + j] - markers[j];
    for (int f = 0; f < frames; ++f)
        for (int k = 0; k < ks; ++k) Win[f * ks + k] = 0.5 + 0.4 * sin(0.05 * f + k);
    cgp_error e;
    CHECK_STATUS(cgp_rig_create((size_t)ks, M, D, markers, NULL, NULL, NULL, rig, &e), CGP_OK, e);
    CHECK_STATUS(cgp_editor_create(style, 0, NULL, 0, NULL, NULL, NULL, NULL, ed, &e), CGP_OK, e);
    return *ed && *rig;
}

TEST(progress_callback_reentering_the_editor_is_refused) {
    enum { KS = 4, BIG = 600 };
    static double D[KS * M * 3], Win[BIG * KS], ref[BIG * KS], out[BIG * KS], big[BIG * M * 3], mref[BIG * M * 3];
    for (int f = 0; f < BIG; ++f) memcpy(big + f * M * 3, markers + (f % F) * M * 3, M * 3 * sizeof(double));
    cgp_error e;
    cgp_rig *rig = NULL;
    cgp_editor *ed = NULL;
    if (!progress_rig_fixture(KS, BIG, D, Win, &rig, &ed)) return;
    CHECK_STATUS(cgp_editor_set_rig(ed, rig, NULL, &e), CGP_OK, e);
    CHECK_STATUS(cgp_editor_edit_sequence_weights(ed, 0, BIG, Win, ref, NULL, NULL, NULL, NULL, NULL, 2, &e), CGP_OK, e);
    CHECK_STATUS(cgp_editor_edit_sequence(ed, 0, BIG, big, mref, NULL, NULL, NULL, 2, &e), CGP_OK, e);
    reentry_probe p = {ed, rig, markers, 0, 0, 0};
    CHECK_STATUS(cgp_editor_set_progress(ed, reenter_editor, &p, &e), CGP_OK, e);
    CHECK_STATUS(cgp_editor_edit_sequence_weights(ed, 0, BIG, Win, out, NULL, NULL, NULL, NULL, NULL, 2, &e), CGP_OK, e);
    CHECK(memcmp(ref, out, sizeof ref) == 0);
    CHECK(p.calls == 3 && p.refused == p.asked && p.asked == 24);
    static double mout[BIG * M * 3];
    CHECK_STATUS(cgp_editor_edit_sequence(ed, 0, BIG, big, mout, NULL, NULL, NULL, 1, &e), CGP_OK, e);
    CHECK(memcmp(mref, mout, sizeof mref) == 0);
    CHECK(p.calls == 6 && p.refused == p.asked);
    /* after the call the editor takes calls again */
    CHECK_STATUS(cgp_editor_set_progress(ed, NULL, NULL, &e), CGP_OK, e);
    CHECK_STATUS(cgp_editor_set_rig(ed, NULL, NULL, &e), CGP_OK, e);
    cgp_editor_destroy(ed);
    cgp_rig_destroy(rig);
}

/* Attack pass 7: the smooth weights path called the progress callback only in its markers pass (reaching 1
 * there), then ran the rig's two passes with no callback: nothing could cancel them. Now every pass reports
 * (a third of the work each), rising to exactly 1, the editor refusing calls from the callback throughout, with
 * the same bits as without it; a cancel during a rig pass stops the call. */
TEST(weights_path_smooth_progress_covers_the_rig_passes) {
    enum { KS = 4, BIG = 300 };
    static double D[KS * M * 3], Win[BIG * KS], ref[BIG * KS], out[BIG * KS];
    cgp_error e;
    cgp_rig *rig = NULL;
    cgp_editor *ed = NULL;
    if (!progress_rig_fixture(KS, BIG, D, Win, &rig, &ed)) return;
    cgp_rig_solve_opts so = cgp_rig_solve_opts_default();
    so.smooth = 0.3;
    CHECK_STATUS(cgp_editor_set_rig(ed, rig, &so, &e), CGP_OK, e);
    CHECK_STATUS(cgp_editor_edit_sequence_weights(ed, 0, BIG, Win, ref, NULL, NULL, NULL, NULL, NULL, 2, &e), CGP_OK, e);
    /* 300 frames: 2 blocks of the markers pass, 2 of each rig pass (4 chunks of 64 frames a block) */
    progress_log log = {0, -1, 0.0, 1};
    CHECK_STATUS(cgp_editor_set_progress(ed, log_progress, &log, &e), CGP_OK, e);
    CHECK_STATUS(cgp_editor_edit_sequence_weights(ed, 0, BIG, Win, out, NULL, NULL, NULL, NULL, NULL, 2, &e), CGP_OK, e);
    CHECK(memcmp(ref, out, sizeof ref) == 0);
    CHECK(log.calls == 6 && log.increasing && log.last == 1.0);
    progress_log stop = {0, 3, 0.0, 1}; /* the first rig pass's first block */
    CHECK_STATUS(cgp_editor_set_progress(ed, log_progress, &stop, &e), CGP_OK, e);
    CHECK_STATUS(cgp_editor_edit_sequence_weights(ed, 0, BIG, Win, out, NULL, NULL, NULL, NULL, NULL, 2, &e),
                 CGP_ERR_CANCELLED, e);
    CHECK(stop.calls == 3 && fabs(stop.last - 556.0 / 900.0) < 1e-15);
    reentry_probe p = {ed, rig, markers, 0, 0, 0};
    CHECK_STATUS(cgp_editor_set_progress(ed, reenter_editor, &p, &e), CGP_OK, e);
    CHECK_STATUS(cgp_editor_edit_sequence_weights(ed, 0, BIG, Win, out, NULL, NULL, NULL, NULL, NULL, 2, &e), CGP_OK, e);
    CHECK(memcmp(ref, out, sizeof ref) == 0);
    CHECK(p.calls == 6 && p.refused == p.asked && p.asked == 48);
    CHECK_STATUS(cgp_editor_set_progress(ed, NULL, NULL, &e), CGP_OK, e);
    cgp_editor_destroy(ed);
    cgp_rig_destroy(rig);
}

/* A NaN in an engine's input is named by frame and item, not only by its flat index (what a C caller has to
 * divide back): the weights of a sequence from frame 10 and of one frame, a frame's markers. */
TEST(nonfinite_input_named_by_frame_and_item) {
    enum { KS = 4, FR = 8 };
    static double D[KS * M * 3], Win[FR * KS], out[FR * KS], mk[M * 3], mout[M * 3];
    cgp_error e;
    cgp_rig *rig = NULL;
    cgp_editor *ed = NULL;
    if (!progress_rig_fixture(KS, FR, D, Win, &rig, &ed)) return;
    CHECK_STATUS(cgp_editor_set_rig(ed, rig, NULL, &e), CGP_OK, e);
    Win[5 * KS + 2] = NAN;
    CHECK_STATUS(cgp_editor_edit_sequence_weights(ed, 10, FR, Win, out, NULL, NULL, NULL, NULL, NULL, 1, &e),
                 CGP_ERR_NONFINITE, e);
    CHECK(strstr(e.msg, "weights_in[22] is NaN (frame 15, shape 2)") != NULL);
    CHECK_STATUS(cgp_editor_edit_frame_weights(ed, 7, Win + 5 * KS, out, NULL, NULL, NULL, NULL, NULL, &e),
                 CGP_ERR_NONFINITE, e);
    CHECK(strstr(e.msg, "weights_in[2] is NaN (shape 2)") != NULL);
    memcpy(mk, markers, sizeof mk);
    mk[3 * 4 + 1] = INFINITY;
    CHECK_STATUS(cgp_editor_edit_frame(ed, 3, mk, mout, NULL, NULL, NULL, &e), CGP_ERR_NONFINITE, e);
    CHECK(strstr(e.msg, "markers_in[13] is Inf (marker 4, y)") != NULL);
    CHECK_STATUS(cgp_editor_set_rig(ed, NULL, NULL, &e), CGP_OK, e);
    cgp_editor_destroy(ed);
    cgp_rig_destroy(rig);
}

/* Unit-free: the same face, edits, mesh and constraints in another unit (x s) give markers and vertices x s and
 * the same confidence and guard, through the whole C path (region model fit, GP fit, style, editor). */
static void scaled_run(double sc, double *m_out, double *v_out, double *conf, double *guard_out) {
    static double mk[F * M * 3], before[NE * M * 3], after[NE * M * 3], V[NV * 3];
    for (int i = 0; i < F * M * 3; ++i) mk[i] = markers[i] * sc;
    for (int i = 0; i < NV * 3; ++i) V[i] = Vrest[i] * sc;
    cgp_error e;
    cgp_region_model *rm = NULL;
    cgp_gp *g = NULL;
    cgp_style *st = NULL;
    cgp_editor *ed = NULL;
    size_t dd = 0;
    CHECK_STATUS(cgp_region_model_fit(mk, F, M, regions, 3, NULL, &rm, &e), CGP_OK, e);
    cgp_region_model_shape(rm, NULL, NULL, &dd, &e);
    double S[NE * 64], T[NE * 64];
    for (int k = 0; k < NE; ++k)
        for (int j = 0; j < M * 3; ++j) {
            before[k * M * 3 + j] = mk[(k * 10) * M * 3 + j];
            after[k * M * 3 + j] = before[k * M * 3 + j] + 0.2 * sc * sin(0.5 * j + k);
        }
    cgp_region_model_encode(rm, before, NE, M, S, 1, &e);
    cgp_region_model_encode(rm, after, NE, M, T, 1, &e);
    double L = 0;
    CHECK_STATUS(cgp_region_model_length_scale(rm, &L, &e), CGP_OK, e);
    cgp_gp_opts go = cgp_gp_opts_default();
    go.length_scale = L;
    CHECK_STATUS(cgp_gp_create(&go, &g, &e), CGP_OK, e);
    CHECK_STATUS(cgp_gp_fit(g, NE, dd, S, dd, T, NULL, 1, &e), CGP_OK, e);
    CHECK_STATUS(cgp_style_create(rm, g, M, mk, "{}", 30.0, NULL, &st, &e), CGP_OK, e);
    cgp_editor_opts eo = cgp_editor_opts_default();
    eo.deformer_precision = CGP_DEFORMER_FLOAT64; /* the default float32 basis rounds at ~1e-7 */
    CHECK_STATUS(cgp_editor_create(st, NV, V, n_faces, faces, mverts, NULL, &eo, &ed, &e), CGP_OK, e);
    cgp_constraints *c = NULL;
    cgp_constraints_create(NULL, &c, &e);
    double target[3] = {mk[3 * 5] + 0.5 * sc, mk[3 * 5 + 1], mk[3 * 5 + 2]};
    cgp_constraint_params pp = cgp_constraint_params_default();
    pp.frame_begin = 3;
    pp.frame_end = 9;
    cgp_constraints_add_marker_position(c, 5, target, &pp, &e);
    cgp_constraints_add_marker_distance(c, 0, 4, 1.05, CGP_DISTANCE_RELATIVE, NULL, &e);
    CHECK_STATUS(cgp_editor_set_constraints(ed, c, &e), CGP_OK, e);
    static cgp_editor_report reps[F];
    CHECK_STATUS(cgp_editor_edit_sequence(ed, 0, F, mk, m_out, v_out, conf, reps, 2, &e), CGP_OK, e);
    for (int f = 0; f < F; ++f) guard_out[f] = reps[f].guard_factor;
    cgp_constraints_destroy(c);
    cgp_editor_destroy(ed);
    cgp_style_destroy(st);
    cgp_gp_destroy(g);
    cgp_region_model_destroy(rm);
}

TEST(editor_is_scale_equivariant) {
    static double m0[F * M * 3], v0[F * NV * 3], m1[F * M * 3], v1[F * NV * 3];
    double c0[F], c1[F], g0[F], g1[F];
    scaled_run(1.0, m0, v0, c0, g0);
    const double scales[] = {1e-3, 1e-2, 1.0 / 25.4, 1e3};
    for (int k = 0; k < 4; ++k) {
        const double sc = scales[k];
        scaled_run(sc, m1, v1, c1, g1);
        double wm = 0, wv = 0, wc = 0, mag = 0;
        for (int i = 0; i < F * M * 3; ++i) {
            wm = fmax(wm, fabs(m1[i] / sc - m0[i]));
            mag = fmax(mag, fabs(m0[i]));
        }
        for (int i = 0; i < F * NV * 3; ++i) wv = fmax(wv, fabs(v1[i] / sc - v0[i]));
        for (int f = 0; f < F; ++f) wc = fmax(wc, fmax(fabs(c1[f] - c0[f]), fabs(g1[f] - g0[f])));
        CHECK(wm <= 1e-8 * mag);
        CHECK(wv <= 1e-8 * mag);
        CHECK(wc <= 1e-9);
    }
}

/* Key frames (cgp_editor_set_key_frames, the style's KEYS section): on a key frame markers_out is the key's markers
 * bit for bit (the mesh follows them), confidence and report stay the editor's; other frames are untouched; the
 * keys survive a save/load; bad lists are refused and leave the previous keys; a sequence call allocates nothing. */
TEST(key_frames_kept_exactly) {
    enum { NK = 3 };
    const int64_t kf[NK] = {5, 20, 41};
    double km[NK * M * 3];
    for (int k = 0; k < NK; ++k)
        for (int j = 0; j < M * 3; ++j) km[k * M * 3 + j] = markers[kf[k] * M * 3 + j] + 0.37 * cos(0.2 * j + k);
    cgp_error e;
    cgp_style_opts so = cgp_style_opts_default();
    so.key_frames = kf;
    so.key_markers = km;
    so.n_key_frames = NK;
    cgp_style *ks = NULL, *loaded = NULL;
    CHECK_STATUS(cgp_style_create(model, gp, M, markers, "{}", 30.0, &so, &ks, &e), CGP_OK, e);
    if (!ks) return;
    unsigned char *buf = NULL;
    size_t size = 0;
    CHECK_STATUS(cgp_style_save_memory(ks, &buf, &size, &e), CGP_OK, e);
    CHECK_STATUS(cgp_style_load_memory(buf, size, &counting, &loaded, &e), CGP_OK, e);
    cgp_style_free_buffer(ks, buf);
    if (!loaded) return;
    CHECK(cgp_style_n_key_frames(loaded) == NK && cgp_style_n_key_frames(style) == 0);
    CHECK(cgp_style_key_frames(style) == NULL && cgp_style_key_markers(style) == NULL);
    CHECK(memcmp(cgp_style_key_frames(loaded), kf, sizeof kf) == 0);
    CHECK(memcmp(cgp_style_key_markers(loaded), km, sizeof km) == 0);
    cgp_editor *ed = NULL, *plain = NULL;
    cgp_editor_opts eo = cgp_editor_opts_default();
    eo.allocator = &counting;
    CHECK_STATUS(cgp_editor_create(loaded, NV, Vrest, n_faces, faces, mverts, NULL, &eo, &ed, &e), CGP_OK, e);
    CHECK_STATUS(cgp_editor_create(loaded, NV, Vrest, n_faces, faces, mverts, NULL, &eo, &plain, &e), CGP_OK, e);
    if (!ed || !plain) return;
    CHECK_STATUS(cgp_editor_set_key_frames(ed, cgp_style_n_key_frames(loaded), cgp_style_key_frames(loaded),
                                           cgp_style_key_markers(loaded), &e), CGP_OK, e);
    static double out[F * M * 3], ref[F * M * 3], vo[F * NV * 3], vref[F * NV * 3];
    double conf[F], cref[F];
    cgp_editor_report rep[F], rref[F];
    long allocs_before = n_allocs;
    CHECK_STATUS(cgp_editor_edit_sequence(ed, 0, F, markers, out, vo, conf, rep, 2, &e), CGP_OK, e);
    CHECK(n_allocs == allocs_before);
    CHECK_STATUS(cgp_editor_edit_sequence(plain, 0, F, markers, ref, vref, cref, rref, 2, &e), CGP_OK, e);
    for (int f = 0, k = 0; f < F; ++f) {
        int key = k < NK && kf[k] == f;
        const double *want = key ? km + k * M * 3 : ref + f * M * 3;
        CHECK(memcmp(out + f * M * 3, want, M * 3 * sizeof(double)) == 0);
        CHECK(conf[f] == cref[f] && rep[f].guard_factor == rref[f].guard_factor && rep[f].variance == rref[f].variance);
        if (key) {
            double vk[NV * 3];
            CHECK_STATUS(cgp_editor_edit_frame(ed, f, markers + f * M * 3, out, vk, NULL, NULL, &e), CGP_OK, e);
            for (int j = 0; j < NV * 3; ++j) CHECK_NEAR(vo[f * NV * 3 + j], vk[j], 1e-12);
            for (int i = 0; i < M; ++i) /* the mesh follows the key: its handles sit on the key's markers */
                for (int c = 0; c < 3; ++c) CHECK_NEAR(vk[3 * mverts[i] + c], want[3 * i + c], 1e-5);
            ++k;
        } else {
            CHECK(memcmp(vo + f * NV * 3, vref + f * NV * 3, NV * 3 * sizeof(double)) == 0);
        }
    }
    /* a frame index < 0 is never a key; first_frame shifts the indices */
    double one[M * 3];
    CHECK_STATUS(cgp_editor_edit_frame(ed, -1, markers + 5 * M * 3, one, NULL, NULL, NULL, &e), CGP_OK, e);
    CHECK(memcmp(one, ref + 5 * M * 3, sizeof one) == 0);
    CHECK_STATUS(cgp_editor_edit_sequence(ed, 20, 1, markers + 20 * M * 3, one, NULL, NULL, NULL, 1, &e), CGP_OK, e);
    CHECK(memcmp(one, km + M * 3, sizeof one) == 0);
    /* bad lists: refused, the previous keys stay */
    const int64_t unsorted[2] = {7, 3}, negative[1] = {-2};
    double nan_m[M * 3];
    memcpy(nan_m, km, sizeof nan_m);
    nan_m[4] = NAN;
    CHECK_STATUS(cgp_editor_set_key_frames(ed, 2, unsorted, km, &e), CGP_ERR_INVALID_ARG, e);
    CHECK_STATUS(cgp_editor_set_key_frames(ed, 1, negative, km, &e), CGP_ERR_INVALID_ARG, e);
    CHECK_STATUS(cgp_editor_set_key_frames(ed, 1, kf, nan_m, &e), CGP_ERR_NONFINITE, e);
    CHECK_STATUS(cgp_editor_set_key_frames(ed, 1, NULL, km, &e), CGP_ERR_INVALID_ARG, e);
    CHECK_STATUS(cgp_editor_set_key_frames(NULL, 0, NULL, NULL, &e), CGP_ERR_INVALID_ARG, e);
    CHECK_STATUS(cgp_editor_edit_frame(ed, 41, markers + 41 * M * 3, one, NULL, NULL, NULL, &e), CGP_OK, e);
    CHECK(memcmp(one, km + 2 * M * 3, sizeof one) == 0);
    CHECK_STATUS(cgp_editor_set_key_frames(ed, 0, NULL, NULL, &e), CGP_OK, e); /* none again */
    CHECK_STATUS(cgp_editor_edit_frame(ed, 41, markers + 41 * M * 3, one, NULL, NULL, NULL, &e), CGP_OK, e);
    CHECK(memcmp(one, ref + 41 * M * 3, sizeof one) == 0);
    /* the style refuses bad key lists too */
    cgp_style *bad = NULL;
    so.key_frames = unsorted;
    so.n_key_frames = 2;
    CHECK_STATUS(cgp_style_create(model, gp, M, markers, "{}", 30.0, &so, &bad, &e), CGP_ERR_INVALID_ARG, e);
    so.key_frames = kf;
    so.key_markers = NULL;
    CHECK_STATUS(cgp_style_create(model, gp, M, markers, "{}", 30.0, &so, &bad, &e), CGP_ERR_INVALID_ARG, e);
    CHECK(bad == NULL);
    cgp_editor_destroy(ed);
    cgp_editor_destroy(plain);
    cgp_style_destroy(loaded);
    cgp_style_destroy(ks);
}

/* The reach check of edits (cgp_check_edits; the editor's key frames, the style's keys): a marker farther than 100
 * face sizes (the face's bounding-box diagonal, computed here independently) from the face's box is refused with
 * the frame and marker named, at 99.9 sizes it is kept, along an axis and off a corner (the distance is to the box,
 * not per axis), for a face scaled by 1e-3..1e3 (unit-free); a face of one point refuses nothing. */
TEST(edits_far_from_the_face_refused) {
    cgp_error e;
    for (int si = 0; si < 3; ++si) {
        const double s = si == 0 ? 1e-3 : si == 1 ? 1.0 : 1e3;
        double face[M * 3], lo[3], hi[3];
        for (int j = 0; j < M * 3; ++j) face[j] = s * markers[j];
        for (int c = 0; c < 3; ++c) lo[c] = hi[c] = face[c];
        for (int i = 1; i < M; ++i)
            for (int c = 0; c < 3; ++c) {
                if (face[3 * i + c] < lo[c]) lo[c] = face[3 * i + c];
                if (face[3 * i + c] > hi[c]) hi[c] = face[3 * i + c];
            }
        const double diag = sqrt((hi[0] - lo[0]) * (hi[0] - lo[0]) + (hi[1] - lo[1]) * (hi[1] - lo[1]) +
                                 (hi[2] - lo[2]) * (hi[2] - lo[2]));
        const int64_t frame[1] = {7};
        for (int corner = 0; corner < 2; ++corner)
            for (int far = 0; far < 2; ++far) {
                double ed[M * 3];
                memcpy(ed, face, sizeof ed);
                const double dist = (far ? 100.1 : 99.9) * diag, a = corner ? dist / sqrt(2.0) : dist;
                ed[3 * 2 + 0] = hi[0] + a; /* marker 2: off the box's +x face, or off its (+x, +y) edge */
                if (corner) ed[3 * 2 + 1] = hi[1] + a;
                CHECK_STATUS(cgp_check_edits(M, face, 1, frame, ed, &e), far ? CGP_ERR_INVALID_ARG : CGP_OK, e);
                if (far) CHECK(strstr(e.msg, "frame 7, marker 2 is") && strstr(e.msg, "100 times its size"));
            }
        /* within the box's span any offset of a real edit passes */
        double near[2 * M * 3];
        for (int j = 0; j < 2 * M * 3; ++j) near[j] = face[j % (M * 3)] + 3.0 * diag * sin(0.7 * j);
        CHECK_STATUS(cgp_check_edits(M, face, 2, NULL, near, &e), CGP_OK, e);
        near[M * 3 + 3 * 5 + 2] = hi[2] + 101 * diag; /* the second edit (frames NULL: named 1), marker 5 */
        CHECK_STATUS(cgp_check_edits(M, face, 2, NULL, near, &e), CGP_ERR_INVALID_ARG, e);
        CHECK(strstr(e.msg, "frame 1, marker 5 is") != NULL);
    }
    double point[M * 3], distant[M * 3];
    for (int j = 0; j < M * 3; ++j) point[j] = 4.0, distant[j] = 3e9;
    CHECK_STATUS(cgp_check_edits(M, point, 1, NULL, distant, &e), CGP_OK, e); /* no size to measure by */
    CHECK_STATUS(cgp_check_edits(M, NULL, 1, NULL, distant, &e), CGP_ERR_INVALID_ARG, e);
    CHECK_STATUS(cgp_check_edits(M, markers, 1, NULL, NULL, &e), CGP_ERR_INVALID_ARG, e);
    CHECK_STATUS(cgp_check_edits(M, markers, 0, NULL, NULL, &e), CGP_OK, e);
    distant[7] = NAN;
    CHECK_STATUS(cgp_check_edits(M, markers, 1, NULL, distant, &e), CGP_ERR_NONFINITE, e);

    /* the editor's key frames (face: the style's source neutral, markers frame 0) and the style's keys */
    double km[2 * M * 3];
    memcpy(km, markers + 5 * M * 3, M * 3 * sizeof(double));
    memcpy(km + M * 3, markers + 20 * M * 3, M * 3 * sizeof(double));
    km[M * 3 + 3 * 4 + 1] += 3e9;
    const int64_t kf[2] = {5, 20};
    cgp_editor *ed = NULL;
    cgp_editor_opts eo = cgp_editor_opts_default();
    CHECK_STATUS(cgp_editor_create(style, 0, NULL, 0, NULL, NULL, NULL, &eo, &ed, &e), CGP_OK, e);
    if (!ed) return;
    CHECK_STATUS(cgp_editor_set_key_frames(ed, 1, kf, km, &e), CGP_OK, e);
    CHECK_STATUS(cgp_editor_set_key_frames(ed, 2, kf, km, &e), CGP_ERR_INVALID_ARG, e);
    CHECK(strstr(e.msg, "key frame 20, marker 4 is") != NULL);
    double one[M * 3]; /* refused: the previous key (frame 5) stays */
    CHECK_STATUS(cgp_editor_edit_frame(ed, 5, markers + 5 * M * 3, one, NULL, NULL, NULL, &e), CGP_OK, e);
    CHECK(memcmp(one, km, sizeof one) == 0);
    cgp_editor_destroy(ed);
    cgp_style_opts so = cgp_style_opts_default();
    so.key_frames = kf;
    so.key_markers = km;
    so.n_key_frames = 2;
    cgp_style *bad = NULL;
    CHECK_STATUS(cgp_style_create(model, gp, M, markers, "{}", 30.0, &so, &bad, &e), CGP_ERR_INVALID_ARG, e);
    CHECK(bad == NULL && strstr(e.msg, "opts.key_frames: key frame 20, marker 4 is") != NULL);
}

/* Attack pass 11: set_rig out of memory dropped the editor's rig (it freed the old buffers first and left rig
 * NULL), so the weights calls then said "no rig"; now the new buffers are made aside and a failure leaves the
 * old rig in place, as cgp_allocation_limit promises ("leaves its handle as it was"), with nothing leaked. */
TEST(set_rig_out_of_memory_keeps_the_old_rig) {
    enum { KS = 4, KB = 3 };
    static double D[KS * M * 3], Win[KS], ref[KS], out[KS];
    cgp_error e;
    cgp_rig *ra = NULL, *rb = NULL;
    cgp_editor *ed0 = NULL, *ed = NULL;
    if (!progress_rig_fixture(KS, 1, D, Win, &ra, &ed0)) return;
    cgp_editor_destroy(ed0);
    CHECK_STATUS(cgp_rig_create(KB, M, D, markers, NULL, NULL, NULL, &rb, &e), CGP_OK, e);
    cgp_allocation_limit lim;
    cgp_allocator al;
    CHECK_STATUS(cgp_allocator_limit(&lim, NULL, CGP_NO_LIMIT, CGP_NO_LIMIT, &al, &e), CGP_OK, e);
    cgp_editor_opts o = cgp_editor_opts_default();
    o.allocator = &al;
    o.threads = 2;
    CHECK_STATUS(cgp_editor_create(style, 0, NULL, 0, NULL, NULL, NULL, &o, &ed, &e), CGP_OK, e);
    if (!ed) return;
    CHECK_STATUS(cgp_editor_set_rig(ed, ra, NULL, &e), CGP_OK, e);
    CHECK_STATUS(cgp_editor_edit_frame_weights(ed, 0, Win, ref, NULL, NULL, NULL, NULL, NULL, &e), CGP_OK, e);
    const size_t live = lim.live_allocations;
    int failures = 0;
    for (size_t k = 0; k < 100; ++k) {
        lim.max_allocations = lim.allocations + k;
        cgp_status st = cgp_editor_set_rig(ed, rb, NULL, &e);
        lim.max_allocations = CGP_NO_LIMIT;
        if (st == CGP_OK) break;
        ++failures;
        CHECK(st == CGP_ERR_OUT_OF_MEMORY && lim.live_allocations == live);
        CHECK_STATUS(cgp_editor_edit_frame_weights(ed, 0, Win, out, NULL, NULL, NULL, NULL, NULL, &e), CGP_OK, e);
        CHECK(memcmp(ref, out, sizeof ref) == 0);
    }
    CHECK(failures > 3);
    CHECK_STATUS(cgp_editor_edit_frame_weights(ed, 0, Win, out, NULL, NULL, NULL, NULL, NULL, &e), CGP_OK, e);
    cgp_editor_destroy(ed);
    CHECK(lim.live_allocations == 0);
    cgp_rig_destroy(ra);
    cgp_rig_destroy(rb);
}

/* Attack pass 11: the similarity fit (and so the editor's retarget) was right only for coordinates within about
 * 1e+-60 of 1: its SVD squares products of the covariance's entries, so a target face in a unit 1e80 times the
 * style's gave a scale 1.6x off (a wrong retarget, CGP_OK), and from ~1e155 the variance overflowed, s = 0, and
 * edit_frame returned CGP_OK with every marker NaN. Now any finite scale fits (a second pass on points scaled by
 * powers of two), the editor's frames are the unit face's times the scale, and an unrepresentable fit is refused. */
TEST(similarity_fit_and_retarget_over_the_double_range) {
    const double scales[] = {1e-300, 1e-200, 1e-80, 1e80, 1e160, 1e300};
    double R[9], s, t[3], src[M * 3], dst[M * 3];
    cgp_error e;
    memcpy(src, markers, sizeof src);
    for (int k = 0; k < 6; ++k) {
        for (int j = 0; j < M * 3; ++j) dst[j] = scales[k] * src[j];
        CHECK_STATUS(cgp_similarity_fit(M, src, dst, R, &s, t, &e), CGP_OK, e);
        CHECK_NEAR(s / scales[k], 1.0, 1e-12);
        for (int i = 0; i < 9; ++i) CHECK_NEAR(R[i], i % 4 == 0, 1e-12);
        for (int i = 0; i < 3; ++i) CHECK(fabs(t[i]) <= 1e-12 * scales[k]);
        CHECK_STATUS(cgp_rigid_fit(M, dst, dst, R, t, &e), CGP_OK, e);
        for (int i = 0; i < 9; ++i) CHECK_NEAR(R[i], i % 4 == 0, 1e-12);
    }
    /* a scale beyond the double range is refused, not returned as inf or 0 */
    for (int j = 0; j < M * 3; ++j) dst[j] = 1e300 * src[j], src[j] *= 1e-300;
    CHECK_STATUS(cgp_similarity_fit(M, src, dst, R, &s, t, &e), CGP_ERR_INVALID_ARG, e);
    /* the editor: a target face in a unit 10^k times the style's edits as the style's own face, times 10^k */
    const double *n = cgp_style_source_neutral(style);
    double ref[M * 3], tn[M * 3], in[M * 3], out[M * 3], conf_ref = -1, conf;
    cgp_editor *e1 = NULL;
    CHECK_STATUS(cgp_editor_create(style, 0, NULL, 0, NULL, NULL, NULL, NULL, &e1, &e), CGP_OK, e);
    CHECK_STATUS(cgp_editor_edit_frame(e1, 7, markers + 7 * M * 3, ref, NULL, &conf_ref, NULL, &e), CGP_OK, e);
    cgp_editor_destroy(e1);
    for (int k = 0; k < 6; ++k) {
        for (int j = 0; j < M * 3; ++j) tn[j] = scales[k] * n[j], in[j] = scales[k] * markers[7 * M * 3 + j];
        cgp_editor *ed = NULL;
        CHECK_STATUS(cgp_editor_create(style, 0, NULL, 0, NULL, NULL, tn, NULL, &ed, &e), CGP_OK, e);
        if (!ed) continue;
        CHECK_STATUS(cgp_editor_edit_frame(ed, 7, in, out, NULL, &conf, NULL, &e), CGP_OK, e);
        CHECK_NEAR(conf, conf_ref, 1e-9);
        for (int j = 0; j < M * 3; ++j) CHECK_NEAR(out[j] / scales[k], ref[j], 1e-9 * (1 + fabs(ref[j])));
        cgp_editor_destroy(ed);
    }
}

/* Attack pass 11: with vertices_out, the sequence calls reached progress 1 before the mesh step (step 8) and then
 * meshed every frame with no callback: on a 10k-vertex face 99% of the call ran after "1.0", and nothing could
 * cancel it. Now the mesh step is one more pass of the fraction, asked between its blocks (reentry still
 * refused), cancellable there, with the same bits as without a callback; the weights path likewise. */
TEST(sequence_progress_covers_the_mesh_step) {
    enum { BIG = 300, KS = 4 };
    static double big[BIG * M * 3], mref[BIG * M * 3], mout[BIG * M * 3], vref[BIG * NV * 3], vout[BIG * NV * 3],
        D[KS * M * 3], Win[BIG * KS], wref[BIG * KS], wout[BIG * KS];
    for (int f = 0; f < BIG; ++f) memcpy(big + f * M * 3, markers + (f % F) * M * 3, M * 3 * sizeof(double));
    for (int k = 0; k < KS; ++k)
        for (int j = 0; j < M * 3; ++j) D[k * M * 3 + j] = markers[(5 * k + 3) * M * 3 + j] - markers[j];
    for (int f = 0; f < BIG; ++f)
        for (int k = 0; k < KS; ++k) Win[f * KS + k] = 0.5 + 0.4 * sin(0.05 * f + k);
    cgp_error e;
    cgp_rig *rig = NULL;
    CHECK_STATUS(cgp_rig_create(KS, M, D, markers, NULL, NULL, NULL, &rig, &e), CGP_OK, e);
    cgp_editor_opts o = cgp_editor_opts_default();
    o.vertex_type = CGP_VERTEX_F64;
    cgp_editor *ed = NULL;
    CHECK_STATUS(cgp_editor_create(style, NV, Vrest, n_faces, faces, mverts, NULL, &o, &ed, &e), CGP_OK, e);
    if (!ed || !rig) return;
    CHECK_STATUS(cgp_editor_edit_sequence(ed, 0, BIG, big, mref, vref, NULL, NULL, 2, &e), CGP_OK, e);
    progress_log log = {0, -1, 0.0, 1};
    CHECK_STATUS(cgp_editor_set_progress(ed, log_progress, &log, &e), CGP_OK, e);
    CHECK_STATUS(cgp_editor_edit_sequence(ed, 0, BIG, big, mout, vout, NULL, NULL, 2, &e), CGP_OK, e);
    CHECK(memcmp(mref, mout, sizeof mref) == 0 && memcmp(vref, vout, sizeof vref) == 0);
    CHECK(log.calls == 4 && log.increasing && log.last == 1.0); /* 2 blocks of markers, 2 of meshes */
    progress_log stop = {0, 3, 0.0, 1}; /* the mesh step's first block */
    CHECK_STATUS(cgp_editor_set_progress(ed, log_progress, &stop, &e), CGP_OK, e);
    CHECK_STATUS(cgp_editor_edit_sequence(ed, 0, BIG, big, mout, vout, NULL, NULL, 2, &e), CGP_ERR_CANCELLED, e);
    CHECK(stop.calls == 3 && fabs(stop.last - 556.0 / 600.0) < 1e-15);
    reentry_probe p = {ed, rig, markers, 0, 0, 0};
    CHECK_STATUS(cgp_editor_set_progress(ed, reenter_editor, &p, &e), CGP_OK, e);
    CHECK_STATUS(cgp_editor_edit_sequence(ed, 0, BIG, big, mout, vout, NULL, NULL, 2, &e), CGP_OK, e);
    CHECK(memcmp(vref, vout, sizeof vref) == 0);
    CHECK(p.calls == 4 && p.refused == p.asked && p.asked == 32);
    /* the weights path, without and with the rig's smooth passes: the mesh is the last pass */
    for (int smooth = 0; smooth < 2; ++smooth) {
        cgp_rig_solve_opts so = cgp_rig_solve_opts_default();
        so.smooth = smooth ? 0.3 : 0.0;
        CHECK_STATUS(cgp_editor_set_progress(ed, NULL, NULL, &e), CGP_OK, e);
        CHECK_STATUS(cgp_editor_set_rig(ed, rig, &so, &e), CGP_OK, e);
        CHECK_STATUS(cgp_editor_edit_sequence_weights(ed, 0, BIG, Win, wref, mref, vref, NULL, NULL, NULL, 2, &e),
                     CGP_OK, e);
        progress_log lw = {0, -1, 0.0, 1};
        CHECK_STATUS(cgp_editor_set_progress(ed, log_progress, &lw, &e), CGP_OK, e);
        CHECK_STATUS(cgp_editor_edit_sequence_weights(ed, 0, BIG, Win, wout, mout, vout, NULL, NULL, NULL, 2, &e),
                     CGP_OK, e);
        CHECK(memcmp(wref, wout, sizeof wref) == 0 && memcmp(vref, vout, sizeof vref) == 0);
        CHECK(lw.calls == (smooth ? 8 : 4) && lw.increasing && lw.last == 1.0);
        progress_log sw = {0, smooth ? 7 : 3, 0.0, 1};
        CHECK_STATUS(cgp_editor_set_progress(ed, log_progress, &sw, &e), CGP_OK, e);
        CHECK_STATUS(cgp_editor_edit_sequence_weights(ed, 0, BIG, Win, wout, mout, vout, NULL, NULL, NULL, 2, &e),
                     CGP_ERR_CANCELLED, e);
        CHECK(fabs(sw.last - (smooth ? 1156.0 / 1200.0 : 556.0 / 600.0)) < 1e-15);
    }
    CHECK_STATUS(cgp_editor_set_progress(ed, NULL, NULL, &e), CGP_OK, e);
    cgp_editor_destroy(ed);
    cgp_rig_destroy(rig);
}

/* Attack pass 11: frame INT64_MAX is a frame for edit_frame and set_key_frames, but a sequence could not reach it:
 * edit_sequence(INT64_MAX - 1, 2) was refused ("frames = 2 is too large"; the check allowed the last frame only up to
 * INT64_MAX - 1), so a key frame there was never kept by a sequence. Now the sequence ends at INT64_MAX as the frame
 * calls do, and one running past it is refused with a message naming both arguments. */
TEST(sequence_reaches_frame_int64_max) {
    static double in[2 * M * 3], out[2 * M * 3], one[M * 3], key[M * 3];
    memcpy(in, markers, sizeof in);
    for (int j = 0; j < M * 3; ++j) key[j] = markers[5 * M * 3 + j];
    const int64_t kf = INT64_MAX;
    cgp_error e;
    cgp_editor *ed = NULL;
    CHECK_STATUS(cgp_editor_create(style, 0, NULL, 0, NULL, NULL, NULL, NULL, &ed, &e), CGP_OK, e);
    if (!ed) return;
    CHECK_STATUS(cgp_editor_set_key_frames(ed, 1, &kf, key, &e), CGP_OK, e);
    CHECK_STATUS(cgp_editor_edit_sequence(ed, INT64_MAX - 1, 2, in, out, NULL, NULL, NULL, 1, &e), CGP_OK, e);
    CHECK_STATUS(cgp_editor_edit_frame(ed, INT64_MAX - 1, in, one, NULL, NULL, NULL, &e), CGP_OK, e);
    CHECK(memcmp(one, out, sizeof one) == 0);
    CHECK(memcmp(key, out + M * 3, sizeof key) == 0);
    CHECK_STATUS(cgp_editor_edit_sequence(ed, INT64_MAX, 1, in, out, NULL, NULL, NULL, 1, &e), CGP_OK, e);
    CHECK(memcmp(key, out, sizeof key) == 0);
    CHECK_STATUS(cgp_editor_edit_sequence(ed, INT64_MAX, 2, in, out, NULL, NULL, NULL, 1, &e), CGP_ERR_INVALID_ARG, e);
    CHECK(strstr(e.msg, "runs past frame INT64_MAX") != NULL);
    cgp_editor_destroy(ed);
}

int main(void) {
    make_fixture();
    RUN(similarity_fit_recovers_transform);
    RUN(rigid_fit_recovers_transform);
    RUN(frames_match_reference);
    RUN(retarget_similar_face);
    RUN(sequence_threads_mesh_no_alloc);
    RUN(sequence_progress_and_cancel);
    RUN(progress_callback_reentering_the_editor_is_refused);
    RUN(weights_path_smooth_progress_covers_the_rig_passes);
    RUN(editor_is_scale_equivariant);
    RUN(float32_and_create_errors);
    RUN(novelty_guard);
    RUN(weights_path);
    RUN(weights_path_smooth_sparsity);
    RUN(weights_path_smooth_uses_the_editors_executor_and_frame_numbers);
    RUN(weights_path_weight_spaces);
    RUN(key_frames_kept_exactly);
    RUN(edits_far_from_the_face_refused);
    RUN(nonfinite_input_named_by_frame_and_item);
    RUN(set_rig_out_of_memory_keeps_the_old_rig);
    RUN(similarity_fit_and_retarget_over_the_double_range);
    RUN(sequence_progress_covers_the_mesh_step);
    RUN(sequence_reaches_frame_int64_max);
    cgp_style_destroy(style);
    fixture12_free(&fx);
    return test_summary();
}
