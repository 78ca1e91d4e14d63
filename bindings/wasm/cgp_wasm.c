/* The WebAssembly module's glue: the one call JavaScript cannot make portably with cgp.h alone. An editor's
 * options are a by-value struct whose layout is the compiler's business, so the module fills it here; every
 * other export is a cgp.h function called directly by bindings/wasm/cgp.mjs. */
#include <stddef.h>
#include <stdint.h>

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

/* Progress and cancellation (cgp_editor_set_progress): a C function pointer is an index into the module's
 * function table, which JavaScript cannot fill with its own function portably, so the module's callback is
 * this trampoline calling the host's import cgp.progress(token, fraction_done); cgp.mjs maps the token to the
 * call's JavaScript callback. token 0: no progress. */
__attribute__((import_module("cgp"), import_name("progress"))) extern int cgp_wasm_host_progress(int token,
                                                                                              double fraction);

static int cgp_wasm_progress(void *user, double fraction_done)
{
    return cgp_wasm_host_progress((int)(intptr_t)user, fraction_done);
}

CGP_API cgp_status cgp_wasm_editor_set_progress(cgp_editor *editor, int token, cgp_error *err)
{
    return cgp_editor_set_progress(editor, token ? cgp_wasm_progress : NULL, (void *)(intptr_t)token, err);
}

/* The weights path's rig with its solve options as scalars (a by-pointer struct the module fills). rig NULL
 * removes it. */
CGP_API cgp_status cgp_wasm_editor_set_rig(cgp_editor *editor, const cgp_rig *rig, double sparsity, double smooth,
                                           cgp_error *err)
{
    cgp_rig_solve_opts opts = cgp_rig_solve_opts_default();
    opts.sparsity = sparsity;
    opts.smooth = smooth;
    return cgp_editor_set_rig(editor, rig, &opts, err);
}

/* A constraint's parameters (weight, frame range; the kind's default tolerance and scale) written into p,
 * which JavaScript allocates with the size cgp_wasm_layout reports. */
CGP_API void cgp_wasm_constraint_params(cgp_constraint_params *p, double weight, int64_t frame_begin,
                                        int64_t frame_end)
{
    *p = cgp_constraint_params_default();
    p->weight = weight;
    p->frame_begin = frame_begin;
    p->frame_end = frame_end;
}

/* Sizes and offsets of the structs JavaScript reads, so that cgp.mjs assumes no layout. out[0..n): see the
 * order below (cgp.mjs's REPORT_FIELDS). Returns how many it wrote. */
CGP_API size_t cgp_wasm_layout(size_t *out, size_t n)
{
    const size_t solve = offsetof(cgp_editor_report, solve);
    const size_t v[] = {
        sizeof(cgp_editor_report),
        offsetof(cgp_editor_report, confidence),
        offsetof(cgp_editor_report, guard_factor),
        offsetof(cgp_editor_report, variance),
        offsetof(cgp_editor_report, novelty),
        solve + offsetof(cgp_solve_report, method),
        solve + offsetof(cgp_solve_report, iterations),
        solve + offsetof(cgp_solve_report, rounds),
        solve + offsetof(cgp_solve_report, n_constraints),
        solve + offsetof(cgp_solve_report, n_fixed),
        solve + offsetof(cgp_solve_report, all_met),
        solve + offsetof(cgp_solve_report, blend),
        solve + offsetof(cgp_solve_report, objective),
        solve + offsetof(cgp_solve_report, weight),
        solve + offsetof(cgp_solve_report, residual),
        solve + offsetof(cgp_solve_report, tolerance),
        solve + offsetof(cgp_solve_report, active),
        solve + offsetof(cgp_solve_report, exact),
        solve + offsetof(cgp_solve_report, met),
        solve + offsetof(cgp_solve_report, requested),
        sizeof(cgp_rig_report),
        offsetof(cgp_rig_report, residual),
        offsetof(cgp_rig_report, iterations),
        sizeof(cgp_constraint_params),
        CGP_SOLVER_MAX_CONSTRAINTS,
    };
    size_t k = 0;
    for (; k < n && k < sizeof v / sizeof v[0]; k++) out[k] = v[k];
    return k;
}
