/* Face files: a rest mesh's precomputed thin-shell basis W (deformer.c, basis mode), so that the engine
 * runtime deforms the mesh without factorising anything. See cgp.h, section face.
 *
 * File: the container of serial.h, kind "FACE", sections
 *   FMET v1: u64 n_faces | u32 CRC-32 of F (n_faces x 3 little-endian int64) | f64 stretch | f64 bend |
 *            u32 mass | u64 layout length | layout bytes (the style layout's JSON, may be empty)
 *   FBAS v1: the basis (cgp_deformer_write_basis: sizes, precision, rest positions, handles, W row-major). */
#include "face.h"
#include "internal.h"

#include <stdio.h>
#include <string.h>

#define FACE_KIND CGP_FOURCC('F', 'A', 'C', 'E')
#define FACE_META CGP_FOURCC('F', 'M', 'E', 'T')
#define FACE_META_VERSION 1u
#define FACE_BASIS CGP_FOURCC('F', 'B', 'A', 'S')
#define FACE_BASIS_VERSION 1u
#define FACE_MAX_LAYOUT ((size_t)64 << 20)

struct cgp_face {
    cgp_allocator alloc;
    cgp_deformer *deformer; /* basis mode */
    size_t n_faces;
    uint32_t faces_crc;
    double stretch, bend;
    int mass;
    char *layout; /* NUL-terminated, "" when none */
    size_t layout_len;
};

void cgp_face_destroy(cgp_face *face) {
    if (!face) return;
    cgp_allocator a = face->alloc;
    cgp_deformer_destroy(face->deformer);
    cgp_free(&a, face->layout);
    cgp_free(&a, face);
}

static cgp_status set_layout(cgp_face *f, const char *text, size_t len, cgp_error *err) {
    f->layout = cgp_alloc(&f->alloc, len + 1);
    if (!f->layout) return cgp_fail(err, CGP_ERR_OUT_OF_MEMORY, "face: out of memory for the layout");
    if (len) memcpy(f->layout, text, len);
    f->layout[len] = '\0';
    f->layout_len = len;
    return CGP_OK;
}

/* CRC-32 of F as little-endian int64 (the same on every host). */
static cgp_status faces_crc(size_t n_faces, const int64_t *F, const cgp_allocator *a, uint32_t *crc, cgp_error *err) {
    cgp_writer w;
    cgp_writer_init(&w, a);
    cgp_write_i64s(&w, F, 3 * n_faces);
    cgp_status st = cgp_writer_status(&w, err);
    if (st == CGP_OK) *crc = cgp_crc32(w.data, w.size);
    cgp_writer_free(&w);
    return st;
}

/* ---- accessors (both libraries) ---- */

size_t cgp_face_n_vertices(const cgp_face *face) { return face ? cgp_deformer_n_vertices(face->deformer) : 0; }
size_t cgp_face_n_markers(const cgp_face *face) { return face ? cgp_deformer_n_handles(face->deformer) : 0; }
size_t cgp_face_n_faces(const cgp_face *face) { return face ? face->n_faces : 0; }
int cgp_face_precision(const cgp_face *face) {
    return face ? cgp_deformer_precision_in_use(face->deformer) : CGP_DEFORMER_FLOAT32;
}
const char *cgp_face_layout_json(const cgp_face *face) { return face ? face->layout : NULL; }
cgp_deformer *cgp_face_deformer(cgp_face *face) { return face ? face->deformer : NULL; }
const cgp_deformer *cgp_face_deformer_const(const cgp_face *face) { return face ? face->deformer : NULL; }

/* A style's layout JSON also holds what differs between styles of one layout (its edited frames, region
 * names, weight shapes): only the "layout" members are compared, so one face serves every style of its marker
 * layout; texts without that member (or that are not one well-formed object) are compared whole. */
static int same_marker_layout(const char *face_json, size_t face_len, const char *style_json) {
    const size_t style_len = strlen(style_json);
    const char *fv = NULL, *sv = NULL;
    size_t fn = 0, sn = 0;
    if (cgp_json_top_member(face_json, face_len, "layout", &fv, &fn) &&
        cgp_json_top_member(style_json, style_len, "layout", &sv, &sn))
        return fn == sn && memcmp(fv, sv, fn) == 0;
    return face_len == style_len && memcmp(face_json, style_json, face_len) == 0;
}

cgp_status cgp_face_check_style(const cgp_face *face, const cgp_style *style, cgp_error *err) {
    CGP_CHECK_NOT_NULL(err, face, "face");
    CGP_CHECK_NOT_NULL(err, style, "style");
    const size_t fm = cgp_face_n_markers(face), sm = cgp_style_n_markers(style);
    if (fm != sm)
        return cgp_fail(err, CGP_ERR_INVALID_ARG, "face: the face file has %zu markers, the style %zu: it was made for "
                                                   "another layout", fm, sm);
    const char *sl = cgp_style_layout_json(style);
    if (face->layout_len > 0 && sl && sl[0] != '\0' && !same_marker_layout(face->layout, face->layout_len, sl))
        return cgp_fail(err, CGP_ERR_INVALID_ARG,
                        "face: the face file's marker layout differs from the style's (made for another layout)");
    cgp_ok(err);
    return CGP_OK;
}

cgp_status cgp_face_check_mesh(const cgp_face *face, size_t n_vertices, const double *V, size_t n_faces,
                               const int64_t *F, const int64_t *marker_vertices, cgp_error *err) {
    CGP_CHECK_NOT_NULL(err, face, "face");
    CGP_CHECK_NOT_NULL(err, V, "V");
    CGP_CHECK_NOT_NULL(err, F, "F");
    CGP_CHECK_NOT_NULL(err, marker_vertices, "marker_vertices");
    const size_t n = cgp_face_n_vertices(face), h = cgp_face_n_markers(face);
    if (n_vertices != n || n_faces != face->n_faces)
        return cgp_fail(err, CGP_ERR_INVALID_ARG,
                        "face: the mesh has %zu vertices and %zu faces, the face file %zu and %zu", n_vertices,
                        n_faces, n, face->n_faces);
    size_t tmp;
    CGP_TRY(cgp_check_mul(n_faces, 3 * sizeof(int64_t), &tmp, "F", err));
    /* the deformer keeps the rest positions and handles; the faces by their CRC */
    cgp_deformer *d = face->deformer;
    double *rest = cgp_alloc_array(&face->alloc, 3 * n, sizeof(double)); /* not per frame */
    int64_t *hd = cgp_alloc_array(&face->alloc, h, sizeof(int64_t));
    cgp_status st = CGP_OK;
    if (!rest || !hd) st = cgp_fail(err, CGP_ERR_OUT_OF_MEMORY, "face: out of memory");
    if (st == CGP_OK) st = cgp_deformer_rest(d, rest, err);
    if (st == CGP_OK) st = cgp_deformer_handles(d, hd, err);
    for (size_t i = 0; st == CGP_OK && i < 3 * n; ++i)
        if (rest[i] != V[i])
            st = cgp_fail(err, CGP_ERR_INVALID_ARG, "face: vertex %zu of the mesh differs from the face file's", i / 3);
    for (size_t k = 0; st == CGP_OK && k < h; ++k)
        if (hd[k] != marker_vertices[k])
            st = cgp_fail(err, CGP_ERR_INVALID_ARG,
                          "face: marker %zu is on vertex %lld in the face file, %lld here", k, (long long)hd[k],
                          (long long)marker_vertices[k]);
    uint32_t crc = 0;
    if (st == CGP_OK) st = faces_crc(n_faces, F, &face->alloc, &crc, err);
    if (st == CGP_OK && crc != face->faces_crc)
        st = cgp_fail(err, CGP_ERR_INVALID_ARG, "face: the mesh's triangles differ from the face file's");
    cgp_free(&face->alloc, rest);
    cgp_free(&face->alloc, hd);
    if (st == CGP_OK) cgp_ok(err);
    return st;
}

/* ---- load (both libraries) ---- */

static cgp_status read_meta(cgp_face *f, const cgp_section *sm, cgp_error *err) {
    cgp_reader r;
    cgp_reader_init(&r, sm->data, sm->size, "face file section FMET");
    const uint64_t nf = cgp_read_u64(&r);
    f->faces_crc = cgp_read_u32(&r);
    f->stretch = cgp_read_f64(&r);
    f->bend = cgp_read_f64(&r);
    const uint32_t mass = cgp_read_u32(&r);
    const size_t len = cgp_read_count(&r, FACE_MAX_LAYOUT - 1, 1);
    CGP_TRY(cgp_reader_status(&r, err));
    if (nf == 0 || nf > (uint64_t)INT32_MAX || !(isfinite(f->stretch) && f->stretch >= 0) ||
        !(isfinite(f->bend) && f->bend >= 0) || !(f->stretch + f->bend > 0) || mass > 1)
        return cgp_fail(err, CGP_ERR_BAD_FORMAT, "face file section FMET: values are out of range");
    f->n_faces = (size_t)nf;
    f->mass = (int)mass;
    CGP_TRY(set_layout(f, (const char *)r.data + r.pos, len, err));
    r.pos += len;
    if (memchr(f->layout, '\0', f->layout_len))
        return cgp_fail(err, CGP_ERR_BAD_FORMAT, "face file section FMET: the layout holds a NUL byte");
    return cgp_reader_finish(&r, err);
}

cgp_status cgp_face_load_memory(const void *data, size_t size, const cgp_allocator *allocator, cgp_face **out,
                                cgp_error *err) {
    CGP_CHECK_NOT_NULL(err, out, "out");
    *out = NULL;
    CGP_CHECK_NOT_NULL(err, data, "data");
    cgp_section sec[CGP_MAX_SECTIONS];
    size_t ns = 0;
    CGP_TRY(cgp_container_parse(data, size, FACE_KIND, sec, CGP_MAX_SECTIONS, &ns, err));
    cgp_status st = CGP_OK;
    const cgp_section *sm = cgp_need_section(sec, ns, FACE_META, FACE_META_VERSION, "face file", &st, err);
    if (!sm) return st;
    const cgp_section *sb = cgp_need_section(sec, ns, FACE_BASIS, FACE_BASIS_VERSION, "face file", &st, err);
    if (!sb) return st;
    cgp_allocator a = cgp_allocator_or_default(allocator);
    cgp_face *f = cgp_calloc_array(&a, 1, sizeof *f);
    if (!f) return cgp_fail(err, CGP_ERR_OUT_OF_MEMORY, "cgp_face_load: out of memory");
    f->alloc = a;
    st = read_meta(f, sm, err);
    if (st == CGP_OK) {
        cgp_reader r;
        cgp_reader_init(&r, sb->data, sb->size, "face file section FBAS");
        st = cgp_deformer_read_basis(&r, &a, 0, &f->deformer, err);
        if (st == CGP_OK) st = cgp_reader_finish(&r, err);
        /* the basis's count of degenerate triangles left out is reported to users: it cannot exceed F */
        if (st == CGP_OK && cgp_deformer_dropped_faces(f->deformer) > f->n_faces)
            st = cgp_fail(err, CGP_ERR_BAD_FORMAT, "face file section FBAS: %zu dropped faces of %zu",
                          cgp_deformer_dropped_faces(f->deformer), f->n_faces);
    }
    if (st != CGP_OK) {
        cgp_face_destroy(f);
        return st;
    }
    *out = f;
    cgp_ok(err);
    return CGP_OK;
}

cgp_status cgp_face_load(const char *path, const cgp_allocator *allocator, cgp_face **out, cgp_error *err) {
    CGP_CHECK_NOT_NULL(err, out, "out");
    *out = NULL;
    CGP_CHECK_NOT_NULL(err, path, "path");
    unsigned char *buf = NULL;
    size_t size = 0;
    CGP_TRY(cgp_read_file(path, allocator, &buf, &size, err));
    cgp_status st = cgp_face_load_memory(buf, size, allocator, out, err);
    if (st != CGP_OK && err) { /* name the file in the message */
        char msg[CGP_ERROR_MSG_SIZE], old[CGP_ERROR_MSG_SIZE];
        memcpy(old, err->msg, sizeof old);
        if (snprintf(msg, sizeof msg, "%s: %s", path, old) >= 0) memcpy(err->msg, msg, sizeof msg);
    }
    cgp_free(allocator, buf);
    return st;
}

/* ---- create and save (authoring library: the factorisation needs CHOLMOD) ---- */
#if !CGP_RUNTIME

cgp_status cgp_face_create(size_t n_vertices, const double *V, size_t n_faces, const int64_t *F, size_t n_markers,
                           const int64_t *marker_vertices, const char *layout_json, const cgp_deformer_opts *opts,
                           cgp_face **out, cgp_error *err) {
    CGP_CHECK_NOT_NULL(err, out, "out");
    *out = NULL;
    cgp_deformer_opts o = cgp_deformer_opts_default();
    if (opts) {
        CGP_TRY(cgp_check_guard(opts->guard, "opts", err));
        o = *opts;
    }
    if (o.mode == CGP_DEFORMER_MODE_SOLVE)
        return cgp_fail(err, CGP_ERR_INVALID_ARG, "opts.mode: a face carries a basis (CGP_DEFORMER_MODE_BASIS or AUTO)");
    o.mode = CGP_DEFORMER_MODE_BASIS;
    const size_t len = layout_json ? strlen(layout_json) : 0;
    if (len >= FACE_MAX_LAYOUT)
        return cgp_fail(err, CGP_ERR_INVALID_ARG, "layout_json is %zu bytes, more than the %zu allowed", len,
                        FACE_MAX_LAYOUT - 1);
    cgp_allocator a = cgp_allocator_or_default(o.allocator);
    cgp_face *f = cgp_calloc_array(&a, 1, sizeof *f);
    if (!f) return cgp_fail(err, CGP_ERR_OUT_OF_MEMORY, "cgp_face_create: out of memory");
    f->alloc = a;
    f->stretch = o.stretch;
    f->bend = o.bend;
    f->mass = o.mass;
    f->n_faces = n_faces;
    cgp_status st = cgp_deformer_create(n_vertices, V, n_faces, F, n_markers, marker_vertices, &o, &f->deformer, err);
    if (st == CGP_OK) st = faces_crc(n_faces, F, &a, &f->faces_crc, err);
    if (st == CGP_OK) st = set_layout(f, layout_json ? layout_json : "", len, err);
    if (st != CGP_OK) {
        cgp_face_destroy(f);
        return st;
    }
    *out = f;
    cgp_ok(err);
    return CGP_OK;
}

/* The bytes must load back (every check of the loader) before anyone sees them. */
static cgp_status verify_face(const void *obj, const unsigned char *data, size_t size, cgp_error *err) {
    const cgp_face *f = obj;
    cgp_face *back = NULL;
    cgp_error sub;
    if (cgp_face_load_memory(data, size, &f->alloc, &back, &sub) != CGP_OK)
        return cgp_fail(err, CGP_ERR_INTERNAL, "face: the written file does not load back (%s)", sub.msg);
    cgp_face_destroy(back);
    return CGP_OK;
}

/* The face's META and BASIS sections through serial.c's one save path (to memory, or to path atomically). */
static cgp_status save_face(const cgp_face *f, const char *path, unsigned char **data, size_t *size,
                            cgp_error *err) {
    cgp_writer meta, basis;
    cgp_writer_init(&meta, &f->alloc);
    cgp_writer_init(&basis, &f->alloc);
    cgp_write_u64(&meta, (uint64_t)f->n_faces);
    cgp_write_u32(&meta, f->faces_crc);
    cgp_write_f64(&meta, f->stretch);
    cgp_write_f64(&meta, f->bend);
    cgp_write_u32(&meta, (uint32_t)f->mass);
    cgp_write_u64(&meta, (uint64_t)f->layout_len);
    cgp_write_bytes(&meta, f->layout, f->layout_len);
    cgp_status st = cgp_writer_status(&meta, err);
    if (st == CGP_OK) st = cgp_deformer_write_basis(f->deformer, &basis, err);
    if (st == CGP_OK) {
        cgp_section sec[2] = {{FACE_META, FACE_META_VERSION, meta.data, meta.size},
                              {FACE_BASIS, FACE_BASIS_VERSION, basis.data, basis.size}};
        st = cgp_container_save(&f->alloc, FACE_KIND, sec, 2, verify_face, f, path, data, size, err);
    }
    cgp_writer_free(&meta);
    cgp_writer_free(&basis);
    if (st == CGP_OK) cgp_ok(err);
    return st;
}

cgp_status cgp_face_save_memory(const cgp_face *face, unsigned char **data, size_t *size, cgp_error *err) {
    CGP_CHECK_NOT_NULL(err, face, "face");
    CGP_CHECK_NOT_NULL(err, data, "data");
    CGP_CHECK_NOT_NULL(err, size, "size");
    *data = NULL;
    *size = 0;
    return save_face(face, NULL, data, size, err);
}

void cgp_face_free_buffer(const cgp_face *face, unsigned char *data) {
    if (face) cgp_free(&face->alloc, data);
}

cgp_status cgp_face_save(const cgp_face *face, const char *path, cgp_error *err) {
    CGP_CHECK_NOT_NULL(err, face, "face");
    CGP_CHECK_NOT_NULL(err, path, "path");
    return save_face(face, path, NULL, NULL, err);
}

#endif /* !CGP_RUNTIME */
