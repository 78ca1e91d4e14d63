/* Internal binary serialisation and the versioned, checksummed, atomically written file container. */
#define _POSIX_C_SOURCE 200809L
#include "serial.h"

#include <errno.h>
#include <fcntl.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <unistd.h>

/* ---------------------------------------------------------------- JSON member scan */

static int json_space(char c) { return c == ' ' || c == '\t' || c == '\n' || c == '\r'; }

static size_t json_skip_space(const char *t, size_t n, size_t i) {
    while (i < n && json_space(t[i])) i++;
    return i;
}

/* t[i] is '"': the index just past the closing quote, or 0 when unterminated (or a raw control byte). */
static size_t json_skip_string(const char *t, size_t n, size_t i) {
    for (i++; i < n; i++) {
        const unsigned char c = (unsigned char)t[i];
        if (c == '"') return i + 1;
        if (c < 0x20) return 0;
        if (c == '\\' && ++i >= n) return 0; /* the escaped byte is skipped whatever it is */
    }
    return 0;
}

/* One value from t[i]: the index just past it, or 0 when malformed. Nesting is tracked as a bit stack
 * (1: object, 0: array) of at most CGP_JSON_MAX_DEPTH levels, so every byte is visited once. */
static size_t json_skip_value(const char *t, size_t n, size_t i) {
    uint64_t kinds = 0;
    int depth = 0;
    while (i < n) {
        const char c = t[i];
        if (c == '"') {
            if (!(i = json_skip_string(t, n, i))) return 0;
        } else if (c == '{' || c == '[') {
            if (depth == CGP_JSON_MAX_DEPTH) return 0;
            kinds = (kinds << 1) | (c == '{');
            depth++;
            i++;
        } else if (c == '}' || c == ']') {
            if (depth == 0 || (int)(kinds & 1u) != (c == '}')) return 0;
            kinds >>= 1;
            depth--;
            i++;
        } else if (depth > 0 && (c == ',' || c == ':' || json_space(c))) {
            i++; /* structure inside a container: its well-formedness is not needed to find the value's end */
        } else {
            const size_t start = i; /* a number, true, false or null */
            while (i < n && !json_space(t[i]) && t[i] != ',' && t[i] != ']' && t[i] != '}' && t[i] != ':' &&
                   t[i] != '"' && t[i] != '{' && t[i] != '[')
                i++;
            if (i == start) return 0;
        }
        if (depth == 0) return i;
    }
    return 0;
}

int cgp_json_top_member(const char *text, size_t len, const char *key, const char **value, size_t *value_len) {
    if (!text || !key || !value || !value_len) return 0;
    const size_t klen = strlen(key);
    size_t i = json_skip_space(text, len, 0), found_at = 0, found_len = 0;
    int found = 0;
    if (i >= len || text[i] != '{') return 0;
    i = json_skip_space(text, len, i + 1);
    if (i < len && text[i] == '}') {
        i++;
    } else {
        for (;;) { /* each pass consumes at least the key's two quotes: bounded by len */
            if (i >= len || text[i] != '"') return 0;
            const size_t key_start = i + 1, key_end = json_skip_string(text, len, i);
            if (!key_end) return 0;
            /* an escaped key may spell `key` ("la\u0079out"): a JSON reader would take the last of the two, this
             * scan the plain one; not unescaped here, so no member (the callers then compare the texts whole) */
            if (memchr(text + key_start, '\\', key_end - 1 - key_start)) return 0;
            const int is_key = key_end - 1 - key_start == klen && memcmp(text + key_start, key, klen) == 0;
            i = json_skip_space(text, len, key_end);
            if (i >= len || text[i] != ':') return 0;
            const size_t v_start = json_skip_space(text, len, i + 1);
            const size_t v_end = v_start < len ? json_skip_value(text, len, v_start) : 0;
            if (!v_end) return 0;
            if (is_key) {
                if (found) return 0; /* a repeated key: which one counts is the reader's choice, refuse both */
                found = 1;
                found_at = v_start;
                found_len = v_end - v_start;
            }
            i = json_skip_space(text, len, v_end);
            if (i < len && text[i] == ',') {
                i = json_skip_space(text, len, i + 1);
                continue;
            }
            if (i < len && text[i] == '}') {
                i++;
                break;
            }
            return 0;
        }
    }
    if (json_skip_space(text, len, i) != len || !found) return 0;
    *value = text + found_at;
    *value_len = found_len;
    return 1;
}

/* ---------------------------------------------------------------- writer */

void cgp_writer_init(cgp_writer *w, const cgp_allocator *allocator) {
    memset(w, 0, sizeof *w);
    w->allocator = cgp_allocator_or_default(allocator);
}

void cgp_writer_free(cgp_writer *w) {
    cgp_free(&w->allocator, w->data);
    w->data = NULL;
    w->size = w->capacity = 0;
}

static int writer_reserve(cgp_writer *w, size_t extra) {
    if (w->failed) return 0;
    if (extra > SIZE_MAX - w->size) { w->failed = 1; return 0; }
    size_t need = w->size + extra;
    if (need <= w->capacity) return 1;
    size_t cap = w->capacity ? w->capacity : 256;
    while (cap < need) cap = cap > SIZE_MAX / 2 ? need : cap * 2;
    unsigned char *p = cgp_alloc(&w->allocator, cap);
    if (!p) { w->failed = 1; return 0; }
    if (w->size) memcpy(p, w->data, w->size);
    cgp_free(&w->allocator, w->data);
    w->data = p;
    w->capacity = cap;
    return 1;
}

void cgp_write_bytes(cgp_writer *w, const void *bytes, size_t n) {
    if (n == 0 || !writer_reserve(w, n)) return;
    memcpy(w->data + w->size, bytes, n);
    w->size += n;
}

void cgp_write_u16(cgp_writer *w, uint16_t v) {
    unsigned char b[2] = {(unsigned char)v, (unsigned char)(v >> 8)};
    cgp_write_bytes(w, b, 2);
}

void cgp_write_u32(cgp_writer *w, uint32_t v) {
    unsigned char b[4];
    for (int i = 0; i < 4; ++i) b[i] = (unsigned char)(v >> (8 * i));
    cgp_write_bytes(w, b, 4);
}

void cgp_write_u64(cgp_writer *w, uint64_t v) {
    unsigned char b[8];
    for (int i = 0; i < 8; ++i) b[i] = (unsigned char)(v >> (8 * i));
    cgp_write_bytes(w, b, 8);
}

void cgp_write_i64(cgp_writer *w, int64_t v) { cgp_write_u64(w, (uint64_t)v); }

void cgp_write_f64(cgp_writer *w, double v) {
    uint64_t u;
    memcpy(&u, &v, sizeof u);
    cgp_write_u64(w, u);
}

void cgp_write_f64s(cgp_writer *w, const double *v, size_t n) {
    for (size_t i = 0; i < n; ++i) cgp_write_f64(w, v[i]);
}

void cgp_write_i64s(cgp_writer *w, const int64_t *v, size_t n) {
    for (size_t i = 0; i < n; ++i) cgp_write_i64(w, v[i]);
}

void cgp_write_i32s(cgp_writer *w, const int32_t *v, size_t n) {
    for (size_t i = 0; i < n; ++i) cgp_write_u32(w, (uint32_t)v[i]);
}

void cgp_write_string(cgp_writer *w, const char *s) {
    size_t n = s ? strlen(s) : 0;
    if (n > UINT32_MAX) { w->failed = 1; return; }
    cgp_write_u32(w, (uint32_t)n);
    cgp_write_bytes(w, s, n);
}

cgp_status cgp_writer_status(const cgp_writer *w, cgp_error *err) {
    if (w->failed) return cgp_fail(err, CGP_ERR_OUT_OF_MEMORY, "out of memory while serialising");
    return CGP_OK;
}

/* ---------------------------------------------------------------- reader */

void cgp_reader_init(cgp_reader *r, const void *data, size_t size, const char *what) {
    r->data = data;
    r->size = data ? size : 0;
    r->pos = 0;
    r->failed = 0;
    r->what = what ? what : "data";
}

static const unsigned char *reader_take(cgp_reader *r, size_t n) {
    if (r->failed || n > r->size - r->pos) { r->failed = 1; return NULL; }
    const unsigned char *p = r->data + r->pos;
    r->pos += n;
    return p;
}

uint16_t cgp_read_u16(cgp_reader *r) {
    const unsigned char *b = reader_take(r, 2);
    if (!b) return 0;
    return (uint16_t)(b[0] | (b[1] << 8));
}

uint32_t cgp_read_u32(cgp_reader *r) {
    const unsigned char *b = reader_take(r, 4);
    if (!b) return 0;
    uint32_t v = 0;
    for (int i = 0; i < 4; ++i) v |= (uint32_t)b[i] << (8 * i);
    return v;
}

uint64_t cgp_read_u64(cgp_reader *r) {
    const unsigned char *b = reader_take(r, 8);
    if (!b) return 0;
    uint64_t v = 0;
    for (int i = 0; i < 8; ++i) v |= (uint64_t)b[i] << (8 * i);
    return v;
}

int64_t cgp_read_i64(cgp_reader *r) { return (int64_t)cgp_read_u64(r); }

double cgp_read_f64(cgp_reader *r) {
    uint64_t u = cgp_read_u64(r);
    double v;
    memcpy(&v, &u, sizeof v);
    return v;
}

void cgp_read_f64s(cgp_reader *r, double *out, size_t n) {
    for (size_t i = 0; i < n; ++i) out[i] = cgp_read_f64(r);
}

void cgp_read_i64s(cgp_reader *r, int64_t *out, size_t n) {
    for (size_t i = 0; i < n; ++i) out[i] = cgp_read_i64(r);
}

void cgp_read_i32s(cgp_reader *r, int32_t *out, size_t n) {
    for (size_t i = 0; i < n; ++i) out[i] = (int32_t)cgp_read_u32(r);
}

void cgp_read_bytes(cgp_reader *r, void *out, size_t n) {
    const unsigned char *b = reader_take(r, n);
    if (b) memcpy(out, b, n);
    else if (n) memset(out, 0, n);
}

size_t cgp_read_count(cgp_reader *r, uint64_t max, size_t elem_size) {
    uint64_t n = cgp_read_u64(r);
    if (r->failed) return 0;
    size_t left = r->size - r->pos;
    if (n > max || (elem_size && n > left / elem_size)) { r->failed = 1; return 0; }
    return (size_t)n;
}

void cgp_read_string(cgp_reader *r, char *out, size_t cap) {
    uint32_t n = cgp_read_u32(r);
    if (r->failed || cap == 0 || (size_t)n >= cap) { r->failed = 1; if (cap) out[0] = '\0'; return; }
    cgp_read_bytes(r, out, n);
    out[r->failed ? 0 : n] = '\0';
}

cgp_status cgp_reader_status(const cgp_reader *r, cgp_error *err) {
    if (r->failed)
        return cgp_fail(err, CGP_ERR_BAD_FORMAT, "%s is truncated or damaged (at byte %zu of %zu)", r->what,
                        r->pos, r->size);
    return CGP_OK;
}

cgp_status cgp_reader_finish(const cgp_reader *r, cgp_error *err) {
    CGP_TRY(cgp_reader_status(r, err));
    if (r->pos != r->size)
        return cgp_fail(err, CGP_ERR_BAD_FORMAT, "%s has %zu unexpected trailing bytes", r->what, r->size - r->pos);
    return CGP_OK;
}

/* ---------------------------------------------------------------- container */

uint32_t cgp_crc32(const void *data, size_t n) {
    /* Nibble-table CRC-32 (IEEE 802.3, reflected polynomial 0xEDB88320): small and constant, no state. */
    static const uint32_t table[16] = {
        0x00000000u, 0x1DB71064u, 0x3B6E20C8u, 0x26D930ACu, 0x76DC4190u, 0x6B6B51F4u, 0x4DB26158u, 0x5005713Cu,
        0xEDB88320u, 0xF00F9344u, 0xD6D6A3E8u, 0xCB61B38Cu, 0x9B64C2B0u, 0x86D3D2D4u, 0xA00AE278u, 0xBDBDF21Cu};
    const unsigned char *p = data;
    uint32_t crc = 0xFFFFFFFFu;
    for (size_t i = 0; i < n; ++i) {
        crc ^= p[i];
        crc = (crc >> 4) ^ table[crc & 15];
        crc = (crc >> 4) ^ table[crc & 15];
    }
    return crc ^ 0xFFFFFFFFu;
}

void cgp_fourcc_string(uint32_t tag, char out[5]) {
    for (int i = 0; i < 4; ++i) {
        char c = (char)((tag >> (8 * i)) & 0xFF);
        out[i] = (c >= 32 && c < 127) ? c : '?';
    }
    out[4] = '\0';
}

static const unsigned char container_magic[4] = {'C', 'G', 'P', 'F'};

void cgp_container_write(cgp_writer *w, uint32_t kind, const cgp_section *sections, size_t n) {
    size_t start = w->size;
    cgp_write_bytes(w, container_magic, 4);
    cgp_write_u32(w, CGP_CONTAINER_VERSION);
    cgp_write_u32(w, kind);
    cgp_write_u32(w, (uint32_t)n);
    for (size_t i = 0; i < n; ++i) {
        cgp_write_u32(w, sections[i].tag);
        cgp_write_u32(w, sections[i].version);
        cgp_write_u64(w, (uint64_t)sections[i].size);
        cgp_write_bytes(w, sections[i].data, sections[i].size);
    }
    if (!w->failed) cgp_write_u32(w, cgp_crc32(w->data + start, w->size - start));
}

cgp_status cgp_container_parse(const unsigned char *buf, size_t size, uint32_t kind, cgp_section *sections,
                               size_t max_sections, size_t *n_sections, cgp_error *err) {
    CGP_CHECK_NOT_NULL(err, n_sections, "n_sections");
    *n_sections = 0;
    char want[5], got[5];
    cgp_fourcc_string(kind, want);
    if (!buf || size < 20 || memcmp(buf, container_magic, 4) != 0)
        return cgp_fail(err, CGP_ERR_BAD_FORMAT, "not a libcgp file (bad magic or too short)");
    cgp_reader r;
    cgp_reader_init(&r, buf + 4, size - 8, "libcgp file header");
    uint32_t version = cgp_read_u32(&r);
    if (version > CGP_CONTAINER_VERSION)
        return cgp_fail(err, CGP_ERR_UNSUPPORTED_VERSION,
                        "file container version %u is newer than this libcgp (%s) reads (%u)", version,
                        cgp_version_string(), CGP_CONTAINER_VERSION);
    if (version == 0) return cgp_fail(err, CGP_ERR_BAD_FORMAT, "file container version 0 is invalid");
    uint32_t stored_crc = 0;
    for (int i = 0; i < 4; ++i) stored_crc |= (uint32_t)buf[size - 4 + i] << (8 * i);
    if (cgp_crc32(buf, size - 4) != stored_crc)
        return cgp_fail(err, CGP_ERR_BAD_FORMAT, "file checksum mismatch: the file is damaged or truncated");
    uint32_t file_kind = cgp_read_u32(&r);
    if (file_kind != kind) {
        cgp_fourcc_string(file_kind, got);
        return cgp_fail(err, CGP_ERR_BAD_FORMAT, "file holds a '%s', expected a '%s'", got, want);
    }
    uint32_t n = cgp_read_u32(&r);
    if (n > max_sections || n > CGP_MAX_SECTIONS)
        return cgp_fail(err, CGP_ERR_BAD_FORMAT, "file declares %u sections (at most %zu expected)", n,
                        max_sections < CGP_MAX_SECTIONS ? max_sections : (size_t)CGP_MAX_SECTIONS);
    for (uint32_t i = 0; i < n; ++i) {
        sections[i].tag = cgp_read_u32(&r);
        sections[i].version = cgp_read_u32(&r);
        uint64_t len = cgp_read_u64(&r);
        if (r.failed || len > r.size - r.pos)
            return cgp_fail(err, CGP_ERR_BAD_FORMAT, "section %u extends past the end of the file", i);
        sections[i].data = r.data + r.pos;
        sections[i].size = (size_t)len;
        r.pos += (size_t)len;
        for (uint32_t j = 0; j < i; ++j) /* which copy counts would be the reader's choice: refuse both */
            if (sections[j].tag == sections[i].tag) {
                cgp_fourcc_string(sections[i].tag, got);
                return cgp_fail(err, CGP_ERR_BAD_FORMAT, "section '%s' appears twice (sections %u and %u)", got, j, i);
            }
    }
    if (r.pos != r.size)
        return cgp_fail(err, CGP_ERR_BAD_FORMAT, "file has %zu unexpected bytes after its sections", r.size - r.pos);
    *n_sections = n;
    return CGP_OK;
}

const cgp_section *cgp_find_section(const cgp_section *sections, size_t n, uint32_t tag) {
    for (size_t i = 0; i < n; ++i)
        if (sections[i].tag == tag) return &sections[i];
    return NULL;
}

/* The mode a finished file gets: that of the file it replaces, else 0666 less the process umask (read from
 * /proc, since umask(2) can only be read by changing it, which would race with other threads). mkstemp
 * creates 0600 files. */
static mode_t published_mode(const char *path) {
    struct stat st;
    if (stat(path, &st) == 0) return st.st_mode & 07777;
    mode_t mask = 022;
    FILE *f = fopen("/proc/self/status", "r");
    if (f) {
        char line[128];
        while (fgets(line, sizeof line, f))
            if (strncmp(line, "Umask:", 6) == 0) {
                mask = (mode_t)strtoul(line + 6, NULL, 8) & 0777;
                break;
            }
        fclose(f);
    }
    return 0666 & ~mask;
}

/* bytes to path atomically: a temp file beside it (mkstemp), written in full, given the published mode,
 * fsync'd and renamed over path; on any failure the temp file is removed and path is untouched. */
static cgp_status write_file_atomic(const cgp_allocator *a, const char *path, const unsigned char *bytes,
                                    size_t size, cgp_error *err) {
    size_t plen = strlen(path);
    if (plen > SIZE_MAX - 16) return cgp_fail(err, CGP_ERR_INVALID_ARG, "path is too long");
    char *tmp = cgp_alloc(a, plen + 16);
    if (!tmp) return cgp_fail(err, CGP_ERR_OUT_OF_MEMORY, "out of memory");
    memcpy(tmp, path, plen);
    memcpy(tmp + plen, ".tmp.XXXXXX", 12);
    int fd = mkstemp(tmp);
    if (fd < 0) {
        cgp_status s = cgp_fail(err, CGP_ERR_IO, "cannot create a temporary file beside '%s': %s", path, strerror(errno));
        cgp_free(a, tmp);
        return s;
    }
    size_t done = 0;
    while (done < size) {
        ssize_t k = write(fd, bytes + done, size - done);
        if (k < 0 && errno == EINTR) continue;
        if (k <= 0) break;
        done += (size_t)k;
    }
    int ok = done == size && fchmod(fd, published_mode(path)) == 0 && fsync(fd) == 0;
    int saved_errno = errno;
    if (close(fd) != 0) ok = 0;
    if (ok && rename(tmp, path) != 0) { ok = 0; saved_errno = errno; }
    cgp_status s = CGP_OK;
    if (!ok) {
        unlink(tmp);
        s = cgp_fail(err, CGP_ERR_IO, "cannot write '%s': %s", path, strerror(saved_errno));
    }
    cgp_free(a, tmp);
    return s;
}

cgp_status cgp_container_save(const cgp_allocator *a, uint32_t kind, const cgp_section *sections, size_t n,
                              cgp_verify_fn verify, const void *obj, const char *path, unsigned char **data,
                              size_t *size, cgp_error *err) {
    if (n > CGP_MAX_SECTIONS) return cgp_fail(err, CGP_ERR_INVALID_ARG, "too many sections (%zu)", n);
    if (!path && (!data || !size)) return cgp_fail(err, CGP_ERR_INTERNAL, "cgp_container_save: nowhere to save");
    if (data) *data = NULL;
    if (size) *size = 0;
    cgp_writer w;
    cgp_writer_init(&w, a);
    cgp_container_write(&w, kind, sections, n);
    cgp_status s = cgp_writer_status(&w, err);
    if (s == CGP_OK && verify) s = verify(obj, w.data, w.size, err); /* before anyone sees the bytes */
    if (s == CGP_OK && path) s = write_file_atomic(a, path, w.data, w.size, err);
    if (s == CGP_OK && !path) {
        *data = w.data; /* handed out: the caller frees them with a */
        *size = w.size;
        return CGP_OK;
    }
    cgp_writer_free(&w);
    return s;
}

cgp_status cgp_read_file(const char *path, const cgp_allocator *allocator, unsigned char **buf, size_t *size,
                         cgp_error *err) {
    CGP_CHECK_NOT_NULL(err, path, "path");
    CGP_CHECK_NOT_NULL(err, buf, "buf");
    CGP_CHECK_NOT_NULL(err, size, "size");
    *buf = NULL;
    *size = 0;
    /* O_NONBLOCK: opening a FIFO must not wait for a writer (regular files ignore the flag); only a regular
     * file has a size to read, a folder or device is refused before anything is allocated */
    int fd = open(path, O_RDONLY | O_NONBLOCK | O_CLOEXEC);
    if (fd < 0) return cgp_fail(err, CGP_ERR_IO, "cannot open '%s': %s", path, strerror(errno));
    struct stat st;
    if (fstat(fd, &st) != 0 || !S_ISREG(st.st_mode)) {
        close(fd);
        return cgp_fail(err, CGP_ERR_IO, "cannot read '%s': not a regular file", path);
    }
    FILE *f = fdopen(fd, "rb");
    if (!f) {
        close(fd);
        return cgp_fail(err, CGP_ERR_IO, "cannot open '%s': %s", path, strerror(errno));
    }
    cgp_status s = CGP_OK;
    long len = -1;
    if (fseek(f, 0, SEEK_END) == 0) len = ftell(f);
    if (len < 0 || fseek(f, 0, SEEK_SET) != 0) {
        s = cgp_fail(err, CGP_ERR_IO, "cannot determine the size of '%s'", path);
    } else {
        unsigned char *p = cgp_alloc(allocator, (size_t)len);
        if (!p) s = cgp_fail(err, CGP_ERR_OUT_OF_MEMORY, "out of memory reading '%s' (%ld bytes)", path, len);
        else if (len > 0 && fread(p, 1, (size_t)len, f) != (size_t)len) {
            cgp_free(allocator, p);
            s = cgp_fail(err, CGP_ERR_IO, "cannot read '%s'", path);
        } else {
            *buf = p;
            *size = (size_t)len;
        }
    }
    fclose(f);
    return s;
}

const cgp_section *cgp_need_section(const cgp_section *sections, size_t n, uint32_t tag, uint32_t max_version,
                                    const char *what, cgp_status *st, cgp_error *err) {
    char name[5];
    cgp_fourcc_string(tag, name);
    const cgp_section *s = cgp_find_section(sections, n, tag);
    if (!s) {
        *st = cgp_fail(err, CGP_ERR_BAD_FORMAT, "%s: the '%s' section is missing", what, name);
        return NULL;
    }
    if (s->version > max_version) {
        *st = cgp_fail(err, CGP_ERR_UNSUPPORTED_VERSION,
                       "%s: section '%s' has version %u, newer than the %u this libcgp (%s) reads", what, name,
                       s->version, max_version, cgp_version_string());
        return NULL;
    }
    if (s->version == 0) {
        *st = cgp_fail(err, CGP_ERR_BAD_FORMAT, "%s: section '%s' has version 0", what, name);
        return NULL;
    }
    return s;
}
