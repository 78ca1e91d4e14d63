/* The runtime starts no threads; a thread count only sets how many lanes (workspaces) a caller's parallel-for
 * may use, at most CGP_MAX_LANES = 256 (cgp_runtime.h): an editor asked for thousands of threads takes at most
 * 256 workspaces, not one per requested thread (before, opts.threads = 100000 on the full sample face spent 40 s
 * allocating workspaces), and gives the same bits. */
#include "cgp/cgp_runtime.h"
#include "../c/test_macros.h"
#include "runtime_fixture.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>

int main(int argc, char **argv) {
    if (argc < 2) return 77;
    char path[4096];
    cgp_error e;
    cgp_style *style = NULL;
    cgp_face *face = NULL;
    snprintf(path, sizeof path, "%s/style.cgps", argv[1]);
    if (cgp_style_load(path, NULL, &style, &e) != CGP_OK) {
        printf("SKIP: no fixture in %s (%s)\n", argv[1], e.msg);
        return 77;
    }
    snprintf(path, sizeof path, "%s/face32.cgpf", argv[1]);
    CHECK_STATUS(cgp_face_load(path, NULL, &face, &e), CGP_OK, e);
    static double markers[FX_F * FX_M * 3], out1[FX_F * FX_M * 3], outn[FX_F * FX_M * 3];
    static double v1[FX_F * FX_NV * 3], vn[FX_F * FX_NV * 3];
    fixture_markers(markers);
    size_t peak[2] = {0, 0};
    const int threads[2] = {1, 4096};
    for (int k = 0; k < 2; ++k) {
        cgp_allocation_limit bytes; /* no limit: its live and peak byte counts */
        cgp_allocator sized;
        CHECK_STATUS(cgp_allocator_limit(&bytes, NULL, CGP_NO_LIMIT, CGP_NO_LIMIT, &sized, &e), CGP_OK, e);
        cgp_editor_opts o = cgp_editor_opts_default();
        o.allocator = &sized;
        o.threads = threads[k];
        cgp_editor *ed = NULL;
        CHECK_STATUS(cgp_editor_create_face(style, face, NULL, &o, &ed, &e), CGP_OK, e);
        CHECK_STATUS(cgp_editor_edit_sequence(ed, 0, FX_F, markers, k ? outn : out1, k ? vn : v1, NULL, NULL,
                                              threads[k], &e),
                     CGP_OK, e);
        cgp_editor_destroy(ed);
        peak[k] = bytes.peak_bytes;
        CHECK(bytes.live_bytes == 0 && bytes.live_allocations == 0);
    }
    printf("editor peak bytes: threads=1 %zu, threads=4096 %zu\n", peak[0], peak[1]);
    CHECK(peak[1] <= 256 * peak[0]);
    CHECK(memcmp(out1, outn, sizeof out1) == 0 && memcmp(v1, vn, sizeof v1) == 0);
    cgp_face_destroy(face);
    cgp_style_destroy(style);
    return test_summary();
}
