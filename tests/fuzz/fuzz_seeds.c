/* Writes a seed corpus for the fuzz targets: valid files made by the library's own writers. */
#define _POSIX_C_SOURCE 200809L
#include "cgp/cgp.h"
#include "../../libcgp/src/region_model.h"
#include "../../libcgp/src/serial.h"
#include "../c/fixtures.h"

#include <math.h>

#include <stdio.h>
#include <stdlib.h>
#include <string.h>

static int write_seed(const char *dir, const char *name, unsigned char mode, const cgp_writer *w) {
    char path[1024];
    snprintf(path, sizeof path, "%s/%s", dir, name);
    FILE *f = fopen(path, "wb");
    if (!f) return 1;
    fputc(mode, f);
    fwrite(w->data, 1, w->size, f);
    return fclose(f) != 0;
}

/* Seeds of a style file with one section present twice (the copy appended after the last section, CRC valid),
 * one per section of `img`: the reader refuses them ("appears twice"), so the fuzzer starts from the refusal
 * path and mutates around it (a mutated copy, a copy moved, a third copy). Fails when the reader accepts one. */
static int write_duplicate_section_seeds(const char *dir, const unsigned char *img, size_t size) {
    enum { STYLE_SECTIONS_MAX = 32 };
    cgp_section sec[STYLE_SECTIONS_MAX + 1];
    size_t n = 0;
    cgp_error err;
    if (cgp_container_parse(img, size, CGP_FOURCC('S', 'T', 'Y', 'L'), sec, STYLE_SECTIONS_MAX, &n, &err) != CGP_OK) {
        fprintf(stderr, "fuzz_seeds: the style does not parse: %s\n", err.msg);
        return 1;
    }
    int bad = 0;
    for (size_t i = 0; i < n; ++i) {
        sec[n] = sec[i];
        cgp_writer file;
        cgp_writer_init(&file, NULL);
        cgp_container_write(&file, CGP_FOURCC('S', 'T', 'Y', 'L'), sec, n + 1);
        cgp_style *style = NULL;
        const cgp_status st = cgp_style_load_memory(file.data, file.size, NULL, &style, &err);
        char tag[5], name[32];
        for (int k = 0; k < 4; ++k) tag[k] = (char)(sec[i].tag >> (8 * k));
        tag[4] = 0;
        if (st != CGP_ERR_BAD_FORMAT || !strstr(err.msg, "appears twice")) {
            fprintf(stderr, "fuzz_seeds: a style with section '%s' twice was not refused as such (status %d: %s)\n",
                    tag, (int)st, st == CGP_OK ? "loaded" : err.msg);
            cgp_style_destroy(style);
            bad = 1;
        }
        snprintf(name, sizeof name, "style_twice_%s", tag);
        bad |= write_seed(dir, name, 1, &file);
        cgp_writer_free(&file);
    }
    return bad;
}

int main(int argc, char **argv) {
    if (argc != 2) {
        fprintf(stderr, "usage: %s CORPUS_DIR\n", argv[0]);
        return 2;
    }
    cgp_writer body, file;
    cgp_writer_init(&body, NULL);
    cgp_write_u64(&body, 3);
    double v[3] = {1.0, 2.0, 3.0};
    cgp_write_f64s(&body, v, 3);
    cgp_write_string(&body, "mouth");
    cgp_section s[2] = {{CGP_FOURCC('D', 'A', 'T', 'A'), 1, body.data, body.size},
                        {CGP_FOURCC('M', 'E', 'T', 'A'), 1, body.data, body.size}};
    int bad = 0;
    const uint32_t kinds[3] = {CGP_FOURCC('T', 'E', 'S', 'T'), CGP_FOURCC('R', 'E', 'G', 'M'),
                               CGP_FOURCC('S', 'T', 'Y', 'L')};
    for (int k = 0; k < 3; ++k) {
        cgp_writer_init(&file, NULL);
        cgp_container_write(&file, kinds[k], s, 2);
        char name[32];
        snprintf(name, sizeof name, "container_%d", k);
        bad |= write_seed(argv[1], name, 1, &file);
        cgp_writer_free(&file);
    }
    cgp_writer_free(&body);

    /* A real region model: the 12-marker scene of the C tests (tests/c/fixtures.h). */
    enum { F = FIX_F, M = FIX_M };
    static fixture12 fx;
    if (fixture12_make(&fx) != 0) return 1;
    const double *markers = fx.markers;
    cgp_region_model *model = fx.model;
    cgp_error err;
    cgp_writer rm;
    cgp_writer_init(&rm, NULL);
    cgp_region_model_write(model, &rm);
    cgp_section rs = {CGP_REGION_MODEL_TAG, CGP_REGION_MODEL_VERSION, rm.data, rm.size};
    cgp_writer_init(&file, NULL);
    cgp_container_write(&file, CGP_REGION_MODEL_KIND, &rs, 1);
    bad |= write_seed(argv[1], "region_model", 1, &file);
    cgp_writer_free(&file);
    cgp_writer_free(&rm);

    /* A real style file: that model and the GP fitted on its edited frames. */
    size_t d = fx.d;
    cgp_gp *gp = fx.gp;
    cgp_style *style = NULL;
    unsigned char *img = NULL;
    size_t img_size = 0;
    /* with the source performance, so the seed holds the optional NOVL section too */
    double *Xs = malloc((size_t)F * d * sizeof *Xs);
    cgp_style_opts so = cgp_style_opts_default();
    so.source_features = Xs;
    so.n_source_frames = F;
    /* and a weight-space model (any K -> K GP; here the style's own), so the seed holds WSPC as well */
    so.weight_space = CGP_WEIGHT_SPACE_BOTH;
    so.weight_model = CGP_WEIGHT_MODEL_GAIN;
    so.weight_gp = gp;
    /* and two key frames (their own markers), so it holds KEYS too */
    const int64_t key_frames[2] = {1, 5};
    so.key_frames = key_frames;
    so.key_markers = markers + M * 3; /* frames 1 and 2's markers, any finite ones near the face do */
    so.n_key_frames = 2;
    if (!Xs || cgp_region_model_encode(model, markers, F, M, Xs, 1, &err) != CGP_OK ||
        cgp_style_create(model, gp, M, markers, "{\"layout\": {}}", 30.0, &so, &style, &err) != CGP_OK ||
        cgp_style_save_memory(style, &img, &img_size, &err) != CGP_OK) {
        fprintf(stderr, "fuzz_seeds: style failed: %s\n", err.msg);
        bad = 1;
    } else {
        cgp_writer sw = {0};
        sw.data = img;
        sw.size = img_size;
        bad |= write_seed(argv[1], "style", 1, &sw);
        bad |= write_seed(argv[1], "style_nocrc", 0, &sw);
        bad |= write_duplicate_section_seeds(argv[1], img, img_size);
    }
    cgp_style_free_buffer(style, img);
    cgp_style_destroy(style);

    /* A style with a LOWRANK_GAIN weight-space model, so a seed holds a WSPC v2 section (inputs, loadings) */
    {
        const double X1[6] = {0.0, 0.1, 0.25, 0.4, 0.7, 0.9}, U1[6] = {0.0, 0.05, 0.3, 0.6, 0.8, 0.8};
        const double loads[3] = {1.0, 0.0, -0.5};
        const uint32_t inputs[1] = {1};
        cgp_gp_opts go = cgp_gp_opts_default();
        go.mean = CGP_GP_MEAN_ZERO;
        cgp_gp *lgp = NULL;
        cgp_style *ls = NULL;
        unsigned char *limg = NULL;
        size_t lsize = 0;
        cgp_style_opts lo = cgp_style_opts_default();
        lo.weight_space = CGP_WEIGHT_SPACE_WEIGHTS;
        lo.weight_model = CGP_WEIGHT_MODEL_LOWRANK_GAIN;
        lo.weight_inputs = inputs;
        lo.weight_n_inputs = 1;
        lo.weight_loadings = loads;
        lo.weight_n_shapes = 3;
        if (cgp_gp_create(&go, &lgp, &err) != CGP_OK || cgp_gp_fit(lgp, 6, 1, X1, 1, U1, NULL, 1, &err) != CGP_OK ||
            (lo.weight_gp = lgp, cgp_style_create(model, gp, M, markers, "{}", 30.0, &lo, &ls, &err)) != CGP_OK ||
            cgp_style_save_memory(ls, &limg, &lsize, &err) != CGP_OK) {
            fprintf(stderr, "fuzz_seeds: low-rank style failed: %s\n", err.msg);
            bad = 1;
        } else {
            cgp_writer lw = {0};
            lw.data = limg;
            lw.size = lsize;
            bad |= write_seed(argv[1], "style_lowrank", 1, &lw);
        }
        cgp_style_free_buffer(ls, limg);
        cgp_style_destroy(ls);
        cgp_gp_destroy(lgp);
    }

    /* Real face files: a 4 x 4 grid sheet with 3 handles, float32 and float64 bases. */
    {
        enum { G = 4 };
        double V[G * G * 3];
        int64_t Fc[2 * (G - 1) * (G - 1) * 3], handles[3] = {0, 5, 15};
        size_t nf = 0;
        for (int r = 0; r < G; ++r)
            for (int c = 0; c < G; ++c) {
                V[3 * (r * G + c)] = c;
                V[3 * (r * G + c) + 1] = r;
                V[3 * (r * G + c) + 2] = 0.1 * sin(r + c);
            }
        for (int r = 0; r + 1 < G; ++r)
            for (int c = 0; c + 1 < G; ++c) {
                int64_t a = r * G + c, b = a + 1, cc = a + G, dd = cc + 1, *t = Fc + 3 * nf;
                t[0] = a, t[1] = b, t[2] = dd, t[3] = a, t[4] = dd, t[5] = cc;
                nf += 2;
            }
        for (int prec = 0; prec < 2; ++prec) {
            cgp_deformer_opts o = cgp_deformer_opts_default();
            o.precision = prec;
            cgp_face *face = NULL;
            unsigned char *fimg = NULL;
            size_t fsize = 0;
            if (cgp_face_create(G * G, V, nf, Fc, 3, handles, "{}", &o, &face, &err) != CGP_OK ||
                cgp_face_save_memory(face, &fimg, &fsize, &err) != CGP_OK) {
                fprintf(stderr, "fuzz_seeds: face failed: %s\n", err.msg);
                bad = 1;
            } else {
                cgp_writer fw = {0};
                fw.data = fimg;
                fw.size = fsize;
                bad |= write_seed(argv[1], prec ? "face64" : "face32", 1, &fw);
            }
            cgp_face_free_buffer(face, fimg);
            cgp_face_destroy(face);
        }
    }
    free(Xs);
    fixture12_free(&fx);
    return bad;
}
