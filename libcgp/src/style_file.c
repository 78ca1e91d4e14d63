/* Style models (paper section 4.2, Fig. 6): a region model, a GP and what applying them to another face
 * needs, in one versioned, checksummed container file of kind 'STYL'. */
#include "gp.h"
#include "region_model.h"
#include "serial.h"

#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <string.h>

#define STYLE_KIND CGP_FOURCC('S', 'T', 'Y', 'L')
#define STYLE_META CGP_FOURCC('M', 'E', 'T', 'A')
#define STYLE_META_VERSION 1u
#define STYLE_MAX_LAYOUT ((size_t)64 << 20)
#define STYLE_MAX_MARKERS ((uint64_t)1 << 24)
#define STYLE_NOVELTY CGP_FOURCC('N', 'O', 'V', 'L')
#define STYLE_NOVELTY_VERSION 1u
#define STYLE_KEYS CGP_FOURCC('K', 'E', 'Y', 'S')
#define STYLE_KEYS_VERSION 1u
#define STYLE_MAX_KEYS ((uint64_t)1 << 24)
#define STYLE_WSPACE CGP_FOURCC('W', 'S', 'P', 'C')
#define STYLE_WSPACE_VERSION 2u /* 2: the LOWRANK models' inputs and loadings */

struct cgp_style {
    cgp_allocator alloc;
    cgp_region_model *model;
    cgp_gp *gp;
    size_t n_markers;
    double *neutral;     /* n_markers x 3 */
    char *layout;        /* NUL-terminated */
    size_t layout_len;
    double fps;
    int guard_enabled;
    cgp_style_novelty nov; /* the source performance, for the editor's guard (n = 0: none) */
    size_t n_keys;         /* the key frames learnt from (0: none) */
    int64_t *key_frames;   /* n_keys, strictly increasing */
    double *key_markers;   /* n_keys x n_markers x 3, source face */
    cgp_gp *weight_gp;     /* the weight-space model (NULL: none) */
    cgp_style_weights ws;  /* it, its space (MARKERS without one), model, BOTH's mu and the gain floor */
    uint32_t *weight_inputs;  /* LOWRANK models: ws.n_inputs (else NULL) */
    double *weight_loadings;  /* LOWRANK models: ws.n_shapes x rank (else NULL) */
};

static int is_lowrank(int model) {
    return model == CGP_WEIGHT_MODEL_LOWRANK_ADDITIVE || model == CGP_WEIGHT_MODEL_LOWRANK_GAIN;
}

size_t cgp_style_weights_shapes(const cgp_style_weights *ws) {
    if (!ws->gp) return 0;
    return is_lowrank(ws->model) ? ws->n_shapes : cgp_gp_d_in(ws->gp);
}

cgp_style_opts cgp_style_opts_default(void) {
    cgp_style_opts o;
    memset(&o, 0, sizeof o);
    o.guard = CGP_OPTS_GUARD;
    o.guard_enabled = 1;
    o.allocator = NULL;
    o.weight_space = CGP_WEIGHT_SPACE_MARKERS;
    o.weight_prior = CGP_WEIGHT_PRIOR_DEFAULT;
    o.weight_model = CGP_WEIGHT_MODEL_ADDITIVE;
    o.weight_gain_floor = CGP_WEIGHT_GAIN_FLOOR_DEFAULT;
    return o;
}

void cgp_style_destroy(cgp_style *s) {
    if (s == NULL) return;
    cgp_allocator a = s->alloc;
    cgp_region_model_destroy(s->model);
    cgp_gp_destroy(s->gp);
    cgp_gp_destroy(s->weight_gp);
    cgp_free(&a, s->weight_inputs);
    cgp_free(&a, s->weight_loadings);
    cgp_free(&a, s->neutral);
    cgp_free(&a, s->layout);
    cgp_free(&a, (double *)s->nov.features);
    cgp_free(&a, (double *)s->nov.scale);
    cgp_free(&a, (double *)s->nov.inv_scale);
    cgp_free(&a, (double *)s->nov.fallback);
    cgp_free(&a, (double *)s->nov.blocks);
    cgp_free(&a, s->key_frames);
    cgp_free(&a, s->key_markers);
    cgp_free(&a, s);
}

/* Checks that the parts agree (shared by create and load; `bad` is the status for a disagreement:
 * INVALID_ARG for create's arguments, BAD_FORMAT for a file). */
static cgp_status check_parts(const cgp_region_model *model, const cgp_gp *gp, size_t n_markers, double fps,
                              const char *what, cgp_status bad, cgp_error *err) {
    size_t M = 0, d = 0;
    CGP_TRY(cgp_region_model_shape(model, &M, NULL, &d, err));
    if (!cgp_gp_is_fitted(gp))
        return cgp_fail(err, bad == CGP_ERR_BAD_FORMAT ? bad : CGP_ERR_BAD_STATE, "%s: the GP is not fitted", what);
    if (cgp_gp_d_in(gp) != d || cgp_gp_d_out(gp) != d)
        return cgp_fail(err, bad,
                        "%s: the GP maps %zu -> %zu features but the region model has %zu", what, cgp_gp_d_in(gp),
                        cgp_gp_d_out(gp), d);
    if (n_markers != M)
        return cgp_fail(err, bad,
                        "%s: n_markers = %zu but the region model has %zu markers", what, n_markers, M);
    if (!isfinite(fps) || !(fps > 0))
        return cgp_fail(err, bad,
                        "%s: fps = %g must be positive and finite", what, fps);
    return CGP_OK;
}

/* Copies the models through their serialisers into the style's allocator. */
static cgp_status copy_models(cgp_style *s, const cgp_region_model *model, const cgp_gp *gp, cgp_error *err) {
    cgp_writer w;
    cgp_writer_init(&w, &s->alloc);
    cgp_region_model_write(model, &w);
    cgp_status st = cgp_writer_status(&w, err);
    if (st == CGP_OK) {
        cgp_reader r;
        cgp_reader_init(&r, w.data, w.size, "region model copy");
        st = cgp_region_model_read(&r, CGP_REGION_MODEL_VERSION, &s->alloc, &s->model, err);
    }
    cgp_writer_free(&w);
    if (st != CGP_OK) return st;
    return cgp_gp_copy(gp, &s->alloc, &s->gp, err);
}

static cgp_status set_layout(cgp_style *s, const char *text, size_t len, cgp_error *err) {
    s->layout = cgp_alloc(&s->alloc, len + 1);
    if (!s->layout) return cgp_fail(err, CGP_ERR_OUT_OF_MEMORY, "style: out of memory for the layout");
    if (len) memcpy(s->layout, text, len);
    s->layout[len] = '\0';
    s->layout_len = len;
    return CGP_OK;
}

/* The novelty data of a style from its source performance (novelty.c). */
static cgp_status make_novelty(cgp_style *s, const double *src, size_t n_src, size_t d, cgp_error *err) {
    return cgp_novelty_build(&s->alloc, src, n_src, d, s->fps, s->gp, &s->nov, err);
}

/* The key frames' checks (create's arguments and a file's section): strictly increasing indices >= 0, finite
 * markers, none absurdly far from the source neutral (cgp_check_edit_reach). `bad` is INVALID_ARG for
 * arguments, BAD_FORMAT for a file. */
static cgp_status check_keys(const int64_t *frames, const double *markers, size_t n, size_t n_markers,
                             const double *neutral, const char *what, cgp_status bad, cgp_error *err) {
    for (size_t i = 0; i < n; ++i) {
        if (frames[i] < 0 || (i > 0 && frames[i] <= frames[i - 1]))
            return cgp_fail(err, bad, "%s: key frame %zu (%lld) must be >= 0 and greater than the one before", what,
                            i, (long long)frames[i]);
    }
    if (cgp_check_finite(markers, n * 3 * n_markers, "key_markers", err) != CGP_OK)
        return bad == CGP_ERR_BAD_FORMAT ? cgp_fail(err, bad, "%s: the key markers hold NaN or Inf", what)
                                         : CGP_ERR_NONFINITE;
    char prefix[64]; /* "<what>: key frame F, marker i is ..." */
    snprintf(prefix, sizeof prefix, "%s: key ", what);
    return cgp_check_edit_reach(neutral, n_markers, markers, n, frames, prefix, bad, err);
}

/* Room for n key frames of the style (n > 0; the count was checked against SIZE_MAX by the caller). */
static cgp_status alloc_keys(cgp_style *s, size_t n, cgp_error *err) {
    s->key_frames = cgp_alloc_array(&s->alloc, n, sizeof(int64_t));
    s->key_markers = cgp_alloc_array(&s->alloc, n * 3 * s->n_markers, sizeof(double));
    if (!s->key_frames || !s->key_markers) return cgp_fail(err, CGP_ERR_OUT_OF_MEMORY, "style: out of memory");
    s->n_keys = n;
    return CGP_OK;
}

/* The weight-space model's checks (create's arguments and a file's WSPC section; `bad` as check_keys): the
 * codes and numbers in range, and a fitted GP of the model's shape where the space needs one: K -> K, or for
 * the LOWRANK models n_inputs -> rank with inputs strictly increasing below K and finite loadings (K x rank).
 * One message for all (the engine runtime carries every string). */
static cgp_status check_weight_space(const cgp_gp *gp, int space, double prior, int model, double floor_w,
                                     const uint32_t *inputs, size_t n_inputs, const double *loadings, size_t K,
                                     const char *what, cgp_status bad, cgp_error *err) {
    int ok = space >= CGP_WEIGHT_SPACE_MARKERS && space <= CGP_WEIGHT_SPACE_BOTH && model >= CGP_WEIGHT_MODEL_ADDITIVE &&
             model <= CGP_WEIGHT_MODEL_LOWRANK_GAIN && isfinite(prior) && prior > 0 && isfinite(floor_w) && floor_w > 0;
    if (!gp) ok = ok && space == CGP_WEIGHT_SPACE_MARKERS;
    else if (!is_lowrank(model)) ok = ok && cgp_gp_is_fitted(gp) && cgp_gp_d_in(gp) == cgp_gp_d_out(gp) && !n_inputs;
    else {
        const size_t r = cgp_gp_d_out(gp);
        ok = ok && cgp_gp_is_fitted(gp) && inputs && loadings && n_inputs >= 1 && n_inputs <= CGP_WEIGHT_MAX_INPUTS &&
             cgp_gp_d_in(gp) == n_inputs && r >= 1 && r <= CGP_WEIGHT_MAX_RANK && K >= 1 && K <= SIZE_MAX / 8 / r;
        for (size_t j = 0; ok && j < n_inputs; ++j) ok = inputs[j] < K && (j == 0 || inputs[j] > inputs[j - 1]);
        for (size_t i = 0; ok && i < K * r; ++i) ok = isfinite(loadings[i]);
    }
    if (!ok)
        return cgp_fail(err, bad, "%s: bad weight space %d / model %d / prior %g / floor %g / GP / inputs / loadings",
                        what, space, model, prior, floor_w);
    return CGP_OK;
}

/* s->ws's LOWRANK arrays, copied into the style's own (n_inputs 0: none). */
static cgp_status set_weight_arrays(cgp_style *s, const uint32_t *inputs, size_t n_inputs, const double *loadings,
                                    size_t K, size_t r, cgp_error *err) {
    if (!n_inputs) return CGP_OK;
    s->weight_inputs = cgp_alloc_array(&s->alloc, n_inputs, sizeof(uint32_t));
    s->weight_loadings = cgp_alloc_array(&s->alloc, K * r, sizeof(double));
    if (!s->weight_inputs || !s->weight_loadings) return cgp_fail(err, CGP_ERR_OUT_OF_MEMORY, "style: out of memory");
    if (inputs) memcpy(s->weight_inputs, inputs, n_inputs * sizeof(uint32_t));
    if (loadings) memcpy(s->weight_loadings, loadings, K * r * sizeof(double));
    s->ws.inputs = s->weight_inputs;
    s->ws.loadings = s->weight_loadings;
    s->ws.n_inputs = n_inputs;
    s->ws.n_shapes = K;
    return CGP_OK;
}

cgp_status cgp_style_create(const cgp_region_model *model, const cgp_gp *gp, size_t n_markers,
                            const double *source_neutral, const char *layout_json, double fps,
                            const cgp_style_opts *opts, cgp_style **out, cgp_error *err) {
    CGP_CHECK_NOT_NULL(err, out, "out");
    *out = NULL;
    CGP_CHECK_NOT_NULL(err, model, "model");
    CGP_CHECK_NOT_NULL(err, gp, "gp");
    CGP_CHECK_NOT_NULL(err, source_neutral, "source_neutral");
    cgp_style_opts o = opts ? *opts : cgp_style_opts_default();
    if (opts) CGP_TRY(cgp_check_guard(opts->guard, "opts", err));
    if (n_markers == 0) return cgp_fail(err, CGP_ERR_INVALID_ARG, "n_markers must be > 0");
    CGP_TRY(check_parts(model, gp, n_markers, fps, "cgp_style_create", CGP_ERR_INVALID_ARG, err));
    CGP_TRY(cgp_check_finite(source_neutral, 3 * n_markers, "source_neutral", err));
    size_t len = layout_json ? strlen(layout_json) : 0;
    if (len >= STYLE_MAX_LAYOUT)
        return cgp_fail(err, CGP_ERR_INVALID_ARG, "layout_json is %zu bytes, more than the %zu allowed", len,
                        STYLE_MAX_LAYOUT - 1);
    size_t d = 0;
    CGP_TRY(cgp_region_model_shape(model, NULL, NULL, &d, err));
    if (o.source_features) {
        if (o.n_source_frames == 0)
            return cgp_fail(err, CGP_ERR_INVALID_ARG, "opts.n_source_frames must be > 0 with source_features");
        if (o.n_source_frames > SIZE_MAX / d / sizeof(double))
            return cgp_fail(err, CGP_ERR_INVALID_ARG, "opts.n_source_frames = %zu is too large", o.n_source_frames);
        CGP_TRY(cgp_check_finite(o.source_features, o.n_source_frames * d, "opts.source_features", err));
    }
    if (o.n_key_frames) {
        CGP_CHECK_NOT_NULL(err, o.key_frames, "opts.key_frames");
        CGP_CHECK_NOT_NULL(err, o.key_markers, "opts.key_markers");
        if (o.n_key_frames > STYLE_MAX_KEYS || o.n_key_frames > SIZE_MAX / (3 * n_markers) / sizeof(double))
            return cgp_fail(err, CGP_ERR_INVALID_ARG, "opts.n_key_frames = %zu is too large", o.n_key_frames);
        CGP_TRY(check_keys(o.key_frames, o.key_markers, o.n_key_frames, n_markers, source_neutral,
                           "opts.key_frames", CGP_ERR_INVALID_ARG, err));
    }
#if CGP_RUNTIME /* the runtime fits no GP: a weight-space style comes from a file */
    if (o.weight_gp || o.weight_space != CGP_WEIGHT_SPACE_MARKERS)
        return cgp_fail(err, CGP_ERR_INVALID_ARG, "opts.weight_gp: not in the runtime");
#else
    CGP_TRY(check_weight_space(o.weight_gp, o.weight_space, o.weight_prior, o.weight_model, o.weight_gain_floor,
                               o.weight_inputs, o.weight_n_inputs, o.weight_loadings, o.weight_n_shapes,
                               "opts.weight_gp", CGP_ERR_INVALID_ARG, err));
#endif
    cgp_allocator a = cgp_allocator_or_default(o.allocator);
    cgp_style *s = cgp_calloc_array(&a, 1, sizeof *s);
    if (!s) return cgp_fail(err, CGP_ERR_OUT_OF_MEMORY, "cgp_style_create: out of memory");
    s->alloc = a;
    s->n_markers = n_markers;
    s->ws = (cgp_style_weights){NULL, o.weight_space, o.weight_model, o.weight_prior, o.weight_gain_floor, NULL, NULL, 0, 0};
    s->fps = fps;
    s->guard_enabled = o.guard_enabled ? 1 : 0;
    cgp_status st = copy_models(s, model, gp, err);
    if (st == CGP_OK) st = set_layout(s, layout_json ? layout_json : "", len, err);
    if (st == CGP_OK) {
        s->neutral = cgp_alloc_array(&a, 3 * n_markers, sizeof(double));
        if (!s->neutral) st = cgp_fail(err, CGP_ERR_OUT_OF_MEMORY, "cgp_style_create: out of memory");
        else memcpy(s->neutral, source_neutral, 3 * n_markers * sizeof(double));
    }
    if (st == CGP_OK && o.source_features) st = make_novelty(s, o.source_features, o.n_source_frames, d, err);
    if (st == CGP_OK && o.n_key_frames) {
        st = alloc_keys(s, o.n_key_frames, err);
        if (st == CGP_OK) {
            memcpy(s->key_frames, o.key_frames, o.n_key_frames * sizeof(int64_t));
            memcpy(s->key_markers, o.key_markers, o.n_key_frames * 3 * n_markers * sizeof(double));
        }
    }
#if !CGP_RUNTIME
    if (st == CGP_OK && o.weight_gp) st = cgp_gp_copy(o.weight_gp, &s->alloc, &s->weight_gp, err);
    s->ws.gp = s->weight_gp;
    if (st == CGP_OK && o.weight_gp && is_lowrank(o.weight_model))
        st = set_weight_arrays(s, o.weight_inputs, o.weight_n_inputs, o.weight_loadings, o.weight_n_shapes,
                               cgp_gp_d_out(o.weight_gp), err);
#endif
    if (st != CGP_OK) {
        cgp_style_destroy(s);
        return st;
    }
    *out = s;
    cgp_ok(err);
    return CGP_OK;
}

/* The three sections of a style file; the writers hold their payloads (free them with free_parts). */
typedef struct parts {
    cgp_writer rm, gp, meta, nov, keys, wspace;
    cgp_section sec[6];
    size_t n; /* 3, plus the optional novelty, key-frame and weight-space sections */
} parts;

static void free_parts(parts *p) {
    cgp_writer_free(&p->rm);
    cgp_writer_free(&p->gp);
    cgp_writer_free(&p->meta);
    cgp_writer_free(&p->nov);
    cgp_writer_free(&p->keys);
    cgp_writer_free(&p->wspace);
}

static cgp_status build_parts(const cgp_style *s, parts *p, cgp_error *err) {
    cgp_writer_init(&p->rm, &s->alloc);
    cgp_writer_init(&p->gp, &s->alloc);
    cgp_writer_init(&p->meta, &s->alloc);
    cgp_writer_init(&p->nov, &s->alloc);
    cgp_writer_init(&p->keys, &s->alloc);
    cgp_writer_init(&p->wspace, &s->alloc);
    p->n = 3;
    cgp_region_model_write(s->model, &p->rm);
    CGP_TRY(cgp_writer_status(&p->rm, err));
    CGP_TRY(cgp_gp_write(s->gp, &p->gp, err));
    CGP_TRY(cgp_writer_status(&p->gp, err));
    cgp_write_u64(&p->meta, s->n_markers);
    cgp_write_f64(&p->meta, s->fps);
    cgp_write_u32(&p->meta, (uint32_t)s->guard_enabled);
    cgp_write_f64s(&p->meta, s->neutral, 3 * s->n_markers);
    cgp_write_u64(&p->meta, s->layout_len);
    cgp_write_bytes(&p->meta, s->layout, s->layout_len);
    CGP_TRY(cgp_writer_status(&p->meta, err));
    p->sec[0] = (cgp_section){CGP_REGION_MODEL_TAG, CGP_REGION_MODEL_VERSION, p->rm.data, p->rm.size};
    p->sec[1] = (cgp_section){CGP_GP_SECTION, CGP_GP_SECTION_VERSION, p->gp.data, p->gp.size};
    p->sec[2] = (cgp_section){STYLE_META, STYLE_META_VERSION, p->meta.data, p->meta.size};
    if (s->nov.n) { /* NOVL v1: n, d, radius, scale[d], fallback[d], features[n x d] */
        cgp_write_u64(&p->nov, s->nov.n);
        cgp_write_u64(&p->nov, s->nov.d);
        cgp_write_f64(&p->nov, s->nov.radius);
        cgp_write_f64s(&p->nov, s->nov.scale, s->nov.d);
        cgp_write_f64s(&p->nov, s->nov.fallback, s->nov.d);
        cgp_write_f64s(&p->nov, s->nov.features, s->nov.n * s->nov.d);
        CGP_TRY(cgp_writer_status(&p->nov, err));
        p->sec[p->n++] = (cgp_section){STYLE_NOVELTY, STYLE_NOVELTY_VERSION, p->nov.data, p->nov.size};
    }
    if (s->n_keys) { /* KEYS v1: n, frames[n] (as u64), markers[n x M x 3] */
        cgp_write_u64(&p->keys, s->n_keys);
        for (size_t i = 0; i < s->n_keys; ++i) cgp_write_u64(&p->keys, (uint64_t)s->key_frames[i]);
        cgp_write_f64s(&p->keys, s->key_markers, s->n_keys * 3 * s->n_markers);
        CGP_TRY(cgp_writer_status(&p->keys, err));
        p->sec[p->n++] = (cgp_section){STYLE_KEYS, STYLE_KEYS_VERSION, p->keys.data, p->keys.size};
    }
#if !CGP_RUNTIME /* a runtime style never has one (see cgp_style_create) */
    if (s->weight_gp) { /* WSPC v1: space (u32), prior (f64), model (u32), gain floor (f64), the GP (as GPRC's);
                          * v2 (the LOWRANK models only; the others keep v1's bytes, though their GP is now a
                          * version-3 GP section, which libcgp before the kernel option refuses): after the
                          * floor K (u64), rank (u32), n_inputs (u32), inputs[n_inputs] (u32), loadings[K x rank]
                          * (f64) */
        const int lowrank = is_lowrank(s->ws.model);
        cgp_write_u32(&p->wspace, (uint32_t)s->ws.space);
        cgp_write_f64(&p->wspace, s->ws.prior);
        cgp_write_u32(&p->wspace, (uint32_t)s->ws.model);
        cgp_write_f64(&p->wspace, s->ws.gain_floor);
        if (lowrank) {
            cgp_write_u64(&p->wspace, s->ws.n_shapes);
            cgp_write_u32(&p->wspace, (uint32_t)cgp_gp_d_out(s->weight_gp));
            cgp_write_u32(&p->wspace, (uint32_t)s->ws.n_inputs);
            for (size_t j = 0; j < s->ws.n_inputs; ++j) cgp_write_u32(&p->wspace, s->ws.inputs[j]);
            cgp_write_f64s(&p->wspace, s->ws.loadings, s->ws.n_shapes * cgp_gp_d_out(s->weight_gp));
        }
        CGP_TRY(cgp_gp_write(s->weight_gp, &p->wspace, err));
        CGP_TRY(cgp_writer_status(&p->wspace, err));
        p->sec[p->n++] = (cgp_section){STYLE_WSPACE, lowrank ? 2u : 1u, p->wspace.data, p->wspace.size};
    }
#endif
    return CGP_OK;
}

/* The bytes must load back (every check of cgp_style_load_memory) before anyone sees them. */
static cgp_status verify_style(const void *obj, const unsigned char *data, size_t size, cgp_error *err) {
    const cgp_style *s = obj;
    cgp_style *back = NULL;
    cgp_error sub;
    if (cgp_style_load_memory(data, size, &s->alloc, &back, &sub) != CGP_OK)
        return cgp_fail(err, CGP_ERR_INTERNAL, "style: the written file does not load back (%s)", sub.msg);
    cgp_style_destroy(back);
    return CGP_OK;
}

/* The style's sections through serial.c's one save path (to memory, or to path atomically). */
static cgp_status save_style(const cgp_style *s, const char *path, unsigned char **data, size_t *size,
                             cgp_error *err) {
    parts p;
    cgp_status st = build_parts(s, &p, err);
    if (st == CGP_OK) st = cgp_container_save(&s->alloc, STYLE_KIND, p.sec, p.n, verify_style, s, path, data, size, err);
    free_parts(&p);
    if (st == CGP_OK) cgp_ok(err);
    return st;
}

cgp_status cgp_style_save_memory(const cgp_style *s, unsigned char **data, size_t *size, cgp_error *err) {
    CGP_CHECK_NOT_NULL(err, s, "style");
    CGP_CHECK_NOT_NULL(err, data, "data");
    CGP_CHECK_NOT_NULL(err, size, "size");
    *data = NULL;
    *size = 0;
    return save_style(s, NULL, data, size, err);
}

void cgp_style_free_buffer(const cgp_style *s, unsigned char *data) {
    if (!data) return;
    cgp_allocator a = s ? s->alloc : cgp_allocator_or_default(NULL);
    cgp_free(&a, data);
}

cgp_status cgp_style_save(const cgp_style *s, const char *path, cgp_error *err) {
    CGP_CHECK_NOT_NULL(err, s, "style");
    CGP_CHECK_NOT_NULL(err, path, "path");
    return save_style(s, path, NULL, NULL, err);
}

static cgp_status read_novelty(cgp_style *s, const cgp_section *sec, cgp_error *err) {
    cgp_reader r;
    cgp_reader_init(&r, sec->data, sec->size, "style file section NOVL");
    uint64_t n = cgp_read_u64(&r), d = cgp_read_u64(&r);
    double R = cgp_read_f64(&r);
    CGP_TRY(cgp_reader_status(&r, err));
    size_t dm = 0;
    CGP_TRY(cgp_region_model_shape(s->model, NULL, NULL, &dm, err));
    if (d != dm || n == 0 || n > CGP_STYLE_MAX_SOURCE || (n + 2) * d * sizeof(double) != r.size - r.pos)
        return cgp_fail(err, CGP_ERR_BAD_FORMAT, "style file section NOVL: %llu frames x %llu features do not fit "
                        "the model (%zu features) or the section's size", (unsigned long long)n,
                        (unsigned long long)d, dm);
    /* the guard divides by 2 R^2: finite and nonzero, or over^2 / (2 R^2) is inf / inf or 0 / 0 = NaN */
    if (!(R > 0) || !isfinite(2.0 * R * R) || !(2.0 * R * R > 0))
        return cgp_fail(err, CGP_ERR_BAD_FORMAT, "style file section NOVL: radius %g must be positive, 2 R^2 "
                        "finite and nonzero", R);
    double *sc = cgp_alloc_array(&s->alloc, d, sizeof(double)), *fb = cgp_alloc_array(&s->alloc, d, sizeof(double));
    double *inv = cgp_alloc_array(&s->alloc, d, sizeof(double));
    double *F = cgp_alloc_array(&s->alloc, (size_t)(n * d), sizeof(double));
    if (!sc || !fb || !inv || !F) {
        cgp_free(&s->alloc, sc), cgp_free(&s->alloc, fb), cgp_free(&s->alloc, inv), cgp_free(&s->alloc, F);
        return cgp_fail(err, CGP_ERR_OUT_OF_MEMORY, "cgp_style_load: out of memory");
    }
    s->nov = (cgp_style_novelty){(size_t)n, (size_t)d, F, sc, inv, fb, R, NULL};
    cgp_read_f64s(&r, sc, (size_t)d);
    cgp_read_f64s(&r, fb, (size_t)d);
    cgp_read_f64s(&r, F, (size_t)(n * d));
    CGP_TRY(cgp_reader_finish(&r, err));
    if (cgp_check_finite(sc, (size_t)d, "scale", err) != CGP_OK || cgp_check_finite(fb, (size_t)d, "fallback", err) != CGP_OK ||
        cgp_check_finite(F, (size_t)(n * d), "features", err) != CGP_OK)
        return cgp_fail(err, CGP_ERR_BAD_FORMAT, "style file section NOVL: NaN or Inf");
    for (size_t j = 0; j < d; ++j) {
        inv[j] = 1.0 / sc[j];
        if (!(sc[j] > 0) || !isfinite(inv[j])) /* a denormal s_j: 1 / s_j = inf, every frame infinitely far */
            return cgp_fail(err, CGP_ERR_BAD_FORMAT, "style file section NOVL: scale %zu is not positive with a "
                            "finite reciprocal", j);
    }
    return cgp_novelty_make_blocks(&s->alloc, &s->nov, err);
}

static cgp_status read_keys(cgp_style *s, const cgp_section *sec, cgp_error *err) {
    cgp_reader r;
    cgp_reader_init(&r, sec->data, sec->size, "style file section KEYS");
    uint64_t n = cgp_read_u64(&r);
    CGP_TRY(cgp_reader_status(&r, err));
    const uint64_t per_key = sizeof(uint64_t) + 3 * (uint64_t)s->n_markers * sizeof(double);
    if (n == 0 || n > STYLE_MAX_KEYS || n * per_key != r.size - r.pos)
        return cgp_fail(err, CGP_ERR_BAD_FORMAT, "style file section KEYS: %llu key frames do not fit the "
                        "section's size", (unsigned long long)n);
    CGP_TRY(alloc_keys(s, (size_t)n, err));
    for (size_t i = 0; i < s->n_keys; ++i) {
        uint64_t f = cgp_read_u64(&r);
        if (f > (uint64_t)INT64_MAX)
            return cgp_fail(err, CGP_ERR_BAD_FORMAT, "style file section KEYS: key frame %zu is out of range", i);
        s->key_frames[i] = (int64_t)f;
    }
    cgp_read_f64s(&r, s->key_markers, s->n_keys * 3 * s->n_markers);
    CGP_TRY(cgp_reader_finish(&r, err));
    return check_keys(s->key_frames, s->key_markers, s->n_keys, s->n_markers, s->neutral,
                      "style file section KEYS", CGP_ERR_BAD_FORMAT, err);
}

static cgp_status read_weight_space(cgp_style *s, const cgp_section *sec, cgp_error *err) {
    cgp_reader r;
    cgp_reader_init(&r, sec->data, sec->size, "style file section WSPC");
    uint32_t space = cgp_read_u32(&r);
    double prior = cgp_read_f64(&r);
    uint32_t model = cgp_read_u32(&r);
    double floor_w = cgp_read_f64(&r);
    CGP_TRY(cgp_reader_status(&r, err));
    if (space > CGP_WEIGHT_SPACE_BOTH || model > CGP_WEIGHT_MODEL_LOWRANK_GAIN) space = model = 99; /* refused below */
    const int lowrank = is_lowrank((int)model);
    if (lowrank != (sec->version >= 2)) model = 99; /* a v1 section has no low-rank model, a v2 only those */
    uint64_t K = 0;
    uint32_t n_in = 0, rank = 0;
    if (lowrank) {
        K = cgp_read_u64(&r);
        rank = cgp_read_u32(&r);
        n_in = cgp_read_u32(&r);
        CGP_TRY(cgp_reader_status(&r, err));
        if (n_in == 0 || n_in > CGP_WEIGHT_MAX_INPUTS || rank == 0 || rank > CGP_WEIGHT_MAX_RANK || K == 0 ||
            K > sec->size / 8 / rank)
            return cgp_fail(err, CGP_ERR_BAD_FORMAT, "style file section WSPC: %u inputs, rank %u, %llu shapes",
                            n_in, rank, (unsigned long long)K);
        CGP_TRY(set_weight_arrays(s, NULL, n_in, NULL, (size_t)K, rank, err));
        for (uint32_t j = 0; j < n_in; ++j) s->weight_inputs[j] = cgp_read_u32(&r);
        cgp_read_f64s(&r, s->weight_loadings, (size_t)K * rank);
    }
    CGP_TRY(cgp_gp_read(&r, &s->alloc, &s->weight_gp, err));
    CGP_TRY(cgp_reader_finish(&r, err));
    if (lowrank && cgp_gp_d_out(s->weight_gp) != rank) model = 99; /* refused below */
    s->ws = (cgp_style_weights){s->weight_gp, (int)space, (int)model, prior, floor_w, s->weight_inputs, s->weight_loadings,
                                n_in, (size_t)K};
    return check_weight_space(s->weight_gp, s->ws.space, prior, s->ws.model, floor_w, s->weight_inputs, n_in,
                              s->weight_loadings, (size_t)K, "style file section WSPC", CGP_ERR_BAD_FORMAT, err);
}

cgp_status cgp_style_load_memory(const void *data, size_t size, const cgp_allocator *allocator, cgp_style **out,
                                 cgp_error *err) {
    CGP_CHECK_NOT_NULL(err, out, "out");
    *out = NULL;
    CGP_CHECK_NOT_NULL(err, data, "data");
    cgp_section sec[CGP_MAX_SECTIONS];
    size_t ns = 0;
    CGP_TRY(cgp_container_parse(data, size, STYLE_KIND, sec, CGP_MAX_SECTIONS, &ns, err));
    cgp_status st = CGP_OK;
    const cgp_section *srm =
        cgp_need_section(sec, ns, CGP_REGION_MODEL_TAG, CGP_REGION_MODEL_VERSION, "style file", &st, err);
    if (!srm) return st;
    const cgp_section *sgp = cgp_need_section(sec, ns, CGP_GP_SECTION, CGP_GP_SECTION_VERSION, "style file", &st, err);
    if (!sgp) return st;
    const cgp_section *smeta = cgp_need_section(sec, ns, STYLE_META, STYLE_META_VERSION, "style file", &st, err);
    if (!smeta) return st;

    cgp_allocator a = cgp_allocator_or_default(allocator);
    cgp_style *s = cgp_calloc_array(&a, 1, sizeof *s);
    if (!s) return cgp_fail(err, CGP_ERR_OUT_OF_MEMORY, "cgp_style_load: out of memory");
    s->alloc = a;
    s->ws = (cgp_style_weights){NULL, CGP_WEIGHT_SPACE_MARKERS, CGP_WEIGHT_MODEL_ADDITIVE, CGP_WEIGHT_PRIOR_DEFAULT,
                                CGP_WEIGHT_GAIN_FLOOR_DEFAULT, NULL, NULL, 0, 0};

    cgp_reader r;
    cgp_reader_init(&r, srm->data, srm->size, "style file section RMOD");
    st = cgp_region_model_read(&r, srm->version, &a, &s->model, err);
    if (st == CGP_OK) st = cgp_reader_finish(&r, err);
    if (st == CGP_OK) {
        cgp_reader_init(&r, sgp->data, sgp->size, "style file section GPRC");
        st = cgp_gp_read(&r, &a, &s->gp, err);
        if (st == CGP_OK) st = cgp_reader_finish(&r, err);
    }
    if (st == CGP_OK) {
        cgp_reader_init(&r, smeta->data, smeta->size, "style file section META");
        uint64_t M = cgp_read_u64(&r);
        s->fps = cgp_read_f64(&r);
        uint32_t guard = cgp_read_u32(&r);
        st = cgp_reader_status(&r, err);
        if (st == CGP_OK && (M == 0 || M > STYLE_MAX_MARKERS || M * 3 * sizeof(double) > r.size - r.pos))
            st = cgp_fail(err, CGP_ERR_BAD_FORMAT, "style file section META: implausible marker count %llu",
                          (unsigned long long)M);
        if (st == CGP_OK && guard > 1)
            st = cgp_fail(err, CGP_ERR_BAD_FORMAT, "style file section META: guard flag %u is not 0 or 1", guard);
        if (st == CGP_OK) {
            s->n_markers = (size_t)M;
            s->guard_enabled = (int)guard;
            s->neutral = cgp_alloc_array(&a, 3 * s->n_markers, sizeof(double));
            if (!s->neutral) st = cgp_fail(err, CGP_ERR_OUT_OF_MEMORY, "cgp_style_load: out of memory");
        }
        if (st == CGP_OK) {
            cgp_read_f64s(&r, s->neutral, 3 * s->n_markers);
            size_t len = cgp_read_count(&r, STYLE_MAX_LAYOUT - 1, 1);
            st = cgp_reader_status(&r, err);
            if (st == CGP_OK) st = set_layout(s, (const char *)r.data + r.pos, len, err);
            if (st == CGP_OK) {
                r.pos += len;
                st = cgp_reader_finish(&r, err);
            }
            if (st == CGP_OK && memchr(s->layout, '\0', s->layout_len))
                st = cgp_fail(err, CGP_ERR_BAD_FORMAT, "style file section META: the layout holds a NUL byte");
        }
        if (st == CGP_OK && cgp_check_finite(s->neutral, 3 * s->n_markers, "source neutral", err) != CGP_OK)
            st = cgp_fail(err, CGP_ERR_BAD_FORMAT, "style file section META: the source neutral holds NaN or Inf");
    }
    if (st == CGP_OK) st = check_parts(s->model, s->gp, s->n_markers, s->fps, "style file", CGP_ERR_BAD_FORMAT, err);
    const cgp_section *snov = st == CGP_OK ? cgp_find_section(sec, ns, STYLE_NOVELTY) : NULL;
    if (snov) { /* optional (files from before it have none: no novelty guard) */
        snov = cgp_need_section(sec, ns, STYLE_NOVELTY, STYLE_NOVELTY_VERSION, "style file", &st, err);
        if (snov) st = read_novelty(s, snov, err);
    }
    const cgp_section *skeys = st == CGP_OK ? cgp_find_section(sec, ns, STYLE_KEYS) : NULL;
    if (skeys) { /* optional (files from before it, or learnt without key frames, have none) */
        skeys = cgp_need_section(sec, ns, STYLE_KEYS, STYLE_KEYS_VERSION, "style file", &st, err);
        if (skeys) st = read_keys(s, skeys, err);
    }
    const cgp_section *sws = st == CGP_OK ? cgp_find_section(sec, ns, STYLE_WSPACE) : NULL;
    if (sws) { /* optional (files from before it, or learnt without a rig, have none: the marker space) */
        sws = cgp_need_section(sec, ns, STYLE_WSPACE, STYLE_WSPACE_VERSION, "style file", &st, err);
        if (sws) st = read_weight_space(s, sws, err);
    }
    if (st != CGP_OK) {
        cgp_style_destroy(s);
        return st;
    }
    *out = s;
    cgp_ok(err);
    return CGP_OK;
}

cgp_status cgp_style_load(const char *path, const cgp_allocator *allocator, cgp_style **out, cgp_error *err) {
    CGP_CHECK_NOT_NULL(err, out, "out");
    *out = NULL;
    CGP_CHECK_NOT_NULL(err, path, "path");
    unsigned char *buf = NULL;
    size_t size = 0;
    CGP_TRY(cgp_read_file(path, allocator, &buf, &size, err));
    cgp_status st = cgp_style_load_memory(buf, size, allocator, out, err);
    if (st != CGP_OK && err) {
        /* Name the file in the message. */
        char msg[CGP_ERROR_MSG_SIZE];
        char old[CGP_ERROR_MSG_SIZE];
        memcpy(old, err->msg, sizeof old);
        if (snprintf(msg, sizeof msg, "%s: %s", path, old) >= 0) memcpy(err->msg, msg, sizeof msg);
    }
    cgp_free(allocator, buf);
    return st;
}

const cgp_region_model *cgp_style_region_model(const cgp_style *s) { return s ? s->model : NULL; }
const cgp_gp *cgp_style_gp(const cgp_style *s) { return s ? s->gp : NULL; }
size_t cgp_style_n_markers(const cgp_style *s) { return s ? s->n_markers : 0; }
const double *cgp_style_source_neutral(const cgp_style *s) { return s ? s->neutral : NULL; }
const char *cgp_style_layout_json(const cgp_style *s) { return s ? s->layout : NULL; }
double cgp_style_fps(const cgp_style *s) { return s ? s->fps : NAN; }
int cgp_style_guard_enabled(const cgp_style *s) { return s ? s->guard_enabled : 0; }
size_t cgp_style_n_source_frames(const cgp_style *s) { return s ? s->nov.n : 0; }
size_t cgp_style_n_key_frames(const cgp_style *s) { return s ? s->n_keys : 0; }
const int64_t *cgp_style_key_frames(const cgp_style *s) { return s && s->n_keys ? s->key_frames : NULL; }
const double *cgp_style_key_markers(const cgp_style *s) { return s && s->n_keys ? s->key_markers : NULL; }
const cgp_style_novelty *cgp_style_novelty_of(const cgp_style *s) { return s && s->nov.n ? &s->nov : NULL; }
const cgp_style_weights *cgp_style_weights_of(const cgp_style *s) { return &s->ws; }
#if !CGP_RUNTIME /* authoring library only (see cgp.h) */
const cgp_gp *cgp_style_weight_gp(const cgp_style *s) { return s ? s->weight_gp : NULL; }
int cgp_style_weight_space(const cgp_style *s) { return s ? s->ws.space : CGP_WEIGHT_SPACE_MARKERS; }
double cgp_style_weight_prior(const cgp_style *s) { return s ? s->ws.prior : NAN; }
int cgp_style_weight_model(const cgp_style *s) { return s ? s->ws.model : CGP_WEIGHT_MODEL_ADDITIVE; }
double cgp_style_weight_gain_floor(const cgp_style *s) { return s ? s->ws.gain_floor : NAN; }
const uint32_t *cgp_style_weight_inputs(const cgp_style *s, size_t *n_out) {
    if (n_out) *n_out = s ? s->ws.n_inputs : 0;
    return s ? s->weight_inputs : NULL;
}
const double *cgp_style_weight_loadings(const cgp_style *s, size_t *K_out, size_t *rank_out) {
    const int has = s && s->weight_loadings;
    if (K_out) *K_out = has ? s->ws.n_shapes : 0;
    if (rank_out) *rank_out = has ? cgp_gp_d_out(s->weight_gp) : 0;
    return has ? s->weight_loadings : NULL;
}
#endif
