/* libFuzzer target: the style loader (cgp_style_load_memory) must never crash, leak or read out of bounds,
 * whatever the bytes; a style it accepts must work (accessors, an editor, one frame). The first input byte
 * chooses whether the trailing CRC is patched to match (so the fuzzer reaches the section readers). */
#include "cgp/cgp.h"
#include "../../libcgp/src/serial.h"
#include "fuzz_input.h"

#include <stdint.h>
#include <stdlib.h>
#include <string.h>

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size) {
    unsigned char *buf = fuzz_file_bytes(data, size, &size);
    if (!buf) return 0;
    cgp_style *style = NULL;
    cgp_error err;
    if (cgp_style_load_memory(buf, size, NULL, &style, &err) == CGP_OK) {
        size_t M = cgp_style_n_markers(style);
        (void)cgp_style_layout_json(style);
        (void)cgp_style_fps(style);
        if (M > 0 && M < 4096) {
            cgp_editor *ed = NULL;
            cgp_editor_opts o = cgp_editor_opts_default();
            o.threads = 1;
            if (cgp_editor_create(style, 0, NULL, 0, NULL, NULL, NULL, &o, &ed, &err) == CGP_OK) {
                double *m = malloc(2 * 3 * M * sizeof *m);
                if (m) {
                    memcpy(m, cgp_style_source_neutral(style), 3 * M * sizeof *m);
                    double c;
                    (void)cgp_editor_edit_frame(ed, 0, m, m + 3 * M, NULL, &c, NULL, &err);
                    free(m);
                }
                cgp_editor_destroy(ed);
            }
        }
        unsigned char *out = NULL;
        size_t n = 0;
        if (cgp_style_save_memory(style, &out, &n, &err) == CGP_OK) cgp_style_free_buffer(style, out);
        cgp_style_destroy(style);
    }
    free(buf);
    return 0;
}
