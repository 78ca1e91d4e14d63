/* Per-frame latency of the C editor (cgp_editor_edit_frame, mesh included) on a style and sequence written
 * by bench/bench_editor.py (files in the examples/embed format):
 *   bench_editor STYLE MARKERS MESH
 * Cases: no constraint; 3 constraints (KeepSpeech, distance of markers 10-20 at 1.1x the input's, marker 5
 * at its frame-0 position + (0, 0.5, 0)); float64 and float32 vertices. One editor thread (an engine's frame
 * thread); every frame of the sequence timed over REPS passes. Prints median and p99 per case; the Python
 * peer's figure and the ratio are printed by bench_editor.py, which runs this binary in the same run.
 * Without arguments it prints how to run it and exits 0. */
#define _POSIX_C_SOURCE 200809L
#include "bench_common.h"
#include "cgp/cgp.h"

#include <stdint.h>
#include <stdio.h>
#include <string.h>

#define REPS 3

static int read_file(const char *path, const char *magic, uint32_t h[3], unsigned char **body, size_t *n) {
    FILE *f = fopen(path, "rb");
    if (!f) return 0;
    fseek(f, 0, SEEK_END);
    long size = ftell(f);
    fseek(f, 0, SEEK_SET);
    unsigned char *buf = malloc((size_t)size);
    int ok = buf && fread(buf, 1, (size_t)size, f) == (size_t)size && size >= 16 && memcmp(buf, magic, 4) == 0;
    fclose(f);
    if (!ok) {
        free(buf);
        return 0;
    }
    memcpy(h, buf + 4, 12);
    *body = buf;
    *n = (size_t)size;
    return 1;
}

int main(int argc, char **argv) {
    if (argc != 4) {
        printf("bench_editor: driven by bench/bench_editor.py (writes the style and sequence, then runs "
               "`bench_editor STYLE MARKERS MESH` and prints the Python peer)\n");
        return 0;
    }
    cgp_error err;
    cgp_style *style = NULL;
    if (cgp_style_load(argv[1], NULL, &style, &err) != CGP_OK) {
        fprintf(stderr, "bench_editor: %s\n", err.msg);
        return 1;
    }
    uint32_t hm[3], hr[3];
    unsigned char *mb = NULL, *rb = NULL;
    size_t mn, rn;
    if (!read_file(argv[2], "CGPM", hm, &mb, &mn) || !read_file(argv[3], "CGPR", hr, &rb, &rn) || hm[2] != 0) {
        fprintf(stderr, "bench_editor: cannot read %s / %s\n", argv[2], argv[3]);
        return 1;
    }
    size_t F = hm[0], M = hm[1], n = hr[0], nf = hr[1];
    const double *markers = (const double *)(mb + 16);
    const double *V = (const double *)(rb + 16);
    const int64_t *faces = (const int64_t *)(rb + 16 + n * 3 * sizeof(double));
    const int64_t *mv = faces + nf * 3;
    double *out_m = malloc(M * 3 * sizeof *out_m), *out_v = malloc(n * 3 * sizeof *out_v);
    float *out_f = malloc(n * 3 * sizeof *out_f);
    double *t = malloc(F * REPS * sizeof *t);
    cgp_constraints *c3 = NULL;
    cgp_constraints_create(NULL, &c3, &err);
    double target[3] = {markers[5 * 3], markers[5 * 3 + 1] + 0.5, markers[5 * 3 + 2]};
    cgp_constraints_add_keep_speech(c3, NULL, &err);
    cgp_constraints_add_marker_distance(c3, 10, 20, 1.1, CGP_DISTANCE_RELATIVE, NULL, &err);
    cgp_constraints_add_marker_position(c3, 5, target, NULL, &err);
    for (int f32 = 0; f32 <= 1; ++f32) {
        cgp_editor_opts o = cgp_editor_opts_default();
        o.threads = 1;
        o.vertex_type = f32 ? CGP_VERTEX_F32 : CGP_VERTEX_F64;
        cgp_editor *ed = NULL;
        double t0 = bench_now_us();
        if (cgp_editor_create(style, n, V, nf, faces, mv, NULL, &o, &ed, &err) != CGP_OK) {
            fprintf(stderr, "bench_editor: %s\n", err.msg);
            return 1;
        }
        double create_ms = 1e-3 * (bench_now_us() - t0);
        for (int nc = 0; nc <= 3; nc += 3) {
            if (cgp_editor_set_constraints(ed, nc ? c3 : NULL, &err) != CGP_OK) {
                fprintf(stderr, "bench_editor: %s\n", err.msg);
                return 1;
            }
            void *vo = f32 ? (void *)out_f : (void *)out_v;
            for (size_t i = 0; i < 20; ++i) /* warm-up */
                cgp_editor_edit_frame(ed, (int64_t)i, markers + i * M * 3, out_m, vo, NULL, NULL, &err);
            size_t k = 0;
            for (int r = 0; r < REPS; ++r)
                for (size_t i = 0; i < F; ++i) {
                    double a = bench_now_us();
                    cgp_status st = cgp_editor_edit_frame(ed, (int64_t)i, markers + i * M * 3, out_m, vo, NULL, NULL,
                                                          &err);
                    t[k++] = bench_now_us() - a;
                    if (st != CGP_OK) {
                        fprintf(stderr, "bench_editor: frame %zu: %s\n", i, err.msg);
                        return 1;
                    }
                }
            bench_stats s = bench_summarise(t, k);
            printf("editor frame  %d constraints  mesh %zu vertices %s  median %.3f ms  p99 %.3f ms  (create %.0f ms)\n",
                   nc, n, f32 ? "float32" : "float64", 1e-3 * s.median, 1e-3 * s.p99, create_ms);
        }
        /* The whole sequence at once (edit_sequence, 2 threads), no constraint and 3. */
        cgp_editor_destroy(ed);
    }
    {
        cgp_editor_opts o = cgp_editor_opts_default();
        o.threads = 2;
        cgp_editor *ed = NULL;
        cgp_editor_create(style, n, V, nf, faces, mv, NULL, &o, &ed, &err);
        double *all_m = malloc(F * M * 3 * sizeof *all_m), *all_v = malloc(F * n * 3 * sizeof *all_v);
        for (int nc = 0; nc <= 3; nc += 3) {
            cgp_editor_set_constraints(ed, nc ? c3 : NULL, &err);
            double ts[5];
            for (int r = 0; r < 5; ++r) {
                double a = bench_now_us();
                if (cgp_editor_edit_sequence(ed, 0, F, markers, all_m, all_v, NULL, NULL, 2, &err) != CGP_OK) {
                    fprintf(stderr, "bench_editor: %s\n", err.msg);
                    return 1;
                }
                ts[r] = bench_now_us() - a;
            }
            bench_stats s = bench_summarise(ts, 5);
            printf("editor sequence  %d constraints  %zu frames, mesh, 2 threads  median %.1f ms  p99 %.1f ms\n", nc, F,
                   1e-3 * s.median, 1e-3 * s.p99);
        }
        free(all_m);
        free(all_v);
        cgp_editor_destroy(ed);
    }
    cgp_constraints_destroy(c3);
    cgp_style_destroy(style);
    free(mb);
    free(rb);
    free(out_m);
    free(out_v);
    free(out_f);
    free(t);
    return 0;
}
