/* Thread-count policy for the batch functions (OpenMP underneath; no global state is changed). */
#include "internal.h"

#include <omp.h>

int cgp_thread_count(int requested, size_t tasks) {
#if CGP_RUNTIME
    /* the runtime starts no threads: any count acts as 1, so no workspace is made per requested thread */
    (void)requested;
    (void)tasks;
    return 1;
#else
    int n = requested > 0 ? requested : omp_get_num_procs();
    if (n < 1) n = 1;
    if (tasks < (size_t)n) n = tasks > 0 ? (int)tasks : 1;
    return n;
#endif
}
