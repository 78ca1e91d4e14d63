/* Style files (style_file.c): create, save/load round trip (bit-identical models), memory images, and files
 * that are truncated, damaged or from a newer version refused with a message. */
#define _POSIX_C_SOURCE 200809L
#include "cgp/cgp.h"
#include "fixtures.h"
#include "test_macros.h"

#include <stdint.h>
#include <stdlib.h>
#include <unistd.h>

enum { F = FIX_F, M = FIX_M, NE = FIX_NE };
static fixture12 fx; /* the 12-marker scene (fixtures.h) */
static double *const markers = fx.markers;
static cgp_region_model *model;
static cgp_gp *gp;
static size_t d;

static void make_fixture(void) {
    if (fixture12_make(&fx) != 0) exit(1);
    model = fx.model;
    gp = fx.gp;
    d = fx.d;
}

static const char *LAYOUT = "{\"layout\": {\"names\": [\"a\", \"b\"]}}";

static cgp_style *make_style(void) {
    cgp_style *s = NULL;
    cgp_error e;
    cgp_status st = cgp_style_create(model, gp, M, markers, LAYOUT, 60.0, NULL, &s, &e);
    if (st != CGP_OK) fprintf(stderr, "make_style: %s\n", e.msg);
    return s;
}

TEST(create_validates) {
    cgp_error e;
    cgp_style *s = (cgp_style *)1;
    CHECK_STATUS(cgp_style_create(NULL, gp, M, markers, LAYOUT, 30, NULL, &s, &e), CGP_ERR_INVALID_ARG, e);
    CHECK(s == NULL && strstr(e.msg, "model"));
    CHECK_STATUS(cgp_style_create(model, gp, M + 1, markers, LAYOUT, 30, NULL, &s, &e), CGP_ERR_INVALID_ARG, e);
    CHECK(strstr(e.msg, "n_markers") != NULL);
    CHECK_STATUS(cgp_style_create(model, gp, M, markers, LAYOUT, 0.0, NULL, &s, &e), CGP_ERR_INVALID_ARG, e);
    CHECK(strstr(e.msg, "fps") != NULL);
    double bad[M * 3];
    memcpy(bad, markers, sizeof bad);
    bad[7] = NAN;
    CHECK_STATUS(cgp_style_create(model, gp, M, bad, LAYOUT, 30, NULL, &s, &e), CGP_ERR_NONFINITE, e);
    CHECK(strstr(e.msg, "source_neutral") != NULL);
    cgp_gp *unfitted = NULL;
    cgp_gp_create(NULL, &unfitted, &e);
    CHECK_STATUS(cgp_style_create(model, unfitted, M, markers, LAYOUT, 30, NULL, &s, &e), CGP_ERR_BAD_STATE, e);
    cgp_gp_destroy(unfitted);
    cgp_style_opts o;
    memset(&o, 0, sizeof o);
    CHECK_STATUS(cgp_style_create(model, gp, M, markers, LAYOUT, 30, &o, &s, &e), CGP_ERR_UNINITIALIZED_OPTS, e);
    o = cgp_style_opts_default();
    o.guard_enabled = 0;
    CHECK_STATUS(cgp_style_create(model, gp, M, markers, NULL, 30, &o, &s, &e), CGP_OK, e);
    CHECK(cgp_style_guard_enabled(s) == 0 && strcmp(cgp_style_layout_json(s), "") == 0);
    cgp_style_destroy(s);
    cgp_style_destroy(NULL);
}

/* The models inside a style predict / encode bit for bit like the originals. */
static void check_same_models(const cgp_style *s) {
    cgp_error e;
    double x[F * 64], U0[F * 64], U1[F * 64], V0[F], V1[F];
    size_t dd = 0;
    cgp_region_model_shape(cgp_style_region_model(s), NULL, NULL, &dd, &e);
    CHECK(dd == d && d <= 64);
    double x1[F * 64];
    CHECK_STATUS(cgp_region_model_encode(model, markers, F, M, x, 1, &e), CGP_OK, e);
    CHECK_STATUS(cgp_region_model_encode(cgp_style_region_model(s), markers, F, M, x1, 1, &e), CGP_OK, e);
    CHECK(memcmp(x, x1, F * d * sizeof(double)) == 0);
    CHECK_STATUS(cgp_gp_predict(gp, F, x, U0, V0, 1, &e), CGP_OK, e);
    CHECK_STATUS(cgp_gp_predict(cgp_style_gp(s), F, x, U1, V1, 1, &e), CGP_OK, e);
    CHECK(memcmp(U0, U1, F * d * sizeof(double)) == 0 && memcmp(V0, V1, sizeof V0) == 0);
}

TEST(round_trip) {
    cgp_error e;
    cgp_style *s = make_style();
    CHECK(s != NULL);
    if (!s) return;
    CHECK(cgp_style_n_markers(s) == M && cgp_style_fps(s) == 60.0 && cgp_style_guard_enabled(s) == 1);
    CHECK(strcmp(cgp_style_layout_json(s), LAYOUT) == 0);
    CHECK(memcmp(cgp_style_source_neutral(s), markers, M * 3 * sizeof(double)) == 0);
    check_same_models(s);
    char path[] = "/tmp/cgp_test_style_XXXXXX";
    int fd = mkstemp(path);
    CHECK(fd >= 0);
    close(fd);
    CHECK_STATUS(cgp_style_save(s, path, &e), CGP_OK, e);
    cgp_style *t = NULL;
    CHECK_STATUS(cgp_style_load(path, NULL, &t, &e), CGP_OK, e);
    if (t) {
        CHECK(cgp_style_n_markers(t) == M && cgp_style_fps(t) == 60.0 && cgp_style_guard_enabled(t) == 1);
        CHECK(strcmp(cgp_style_layout_json(t), LAYOUT) == 0);
        CHECK(memcmp(cgp_style_source_neutral(t), markers, M * 3 * sizeof(double)) == 0);
        check_same_models(t);
    }
    /* The memory image equals the file, and loads too. */
    unsigned char *buf = NULL;
    size_t size = 0;
    CHECK_STATUS(cgp_style_save_memory(s, &buf, &size, &e), CGP_OK, e);
    FILE *f = fopen(path, "rb");
    unsigned char *file = malloc(size + 16);
    size_t got = f ? fread(file, 1, size + 16, f) : 0;
    if (f) fclose(f);
    CHECK(got == size && memcmp(file, buf, size) == 0);
    cgp_style *u = NULL;
    CHECK_STATUS(cgp_style_load_memory(buf, size, NULL, &u, &e), CGP_OK, e);
    if (u) check_same_models(u);
    cgp_style_destroy(u);
    u = NULL;

    /* Every truncation is refused (never a crash, never success). */
    int all_refused = 1;
    for (size_t n = 0; n < size; n += (n < 64 ? 1 : 37)) {
        cgp_style *v = (cgp_style *)1;
        cgp_status st = cgp_style_load_memory(buf, n, NULL, &v, &e);
        if (st == CGP_OK || v != NULL || e.msg[0] == '\0') all_refused = 0;
        cgp_style_destroy(st == CGP_OK ? v : NULL);
    }
    CHECK(all_refused);
    CHECK_STATUS(cgp_style_load_memory(buf, size - 1, NULL, &u, &e), CGP_ERR_BAD_FORMAT, e);
    /* A flipped byte fails the checksum. */
    buf[size / 2] ^= 0x10;
    CHECK_STATUS(cgp_style_load_memory(buf, size, NULL, &u, &e), CGP_ERR_BAD_FORMAT, e);
    buf[size / 2] ^= 0x10;
    /* A newer container version. */
    buf[4] = 9;
    CHECK_STATUS(cgp_style_load_memory(buf, size, NULL, &u, &e), CGP_ERR_UNSUPPORTED_VERSION, e);
    buf[4] = 1;
    /* A missing file names itself. */
    CHECK_STATUS(cgp_style_load("/nonexistent/dir/x.cgps", NULL, &u, &e), CGP_ERR_IO, e);
    CHECK(u == NULL);
    /* A damaged file names the path. */
    f = fopen(path, "wb");
    if (f) {
        fwrite(buf, 1, size / 3, f);
        fclose(f);
    }
    CHECK_STATUS(cgp_style_load(path, NULL, &u, &e), CGP_ERR_BAD_FORMAT, e);
    CHECK(strstr(e.msg, path) != NULL);
    remove(path);
    free(file);
    cgp_style_free_buffer(s, buf);
    cgp_style_destroy(u);
    cgp_style_destroy(t);
    cgp_style_destroy(s);
}

static uint32_t crc32_ref(const unsigned char *p, size_t n) { /* bitwise IEEE CRC-32, independent of serial.c */
    uint32_t c = 0xFFFFFFFFu;
    for (size_t i = 0; i < n; ++i) {
        c ^= p[i];
        for (int k = 0; k < 8; ++k) c = (c >> 1) ^ (0xEDB88320u & (0u - (c & 1u)));
    }
    return ~c;
}

TEST(newer_section_version) {
    cgp_error e;
    cgp_style *s = make_style();
    unsigned char *buf = NULL;
    size_t size = 0;
    CHECK_STATUS(cgp_style_save_memory(s, &buf, &size, &e), CGP_OK, e);
    /* Walk the sections (layout of serial.h) to META and bump its version, fixing the CRC. */
    size_t pos = 16, meta = 0;
    uint32_t n = buf[12] | buf[13] << 8 | buf[14] << 16 | (uint32_t)buf[15] << 24;
    for (uint32_t i = 0; i < n && pos + 16 <= size; ++i) {
        uint64_t len = 0;
        for (int b = 7; b >= 0; --b) len = len << 8 | buf[pos + 8 + b];
        if (memcmp(buf + pos, "META", 4) == 0) meta = pos;
        pos += 16 + (size_t)len;
    }
    CHECK(n == 3 && meta > 0 && pos + 4 == size);
    buf[meta + 4] = 2;
    uint32_t crc = crc32_ref(buf, size - 4);
    for (int b = 0; b < 4; ++b) buf[size - 4 + b] = (unsigned char)(crc >> (8 * b));
    cgp_style *t = NULL;
    CHECK_STATUS(cgp_style_load_memory(buf, size, NULL, &t, &e), CGP_ERR_UNSUPPORTED_VERSION, e);
    CHECK(strstr(e.msg, "META") != NULL);
    /* The marker count in META disagreeing with the region model is caught too. */
    buf[meta + 4] = 1;
    buf[meta + 16] = M + 1;
    crc = crc32_ref(buf, size - 4);
    for (int b = 0; b < 4; ++b) buf[size - 4 + b] = (unsigned char)(crc >> (8 * b));
    CHECK_STATUS(cgp_style_load_memory(buf, size, NULL, &t, &e), CGP_ERR_BAD_FORMAT, e);
    CHECK(t == NULL);
    cgp_style_free_buffer(s, buf);
    cgp_style_destroy(s);
}

int main(void) {
    make_fixture();
    RUN(create_validates);
    RUN(round_trip);
    RUN(newer_section_version);
    fixture12_free(&fx);
    return test_summary();
}
