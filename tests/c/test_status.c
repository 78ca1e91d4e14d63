/* The conventions every module builds on: status strings, error filling, version, validation helpers. */
#include "cgp/cgp.h"
#include "../../libcgp/src/internal.h"
#include "test_macros.h"

#include <stdint.h>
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
    /* attack pass 9: a count whose values fit size_t but whose bytes do not (2^59 frames x 24 values: an array
     * no address space holds) is refused too; it passed, and the finite scan read on past the caller's array */
    CHECK_STATUS(cgp_check_mul((size_t)1 << 59, 24, &prod, "markers", &e), CGP_ERR_INVALID_ARG, e);
    CHECK_STATUS(cgp_check_mul(SIZE_MAX / 8, 1, &prod, "markers", &e), CGP_OK, e);
    CHECK_STATUS(cgp_check_mul(SIZE_MAX / 8 + 1, 1, &prod, "markers", &e), CGP_ERR_INVALID_ARG, e);
    CHECK(cgp_alloc_array(NULL, SIZE_MAX / 2, 3) == NULL);
}

/* The allocation limit: counts, refuses past max_allocations and max_bytes, gives bytes back on free, keeps
 * alignment, serves through its parent, and checks its input. */
static size_t parent_calls = 0;
static void *parent_alloc(void *user, size_t size) { ++*(size_t *)user; return malloc(size); }
static void parent_free(void *user, void *p) { (void)user; free(p); }

TEST(allocation_limit) {
    cgp_error e;
    cgp_allocation_limit lim;
    cgp_allocator a;
    const cgp_allocator parent = {parent_alloc, parent_free, &parent_calls};
    CHECK_STATUS(cgp_allocator_limit(&lim, &parent, 3, CGP_NO_LIMIT, &a, &e), CGP_OK, e);
    void *p[4];
    for (int i = 0; i < 3; ++i) {
        p[i] = cgp_alloc_array(&a, 10 + i, sizeof(double));
        CHECK(p[i] != NULL && ((uintptr_t)p[i] % _Alignof(max_align_t)) == 0);
    }
    CHECK(parent_calls == 3 && lim.allocations == 3 && lim.live_allocations == 3);
    CHECK(lim.live_bytes == (10 + 11 + 12) * sizeof(double) && lim.peak_bytes == lim.live_bytes);
    p[3] = cgp_alloc(&a, 8); /* the fourth is refused, and so is every later one, even after a free */
    CHECK(p[3] == NULL && lim.refused == 1 && parent_calls == 3);
    cgp_free(&a, p[0]);
    CHECK(cgp_alloc(&a, 8) == NULL && lim.refused == 2);
    CHECK(lim.live_allocations == 2 && lim.live_bytes == (11 + 12) * sizeof(double));
    cgp_free(&a, p[1]);
    cgp_free(&a, p[2]);
    CHECK(lim.live_allocations == 0 && lim.live_bytes == 0 && lim.peak_bytes == 33 * sizeof(double));
    /* max_allocations = 0: the first allocation already fails */
    CHECK_STATUS(cgp_allocator_limit(&lim, NULL, 0, CGP_NO_LIMIT, &a, &e), CGP_OK, e);
    CHECK(cgp_alloc(&a, 1) == NULL && lim.refused == 1 && lim.allocations == 0);
    /* a byte budget: live bytes, so a free makes room again */
    CHECK_STATUS(cgp_allocator_limit(&lim, NULL, CGP_NO_LIMIT, 100, &a, &e), CGP_OK, e);
    void *x = cgp_alloc(&a, 60), *y = cgp_alloc(&a, 60);
    CHECK(x != NULL && y == NULL && lim.refused == 1 && lim.allocations == 1);
    cgp_free(&a, x);
    y = cgp_alloc(&a, 100);
    CHECK(y != NULL && lim.live_bytes == 100 && lim.peak_bytes == 100);
    CHECK(cgp_alloc(&a, 1) == NULL && cgp_alloc(&a, SIZE_MAX) == NULL);
    cgp_free(&a, y);
    CHECK(lim.live_bytes == 0 && lim.live_allocations == 0);
    /* a limit over a limit: the inner one's refusals are its own */
    cgp_allocation_limit outer;
    cgp_allocator b;
    CHECK_STATUS(cgp_allocator_limit(&lim, NULL, CGP_NO_LIMIT, CGP_NO_LIMIT, &a, &e), CGP_OK, e);
    CHECK_STATUS(cgp_allocator_limit(&outer, &a, 1, CGP_NO_LIMIT, &b, &e), CGP_OK, e);
    x = cgp_alloc(&b, 16);
    CHECK(x != NULL && cgp_alloc(&b, 16) == NULL && outer.refused == 1 && lim.refused == 0);
    CHECK(lim.live_allocations == 1);
    cgp_free(&b, x);
    CHECK(lim.live_allocations == 0 && outer.live_allocations == 0);
    /* checked input */
    CHECK_STATUS(cgp_allocator_limit(NULL, NULL, 1, 1, &a, &e), CGP_ERR_INVALID_ARG, e);
    CHECK(strstr(e.msg, "limit") != NULL);
    CHECK_STATUS(cgp_allocator_limit(&lim, NULL, 1, 1, NULL, &e), CGP_ERR_INVALID_ARG, e);
    const cgp_allocator half = {parent_alloc, NULL, NULL};
    CHECK_STATUS(cgp_allocator_limit(&lim, &half, 1, 1, &a, &e), CGP_ERR_INVALID_ARG, e);
    CHECK(strstr(e.msg, "parent") != NULL);
    /* attack pass 6: a parent drawing on the same limit (directly, or through a limit over it) recursed without
     * end on the first allocation (a stack overflow); refused, and the limit is left as it was */
    CHECK_STATUS(cgp_allocator_limit(&lim, NULL, 5, CGP_NO_LIMIT, &a, &e), CGP_OK, e);
    CHECK_STATUS(cgp_allocator_limit(&lim, &a, 5, CGP_NO_LIMIT, &b, &e), CGP_ERR_INVALID_ARG, e);
    CHECK(strstr(e.msg, "this limit itself") != NULL && lim.max_allocations == 5);
    CHECK_STATUS(cgp_allocator_limit(&lim, &a, 5, CGP_NO_LIMIT, &a, &e), CGP_ERR_INVALID_ARG, e); /* out = parent */
    CHECK_STATUS(cgp_allocator_limit(&outer, &a, 5, CGP_NO_LIMIT, &b, &e), CGP_OK, e);
    CHECK_STATUS(cgp_allocator_limit(&lim, &b, 5, CGP_NO_LIMIT, &a, &e), CGP_ERR_INVALID_ARG, e); /* a cycle */
    x = cgp_alloc(&b, 8); /* both still work as made */
    CHECK(x != NULL && outer.live_allocations == 1 && lim.live_allocations == 1);
    cgp_free(&b, x);
    static cgp_allocation_limit chain[70];
    static cgp_allocator links[70];
    CHECK_STATUS(cgp_allocator_limit(&chain[0], NULL, CGP_NO_LIMIT, CGP_NO_LIMIT, &links[0], &e), CGP_OK, e);
    int made = 1;
    while (made < 70 && cgp_allocator_limit(&chain[made], &links[made - 1], CGP_NO_LIMIT, CGP_NO_LIMIT, &links[made],
                                            NULL) == CGP_OK)
        ++made;
    CHECK(made == 65); /* 64 limits over chain[0], then refused */
    x = cgp_alloc(&links[64], 8);
    CHECK(x != NULL && chain[0].live_allocations == 1);
    cgp_free(&links[64], x);
}

int main(void) {
    RUN(status_strings_are_distinct_and_never_null);
    RUN(version_matches_header);
    RUN(fail_fills_error_and_truncates_safely);
    RUN(validation_helpers);
    RUN(allocation_limit);
    return test_summary();
}
