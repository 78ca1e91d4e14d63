/* A caller's parallel-for for the tests (cgp_parallel_for's run): counts its calls and runs the items one by one
 * in reverse order, so a test sees both that the library used it and that results do not depend on the order. */
#ifndef CGP_TEST_EXECUTOR_H
#define CGP_TEST_EXECUTOR_H

#include "cgp/cgp.h"

typedef struct counted_pf { long calls; } counted_pf;

static inline void counted_pf_run(void *user, size_t count, size_t grain, cgp_range_fn body, void *body_ctx) {
    (void)grain;
    ++((counted_pf *)user)->calls;
    for (size_t i = count; i-- > 0;) body(body_ctx, i, i + 1);
}

#endif
