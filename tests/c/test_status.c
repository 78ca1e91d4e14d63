/* The conventions every module builds on: status strings, error filling, version, validation helpers. */
#include "cgp/cgp.h"
#include "../../libcgp/src/internal.h"
#include "test_macros.h"

#include <stdlib.h>

TEST(status_strings_are_distinct_and_never_null) {
    cgp_status all[] = {CGP_OK, CGP_ERR_INVALID_ARG, CGP_ERR_NONFINITE, CGP_ERR_OUT_OF_MEMORY,
                        CGP_ERR_NOT_POSDEF, CGP_ERR_NO_CONVERGENCE, CGP_ERR_CANCELLED,
                        CGP_ERR_UNINITIALIZED_OPTS, CGP_ERR_BAD_STATE, CGP_ERR_IO, CGP_ERR_BAD_FORMAT,
                        CGP_ERR_UNSUPPORTED_VERSION, CGP_ERR_INTERNAL};
    size_t n = sizeof all / sizeof all[0];
    for (size_t i = 0; i < n; ++i) {
        CHECK(cgp_status_string(all[i]) != NULL);
        for (size_t j = 0; j < i; ++j) CHECK(strcmp(cgp_status_string(all[i]), cgp_status_string(all[j])) != 0);
    }
    CHECK(strcmp(cgp_status_string((cgp_status)12345), "unknown status") == 0);
}

TEST(version_matches_header) {
    CHECK(cgp_version() == (uint32_t)CGP_VERSION);
    char buf[32];
    snprintf(buf, sizeof buf, "%d.%d.%d", CGP_VERSION_MAJOR, CGP_VERSION_MINOR, CGP_VERSION_PATCH);
    CHECK(strcmp(cgp_version_string(), buf) == 0);
}

TEST(fail_fills_error_and_truncates_safely) {
    cgp_error e;
    CHECK(cgp_fail(&e, CGP_ERR_INVALID_ARG, "x has %d columns", 3) == CGP_ERR_INVALID_ARG);
    CHECK(e.status == CGP_ERR_INVALID_ARG);
    CHECK(strcmp(e.msg, "x has 3 columns") == 0);
    char longmsg[1000];
    memset(longmsg, 'a', sizeof longmsg - 1);
    longmsg[sizeof longmsg - 1] = '\0';
    cgp_fail(&e, CGP_ERR_IO, "%s", longmsg);
    CHECK(strlen(e.msg) == CGP_ERROR_MSG_SIZE - 1);
    CHECK(cgp_fail(NULL, CGP_ERR_IO, "no error struct") == CGP_ERR_IO);
}

TEST(validation_helpers) {
    cgp_error e;
    double x[3] = {1.0, NAN, 2.0};
    CHECK_STATUS(cgp_check_finite(x, 3, "x", &e), CGP_ERR_NONFINITE, e);
    CHECK(strstr(e.msg, "x[1]") != NULL);
    x[1] = INFINITY;
    CHECK_STATUS(cgp_check_finite(x, 3, "x", &e), CGP_ERR_NONFINITE, e);
    x[1] = 0.0;
    CHECK_STATUS(cgp_check_finite(x, 3, "x", &e), CGP_OK, e);
    int64_t idx[3] = {0, 4, 5};
    CHECK_STATUS(cgp_check_indices(idx, 3, 5, "handles", &e), CGP_ERR_INVALID_ARG, e);
    CHECK(strstr(e.msg, "handles[2]") != NULL);
    CHECK_STATUS(cgp_check_indices(idx, 2, 5, "handles", &e), CGP_OK, e);
    CHECK_STATUS(cgp_check_guard(0, "opts", &e), CGP_ERR_UNINITIALIZED_OPTS, e);
    CHECK_STATUS(cgp_check_guard(CGP_OPTS_GUARD, "opts", &e), CGP_OK, e);
    size_t prod;
    CHECK_STATUS(cgp_check_mul(SIZE_MAX / 2, 3, &prod, "buffer", &e), CGP_ERR_INVALID_ARG, e);
    CHECK(cgp_alloc_array(NULL, SIZE_MAX / 2, 3) == NULL);
}

static size_t counting_allocs = 0;
static void *counting_alloc(void *user, size_t size) { ++*(size_t *)user; return malloc(size); }
static void counting_free(void *user, void *p) { --*(size_t *)user; free(p); }

TEST(custom_allocator_is_used) {
    cgp_allocator a = {counting_alloc, counting_free, &counting_allocs};
    void *p = cgp_alloc_array(&a, 10, sizeof(double));
    CHECK(p != NULL);
    CHECK(counting_allocs == 1);
    cgp_free(&a, p);
    CHECK(counting_allocs == 0);
}

int main(void) {
    RUN(status_strings_are_distinct_and_never_null);
    RUN(version_matches_header);
    RUN(fail_fills_error_and_truncates_safely);
    RUN(validation_helpers);
    RUN(custom_allocator_is_used);
    return test_summary();
}
