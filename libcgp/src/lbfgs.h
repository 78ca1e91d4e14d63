/* A small bound-constrained L-BFGS minimiser (lbfgs.c, MIT, libcgp's own): the GP hyper-parameter fit's
 * optimizer (gp.c), replacing nlopt's LGPL NLOPT_LD_LBFGS. Internal: not part of the public ABI. */
#ifndef CGP_LBFGS_H
#define CGP_LBFGS_H

#include "internal.h"

/* The objective: f(x) with its gradient in grad (n values). A non-finite return means "no value here" (the
 * line search backs off); setting *stop ends the run (the best point so far is kept). */
typedef double (*cgp_lbfgs_fn)(const double *x, double *grad, void *user, int *stop);

typedef struct cgp_lbfgs_opts {
    const double *lower, *upper; /* n bounds each (lower <= upper), or NULL: unbounded on that side */
    int max_evals;               /* evaluations of fn, >= 1 (the run's only hard bound) */
    double ftol_rel;             /* stop when |f_old - f_new| <= ftol_rel |f_new| after an accepted step */
    double xtol_rel;             /* stop when every |dx_i| <= xtol_rel |x_i| after an accepted step */
    int memory;                  /* correction pairs kept (1..32; <= 0: 10, as nlopt's default) */
} cgp_lbfgs_opts;

/* Why a run ended. */
typedef enum cgp_lbfgs_stop {
    CGP_LBFGS_FTOL = 1,      /* relative change of f below ftol_rel */
    CGP_LBFGS_XTOL = 2,      /* relative step below xtol_rel */
    CGP_LBFGS_GRADIENT = 3,  /* projected gradient zero: a (bound-)stationary point */
    CGP_LBFGS_MAX_EVALS = 4, /* max_evals reached */
    CGP_LBFGS_NO_DESCENT = 5, /* the line search found no decrease, even along steepest descent */
    CGP_LBFGS_STOPPED = 6,   /* the objective set *stop */
    CGP_LBFGS_NONFINITE = 7  /* f was not finite at the start point */
} cgp_lbfgs_stop;

typedef struct cgp_lbfgs_result {
    double f;      /* the best finite f found (HUGE_VAL when none) */
    int evals;     /* evaluations of fn */
    int iterations; /* accepted steps */
    cgp_lbfgs_stop reason;
} cgp_lbfgs_result;

/* Minimises fn from x (n values; projected into the bounds first); on return x holds the best point found
 * (unchanged when none was finite). Errors: INVALID_ARG (n == 0, bad opts, lower > upper), OUT_OF_MEMORY
 * (one workspace of (2 memory + 5) n doubles per call). Running out of evaluations or finding no descent is
 * not an error: see result->reason. Reentrant; no global state. */
cgp_status cgp_lbfgs_minimize(size_t n, double *x, cgp_lbfgs_fn fn, void *user, const cgp_lbfgs_opts *opts,
                              const cgp_allocator *alloc, cgp_lbfgs_result *result, cgp_error *err);

#endif
