/* The engine runtime against the full library, per frame: built twice from this file, bench_runtime
 * (libcgp_runtime) and bench_runtime_full (libcgp, with CGP_BENCH_FULL). `bench_runtime_full make DIR` fits
 * a style on 90 markers and makes the face of a 10k-vertex sheet (100 x 100 grid, float32 basis); `run DIR
 * FRAMES` on either binary loads them (style from memory, face from its file) and prints the per-frame
 * times of cgp_editor_edit_frame, one per line: "case us us ..." (bench/bench_runtime.py alternates both
 * binaries in one run and prints medians, p99 and the ratios). Cases: markers without constraints, with 3
 * constraints, the weights path (a 20-shape rig), 3 constraints with the float32 mesh, and the mesh alone. */
#define _POSIX_C_SOURCE 200809L
#include "cgp/cgp.h"
#include "bench_common.h"

#include <math.h>
#include <stdio.h>
#include <string.h>

enum { M = 90, GW = 100, NV = GW * GW, KS = 20, NE = 12, FTRAIN = 240 };

static void performance(int frames, double *m) {
    for (int f = 0; f < frames; ++f)
        for (int i = 0; i < M; ++i) {
            const int r = 10 + 9 * (i / 10), c = 5 + 10 * (i % 10); /* the marker's vertex on the grid */
            const double base[3] = {c, r, 0.1 * sin(r + c)};
            for (int k = 0; k < 3; ++k)
                m[((size_t)f * M + i) * 3 + k] = base[k] + 0.8 * sin(0.07 * f * (1 + i % 4) + k + 0.3 * i) +
                                                0.3 * cos(0.013 * f * (k + 1) + i);
        }
}

static void marker_vertices(int64_t *mv) {
    for (int i = 0; i < M; ++i) mv[i] = (int64_t)(10 + 9 * (i / 10)) * GW + 5 + 10 * (i % 10);
}

static int read_all(const char *path, unsigned char **data, size_t *size) {
    FILE *f = fopen(path, "rb");
    if (!f) return 1;
    fseek(f, 0, SEEK_END);
    long n = ftell(f);
    fseek(f, 0, SEEK_SET);
    *data = malloc((size_t)n);
    int bad = !*data || fread(*data, 1, (size_t)n, f) != (size_t)n;
    fclose(f);
    *size = (size_t)n;
    return bad;
}

#ifdef CGP_BENCH_FULL
static int make(const char *dir) {
    static double m[FTRAIN * M * 3], V[NV * 3], before[NE * M * 3], after[NE * M * 3], S[NE * 512], T[NE * 512];
    static int64_t Fc[2 * (GW - 1) * (GW - 1) * 3], regions[M], mv[M];
    performance(FTRAIN, m);
    for (int i = 0; i < M; ++i) regions[i] = i / 15; /* 6 regions */
    cgp_error e;
    cgp_region_model *model = NULL;
    cgp_gp *gp = NULL;
    cgp_style *style = NULL;
    cgp_face *face = NULL;
    size_t d = 0, nf = 0;
    if (cgp_region_model_fit(m, FTRAIN, M, regions, 6, NULL, &model, &e) != CGP_OK) goto fail;
    cgp_region_model_shape(model, NULL, NULL, &d, &e);
    for (int k = 0; k < NE; ++k)
        for (int j = 0; j < M * 3; ++j) {
            before[k * M * 3 + j] = m[(k * 20) * M * 3 + j];
            after[k * M * 3 + j] = before[k * M * 3 + j] + 0.15 * sin(0.37 * j + k);
        }
    if (cgp_region_model_encode(model, before, NE, M, S, 1, &e) != CGP_OK ||
        cgp_region_model_encode(model, after, NE, M, T, 1, &e) != CGP_OK || cgp_gp_create(NULL, &gp, &e) != CGP_OK ||
        cgp_gp_fit(gp, NE, d, S, d, T, NULL, 1, &e) != CGP_OK ||
        cgp_style_create(model, gp, M, m, "{}", 30.0, NULL, &style, &e) != CGP_OK)
        goto fail;
    for (int r = 0; r < GW; ++r)
        for (int c = 0; c < GW; ++c) {
            double *v = V + 3 * (r * GW + c);
            v[0] = c, v[1] = r, v[2] = 0.1 * sin(r + c);
        }
    for (int r = 0; r + 1 < GW; ++r)
        for (int c = 0; c + 1 < GW; ++c) {
            int64_t a = r * GW + c, b = a + 1, cc = a + GW, dd = cc + 1, *t = Fc + 3 * nf;
            t[0] = a, t[1] = b, t[2] = dd, t[3] = a, t[4] = dd, t[5] = cc;
            nf += 2;
        }
    marker_vertices(mv);
    if (cgp_face_create(NV, V, nf, Fc, M, mv, "{}", NULL, &face, &e) != CGP_OK) goto fail;
    char path[4096];
    snprintf(path, sizeof path, "%s/style.cgps", dir);
    if (cgp_style_save(style, path, &e) != CGP_OK) goto fail;
    snprintf(path, sizeof path, "%s/face.cgpf", dir);
    if (cgp_face_save(face, path, &e) != CGP_OK) goto fail;
    cgp_face_destroy(face);
    cgp_style_destroy(style);
    cgp_gp_destroy(gp);
    cgp_region_model_destroy(model);
    return 0;
fail:
    fprintf(stderr, "bench_runtime make: %s\n", e.msg);
    return 1;
}
#endif

static int run(const char *dir, int frames) {
    char path[4096];
    unsigned char *bytes = NULL;
    size_t size = 0;
    snprintf(path, sizeof path, "%s/style.cgps", dir);
    if (read_all(path, &bytes, &size)) {
        fprintf(stderr, "bench_runtime: cannot read %s (run bench_runtime_full make %s first)\n", path, dir);
        return 1;
    }
    cgp_error e;
    cgp_style *style = NULL;
    cgp_face *face = NULL;
    cgp_editor *ed = NULL;
    cgp_constraints *c = NULL;
    cgp_rig *rig = NULL;
    snprintf(path, sizeof path, "%s/face.cgpf", dir);
    if (cgp_style_load_memory(bytes, size, NULL, &style, &e) != CGP_OK || cgp_face_load(path, NULL, &face, &e) != CGP_OK)
        goto fail;
    cgp_editor_opts o = cgp_editor_opts_default();
    o.vertex_type = CGP_VERTEX_F32;
    o.threads = 1;
    if (cgp_editor_create_face(style, face, NULL, &o, &ed, &e) != CGP_OK) goto fail;
    const int have = frames > FTRAIN ? frames : FTRAIN; /* the rig's shapes come from frames up to 212 */
    double *m = malloc((size_t)have * M * 3 * sizeof *m), out[M * 3], conf, D[KS * M * 3];
    double *W = malloc((size_t)frames * KS * sizeof *W), wout[KS];
    float *verts = malloc((size_t)NV * 3 * sizeof *verts);
    double *t = malloc((size_t)frames * sizeof *t);
    performance(have, m);
    cgp_constraint_params p = cgp_constraint_params_default();
    double target[3] = {m[3 * 44] + 0.3, m[3 * 44 + 1], m[3 * 44 + 2] - 0.2};
    if (cgp_constraints_create(NULL, &c, &e) != CGP_OK || cgp_constraints_add_marker_position(c, 44, target, &p, &e) ||
        cgp_constraints_add_marker_distance(c, 3, 77, 1.1, CGP_DISTANCE_RELATIVE, &p, &e) ||
        cgp_constraints_add_keep_speech(c, &p, &e))
        goto fail;
    for (int k = 0; k < KS; ++k)
        for (int j = 0; j < M * 3; ++j) D[k * M * 3 + j] = m[(size_t)(11 * k + 3) * M * 3 + j] - m[j];
    for (int f = 0; f < frames; ++f)
        for (int k = 0; k < KS; ++k) W[f * KS + k] = 0.5 + 0.45 * sin(0.05 * f + k);
    if (cgp_rig_create(KS, M, D, m, NULL, NULL, NULL, &rig, &e) != CGP_OK) goto fail;
    const char *names[5] = {"markers", "markers_3c", "weights", "mesh_3c", "mesh"};
    for (int cs = 0; cs < 5; ++cs) {
        if (cgp_editor_set_constraints(ed, cs == 1 || cs == 3 ? c : NULL, &e) != CGP_OK ||
            cgp_editor_set_rig(ed, cs == 2 ? rig : NULL, NULL, &e) != CGP_OK)
            goto fail;
        for (int f = 0; f < frames; ++f) {
            const double t0 = bench_now_us();
            cgp_status st;
            if (cs == 2)
                st = cgp_editor_edit_frame_weights(ed, f, W + f * KS, wout, NULL, NULL, &conf, NULL, NULL, &e);
            else
                st = cgp_editor_edit_frame(ed, f, m + (size_t)f * M * 3, out, cs >= 3 ? verts : NULL, &conf, NULL, &e);
            t[f] = bench_now_us() - t0;
            if (st != CGP_OK) goto fail;
        }
        printf("%s", names[cs]);
        for (int f = 0; f < frames; ++f) printf(" %.3f", t[f]);
        printf("\n");
    }
    cgp_editor_destroy(ed);
    cgp_constraints_destroy(c);
    cgp_rig_destroy(rig);
    cgp_face_destroy(face);
    cgp_style_destroy(style);
    free(bytes), free(m), free(W), free(verts), free(t);
    return 0;
fail:
    fprintf(stderr, "bench_runtime run: %s\n", e.msg);
    return 1;
}

int main(int argc, char **argv) {
#ifdef CGP_BENCH_FULL
    if (argc == 3 && strcmp(argv[1], "make") == 0) return make(argv[2]);
#endif
    if (argc == 4 && strcmp(argv[1], "run") == 0) return run(argv[2], atoi(argv[3]) > 0 ? atoi(argv[3]) : 500);
    fprintf(stderr, "usage: %s run DIR FRAMES%s\n", argv[0],
#ifdef CGP_BENCH_FULL
            " | make DIR"
#else
            ""
#endif
    );
    return 2;
}
