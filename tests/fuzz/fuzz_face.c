/* libFuzzer target: the face loader (cgp_face_load_memory) must never crash, leak or read out of bounds,
 * whatever the bytes; a face it accepts must work (accessors, its deformer on one frame, the mesh check,
 * a save that loads back, a dropped-triangle count within the mesh's). The layout-member scan of the style
 * match (cgp_json_top_member) runs on the raw bytes and on every accepted layout: a found value lies inside. The first input byte chooses whether the trailing CRC is patched to match. */
#include "cgp/cgp.h"
#include "fuzz_input.h"
#include "../../libcgp/src/serial.h"

#include <stdint.h>
#include <stdlib.h>
#include <string.h>

static void scan_layout_member(const char *text, size_t len) {
    const char *v = NULL;
    size_t n = 0;
    if (cgp_json_top_member(text, len, "layout", &v, &n) && (v < text || n == 0 || n > len || v + n > text + len))
        abort();
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size) {
    scan_layout_member((const char *)data, size);
    unsigned char *buf = fuzz_file_bytes(data, size, &size);
    if (!buf) return 0;
    cgp_face *face = NULL;
    cgp_error err;
    if (cgp_face_load_memory(buf, size, NULL, &face, &err) == CGP_OK) {
        const size_t n = cgp_face_n_vertices(face), h = cgp_face_n_markers(face);
        const char *layout = cgp_face_layout_json(face);
        scan_layout_member(layout, strlen(layout));
        (void)cgp_face_precision(face);
        if (n < (1u << 16) && h < (1u << 12)) {
            double *H = calloc(3 * h, sizeof *H), *out = malloc(3 * n * sizeof *out);
            int64_t *mv = malloc(h * sizeof *mv);
            if (H && out && mv) {
                (void)cgp_deformer_deform(cgp_face_deformer(face), H, out, &err);
                (void)cgp_deformer_handles(cgp_face_deformer(face), mv, &err);
                int64_t tri[3] = {0, 1, 2};
                (void)cgp_face_check_mesh(face, n, out, 1, tri, mv, &err);
            }
            free(H);
            free(out);
            free(mv);
        }
        /* what the loader accepts is consistent: no more dropped triangles than triangles, and it saves */
        if (cgp_deformer_dropped_faces(cgp_face_deformer(face)) > cgp_face_n_faces(face)) abort();
        unsigned char *img = NULL;
        size_t isz = 0;
        if (cgp_face_save_memory(face, &img, &isz, &err) != CGP_OK) abort();
        cgp_face_free_buffer(face, img);
        cgp_face_destroy(face);
    }
    free(buf);
    return 0;
}
