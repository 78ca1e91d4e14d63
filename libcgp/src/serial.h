/* Internal binary serialisation: little-endian writer/reader and the versioned, checksummed file container
 * that every libcgp file (region models, style models) uses.
 *
 * File layout (all integers little-endian):
 *   "CGPF" | u32 container version | u32 kind (fourcc) | u32 section count
 *   per section: u32 tag (fourcc) | u32 section version | u64 byte length | bytes
 *   u32 CRC-32 (IEEE) of everything before it
 * A file of a newer container version is refused with CGP_ERR_UNSUPPORTED_VERSION; a bad magic, kind,
 * length or checksum with CGP_ERR_BAD_FORMAT. Files are written to a temporary file beside the target and
 * renamed over it, so a failed write never damages an existing file. */
#ifndef CGP_SERIAL_H
#define CGP_SERIAL_H

#include "internal.h"

#include <stdint.h>

#define CGP_FOURCC(a, b, c, d) \
    ((uint32_t)(uint8_t)(a) | ((uint32_t)(uint8_t)(b) << 8) | ((uint32_t)(uint8_t)(c) << 16) | ((uint32_t)(uint8_t)(d) << 24))
#define CGP_CONTAINER_VERSION 1u
#define CGP_MAX_SECTIONS 64

/* ---- writer: a growing byte buffer; the first failure sticks and is reported by cgp_writer_status ---- */
typedef struct cgp_writer {
    unsigned char *data;
    size_t size, capacity;
    cgp_allocator allocator;
    int failed;
} cgp_writer;

void cgp_writer_init(cgp_writer *w, const cgp_allocator *allocator);
void cgp_writer_free(cgp_writer *w);
void cgp_write_bytes(cgp_writer *w, const void *bytes, size_t n);
void cgp_write_u16(cgp_writer *w, uint16_t v);
void cgp_write_u32(cgp_writer *w, uint32_t v);
void cgp_write_u64(cgp_writer *w, uint64_t v);
void cgp_write_i64(cgp_writer *w, int64_t v);
void cgp_write_f64(cgp_writer *w, double v);
void cgp_write_f64s(cgp_writer *w, const double *v, size_t n);
void cgp_write_i64s(cgp_writer *w, const int64_t *v, size_t n);
void cgp_write_i32s(cgp_writer *w, const int32_t *v, size_t n);
/* u32 length, then the bytes (no terminator). */
void cgp_write_string(cgp_writer *w, const char *s);
cgp_status cgp_writer_status(const cgp_writer *w, cgp_error *err);

/* ---- reader: bounds-checked; the first failure sticks, later reads return zeros ---- */
typedef struct cgp_reader {
    const unsigned char *data;
    size_t size, pos;
    int failed;
    const char *what; /* named in error messages, e.g. "region model section REGM" */
} cgp_reader;

void cgp_reader_init(cgp_reader *r, const void *data, size_t size, const char *what);
uint16_t cgp_read_u16(cgp_reader *r);
uint32_t cgp_read_u32(cgp_reader *r);
uint64_t cgp_read_u64(cgp_reader *r);
int64_t cgp_read_i64(cgp_reader *r);
double cgp_read_f64(cgp_reader *r);
void cgp_read_f64s(cgp_reader *r, double *out, size_t n);
void cgp_read_i64s(cgp_reader *r, int64_t *out, size_t n);
void cgp_read_i32s(cgp_reader *r, int32_t *out, size_t n);
void cgp_read_bytes(cgp_reader *r, void *out, size_t n);
/* A count that must be <= max and whose elements (elem_size bytes each) fit in what is left: guards every
 * allocation sized from file contents. Returns 0 and marks the reader failed otherwise. */
size_t cgp_read_count(cgp_reader *r, uint64_t max, size_t elem_size);
/* Reads a string into out (capacity cap, NUL-terminated); fails when it does not fit. */
void cgp_read_string(cgp_reader *r, char *out, size_t cap);
/* CGP_ERR_BAD_FORMAT naming r->what when a read ran past the end or a count was implausible. */
cgp_status cgp_reader_status(const cgp_reader *r, cgp_error *err);
/* CGP_ERR_BAD_FORMAT unless every byte was consumed (trailing garbage means a damaged section). */
cgp_status cgp_reader_finish(const cgp_reader *r, cgp_error *err);

/* ---- JSON member scan (no allocation, one bounded pass) ---- */
/* The bytes of the value of the top-level member `key` of the JSON object in text[0, len): 1 with *value and
 * *value_len set when text is one well-formed object (nesting at most CGP_JSON_MAX_DEPTH, strings with their
 * escapes, nothing after it) holding `key` exactly once (compared as raw bytes, unescaped keys only); 0
 * otherwise (not an object, malformed, too deep, key absent or repeated): the caller then compares the whole
 * texts. Never reads past len. */
#define CGP_JSON_MAX_DEPTH 64
int cgp_json_top_member(const char *text, size_t len, const char *key, const char **value, size_t *value_len);

/* ---- container ---- */
typedef struct cgp_section {
    uint32_t tag;
    uint32_t version;
    const unsigned char *data;
    size_t size;
} cgp_section;

uint32_t cgp_crc32(const void *data, size_t n);
/* "ABCD" rendering of a fourcc for messages (out must hold 5 bytes). */
void cgp_fourcc_string(uint32_t tag, char out[5]);

/* Checks bytes about to be published: they load back through every check of the kind's loader (obj: the
 * object being saved, e.g. for its allocator). CGP_ERR_INTERNAL with the loader's message otherwise. */
typedef cgp_status (*cgp_verify_fn)(const void *obj, const unsigned char *data, size_t size, cgp_error *err);
/* The one save path of libcgp's files (styles, faces, region models): the sections as a container of `kind`
 * (allocator a), verified by verify (obj passed on) before anyone sees them, then either handed out (path
 * NULL: *data, *size, allocated with a) or written to path atomically (a temp file beside it, fsync, rename:
 * on any failure the existing file is untouched). */
cgp_status cgp_container_save(const cgp_allocator *a, uint32_t kind, const cgp_section *sections, size_t n,
                              cgp_verify_fn verify, const void *obj, const char *path, unsigned char **data,
                              size_t *size, cgp_error *err);
/* Serialises the container to a buffer (w must be initialised). */
void cgp_container_write(cgp_writer *w, uint32_t kind, const cgp_section *sections, size_t n);
/* Parses a container held in memory; sections point into buf. Checks magic, version, kind, lengths, CRC. */
cgp_status cgp_container_parse(const unsigned char *buf, size_t size, uint32_t kind, cgp_section *sections,
                               size_t max_sections, size_t *n_sections, cgp_error *err);
/* Reads a whole file into a buffer allocated with `allocator` (caller frees with cgp_free). */
cgp_status cgp_read_file(const char *path, const cgp_allocator *allocator, unsigned char **buf, size_t *size,
                         cgp_error *err);
/* The first section with this tag, or NULL. */
const cgp_section *cgp_find_section(const cgp_section *sections, size_t n, uint32_t tag);
/* The section `tag` of a file of kind `what` ("style file", "face file"), at most max_version: NULL with *st set
 * (BAD_FORMAT when missing or version 0, UNSUPPORTED_VERSION when newer) otherwise. */
const cgp_section *cgp_need_section(const cgp_section *sections, size_t n, uint32_t tag, uint32_t max_version,
                                    const char *what, cgp_status *st, cgp_error *err);

#endif
