#define _POSIX_C_SOURCE 200809L
/* Face files (face.c) and the portable 3x3 SVD (dense.c) the runtime uses: an editor on a face gives what
 * the editor on the same rest mesh gives, bit for bit, on every path; the file round-trips, is checked
 * against the style and the mesh, and damaged, newer or truncated files are refused. */
#include "cgp/cgp.h"
#include "test_macros.h"
#include "../../libcgp/src/serial.h" /* CGP_JSON_MAX_DEPTH */
#include "../runtime/runtime_fixture.h"
#include "grid_mesh.h"
#include "test_executor.h" /* counted_pf: a caller's parallel-for */

#include <stdint.h>
#include <stdlib.h>
#include <unistd.h>

void cgp_svd3(const double *A, double *U, double *S, double *V); /* internal (dense.c) */

static double det3(const double *a) {
    return a[0] * (a[4] * a[8] - a[5] * a[7]) - a[1] * (a[3] * a[8] - a[5] * a[6]) + a[2] * (a[3] * a[7] - a[4] * a[6]);
}

static void check_svd(const double *A) {
    double U[9], S[3], V[9];
    cgp_svd3(A, U, S, V);
    double fro = 0, scale = 0;
    for (int i = 0; i < 9; ++i) fro += A[i] * A[i], scale = fmax(scale, fabs(A[i]));
    CHECK(S[0] >= S[1] && S[1] >= S[2] && S[2] >= 0);
    if (!(S[0] >= S[1] && S[1] >= S[2] && S[2] >= 0)) fprintf(stderr, "S = %g %g %g\n", S[0], S[1], S[2]);
    /* independent references: sum S^2 = |A|_F^2, prod S = |det A| */
    CHECK_NEAR(S[0] * S[0] + S[1] * S[1] + S[2] * S[2], fro, 1e-13 * fmax(fro, 1e-300));
    CHECK(fabs(S[0] * S[1] * S[2] - fabs(det3(A))) <= 1e-12 * fmax(S[0] * S[0] * S[0], 1e-300));
    for (int r = 0; r < 3; ++r)
        for (int c = 0; c < 3; ++c) {
            double a = 0, uu = 0, vv = 0;
            for (int k = 0; k < 3; ++k) {
                a += U[3 * r + k] * S[k] * V[3 * c + k];
                uu += U[3 * k + r] * U[3 * k + c];
                vv += V[3 * k + r] * V[3 * k + c];
            }
            CHECK(fabs(a - A[3 * r + c]) <= 1e-13 * fmax(scale, 1e-300));
            CHECK(fabs(uu - (r == c)) <= 1e-13 && fabs(vv - (r == c)) <= 1e-13);
        }
}

TEST(svd3) {
    uint64_t s = 12345;
    for (int t = 0; t < 2000; ++t) {
        double A[9];
        for (int i = 0; i < 9; ++i) {
            s = s * 6364136223846793005ull + 1442695040888963407ull;
            A[i] = ((double)(s >> 11) / 9007199254740992.0 - 0.5) * pow(10.0, (t % 7) - 3); /* 1e-3 .. 1e3 */
        }
        if (t % 5 == 1) for (int r = 0; r < 3; ++r) A[3 * r + 2] = 2 * A[3 * r] - A[3 * r + 1]; /* rank 2 */
        if (t % 5 == 2) for (int r = 0; r < 3; ++r) A[3 * r + 1] = A[3 * r + 2] = 3 * A[3 * r]; /* rank 1 */
        check_svd(A);
    }
    double Z[9] = {0}, D[9] = {3, 0, 0, 0, -2, 0, 0, 0, 1}, Rep[9] = {1, 0, 0, 0, 1, 0, 0, 0, 1};
    check_svd(Z);
    check_svd(D);
    check_svd(Rep);
}

static double markers[FX_F * FX_M * 3], Vrest[FX_NV * 3];
static int64_t faces[2 * (FX_GW - 1) * (FX_GW - 1) * 3], mverts[FX_M];
static size_t n_faces;
static cgp_style *style;
static cgp_region_model *model;
static cgp_gp *gp;

static void make_style(void) {
    fixture_markers(markers);
    n_faces = fixture_mesh(Vrest, faces, mverts);
    int64_t regions[FX_M];
    for (int i = 0; i < FX_M; ++i) regions[i] = i / 4;
    enum { NE = 6 };
    static double S[NE * 64], T[NE * 64], before[NE * FX_M * 3], after[NE * FX_M * 3];
    cgp_error e;
    size_t d = 0;
    if (cgp_region_model_fit(markers, FX_F, FX_M, regions, 3, NULL, &model, &e) != CGP_OK) exit(1);
    cgp_region_model_shape(model, NULL, NULL, &d, &e);
    for (int k = 0; k < NE; ++k)
        for (int j = 0; j < FX_M * 3; ++j) {
            before[k * FX_M * 3 + j] = markers[(k * 8) * FX_M * 3 + j];
            after[k * FX_M * 3 + j] = before[k * FX_M * 3 + j] + 0.2 * sin(0.5 * j + k);
        }
    cgp_region_model_encode(model, before, NE, FX_M, S, 1, &e);
    cgp_region_model_encode(model, after, NE, FX_M, T, 1, &e);
    cgp_gp_create(NULL, &gp, &e);
    if (cgp_gp_fit(gp, NE, d, S, d, T, NULL, 1, &e) != CGP_OK) exit(1);
    if (cgp_style_create(model, gp, FX_M, markers, "{\"m\": 12}", 30.0, NULL, &style, &e) != CGP_OK) exit(1);
}

/* The editor on a face against the editor on the rest mesh it was made from: every output equal. */
TEST(face_editor_equals_mesh_editor) {
    cgp_error e;
    for (int prec = 0; prec < 2; ++prec) {
        cgp_deformer_opts dopts = cgp_deformer_opts_default();
        dopts.precision = prec ? CGP_DEFORMER_FLOAT64 : CGP_DEFORMER_FLOAT32;
        cgp_face *face = NULL, *back = NULL;
        CHECK_STATUS(cgp_face_create(FX_NV, Vrest, n_faces, faces, FX_M, mverts, "{\"m\": 12}", &dopts, &face, &e),
                     CGP_OK, e);
        unsigned char *bytes = NULL;
        size_t size = 0;
        CHECK_STATUS(cgp_face_save_memory(face, &bytes, &size, &e), CGP_OK, e);
        CHECK_STATUS(cgp_face_load_memory(bytes, size, NULL, &back, &e), CGP_OK, e);
        cgp_face_free_buffer(face, bytes);
        cgp_editor_opts o = cgp_editor_opts_default();
        o.deformer_precision = dopts.precision;
        o.vertex_type = prec ? CGP_VERTEX_F64 : CGP_VERTEX_F32;
        o.threads = 2;
        cgp_editor *em = NULL, *ef = NULL;
        CHECK_STATUS(cgp_editor_create(style, FX_NV, Vrest, n_faces, faces, mverts, NULL, &o, &em, &e), CGP_OK, e);
        CHECK_STATUS(cgp_editor_create_face(style, back, NULL, &o, &ef, &e), CGP_OK, e);
        CHECK(cgp_editor_n_vertices(ef) == FX_NV);
        cgp_constraints *c = NULL;
        CHECK(fixture_constraints(markers, &c, &e) == 0);
        const size_t vb = (size_t)FX_F * FX_NV * 3 * (prec ? 8 : 4);
        static double m1[FX_F * FX_M * 3], m2[FX_F * FX_M * 3];
        char *v1 = malloc(vb), *v2 = malloc(vb);
        for (int withc = 0; withc < 2; ++withc) {
            CHECK_STATUS(cgp_editor_set_constraints(em, withc ? c : NULL, &e), CGP_OK, e);
            CHECK_STATUS(cgp_editor_set_constraints(ef, withc ? c : NULL, &e), CGP_OK, e);
            CHECK_STATUS(cgp_editor_edit_sequence(em, 0, FX_F, markers, m1, v1, NULL, NULL, 2, &e), CGP_OK, e);
            CHECK_STATUS(cgp_editor_edit_sequence(ef, 0, FX_F, markers, m2, v2, NULL, NULL, 2, &e), CGP_OK, e);
            CHECK(memcmp(m1, m2, sizeof m1) == 0);
            CHECK(memcmp(v1, v2, vb) == 0);
            /* frame by frame too */
            CHECK_STATUS(cgp_editor_edit_frame(ef, 17, markers + 17 * FX_M * 3, m2, v2, NULL, NULL, &e), CGP_OK, e);
            CHECK(memcmp(m1 + 17 * FX_M * 3, m2, FX_M * 3 * sizeof(double)) == 0);
            CHECK(memcmp(v1 + 17 * (vb / FX_F), v2, vb / FX_F) == 0);
        }
        /* the face's basis is the deformer's */
        static double W1[FX_NV * FX_M], W2[FX_NV * FX_M];
        CHECK_STATUS(cgp_deformer_basis(cgp_face_deformer(face), W1, &e), CGP_OK, e);
        CHECK_STATUS(cgp_deformer_basis(cgp_face_deformer(back), W2, &e), CGP_OK, e);
        CHECK(memcmp(W1, W2, sizeof W1) == 0);
        CHECK_STATUS(cgp_face_check_mesh(back, FX_NV, Vrest, n_faces, faces, mverts, &e), CGP_OK, e);
        CHECK_STATUS(cgp_face_check_style(back, style, &e), CGP_OK, e);
        free(v1);
        free(v2);
        cgp_constraints_destroy(c);
        cgp_editor_destroy(em);
        cgp_editor_destroy(ef);
        cgp_face_destroy(face);
        cgp_face_destroy(back);
    }
}

TEST(face_file_checks) {
    cgp_error e;
    cgp_face *face = NULL, *back = NULL;
    CHECK_STATUS(cgp_face_create(FX_NV, Vrest, n_faces, faces, FX_M, mverts, NULL, NULL, &face, &e), CGP_OK, e);
    char path[] = "/tmp/cgp_test_face_XXXXXX";
    int fd = mkstemp(path);
    CHECK(fd >= 0);
    close(fd);
    CHECK_STATUS(cgp_face_save(face, path, &e), CGP_OK, e);
    CHECK_STATUS(cgp_face_load(path, NULL, &back, &e), CGP_OK, e);
    CHECK(cgp_face_n_faces(back) == n_faces && cgp_face_n_markers(back) == FX_M && cgp_face_n_vertices(back) == FX_NV);
    CHECK(strcmp(cgp_face_layout_json(back), "") == 0);
    cgp_face_destroy(back);
    back = NULL;
    unlink(path);
    CHECK_STATUS(cgp_face_load(path, NULL, &back, &e), CGP_ERR_IO, e);
    CHECK(strstr(e.msg, path) != NULL);
    CHECK_STATUS(cgp_face_save(face, "/nonexistent-dir/x.cgpf", &e), CGP_ERR_IO, e);
    /* every single-byte change of a file is refused (CRC), and every truncation */
    unsigned char *bytes = NULL;
    size_t size = 0;
    CHECK_STATUS(cgp_face_save_memory(face, &bytes, &size, &e), CGP_OK, e);
    int refused = 1;
    for (size_t i = 0; i < size; i += 97) {
        bytes[i] ^= 0x10;
        refused &= cgp_face_load_memory(bytes, size, NULL, &back, &e) != CGP_OK && back == NULL;
        bytes[i] ^= 0x10;
    }
    for (size_t n = 0; n < size; n += 101) refused &= cgp_face_load_memory(bytes, n, NULL, &back, &e) != CGP_OK;
    CHECK(refused);
    CHECK_STATUS(cgp_face_load_memory(NULL, 0, NULL, &back, &e), CGP_ERR_INVALID_ARG, e);
    cgp_face_free_buffer(face, bytes);
    /* a mesh that is not the face's */
    static double V2[FX_NV * 3];
    memcpy(V2, Vrest, sizeof V2);
    V2[3 * 50 + 2] += 1e-12;
    CHECK_STATUS(cgp_face_check_mesh(face, FX_NV, V2, n_faces, faces, mverts, &e), CGP_ERR_INVALID_ARG, e);
    CHECK(strstr(e.msg, "vertex 50") != NULL);
    CHECK_STATUS(cgp_face_check_mesh(face, FX_NV, Vrest, n_faces - 1, faces, mverts, &e), CGP_ERR_INVALID_ARG, e);
    /* a face for another layout */
    cgp_face *other = NULL;
    cgp_editor *ed = NULL;
    CHECK_STATUS(cgp_face_create(FX_NV, Vrest, n_faces, faces, FX_M, mverts, "{\"m\": 13}", NULL, &other, &e), CGP_OK, e);
    CHECK_STATUS(cgp_editor_create_face(style, other, NULL, NULL, &ed, &e), CGP_ERR_INVALID_ARG, e);
    CHECK(ed == NULL);
    cgp_face_destroy(other);
    CHECK_STATUS(cgp_face_create(FX_NV, Vrest, n_faces, faces, FX_M - 2, mverts, NULL, NULL, &other, &e), CGP_OK, e);
    CHECK_STATUS(cgp_editor_create_face(style, other, NULL, NULL, &ed, &e), CGP_ERR_INVALID_ARG, e);
    cgp_face_destroy(other);
    /* solve mode carries no basis */
    cgp_deformer_opts so = cgp_deformer_opts_default();
    so.mode = CGP_DEFORMER_MODE_SOLVE;
    CHECK_STATUS(cgp_face_create(FX_NV, Vrest, n_faces, faces, FX_M, mverts, NULL, &so, &other, &e), CGP_ERR_INVALID_ARG, e);
    cgp_deformer_opts bad;
    memset(&bad, 0, sizeof bad);
    CHECK_STATUS(cgp_face_create(FX_NV, Vrest, n_faces, faces, FX_M, mverts, NULL, &bad, &other, &e),
                 CGP_ERR_UNINITIALIZED_OPTS, e);
    CHECK_STATUS(cgp_editor_create_face(style, NULL, NULL, NULL, &ed, &e), CGP_ERR_INVALID_ARG, e);
    cgp_face_destroy(face);
}

/* One face serves every style of its marker layout: only the "layout" members of the JSON texts are compared
 * (a style's JSON also holds its edited frames and region names); another layout is refused; texts that are
 * not one well-formed object are compared whole. */
static cgp_status check_pair(const char *face_json, const char *style_json, cgp_error *e) {
    cgp_face *f = NULL;
    cgp_style *s = NULL;
    cgp_status st = cgp_face_create(FX_NV, Vrest, n_faces, faces, FX_M, mverts, face_json, NULL, &f, e);
    if (st == CGP_OK) st = cgp_style_create(model, gp, FX_M, markers, style_json, 30.0, NULL, &s, e);
    if (st == CGP_OK) {
        cgp_editor *ed = NULL;
        st = cgp_editor_create_face(s, f, NULL, NULL, &ed, e);
        if ((st == CGP_OK) != (ed != NULL)) st = CGP_ERR_INTERNAL;
        cgp_editor_destroy(ed);
    }
    cgp_style_destroy(s);
    cgp_face_destroy(f);
    return st;
}

TEST(face_matches_every_style_of_its_layout) {
    cgp_error e;
    const char *a = "{\"layout\": {\"name\": \"rig12\", \"markers\": [\"a\", \"b\"]}, \"edited_frames\": [0, 8], "
                    "\"region_names\": [\"mouth\", \"eyes\"]}";
    const char *b = "{\"layout\": {\"name\": \"rig12\", \"markers\": [\"a\", \"b\"]}, \"edited_frames\": [3, 5, 40], "
                    "\"region_names\": [\"r0\", \"r1\", \"r2\"], \"units\": \"cm\"}";
    const char *other = "{\"layout\": {\"name\": \"rig12\", \"markers\": [\"a\", \"c\"]}, \"edited_frames\": [0, 8], "
                        "\"region_names\": [\"mouth\", \"eyes\"]}";
    CHECK_STATUS(check_pair(a, a, &e), CGP_OK, e);
    CHECK_STATUS(check_pair(a, b, &e), CGP_OK, e);
    CHECK_STATUS(check_pair(b, a, &e), CGP_OK, e);
    CHECK_STATUS(check_pair("{\"layout\": {\"name\": \"rig12\", \"markers\": [\"a\", \"b\"]}}", b, &e), CGP_OK, e);
    CHECK_STATUS(check_pair(a, other, &e), CGP_ERR_INVALID_ARG, e);
    CHECK(strstr(e.msg, "marker layout differs from the style's") != NULL);
    /* braces, brackets and escaped quotes inside strings are not structure */
    const char *tricky = "{\"region_names\": [\"}{\\\"layout\\\": 1\"], \"layout\": {\"n\": \"x}\\\"]\"}}";
    CHECK_STATUS(check_pair(tricky, "{\"layout\": {\"n\": \"x}\\\"]\"}, \"edited_frames\": []}", &e), CGP_OK, e);
    CHECK_STATUS(check_pair(tricky, "{\"layout\": {\"n\": \"x}\"}}", &e), CGP_ERR_INVALID_ARG, e);
    /* hostile texts: compared whole (equal: accepted; different: refused), never read past their end */
    const char *hostile[] = {"{\"layout\": {\"n\": 1}", "{\"layout\": \"unterminated}", "{\"layout\": {\"n\": 1}} x",
                             "{\"layout\": 1, \"layout\": 2}", "{\"layout\" {\"n\": 1}}", "[\"layout\", 1]",
                             "{\"layout\": [1}]}", "{\"layout\": }", "{\"layout\": 1,}", "\"layout\"", "{"};
    for (size_t i = 0; i < sizeof hostile / sizeof *hostile; ++i) {
        CHECK_STATUS(check_pair(hostile[i], hostile[i], &e), CGP_OK, e);
        CHECK_STATUS(check_pair(hostile[i], a, &e), CGP_ERR_INVALID_ARG, e);
        CHECK_STATUS(check_pair(a, hostile[i], &e), CGP_ERR_INVALID_ARG, e);
    }
    /* nesting deeper than the scanner follows: whole-text comparison; within it: the member */
    static char deep[2 * 200 + 64], deep2[2 * 200 + 64];
    for (int depth = 10; depth <= 200; depth += 190) {
        size_t n = 0;
        n += (size_t)sprintf(deep + n, "{\"layout\": ");
        for (int k = 0; k < depth; ++k) deep[n++] = '[';
        for (int k = 0; k < depth; ++k) deep[n++] = ']';
        sprintf(deep + n, ", \"edited_frames\": [1]}");
        memcpy(deep2, deep, sizeof deep);
        char *tail = strstr(deep2, "[1]");
        tail[1] = '2';
        CHECK_STATUS(check_pair(deep, deep, &e), CGP_OK, e);
        CHECK_STATUS(check_pair(deep, deep2, &e), depth <= CGP_JSON_MAX_DEPTH ? CGP_OK : CGP_ERR_INVALID_ARG, e);
    }
}

/* Unit-free: the face of the mesh in another unit deforms to the same shape in that unit. */
TEST(face_unit_free) {
    cgp_error e;
    static double H[FX_M * 3], out1[FX_NV * 3], outs[FX_NV * 3], Vs[FX_NV * 3], Hs[FX_M * 3];
    for (int i = 0; i < FX_M; ++i)
        for (int c = 0; c < 3; ++c) H[3 * i + c] = Vrest[3 * mverts[i] + c] + 0.1 * sin(i + 2.0 * c);
    cgp_deformer_opts o = cgp_deformer_opts_default();
    o.precision = CGP_DEFORMER_FLOAT64;
    cgp_face *f1 = NULL;
    CHECK_STATUS(cgp_face_create(FX_NV, Vrest, n_faces, faces, FX_M, mverts, NULL, &o, &f1, &e), CGP_OK, e);
    CHECK_STATUS(cgp_deformer_deform(cgp_face_deformer(f1), H, out1, &e), CGP_OK, e);
    const double scales[2] = {1e-3, 1e3};
    for (int k = 0; k < 2; ++k) {
        const double s = scales[k];
        for (int i = 0; i < FX_NV * 3; ++i) Vs[i] = s * Vrest[i];
        for (int i = 0; i < FX_M * 3; ++i) Hs[i] = s * H[i];
        cgp_face *fs = NULL;
        CHECK_STATUS(cgp_face_create(FX_NV, Vs, n_faces, faces, FX_M, mverts, NULL, &o, &fs, &e), CGP_OK, e);
        CHECK_STATUS(cgp_deformer_deform(cgp_face_deformer(fs), Hs, outs, &e), CGP_OK, e);
        for (int i = 0; i < FX_NV * 3; ++i) CHECK(fabs(outs[i] / s - out1[i]) <= 1e-9 * fmax(1.0, fabs(out1[i])));
        cgp_face_destroy(fs);
    }
    cgp_face_destroy(f1);
}

/* Attack pass 11: an editor made on a face ran its sequence meshes (step 8, the deformer's batch) on libcgp's own
 * threads, not on opts.parallel_for, which cgp.h says is "also given to the deformer": the shared deformer kept
 * the face's (zero) executor. The mesh step now goes through the caller's executor as it does for an editor on
 * the rest mesh, with the same bits. */
TEST(face_editor_mesh_step_uses_the_callers_executor) {
    enum { GN = 40 }; /* a mesh big enough for the batch to split over lanes */
    mesh g = make_grid(GN, GN, 11);
    int64_t mv[FX_M];
    for (int i = 0; i < FX_M; ++i) mv[i] = 131 * i + 7;
    cgp_error e;
    cgp_face *face = NULL;
    CHECK_STATUS(cgp_face_create(g.n, g.V, g.m, g.F, FX_M, mv, "{\"m\": 12}", NULL, &face, &e), CGP_OK, e);
    static double m1[FX_F * FX_M * 3], v1[FX_F * GN * GN * 3], m2[FX_F * FX_M * 3], v2[FX_F * GN * GN * 3];
    long mesh_calls[2] = {0, 0};
    for (int on_face = 0; face && on_face < 2; ++on_face) {
        counted_pf p = {0};
        cgp_editor_opts o = cgp_editor_opts_default();
        o.vertex_type = CGP_VERTEX_F64;
        o.threads = 2;
        o.parallel_for.run = counted_pf_run;
        o.parallel_for.user = &p;
        cgp_editor *ed = NULL;
        if (on_face) CHECK_STATUS(cgp_editor_create_face(style, face, NULL, &o, &ed, &e), CGP_OK, e);
        else CHECK_STATUS(cgp_editor_create(style, g.n, g.V, g.m, g.F, mv, NULL, &o, &ed, &e), CGP_OK, e);
        if (!ed) continue;
        CHECK_STATUS(cgp_editor_edit_sequence(ed, 0, FX_F, markers, on_face ? m2 : m1, NULL, NULL, NULL, 2, &e), CGP_OK, e);
        const long markers_only = p.calls;
        CHECK_STATUS(cgp_editor_edit_sequence(ed, 0, FX_F, markers, on_face ? m2 : m1, on_face ? v2 : v1, NULL, NULL,
                                              2, &e), CGP_OK, e);
        mesh_calls[on_face] = p.calls - 2 * markers_only;
        cgp_editor_destroy(ed);
    }
    CHECK(mesh_calls[0] > 0 && mesh_calls[1] == mesh_calls[0]);
    CHECK(memcmp(m1, m2, sizeof m1) == 0 && memcmp(v1, v2, sizeof v1) == 0);
    cgp_face_destroy(face);
    free(g.V);
    free(g.F);
}

int main(void) {
    make_style();
    RUN(svd3);
    RUN(face_editor_equals_mesh_editor);
    RUN(face_file_checks);
    RUN(face_matches_every_style_of_its_layout);
    RUN(face_unit_free);
    RUN(face_editor_mesh_step_uses_the_callers_executor);
    cgp_style_destroy(style);
    cgp_gp_destroy(gp);
    cgp_region_model_destroy(model);
    return test_summary();
}
