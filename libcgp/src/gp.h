/* Internal serialisation of a Gaussian process, for files that embed one (e.g. style models). */
#ifndef CGP_GP_INTERNAL_H
#define CGP_GP_INTERNAL_H

#include "lbfgs.h"
#include "serial.h"

/* Tag and version of the section holding a GP. The payload starts with its own u32 format version (equal to
 * CGP_GP_SECTION_VERSION), so cgp_gp_read needs nothing from the container. */
#define CGP_GP_SECTION CGP_FOURCC('G', 'P', 'R', 'C')
/* 2: opts.length_scale and the fit's length scale (version 1 files read with a length scale of 1)
 * 3: opts.kernel, a u32 after opts.threads (versions 1 and 2 read as CGP_GP_KERNEL_SE) */
#define CGP_GP_SECTION_VERSION 3u

/* Appends the GP as a section payload: options, and when fitted the training data, theta, noise, jitter,
 * the Cholesky factor and Ky^-1 Y, so that a model read back predicts bit-identically.
 * Errors: INVALID_ARG (NULL), OUT_OF_MEMORY (from the writer). */
cgp_status cgp_gp_write(const cgp_gp *gp, cgp_writer *w, cgp_error *err);
/* Reads what cgp_gp_write wrote into a new handle (*out; NULL on failure) whose allocations use allocator
 * (NULL: malloc/free). Everything is validated before use: counts against the bytes left, options,
 * finiteness, positivity of theta and of the factor's diagonal. Reads from the current position and leaves
 * the rest (call cgp_reader_finish for a whole section). Errors: BAD_FORMAT (truncated, damaged or
 * inconsistent), UNSUPPORTED_VERSION (a newer payload), OUT_OF_MEMORY, INVALID_ARG (NULL r or out). */
cgp_status cgp_gp_read(cgp_reader *r, const cgp_allocator *allocator, cgp_gp **out, cgp_error *err);
/* The training edits e_i = T_i - S_i of a fitted GP with d_in == d_out: their mean (d_out values, as
 * cgp_gp_mean_edit) and mean_i |e_i|^2. */
cgp_status cgp_gp_edit_moments(const cgp_gp *gp, double *mean, size_t len, double *mean_sq_norm, cgp_error *err);

/* Makes predict run its portable kernels on this model even where the CPU would take the AVX2 copy (tests:
 * both copies give the same bits). Not thread-safe with a predict on the same model. */
void cgp_gp_use_portable_predict(cgp_gp *gp);

/* The fit's minimiser: cgp_lbfgs_minimize (lbfgs.c) in cgp_gp_fit. cgp_gp_fit_with takes another with the same
 * contract, for bench/bench_gp_optimizer.c's same-run comparison with nlopt's L-BFGS (the bench's own code;
 * libcgp never calls nlopt's L-BFGS). */
typedef cgp_status (*cgp_gp_minimizer)(size_t n, double *x, cgp_lbfgs_fn fn, void *user, const cgp_lbfgs_opts *opts,
                                       const cgp_allocator *alloc, cgp_lbfgs_result *result, cgp_error *err);
cgp_status cgp_gp_fit_with(cgp_gp *gp, size_t n, size_t d_in, const double *S, size_t d_out, const double *T,
                           const double *theta, int optimize, cgp_gp_minimizer minimize, cgp_error *err);

#endif
