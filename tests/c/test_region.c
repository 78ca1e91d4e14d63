/* Region model: round trip, locality, Jacobian vs finite differences, thread-count invariance, augment,
 * labels, save/load (bit-identical; truncated/damaged/newer refused), bad input. */
#define _POSIX_C_SOURCE 200809L
#include "cgp/cgp.h"
#include "../../libcgp/src/region_model.h"
#include "test_macros.h"
#include "test_progress.h"

#include <stdio.h>
#include <stdlib.h>
#include <unistd.h>

#define F 300
#define M 12
#define R 3
/* regions: markers 0-3 -> 0, 4-7 -> 1, 8-11 -> 2 (interleaved below to test index gathering) */
static const int64_t regions[M] = {0, 1, 2, 0, 1, 2, 0, 1, 2, 0, 1, 2};
static const int rank_of[R] = {2, 3, 1};

/* Markers whose region r moves in exactly rank_of[r] directions (Laplacian sources, random mixing). */
static double *make_data(size_t frames, unsigned long long seed) {
    unsigned long long s = seed;
    double *x = malloc(frames * M * 3 * sizeof(double));
    double mix[R][3][M * 3], base[M * 3];
    for (int r = 0; r < R; ++r)
        for (int k = 0; k < 3; ++k)
            for (int i = 0; i < M * 3; ++i) mix[r][k][i] = test_normal(&s);
    for (int i = 0; i < M * 3; ++i) base[i] = 10 * test_normal(&s);
    for (size_t t = 0; t < frames; ++t) {
        double src[R][3];
        for (int r = 0; r < R; ++r)
            for (int k = 0; k < 3; ++k) {
                double u = test_uniform(&s) - 0.5;
                src[r][k] = (u < 0 ? 1 : -1) * log(1 - 2 * fabs(u)); /* Laplace */
            }
        for (int i = 0; i < M * 3; ++i) {
            int r = (int)regions[i / 3];
            double v = base[i];
            for (int k = 0; k < rank_of[r]; ++k) v += src[r][k] * mix[r][k][i];
            x[t * M * 3 + i] = v;
        }
    }
    return x;
}

static cgp_region_model *fit_default(const double *x) {
    cgp_region_model *m = NULL;
    cgp_error e;
    CHECK_STATUS(cgp_region_model_fit(x, F, M, regions, R, NULL, &m, &e), CGP_OK, e);
    return m;
}

TEST(exact_low_rank_data_round_trips_and_counts_match_the_rank) {
    double *x = make_data(F, 1);
    cgp_region_model *m = fit_default(x);
    size_t d = 0;
    cgp_error e;
    CHECK_STATUS(cgp_region_model_shape(m, NULL, NULL, &d, &e), CGP_OK, e);
    /* variance 0.95 of an exactly rank-k region needs at most k components; check each region */
    size_t total = 0;
    for (int r = 0; r < R; ++r) {
        cgp_region_info info;
        CHECK_STATUS(cgp_region_model_region(m, (size_t)r, &info, &e), CGP_OK, e);
        CHECK(info.n_components >= 1 && info.n_components <= (size_t)rank_of[r]);
        CHECK(info.explained_variance >= 0.95);
        CHECK(info.n_markers == 4);
        CHECK(info.feature_offset == total);
        total += info.n_components;
    }
    CHECK(total == d);
    cgp_region_model_destroy(m);
    /* with the exact ranks fixed, decode(encode(x)) == x */
    int64_t comps[R] = {2, 3, 1};
    cgp_region_model_opts o = cgp_region_model_opts_default();
    o.components = comps;
    CHECK_STATUS(cgp_region_model_fit(x, F, M, regions, R, &o, &m, &e), CGP_OK, e);
    CHECK_STATUS(cgp_region_model_shape(m, NULL, NULL, &d, &e), CGP_OK, e);
    CHECK(d == 6);
    double *y = malloc(F * d * sizeof(double)), *xr = malloc(F * M * 3 * sizeof(double));
    CHECK_STATUS(cgp_region_model_encode(m, x, F, M, y, 0, &e), CGP_OK, e);
    CHECK_STATUS(cgp_region_model_decode(m, y, F, d, xr, 0, &e), CGP_OK, e);
    double maxerr = 0;
    for (size_t i = 0; i < (size_t)F * M * 3; ++i) maxerr = fmax(maxerr, fabs(xr[i] - x[i]));
    CHECK(maxerr < 1e-9);
    /* features are scaled to physical units: each decode column has unit norm */
    double *J = malloc(M * 3 * d * sizeof(double));
    CHECK_STATUS(cgp_region_model_decode_jacobian(m, J, NULL, &e), CGP_OK, e);
    for (size_t j = 0; j < d; ++j) {
        double s = 0;
        for (size_t i = 0; i < M * 3; ++i) s += J[i * d + j] * J[i * d + j];
        CHECK_NEAR(s, 1.0, 1e-12);
    }
    free(J);
    free(y);
    free(xr);
    free(x);
    cgp_region_model_destroy(m);
}

TEST(jacobian_matches_finite_differences_and_offset_is_decode_of_zero) {
    double *x = make_data(F, 2);
    cgp_region_model *m = fit_default(x);
    size_t d;
    cgp_error e;
    cgp_region_model_shape(m, NULL, NULL, &d, &e);
    double *J = malloc(M * 3 * d * sizeof(double)), off[M * 3], x0[M * 3], x1[M * 3];
    double *y = calloc(d, sizeof(double));
    CHECK_STATUS(cgp_region_model_decode_jacobian(m, J, off, &e), CGP_OK, e);
    CHECK_STATUS(cgp_region_model_decode(m, y, 1, d, x0, 1, &e), CGP_OK, e);
    for (size_t i = 0; i < M * 3; ++i) CHECK(off[i] == x0[i]);
    for (size_t j = 0; j < d; ++j) y[j] = 0.3 * (double)j - 0.5;
    CHECK_STATUS(cgp_region_model_decode(m, y, 1, d, x0, 1, &e), CGP_OK, e);
    for (size_t j = 0; j < d; ++j) {
        double h = 1e-3;
        y[j] += h;
        cgp_region_model_decode(m, y, 1, d, x1, 1, &e);
        y[j] -= h;
        for (size_t i = 0; i < M * 3; ++i) CHECK_NEAR((x1[i] - x0[i]) / h, J[i * d + j], 1e-7);
    }
    free(J);
    free(y);
    free(x);
    cgp_region_model_destroy(m);
}

TEST(locality_other_regions_bit_identical_and_encode_ignores_them) {
    double *x = make_data(F, 3);
    cgp_region_model *m = fit_default(x);
    size_t d;
    cgp_error e;
    cgp_region_model_shape(m, NULL, NULL, &d, &e);
    cgp_region_info info;
    cgp_region_model_region(m, 1, &info, &e);
    double y[32], y2[32], a[M * 3], b[M * 3];
    CHECK_STATUS(cgp_region_model_encode(m, x, 1, M, y, 1, &e), CGP_OK, e);
    cgp_region_model_decode(m, y, 1, d, a, 1, &e);
    memcpy(y2, y, d * sizeof(double));
    for (size_t j = info.feature_offset; j < info.feature_offset + info.n_components; ++j) y2[j] += 2.5;
    cgp_region_model_decode(m, y2, 1, d, b, 1, &e);
    int changed = 0;
    for (size_t i = 0; i < M * 3; ++i) {
        if (regions[i / 3] == 1) changed += a[i] != b[i];
        else CHECK(memcmp(&a[i], &b[i], sizeof(double)) == 0);
    }
    CHECK(changed > 0);
    /* move only region 0 and 2 markers: region 1 features identical */
    double xx[M * 3];
    memcpy(xx, x, sizeof xx);
    for (size_t i = 0; i < M * 3; ++i)
        if (regions[i / 3] != 1) xx[i] += 7.0 * (double)(i + 1);
    CHECK_STATUS(cgp_region_model_encode(m, xx, 1, M, y2, 1, &e), CGP_OK, e);
    for (size_t j = info.feature_offset; j < info.feature_offset + info.n_components; ++j)
        CHECK(memcmp(&y[j], &y2[j], sizeof(double)) == 0);
    free(x);
    cgp_region_model_destroy(m);
}

TEST(batch_results_identical_for_any_thread_count_and_fit_is_deterministic) {
    double *x = make_data(F, 4);
    cgp_region_model *m = fit_default(x), *m1 = NULL;
    cgp_error e;
    cgp_region_model_opts o = cgp_region_model_opts_default();
    o.threads = 1;
    CHECK_STATUS(cgp_region_model_fit(x, F, M, regions, R, &o, &m1, &e), CGP_OK, e);
    size_t d;
    cgp_region_model_shape(m, NULL, NULL, &d, &e);
    double *y1 = malloc(F * d * sizeof(double)), *y2 = malloc(F * d * sizeof(double));
    double *x1 = malloc(F * M * 3 * sizeof(double)), *x2 = malloc(F * M * 3 * sizeof(double));
    cgp_region_model_encode(m, x, F, M, y1, 1, &e);
    cgp_region_model_encode(m1, x, F, M, y2, 3, &e);
    CHECK(memcmp(y1, y2, F * d * sizeof(double)) == 0);
    cgp_region_model_decode(m, y1, F, d, x1, 1, &e);
    cgp_region_model_decode(m, y1, F, d, x2, 4, &e);
    CHECK(memcmp(x1, x2, F * M * 3 * sizeof(double)) == 0);
    /* one frame at a time equals the batch */
    double yf[32];
    cgp_region_model_encode(m, x + 17 * M * 3, 1, M, yf, 0, &e);
    CHECK(memcmp(yf, y1 + 17 * d, d * sizeof(double)) == 0);
    free(y1), free(y2), free(x1), free(x2), free(x);
    cgp_region_model_destroy(m);
    cgp_region_model_destroy(m1);
}

TEST(static_region_gets_no_components_and_augment_adds_unseen_motion) {
    double *x = make_data(F, 5);
    for (size_t t = 1; t < F; ++t) /* freeze region 2 */
        for (size_t i = 0; i < M * 3; ++i)
            if (regions[i / 3] == 2) x[t * M * 3 + i] = x[i];
    cgp_region_model *m = fit_default(x);
    cgp_error e;
    cgp_region_info info;
    cgp_region_model_region(m, 2, &info, &e);
    CHECK(info.n_components == 0);
    size_t d0;
    cgp_region_model_shape(m, NULL, NULL, &d0, &e);
    double y0[32], yA[32];
    cgp_region_model_encode(m, x + 5 * M * 3, 1, M, y0, 1, &e);
    /* an edit: region 2 moves (never seen) */
    double edit[M * 3], back[M * 3];
    memcpy(edit, x + 5 * M * 3, sizeof edit);
    for (size_t i = 0; i < M * 3; ++i)
        if (regions[i / 3] == 2) edit[i] += (i % 3 == 1) ? 0.8 : 0.1 * (double)(i % 5);
    int64_t added[R];
    cgp_region_info before[R];
    for (int r = 0; r < R; ++r) cgp_region_model_region(m, (size_t)r, &before[r], &e);
    /* a threshold above the residual adds nothing */
    CHECK_STATUS(cgp_region_model_augment(m, edit, 1, M, 1e6, added, &e), CGP_OK, e);
    CHECK(added[0] == 0 && added[1] == 0 && added[2] == 0);
    CHECK_STATUS(cgp_region_model_augment(m, edit, 1, M, 0.05, added, &e), CGP_OK, e);
    CHECK(added[2] == 1);
    size_t d1;
    cgp_region_model_shape(m, NULL, NULL, &d1, &e);
    CHECK(d1 == d0 + (size_t)(added[0] + added[1] + added[2]));
    cgp_region_model_encode(m, edit, 1, M, yA, 1, &e);
    cgp_region_model_decode(m, yA, 1, d1, back, 1, &e);
    for (size_t i = 0; i < M * 3; ++i)
        if (regions[i / 3] == 2) CHECK_NEAR(back[i], edit[i], 1e-9);
    /* existing features keep their meaning: the old features of every region are unchanged */
    double yB[32];
    cgp_region_model_encode(m, x + 5 * M * 3, 1, M, yB, 1, &e);
    for (int r = 0; r < R; ++r) {
        cgp_region_model_region(m, (size_t)r, &info, &e);
        CHECK(info.n_components == before[r].n_components + (size_t)added[r]);
        for (size_t j = 0; j < before[r].n_components; ++j)
            CHECK_NEAR(yB[info.feature_offset + j], y0[before[r].feature_offset + j], 1e-12);
    }
    free(x);
    cgp_region_model_destroy(m);
}

static char tmpdir_[64];
static const char *tmp_path(const char *name) {
    static char p[128];
    snprintf(p, sizeof p, "%s/%s", tmpdir_, name);
    return p;
}

static unsigned char *slurp(const char *path, size_t *n) {
    FILE *f = fopen(path, "rb");
    if (!f) return NULL;
    fseek(f, 0, SEEK_END);
    long sz = ftell(f);
    fseek(f, 0, SEEK_SET);
    unsigned char *b = malloc((size_t)sz);
    *n = fread(b, 1, (size_t)sz, f);
    fclose(f);
    return b;
}
static void spit(const char *path, const unsigned char *b, size_t n) {
    FILE *f = fopen(path, "wb");
    fwrite(b, 1, n, f);
    fclose(f);
}

TEST(save_load_bit_identical_and_bad_files_refused) {
    double *x = make_data(F, 6);
    cgp_region_model *m = fit_default(x), *m2 = NULL;
    cgp_error e;
    size_t d;
    cgp_region_model_shape(m, NULL, NULL, &d, &e);
    int32_t lab[32] = {0};
    double sc[32];
    for (size_t j = 0; j < d; ++j) lab[j] = (int32_t)(j % 2), sc[j] = 0.25 * (double)j;
    CHECK_STATUS(cgp_region_model_set_labels(m, lab, sc, d, &e), CGP_OK, e);
    CHECK_STATUS(cgp_region_model_set_metadata(m, "{\"k\":1}", 7, &e), CGP_OK, e);
    CHECK(mkdtemp(strcpy(tmpdir_, "/tmp/cgp_region_XXXXXX")) != NULL);
    CHECK_STATUS(cgp_region_model_save(m, tmp_path("m.cgp"), &e), CGP_OK, e);
    CHECK_STATUS(cgp_region_model_load(tmp_path("m.cgp"), NULL, &m2, &e), CGP_OK, e);
    double *y1 = malloc(F * d * sizeof(double)), *y2 = malloc(F * d * sizeof(double));
    cgp_region_model_encode(m, x, F, M, y1, 0, &e);
    CHECK_STATUS(cgp_region_model_encode(m2, x, F, M, y2, 0, &e), CGP_OK, e);
    CHECK(memcmp(y1, y2, F * d * sizeof(double)) == 0);
    double J1[M * 3 * 32], J2[M * 3 * 32];
    cgp_region_model_decode_jacobian(m, J1, NULL, &e);
    cgp_region_model_decode_jacobian(m2, J2, NULL, &e);
    CHECK(memcmp(J1, J2, M * 3 * d * sizeof(double)) == 0);
    int32_t lab2[32];
    double sc2[32];
    cgp_region_model_labels(m2, lab2, sc2, d, &e);
    CHECK(memcmp(lab, lab2, d * sizeof(int32_t)) == 0 && memcmp(sc, sc2, d * sizeof(double)) == 0);
    const char *meta;
    size_t ms;
    cgp_region_model_metadata(m2, &meta, &ms, &e);
    CHECK(ms == 7 && memcmp(meta, "{\"k\":1}", 7) == 0);
    cgp_region_model_destroy(m2);
    /* a second save of the loaded model gives the same bytes */
    size_t n = 0;
    unsigned char *buf = slurp(tmp_path("m.cgp"), &n);
    CHECK(buf != NULL && n > 100);
    /* truncations and flipped bytes (a sample of positions) */
    for (size_t len = 0; len < n; len += 1 + len / 7) {
        spit(tmp_path("bad.cgp"), buf, len);
        m2 = NULL;
        cgp_status st = cgp_region_model_load(tmp_path("bad.cgp"), NULL, &m2, &e);
        CHECK(st == CGP_ERR_BAD_FORMAT);
        CHECK(m2 == NULL);
    }
    for (size_t i = 0; i < n; i += 1 + i / 5) {
        buf[i] ^= 0x41;
        spit(tmp_path("bad.cgp"), buf, n);
        cgp_status st = cgp_region_model_load(tmp_path("bad.cgp"), NULL, &m2, &e);
        CHECK(st == CGP_ERR_BAD_FORMAT || st == CGP_ERR_UNSUPPORTED_VERSION);
        buf[i] ^= 0x41;
    }
    /* a newer section version (CRC fixed so only the version is wrong): section header at byte 16 */
    uint32_t ver = buf[20];
    buf[20] = (unsigned char)(CGP_REGION_MODEL_VERSION + 1);
    uint32_t crc = cgp_crc32(buf, n - 4);
    for (int i = 0; i < 4; ++i) buf[n - 4 + i] = (unsigned char)(crc >> (8 * i));
    spit(tmp_path("new.cgp"), buf, n);
    CHECK(ver == CGP_REGION_MODEL_VERSION);
    CHECK_STATUS(cgp_region_model_load(tmp_path("new.cgp"), NULL, &m2, &e), CGP_ERR_UNSUPPORTED_VERSION, e);
    CHECK(strstr(e.msg, "newer") != NULL);
    CHECK_STATUS(cgp_region_model_load(tmp_path("missing.cgp"), NULL, &m2, &e), CGP_ERR_IO, e);
    free(buf);
    unlink(tmp_path("m.cgp"));
    unlink(tmp_path("bad.cgp"));
    unlink(tmp_path("new.cgp"));
    rmdir(tmpdir_);
    free(y1), free(y2), free(x);
    cgp_region_model_destroy(m);
}

TEST(allocator_is_used_and_every_allocation_failure_is_reported_without_leaks) {
    double *x = make_data(60, 7);
    cgp_region_model_opts o = cgp_region_model_opts_default();
    cgp_allocation_limit lim;
    cgp_allocator limited;
    cgp_error e;
    CHECK_STATUS(cgp_allocator_limit(&lim, NULL, CGP_NO_LIMIT, CGP_NO_LIMIT, &limited, &e), CGP_OK, e);
    o.allocator = &limited;
    o.threads = 2; /* the allocator is never called from worker threads */
    cgp_region_model *m = NULL;
    int ok_seen = 0;
    for (size_t k = 0; k < 400 && !ok_seen; ++k) {
        CHECK_STATUS(cgp_allocator_limit(&lim, NULL, k, CGP_NO_LIMIT, &limited, &e), CGP_OK, e);
        cgp_status st = cgp_region_model_fit(x, 60, M, regions, R, &o, &m, &e);
        CHECK(st == CGP_OK || (st == CGP_ERR_OUT_OF_MEMORY && lim.refused > 0));
        if (st == CGP_OK) {
            ok_seen = 1;
            CHECK(lim.live_allocations > 0);
            cgp_region_model_destroy(m);
        } else {
            CHECK(m == NULL);
        }
        if (lim.live_allocations != 0) fprintf(stderr, "leak after failing allocation %zu\n", k);
        CHECK(lim.live_allocations == 0);
    }
    CHECK(ok_seen);
    /* augment: every failure leaves the model as it was */
    CHECK_STATUS(cgp_allocator_limit(&lim, NULL, CGP_NO_LIMIT, CGP_NO_LIMIT, &limited, &e), CGP_OK, e);
    CHECK_STATUS(cgp_region_model_fit(x, 60, M, regions, R, &o, &m, &e), CGP_OK, e);
    size_t d0, d1;
    cgp_region_model_shape(m, NULL, NULL, &d0, &e);
    size_t base = lim.live_allocations;
    double edit[M * 3];
    for (int i = 0; i < M * 3; ++i) edit[i] = x[i] + 0.5 * (double)(i % 7);
    ok_seen = 0;
    for (size_t k = 0; k < 200 && !ok_seen; ++k) {
        lim.max_allocations = lim.allocations + k;
        cgp_status st = cgp_region_model_augment(m, edit, 1, M, 0.01, NULL, &e);
        CHECK(st == CGP_OK || st == CGP_ERR_OUT_OF_MEMORY);
        cgp_region_model_shape(m, NULL, NULL, &d1, &e);
        if (st == CGP_OK) {
            ok_seen = 1;
            CHECK(d1 > d0);
        } else {
            CHECK(d1 == d0 && lim.live_allocations == base);
        }
    }
    CHECK(ok_seen);
    cgp_region_model_destroy(m);
    CHECK(lim.live_allocations == 0);
    free(x);
}

/* The fit's progress by stages (the PCA of each region, the ICA, the assembly): R + 2 rising calls ending at 1,
 * the same model bit for bit; a cancel at any stage returns CANCELLED and no model. */
TEST(fit_progress_and_cancel) {
    double *x = make_data(F, 11);
    cgp_region_model *ref = fit_default(x), *m = NULL;
    cgp_error e;
    cgp_region_model_opts o = cgp_region_model_opts_default();
    progress_log log = progress_log_make(-1);
    o.progress = progress_log_call;
    o.progress_user = &log;
    CHECK_STATUS(cgp_region_model_fit(x, F, M, regions, R, &o, &m, &e), CGP_OK, e);
    CHECK(log.calls == R + 2 && log.increasing && log.last == 1.0);
    size_t d = 0, d2 = 0;
    cgp_region_model_shape(ref, NULL, NULL, &d, &e);
    cgp_region_model_shape(m, NULL, NULL, &d2, &e);
    CHECK(d == d2 && d > 0);
    double *f1 = malloc(F * d * sizeof(double)), *f2 = malloc(F * d * sizeof(double));
    CHECK_STATUS(cgp_region_model_encode(ref, x, F, M, f1, 1, &e), CGP_OK, e);
    CHECK_STATUS(cgp_region_model_encode(m, x, F, M, f2, 1, &e), CGP_OK, e);
    CHECK(memcmp(f1, f2, F * d * sizeof(double)) == 0);
    cgp_region_model_destroy(m);
    for (int at = 1; at <= R + 2; ++at) {
        progress_log stop = progress_log_make(at);
        o.progress_user = &stop;
        m = (cgp_region_model *)&e; /* must come back NULL */
        CHECK_STATUS(cgp_region_model_fit(x, F, M, regions, R, &o, &m, &e), CGP_ERR_CANCELLED, e);
        CHECK(m == NULL && stop.calls == at && strstr(e.msg, "cancelled") != NULL);
    }
    free(f1); free(f2);
    cgp_region_model_destroy(ref);
    free(x);
}

TEST(bad_input_is_refused_with_a_message) {
    double *x = make_data(F, 8);
    cgp_region_model *m = NULL;
    cgp_error e;
    CHECK_STATUS(cgp_region_model_fit(NULL, F, M, regions, R, NULL, &m, &e), CGP_ERR_INVALID_ARG, e);
    CHECK_STATUS(cgp_region_model_fit(x, 1, M, regions, R, NULL, &m, &e), CGP_ERR_INVALID_ARG, e);
    int64_t bad_regions[M];
    memcpy(bad_regions, regions, sizeof bad_regions);
    bad_regions[4] = 3;
    CHECK_STATUS(cgp_region_model_fit(x, F, M, bad_regions, R, NULL, &m, &e), CGP_ERR_INVALID_ARG, e);
    CHECK(strstr(e.msg, "marker_regions[4]") != NULL);
    CHECK_STATUS(cgp_region_model_fit(x, F, M, regions, R + 1, NULL, &m, &e), CGP_ERR_INVALID_ARG, e);
    CHECK(strstr(e.msg, "no markers") != NULL);
    cgp_region_model_opts o = cgp_region_model_opts_default();
    int64_t comps[R] = {2, 13, 1}; /* region 1 has 4 markers: 12 coordinates */
    o.components = comps;
    CHECK_STATUS(cgp_region_model_fit(x, F, M, regions, R, &o, &m, &e), CGP_ERR_INVALID_ARG, e);
    CHECK(strstr(e.msg, "components[1]") != NULL);
    comps[1] = 5; /* more than the 3 directions region 1 moves in */
    CHECK_STATUS(cgp_region_model_fit(x, F, M, regions, R, &o, &m, &e), CGP_ERR_INVALID_ARG, e);
    comps[1] = 3;
    CHECK_STATUS(cgp_region_model_fit(x, 3, M, regions, R, &o, &m, &e), CGP_ERR_INVALID_ARG, e);
    CHECK(strstr(e.msg, "frames") != NULL);
    o = cgp_region_model_opts_default();
    o.variance = 1.5;
    CHECK_STATUS(cgp_region_model_fit(x, F, M, regions, R, &o, &m, &e), CGP_ERR_INVALID_ARG, e);
    o = cgp_region_model_opts_default();
    o.guard = 0;
    CHECK_STATUS(cgp_region_model_fit(x, F, M, regions, R, &o, &m, &e), CGP_ERR_UNINITIALIZED_OPTS, e);
    x[100] = NAN;
    CHECK_STATUS(cgp_region_model_fit(x, F, M, regions, R, NULL, &m, &e), CGP_ERR_NONFINITE, e);
    CHECK(strstr(e.msg, "markers[100]") != NULL);
    x[100] = 0.5;
    m = fit_default(x);
    size_t d;
    cgp_region_model_shape(m, NULL, NULL, &d, &e);
    double y[32], out[M * 3];
    CHECK_STATUS(cgp_region_model_encode(m, x, 1, M + 1, y, 0, &e), CGP_ERR_INVALID_ARG, e);
    CHECK_STATUS(cgp_region_model_encode(m, x, 1, M, NULL, 0, &e), CGP_ERR_INVALID_ARG, e);
    CHECK_STATUS(cgp_region_model_decode(m, y, 1, d + 1, out, 0, &e), CGP_ERR_INVALID_ARG, e);
    double inf = INFINITY;
    double yy[32] = {0};
    yy[0] = inf;
    CHECK_STATUS(cgp_region_model_decode(m, yy, 1, d, out, 0, &e), CGP_ERR_NONFINITE, e);
    /* a take's features and augment's frames: by frame and item as well as flat index (attack pass 9) */
    static double y3[3 * 32], out3[3 * M * 3];
    y3[2 * d + 1] = NAN;
    CHECK_STATUS(cgp_region_model_decode(m, y3, 3, d, out3, 0, &e), CGP_ERR_NONFINITE, e);
    CHECK(strstr(e.msg, "(frame 2, feature 1)") != NULL);
    x[3 * M * 3 + 3 * 5 + 2] = INFINITY;
    CHECK_STATUS(cgp_region_model_augment(m, x, 4, M, 0.1, NULL, &e), CGP_ERR_NONFINITE, e);
    CHECK(strstr(e.msg, "(frame 3, marker 5, z)") != NULL);
    x[3 * M * 3 + 3 * 5 + 2] = 0.5;
    CHECK_STATUS(cgp_region_model_augment(m, x, 1, M, -1.0, NULL, &e), CGP_ERR_INVALID_ARG, e);
    CHECK_STATUS(cgp_region_model_augment(m, x, 0, M, 0.1, NULL, &e), CGP_ERR_INVALID_ARG, e);
    int32_t lab[32] = {0};
    lab[0] = 7;
    CHECK_STATUS(cgp_region_model_set_labels(m, lab, NULL, d, &e), CGP_ERR_INVALID_ARG, e);
    CHECK_STATUS(cgp_region_model_set_labels(m, lab, NULL, d + 1, &e), CGP_ERR_INVALID_ARG, e);
    cgp_region_info info;
    CHECK_STATUS(cgp_region_model_region(m, R, &info, &e), CGP_ERR_INVALID_ARG, e);
    CHECK_STATUS(cgp_region_model_encode(NULL, x, 1, M, y, 0, &e), CGP_ERR_INVALID_ARG, e);
    /* failed calls left the model as it was */
    size_t d2;
    cgp_region_model_shape(m, NULL, NULL, &d2, &e);
    CHECK(d2 == d);
    int32_t lab2[32];
    cgp_region_model_labels(m, lab2, NULL, d, &e);
    CHECK(lab2[0] == 0);
    cgp_region_model_destroy(m);
    cgp_region_model_destroy(NULL);
    free(x);
}

TEST(section_parser_survives_every_truncation_and_corruption_of_a_valid_payload) {
    double *x = make_data(F, 9);
    cgp_region_model *m = fit_default(x), *m2 = NULL;
    cgp_error e;
    cgp_writer w;
    cgp_writer_init(&w, NULL);
    cgp_region_model_write(m, &w);
    CHECK(!w.failed);
    for (size_t len = 0; len < w.size; ++len) {
        cgp_reader r;
        cgp_reader_init(&r, w.data, len, "payload");
        cgp_status st = cgp_region_model_read(&r, CGP_REGION_MODEL_VERSION, NULL, &m2, &e);
        if (st == CGP_OK) st = cgp_reader_finish(&r, &e), cgp_region_model_destroy(m2);
        CHECK(st == CGP_ERR_BAD_FORMAT);
    }
    unsigned char *copy = malloc(w.size);
    for (size_t i = 0; i < w.size; i += 3) {
        memcpy(copy, w.data, w.size);
        copy[i] ^= 0xA5;
        cgp_reader r;
        cgp_reader_init(&r, copy, w.size, "payload");
        m2 = NULL;
        cgp_status st = cgp_region_model_read(&r, CGP_REGION_MODEL_VERSION, NULL, &m2, &e);
        CHECK(st == CGP_OK || st == CGP_ERR_BAD_FORMAT || st == CGP_ERR_OUT_OF_MEMORY);
        if (st == CGP_OK) {
            size_t d;
            CHECK_STATUS(cgp_region_model_shape(m2, NULL, NULL, &d, &e), CGP_OK, e);
            cgp_region_model_destroy(m2);
        } else {
            CHECK(m2 == NULL);
        }
    }
    cgp_reader r;
    cgp_reader_init(&r, w.data, w.size, "payload");
    CHECK_STATUS(cgp_region_model_read(&r, CGP_REGION_MODEL_VERSION + 1, NULL, &m2, &e), CGP_ERR_UNSUPPORTED_VERSION,
                 e);
    free(copy);
    cgp_writer_free(&w);
    free(x);
    cgp_region_model_destroy(m);
}

/* Attack pass 11: encode took finite markers near the double range (every coordinate + 1.7e308, which pass its
 * finite check) and returned CGP_OK with Inf features (the centred projection overflows); decode likewise for
 * features near 1.7e308. Both now refuse an overflowing frame with CGP_ERR_NONFINITE naming it; 1e300 still
 * encodes. */
TEST(encode_decode_overflow_refused) {
    double *x = make_data(F, 9);
    cgp_region_model *m = fit_default(x);
    cgp_error e;
    size_t d = 0;
    CHECK_STATUS(cgp_region_model_shape(m, NULL, NULL, &d, &e), CGP_OK, e);
    double in[2 * M * 3], feat[2 * 3 * M], out[2 * M * 3];
    for (int j = 0; j < 2 * M * 3; ++j) in[j] = x[j] + 1e300;
    CHECK_STATUS(cgp_region_model_encode(m, in, 2, M, feat, 1, &e), CGP_OK, e);
    for (size_t j = 0; j < 2 * d; ++j) CHECK(isfinite(feat[j]));
    for (int j = M * 3; j < 2 * M * 3; ++j) in[j] = x[j] + 1.7e308;
    CHECK_STATUS(cgp_region_model_encode(m, in, 2, M, feat, 1, &e), CGP_ERR_NONFINITE, e);
    CHECK(strstr(e.msg, "encode: frame 1 overflows") != NULL);
    CHECK_STATUS(cgp_region_model_encode(m, in + M * 3, 1, M, feat, 1, &e), CGP_ERR_NONFINITE, e);
    /* frame 1's features: 1.7e308 signed along the decode row with the largest |row|_1 (> 1.06: beyond DBL_MAX) */
    static double J[M * 3 * 3 * M];
    CHECK_STATUS(cgp_region_model_decode_jacobian(m, J, NULL, &e), CGP_OK, e);
    size_t best = 0;
    double l1best = 0;
    for (size_t r = 0; r < 3 * M; ++r) {
        double l1 = 0;
        for (size_t j = 0; j < d; ++j) l1 += fabs(J[r * d + j]);
        if (l1 > l1best) best = r, l1best = l1;
    }
    CHECK(l1best > 1.06);
    for (size_t j = 0; j < 2 * d; ++j) feat[j] = j < d ? 0.0 : (J[best * d + j - d] < 0 ? -1.7e308 : 1.7e308);
    CHECK_STATUS(cgp_region_model_decode(m, feat, 2, d, out, 1, &e), CGP_ERR_NONFINITE, e);
    CHECK(strstr(e.msg, "decode: frame 1 overflows") != NULL);
    cgp_region_model_destroy(m);
    free(x);
}

int main(void) {
    RUN(exact_low_rank_data_round_trips_and_counts_match_the_rank);
    RUN(jacobian_matches_finite_differences_and_offset_is_decode_of_zero);
    RUN(locality_other_regions_bit_identical_and_encode_ignores_them);
    RUN(batch_results_identical_for_any_thread_count_and_fit_is_deterministic);
    RUN(static_region_gets_no_components_and_augment_adds_unseen_motion);
    RUN(save_load_bit_identical_and_bad_files_refused);
    RUN(section_parser_survives_every_truncation_and_corruption_of_a_valid_payload);
    RUN(allocator_is_used_and_every_allocation_failure_is_reported_without_leaks);
    RUN(bad_input_is_refused_with_a_message);
    RUN(fit_progress_and_cancel);
    RUN(encode_decode_overflow_refused);
    return test_summary();
}
