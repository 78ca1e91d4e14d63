/* FastICA of the region model's fit (ica.c; authoring library only). */
#ifndef CGP_ICA_H
#define CGP_ICA_H

#include "internal.h"

/* Doubles of scratch cgp_fastica needs for k components. */
#define CGP_FASTICA_SCRATCH(k) (6 * (k) * (k) + 3 * (k))

/* Symmetric FastICA with logcosh (g = tanh) on whitened data Z (F frames of k contiguous values): W (k x k,
 * row-major) receives the unmixing matrix (rows orthonormal), from a start drawn from `seed`. The plain
 * fixed-point iteration first, then (if it did not converge) the stabilised variant from the same start; if
 * neither converges within max_iter, the run whose last step was smaller. *iters: iterations of the run kept;
 * *converged: 1 when it reached tol. Allocation-free and reentrant. */
void cgp_fastica(const double *Z, size_t F, size_t k, uint64_t seed, int max_iter, double tol, double *W,
                 double *scratch, int *iters, int *converged);

#endif
