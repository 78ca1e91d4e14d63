/* Embedding libcgp in an engine: only <cgp/cgp.h> and the installed library.
 *
 *   embed_example                                    version check only
 *   embed_example STYLE MARKERS MESH OUT [--keep-speech-motion] [--key-frames] [--guard=on|off]
 *                                                    edit a sequence frame by frame (optionally keeping the
 *                                                    lips' motion: KeepSpeech shifted by the style's mean edit;
 *                                                    keeping the style's own key frames exactly, for the
 *                                                    sequence it was learnt on; overriding the style's guard)
 *   embed_example STYLE WEIGHTS MESH OUT --rig=RIG [flags as above]
 *                                                    a face driven by morph-target weights: weights in, edited
 *                                                    weights out (cgp_editor_set_rig +
 *                                                    cgp_editor_edit_frame_weights, no allocation per frame)
 *
 * STYLE: a style file saved from Python (cgp.StyleModel.save). Input files are raw little-endian binaries
 * (written by tests/python/test_embed.py's helper):
 *   MARKERS: "CGPM" u32 frames F, u32 markers M, u32 has_neutral, [M*3 f64 target neutral], F*M*3 f64 markers
 *   MESH:    "CGPR" u32 vertices n, u32 faces f, u32 markers M, n*3 f64 rest positions, f*3 i64 faces,
 *            M i64 marker (handle) vertices            -- or "-" for markers only
 *   OUT:     "CGPO" u32 F, u32 M, u32 n, F*M*3 f64 edited markers, F f64 confidence, F*n*3 f64 vertices,
 *            F*4 f64 per-frame report (guard_factor, novelty, variance, solver objective)
 * With --rig=RIG (the engine's own morph targets, sampled at the marker vertices):
 *   RIG:     "CGPG" u32 shapes K, u32 markers M, u32 0, M*3 f64 neutral markers, K*M*3 f64 shape deltas at the
 *            markers, K f64 lower bounds, K f64 upper bounds
 *   WEIGHTS: "CGPW" u32 F, u32 K, u32 0, F*K f64 input weights (in place of MARKERS)
 *   OUT:     "CGPV" u32 F, u32 K, u32 M, F*K f64 edited weights, F*M*3 f64 edited markers, F f64 confidence
 * The rig's neutral markers are the editor's target neutral (the rig's face, retargeted as in section 4.2).
 * Prints the per-frame latency of cgp_editor_edit_frame (or _weights: median, p99), mesh included. */
#define _POSIX_C_SOURCE 200809L
#include <cgp/cgp.h>

#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

static int read_exact(FILE *f, void *dst, size_t n, const char *what) {
    if (fread(dst, 1, n, f) != n) {
        fprintf(stderr, "embed_example: %s is truncated\n", what);
        return 0;
    }
    return 1;
}

static int read_header(FILE *f, const char *magic, uint32_t *v, int n, const char *what) {
    char m[4];
    if (!read_exact(f, m, 4, what) || memcmp(m, magic, 4) != 0) {
        fprintf(stderr, "embed_example: %s is not a '%.4s' file\n", what, magic);
        return 0;
    }
    return read_exact(f, v, (size_t)n * sizeof *v, what);
}

static double now(void) {
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return ts.tv_sec + 1e-9 * ts.tv_nsec;
}

static int cmp_double(const void *a, const void *b) {
    double x = *(const double *)a, y = *(const double *)b;
    return (x > y) - (x < y);
}

int main(int argc, char **argv) {
    if (cgp_version() != (uint32_t)CGP_VERSION) {
        fprintf(stderr, "header %s does not match library %s\n", CGP_VERSION_STRING, cgp_version_string());
        return 1;
    }
    if (argc == 1) {
        printf("libcgp %s linked through find_package(cgp)\n", cgp_version_string());
        return 0;
    }
    int keep_speech_motion = 0, key_frames = 0, use_guard = -1, bad_flag = argc < 5;
    const char *rig_path = NULL;
    for (int a = 5; a < argc; ++a) {
        if (strncmp(argv[a], "--rig=", 6) == 0 && argv[a][6]) rig_path = argv[a] + 6;
        else if (strcmp(argv[a], "--keep-speech-motion") == 0) keep_speech_motion = 1;
        else if (strcmp(argv[a], "--key-frames") == 0) key_frames = 1;
        else if (strcmp(argv[a], "--guard=on") == 0) use_guard = 1;
        else if (strcmp(argv[a], "--guard=off") == 0) use_guard = 0;
        else bad_flag = 1;
    }
    if (bad_flag) {
        fprintf(stderr, "usage: %s [STYLE MARKERS|WEIGHTS MESH|- OUT [--rig=RIG] [--keep-speech-motion] [--key-frames] "
                "[--guard=on|off]]\n", argv[0]);
        return 2;
    }
    int rc = 1;
    cgp_error err;
    cgp_style *style = NULL;
    cgp_editor *editor = NULL;
    cgp_constraints *constraints = NULL;
    double *offset = NULL;
    double *neutral = NULL, *markers = NULL, *V = NULL, *out_m = NULL, *out_v = NULL, *conf = NULL, *lat = NULL;
    double *facts = NULL; /* F x 4: the per-frame report's numbers */
    cgp_editor_report report;
    int64_t *faces = NULL, *mverts = NULL;
    cgp_rig *rig = NULL;
    double *rig_data = NULL, *w_in = NULL, *w_out = NULL; /* rig_data: neutral M*3, deltas K*M*3, bounds 2K */
    size_t K = 0;
    FILE *f = NULL;
    uint32_t hm[3], hr[3] = {0, 0, 0}, hg[3];

    if (cgp_style_load(argv[1], NULL, &style, &err) != CGP_OK) {
        fprintf(stderr, "embed_example: %s\n", err.msg);
        goto done;
    }
    if (rig_path) { /* the engine's morph targets at the markers; the style's marker count */
        f = fopen(rig_path, "rb");
        if (!f || !read_header(f, "CGPG", hg, 3, rig_path)) goto done;
        K = hg[0];
        size_t RM = hg[1];
        if (K == 0 || RM != cgp_style_n_markers(style)) {
            fprintf(stderr, "embed_example: %s has %zu shapes at %zu markers; the style wants %zu markers\n",
                    rig_path, K, RM, cgp_style_n_markers(style));
            goto done;
        }
        size_t count = RM * 3 + K * RM * 3 + 2 * K;
        rig_data = malloc(count * sizeof *rig_data);
        if (!rig_data || !read_exact(f, rig_data, count * sizeof *rig_data, rig_path)) goto done;
        fclose(f);
        f = NULL;
        const double *lower = rig_data + RM * 3 + K * RM * 3;
        if (cgp_rig_create(K, RM, rig_data + RM * 3, rig_data, lower, lower + K, NULL, &rig, &err) != CGP_OK) {
            fprintf(stderr, "embed_example: %s: %s\n", rig_path, err.msg);
            goto done;
        }
        f = fopen(argv[2], "rb");
        if (!f || !read_header(f, "CGPW", hm, 3, argv[2])) goto done;
        if (hm[1] != K || hm[0] == 0) {
            fprintf(stderr, "embed_example: %s has %u weights x %u frames; the rig has %zu shapes\n", argv[2], hm[1],
                    hm[0], K);
            goto done;
        }
        w_in = malloc((size_t)hm[0] * K * sizeof *w_in);
        w_out = malloc((size_t)hm[0] * K * sizeof *w_out);
        neutral = malloc(RM * 3 * sizeof *neutral);
        if (!w_in || !w_out || !neutral || !read_exact(f, w_in, (size_t)hm[0] * K * sizeof *w_in, argv[2])) goto done;
        memcpy(neutral, rig_data, RM * 3 * sizeof *neutral); /* the rig's face is the editor's target */
        hm[1] = (uint32_t)RM;
        hm[2] = 0;
    } else {
        f = fopen(argv[2], "rb");
        if (!f || !read_header(f, "CGPM", hm, 3, argv[2])) goto done;
    }
    size_t F = hm[0], M = hm[1];
    if (M != cgp_style_n_markers(style) || F == 0) {
        fprintf(stderr, "embed_example: %s has %zu markers x %zu frames; the style wants %zu markers\n", argv[2], M,
                F, cgp_style_n_markers(style));
        goto done;
    }
    if (!rig) {
        markers = malloc(F * M * 3 * sizeof *markers);
        if (hm[2]) neutral = malloc(M * 3 * sizeof *neutral);
        if (!markers || (hm[2] && !neutral)) goto done;
        if ((hm[2] && !read_exact(f, neutral, M * 3 * sizeof *neutral, argv[2])) ||
            !read_exact(f, markers, F * M * 3 * sizeof *markers, argv[2]))
            goto done;
    }
    fclose(f);
    f = NULL;
    if (strcmp(argv[3], "-") != 0) {
        f = fopen(argv[3], "rb");
        if (!f || !read_header(f, "CGPR", hr, 3, argv[3])) goto done;
        if (hr[2] != M) {
            fprintf(stderr, "embed_example: %s has %u handles for %zu markers\n", argv[3], hr[2], M);
            goto done;
        }
        V = malloc((size_t)hr[0] * 3 * sizeof *V);
        faces = malloc((size_t)hr[1] * 3 * sizeof *faces);
        mverts = malloc(M * sizeof *mverts);
        if (!V || !faces || !mverts || !read_exact(f, V, (size_t)hr[0] * 3 * sizeof *V, argv[3]) ||
            !read_exact(f, faces, (size_t)hr[1] * 3 * sizeof *faces, argv[3]) ||
            !read_exact(f, mverts, M * sizeof *mverts, argv[3]))
            goto done;
        fclose(f);
        f = NULL;
    }
    size_t n = hr[0];
    cgp_editor_opts opts = cgp_editor_opts_default();
    opts.threads = 1; /* an engine's frame thread */
    opts.use_guard = use_guard; /* -1: the style's saved flag (the library's one default) */
    double t0 = now();
    if (cgp_editor_create(style, n, V, hr[1], faces, mverts, neutral, &opts, &editor, &err) != CGP_OK) {
        fprintf(stderr, "embed_example: %s\n", err.msg);
        goto done;
    }
    if (rig && cgp_editor_set_rig(editor, rig, NULL, &err) != CGP_OK) { /* borrowed: destroyed after the editor */
        fprintf(stderr, "embed_example: %s: %s\n", rig_path, err.msg);
        goto done;
    }
    double t_create = now() - t0;
    if (keep_speech_motion) { /* the speech components follow the input, shifted by the style's mean edit */
        const cgp_gp *gp = cgp_style_gp(style);
        size_t d = cgp_gp_d_out(gp);
        offset = malloc(d * sizeof *offset);
        if (!offset || cgp_gp_mean_edit(gp, offset, d, &err) != CGP_OK ||
            cgp_constraints_create(NULL, &constraints, &err) != CGP_OK ||
            cgp_constraints_add_keep_offset(constraints, CGP_CONSTRAINT_KEEP_SPEECH, offset, d, NULL, &err) != CGP_OK ||
            cgp_editor_set_constraints(editor, constraints, &err) != CGP_OK) {
            fprintf(stderr, "embed_example: constraints: %s\n", offset ? err.msg : "out of memory");
            goto done;
        }
    }
    if (key_frames && cgp_editor_set_key_frames(editor, cgp_style_n_key_frames(style), cgp_style_key_frames(style),
                                                cgp_style_key_markers(style), &err) != CGP_OK) {
        fprintf(stderr, "embed_example: key frames: %s\n", err.msg);
        goto done;
    }
    out_m = malloc(F * M * 3 * sizeof *out_m);
    facts = malloc(F * 4 * sizeof *facts);
    conf = malloc(F * sizeof *conf);
    lat = malloc(F * sizeof *lat);
    if (n) out_v = malloc(F * n * 3 * sizeof *out_v);
    if (!out_m || !conf || !lat || !facts || (n && !out_v)) goto done;
    for (size_t i = 0; i < F; ++i) { /* the engine's per-frame call */
        double t = now();
        cgp_status st = rig ? cgp_editor_edit_frame_weights(editor, (int64_t)i, w_in + i * K, w_out + i * K,
                                                            out_m + i * M * 3, n ? out_v + i * n * 3 : NULL,
                                                            conf + i, &report, NULL, &err)
                            : cgp_editor_edit_frame(editor, (int64_t)i, markers + i * M * 3, out_m + i * M * 3,
                                                    n ? out_v + i * n * 3 : NULL, conf + i, &report, &err);
        lat[i] = now() - t;
        facts[4 * i + 0] = report.guard_factor;
        facts[4 * i + 1] = report.novelty;
        facts[4 * i + 2] = report.variance;
        facts[4 * i + 3] = report.solve.objective;
        if (st != CGP_OK) {
            fprintf(stderr, "embed_example: frame %zu: %s\n", i, err.msg);
            goto done;
        }
    }
    qsort(lat, F, sizeof *lat, cmp_double);
    size_t p99 = (size_t)(0.99 * (double)(F - 1) + 0.5);
    printf("embed_example: %zu frames, %zu markers, %zu vertices%s: editor created in %.1f ms; per frame median "
           "%.3f ms, p99 %.3f ms\n",
           F, M, n, rig ? ", weights in and out" : "", 1e3 * t_create, 1e3 * lat[(F - 1) / 2], 1e3 * lat[p99]);
    f = fopen(argv[4], "wb");
    if (!f) {
        fprintf(stderr, "embed_example: cannot write %s\n", argv[4]);
        goto done;
    }
    int ok;
    if (rig) {
        uint32_t hv[3] = {(uint32_t)F, (uint32_t)K, (uint32_t)M};
        ok = fwrite("CGPV", 1, 4, f) == 4 && fwrite(hv, sizeof hv, 1, f) == 1 &&
             fwrite(w_out, sizeof *w_out, F * K, f) == F * K &&
             fwrite(out_m, sizeof *out_m, F * M * 3, f) == F * M * 3 && fwrite(conf, sizeof *conf, F, f) == F;
    } else {
        uint32_t ho[3] = {(uint32_t)F, (uint32_t)M, (uint32_t)n};
        ok = fwrite("CGPO", 1, 4, f) == 4 && fwrite(ho, sizeof ho, 1, f) == 1 &&
             fwrite(out_m, sizeof *out_m, F * M * 3, f) == F * M * 3 && fwrite(conf, sizeof *conf, F, f) == F &&
             (n == 0 || fwrite(out_v, sizeof *out_v, F * n * 3, f) == F * n * 3) &&
             fwrite(facts, sizeof *facts, F * 4, f) == F * 4;
    }
    ok &= fclose(f) == 0;
    f = NULL;
    if (!ok) {
        fprintf(stderr, "embed_example: writing %s failed\n", argv[4]);
        goto done;
    }
    rc = 0;
done:
    if (f) fclose(f);
    cgp_editor_destroy(editor);
    cgp_constraints_destroy(constraints); /* after the editor, which refers to it */
    cgp_rig_destroy(rig);                 /* likewise */
    cgp_style_destroy(style);
    free(rig_data);
    free(w_in);
    free(w_out);
    free(offset);
    free(neutral);
    free(markers);
    free(V);
    free(faces);
    free(mverts);
    free(out_m);
    free(out_v);
    free(conf);
    free(lat);
    free(facts);
    return rc;
}
