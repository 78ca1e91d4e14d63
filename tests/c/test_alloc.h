/* A counting allocator for the C tests that check "no allocation per frame": n_allocs counts every
 * allocation made through `counting`. One test program per translation unit, so the statics are its own. */
#ifndef CGP_TEST_ALLOC_H
#define CGP_TEST_ALLOC_H

#include <stdlib.h>

#include "cgp/cgp.h"

static long n_allocs = 0;
static void *count_alloc(void *u, size_t n) {
    (void)u;
    ++n_allocs;
    return malloc(n);
}
static void count_free(void *u, void *p) {
    (void)u;
    free(p);
}
static const cgp_allocator counting = {count_alloc, count_free, NULL};

#endif
