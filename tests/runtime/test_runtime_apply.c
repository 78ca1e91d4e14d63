/* libcgp_runtime against the full library: the style and faces written by make_runtime_fixture (full
 * library) applied here give the full library's results bit for bit on every path (ref.bin), bad input
 * gives its statuses and messages (bad.bin), and what the runtime leaves out is refused with a message.
 * Usage: test_runtime_apply DIR (exit 77, skipped, when DIR holds no fixture). */
#include "runtime_fixture.h"

#include <stdint.h>

static int failures = 0;
#define CHECK(cond)                                                                                      \
    do {                                                                                                 \
        if (!(cond)) {                                                                                   \
            ++failures;                                                                                  \
            fprintf(stderr, "%s:%d: CHECK failed: %s\n", __FILE__, __LINE__, #cond);                     \
        }                                                                                                \
    } while (0)

static unsigned char *read_all(const char *dir, const char *name, size_t *size) {
    char path[4096];
    snprintf(path, sizeof path, "%s/%s", dir, name);
    FILE *f = fopen(path, "rb");
    if (!f) return NULL;
    fseek(f, 0, SEEK_END);
    long n = ftell(f);
    fseek(f, 0, SEEK_SET);
    unsigned char *p = n > 0 ? malloc((size_t)n) : NULL;
    if (p && fread(p, 1, (size_t)n, f) != (size_t)n) {
        free(p);
        p = NULL;
    }
    fclose(f);
    *size = p ? (size_t)n : 0;
    return p;
}

/* CRC-32 (IEEE, reflected, bit by bit): the reference the container's checksum is compared with. */
static uint32_t crc32_ref(const unsigned char *p, size_t n) {
    uint32_t c = 0xFFFFFFFFu;
    for (size_t i = 0; i < n; ++i) {
        c ^= p[i];
        for (int k = 0; k < 8; ++k) c = (c >> 1) ^ (0xEDB88320u & (0u - (c & 1u)));
    }
    return c ^ 0xFFFFFFFFu;
}

static void put_u32(unsigned char *p, uint32_t v) {
    for (int i = 0; i < 4; ++i) p[i] = (unsigned char)(v >> (8 * i));
}

static int count_diff(const void *a, const void *b, size_t bytes, size_t elem) {
    int n = 0;
    for (size_t i = 0; i < bytes; i += elem) n += memcmp((const char *)a + i, (const char *)b + i, elem) != 0;
    return n;
}

int main(int argc, char **argv) {
    if (argc != 2) {
        fprintf(stderr, "usage: %s FIXTURE_DIR\n", argv[0]);
        return 2;
    }
    const char *dir = argv[1];
    size_t ref_size = 0, bad_size = 0, style_size = 0, face_size = 0;
    unsigned char *ref = read_all(dir, "ref.bin", &ref_size), *badref = read_all(dir, "bad.bin", &bad_size);
    unsigned char *style_bytes = read_all(dir, "style.cgps", &style_size);
    unsigned char *face_bytes = read_all(dir, "face32.cgpf", &face_size);
    if (!ref || !badref || !style_bytes || !face_bytes) {
        printf("SKIP: no fixture in %s (make test-runtime writes it with the full library's make_runtime_fixture)\n",
               dir);
        return 77;
    }
    CHECK(ref_size == sizeof(fixture_out) && bad_size == sizeof(fixture_bad));
    cgp_error e;
    cgp_style *style = NULL;
    cgp_face *f32 = NULL, *f64 = NULL;
    char path[4096];
    /* the style from memory (an engine's asset package), the faces from files */
    CHECK(cgp_style_load_memory(style_bytes, style_size, NULL, &style, &e) == CGP_OK);
    snprintf(path, sizeof path, "%s/face32.cgpf", dir);
    CHECK(cgp_face_load(path, NULL, &f32, &e) == CGP_OK);
    CHECK(cgp_face_load_memory(face_bytes, face_size, NULL, &f64, &e) == CGP_OK);
    cgp_face_destroy(f64);
    f64 = NULL;
    snprintf(path, sizeof path, "%s/face64.cgpf", dir);
    CHECK(cgp_face_load(path, NULL, &f64, &e) == CGP_OK);
    if (!style || !f32 || !f64) {
        fprintf(stderr, "loading failed: %s\n", e.msg);
        return 1;
    }
    CHECK(cgp_face_n_vertices(f32) == FX_NV && cgp_face_n_markers(f32) == FX_M);
    CHECK(cgp_face_precision(f32) == CGP_DEFORMER_FLOAT32 && cgp_face_precision(f64) == CGP_DEFORMER_FLOAT64);

    /* every path, bit for bit */
    static fixture_out out;
    CHECK(fixture_apply(style, f32, f64, &out) == 0);
    const fixture_out *r = (const fixture_out *)ref;
    struct {
        const char *name;
        const void *a, *b;
        size_t bytes, elem;
    } parts[] = {
        {"markers, no constraints", out.markers_plain, r->markers_plain, sizeof out.markers_plain, 8},
        {"vertices float32", out.verts_f32, r->verts_f32, sizeof out.verts_f32, 4},
        {"markers, 3 constraints", out.markers_c3, r->markers_c3, sizeof out.markers_c3, 8},
        {"vertices float64", out.verts_f64, r->verts_f64, sizeof out.verts_f64, 8},
        {"confidence", out.conf, r->conf, sizeof out.conf, 8},
        {"weights", out.weights, r->weights, sizeof out.weights, 8},
        {"weights, 3 rig chunks", out.weights_chunked, r->weights_chunked, sizeof out.weights_chunked, 8},
        {"weights, smooth", out.weights_smooth, r->weights_smooth, sizeof out.weights_smooth, 8},
        {"markers, retargeted", out.markers_retarget, r->markers_retarget, sizeof out.markers_retarget, 8},
        {"similarity fit", out.sim, r->sim, sizeof out.sim, 8},
    };
    for (size_t i = 0; i < sizeof parts / sizeof parts[0]; ++i) {
        int nd = count_diff(parts[i].a, parts[i].b, parts[i].bytes, parts[i].elem);
        printf("%-26s %6zu values, %d differ from the full library\n", parts[i].name, parts[i].bytes / parts[i].elem,
               nd);
        CHECK(nd == 0);
    }
    /* the outputs are edits, not copies of the input */
    static double m[FX_F * FX_M * 3];
    fixture_markers(m);
    double moved = 0;
    for (size_t i = 0; i < sizeof m / sizeof m[0]; ++i) moved = fmax(moved, fabs(out.markers_c3[i] - m[i]));
    CHECK(moved > 1e-3);

    /* a style with the Matern kernel: the runtime's Matern predict, bit for bit, and not the SE's numbers */
    size_t mref_size = 0, ms_size = 0;
    unsigned char *mref = read_all(dir, "ref_matern.bin", &mref_size), *ms_bytes = read_all(dir, "style_matern.cgps", &ms_size);
    CHECK(mref && ms_bytes && mref_size == sizeof(fixture_matern_out));
    if (mref && ms_bytes && mref_size == sizeof(fixture_matern_out)) {
        cgp_style *ms = NULL;
        static fixture_matern_out mout;
        CHECK(cgp_style_load_memory(ms_bytes, ms_size, NULL, &ms, &e) == CGP_OK);
        CHECK(ms && fixture_apply_matern(ms, f32, &mout) == 0);
        const fixture_matern_out *mr = (const fixture_matern_out *)mref;
        int nd = count_diff(mout.markers, mr->markers, sizeof mout.markers, 8) +
                 count_diff(mout.verts, mr->verts, sizeof mout.verts, 4) + count_diff(mout.conf, mr->conf, sizeof mout.conf, 8);
        printf("%-26s %6zu values, %d differ from the full library\n", "Matern style, per frame",
               sizeof mout.markers / 8 + sizeof mout.verts / 4 + FX_F, nd);
        CHECK(nd == 0);
        static fixture_matern_out se; /* the SE style on the same path */
        CHECK(fixture_apply_matern(style, f32, &se) == 0);
        CHECK(count_diff(mout.markers, se.markers, sizeof mout.markers, 8) > 0);
        cgp_style_destroy(ms);
    }
    free(mref);
    free(ms_bytes);

    /* bad input: the full library's statuses and messages */
    static fixture_bad bad;
    fixture_bad_calls(style, f32, &bad);
    const fixture_bad *br = (const fixture_bad *)badref;
    for (int k = 0; k < FX_BAD; ++k) {
        if (bad.status[k] != br->status[k] || strcmp(bad.msg[k], br->msg[k]) != 0) {
            fprintf(stderr, "bad call %d: runtime %d '%s', full library %d '%s'\n", k, bad.status[k], bad.msg[k],
                    br->status[k], br->msg[k]);
            ++failures;
        }
        CHECK(k == 1 || bad.status[k] != CGP_OK);
    }

    /* faces made for another layout or marker count are refused */
    cgp_editor *ed = NULL;
    const char *mismatched[2] = {"face_layout.cgpf", "face_markers.cgpf"};
    for (int i = 0; i < 2; ++i) {
        cgp_face *fo = NULL;
        snprintf(path, sizeof path, "%s/%s", dir, mismatched[i]);
        CHECK(cgp_face_load(path, NULL, &fo, &e) == CGP_OK);
        CHECK(cgp_editor_create_face(style, fo, NULL, NULL, &ed, &e) == CGP_ERR_INVALID_ARG && ed == NULL);
        CHECK(strstr(e.msg, "face file") != NULL);
        printf("mismatched face %s: %s\n", mismatched[i], e.msg);
        cgp_face_destroy(fo);
    }
    /* damaged and newer face files */
    unsigned char *dam = malloc(face_size);
    memcpy(dam, face_bytes, face_size);
    dam[face_size / 2] ^= 0x40;
    cgp_face *fb = NULL;
    CHECK(cgp_face_load_memory(dam, face_size, NULL, &fb, &e) == CGP_ERR_BAD_FORMAT && fb == NULL);
    memcpy(dam, face_bytes, face_size);
    put_u32(dam + 20, 99); /* the first section's version */
    put_u32(dam + face_size - 4, crc32_ref(dam, face_size - 4));
    CHECK(cgp_face_load_memory(dam, face_size, NULL, &fb, &e) == CGP_ERR_UNSUPPORTED_VERSION && fb == NULL);
    printf("newer face file: %s\n", e.msg);
    CHECK(cgp_face_load_memory(face_bytes, face_size - 9, NULL, &fb, &e) == CGP_ERR_BAD_FORMAT && fb == NULL);
    free(dam);

    /* what the runtime leaves out is refused with a message saying so */
    static double V[FX_NV * 3];
    static int64_t F[2 * (FX_GW - 1) * (FX_GW - 1) * 3], mv[FX_M];
    const size_t nf = fixture_mesh(V, F, mv);
    CHECK(cgp_editor_create(style, FX_NV, V, nf, F, mv, NULL, NULL, &ed, &e) == CGP_ERR_INVALID_ARG && ed == NULL);
    CHECK(strstr(e.msg, "cgp_editor_create_face") != NULL);
    cgp_editor_opts eo = cgp_editor_opts_default();
    eo.solver.method = CGP_SOLVER_SLSQP;
    CHECK(cgp_editor_create_face(style, f32, NULL, &eo, &ed, &e) == CGP_ERR_INVALID_ARG && ed == NULL);
    CHECK(strstr(e.msg, "runtime") != NULL);
    printf("SLSQP in the runtime: %s\n", e.msg);

    cgp_face_destroy(f32);
    cgp_face_destroy(f64);
    cgp_style_destroy(style);
    free(ref);
    free(badref);
    free(style_bytes);
    free(face_bytes);
    printf("%s\n", failures ? "FAILED" : "OK");
    return failures ? 1 : 0;
}
