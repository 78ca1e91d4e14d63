/* The native peer of bench/bench_wasm.mjs (the WebAssembly module under node): the same per-frame loop on the
 * same style and sequence, markers only, one thread (files written by bench/bench_wasm.py, which runs both in
 * the same run and prints the ratio), linked to the engine runtime (libcgp_runtime) the module is built from:
 *   bench_wasm STYLE MARKERS [FACE]
 * Prints "frame median/p99" of cgp_editor_edit_frame over every frame of REPS passes, and "sequence
 * median/p99" of cgp_editor_edit_sequence over all frames; with a face file, the same with the mesh
 * (float32 vertices, as the page and engines take them). Without arguments it says how to run it. */
#define _POSIX_C_SOURCE 200809L
#include "bench_common.h"
#include "cgp/cgp.h"

#include <stdint.h>
#include <stdio.h>
#include <string.h>

#define REPS 5
#define SEQ_REPS 7

static unsigned char *read_all(const char *path, size_t *n) {
    FILE *f = fopen(path, "rb");
    if (!f) return NULL;
    fseek(f, 0, SEEK_END);
    long size = ftell(f);
    fseek(f, 0, SEEK_SET);
    unsigned char *buf = size > 0 ? malloc((size_t)size) : NULL;
    if (buf && fread(buf, 1, (size_t)size, f) != (size_t)size) {
        free(buf);
        buf = NULL;
    }
    fclose(f);
    *n = (size_t)size;
    return buf;
}

int main(int argc, char **argv) {
    if (argc != 3 && argc != 4 && argc != 7) {
        printf("bench_wasm: driven by bench/bench_wasm.py (`bench_wasm STYLE MARKERS [FACE [X Y Z]]`, the native "
               "peer of the WebAssembly module; X Y Z: marker 44's target of the 3-constraint case)\n");
        return 0;
    }
    cgp_error err;
    size_t sn = 0, mn = 0;
    unsigned char *sb = read_all(argv[1], &sn), *mb = read_all(argv[2], &mn);
    uint32_t h[3];
    if (!sb || !mb || mn < 16 || memcmp(mb, "CGPM", 4) != 0) {
        fprintf(stderr, "bench_wasm: cannot read %s / %s\n", argv[1], argv[2]);
        return 1;
    }
    memcpy(h, mb + 4, 12);
    size_t F = h[0], M = h[1];
    const double *markers = (const double *)(mb + 16) + (h[2] ? M * 3 : 0);
    cgp_style *style = NULL;
    cgp_face *face = NULL;
    if (cgp_style_load_memory(sb, sn, NULL, &style, &err) != CGP_OK ||
        (argc >= 4 && cgp_face_load(argv[3], NULL, &face, &err) != CGP_OK)) {
        fprintf(stderr, "bench_wasm: %s\n", err.msg);
        return 1;
    }
    double *out = malloc(F * M * 3 * sizeof *out), *conf = malloc(F * sizeof *conf);
    double *t = malloc(F * REPS * sizeof *t);
    /* bench_runtime's 3 constraints (a marker position, a relative distance, KeepSpeech), the target given by
     * bench_wasm.py so that both sides solve the same problem (bench_wasm.mjs builds the same list) */
    cgp_constraints *c3 = NULL;
    if (argc == 7) {
        cgp_constraint_params p = cgp_constraint_params_default();
        double target[3] = {strtod(argv[4], NULL), strtod(argv[5], NULL), strtod(argv[6], NULL)};
        if (cgp_constraints_create(NULL, &c3, &err) != CGP_OK ||
            cgp_constraints_add_marker_position(c3, 44, target, &p, &err) != CGP_OK ||
            cgp_constraints_add_marker_distance(c3, 3, 77, 1.1, CGP_DISTANCE_RELATIVE, &p, &err) != CGP_OK ||
            cgp_constraints_add_keep_speech(c3, &p, &err) != CGP_OK) {
            fprintf(stderr, "bench_wasm: %s\n", err.msg);
            return 1;
        }
    }
    /* cases: markers only, markers with the 3 constraints (argc 7), the mesh (a face file) */
    for (int kase = 0; kase < 3; ++kase) {
        const int with_mesh = kase == 2;
        if ((kase == 1 && !c3) || (with_mesh && !face)) continue;
        cgp_editor_opts o = cgp_editor_opts_default();
        o.threads = 1;
        o.vertex_type = CGP_VERTEX_F32;
        cgp_editor *ed = NULL;
        cgp_status st = with_mesh ? cgp_editor_create_face(style, face, NULL, &o, &ed, &err)
                                  : cgp_editor_create(style, 0, NULL, 0, NULL, NULL, NULL, &o, &ed, &err);
        if (st == CGP_OK && kase == 1) st = cgp_editor_set_constraints(ed, c3, &err);
        if (st != CGP_OK) {
            fprintf(stderr, "bench_wasm: %s\n", err.msg);
            return 1;
        }
        size_t n = cgp_editor_n_vertices(ed);
        float *verts = with_mesh ? malloc(F * n * 3 * sizeof *verts) : NULL;
        const char *label = with_mesh ? "mesh float32" : kase == 1 ? "markers 3c" : "markers only";
        for (size_t i = 0; i < 20 && i < F; ++i) /* warm-up */
            cgp_editor_edit_frame(ed, (int64_t)i, markers + i * M * 3, out, verts, conf, NULL, &err);
        size_t k = 0;
        for (int r = 0; r < REPS; ++r)
            for (size_t i = 0; i < F; ++i) {
                double a = bench_now_us();
                st = cgp_editor_edit_frame(ed, (int64_t)i, markers + i * M * 3, out + i * M * 3,
                                           verts ? verts + i * n * 3 : NULL, conf + i, NULL, &err);
                t[k++] = bench_now_us() - a;
                if (st != CGP_OK) {
                    fprintf(stderr, "bench_wasm: frame %zu: %s\n", i, err.msg);
                    return 1;
                }
            }
        bench_stats s = bench_summarise(t, k);
        printf("native frame  %s  median %.4f ms  p99 %.4f ms\n", label, 1e-3 * s.median, 1e-3 * s.p99);
        double ts[SEQ_REPS];
        for (int r = 0; r < SEQ_REPS; ++r) {
            double a = bench_now_us();
            if (cgp_editor_edit_sequence(ed, 0, F, markers, out, verts, conf, NULL, 1, &err) != CGP_OK) {
                fprintf(stderr, "bench_wasm: %s\n", err.msg);
                return 1;
            }
            ts[r] = bench_now_us() - a;
        }
        s = bench_summarise(ts, SEQ_REPS);
        printf("native sequence  %s  %zu frames  median %.3f ms  p99 %.3f ms\n", label, F, 1e-3 * s.median,
               1e-3 * s.p99);
        cgp_editor_destroy(ed);
        free(verts);
    }
    cgp_constraints_destroy(c3);
    cgp_face_destroy(face);
    cgp_style_destroy(style);
    free(sb);
    free(mb);
    free(out);
    free(conf);
    free(t);
    return 0;
}
