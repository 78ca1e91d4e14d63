#define _POSIX_C_SOURCE 200809L
/* Hostile inputs to the face and style loaders, as an engine integrator could pass them: paths that are not
 * regular files (a FIFO must not block the loader, a folder must be an I/O error, not "out of memory"), and
 * crafted face files whose checksum is right but whose values are not. */
#include "cgp/cgp.h"
#include "test_macros.h"
#include "../runtime/runtime_fixture.h"

#include <math.h>
#include <pthread.h>
#include <signal.h>
#include <stdint.h>
#include <stdlib.h>
#include <sys/stat.h>
#include <unistd.h>

static double Vrest[FX_NV * 3];
static int64_t faces[2 * (FX_GW - 1) * (FX_GW - 1) * 3], mverts[FX_M];
static size_t n_faces;

/* CRC-32 (IEEE, reflected 0xEDB88320) written independently of serial.c, to re-seal a crafted file. */
static uint32_t crc32_ref(const unsigned char *p, size_t n) {
    uint32_t c = 0xFFFFFFFFu;
    for (size_t i = 0; i < n; ++i) {
        c ^= p[i];
        for (int b = 0; b < 8; ++b) c = (c >> 1) ^ (0xEDB88320u & (0u - (c & 1u)));
    }
    return c ^ 0xFFFFFFFFu;
}

static void reseal(unsigned char *bytes, size_t size) {
    const uint32_t c = crc32_ref(bytes, size - 4);
    for (int i = 0; i < 4; ++i) bytes[size - 4 + i] = (unsigned char)(c >> (8 * i));
}

static void put_u64(unsigned char *p, uint64_t v) {
    for (int i = 0; i < 8; ++i) p[i] = (unsigned char)(v >> (8 * i));
}

/* The offset of a section's payload in a container (magic, version, kind, count, then tag, version, u64 size). */
static size_t section_offset(const unsigned char *bytes, size_t size, const char tag[4]) {
    size_t pos = 16;
    while (pos + 16 <= size) {
        uint64_t len = 0;
        for (int i = 0; i < 8; ++i) len |= (uint64_t)bytes[pos + 8 + i] << (8 * i);
        if (memcmp(bytes + pos, tag, 4) == 0) return pos + 16;
        pos += 16 + (size_t)len;
    }
    return 0;
}

TEST(loaders_refuse_a_fifo_without_blocking) {
    char dir[] = "/tmp/cgp_test_hostile_XXXXXX";
    CHECK(mkdtemp(dir) != NULL);
    char fifo[64];
    snprintf(fifo, sizeof fifo, "%s/pipe.cgpf", dir);
    CHECK(mkfifo(fifo, 0600) == 0);
    alarm(20); /* a loader that blocks on the FIFO kills the test instead of hanging ctest */
    cgp_error e;
    cgp_face *face = NULL;
    cgp_style *style = NULL;
    CHECK_STATUS(cgp_face_load(fifo, NULL, &face, &e), CGP_ERR_IO, e);
    CHECK(face == NULL && strstr(e.msg, "not a regular file") != NULL);
    CHECK_STATUS(cgp_style_load(fifo, NULL, &style, &e), CGP_ERR_IO, e);
    CHECK(style == NULL && strstr(e.msg, "not a regular file") != NULL);
    alarm(0);
    unlink(fifo);
    /* a folder: an I/O error naming it, not an allocation of whatever size the folder's seek reports */
    CHECK_STATUS(cgp_face_load(dir, NULL, &face, &e), CGP_ERR_IO, e);
    CHECK(face == NULL && strstr(e.msg, "not a regular file") != NULL);
    CHECK_STATUS(cgp_style_load(dir, NULL, &style, &e), CGP_ERR_IO, e);
    CHECK(style == NULL);
    rmdir(dir);
}

/* A crafted face file, checksum re-sealed: the dropped-face count of the basis cannot exceed the faces. */
TEST(crafted_face_dropped_count) {
    cgp_error e;
    cgp_face *face = NULL, *back = NULL;
    CHECK_STATUS(cgp_face_create(FX_NV, Vrest, n_faces, faces, FX_M, mverts, NULL, NULL, &face, &e), CGP_OK, e);
    unsigned char *bytes = NULL;
    size_t size = 0;
    CHECK_STATUS(cgp_face_save_memory(face, &bytes, &size, &e), CGP_OK, e);
    const size_t fbas = section_offset(bytes, size, "FBAS");
    CHECK(fbas > 0);
    /* FBAS: u64 n, u64 h, u32 precision, u64 dropped */
    put_u64(bytes + fbas + 20, (uint64_t)n_faces);
    reseal(bytes, size);
    CHECK_STATUS(cgp_face_load_memory(bytes, size, NULL, &back, &e), CGP_OK, e); /* all dropped: still a count */
    CHECK(cgp_deformer_dropped_faces(cgp_face_deformer(back)) == n_faces);
    cgp_face_destroy(back);
    back = NULL;
    put_u64(bytes + fbas + 20, (uint64_t)n_faces + 1);
    reseal(bytes, size);
    CHECK_STATUS(cgp_face_load_memory(bytes, size, NULL, &back, &e), CGP_ERR_BAD_FORMAT, e);
    CHECK(back == NULL);
    put_u64(bytes + fbas + 20, UINT64_MAX);
    reseal(bytes, size);
    CHECK_STATUS(cgp_face_load_memory(bytes, size, NULL, &back, &e), CGP_ERR_BAD_FORMAT, e);
    CHECK(back == NULL);
    cgp_face_free_buffer(face, bytes);
    cgp_face_destroy(face);
}

/* Out of memory at every allocation in turn (cgp_allocation_limit walked over 0, 1, 2, ...): loading a face
 * (from memory and from a file), loading a style (memory, file), and making an editor (markers only, with a
 * rest mesh, on a face) fail with CGP_ERR_OUT_OF_MEMORY and a message, leave *out NULL, and free everything
 * they took; the first budget that suffices succeeds. */
static cgp_style *tiny_style(void) {
    static double markers[FX_F * FX_M * 3];
    fixture_markers(markers);
    int64_t regions[FX_M];
    for (int i = 0; i < FX_M; ++i) regions[i] = i / 4;
    cgp_error e;
    cgp_region_model *model = NULL;
    cgp_gp *gp = NULL;
    cgp_style *style = NULL;
    size_t d = 0;
    enum { NE = 4 };
    static double S[NE * 64], T[NE * 64], after[NE * FX_M * 3];
    if (cgp_region_model_fit(markers, FX_F, FX_M, regions, 3, NULL, &model, &e) != CGP_OK) exit(1);
    cgp_region_model_shape(model, NULL, NULL, &d, &e);
    for (int k = 0; k < NE; ++k)
        for (int j = 0; j < FX_M * 3; ++j) after[k * FX_M * 3 + j] = markers[k * 9 * FX_M * 3 + j] + 0.1 * sin(j + k);
    for (int k = 0; k < NE; ++k) cgp_region_model_encode(model, markers + k * 9 * FX_M * 3, 1, FX_M, S + k * d, 1, &e);
    cgp_region_model_encode(model, after, NE, FX_M, T, 1, &e);
    cgp_gp_create(NULL, &gp, &e);
    if (cgp_gp_fit(gp, NE, d, S, d, T, NULL, 1, &e) != CGP_OK) exit(1);
    if (cgp_style_create(model, gp, FX_M, markers, NULL, 30.0, NULL, &style, &e) != CGP_OK) exit(1);
    cgp_gp_destroy(gp);
    cgp_region_model_destroy(model);
    return style;
}

TEST(load_and_create_paths_out_of_memory) {
    cgp_error e;
    cgp_face *face = NULL;
    CHECK_STATUS(cgp_face_create(FX_NV, Vrest, n_faces, faces, FX_M, mverts, NULL, NULL, &face, &e), CGP_OK, e);
    unsigned char *bytes = NULL, *style_bytes = NULL;
    size_t size = 0, style_size = 0;
    CHECK_STATUS(cgp_face_save_memory(face, &bytes, &size, &e), CGP_OK, e);
    char path[] = "/tmp/cgp_test_face_oom_XXXXXX", style_path[] = "/tmp/cgp_test_style_oom_XXXXXX";
    int fd = mkstemp(path);
    CHECK(fd >= 0 && write(fd, bytes, size) == (ssize_t)size);
    close(fd);
    cgp_style *style = tiny_style();
    CHECK_STATUS(cgp_style_save_memory(style, &style_bytes, &style_size, &e), CGP_OK, e);
    fd = mkstemp(style_path);
    CHECK(fd >= 0 && write(fd, style_bytes, style_size) == (ssize_t)style_size);
    close(fd);
    cgp_allocation_limit lim;
    cgp_allocator limited;
    cgp_editor_opts o = cgp_editor_opts_default();
    o.allocator = &limited;
    o.threads = 2;
    static const char *names[] = {"face_load_memory", "face_load", "editor_create_face", "style_load_memory",
                                  "style_load", "editor_create (markers)", "editor_create (rest mesh)"};
    for (int which = 0; which < 7; ++which) {
        int done = 0, bad = 0;
        size_t fail_at;
        for (fail_at = 0; fail_at < 10000 && !done; ++fail_at) {
            CHECK_STATUS(cgp_allocator_limit(&lim, NULL, fail_at, CGP_NO_LIMIT, &limited, &e), CGP_OK, e);
            cgp_face *f = NULL;
            cgp_style *s = NULL;
            cgp_editor *ed = NULL;
            cgp_status st;
            e.msg[0] = '\0';
            switch (which) {
            case 0: st = cgp_face_load_memory(bytes, size, &limited, &f, &e); break;
            case 1: st = cgp_face_load(path, &limited, &f, &e); break;
            case 2: st = cgp_editor_create_face(style, face, NULL, &o, &ed, &e); break;
            case 3: st = cgp_style_load_memory(style_bytes, style_size, &limited, &s, &e); break;
            case 4: st = cgp_style_load(style_path, &limited, &s, &e); break;
            case 5: st = cgp_editor_create(style, 0, NULL, 0, NULL, NULL, NULL, &o, &ed, &e); break;
            default: st = cgp_editor_create(style, FX_NV, Vrest, n_faces, faces, mverts, NULL, &o, &ed, &e); break;
            }
            if (st == CGP_OK) {
                done = 1;
                bad |= (which < 2 ? f == NULL : which == 3 || which == 4 ? s == NULL : ed == NULL);
                bad |= lim.refused != 0;
                cgp_face_destroy(f);
                cgp_style_destroy(s);
                cgp_editor_destroy(ed);
            } else {
                int clean = st == CGP_ERR_OUT_OF_MEMORY && e.status == st && e.msg[0] != '\0' && lim.refused > 0 &&
                            f == NULL && s == NULL && ed == NULL;
                if (!clean) fprintf(stderr, "%s, allocation %zu: status %d, %s\n", names[which], fail_at, st, e.msg);
                bad |= !clean;
            }
            if (lim.live_allocations != 0)
                fprintf(stderr, "%s, allocation %zu: %zu blocks left\n", names[which], fail_at, lim.live_allocations);
            bad |= lim.live_allocations != 0;
        }
        /* the allocator was used (each path makes several allocations), so the failures above were real */
        CHECK(done && !bad && fail_at > 3);
        printf("%s: %zu allocations, each failed in turn\n", names[which], fail_at - 1);
    }
    unlink(path);
    unlink(style_path);
    cgp_style_free_buffer(style, style_bytes);
    cgp_style_destroy(style);
    cgp_face_free_buffer(face, bytes);
    cgp_face_destroy(face);
}

/* The documented sharing: one loaded face and style, an editor per thread made and used concurrently (and
 * cgp_face_check_mesh on the shared face meanwhile); every thread's output equals the single-thread run. */
enum { N_WORKERS = 4 };
typedef struct {
    const cgp_style *style;
    const cgp_face *face;
    const double *markers;
    double *markers_out;
    double *verts_out;
    int ok;
} worker_job;

static void *worker(void *arg) {
    worker_job *job = arg;
    cgp_error e;
    cgp_editor *ed = NULL;
    cgp_editor_opts o = cgp_editor_opts_default();
    o.threads = 1;
    job->ok = cgp_editor_create_face(job->style, job->face, NULL, &o, &ed, &e) == CGP_OK &&
              cgp_face_check_mesh(job->face, FX_NV, Vrest, n_faces, faces, mverts, &e) == CGP_OK &&
              cgp_editor_edit_sequence(ed, 0, FX_F, job->markers, job->markers_out, job->verts_out, NULL, NULL, 1,
                                       &e) == CGP_OK;
    cgp_editor_destroy(ed);
    return NULL;
}

TEST(shared_face_across_threads) {
    static double markers[FX_F * FX_M * 3], ref_m[FX_F * FX_M * 3], out_m[N_WORKERS][FX_F * FX_M * 3];
    static double ref_v[FX_F * FX_NV * 3], out_v[N_WORKERS][FX_F * FX_NV * 3];
    fixture_markers(markers);
    cgp_error e;
    cgp_face *face = NULL;
    CHECK_STATUS(cgp_face_create(FX_NV, Vrest, n_faces, faces, FX_M, mverts, NULL, NULL, &face, &e), CGP_OK, e);
    cgp_style *style = tiny_style();
    worker_job ref = {style, face, markers, ref_m, ref_v, 0};
    worker(&ref);
    CHECK(ref.ok);
    worker_job jobs[N_WORKERS];
    pthread_t tid[N_WORKERS];
    for (int t = 0; t < N_WORKERS; ++t) {
        jobs[t] = (worker_job){style, face, markers, out_m[t], out_v[t], 0};
        CHECK(pthread_create(&tid[t], NULL, worker, &jobs[t]) == 0);
    }
    for (int t = 0; t < N_WORKERS; ++t) {
        pthread_join(tid[t], NULL);
        CHECK(jobs[t].ok);
        CHECK(memcmp(out_m[t], ref_m, sizeof ref_m) == 0 && memcmp(out_v[t], ref_v, sizeof ref_v) == 0);
    }
    cgp_style_destroy(style);
    cgp_face_destroy(face);
}

/* Attack pass 11: a float64 face whose checksum is right but one basis weight is -1.5e308 (finite, so it loaded)
 * deformed ordinary handles to Inf / NaN vertices with CGP_OK, through the face's deformer and an editor on it.
 * Now a face holding such values has every call check its output: CGP_ERR_NONFINITE, naming the vertex. */
TEST(crafted_face_huge_weight_refused_per_call) {
    cgp_error e;
    cgp_deformer_opts o = cgp_deformer_opts_default();
    o.precision = CGP_DEFORMER_FLOAT64;
    cgp_face *face = NULL, *bad = NULL;
    CHECK_STATUS(cgp_face_create(FX_NV, Vrest, n_faces, faces, FX_M, mverts, NULL, &o, &face, &e), CGP_OK, e);
    if (!face) return;
    static double W[FX_NV * FX_M];
    CHECK_STATUS(cgp_deformer_basis(cgp_face_deformer(face), W, &e), CGP_OK, e);
    unsigned char *bytes = NULL;
    size_t size = 0;
    CHECK_STATUS(cgp_face_save_memory(face, &bytes, &size, &e), CGP_OK, e);
    /* the largest weight below 1: its 8 bytes found in the file (stored as is) and made -1.5e308 */
    size_t best = 0;
    double wbest = 0.0;
    for (size_t i = 0; i < FX_NV * FX_M; ++i)
        if (fabs(W[i]) > wbest && fabs(W[i]) < 1.0) best = i, wbest = fabs(W[i]);
    size_t at = SIZE_MAX;
    for (size_t p = 0; p + 8 <= size; ++p) /* the last copy: the basis section's (not a metadata value) */
        if (memcmp(bytes + p, &W[best], 8) == 0) at = p;
    CHECK(at != SIZE_MAX);
    if (at != SIZE_MAX) {
        const double huge = -1.5e308;
        memcpy(bytes + at, &huge, 8);
        reseal(bytes, size);
        CHECK_STATUS(cgp_face_load_memory(bytes, size, NULL, &bad, &e), CGP_OK, e);
    }
    if (bad) {
        double H[FX_M * 3], out[FX_NV * 3];
        for (int k = 0; k < FX_M; ++k)
            for (int c = 0; c < 3; ++c) H[3 * k + c] = Vrest[3 * mverts[k] + c] + 2.0 + 0.3 * c; /* offsets >= 2: W H overflows */
        CHECK_STATUS(cgp_deformer_deform(cgp_face_deformer(bad), H, out, &e), CGP_ERR_NONFINITE, e);
        CHECK(strstr(e.msg, "overflows") != NULL);
        CHECK_STATUS(cgp_deformer_deform(cgp_face_deformer(face), H, out, &e), CGP_OK, e);
    }
    cgp_face_destroy(bad);
    cgp_face_free_buffer(face, bytes);
    cgp_face_destroy(face);
}

int main(void) {
    n_faces = fixture_mesh(Vrest, faces, mverts);
    RUN(loaders_refuse_a_fifo_without_blocking);
    RUN(crafted_face_dropped_count);
    RUN(load_and_create_paths_out_of_memory);
    RUN(shared_face_across_threads);
    RUN(crafted_face_huge_weight_refused_per_call);
    return test_summary();
}
