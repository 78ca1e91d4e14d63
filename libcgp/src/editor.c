/* The engine-facing editor: a style applied frame by frame (retarget -> encode -> GP -> guard -> solve ->
 * delta decode -> back to the target face -> thin-shell mesh), with every buffer preallocated at create.
 * The algorithm is exactly cgp.StyleModel.apply / EditSession.apply of the Python package. */
#include "internal.h"
#include "face.h"
#include "rig_internal.h"

#include <math.h>
#include <stdatomic.h>
#include <stdint.h>
#include <stdio.h>
#include <string.h>

typedef struct editor_ws {
    cgp_solver_scratch *scratch;
    double *src, *delta; /* 3M */
    double *x, *U, *y;   /* d */
    float *hf;           /* 3M: float32 handle positions */
    cgp_error err;
    long long bad;       /* a sequence block's lowest failing frame on this workspace (-1: none), its error: */
    cgp_error bad_err;
    cgp_rig_scratch *rig_scratch; /* the weights path (cgp_editor_set_rig) */
    double *rig_in, *rig_out;     /* 3M each: the rig's markers of weights_in, the edited markers */
    double *rig_prior;            /* K: the weight-space GP's prediction (WEIGHTS / BOTH) */
    size_t novelty_hint;          /* the guard's nearest source frame of this workspace's last frame (speed only) */
} editor_ws;

struct cgp_editor {
    cgp_allocator alloc;
    const cgp_style *style;
    const cgp_region_model *model;
    const cgp_gp *gp;
    size_t M, d, R, n_vertices;
    double magnitude; /* theta2 */
    int use_guard;
    const cgp_style_novelty *novelty; /* the style's source performance (NULL: none, or the guard off) */
    cgp_solver *solver;
    const cgp_constraints *constraints; /* NULL: none */
    double *J;        /* 3M x d */
    size_t *jlo, *jhi; /* per row of J: its non-zero columns lie in [jlo, jhi) */
    int identity;     /* retarget */
    double rot[9], scale;
    double *k;        /* M: per-marker region scale */
    const double *src_neutral;
    double *tgt_neutral; /* 3M (identity: unused) */
    cgp_deformer *deformer;
    int vertex_type;
    int n_ws;
    editor_ws *ws;
    cgp_team *team;              /* n_ws - 1 helper threads of the sequence calls, asleep between calls */
    cgp_parallel_for pf;         /* opts.parallel_for (run NULL: the team) */
    const cgp_rig *rig;          /* NULL: no weights path */
    cgp_rig_solve_opts rig_opts;
    int weight_space;            /* cgp_editor_set_weight_space (CGP_WEIGHT_SPACE_STYLE: the style's) */
    cgp_progress_fn progress;    /* NULL: none (cgp_editor_set_progress) */
    void *progress_user;
    int in_progress;             /* 1 while the progress callback runs: the editor's calls refuse (not_reentered) */
    size_t n_keys;               /* cgp_editor_set_key_frames (0: none); both arrays borrowed */
    const int64_t *key_frames;   /* n_keys, strictly increasing */
    const double *key_markers;   /* n_keys x M x 3 */
};

/* Sequence calls run their frames in blocks of this many: the progress callback is asked between blocks, on the
 * calling thread, so a host can cancel a long sequence without any per-frame cost. */
#define EDITOR_PROGRESS_BLOCK 256

/* One frame i of a sequence call (the markers or the weights path), on workspace w. */
typedef cgp_status (*editor_frame_fn)(const cgp_editor *e, editor_ws *w, size_t i, const void *ctx);

/* Frames [0, frames) over nt lanes in runs of `run` frames (1: every frame on its own; CGP_RIG_CHUNK: the
 * weights path's chunks, each run in order on one lane), block by block with the progress callback between
 * blocks; on a failure the lowest failing frame's error, as "frame N: ..." (a run stops at its failing frame:
 * the frames after it start from it). Runs are independent and start where the thread count does not move
 * them, so the result is bit-identical for any nt, any executor and any block size. */
typedef struct frames_ctx {
    const cgp_editor *e;
    editor_frame_fn fn;
    const void *ctx;
    size_t b0, b1, run;
} frames_ctx;

static void frames_chunk(void *vctx, int lane, size_t r0, size_t r1) {
    const frames_ctx *cx = vctx;
    editor_ws *w = &cx->e->ws[lane];
    for (size_t r = r0; r < r1; ++r) {
        const size_t i0 = cx->b0 + r * cx->run, i1 = i0 + cx->run < cx->b1 ? i0 + cx->run : cx->b1;
        for (size_t i = i0; i < i1; ++i)
            if (cx->fn(cx->e, w, i, cx->ctx) != CGP_OK) {
                if (w->bad < 0 || (long long)i < w->bad) {
                    w->bad = (long long)i;
                    w->bad_err = w->err;
                }
                if (cx->run > 1) break;
            }
    }
}

/* a progress block is a whole number of rig chunks: a block boundary never cuts a chunk */
_Static_assert(EDITOR_PROGRESS_BLOCK % CGP_RIG_CHUNK == 0, "progress blocks of whole rig chunks");

/* The host's progress callback, on the calling thread, the editor's calls refused while it runs. */
static int ask_progress(cgp_editor *e, double fraction) {
    e->in_progress = 1;
    const int stop = e->progress(e->progress_user, fraction);
    e->in_progress = 0;
    return stop;
}

/* units: the call's work in frames' worth, for progress (frames; more when the rig's passes follow) */
static cgp_status run_frames_in_runs(cgp_editor *e, int64_t first_frame, size_t frames, size_t run, size_t units,
                                     int nt, editor_frame_fn fn, const void *ctx, cgp_error *err) {
    for (size_t b0 = 0; b0 < frames; b0 += EDITOR_PROGRESS_BLOCK) {
        const size_t b1 = frames - b0 < EDITOR_PROGRESS_BLOCK ? frames : b0 + EDITOR_PROGRESS_BLOCK;
        for (int t = 0; t < nt; ++t) e->ws[t].bad = -1;
        frames_ctx cx = {.e = e, .fn = fn, .ctx = ctx, .b0 = b0, .b1 = b1, .run = run};
        cgp_parallel_chunks(&e->pf, e->team, nt, (b1 - b0 + run - 1) / run, run == 1 ? 4 : 1, frames_chunk, &cx);
        long long bad = -1;
        int bt = 0;
        for (int t = 0; t < nt; ++t)
            if (e->ws[t].bad >= 0 && (bad < 0 || e->ws[t].bad < bad)) {
                bad = e->ws[t].bad;
                bt = t;
            }
        if (bad >= 0)
            return cgp_fail(err, e->ws[bt].bad_err.status, "frame %lld: %s", (long long)(first_frame + bad),
                            e->ws[bt].bad_err.msg);
        if (e->progress && ask_progress(e, (double)b1 / (double)units))
            return cgp_fail(err, CGP_ERR_CANCELLED, "cancelled by the progress callback after %zu of %zu frames", b1,
                            frames);
    }
    return CGP_OK;
}

/* A call on the editor from its own progress callback would change (set_rig(NULL): free) what the running
 * sequence call uses, or share its workspaces: refused with a status, for every non-const entry point. */
static cgp_status not_reentered(const cgp_editor *e, cgp_error *err) {
    if (e->in_progress)
        return cgp_fail(err, CGP_ERR_BAD_STATE, "editor: called from its own progress callback");
    return CGP_OK;
}

cgp_status cgp_editor_set_progress(cgp_editor *e, cgp_progress_fn progress, void *user, cgp_error *err) {
    CGP_CHECK_NOT_NULL(err, e, "editor");
    CGP_TRY(not_reentered(e, err));
    e->progress = progress;
    e->progress_user = progress ? user : NULL;
    cgp_ok(err);
    return CGP_OK;
}

cgp_editor_opts cgp_editor_opts_default(void) {
    cgp_editor_opts o;
    memset(&o, 0, sizeof o);
    o.guard = CGP_OPTS_GUARD;
    o.use_guard = -1;
    o.solver = cgp_solver_opts_default();
    o.stretch = 1.0;
    o.bend = 1.0;
    o.deformer_mode = CGP_DEFORMER_MODE_BASIS;
    o.deformer_precision = CGP_DEFORMER_FLOAT32;
    o.vertex_type = CGP_VERTEX_F64;
    o.threads = 0;
    o.allocator = NULL;
    return o;
}

/* The similarity fit of retargeting (Umeyama 1991): cgp_similarity_fit, in dense.c. */

/* ---------------------------------------------------------------- create / destroy */

void cgp_editor_destroy(cgp_editor *e) {
    if (e == NULL) return;
    cgp_allocator a = e->alloc;
    cgp_team_free(e->team);
    if (e->ws) {
        for (int t = 0; t < e->n_ws; ++t) {
            editor_ws *w = &e->ws[t];
            cgp_solver_scratch_destroy(w->scratch);
            cgp_free(&a, w->src);
            cgp_free(&a, w->delta);
            cgp_free(&a, w->x);
            cgp_free(&a, w->U);
            cgp_free(&a, w->y);
            cgp_free(&a, w->hf);
            cgp_rig_scratch_destroy(w->rig_scratch);
            cgp_free(&a, w->rig_in);
            cgp_free(&a, w->rig_out);
            cgp_free(&a, w->rig_prior);
        }
        cgp_free(&a, e->ws);
    }
    cgp_solver_destroy(e->solver);
    cgp_deformer_destroy(e->deformer);
    cgp_free(&a, e->J);
    cgp_free(&a, e->jlo);
    cgp_free(&a, e->jhi);
    cgp_free(&a, e->k);
    cgp_free(&a, e->tgt_neutral);
    cgp_free(&a, e);
}

#define OOM(what) cgp_fail(err, CGP_ERR_OUT_OF_MEMORY, "cgp_editor_create: out of memory (%s)", what)

/* Section 4.2: the target neutral aligned to the source neutral (R, s), then per-region scales k_r. */
static cgp_status setup_retarget(cgp_editor *e, const double *target_neutral, cgp_error *err) {
    size_t M = e->M;
    for (size_t i = 0; i < M; ++i) e->k[i] = 1.0;
    memset(e->rot, 0, sizeof e->rot);
    e->rot[0] = e->rot[4] = e->rot[8] = 1.0;
    e->scale = 1.0;
    e->identity = 1;
    if (target_neutral == NULL) return CGP_OK;
    for (size_t i = 0; i < 3 * M; ++i)
        if (target_neutral[i] != e->src_neutral[i]) e->identity = 0;
    if (e->identity) return CGP_OK;
    memcpy(e->tgt_neutral, target_neutral, 3 * M * sizeof(double));
    double t[3];
    CGP_TRY(cgp_similarity_fit(M, target_neutral, e->src_neutral, e->rot, &e->scale, t, err));
    int64_t *mr = cgp_alloc_array(&e->alloc, M, sizeof *mr);
    double *aligned = cgp_alloc_array(&e->alloc, 3 * M, sizeof *aligned);
    if (!mr || !aligned) {
        cgp_free(&e->alloc, mr);
        cgp_free(&e->alloc, aligned);
        return OOM("retarget");
    }
    cgp_status st = cgp_region_model_regions(e->model, mr, M, NULL, 0, err);
    if (st == CGP_OK) {
        for (size_t i = 0; i < M; ++i)
            for (int r = 0; r < 3; ++r) {
                double v = 0;
                for (int c = 0; c < 3; ++c) v += e->scale * target_neutral[3 * i + c] * e->rot[3 * r + c];
                aligned[3 * i + r] = v + t[r];
            }
        for (size_t reg = 0; reg < e->R; ++reg) {
            size_t cnt = 0;
            double ms[3] = {0, 0, 0}, mt[3] = {0, 0, 0};
            for (size_t i = 0; i < M; ++i)
                if ((size_t)mr[i] == reg) {
                    ++cnt;
                    for (int c = 0; c < 3; ++c) {
                        ms[c] += e->src_neutral[3 * i + c];
                        mt[c] += aligned[3 * i + c];
                    }
                }
            if (cnt < 2) continue;
            for (int c = 0; c < 3; ++c) {
                ms[c] /= (double)cnt;
                mt[c] /= (double)cnt;
            }
            double vs = 0, vt = 0;
            for (size_t i = 0; i < M; ++i)
                if ((size_t)mr[i] == reg) {
                    double ds = 0, dt = 0;
                    for (int c = 0; c < 3; ++c) {
                        double a = e->src_neutral[3 * i + c] - ms[c], b = aligned[3 * i + c] - mt[c];
                        ds += a * a;
                        dt += b * b;
                    }
                    vs += ds;
                    vt += dt;
                }
            double rs = sqrt(vs / (double)cnt), rt = sqrt(vt / (double)cnt);
            if (rt > 0 && rs > 0)
                for (size_t i = 0; i < M; ++i)
                    if ((size_t)mr[i] == reg) e->k[i] = rs / rt;
        }
    }
    cgp_free(&e->alloc, mr);
    cgp_free(&e->alloc, aligned);
    return st;
}

static cgp_status build_solver(cgp_editor *e, const cgp_solver_opts *sopts, cgp_error *err) {
    size_t M = e->M, d = e->d;
    double *offset = cgp_alloc_array(&e->alloc, 3 * M, sizeof *offset);
    int32_t *lab32 = cgp_alloc_array(&e->alloc, d ? d : 1, sizeof *lab32);
    int64_t *fr64 = cgp_alloc_array(&e->alloc, d ? d : 1, sizeof *fr64);
    int64_t *mr64 = cgp_alloc_array(&e->alloc, M, sizeof *mr64);
    int *lab = cgp_alloc_array(&e->alloc, d ? d : 1, sizeof *lab);
    int *fr = cgp_alloc_array(&e->alloc, d ? d : 1, sizeof *fr);
    int *mr = cgp_alloc_array(&e->alloc, M, sizeof *mr);
    cgp_status st = CGP_OK;
    if (!offset || !lab32 || !fr64 || !mr64 || !lab || !fr || !mr) st = OOM("solver set-up");
    if (st == CGP_OK) st = cgp_region_model_decode_jacobian(e->model, e->J, offset, err);
    if (st == CGP_OK) st = cgp_region_model_labels(e->model, lab32, NULL, d, err);
    if (st == CGP_OK) st = cgp_region_model_regions(e->model, mr64, M, fr64, d, err);
    if (st == CGP_OK) {
        for (size_t j = 0; j < d; ++j) {
            lab[j] = (int)lab32[j];
            fr[j] = (int)fr64[j];
        }
        for (size_t i = 0; i < M; ++i) mr[i] = (int)mr64[i];
        st = cgp_solver_create(d, M, offset, e->J, lab, fr, mr, e->R, sopts, &e->solver, err);
    }
    if (st == CGP_OK)
        for (size_t r = 0; r < 3 * M; ++r) {
            size_t lo = d, hi = 0;
            for (size_t j = 0; j < d; ++j)
                if (e->J[r * d + j] != 0.0) {
                    if (lo == d) lo = j;
                    hi = j + 1;
                }
            e->jlo[r] = lo < hi ? lo : 0;
            e->jhi[r] = lo < hi ? hi : 0;
        }
    cgp_free(&e->alloc, offset);
    cgp_free(&e->alloc, lab32);
    cgp_free(&e->alloc, fr64);
    cgp_free(&e->alloc, mr64);
    cgp_free(&e->alloc, lab);
    cgp_free(&e->alloc, fr);
    cgp_free(&e->alloc, mr);
    return st;
}

/* Both constructors: the mesh is a rest mesh to factorise (V, F, marker_vertices) or a face's basis. */
CGP_COLD
static cgp_status editor_create(const cgp_style *style, size_t n_vertices, const double *V, size_t n_faces,
                                const int64_t *F, const int64_t *marker_vertices, const cgp_face *face,
                                const double *target_neutral, const cgp_editor_opts *opts, cgp_editor **out,
                                cgp_error *err) {
    CGP_CHECK_NOT_NULL(err, out, "out");
    *out = NULL;
    CGP_CHECK_NOT_NULL(err, style, "style");
    cgp_editor_opts o = cgp_editor_opts_default();
    if (opts) {
        CGP_TRY(cgp_check_guard(opts->guard, "opts", err));
        CGP_TRY(cgp_check_guard(opts->solver.guard, "opts.solver", err));
        o = *opts;
    }
    if (o.use_guard < -1 || o.use_guard > 1)
        return cgp_fail(err, CGP_ERR_INVALID_ARG, "opts.use_guard = %d must be -1, 0 or 1", o.use_guard);
    if (o.vertex_type != CGP_VERTEX_F64 && o.vertex_type != CGP_VERTEX_F32)
        return cgp_fail(err, CGP_ERR_INVALID_ARG, "opts.vertex_type = %d is not a cgp_vertex_type", o.vertex_type);
    if (o.threads < 0) return cgp_fail(err, CGP_ERR_INVALID_ARG, "opts.threads = %d must be >= 0", o.threads);
    const cgp_region_model *model = cgp_style_region_model(style);
    const cgp_gp *gp = cgp_style_gp(style);
    size_t M = 0, R = 0, d = 0;
    CGP_TRY(cgp_region_model_shape(model, &M, &R, &d, err));
    int has_mesh = n_vertices > 0 || V != NULL || n_faces > 0 || F != NULL || marker_vertices != NULL;
    if (has_mesh) {
        CGP_CHECK_NOT_NULL(err, V, "V");
        CGP_CHECK_NOT_NULL(err, F, "F");
        CGP_CHECK_NOT_NULL(err, marker_vertices, "marker_vertices");
        if (n_vertices == 0 || n_faces == 0)
            return cgp_fail(err, CGP_ERR_INVALID_ARG, "a rest mesh needs n_vertices > 0 and n_faces > 0 (got %zu, %zu)",
                            n_vertices, n_faces);
        CGP_TRY(cgp_check_indices(marker_vertices, M, (int64_t)n_vertices, "marker_vertices", err));
#if CGP_RUNTIME
        return cgp_fail(err, CGP_ERR_INVALID_ARG,
                        "cgp_editor_create: the engine runtime does not factorise a rest mesh: make a face file with "
                        "the full library (cgp_face_create, cgp_face_save) and use cgp_face_load and "
                        "cgp_editor_create_face");
#endif
    }
    if (face) CGP_TRY(cgp_face_check_style(face, style, err));
    if (target_neutral) CGP_TRY(cgp_check_finite(target_neutral, 3 * M, "target_neutral", err));

    cgp_allocator a = cgp_allocator_or_default(o.allocator);
    cgp_editor *e = cgp_calloc_array(&a, 1, sizeof *e);
    if (!e) return OOM("editor");
    e->alloc = a;
    e->style = style;
    e->model = model;
    e->gp = gp;
    e->M = M;
    e->R = R;
    e->d = d;
    e->src_neutral = cgp_style_source_neutral(style);
    e->use_guard = o.use_guard < 0 ? cgp_style_guard_enabled(style) : o.use_guard;
    e->novelty = e->use_guard ? cgp_style_novelty_of(style) : NULL;
    e->vertex_type = o.vertex_type;
    e->weight_space = CGP_WEIGHT_SPACE_STYLE;
    cgp_status st = CGP_OK;
    size_t nth = cgp_gp_n_theta(gp, d);
    double theta[4096];
    if (nth == 0 || nth > sizeof theta / sizeof theta[0])
        st = cgp_fail(err, CGP_ERR_INVALID_ARG, "style: the GP has %zu hyper-parameters", nth);
    if (st == CGP_OK) st = cgp_gp_get_theta(gp, theta, nth, err);
    if (st == CGP_OK) {
        /* theta = (length-scale(s), theta2[, sigma^2]): with ARD one length-scale per input dimension, which
         * shows as n_theta growing with d_in. */
        size_t n_ls = cgp_gp_n_theta(gp, d + 1) > nth ? d : 1;
        e->magnitude = theta[n_ls];
    }
    if (st == CGP_OK) {
        e->J = cgp_alloc_array(&a, 3 * M * (d ? d : 1), sizeof(double));
        e->jlo = cgp_alloc_array(&a, 3 * M, sizeof(size_t));
        e->jhi = cgp_alloc_array(&a, 3 * M, sizeof(size_t));
        e->k = cgp_alloc_array(&a, M, sizeof(double));
        e->tgt_neutral = cgp_alloc_array(&a, 3 * M, sizeof(double));
        if (!e->J || !e->jlo || !e->jhi || !e->k || !e->tgt_neutral) st = OOM("arrays");
    }
    if (!o.solver.allocator) o.solver.allocator = &e->alloc; /* the solver is the editor's: its allocator */
    if (st == CGP_OK) st = build_solver(e, &o.solver, err);
    if (st == CGP_OK) st = setup_retarget(e, target_neutral, err);
    if (st == CGP_OK && face) {
        st = cgp_deformer_share(cgp_face_deformer_const(face), o.threads, o.allocator, &o.parallel_for,
                                &e->deformer, err);
        if (st == CGP_OK) e->n_vertices = cgp_face_n_vertices(face);
    }
#if !CGP_RUNTIME
    if (st == CGP_OK && has_mesh) {
        cgp_deformer_opts dopts = cgp_deformer_opts_default();
        dopts.stretch = o.stretch;
        dopts.bend = o.bend;
        dopts.mode = o.deformer_mode;
        dopts.precision = o.deformer_precision;
        dopts.threads = o.threads;
        dopts.allocator = o.allocator;
        dopts.parallel_for = o.parallel_for;
        st = cgp_deformer_create(n_vertices, V, n_faces, F, M, marker_vertices, &dopts, &e->deformer, err);
        if (st == CGP_OK) e->n_vertices = n_vertices;
    }
#endif
    if (st == CGP_OK) {
        e->n_ws = cgp_thread_count(o.threads, SIZE_MAX);
        e->pf = o.parallel_for;
        e->ws = cgp_calloc_array(&a, (size_t)e->n_ws, sizeof *e->ws);
        if (!e->ws) st = OOM("workspaces");
        if (st == CGP_OK && e->n_ws > 1) e->team = cgp_team_create(&a, e->n_ws - 1); /* NULL: serial */
        for (int t = 0; st == CGP_OK && t < e->n_ws; ++t) {
            editor_ws *w = &e->ws[t];
            w->src = cgp_alloc_array(&a, 3 * M, sizeof(double));
            w->delta = cgp_alloc_array(&a, 3 * M, sizeof(double));
            w->x = cgp_alloc_array(&a, d ? d : 1, sizeof(double));
            w->U = cgp_alloc_array(&a, d ? d : 1, sizeof(double));
            w->y = cgp_alloc_array(&a, d ? d : 1, sizeof(double));
            w->hf = cgp_alloc_array(&a, 3 * M, sizeof(float));
            if (!w->src || !w->delta || !w->x || !w->U || !w->y || !w->hf) st = OOM("workspaces");
            if (st == CGP_OK) st = cgp_solver_scratch_create(e->solver, &w->scratch, err);
        }
    }
    if (st != CGP_OK) {
        cgp_editor_destroy(e);
        return st;
    }
    *out = e;
    cgp_ok(err);
    return CGP_OK;
}

cgp_status cgp_editor_create(const cgp_style *style, size_t n_vertices, const double *V, size_t n_faces,
                             const int64_t *F, const int64_t *marker_vertices, const double *target_neutral,
                             const cgp_editor_opts *opts, cgp_editor **out, cgp_error *err) {
    return editor_create(style, n_vertices, V, n_faces, F, marker_vertices, NULL, target_neutral, opts, out, err);
}

cgp_status cgp_editor_create_face(const cgp_style *style, const cgp_face *face, const double *target_neutral,
                                  const cgp_editor_opts *opts, cgp_editor **out, cgp_error *err) {
    if (out) *out = NULL;
    CGP_CHECK_NOT_NULL(err, face, "face");
    return editor_create(style, 0, NULL, 0, NULL, NULL, face, target_neutral, opts, out, err);
}

cgp_status cgp_editor_set_constraints(cgp_editor *e, const cgp_constraints *c, cgp_error *err) {
    CGP_CHECK_NOT_NULL(err, e, "editor");
    CGP_TRY(not_reentered(e, err));
    if (c == NULL || cgp_constraints_count(c) == 0) {
        e->constraints = NULL;
        cgp_ok(err);
        return CGP_OK;
    }
    /* Validate the list against the solver (marker and region indices) with one solve at the mean face. */
    editor_ws *w = &e->ws[0];
    for (size_t j = 0; j < e->d; ++j) w->x[j] = w->U[j] = 0.0;
    CGP_TRY(cgp_solver_solve_with(e->solver, w->scratch, c, -1, w->U, 1.0, w->x, w->y, NULL, err));
    e->constraints = c;
    cgp_ok(err);
    return CGP_OK;
}

cgp_status cgp_editor_set_key_frames(cgp_editor *e, size_t n, const int64_t *frames, const double *key_markers,
                                     cgp_error *err) {
    CGP_CHECK_NOT_NULL(err, e, "editor");
    CGP_TRY(not_reentered(e, err));
    if (n > 0) {
        CGP_CHECK_NOT_NULL(err, frames, "frames");
        CGP_CHECK_NOT_NULL(err, key_markers, "key_markers");
        size_t count;
        CGP_TRY(cgp_check_mul(n, 3 * e->M, &count, "key_markers", err));
        for (size_t i = 0; i < n; ++i) {
            if (frames[i] < 0 || (i > 0 && frames[i] <= frames[i - 1]))
                return cgp_fail(err, CGP_ERR_INVALID_ARG, "frames[%zu] = %lld: key frames must be >= 0 and strictly "
                                "increasing", i, (long long)frames[i]);
        }
        CGP_TRY(cgp_check_finite(key_markers, count, "key_markers", err));
        CGP_TRY(cgp_check_edit_reach(e->identity ? e->src_neutral : e->tgt_neutral, e->M, key_markers, n, frames,
                                     "key ", CGP_ERR_INVALID_ARG, err));
    }
    e->n_keys = n;
    e->key_frames = n ? frames : NULL;
    e->key_markers = n ? key_markers : NULL;
    cgp_ok(err);
    return CGP_OK;
}

/* The markers of key frame `frame` (cgp_editor_set_key_frames), or NULL when it is not one: a binary search,
 * bounded by log2(n_keys) steps. */
static const double *key_markers_of(const cgp_editor *e, int64_t frame) {
    size_t lo = 0, hi = e->n_keys;
    while (lo < hi) {
        size_t mid = lo + (hi - lo) / 2;
        if (e->key_frames[mid] < frame) lo = mid + 1;
        else hi = mid;
    }
    return lo < e->n_keys && e->key_frames[lo] == frame ? e->key_markers + lo * 3 * e->M : NULL;
}

/* ---------------------------------------------------------------- frames */

/* Steps 1-7 of the header for one frame (no validation; no allocation). */
static cgp_status edit_markers(const cgp_editor *e, editor_ws *w, int64_t frame, const double *in, double *out,
                               double *confidence_out, cgp_editor_report *rep) {
    size_t M = e->M, d = e->d;
    cgp_error *err = &w->err;
    const double *src = in;
    if (!e->identity) { /* source = n_s + k_r s R (m - n_t) */
        for (size_t i = 0; i < M; ++i) {
            double m[3];
            for (int c = 0; c < 3; ++c) m[c] = in[3 * i + c] - e->tgt_neutral[3 * i + c];
            double f = e->scale * e->k[i];
            for (int r = 0; r < 3; ++r) {
                double v = 0;
                for (int c = 0; c < 3; ++c) v += m[c] * e->rot[3 * r + c];
                w->src[3 * i + r] = e->src_neutral[3 * i + r] + f * v;
            }
        }
        src = w->src;
    }
    CGP_TRY(cgp_region_model_encode(e->model, src, 1, M, w->x, 1, err));
    double V = 0;
    CGP_TRY(cgp_gp_predict(e->gp, 1, w->x, w->U, &V, 1, err)); /* Eq. 3 */
    double conf = 1.0 - V / e->magnitude;
    conf = conf < 0.0 ? 0.0 : (conf > 1.0 ? 1.0 : conf);
    double g = 1.0, cn = 1.0;
    if (e->use_guard) { /* step 4: shrink toward x + b on unfamiliar frames */
        const double *b = NULL;
        double c = conf;
        if (e->novelty) {
            const cgp_style_novelty *nv = e->novelty;
            double over = cgp_style_novelty_distance(nv, w->x, &w->novelty_hint) - nv->radius;
            if (over > 0) cn = exp(-over * over / (2.0 * nv->radius * nv->radius));
            if (cn < c) c = cn;
            b = nv->fallback;
        }
        g = c * c * (3.0 - 2.0 * c);
        for (size_t j = 0; j < d; ++j) {
            double bj = b ? b[j] : 0.0;
            w->U[j] = w->x[j] + bj + g * (w->U[j] - w->x[j] - bj);
        }
    }
    const double *y = w->U;
    if (rep) memset(&rep->solve, 0, sizeof rep->solve);
    if (e->constraints) { /* Eq. 6 with Eq. 7 weights */
        CGP_TRY(cgp_solver_solve_with(e->solver, w->scratch, e->constraints, frame, w->U, V, w->x, w->y,
                                      rep ? &rep->solve : NULL, err));
        y = w->y;
    } else if (rep) {
        rep->solve.method = CGP_SOLVER_NONE;
        rep->solve.blend = 1.0;
        rep->solve.all_met = 1;
    }
    /* Delta decode: decode(y) - decode(x) = J (y - x). */
    for (size_t r = 0; r < 3 * M; ++r) {
        const double *Jr = e->J + r * d;
        double v = 0;
        for (size_t j = e->jlo[r]; j < e->jhi[r]; ++j) v += Jr[j] * (y[j] - w->x[j]);
        w->delta[r] = v;
    }
    if (e->identity) {
        for (size_t r = 0; r < 3 * M; ++r) out[r] = in[r] + w->delta[r];
    } else { /* delta_t = R^T delta / (s k_r) */
        for (size_t i = 0; i < M; ++i) {
            double f = e->scale * e->k[i], q[3];
            for (int c = 0; c < 3; ++c) q[c] = w->delta[3 * i + c] / f;
            for (int j = 0; j < 3; ++j) {
                double v = 0;
                for (int c = 0; c < 3; ++c) v += q[c] * e->rot[3 * c + j];
                out[3 * i + j] = in[3 * i + j] + v;
            }
        }
    }
    const double *key = frame >= 0 && e->n_keys ? key_markers_of(e, frame) : NULL;
    if (key) memcpy(out, key, 3 * M * sizeof(double)); /* step 7b: a key frame keeps its edit exactly */
    if (confidence_out) *confidence_out = conf;
    if (rep) {
        rep->confidence = conf;
        rep->guard_factor = g;
        rep->variance = V;
        rep->novelty = cn;
    }
    return CGP_OK;
}

/* rows frames of markers_in from frame `first` (a NaN is named by frame and marker) */
static cgp_status check_frame_args(const cgp_editor *e, const double *in, size_t rows, int64_t first,
                                   const double *out, const void *vertices_out, cgp_error *err) {
    CGP_CHECK_NOT_NULL(err, e, "editor");
    CGP_CHECK_NOT_NULL(err, in, "markers_in");
    CGP_CHECK_NOT_NULL(err, out, "markers_out");
    if (vertices_out && !e->deformer)
        return cgp_fail(err, CGP_ERR_INVALID_ARG, "vertices_out must be NULL: the editor has no rest mesh");
    return cgp_check_finite_rows(in, rows, e->M, 3, first, "markers_in", "marker", err);
}

static void copy_error(cgp_error *dst, const cgp_error *src) {
    if (dst) *dst = *src;
}

static cgp_status deform_one(cgp_editor *e, editor_ws *w, const double *markers, void *vertices, cgp_error *err) {
    if (e->vertex_type == CGP_VERTEX_F32) {
        for (size_t r = 0; r < 3 * e->M; ++r) w->hf[r] = (float)markers[r];
        return cgp_deformer_deform_f32(e->deformer, w->hf, vertices, err);
    }
    return cgp_deformer_deform(e->deformer, markers, vertices, err);
}

cgp_status cgp_editor_edit_frame(cgp_editor *e, int64_t frame, const double *markers_in, double *markers_out,
                                 void *vertices_out, double *confidence_out, cgp_editor_report *report_out,
                                 cgp_error *err) {
    CGP_TRY(check_frame_args(e, markers_in, 1, frame, markers_out, vertices_out, err));
    CGP_TRY(not_reentered(e, err));
    editor_ws *w = &e->ws[0];
    cgp_status st = edit_markers(e, w, frame, markers_in, markers_out, confidence_out, report_out);
    if (st != CGP_OK) {
        copy_error(err, &w->err);
        return st;
    }
    if (vertices_out) CGP_TRY(deform_one(e, w, markers_out, vertices_out, err)); /* step 8 */
    cgp_ok(err);
    return CGP_OK;
}

/* The checks both sequence calls share: frame range, thread count and the mesh output's size. */
static cgp_status check_sequence_args(const cgp_editor *e, int64_t first_frame, size_t frames, int threads,
                                      const void *vertices_out, cgp_error *err) {
    if (frames == 0) return cgp_fail(err, CGP_ERR_INVALID_ARG, "frames must be > 0");
    if (first_frame < 0)
        return cgp_fail(err, CGP_ERR_INVALID_ARG, "first_frame = %lld must be >= 0", (long long)first_frame);
    if (frames - 1 > (size_t)(INT64_MAX - first_frame)) /* the last frame, first_frame + frames - 1, an int64 */
        return cgp_fail(err, CGP_ERR_INVALID_ARG, "frames = %zu from first_frame = %lld runs past frame INT64_MAX",
                        frames, (long long)first_frame);
    if (threads < 0) return cgp_fail(err, CGP_ERR_INVALID_ARG, "threads = %d must be >= 0", threads);
    if (vertices_out) {
        size_t nv;
        CGP_TRY(cgp_check_mul(frames, 3 * e->n_vertices, &nv, "vertices_out", err));
    }
    return CGP_OK;
}

/* Threads for a sequence call: the ones asked for (0: all the workspaces made at create), at most one per frame. */
static int sequence_threads(const cgp_editor *e, int threads, size_t frames) {
    int nt = threads == 0 ? e->n_ws : (threads < e->n_ws ? threads : e->n_ws);
    return cgp_thread_count(nt, frames);
}

/* Step 8 for a whole sequence: the meshes of the edited markers as one batch (row blocks over frames: each block of
 * the basis read once for many frames, not once per frame). float32 vertices: the markers rounded to float first,
 * as the frame call does, so that every frame equals cgp_editor_edit_frame's bit for bit; that copy is the call's
 * one allocation (never per frame), and without memory the frames go one by one (the same bits). */
static cgp_status mesh_frames(cgp_editor *e, size_t frames, const double *markers_out, void *vertices_out, int nt,
                              cgp_error *err) {
    if (e->vertex_type == CGP_VERTEX_F64)
        return cgp_deformer_deform_batch(e->deformer, frames, markers_out, vertices_out, nt, err);
    const size_t m3 = 3 * e->M;
    float *vo = vertices_out, *hf = cgp_alloc_array(&e->alloc, frames * m3, sizeof(float));
    if (hf) {
        for (size_t r = 0; r < frames * m3; ++r) hf[r] = (float)markers_out[r];
        cgp_status st = cgp_deformer_deform_batch_f32(e->deformer, frames, hf, vo, nt, err);
        cgp_free(&e->alloc, hf);
        return st;
    }
    for (size_t i = 0; i < frames; ++i)
        CGP_TRY(deform_one(e, &e->ws[0], markers_out + i * m3, vo + i * 3 * e->n_vertices, err));
    return CGP_OK;
}

/* The mesh step as the last pass of the call's progress: the deformer's blocks (frames meshed / frames) become
 * (before + frames meshed) / units on the editor's callback, the editor's calls refused meanwhile. */
typedef struct mesh_progress {
    cgp_editor *e;
    size_t before, frames, units;
} mesh_progress;
static int mesh_pass_progress(void *user, double fraction) {
    const mesh_progress *p = user;
    return ask_progress(p->e, ((double)p->before + fraction * (double)p->frames) / (double)p->units);
}

static cgp_status mesh_sequence(cgp_editor *e, size_t frames, const double *markers_out, void *vertices_out, int nt,
                                size_t before, cgp_error *err) {
    mesh_progress mp = {e, before, frames, before + frames};
    cgp_error ignored;
    if (e->progress) cgp_deformer_set_progress(e->deformer, mesh_pass_progress, &mp, &ignored);
    const cgp_status st = mesh_frames(e, frames, markers_out, vertices_out, nt, err);
    cgp_deformer_set_progress(e->deformer, NULL, NULL, &ignored);
    return st;
}

typedef struct markers_seq {
    int64_t first_frame;
    const double *in;
    double *out, *confidence;
    cgp_editor_report *reports;
    size_t stride;
} markers_seq;

static cgp_status markers_frame(const cgp_editor *e, editor_ws *w, size_t i, const void *ctx) {
    const markers_seq *c = ctx;
    return edit_markers(e, w, c->first_frame + (int64_t)i, c->in + i * c->stride, c->out + i * c->stride,
                        c->confidence ? c->confidence + i : NULL, c->reports ? c->reports + i : NULL);
}

cgp_status cgp_editor_edit_sequence(cgp_editor *e, int64_t first_frame, size_t frames, const double *markers_in,
                                    double *markers_out, void *vertices_out, double *confidence_out,
                                    cgp_editor_report *reports_out, int threads, cgp_error *err) {
    CGP_CHECK_NOT_NULL(err, e, "editor");
    CGP_TRY(not_reentered(e, err));
    CGP_TRY(check_sequence_args(e, first_frame, frames, threads, vertices_out, err));
    size_t n;
    CGP_TRY(cgp_check_mul(frames, 3 * e->M, &n, "markers_in", err));
    CGP_TRY(check_frame_args(e, markers_in, frames, first_frame, markers_out, vertices_out, err));
    const int nt = sequence_threads(e, threads, frames);
    const markers_seq ctx = {first_frame, markers_in, markers_out, confidence_out, reports_out, 3 * e->M};
    /* progress: with a mesh, its step is a second pass of `frames` units */
    CGP_TRY(run_frames_in_runs(e, first_frame, frames, 1, vertices_out ? 2 * frames : frames, nt, markers_frame, &ctx,
                               err));
    if (vertices_out) CGP_TRY(mesh_sequence(e, frames, markers_out, vertices_out, nt, frames, err)); /* step 8 */
    cgp_ok(err);
    return CGP_OK;
}

size_t cgp_editor_n_markers(const cgp_editor *e) { return e ? e->M : 0; }
size_t cgp_editor_n_vertices(const cgp_editor *e) { return e ? e->n_vertices : 0; }
int cgp_editor_guard_in_use(const cgp_editor *e) { return e ? e->use_guard : 0; }

cgp_status cgp_editor_retarget(const cgp_editor *e, double *rotation, double *scale, double *marker_scale,
                               cgp_error *err) {
    CGP_CHECK_NOT_NULL(err, e, "editor");
    if (rotation) memcpy(rotation, e->rot, sizeof e->rot);
    if (scale) *scale = e->scale;
    if (marker_scale) memcpy(marker_scale, e->k, e->M * sizeof(double));
    cgp_ok(err);
    return CGP_OK;
}

/* ---------------------------------------------------------------- the weights path (rig section of cgp.h) */

/* The space in use: the editor's choice, or the style's. */
static int space_in_use(const cgp_editor *e, int space) {
    return space == CGP_WEIGHT_SPACE_STYLE ? cgp_style_weights_of(e->style)->space : space;
}

/* WEIGHTS and BOTH need the style's weight-space GP, mapping the rig's K weights (no rig: checked by set_rig,
 * which calls this with the rig it is given). */
cgp_status cgp_editor_set_weight_space(cgp_editor *e, int space, cgp_error *err) {
    CGP_CHECK_NOT_NULL(err, e, "editor");
    CGP_TRY(not_reentered(e, err));
    if (space < CGP_WEIGHT_SPACE_STYLE || space > CGP_WEIGHT_SPACE_BOTH)
        return cgp_fail(err, CGP_ERR_INVALID_ARG, "space %d: not a CGP_WEIGHT_SPACE_*", space);
    int sp = space_in_use(e, space);
    const cgp_style_weights *ws = cgp_style_weights_of(e->style);
    if (sp != CGP_WEIGHT_SPACE_MARKERS && !ws->gp)
        return cgp_fail(err, CGP_ERR_BAD_STATE, "space %d: the style has no weight GP", sp);
    if (sp != CGP_WEIGHT_SPACE_MARKERS && e->rig && cgp_style_weights_shapes(ws) != cgp_rig_n_shapes(e->rig))
        return cgp_fail(err, CGP_ERR_INVALID_ARG, "rig: %zu shapes, the style's %zu", cgp_rig_n_shapes(e->rig),
                        cgp_style_weights_shapes(ws));
    e->weight_space = space;
    cgp_ok(err);
    return CGP_OK;
}

#if !CGP_RUNTIME
int cgp_editor_weight_space(const cgp_editor *e) { return e ? space_in_use(e, e->weight_space) : -1; }
#endif

static void free_rig_buffers(cgp_editor *e) {
    for (int t = 0; t < e->n_ws; ++t) {
        editor_ws *w = &e->ws[t];
        cgp_rig_scratch_destroy(w->rig_scratch);
        cgp_free(&e->alloc, w->rig_in);
        cgp_free(&e->alloc, w->rig_out);
        cgp_free(&e->alloc, w->rig_prior);
        w->rig_scratch = NULL;
        w->rig_in = w->rig_out = w->rig_prior = NULL;
    }
}

cgp_status cgp_editor_set_rig(cgp_editor *e, const cgp_rig *rig, const cgp_rig_solve_opts *opts, cgp_error *err) {
    CGP_CHECK_NOT_NULL(err, e, "editor");
    CGP_TRY(not_reentered(e, err));
    if (rig == NULL) {
        free_rig_buffers(e);
        e->rig = NULL;
        cgp_ok(err);
        return CGP_OK;
    }
    if (cgp_rig_n_markers(rig) != e->M)
        return cgp_fail(err, CGP_ERR_INVALID_ARG, "rig has %zu markers, the editor's style %zu", cgp_rig_n_markers(rig),
                        e->M);
    cgp_rig_solve_opts o;
    CGP_TRY(cgp_rig_check_solve_opts(rig, opts, &o, err));
    {   /* the space's model against this rig (the editor's rig for the check only) */
        const cgp_rig *had = e->rig;
        e->rig = rig;
        cgp_status st = cgp_editor_set_weight_space(e, e->weight_space, err);
        e->rig = had;
        if (st != CGP_OK) return st;
    }
    /* smooth is kept: the sequence call couples frames with it, the per-frame call pulls toward the engine's
     * previous weights (cgp_editor_edit_frame_weights_from). The new buffers are made aside (in copies of the
     * workspaces) and swapped in only when all exist: out of memory leaves the editor's rig as it was. */
    editor_ws *nw = cgp_calloc_array(&e->alloc, (size_t)e->n_ws, sizeof *nw);
    cgp_status st = nw ? CGP_OK : cgp_fail(err, CGP_ERR_OUT_OF_MEMORY, "cgp_editor_set_rig: out of memory");
    for (int t = 0; st == CGP_OK && t < e->n_ws; ++t) {
        editor_ws *w = &nw[t];
        w->rig_in = cgp_alloc_array(&e->alloc, 3 * e->M, sizeof(double));
        w->rig_out = cgp_alloc_array(&e->alloc, 3 * e->M, sizeof(double));
        w->rig_prior = cgp_alloc_array(&e->alloc, cgp_rig_n_shapes(rig), sizeof(double));
        if (!w->rig_in || !w->rig_out || !w->rig_prior)
            st = cgp_fail(err, CGP_ERR_OUT_OF_MEMORY, "cgp_editor_set_rig: out of memory");
        if (st == CGP_OK) st = cgp_rig_scratch_create(rig, &w->rig_scratch, err);
    }
    if (nw)
        for (int t = 0; t < e->n_ws; ++t) { /* swap: the old buffers (or, on a failure, the new) into nw */
            editor_ws *w = &e->ws[t], old = *w;
            if (st == CGP_OK) {
                w->rig_scratch = nw[t].rig_scratch;
                w->rig_in = nw[t].rig_in;
                w->rig_out = nw[t].rig_out;
                w->rig_prior = nw[t].rig_prior;
                nw[t] = old;
            }
            cgp_rig_scratch_destroy(nw[t].rig_scratch);
            cgp_free(&e->alloc, nw[t].rig_in);
            cgp_free(&e->alloc, nw[t].rig_out);
            cgp_free(&e->alloc, nw[t].rig_prior);
        }
    cgp_free(&e->alloc, nw);
    if (st != CGP_OK) return st;
    e->rig = rig;
    e->rig_opts = o;
    cgp_ok(err);
    return CGP_OK;
}

/* The weight-space GP's prediction at w_in (Eq. 3's mean; the edited weights, or with the GAIN model the
 * relative edit, CGP_WEIGHT_MODEL_*) clipped into the rig's bounds, into w->rig_prior. No allocation (one
 * frame: cgp_gp_predict's stack scratch). */
static cgp_status weight_space_prior(const cgp_editor *e, editor_ws *w, const double *w_in) {
    const size_t K = cgp_rig_n_shapes(e->rig);
    const double *x = w_in;
    double *u = w->rig_prior;
    const cgp_style_weights *ws = cgp_style_weights_of(e->style);
    if (ws->n_inputs) { /* LOWRANK: r latent curves of a few input weights, times each shape's loadings */
        double in[CGP_WEIGHT_MAX_INPUTS], lat[CGP_WEIGHT_MAX_RANK];
        const size_t r = cgp_gp_d_out(ws->gp);
        for (size_t j = 0; j < ws->n_inputs; ++j) in[j] = x[ws->inputs[j]];
        CGP_TRY(cgp_gp_predict(ws->gp, 1, in, lat, NULL, 1, &w->err));
        const int gain = ws->model == CGP_WEIGHT_MODEL_LOWRANK_GAIN;
        for (size_t k = 0; k < K; ++k) {
            double edit = 0;
            for (size_t j = 0; j < r; ++j) edit += ws->loadings[k * r + j] * lat[j];
            /* finite loadings and latent values can still overflow: a weight at 0 stays there (not 0 x Inf),
             * and an edit of Inf - Inf is refused (the clip would pass a NaN on) */
            u[k] = x[k] + (gain ? (x[k] != 0 ? x[k] * edit : 0.0) : edit);
            if (isnan(u[k])) return cgp_fail(&w->err, CGP_ERR_NONFINITE, "weight space: the edit overflows");
        }
    } else {
        const int gain = ws->model == CGP_WEIGHT_MODEL_GAIN;
        const double f = ws->gain_floor;
        CGP_TRY(cgp_gp_predict(ws->gp, 1, x, u, NULL, 1, &w->err));
        if (gain)
            for (size_t k = 0; k < K; ++k) u[k] = x[k] + fmax(fabs(x[k]), f) * u[k];
    }
    cgp_rig_clip_report(e->rig, w->rig_scratch, u, NULL, NULL);
    return CGP_OK;
}

/* weights -> the rig's markers -> steps 1-7 -> weights back. prev NULL: a cold start with smoothness off;
 * else warm from prev and, with smooth > 0, pulled toward it ("both": warm from the prior instead). fresh: the
 * rig solve starts from a fresh factor (a chunk's first frame; a frame call in "both", so that its answer does
 * not depend on the frames solved before); else from the factor the solve before left, as the rig's own
 * sequence solves do within a chunk. No validation, no allocation. */
static cgp_status edit_weights_one(const cgp_editor *e, editor_ws *w, int64_t frame, const double *w_in,
                                   const double *prev, int fresh, double *w_out, double *markers_out,
                                   double *confidence_out, cgp_editor_report *rep, cgp_rig_report *rig_rep) {
    double *mk = markers_out ? markers_out : w->rig_out;
    cgp_rig_forward(e->rig, w_in, w->rig_in);
    CGP_TRY(edit_markers(e, w, frame, w->rig_in, mk, confidence_out, rep));
    const int space = space_in_use(e, e->weight_space);
    cgp_rig_solve_opts o = e->rig_opts;
    const double *warm = prev, *target = NULL;
    if (space == CGP_WEIGHT_SPACE_MARKERS) {
        if (!prev) o.smooth = 0.0;
        if (o.smooth > 0) target = prev;
    } else {
        CGP_TRY(weight_space_prior(e, w, w_in));
        if (space == CGP_WEIGHT_SPACE_WEIGHTS) {
            memcpy(w_out, w->rig_prior, cgp_rig_n_shapes(e->rig) * sizeof(double));
            if (rig_rep) cgp_rig_clip_report(e->rig, w->rig_scratch, w_out, mk, rig_rep);
            return CGP_OK;
        }
        /* BOTH: the markers fix the directions the rig resolves, the prior the rest */
        o.smooth = cgp_style_weights_of(e->style)->prior;
        warm = target = w->rig_prior;
    }
    if (fresh) cgp_rig_scratch_forget(w->rig_scratch);
    return cgp_rig_solve_core(e->rig, w->rig_scratch, mk, warm, target, &o, w_out, rig_rep, &w->err);
}

/* rows frames of weights_in from frame `first` (a NaN is named by frame and shape) */
static cgp_status check_weights_args(const cgp_editor *e, const double *w_in, size_t rows, int64_t first,
                                     const double *w_out, const void *vertices_out, cgp_error *err) {
    CGP_CHECK_NOT_NULL(err, e, "editor");
    if (!e->rig) return cgp_fail(err, CGP_ERR_BAD_STATE, "the editor has no rig: call cgp_editor_set_rig first");
    CGP_CHECK_NOT_NULL(err, w_in, "weights_in");
    CGP_CHECK_NOT_NULL(err, w_out, "weights_out");
    if (vertices_out && !e->deformer)
        return cgp_fail(err, CGP_ERR_INVALID_ARG, "vertices_out must be NULL: the editor has no rest mesh");
    return cgp_check_finite_rows(w_in, rows, cgp_rig_n_shapes(e->rig), 1, first, "weights_in", "shape", err);
}

cgp_status cgp_editor_edit_frame_weights(cgp_editor *e, int64_t frame, const double *weights_in, double *weights_out,
                                         double *markers_out, void *vertices_out, double *confidence_out,
                                         cgp_editor_report *report_out, cgp_rig_report *rig_report_out,
                                         cgp_error *err) {
    return cgp_editor_edit_frame_weights_from(e, frame, weights_in, NULL, weights_out, markers_out, vertices_out,
                                              confidence_out, report_out, rig_report_out, err);
}

cgp_status cgp_editor_edit_frame_weights_from(cgp_editor *e, int64_t frame, const double *weights_in,
                                              const double *weights_prev, double *weights_out, double *markers_out,
                                              void *vertices_out, double *confidence_out,
                                              cgp_editor_report *report_out, cgp_rig_report *rig_report_out,
                                              cgp_error *err) {
    size_t K = e && e->rig ? cgp_rig_n_shapes(e->rig) : 0;
    CGP_TRY(check_weights_args(e, weights_in, 1, frame, weights_out, vertices_out, err));
    CGP_TRY(not_reentered(e, err));
    if (weights_prev) CGP_TRY(cgp_check_finite(weights_prev, K, "weights_prev", err));
    editor_ws *w = &e->ws[0];
    const int fresh = !weights_prev || space_in_use(e, e->weight_space) == CGP_WEIGHT_SPACE_BOTH;
    cgp_status st = edit_weights_one(e, w, frame, weights_in, weights_prev, fresh, weights_out, markers_out,
                                     confidence_out, report_out, rig_report_out);
    if (st != CGP_OK) {
        copy_error(err, &w->err);
        return st;
    }
    if (vertices_out) CGP_TRY(deform_one(e, w, markers_out ? markers_out : w->rig_out, vertices_out, err));
    cgp_ok(err);
    return CGP_OK;
}

typedef struct weights_seq {
    int64_t first_frame;
    const double *in;
    double *out, *markers, *confidence;
    cgp_editor_report *reports;
    cgp_rig_report *rig_reports;
    size_t K, stride;
} weights_seq;

/* Frame i of a sequence, in chunks of CGP_RIG_CHUNK frames run in order (run_frames_in_runs): a chunk's first
 * frame starts cold from a fresh factor, each later one warm from the frame before it (the markers space) or
 * from its prior ("both") with the factor the solve before left. That is what cgp_rig_solve_sequence (and
 * _toward) do with the edited markers, so the weights equal theirs bit for bit, for any thread count. */
static cgp_status weights_frame(const cgp_editor *e, editor_ws *w, size_t i, const void *ctx) {
    const weights_seq *c = ctx;
    const int fresh = i % CGP_RIG_CHUNK == 0;
    return edit_weights_one(e, w, c->first_frame + (int64_t)i, c->in + i * c->K, fresh ? NULL : c->out + (i - 1) * c->K,
                            fresh, c->out + i * c->K, c->markers ? c->markers + i * c->stride : NULL,
                            c->confidence ? c->confidence + i : NULL, c->reports ? c->reports + i : NULL,
                            c->rig_reports ? c->rig_reports + i : NULL);
}

/* Steps 1-7 of one frame of the weights path, the edited markers kept for the sequence's rig solve. */
static cgp_status weights_markers_frame(const cgp_editor *e, editor_ws *w, size_t i, const void *ctx) {
    const weights_seq *c = ctx;
    cgp_rig_forward(e->rig, c->in + i * c->K, w->rig_in);
    return edit_markers(e, w, c->first_frame + (int64_t)i, w->rig_in, c->markers + i * c->stride,
                        c->confidence ? c->confidence + i : NULL, c->reports ? c->reports + i : NULL);
}

/* ask_progress for the rig's passes of a smooth sequence (user: the editor) */
static int rig_pass_progress(void *user, double fraction) { return ask_progress(user, fraction); }

/* smooth > 0: every frame's markers edited first (threaded, frames independent), then the weights of the whole
 * sequence solved as cgp_rig_solve_sequence does (chunked warm starts, the second pass pulling each frame
 * toward its neighbours' weights): thread-count independent. Allocates per call (the edited markers when
 * markers_out is NULL, frames x K first-pass weights, nt scratch pointers), never per frame. */
static cgp_status edit_sequence_weights_smooth(cgp_editor *e, int64_t first_frame, size_t frames,
                                               const double *weights_in, double *weights_out, double *markers_out,
                                               double *confidence_out, cgp_editor_report *reports_out,
                                               cgp_rig_report *rig_reports_out, int nt, size_t mesh_units,
                                               cgp_error *err) {
    size_t K = cgp_rig_n_shapes(e->rig), n3 = 3 * e->M;
    double *mk = markers_out ? markers_out : cgp_alloc_array(&e->alloc, frames * n3, sizeof(double));
    double *pass1 = cgp_alloc_array(&e->alloc, frames * K, sizeof(double));
    cgp_rig_scratch **scr = cgp_alloc_array(&e->alloc, (size_t)e->n_ws, sizeof *scr);
    cgp_status st = CGP_OK;
    if (!mk || !pass1 || !scr) st = cgp_fail(err, CGP_ERR_OUT_OF_MEMORY, "cgp_editor_edit_sequence_weights: out of memory");
    if (st == CGP_OK) {
        const weights_seq ctx = {first_frame, weights_in, weights_out, mk, confidence_out, reports_out, NULL, K, n3};
        /* progress: this pass is a third of the call's work, the rig's two passes the rest */
        st = run_frames_in_runs(e, first_frame, frames, 1, 3 * frames + mesh_units, nt, weights_markers_frame, &ctx,
                                err);
    }
    if (st == CGP_OK) {
        for (int t = 0; t < e->n_ws; ++t) scr[t] = e->ws[t].rig_scratch;
        int rt = nt < e->n_ws ? nt : e->n_ws;
        /* on the editor's executor and team (not threads started per pass), frames numbered as the call's, with
         * the editor's progress callback between blocks (cancellable) */
        const cgp_rig_exec ex = {.pf = &e->pf, .team = e->team, .first_frame = first_frame,
                                 .progress = e->progress ? rig_pass_progress : NULL, .progress_user = e,
                                 .units_before = frames, .units_after = mesh_units};
        st = cgp_rig_solve_frames(e->rig, scr, rt, frames, mk, &e->rig_opts, pass1, weights_out, rig_reports_out, &ex,
                                  err);
    }
    if (mk != markers_out) cgp_free(&e->alloc, mk);
    cgp_free(&e->alloc, pass1);
    cgp_free(&e->alloc, scr);
    return st;
}

cgp_status cgp_editor_edit_sequence_weights(cgp_editor *e, int64_t first_frame, size_t frames,
                                            const double *weights_in, double *weights_out, double *markers_out,
                                            void *vertices_out, double *confidence_out,
                                            cgp_editor_report *reports_out, cgp_rig_report *rig_reports_out,
                                            int threads, cgp_error *err) {
    CGP_CHECK_NOT_NULL(err, e, "editor");
    CGP_TRY(not_reentered(e, err));
    CGP_TRY(check_sequence_args(e, first_frame, frames, threads, vertices_out, err));
    if (vertices_out && !markers_out)
        return cgp_fail(err, CGP_ERR_INVALID_ARG, "vertices_out needs markers_out (the mesh follows the edited markers)");
    if (!e->rig) return cgp_fail(err, CGP_ERR_BAD_STATE, "the editor has no rig: call cgp_editor_set_rig first");
    size_t K = cgp_rig_n_shapes(e->rig), n, nm;
    CGP_TRY(cgp_check_mul(frames, K, &n, "weights_in", err));
    CGP_TRY(cgp_check_mul(frames, 3 * e->M, &nm, "markers_out", err));
    CGP_TRY(check_weights_args(e, weights_in, frames, first_frame, weights_out, vertices_out, err));
    const int nt = sequence_threads(e, threads, frames);
    const size_t mesh_units = vertices_out ? frames : 0; /* progress: the mesh step, one more pass */
    size_t before = frames;
    if (e->rig_opts.smooth > 0 && frames > 1 && space_in_use(e, e->weight_space) == CGP_WEIGHT_SPACE_MARKERS) {
        CGP_TRY(edit_sequence_weights_smooth(e, first_frame, frames, weights_in, weights_out, markers_out,
                                             confidence_out, reports_out, rig_reports_out, nt, mesh_units, err));
        before = 3 * frames;
    } else {
        const weights_seq ctx = {first_frame, weights_in, weights_out, markers_out, confidence_out, reports_out,
                                 rig_reports_out, K, 3 * e->M};
        CGP_TRY(run_frames_in_runs(e, first_frame, frames, CGP_RIG_CHUNK, frames + mesh_units, nt, weights_frame, &ctx,
                                   err));
    }
    if (vertices_out) CGP_TRY(mesh_sequence(e, frames, markers_out, vertices_out, nt, before, err)); /* step 8 */
    cgp_ok(err);
    return CGP_OK;
}
