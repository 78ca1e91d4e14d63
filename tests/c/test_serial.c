/* The file container: round trip, and every way a file can be refused (truncated, damaged, newer, wrong kind). */
#define _POSIX_C_SOURCE 200809L
#include "cgp/cgp.h"
#include "../../libcgp/src/serial.h"
#include "test_macros.h"

#include <stdio.h>
#include <stdlib.h>
#include <sys/stat.h>
#include <unistd.h>

static mode_t current_umask(void) { /* single-threaded test: reading by setting is fine here */
    mode_t m = umask(022);
    umask(m);
    return m;
}

#define KIND CGP_FOURCC('T', 'E', 'S', 'T')

static void build_file(cgp_writer *w) {
    cgp_writer a, b;
    cgp_writer_init(&a, NULL);
    cgp_writer_init(&b, NULL);
    double v[3] = {1.5, -2.25, 1e-300};
    cgp_write_f64s(&a, v, 3);
    cgp_write_string(&a, "mouth");
    int64_t idx[2] = {-7, 1LL << 40};
    cgp_write_i64s(&b, idx, 2);
    cgp_section s[2] = {{CGP_FOURCC('A', 'A', 'A', 'A'), 1, a.data, a.size},
                        {CGP_FOURCC('B', 'B', 'B', 'B'), 3, b.data, b.size}};
    cgp_writer_init(w, NULL);
    cgp_container_write(w, KIND, s, 2);
    cgp_writer_free(&a);
    cgp_writer_free(&b);
}

TEST(crc32_matches_the_standard_check_value) {
    /* The CRC-32/IEEE check value of "123456789" is 0xCBF43926. */
    CHECK(cgp_crc32("123456789", 9) == 0xCBF43926u);
    CHECK(cgp_crc32("", 0) == 0u);
}

TEST(round_trip_in_memory) {
    cgp_writer w;
    build_file(&w);
    CHECK(!w.failed);
    cgp_section s[4];
    size_t n = 0;
    cgp_error e;
    CHECK_STATUS(cgp_container_parse(w.data, w.size, KIND, s, 4, &n, &e), CGP_OK, e);
    CHECK(n == 2);
    const cgp_section *a = cgp_find_section(s, n, CGP_FOURCC('A', 'A', 'A', 'A'));
    CHECK(a != NULL && a->version == 1);
    cgp_reader r;
    cgp_reader_init(&r, a->data, a->size, "section AAAA");
    double v[3];
    cgp_read_f64s(&r, v, 3);
    char name[16];
    cgp_read_string(&r, name, sizeof name);
    CHECK_STATUS(cgp_reader_finish(&r, &e), CGP_OK, e);
    CHECK(v[0] == 1.5 && v[1] == -2.25 && v[2] == 1e-300);
    CHECK(strcmp(name, "mouth") == 0);
    const cgp_section *b = cgp_find_section(s, n, CGP_FOURCC('B', 'B', 'B', 'B'));
    cgp_reader_init(&r, b->data, b->size, "section BBBB");
    CHECK(cgp_read_i64(&r) == -7);
    CHECK(cgp_read_i64(&r) == (1LL << 40));
    CHECK(cgp_read_u32(&r) == 0); /* past the end */
    CHECK_STATUS(cgp_reader_status(&r, &e), CGP_ERR_BAD_FORMAT, e);
    CHECK(cgp_find_section(s, n, CGP_FOURCC('Z', 'Z', 'Z', 'Z')) == NULL);
    cgp_writer_free(&w);
}

TEST(every_truncation_and_every_flipped_byte_is_refused) {
    cgp_writer w;
    build_file(&w);
    cgp_section s[4];
    size_t n;
    cgp_error e;
    for (size_t len = 0; len < w.size; ++len) {
        cgp_status st = cgp_container_parse(w.data, len, KIND, s, 4, &n, &e);
        CHECK(st == CGP_ERR_BAD_FORMAT || st == CGP_ERR_UNSUPPORTED_VERSION);
    }
    for (size_t i = 0; i < w.size; ++i) {
        w.data[i] ^= 0x10;
        cgp_status st = cgp_container_parse(w.data, w.size, KIND, s, 4, &n, &e);
        CHECK(st == CGP_ERR_BAD_FORMAT || st == CGP_ERR_UNSUPPORTED_VERSION);
        w.data[i] ^= 0x10;
    }
    CHECK_STATUS(cgp_container_parse(w.data, w.size, CGP_FOURCC('S', 'T', 'Y', 'L'), s, 4, &n, &e),
                 CGP_ERR_BAD_FORMAT, e);
    CHECK(strstr(e.msg, "expected a 'STYL'") != NULL);
    CHECK_STATUS(cgp_container_parse(w.data, w.size, KIND, s, 1, &n, &e), CGP_ERR_BAD_FORMAT, e);
    cgp_writer_free(&w);
}

TEST(newer_version_is_refused_with_its_own_status) {
    cgp_writer w;
    build_file(&w);
    w.data[4] = 2; /* container version 2; fix the checksum so only the version is wrong */
    uint32_t crc = cgp_crc32(w.data, w.size - 4);
    for (int i = 0; i < 4; ++i) w.data[w.size - 4 + i] = (unsigned char)(crc >> (8 * i));
    cgp_section s[4];
    size_t n;
    cgp_error e;
    CHECK_STATUS(cgp_container_parse(w.data, w.size, KIND, s, 4, &n, &e), CGP_ERR_UNSUPPORTED_VERSION, e);
    CHECK(strstr(e.msg, "newer") != NULL);
    cgp_writer_free(&w);
}

TEST(counts_from_files_are_bounded_by_the_bytes_left) {
    cgp_writer w;
    cgp_writer_init(&w, NULL);
    cgp_write_u64(&w, 1000000000ull);
    cgp_write_f64(&w, 1.0);
    cgp_reader r;
    cgp_reader_init(&r, w.data, w.size, "counts");
    CHECK(cgp_read_count(&r, UINT64_MAX, sizeof(double)) == 0);
    CHECK(r.failed);
    cgp_writer_free(&w);
}

static cgp_status refuse_all(const void *obj, const unsigned char *data, size_t size, cgp_error *err) {
    (void)obj, (void)data, (void)size;
    return cgp_fail(err, CGP_ERR_INTERNAL, "refused by the test's verifier");
}

TEST(atomic_file_write_and_read) {
    char dir[] = "/tmp/cgp_serial_XXXXXX";
    CHECK(mkdtemp(dir) != NULL);
    char path[256];
    snprintf(path, sizeof path, "%s/model.bin", dir);
    unsigned char payload[5] = {1, 2, 3, 4, 5};
    cgp_section s = {CGP_FOURCC('D', 'A', 'T', 'A'), 1, payload, 5};
    cgp_error e;
    CHECK_STATUS(cgp_container_save(NULL, KIND, &s, 1, NULL, NULL, path, NULL, NULL, &e), CGP_OK, e);
    struct stat st;
    CHECK(stat(path, &st) == 0 && (st.st_mode & 0777) == (0666 & ~current_umask()));
    chmod(path, 0640); /* a rewrite keeps the mode of the file it replaces */
    CHECK_STATUS(cgp_container_save(NULL, KIND, &s, 1, NULL, NULL, path, NULL, NULL, &e), CGP_OK, e);
    CHECK(stat(path, &st) == 0 && (st.st_mode & 0777) == 0640);
    unsigned char *buf = NULL;
    size_t size = 0;
    CHECK_STATUS(cgp_read_file(path, NULL, &buf, &size, &e), CGP_OK, e);
    cgp_section out[2];
    size_t n;
    CHECK_STATUS(cgp_container_parse(buf, size, KIND, out, 2, &n, &e), CGP_OK, e);
    CHECK(n == 1 && out[0].size == 5 && memcmp(out[0].data, payload, 5) == 0);
    /* to memory: the same bytes as the file */
    unsigned char *mem = NULL;
    size_t mem_size = 0;
    CHECK_STATUS(cgp_container_save(NULL, KIND, &s, 1, NULL, NULL, NULL, &mem, &mem_size, &e), CGP_OK, e);
    CHECK(mem && mem_size == size && memcmp(mem, buf, size) == 0);
    cgp_free(NULL, mem);
    /* bytes the verifier refuses are neither handed out nor written: the existing file stays as it was */
    unsigned char other[3] = {9, 9, 9};
    cgp_section s2 = {CGP_FOURCC('D', 'A', 'T', 'A'), 1, other, 3};
    mem = (unsigned char *)1;
    CHECK_STATUS(cgp_container_save(NULL, KIND, &s2, 1, refuse_all, NULL, NULL, &mem, &mem_size, &e),
                 CGP_ERR_INTERNAL, e);
    CHECK(mem == NULL && mem_size == 0 && strstr(e.msg, "refused") != NULL);
    CHECK_STATUS(cgp_container_save(NULL, KIND, &s2, 1, refuse_all, NULL, path, NULL, NULL, &e), CGP_ERR_INTERNAL, e);
    unsigned char *again = NULL;
    size_t again_size = 0;
    CHECK_STATUS(cgp_read_file(path, NULL, &again, &again_size, &e), CGP_OK, e);
    CHECK(again_size == size && memcmp(again, buf, size) == 0);
    cgp_free(NULL, again);
    cgp_free(NULL, buf);
    /* a failing write (directory does not exist) reports CGP_ERR_IO and leaves nothing behind */
    char bad[300];
    snprintf(bad, sizeof bad, "%s/missing/model.bin", dir);
    CHECK_STATUS(cgp_container_save(NULL, KIND, &s, 1, NULL, NULL, bad, NULL, NULL, &e), CGP_ERR_IO, e);
    CHECK_STATUS(cgp_read_file(bad, NULL, &buf, &size, &e), CGP_ERR_IO, e);
    unlink(path);
    rmdir(dir);
}

/* The top-level member scan of face.c's layout match: the exact value bytes, or 0 for anything else. */
static int member_is(const char *text, const char *want) {
    const char *v = NULL;
    size_t n = 0;
    if (!cgp_json_top_member(text, strlen(text), "layout", &v, &n)) return want == NULL;
    return want && n == strlen(want) && memcmp(v, want, n) == 0 && v >= text && v + n <= text + strlen(text);
}

TEST(json_top_member_scan) {
    CHECK(member_is("{\"layout\": {\"a\": [1, 2]}, \"x\": 3}", "{\"a\": [1, 2]}"));
    CHECK(member_is(" {\"x\": {\"layout\": 5}, \"layout\" :\t-1.5e3 } \n", "-1.5e3"));
    CHECK(member_is("{\"s\": \"\\\\\", \"layout\": \"a\\\"}b\"}", "\"a\\\"}b\""));
    CHECK(member_is("{\"la\\u0079out\": 1}", NULL)); /* escaped keys are not unescaped: whole-text compare */
    /* attack pass 6: beside the plain key, an escaped twin (which a JSON reader takes, being the last) made the
     * scan answer the plain one's value */
    CHECK(member_is("{\"layout\": 1, \"la\\u0079out\": 2}", NULL));
    CHECK(member_is("{\"la\\u0079out\": 2, \"layout\": 1}", NULL));
    CHECK(member_is("{}", NULL));
    CHECK(member_is("{\"layout\": null}", "null"));
    const char *bad[] = {"", " ", "{", "}", "{\"layout\"", "{\"layout\":", "{\"layout\": [}", "{\"layout\": {]}",
                         "{\"layout\": 1 2}", "{\"layout\": 1}}", "{\"layout\": 1} {}", "{\"layout\": \"\n\"}",
                         "{\"layout\": 1, \"layout\": 1}", "{layout: 1}", "{\"layout\": 1,}", "{,}",
                         "{\"layout\": \"\\", "[{\"layout\": 1}]", "{\"a\": ]}"};
    for (size_t i = 0; i < sizeof bad / sizeof *bad; ++i) CHECK(member_is(bad[i], NULL));
    /* a text cut anywhere never yields a member reaching past the cut */
    const char *full = "{\"region_names\": [\"{\", \"}\"], \"layout\": {\"m\": [\"a\\\"\", {\"b\": [[]]}]}}";
    for (size_t cut = 0; cut < strlen(full); ++cut) {
        const char *v = NULL;
        size_t n = 0;
        CHECK(!cgp_json_top_member(full, cut, "layout", &v, &n));
    }
    CHECK(!cgp_json_top_member(NULL, 3, "layout", &(const char *){NULL}, &(size_t){0}));
}

int main(void) {
    RUN(crc32_matches_the_standard_check_value);
    RUN(round_trip_in_memory);
    RUN(every_truncation_and_every_flipped_byte_is_refused);
    RUN(newer_version_is_refused_with_its_own_status);
    RUN(counts_from_files_are_bounded_by_the_bytes_left);
    RUN(atomic_file_write_and_read);
    RUN(json_top_member_scan);
    return test_summary();
}
