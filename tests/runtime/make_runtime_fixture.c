/* Full library: fits the style of tests/runtime/runtime_fixture.h, makes its faces (float32 and float64)
 * and two that do not match it, saves them into DIR, and writes what the full library gives for every path
 * (ref.bin) and for bad input (bad.bin); and the same style with the Matern kernel (style_matern.cgps,
 * ref_matern.bin). test_runtime_apply compares libcgp_runtime against these. */
#include "cgp/cgp.h" /* the full API (the fixture itself uses only the runtime subset) */
#include "runtime_fixture.h"

static int write_file(const char *dir, const char *name, const void *data, size_t size) {
    char path[4096];
    snprintf(path, sizeof path, "%s/%s", dir, name);
    FILE *f = fopen(path, "wb");
    if (!f) return 1;
    size_t w = fwrite(data, 1, size, f);
    return (fclose(f) != 0) | (w != size);
}

int main(int argc, char **argv) {
    if (argc != 2) {
        fprintf(stderr, "usage: %s DIR\n", argv[0]);
        return 2;
    }
    const char *dir = argv[1];
    static double markers[FX_F * FX_M * 3], V[FX_NV * 3];
    static int64_t F[2 * (FX_GW - 1) * (FX_GW - 1) * 3], mverts[FX_M];
    int64_t regions[FX_M];
    enum { NE = 6 };
    fixture_markers(markers);
    const size_t nf = fixture_mesh(V, F, mverts);
    for (int i = 0; i < FX_M; ++i) regions[i] = i / 4;
    cgp_error e;
    cgp_region_model *model = NULL;
    cgp_gp *gp = NULL;
    cgp_style *style = NULL;
    cgp_face *f32 = NULL, *f64 = NULL, *other = NULL;
    size_t d = 0;
    static double S[NE * 64], T[NE * 64], before[NE * FX_M * 3], after[NE * FX_M * 3];
    const char *layout = "{\"markers\": 12, \"name\": \"runtime fixture\"}";
    if (cgp_region_model_fit(markers, FX_F, FX_M, regions, 3, NULL, &model, &e) != CGP_OK) goto fail;
    cgp_region_model_shape(model, NULL, NULL, &d, &e);
    for (int k = 0; k < NE; ++k)
        for (int j = 0; j < FX_M * 3; ++j) {
            before[k * FX_M * 3 + j] = markers[(k * 8) * FX_M * 3 + j];
            after[k * FX_M * 3 + j] = before[k * FX_M * 3 + j] + 0.2 * sin(0.5 * j + k);
        }
    if (cgp_region_model_encode(model, before, NE, FX_M, S, 1, &e) != CGP_OK ||
        cgp_region_model_encode(model, after, NE, FX_M, T, 1, &e) != CGP_OK || cgp_gp_create(NULL, &gp, &e) != CGP_OK ||
        cgp_gp_fit(gp, NE, d, S, d, T, NULL, 1, &e) != CGP_OK ||
        cgp_style_create(model, gp, FX_M, markers, layout, 30.0, NULL, &style, &e) != CGP_OK)
        goto fail;
    cgp_deformer_opts dopts = cgp_deformer_opts_default();
    if (cgp_face_create(FX_NV, V, nf, F, FX_M, mverts, layout, &dopts, &f32, &e) != CGP_OK) goto fail;
    dopts.precision = CGP_DEFORMER_FLOAT64;
    if (cgp_face_create(FX_NV, V, nf, F, FX_M, mverts, layout, &dopts, &f64, &e) != CGP_OK) goto fail;
    char path[4096];
    snprintf(path, sizeof path, "%s/style.cgps", dir);
    if (cgp_style_save(style, path, &e) != CGP_OK) goto fail;
    snprintf(path, sizeof path, "%s/face32.cgpf", dir);
    if (cgp_face_save(f32, path, &e) != CGP_OK) goto fail;
    snprintf(path, sizeof path, "%s/face64.cgpf", dir);
    if (cgp_face_save(f64, path, &e) != CGP_OK) goto fail;
    /* faces that do not match the style: another layout, and one marker fewer */
    if (cgp_face_create(FX_NV, V, nf, F, FX_M, mverts, "{\"markers\": 12, \"name\": \"other\"}", NULL, &other, &e) !=
        CGP_OK)
        goto fail;
    snprintf(path, sizeof path, "%s/face_layout.cgpf", dir);
    if (cgp_face_save(other, path, &e) != CGP_OK) goto fail;
    cgp_face_destroy(other);
    other = NULL;
    if (cgp_face_create(FX_NV, V, nf, F, FX_M - 1, mverts, NULL, NULL, &other, &e) != CGP_OK) goto fail;
    snprintf(path, sizeof path, "%s/face_markers.cgpf", dir);
    if (cgp_face_save(other, path, &e) != CGP_OK) goto fail;

    /* the reference runs on the saved files, as the runtime will */
    cgp_style *ls = NULL;
    cgp_face *l32 = NULL, *l64 = NULL;
    snprintf(path, sizeof path, "%s/style.cgps", dir);
    if (cgp_style_load(path, NULL, &ls, &e) != CGP_OK) goto fail;
    snprintf(path, sizeof path, "%s/face32.cgpf", dir);
    if (cgp_face_load(path, NULL, &l32, &e) != CGP_OK) goto fail;
    snprintf(path, sizeof path, "%s/face64.cgpf", dir);
    if (cgp_face_load(path, NULL, &l64, &e) != CGP_OK) goto fail;
    static fixture_out ref;
    static fixture_bad bad;
    if (fixture_apply(ls, l32, l64, &ref)) return 1;
    fixture_bad_calls(ls, l32, &bad);
    if (write_file(dir, "ref.bin", &ref, sizeof ref) || write_file(dir, "bad.bin", &bad, sizeof bad)) {
        fprintf(stderr, "make_runtime_fixture: cannot write into %s\n", dir);
        return 1;
    }
    /* the same edits learnt with the Matern kernel: its style and what it gives (ref_matern.bin) */
    cgp_gp_opts mo = cgp_gp_opts_default();
    mo.kernel = CGP_GP_KERNEL_MATERN52;
    cgp_gp *mgp = NULL;
    cgp_style *ms = NULL, *lms = NULL;
    static fixture_matern_out mref;
    if (cgp_gp_create(&mo, &mgp, &e) != CGP_OK || cgp_gp_fit(mgp, NE, d, S, d, T, NULL, 1, &e) != CGP_OK ||
        cgp_style_create(model, mgp, FX_M, markers, layout, 30.0, NULL, &ms, &e) != CGP_OK)
        goto fail;
    snprintf(path, sizeof path, "%s/style_matern.cgps", dir);
    if (cgp_style_save(ms, path, &e) != CGP_OK || cgp_style_load(path, NULL, &lms, &e) != CGP_OK) goto fail;
    if (fixture_apply_matern(lms, l32, &mref)) return 1;
    if (write_file(dir, "ref_matern.bin", &mref, sizeof mref)) {
        fprintf(stderr, "make_runtime_fixture: cannot write into %s\n", dir);
        return 1;
    }
    cgp_style_destroy(lms);
    cgp_style_destroy(ms);
    cgp_gp_destroy(mgp);
    cgp_style_destroy(ls);
    cgp_face_destroy(l32);
    cgp_face_destroy(l64);
    cgp_face_destroy(other);
    cgp_face_destroy(f32);
    cgp_face_destroy(f64);
    cgp_style_destroy(style);
    cgp_gp_destroy(gp);
    cgp_region_model_destroy(model);
    printf("make_runtime_fixture: wrote %s\n", dir);
    return 0;
fail:
    fprintf(stderr, "make_runtime_fixture: %s\n", e.msg);
    return 1;
}
