/* The WebAssembly module's glue: the one call JavaScript cannot make portably with cgp.h alone. An editor's
 * options are a by-value struct whose layout is the compiler's business, so the module fills it here; every
 * other export is a cgp.h function called directly by bindings/wasm/cgp.mjs. */
#include <stddef.h>

#include "cgp/cgp.h"

/* An editor with the options a page can set: face NULL (markers only) or a loaded face file (the mesh, by
 * its basis: cgp_editor_create_face), use_guard (-1 the style's, 0, 1), vertex_type (cgp_vertex_type).
 * wasm32-wasi has no threads, so the editor makes scratch for one. */
CGP_API cgp_status cgp_wasm_editor_create(const cgp_style *style, const cgp_face *face, const double *target_neutral,
                                          int use_guard, int vertex_type, cgp_editor **out, cgp_error *err)
{
    cgp_editor_opts opts = cgp_editor_opts_default();
    opts.use_guard = use_guard;
    opts.vertex_type = vertex_type;
    opts.threads = 1;
    if (face) return cgp_editor_create_face(style, face, target_neutral, &opts, out, err);
    return cgp_editor_create(style, 0, NULL, 0, NULL, NULL, target_neutral, &opts, out, err);
}

/* sizeof(cgp_error) and where its message starts, so that JavaScript reads the report without assuming. */
CGP_API size_t cgp_wasm_error_size(void) { return sizeof(cgp_error); }
CGP_API size_t cgp_wasm_error_msg_offset(void) { return offsetof(cgp_error, msg); }
