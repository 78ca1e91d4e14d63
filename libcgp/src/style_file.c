/* Style models (paper section 4.2, Fig. 6): a region model, a GP and what applying them to another face
 * needs, in one versioned, checksummed container file of kind 'STYL'. */
#include "gp.h"
#include "region_model.h"
#include "serial.h"

#include <stdio.h>
#include <string.h>

#define STYLE_KIND CGP_FOURCC('S', 'T', 'Y', 'L')
#define STYLE_META CGP_FOURCC('M', 'E', 'T', 'A')
#define STYLE_META_VERSION 1u
#define STYLE_MAX_LAYOUT ((size_t)64 << 20)
#define STYLE_MAX_MARKERS ((uint64_t)1 << 24)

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
};

cgp_style_opts cgp_style_opts_default(void) {
    cgp_style_opts o;
    memset(&o, 0, sizeof o);
    o.guard = CGP_OPTS_GUARD;
    o.guard_enabled = 1;
    o.allocator = NULL;
    return o;
}

void cgp_style_destroy(cgp_style *s) {
    if (s == NULL) return;
    cgp_allocator a = s->alloc;
    cgp_region_model_destroy(s->model);
    cgp_gp_destroy(s->gp);
    cgp_free(&a, s->neutral);
    cgp_free(&a, s->layout);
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
    cgp_writer_init(&w, &s->alloc);
    st = cgp_gp_write(gp, &w, err);
    if (st == CGP_OK) st = cgp_writer_status(&w, err);
    if (st == CGP_OK) {
        cgp_reader r;
        cgp_reader_init(&r, w.data, w.size, "GP copy");
        st = cgp_gp_read(&r, &s->alloc, &s->gp, err);
    }
    cgp_writer_free(&w);
    return st;
}

static cgp_status set_layout(cgp_style *s, const char *text, size_t len, cgp_error *err) {
    s->layout = cgp_alloc(&s->alloc, len + 1);
    if (!s->layout) return cgp_fail(err, CGP_ERR_OUT_OF_MEMORY, "style: out of memory for the layout");
    if (len) memcpy(s->layout, text, len);
    s->layout[len] = '\0';
    s->layout_len = len;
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
    cgp_allocator a = cgp_allocator_or_default(o.allocator);
    cgp_style *s = cgp_calloc_array(&a, 1, sizeof *s);
    if (!s) return cgp_fail(err, CGP_ERR_OUT_OF_MEMORY, "cgp_style_create: out of memory");
    s->alloc = a;
    s->n_markers = n_markers;
    s->fps = fps;
    s->guard_enabled = o.guard_enabled ? 1 : 0;
    cgp_status st = copy_models(s, model, gp, err);
    if (st == CGP_OK) st = set_layout(s, layout_json ? layout_json : "", len, err);
    if (st == CGP_OK) {
        s->neutral = cgp_alloc_array(&a, 3 * n_markers, sizeof(double));
        if (!s->neutral) st = cgp_fail(err, CGP_ERR_OUT_OF_MEMORY, "cgp_style_create: out of memory");
        else memcpy(s->neutral, source_neutral, 3 * n_markers * sizeof(double));
    }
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
    cgp_writer rm, gp, meta;
    cgp_section sec[3];
} parts;

static void free_parts(parts *p) {
    cgp_writer_free(&p->rm);
    cgp_writer_free(&p->gp);
    cgp_writer_free(&p->meta);
}

static cgp_status build_parts(const cgp_style *s, parts *p, cgp_error *err) {
    cgp_writer_init(&p->rm, &s->alloc);
    cgp_writer_init(&p->gp, &s->alloc);
    cgp_writer_init(&p->meta, &s->alloc);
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
    return CGP_OK;
}

cgp_status cgp_style_save_memory(const cgp_style *s, unsigned char **data, size_t *size, cgp_error *err) {
    CGP_CHECK_NOT_NULL(err, s, "style");
    CGP_CHECK_NOT_NULL(err, data, "data");
    CGP_CHECK_NOT_NULL(err, size, "size");
    *data = NULL;
    *size = 0;
    parts p;
    cgp_status st = build_parts(s, &p, err);
    cgp_writer w;
    cgp_writer_init(&w, &s->alloc);
    if (st == CGP_OK) {
        cgp_container_write(&w, STYLE_KIND, p.sec, 3);
        st = cgp_writer_status(&w, err);
    }
    free_parts(&p);
    if (st != CGP_OK) {
        cgp_writer_free(&w);
        return st;
    }
    *data = w.data;
    *size = w.size;
    cgp_ok(err);
    return CGP_OK;
}

void cgp_style_free_buffer(const cgp_style *s, unsigned char *data) {
    if (!data) return;
    cgp_allocator a = s ? s->alloc : cgp_allocator_or_default(NULL);
    cgp_free(&a, data);
}

cgp_status cgp_style_save(const cgp_style *s, const char *path, cgp_error *err) {
    CGP_CHECK_NOT_NULL(err, s, "style");
    CGP_CHECK_NOT_NULL(err, path, "path");
    parts p;
    cgp_status st = build_parts(s, &p, err);
    /* The container writer does the atomic temp file + fsync + rename. */
    if (st == CGP_OK) st = cgp_container_write_file(path, STYLE_KIND, p.sec, 3, err);
    free_parts(&p);
    if (st == CGP_OK) cgp_ok(err);
    return st;
}

static const cgp_section *need_section(const cgp_section *sec, size_t n, uint32_t tag, uint32_t max_version,
                                       cgp_status *st, cgp_error *err) {
    char name[5];
    cgp_fourcc_string(tag, name);
    const cgp_section *s = cgp_find_section(sec, n, tag);
    if (!s) {
        *st = cgp_fail(err, CGP_ERR_BAD_FORMAT, "style file: the '%s' section is missing", name);
        return NULL;
    }
    if (s->version > max_version) {
        *st = cgp_fail(err, CGP_ERR_UNSUPPORTED_VERSION,
                       "style file: section '%s' has version %u, newer than the %u this libcgp (%s) reads", name,
                       s->version, max_version, cgp_version_string());
        return NULL;
    }
    if (s->version == 0) {
        *st = cgp_fail(err, CGP_ERR_BAD_FORMAT, "style file: section '%s' has version 0", name);
        return NULL;
    }
    return s;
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
    const cgp_section *srm = need_section(sec, ns, CGP_REGION_MODEL_TAG, CGP_REGION_MODEL_VERSION, &st, err);
    if (!srm) return st;
    const cgp_section *sgp = need_section(sec, ns, CGP_GP_SECTION, CGP_GP_SECTION_VERSION, &st, err);
    if (!sgp) return st;
    const cgp_section *smeta = need_section(sec, ns, STYLE_META, STYLE_META_VERSION, &st, err);
    if (!smeta) return st;

    cgp_allocator a = cgp_allocator_or_default(allocator);
    cgp_style *s = cgp_calloc_array(&a, 1, sizeof *s);
    if (!s) return cgp_fail(err, CGP_ERR_OUT_OF_MEMORY, "cgp_style_load: out of memory");
    s->alloc = a;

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
