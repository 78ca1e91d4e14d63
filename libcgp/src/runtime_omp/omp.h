/* The engine runtime (libcgp_runtime) is built without OpenMP and starts no threads: this header stands in
 * for <omp.h> on its include path only, so the shared sources' omp_* calls resolve to one thread (their
 * `#pragma omp` lines are ignored). The full library includes the real <omp.h>. */
#ifndef CGP_RUNTIME_OMP_H
#define CGP_RUNTIME_OMP_H
#ifdef _OPENMP
#error "libcgp_runtime is built without OpenMP (this header replaces <omp.h> there only)"
#endif
static inline int omp_get_thread_num(void) { return 0; }
static inline int omp_get_num_threads(void) { return 1; }
static inline int omp_get_num_procs(void) { return 1; }
#endif
