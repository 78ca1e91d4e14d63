/* A counting allocator for the C tests that check "no allocation per frame": `counting` is a
 * cgp_allocation_limit with no limit, and n_allocs its count of allocations made. One test program per
 * translation unit, so the statics are its own. */
#ifndef CGP_TEST_ALLOC_H
#define CGP_TEST_ALLOC_H

#include <stdio.h>
#include <stdlib.h>

#include "cgp/cgp.h"

static cgp_allocation_limit counting_limit;
static cgp_allocator counting;
#define n_allocs ((long)counting_limit.allocations)

__attribute__((constructor)) static void counting_init(void) {
    cgp_error e;
    if (cgp_allocator_limit(&counting_limit, NULL, CGP_NO_LIMIT, CGP_NO_LIMIT, &counting, &e) != CGP_OK) {
        fprintf(stderr, "test_alloc.h: %s\n", e.msg);
        exit(1);
    }
}

#endif
