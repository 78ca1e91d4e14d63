/*
 * libcgp: style learning and transferring for facial animation editing.
 * Implements Ma, Le, Deng, "Style Learning and Transferring for Facial Animation Editing", SCA 2009.
 *
 * This is the whole public C ABI. Conventions, followed by every module below:
 *  - Every name is prefixed cgp_ (functions, types) or CGP_ (constants).
 *  - Objects are opaque handles made by cgp_<object>_create (or _fit / _load) and freed by
 *    cgp_<object>_destroy, which accepts NULL.
 *  - Options are structs returned by value from cgp_<object>_opts_default(void); a struct that did not come
 *    from there is refused with CGP_ERR_UNINITIALIZED_OPTS (its guard field is checked). Passing NULL means
 *    "defaults". Every opts struct holds its allocator the same way, `const cgp_allocator *allocator`
 *    (NULL = malloc/free), as the loaders take it: NULL is the common case and needs no struct, one
 *    allocator can serve many opts, and a struct layout stays a pointer wide whatever cgp_allocator
 *    grows. The handle copies *allocator when it is made, so the cgp_allocator itself need only live through
 *    the call (its user data, e.g. a cgp_allocation_limit, as long as the handle).
 *  - Every fallible call returns a cgp_status (CGP_OK == 0, errors < 0) and takes an optional last argument
 *    cgp_error* err; when non-NULL it receives the status and a readable message.
 *  - Output buffers are owned by the caller; their required sizes follow from the documented shapes or a
 *    size query. Arrays are dense, row-major, float64 unless stated.
 *  - Input is always validated (NULLs, counts, shape agreement, NaN/Inf, index ranges, handle state) before
 *    any work is done; nothing aborts or exits, and a failed call leaves its handle as it was.
 *  - There is no global mutable state. A handle may be used by one thread at a time; functions documented as
 *    "const" on a fitted handle (predict, encode, decode, ...) may be called from many threads at once.
 *  - Threading: functions taking a thread count use at most that many threads (0 = the number of online
 *    cores). Results never depend on the thread count or the executor (cgp_parallel_for).
 *  - Memory: an optional cgp_allocator in each opts struct serves that object's allocations. CHOLMOD's own
 *    allocations go through SuiteSparse's process-global hooks, which libcgp does not change. A budget (count
 *    and/or bytes) is an allocator too: cgp_allocator_limit.
 */
#ifndef CGP_H
#define CGP_H

#include <stddef.h>
#include <stdint.h>

#include "cgp/cgp_version.h"

/* Export macro; a consumer may define CGP_API itself (e.g. for a DLL import). */
#ifndef CGP_API
#  if defined(_WIN32) && defined(CGP_SHARED) && defined(CGP_BUILDING)
#    define CGP_API __declspec(dllexport)
#  elif defined(_WIN32) && defined(CGP_SHARED)
#    define CGP_API __declspec(dllimport)
#  elif defined(__GNUC__) || defined(__clang__)
#    define CGP_API __attribute__((visibility("default")))
#  else
#    define CGP_API
#  endif
#endif

#ifdef __cplusplus
extern "C" {
#endif

/* ================================================================================================ */
/* Status, errors, version                                                                          */
/* ================================================================================================ */

typedef enum cgp_status {
    CGP_OK = 0,
    CGP_ERR_INVALID_ARG = -1,        /* NULL pointer, bad count, shape mismatch, index out of range */
    CGP_ERR_NONFINITE = -2,          /* NaN or Inf in an input */
    CGP_ERR_OUT_OF_MEMORY = -3,
    CGP_ERR_NOT_POSDEF = -4,         /* a matrix that must be positive definite is not (also singular systems) */
    CGP_ERR_NO_CONVERGENCE = -5,     /* an optimiser or iteration failed to converge */
    CGP_ERR_CANCELLED = -6,          /* a progress callback asked to stop */
    CGP_ERR_UNINITIALIZED_OPTS = -7, /* an opts struct not filled by its *_opts_default() */
    CGP_ERR_BAD_STATE = -8,          /* the handle is not in a state for this call (e.g. predict before fit) */
    CGP_ERR_IO = -9,                 /* a file could not be opened, read, written or renamed */
    CGP_ERR_BAD_FORMAT = -10,        /* a file is damaged, truncated or not of the expected kind */
    CGP_ERR_UNSUPPORTED_VERSION = -11, /* a file written by a newer libcgp */
    CGP_ERR_INTERNAL = -12           /* a libcgp bug; please report it */
} cgp_status;

#define CGP_ERROR_MSG_SIZE 256

/* Caller-owned error report. */
typedef struct cgp_error {
    cgp_status status;
    char msg[CGP_ERROR_MSG_SIZE];
} cgp_error;

/* A static, human-readable name for a status ("invalid argument", ...). Never NULL. */
CGP_API const char *cgp_status_string(cgp_status status);

/* The library's version as (major << 16) | (minor << 8) | patch; equals CGP_VERSION of the same build. */
CGP_API uint32_t cgp_version(void);
/* The library's version as "major.minor.patch"; equals Python's cgp.__version__. */
CGP_API const char *cgp_version_string(void);

/* ================================================================================================ */
/* Memory                                                                                           */
/* ================================================================================================ */

/* Per-object allocator. alloc returns memory aligned for any type, or NULL on failure (reported as
 * CGP_ERR_OUT_OF_MEMORY). All-NULL fields mean malloc/free. */
typedef struct cgp_allocator {
    void *(*alloc)(void *user, size_t size);
    void (*free)(void *user, void *ptr);
    void *user;
} cgp_allocator;

/* An allocation limit (as ufbx's allocation_limit / memory_limit): cgp_allocator_limit makes an allocator that
 * passes allocations to `parent` until max_allocations allocations have been made or an allocation would take
 * the live bytes above max_bytes; from then on each allocation fails, so the call that asked for it returns
 * CGP_ERR_OUT_OF_MEMORY with its readable message, takes nothing and leaves its handle as it was. Uses: a
 * memory budget for a loaded style or face in an engine, and tests that fail every allocation of a call in
 * turn (max_allocations = 0, 1, 2, ...). The counters live here, in caller-owned memory (no global state):
 * the struct must outlive every object made with the allocator; the allocator is thread-safe (counters are
 * updated atomically) when its parent is. Each allocation carries a small header (the size, so that
 * max_bytes can be kept on free), aligned like the parent's memory. */
#define CGP_NO_LIMIT SIZE_MAX
typedef struct cgp_allocation_limit {
    cgp_allocator parent;       /* serves the allocations let through; all-NULL: malloc/free */
    size_t max_allocations;     /* allocations allowed in total (0: none); CGP_NO_LIMIT: unlimited */
    size_t max_bytes;           /* requested bytes allowed live at once; CGP_NO_LIMIT: unlimited */
    /* (the two limits may be changed between calls, e.g. to fail each allocation of a later call in turn) */
    /* counters, read-only for the caller */
    size_t allocations;         /* allocations made (let through and served by the parent) */
    size_t live_allocations;    /* made and not yet freed */
    size_t live_bytes;          /* requested bytes of the live allocations */
    size_t peak_bytes;          /* the largest live_bytes seen */
    size_t refused;             /* allocations refused by a limit (a parent's own failures are not counted) */
} cgp_allocation_limit;

/* Fills *limit (parent: NULL or all-NULL = malloc/free; counters zero) and *out, an allocator drawing on it.
 * CGP_ERR_INVALID_ARG when limit or out is NULL, the parent has only one of alloc/free set, or the parent draws
 * on this same limit (directly or through limits over it: a cycle) or on more than 64 limits over one another. */
CGP_API cgp_status cgp_allocator_limit(cgp_allocation_limit *limit, const cgp_allocator *parent,
                                       size_t max_allocations, size_t max_bytes, cgp_allocator *out, cgp_error *err);

/* The value of the guard field of every opts struct once filled by its *_opts_default(). */
#define CGP_OPTS_GUARD 0x43475031u /* "CGP1" */

/* Progress and cancellation for long calls: return non-zero to stop (the call returns CGP_ERR_CANCELLED with a
 * message saying how far it got). One contract for every producer: fraction_done is work done / total (frames
 * of a sequence call, stages or optimiser iterations of a fit), rising to exactly 1 on a call that completes;
 * it is called on the calling thread between blocks of work (never concurrently with itself, never per frame),
 * and blocks change no result (bit-identical with or without a callback, for any thread count). What the outputs
 * hold after a cancel is stated at each producer.
 * One convention: a setter on the handle doing the work, cgp_<handle>_set_progress(handle, fn, user, err)
 * (cgp_editor_set_progress, cgp_deformer_set_progress, cgp_solver_set_progress, cgp_rig_set_progress,
 * cgp_gp_set_progress), because the receiver of progress is usually per call (a UI's bar, a job's cancel flag)
 * while opts are fixed when the handle is made; the setting stays until changed and, like any non-const call,
 * must not be changed while another call runs on the handle. The one call without a handle before it,
 * cgp_region_model_fit, takes it in its opts (cgp_region_model_opts.progress / progress_user). */
typedef int (*cgp_progress_fn)(void *user, double fraction_done);

/* Caller-supplied parallel-for (issue 16), for hosts with their own job system. The batch calls take one in
 * their handle's opts (field `parallel_for`: cgp_deformer_opts, cgp_editor_opts, cgp_rig_opts, cgp_gp_opts,
 * cgp_region_model_opts, cgp_solver_opts); all-zero (run == NULL) means libcgp's default.
 * run(user, count, grain, body, body_ctx) must call body(body_ctx, begin, end) on disjoint ranges covering
 * [0, count) -- in any order, on any threads, concurrently or not -- and return only when every body call has
 * returned. libcgp passes count = the number of workspaces of the call (at most the handle's `threads`, so set
 * `threads` to the number of workers you want used) and grain = 1; each body call claims the call's work items
 * dynamically, so an uneven or late worker only does less (threads = 1, or a batch too small to split, runs on
 * the calling thread without calling run). The result is bit-identical whichever executor runs
 * it and however it splits. body never blocks on another body call; run must not call back into the same handle.
 * libcgp's default: in a threaded build its own threads, the calling thread always working and helpers only
 * taking work nobody has started, asleep (not spinning) between calls; in a build without threads, the calling
 * thread. Per-frame calls never use a caller-supplied parallel-for. */
typedef void (*cgp_range_fn)(void *body_ctx, size_t begin, size_t end);
typedef struct cgp_parallel_for {
    void (*run)(void *user, size_t count, size_t grain, cgp_range_fn body, void *body_ctx);
    void *user;   /* run == NULL: libcgp's default */
} cgp_parallel_for;

/* ================================================================================================ */
/* Gaussian process (gp.c): paper sections 3.4 and 3.5.1                                            */
/* ================================================================================================ */

/* @@section gp: begin */
/* A Gaussian process from "before" features S (N x D) to "after" features T (N x D'), all D' output columns
 * sharing one set of hyper-parameters (paper section 3.4).
 *
 * Kernel (Eq. 2): k(a,b) = theta2 * exp(-|a-b|^2 / (2 theta1^2)); with opts.ard one length-scale per input
 * dimension, k(a,b) = theta2 * exp(-sum_j (a_j-b_j)^2 / (2 l_j^2)). In both, r^2 = sum_j (a_j-b_j)^2 / l_j^2
 * (one l for all j when isotropic) and this squared exponential (CGP_GP_KERNEL_SE) is k = theta2 exp(-r^2/2).
 * opts.kernel = CGP_GP_KERNEL_MATERN52 takes the Matern 5/2 kernel instead,
 *   k(a,b) = theta2 (1 + sqrt5 r + 5/3 r^2) exp(-sqrt5 r),
 * with the same r, the same theta layout (length-scale(s), theta2, optional sigma^2), the same bounds and
 * starts. It is a less smooth prior (its samples are twice differentiable, the SE's infinitely), so it
 * interpolates functions with sharp onsets (e.g. a smoothstep of one input) far better than the SE from ~20
 * samples, where the SE's smoothness makes it ring or over-smooth. The SE stays the default: it is the
 * paper's Eq. 2. Everything below (fit, prediction, L_S, the leave-one-out residuals) holds for either
 * kernel; k(x,x) = theta2 in both. A saved GP (a style file's) keeps its kernel; one saved before the option
 * existed reads as the SE (its GP section is version 2; this libcgp writes 3, which older ones refuse).
 * Mean: CGP_GP_MEAN_ZERO is the paper's model (T regressed directly); CGP_GP_MEAN_IDENTITY (the default)
 * regresses the edit T - S and adds S back (needs D' == D), so a frame unlike every training frame keeps its
 * own pose.  Below, Y = T - m(S) is the regressed target and Ky = K + (sigma^2 + jitter) I.
 *
 * Hyper-parameter vector theta ("natural" values, all > 0), in this order:
 *   length-scale(s) (1, or D with ard), magnitude theta2, and the noise variance sigma^2 last if
 *   opts.learn_noise. Gradients are taken with respect to log(theta), the optimiser's variables.
 *
 * Units: the fit divides S, T (and a given theta) by the length scale L (opts.length_scale), runs on those
 * unit-free numbers and scales the result back (length-scales x L, theta2, sigma^2 and jitter x L^2), so that
 * scaling S and T by any s > 0 scales every length output by s (theta, U, sqrt V) and leaves the unitless ones
 * (confidence, iteration counts, the choice of start) unchanged. No constant below is an absolute length.
 *
 * Fitting (maximum likelihood, Eq. 1): libcgp's own bound-constrained L-BFGS (lbfgs.c; MIT, replacing nlopt's
 * LGPL NLOPT_LD_LBFGS, with the same tolerances and a 10-pair memory) in log space with analytic gradients
 * and box bounds, from opts.n_starts length-scales c * m (c = 1, 2, 0.5, 4, 0.25, ...; m = median pairwise
 * distance of the rows of S; theta2 starts at mean(Y^2), sigma^2 at opts.noise). Each start gets a short
 * coarse run (at most 5 evaluations; when N > 128, on 128 evenly spaced training frames, which is
 * (N/128)^3 times cheaper); the start that reached the lowest NLML is then polished on all the data to
 * convergence (relative tolerance 1e-12 on the NLML, at most opts.max_iter evaluations). With one start (or a
 * theta given) there is only the polishing run. The result is a local optimum of the full likelihood; the
 * coarse phase only chooses where to polish. L-BFGS rather than Rasmussen's conjugate gradients: it
 * handles the bounds (by projection) and it needs few evaluations on these 2..D+2-parameter problems
 * (each evaluation costs one Cholesky factorisation and one inverse of the N x N Ky).
 * The fit runs on the calling thread; its N x N factorisations go through LAPACK/BLAS (OpenBLAS), whose own
 * thread pool is slower than one thread for N below a few hundred on a busy machine: consider
 * OPENBLAS_NUM_THREADS=1 (or threadpoolctl) when fitting small models.  Bounds, in units of m (m = 1 if all
 * rows are equal or N = 1):
 *   length-scale(s) in [opts.min_lengthscale_rel * m, 1e3 * m] (with ard every l_j has these bounds, m
 *   still the full-dimensional median distance). The default lower bound 0.5 * m keeps the
 *   kernel between two typical training frames at >= exp(-2) ~ 0.14: with ~12 edited frames plain maximum
 *   likelihood drives the length-scale to ~0, which turns the model into a constant edit. Set
 *   min_lengthscale_rel = 0 for the paper's unregularised form (a 1e-6 * m floor remains for numerics).
 *   theta2 in [1e-8 s, 1e8 s], sigma^2 (learn_noise) in [1e-8 s, 1e2 s], s = max(mean(Y^2), 1e-12 L^2).
 * Conditioning: Ky is Cholesky-factorised; when that fails or a pivot^2 falls below N * eps * max(diag Ky),
 * a jitter 1e-10 * mean(diag K) (x10 per retry, up to opts.max_jitter * mean(diag K)) is added to the
 * diagonal; if it still fails the call returns CGP_ERR_NOT_POSDEF. The jitter used is part of the noise of
 * the fitted model (cgp_gp_jitter).
 *
 * Prediction (Eq. 3): U(x) = m(x) + k*^T Ky^-1 Y, and V(x) = k(x,x) - k*^T Ky^-1 k*, the LATENT variance
 * (no sigma^2 added; this equals scikit-learn's return_std^2 with alpha = sigma^2), floored at 1e-12 theta2
 * so that L_S stays finite.  L_S(y|x) = |y - U(x)|^2 / (2 V(x)) + (D'/2) log V(x) (Eq. 3, without constants),
 * with gradient (y - U(x)) / V(x).
 *
 * Thread-safety: create/fit/destroy need exclusive use of the handle; every other function takes a const
 * fitted handle and may be called from many threads at once. Batch calls are threaded over frames (OpenMP),
 * each frame computed independently by the same code, so results are bit-identical for any thread count. */
typedef struct cgp_gp cgp_gp;

typedef enum cgp_gp_mean {
    CGP_GP_MEAN_ZERO = 0,    /* the paper: T is regressed directly */
    CGP_GP_MEAN_IDENTITY = 1 /* default: regress T - S, add S back (D' == D) */
} cgp_gp_mean;

/* opts.kernel: the covariance function (see the kernel paragraph above) */
#define CGP_GP_KERNEL_SE 0       /* squared exponential, the paper's Eq. 2 (default) */
#define CGP_GP_KERNEL_MATERN52 1 /* Matern 5/2 */

typedef struct cgp_gp_opts {
    uint32_t guard;             /* CGP_OPTS_GUARD, set by cgp_gp_opts_default() */
    double noise;               /* sigma^2 / L^2 (noise variance relative to the length scale), >= 0; default 2.5e-6,
                                 * i.e. 0.01 mm^2 on a face of L = 63 mm; the start value if learn_noise */
    double length_scale;        /* L, the data's length unit, > 0; 0 (default): from the data (the rows of S'
                                 * RMS distance from their mean; else their RMS norm; else T's; else 1). An
                                 * editing session passes its face size (cgp_region_model_length_scale) */
    cgp_gp_mean mean;           /* default CGP_GP_MEAN_IDENTITY */
    int ard;                    /* non-zero: one length-scale per input dimension; default 0 */
    int learn_noise;            /* non-zero: sigma^2 is a hyper-parameter (last in theta); default 0 */
    int max_iter;               /* likelihood evaluations of the polishing run (coarse runs: min(5, max_iter));
                                 * >= 1; default 100 */
    int n_starts;               /* starting length-scales (>= 1); default 3 */
    double min_lengthscale_rel; /* lower length-scale bound / median pairwise distance, >= 0; default 0.5 */
    double max_jitter;          /* largest diagonal jitter / mean(diag K), >= 0 (0: never add); default 1e-6 */
    int threads;                /* reserved: fit is single-threaded today (>= 0); predict takes its own count */
    const cgp_allocator *allocator; /* NULL = malloc/free */
    cgp_parallel_for parallel_for; /* executor of predict / neg_log_prob batches (zero: libcgp's); const calls
                                    * may call its run from several threads at once */
    int kernel;                 /* CGP_GP_KERNEL_*; default CGP_GP_KERNEL_SE (last: earlier fields keep their
                                 * offsets) */
} cgp_gp_opts;

/* Defaults as documented on each field. Never fails. */
CGP_API cgp_gp_opts cgp_gp_opts_default(void);

/* Makes an unfitted GP. opts: NULL for defaults, else from cgp_gp_opts_default() (checked). *out receives the
 * handle (NULL on failure). Errors: INVALID_ARG (out NULL, a field out of range), UNINITIALIZED_OPTS,
 * OUT_OF_MEMORY. */
CGP_API cgp_status cgp_gp_create(const cgp_gp_opts *opts, cgp_gp **out, cgp_error *err);
/* Frees the GP; accepts NULL. */
CGP_API void cgp_gp_destroy(cgp_gp *gp);

/* The length of theta for inputs of d_in dimensions with this GP's options: (ard ? d_in : 1) + 1 +
 * (learn_noise ? 1 : 0). Returns 0 when gp is NULL or d_in is 0. */
CGP_API size_t cgp_gp_n_theta(const cgp_gp *gp, size_t d_in);

/* Fits the GP to S (n x d_in) and T (n x d_out), row-major; n >= 1, d_in >= 1, d_out >= 1, d_out == d_in when
 * mean is identity; all values finite. theta: NULL or cgp_gp_n_theta(gp, d_in) positive finite values.
 *   optimize == 0: use theta as given (theta must not be NULL).
 *   optimize != 0, theta NULL: multi-start maximum likelihood as described above.
 *   optimize != 0, theta given: one L-BFGS run started from theta (clamped into the bounds).
 * opts.max_iter counts likelihood evaluations (each with its gradient), per run.
 * The inputs are copied. On failure the handle keeps its previous fit (or stays unfitted). Errors:
 * INVALID_ARG, NONFINITE, NOT_POSDEF, NO_CONVERGENCE (no start gave a finite likelihood), OUT_OF_MEMORY. */
#ifndef CGP_RUNTIME_API /* authoring library only (not in libcgp_runtime) */
CGP_API cgp_status cgp_gp_fit(cgp_gp *gp, size_t n, size_t d_in, const double *S, size_t d_out,
                              const double *T, const double *theta, int optimize, cgp_error *err);
/* Progress and cancellation of cgp_gp_fit (the contract of cgp_progress_fn): after each likelihood evaluation,
 * progress(user, evaluations done / (the fit's evaluation budget + 1)) on the calling thread (the budget: every
 * run's max_iter as above; a run that converges early skips the rest of its share), then 1 once the final
 * factorisation is done (the "+ 1"), so the fractions strictly rise.
 * A non-zero return stops the fit with CGP_ERR_CANCELLED and the handle keeps its previous fit (or stays
 * unfitted). Evaluations are whole blocks, so the callback changes no result. NULL: none (default). */
CGP_API cgp_status cgp_gp_set_progress(cgp_gp *gp, cgp_progress_fn progress, void *user, cgp_error *err);
#endif


/* 1 when gp has been fitted, 0 otherwise (also for NULL). */
CGP_API int cgp_gp_is_fitted(const cgp_gp *gp);
/* Training-set sizes of a fitted GP (0 when unfitted or NULL). */
CGP_API size_t cgp_gp_n(const cgp_gp *gp);
CGP_API size_t cgp_gp_d_in(const cgp_gp *gp);
CGP_API size_t cgp_gp_d_out(const cgp_gp *gp);
/* sigma^2 of the fitted model (learnt or as set; NaN when unfitted or NULL). */
CGP_API double cgp_gp_noise(const cgp_gp *gp);
/* Diagonal jitter that was added to Ky at the final fit (0 normally; NaN when unfitted or NULL). */
CGP_API double cgp_gp_jitter(const cgp_gp *gp);
/* The length scale L the fit used (opts.length_scale or the one taken from the data; 1 for a GP read from a
 * file written before unit-free constants; NaN when unfitted or NULL). */
CGP_API double cgp_gp_length_scale(const cgp_gp *gp);
/* Read-only view of the training inputs S (n x d_in, row-major) of a fitted GP, valid until the next fit or
 * destroy; NULL when unfitted or NULL. */
CGP_API const double *cgp_gp_train_inputs(const cgp_gp *gp);
/* The mean edit of the training pairs, mean_i (T_i - S_i) (d_out values; needs d_in == d_out), e.g. the
 * offset of cgp_constraints_add_keep_offset. Errors: INVALID_ARG (NULL, len != d_out, d_in != d_out),
 * BAD_STATE (unfitted). */
CGP_API cgp_status cgp_gp_mean_edit(const cgp_gp *gp, double *out, size_t len, cgp_error *err);

/* Leave-one-out residuals of the training targets in closed form (Rasmussen & Williams 2006, Eq. 5.12): row i
 * (d_out values) is Y_i minus the prediction of pair i from the other n - 1 at the fitted theta and noise,
 * [Ky^-1 Y]_i / [Ky^-1]_ii, with Y = T - m(S). out: n x d_out, len = n * d_out. EditSession uses their RMS to
 * choose the isotropic or the ARD kernel. O(n^3), one O(n) allocation. Errors: INVALID_ARG, BAD_STATE,
 * OUT_OF_MEMORY. Const, thread-safe. */
CGP_API cgp_status cgp_gp_loo_residuals(const cgp_gp *gp, double *out, size_t len, cgp_error *err);

/* Copies the fitted theta (cgp_gp_n_theta(gp, d_in) values, natural scale) into theta_out[0..len).
 * Errors: INVALID_ARG (NULL, len != n_theta), BAD_STATE (unfitted). */
CGP_API cgp_status cgp_gp_get_theta(const cgp_gp *gp, double *theta_out, size_t len, cgp_error *err);

/* theta by name (what cgp_gp_get_theta holds, decoded here once for every caller): 1 when the GP was made with
 * opts.ard (one length-scale per input dimension), else 0 (also NULL); the number of length-scales (d_in with
 * ard, else 1; 0 when unfitted or NULL); the length-scales theta1 into out[0..len) (len must equal that number;
 * errors INVALID_ARG, BAD_STATE); the magnitude theta2 of Eq. 2 (NaN when unfitted or NULL). sigma^2 is
 * cgp_gp_noise. */
CGP_API int cgp_gp_is_ard(const cgp_gp *gp);
/* The options the GP was made (or read) with, into *out (allocator: the GP's own copy of it, valid while the GP
 * lives). Errors: INVALID_ARG (NULL). */
CGP_API cgp_status cgp_gp_get_opts(const cgp_gp *gp, cgp_gp_opts *out, cgp_error *err);
/* A deep copy of gp (fitted or not; allocator NULL = malloc/free) that predicts bit-identically, e.g. to keep a
 * style's GP (cgp_style_gp) beyond the style. *out is NULL on failure. Errors: INVALID_ARG, OUT_OF_MEMORY. */
CGP_API cgp_status cgp_gp_copy(const cgp_gp *gp, const cgp_allocator *allocator, cgp_gp **out, cgp_error *err);
CGP_API size_t cgp_gp_n_lengthscales(const cgp_gp *gp);
CGP_API cgp_status cgp_gp_lengthscales(const cgp_gp *gp, double *out, size_t len, cgp_error *err);
CGP_API double cgp_gp_magnitude(const cgp_gp *gp);
/* The Eq. 2 kernel between the rows of A (m x d) and of B (n x d), row-major into out[0..m*n):
 * out[a*n+b] = magnitude exp(-0.5 sum_j ((A[a,j] - B[b,j]) / l_j)^2), with n_lengthscales 1 (isotropic, l_j = l_0)
 * or d (ARD); the exp is the GP's own (fit and prediction). No GP handle is needed (e.g. a kernel before any fit,
 * with a median-distance length-scale); pass cgp_gp_lengthscales / cgp_gp_magnitude for a fitted GP's (natural
 * scale). A and B may alias. O(m n d), no allocation, thread-safe. Errors: INVALID_ARG (sizes, NULL,
 * non-positive length-scale or magnitude), NONFINITE (A or B). */
#ifndef CGP_RUNTIME_API /* authoring library only (key-frame recommendation; not in libcgp_runtime) */
CGP_API cgp_status cgp_gp_kernel_matrix(size_t m, const double *A, size_t n, const double *B, size_t d,
                                        const double *lengthscales, size_t n_lengthscales, double magnitude,
                                        double *out, size_t len, cgp_error *err);
/* cgp_gp_kernel_matrix for either kernel (kernel: CGP_GP_KERNEL_*, as a GP's cgp_gp_opts.kernel; other values
 * are INVALID_ARG): out[a*n+b] = k(A[a], B[b]) with k and r as in the kernel paragraph above, computed as the
 * fit and prediction compute it. cgp_gp_kernel_matrix is this with CGP_GP_KERNEL_SE. */
CGP_API cgp_status cgp_gp_kernel_matrix_ex(int kernel, size_t m, const double *A, size_t n, const double *B, size_t d,
                                           const double *lengthscales, size_t n_lengthscales, double magnitude,
                                           double *out, size_t len, cgp_error *err);
/* The median Euclidean distance between the rows of X (n x d, row-major), over its n (n - 1) / 2 pairs (for an
 * even count the mean of the middle two): the length-scale unit cgp_gp_fit starts its search from, and the
 * length-scale of a kernel before any fit (key-frame recommendation). 1 when n < 2 or every row is the same.
 * Allocates the pairs' n (n - 1) / 2 doubles (allocator NULL: malloc/free); O(n^2 d), thread-safe.
 * Errors: INVALID_ARG (NULL, d = 0, sizes overflowing), NONFINITE (X), OUT_OF_MEMORY. */
CGP_API cgp_status cgp_gp_median_distance(size_t n, const double *X, size_t d, const cgp_allocator *allocator,
                                          double *median, cgp_error *err);
#endif

/* Negative log marginal likelihood (Eq. 1) of the training data of a fitted GP, summed over output columns:
 *   D'/2 log|Ky| + 1/2 tr(Y^T Ky^-1 Y) + N D'/2 log(2 pi),
 * at theta (NULL: the fitted theta; else n_theta positive finite values), with the fitted jitter.
 * grad: NULL or n_theta values, d NLML / d log(theta). Allocates O(N^2) scratch per call; const.
 * Errors: INVALID_ARG, NONFINITE, BAD_STATE, NOT_POSDEF, OUT_OF_MEMORY. */
#ifndef CGP_RUNTIME_API /* authoring library only (not in libcgp_runtime) */
CGP_API cgp_status cgp_gp_nlml(const cgp_gp *gp, const double *theta, double *value, double *grad,
                               cgp_error *err);
#endif


/* Predicts m frames X (m x d_in) (Eq. 3): mean_out (m x d_out) and var_out (m), the latent variance V(x).
 * Either output may be NULL (not both) and neither may overlap X. m >= 1. threads: 0 = all cores: a batch from
 * about 20 us of work runs on the handle's own helper thread(s) too (made at the first such batch, asleep
 * between calls, joined by cgp_gp_destroy), one call at a time and only while that has been faster lately; a
 * concurrent call runs without them rather than wait; larger batches (about 1 ms) start their own. Does not
 * allocate for up to 3 frames when N + D' <= 1024, nor for more when 4 (N + d_in + D') <= 1024 (stack
 * scratch); otherwise one allocation per call; and the team once, at the first batch that uses it. Const,
 * thread-safe.
 * Errors: INVALID_ARG (NULL, m = 0), NONFINITE (X), BAD_STATE (unfitted), OUT_OF_MEMORY. */
CGP_API cgp_status cgp_gp_predict(const cgp_gp *gp, size_t m, const double *X, double *mean_out,
                                  double *var_out, int threads, cgp_error *err);

/* L_S(y|x) of Eq. 3 for m pairs (Y row i, X row i): out[i] = |y-U(x)|^2/(2V(x)) + (D'/2) log V(x).
 * Y is m x d_out, X is m x d_in; out (m) required; grad_y NULL or m x d_out, receiving (y - U(x)) / V(x).
 * Same allocation, threading and errors as cgp_gp_predict. */
CGP_API cgp_status cgp_gp_neg_log_prob(const cgp_gp *gp, size_t m, const double *Y, const double *X,
                                       double *out, double *grad_y, int threads, cgp_error *err);
/* @@section gp: end */

/* ================================================================================================ */
/* Region-based PCA + ICA face model (region_model.c): paper section 3.2                            */
/* ================================================================================================ */

/* @@section region_model: begin */
/* A fitted region-based PCA + ICA face model (paper section 3.2). Markers are partitioned into R regions;
 * region r (m_r markers, n_r = 3 m_r coordinates) has a mean E_r, an orthonormal PCA basis P_r (n_r x k_r) and
 * an ICA mixing A_r (k_r x k_r). The features of a frame are the concatenated, physically scaled ICA
 * coefficients y = [y_0; ...; y_{R-1}] (d = sum k_r), region 0 first. Decoding is affine:
 *     x_r = E_r + B_r y_r,   B_r = P_r A_r diag(1 / |P_r A_r e_j|)                  (paper section 3.2)
 * so every column of B_r has unit Euclidean norm in marker space: one feature unit moves the region's markers
 * by one data unit (e.g. 1 mm) in total. Encoding is y_r = U_r (x_r - E_r) with U_r = pinv(B_r), i.e. the
 * orthogonal projection onto span(P_r) followed by the ICA unmixing; decode(encode(x)) = E_r + P_r P_r^T (x_r - E_r)
 * exactly (the PCA truncation). Features of one region depend only on that region's markers.
 * ICA: symmetric ("parallel") FastICA with the logcosh contrast (G(u) = log cosh u, g = tanh), on the whitened
 * PCA coefficients, started from a Gaussian random matrix drawn from `seed` (splitmix64 + Box-Muller, one
 * stream per region), so fits are deterministic. Components are ordered by decreasing energy in marker space
 * and signed so that the largest-magnitude entry of each column of B_r is positive.
 * Thread-safety: calls taking `const cgp_region_model*` may run concurrently; the others (augment, set_*)
 * need exclusive access. */
typedef struct cgp_region_model cgp_region_model;

/* ICA algorithms (only one for now). */
#define CGP_ICA_SYMMETRIC_LOGCOSH 0

/* Speech/expression labels of features. */
#define CGP_LABEL_EXPRESSION 0
#define CGP_LABEL_SPEECH 1

typedef struct cgp_region_model_opts {
    uint32_t guard;            /* CGP_OPTS_GUARD, set by cgp_region_model_opts_default */
    double variance;           /* keep >= this share of each region's variance, in (0, 1]; default 0.95 */
    const int64_t *components; /* NULL (use `variance`), or one entry per region: a fixed count >= 0, or -1
                                  for "by variance" in that region (paper: 4/8/3/3/6/3) */
    uint64_t seed;             /* ICA start; default 0 */
    int ica_algorithm;         /* CGP_ICA_SYMMETRIC_LOGCOSH (default; the only one) */
    int ica_max_iter;          /* default 200, for the fixed-point iteration and, if that does not converge,
                                  again for the stabilised one; not converging is not an error (see
                                  cgp_region_info) */
    double ica_tol;            /* default 1e-4: stop when max_i | |<w_i new, w_i old>| - 1 | < tol */
    double static_tol;         /* default 1e-6 (relative): a region whose RMS marker motion about its mean is
                                  <= static_tol x the face size (RMS distance of the first frame's markers from
                                  their centroid) does not move and gets 0 components (not an error) */
    int threads;               /* FastICA threads over regions (0 = all cores), used only for big problems
                                  (frames x sum k_r^2 >= 4e6). Results never depend on it */
    const cgp_allocator *allocator; /* NULL = malloc/free; only ever called from the calling thread */
    cgp_parallel_for parallel_for; /* executor of the fit's ICA and of encode / decode batches (zero: libcgp's;
                                    * a model read from a file has none) */
    /* Progress and cancellation of cgp_region_model_fit (the contract of cgp_progress_fn; here in the opts, the
     * fit being the call that makes the handle): stages done / stages (the PCA of each region, the ICA of all
     * regions, the assembly), on the calling thread between stages; a non-zero return stops the fit with
     * CGP_ERR_CANCELLED and *out NULL. NULL: none (default). The model is the same with or without it. */
    cgp_progress_fn progress;
    void *progress_user;
} cgp_region_model_opts;

/* Per-region facts of a fitted model. */
typedef struct cgp_region_info {
    size_t n_markers;          /* m_r */
    size_t n_components;       /* k_r, including components added by augment */
    size_t n_fitted;           /* components from the fit (the first n_fitted of the region's block) */
    size_t feature_offset;     /* the region's features are [feature_offset, feature_offset + k_r) */
    double total_variance;     /* training variance of the region (sum over its 3 m_r coordinates) */
    double explained_variance; /* share of total_variance kept by the fitted PCA basis (1 for a static region) */
    int ica_iterations;        /* FastICA iterations of the run kept (plain or stabilised) */
    int ica_converged;         /* 1 when it reached the tolerance within ica_max_iter */
} cgp_region_info;

/* Defaults listed in cgp_region_model_opts. Never fails. */
CGP_API cgp_region_model_opts cgp_region_model_opts_default(void);

/* Fits the model to n_frames x n_markers x 3 markers (row-major) with marker_regions[i] in [0, n_regions)
 * (every region needs >= 1 marker). Preconditions: n_frames >= 2; finite markers; a fixed count k for a region
 * needs k <= 3 m_r, k <= n_frames - 1 and k <= the number of non-degenerate directions the region moves in.
 * On success *out is a new model (free with cgp_region_model_destroy); on failure *out is NULL.
 * PCA per region (dsyevd on the 3m_r x 3m_r covariance), then FastICA per region (threaded over regions
 * for big problems only). Reentrant. */
#ifndef CGP_RUNTIME_API /* authoring library only (not in libcgp_runtime) */
CGP_API cgp_status cgp_region_model_fit(const double *markers, size_t n_frames, size_t n_markers,
                                        const int64_t *marker_regions, size_t n_regions,
                                        const cgp_region_model_opts *opts, cgp_region_model **out,
                                        cgp_error *err);
#endif


/* Frees a model; NULL is fine. */
CGP_API void cgp_region_model_destroy(cgp_region_model *model);

/* A deep copy of a model (same allocator) in *out; free it with cgp_region_model_destroy. */
CGP_API cgp_status cgp_region_model_copy(const cgp_region_model *model, cgp_region_model **out, cgp_error *err);

/* Sizes: markers M, regions R, features d. Any pointer may be NULL. */
CGP_API cgp_status cgp_region_model_shape(const cgp_region_model *model, size_t *n_markers, size_t *n_regions,
                                          size_t *n_features, cgp_error *err);
/* The model's length scale L (data units): the RMS distance of the mean face's markers from their centroid
 * (the face size; for a one-marker or degenerate face the RMS training motion, else 1). Every length constant
 * of an editing session is relative to it (e.g. the augment threshold 8e-4 L, the GP noise, the solver's
 * tolerances), so results do not depend on the unit the markers are in. It is derived from the stored means,
 * so every model file, old or new, has it. */
CGP_API cgp_status cgp_region_model_length_scale(const cgp_region_model *model, double *length_scale,
                                                 cgp_error *err);
/* Facts of region r in [0, R). */
CGP_API cgp_status cgp_region_model_region(const cgp_region_model *model, size_t r, cgp_region_info *info,
                                           cgp_error *err);
/* The region index of each marker (n_markers entries, must equal M) and of each feature (n_features = d).
 * Either output may be NULL. */
CGP_API cgp_status cgp_region_model_regions(const cgp_region_model *model, int64_t *marker_regions,
                                            size_t n_markers, int64_t *feature_regions, size_t n_features,
                                            cgp_error *err);

/* Encodes n_frames frames of markers (n_frames x n_markers x 3; n_markers must equal M) into features
 * (n_frames x d). Only region r's markers enter region r's features. No allocation; frames are independent
 * and threaded (threads: 0 = all cores; results are bit-identical for any thread count). n_frames may be 0. */
CGP_API cgp_status cgp_region_model_encode(const cgp_region_model *model, const double *markers,
                                           size_t n_frames, size_t n_markers, double *features, int threads,
                                           cgp_error *err);
/* Decodes n_frames x d features (n_features must equal d) into n_frames x M x 3 markers: E_r + B_r y_r per region.
 * No allocation; threaded like encode. */
CGP_API cgp_status cgp_region_model_decode(const cgp_region_model *model, const double *features,
                                           size_t n_frames, size_t n_features, double *markers, int threads,
                                           cgp_error *err);
/* The constant Jacobian of decode, J (3M x d, row-major; J[3i+c][j] = d x_{i,c} / d y_j, zero outside each
 * region's block), and the offset (3M; the decoded markers of y = 0, i.e. the means), so that
 * decode(y) = offset + J y. Either output may be NULL. */
CGP_API cgp_status cgp_region_model_decode_jacobian(const cgp_region_model *model, double *jacobian,
                                                    double *offset, cgp_error *err);

/* Adds, per region, the directions of the given frames' residual outside the region's current basis:
 * the residuals r_t = (I - P_r P_r^T)(x_{t,r} - E_r) of the n_frames x M x 3 frames are decomposed (principal
 * directions v of sum_t r_t r_t^T) and every direction along which some frame's residual exceeds `threshold`
 * (max_t |r_t . v| > threshold, data units, >= 0, e.g. 8e-4 x cgp_region_model_length_scale as the
 * Python layer's default; for one frame: the residual's norm) becomes a new unit-norm
 * component, orthonormal to the existing ones, appended at the end of that region's block (label expression,
 * score 0). Existing features keep their exact meaning: encode/decode of
 * them is unchanged, only the indices of later regions' features shift (see cgp_region_info). A static region
 * can gain components this way. added_per_region (R entries) may be NULL. On failure the model is unchanged. */
#ifndef CGP_RUNTIME_API /* authoring library only (not in libcgp_runtime) */
CGP_API cgp_status cgp_region_model_augment(cgp_region_model *model, const double *frames, size_t n_frames,
                                            size_t n_markers, double threshold, int64_t *added_per_region,
                                            cgp_error *err);
#endif


/* Labels (CGP_LABEL_*) and scores (any finite value; the Python layer stores its speech scores) of the d
 * features. Fitted models start with all-expression labels and zero scores. Outputs may be NULL. */
CGP_API cgp_status cgp_region_model_labels(const cgp_region_model *model, int32_t *labels, double *scores,
                                           size_t n_features, cgp_error *err);
/* Sets labels (each CGP_LABEL_EXPRESSION or CGP_LABEL_SPEECH) and/or scores (finite); either may be NULL. */
CGP_API cgp_status cgp_region_model_set_labels(cgp_region_model *model, const int32_t *labels,
                                               const double *scores, size_t n_features, cgp_error *err);

/* Opaque user metadata saved with the model (the Python layer keeps the marker layout there as JSON).
 * set copies `size` bytes; get returns a pointer valid until the next set or destroy. */
CGP_API cgp_status cgp_region_model_set_metadata(cgp_region_model *model, const char *data, size_t size,
                                                 cgp_error *err);
CGP_API cgp_status cgp_region_model_metadata(const cgp_region_model *model, const char **data, size_t *size,
                                             cgp_error *err);

/* Saves to a versioned, CRC-checked container file of kind 'REGM' (written atomically). */
CGP_API cgp_status cgp_region_model_save(const cgp_region_model *model, const char *path, cgp_error *err);
/* Loads a model; newer versions give CGP_ERR_UNSUPPORTED_VERSION, damaged or truncated files
 * CGP_ERR_BAD_FORMAT. allocator may be NULL. */
CGP_API cgp_status cgp_region_model_load(const char *path, const cgp_allocator *allocator,
                                         cgp_region_model **out, cgp_error *err);
/* @@section region_model: end */

/* ================================================================================================ */
/* Multi-level constraints and the soft-constrained solver (solver.c): paper sections 3.3 and 3.5   */
/* ================================================================================================ */

/* @@section solver: begin */
/*
 * Per frame, the solver minimises Eq. 6 over the feature vector y (d values):
 *     L(y) = L_S(y|x) + sum_i w_i / (V g_i^2) |C_i(y)|^2,
 *     L_S(y|x) = |y - U(x)|^2 / (2 V(x)) + (d/2) log V(x)            (Eq. 3; U, V from the GP)
 * where w_i is the Eq. 7 weight (unitless) and 1 / (V g_i^2) reads it relative to the prior it competes with:
 * 1 / V is the curvature of L_S and g_i^2 the squared gradient of C_i with respect to the free features at
 * the GP mean (its mean over a position's three rows; 1 for the feature kinds). So a weight pulls the same
 * in any unit and at any GP variance (near the training frames V is tiny and a bare w_i |C_i|^2 would be
 * dwarfed by the prior): a lone linear constraint keeps 1 / (1 + 2 w_i) of its requested change.
 * on plain arrays (it does not depend on the GP or region-model handles). Markers are decoded through an
 * affine map, markers.reshape(-1) = offset + J y, so marker constraints are affine (positions) or smooth
 * (distances) in y. Constraint kinds (paper section 3.3):
 *   KeepSpeech / KeepExpression: C = y_s - x_s on the features labelled speech / expression   (Eq. 5);
 *                   with an offset o (cgp_constraints_add_keep_offset): C = y_s - (x_s + o_s)
 *   Regions(mask):  C = y_r - x_r on the features of the regions NOT allowed to change
 *   Timeline(start, end, ease): not a residual; outside [start, end) y = x, inside the edit y* - x is scaled
 *                   by a smoothstep blend that ramps over `ease` frames at both borders (no pop).
 *   MarkerDistance(a, b): C = |p_a(y) - p_b(y)| - target, target absolute or relative to the input frame x
 *   MarkerPosition(m, t) and MarkerTrajectory(m, start, count, T): C = p_m(y) - t (or T[f - start])
 *
 * Weights (Eq. 7, P = opts.penalty = 50). Our reading of the heuristic: w_i (relative to the prior, above)
 * starts at u_i * P (u_i the
 * user weight); between rounds, each unmet constraint's weight is multiplied by the Eq. 7 factor
 *     g_i = 1 / (1 - q_i),  q_i = min(|C_i|^2 / s_i^2, 1 - 1/cap)   (so P * g_i = P / (1 - |C~_i|^2))
 * with C~_i = C_i / s_i normalised by the constraint's scale s_i (default 2 * its tolerance), and w_i is
 * capped at u_i * P * cap (cap = opts.weight_cap); a round's factor is also at most 2 |C_i| / tol_i, what
 * brings a residual that falls as 1 / w_i to half its tolerance (the clamped factor alone jumps to the cap,
 * which makes a nonlinear solve stiff). The clamp keeps the factor finite and positive where the
 * literal formula diverges (|C~|^2 -> 1) or turns negative (|C~|^2 > 1). With s = 2 tol and a residual
 * that falls as 1/w, one extra round meets any unmet constraint that the cap allows. Rounds stop when
 * every constraint is met (|C_i| <= tolerance), when no weight changes, or at opts.max_rounds.
 * Conflicting soft constraints all end at their caps, so the compromise is ordered by the user weights;
 * the report lists which were not met, with the residual and the change each asked for (requested: |C_i| at
 * the GP mean), so residual / requested is the share that was missed. This is never an error.
 *
 * Units: every tolerance is relative to the solver's length scale L (opts.length_scale; by default the face
 * size of the decode offset, i.e. the region model's mean face, as cgp_region_model_length_scale), and the
 * iterations' stopping tests compare steps with L + |y| (and the decrease a step predicts with the rounding of
 * Eq. 6's value, which is unitless): scaling U, x, the offset, the targets and V (by s^2)
 * scales y and every residual by s and leaves weights, iterations, met flags and the method unchanged.
 * LM and the closed form solve only the features some marker constraint depends on; the others meet only the
 * prior and diagonal keep penalties, and take their exact minimum in closed form (the same optimum).
 *
 * Exact fixing: a feature held by KeepSpeech / KeepExpression / Regions that no active marker constraint
 * depends on (through a non-zero column of J) is fixed to x exactly rather than penalised (opts.exact_fixing;
 * with exact_fixing = 2 they are always fixed and take priority over marker constraints).
 * In CGP_SOLVER_HARD mode every active constraint is an equality; contradictory or infeasible hard
 * constraints return CGP_ERR_INVALID_ARG naming the first violated constraint.
 *
 * Frames: every constraint has an optional half-open frame range [frame_begin, frame_end). A frame index < 0
 * passed to cgp_solver_solve means "no frame": constraints with a frame range (and trajectories) are then
 * inactive and timelines are ignored (blend 1).
 */

/* The most constraints a cgp_constraints list holds (the report's arrays have this size). */
#define CGP_SOLVER_MAX_CONSTRAINTS 64
/* frame_end value meaning "to the end of the sequence" (the default range is every frame). */
#define CGP_FRAME_END INT64_MAX

typedef enum cgp_solver_method {
    CGP_SOLVER_LM = 0,          /* damped Newton / Levenberg-Marquardt on Eq. 6 (default) */
    CGP_SOLVER_SLSQP = 1,       /* nlopt NLOPT_LD_SLSQP on Eq. 6 with analytic gradients, as in the paper */
    CGP_SOLVER_HARD = 2,        /* nlopt SLSQP on Eq. 3 with every constraint an equality (for comparison) */
    CGP_SOLVER_CLOSED_FORM = 3, /* report only: all active constraints linear, solved by one linear solve */
    CGP_SOLVER_NONE = 4         /* report only: nothing to optimise (y = U on the free features, or y = x) */
} cgp_solver_method;

typedef enum cgp_constraint_kind {
    CGP_CONSTRAINT_KEEP_SPEECH = 0,
    CGP_CONSTRAINT_KEEP_EXPRESSION = 1,
    CGP_CONSTRAINT_REGIONS = 2,
    CGP_CONSTRAINT_TIMELINE = 3,
    CGP_CONSTRAINT_MARKER_DISTANCE = 4,
    CGP_CONSTRAINT_MARKER_POSITION = 5,
    CGP_CONSTRAINT_MARKER_TRAJECTORY = 6
} cgp_constraint_kind;

typedef enum cgp_distance_mode {
    CGP_DISTANCE_ABSOLUTE = 0, /* target = value */
    CGP_DISTANCE_RELATIVE = 1  /* target = value * |p_a(x) - p_b(x)| (the input frame's distance) */
} cgp_distance_mode;

typedef struct cgp_solver_opts {
    uint32_t guard;
    cgp_solver_method method;  /* CGP_SOLVER_LM (default), CGP_SOLVER_SLSQP or CGP_SOLVER_HARD */
    double penalty;            /* P of Eq. 7 (default 50), > 0 */
    double weight_cap;         /* cap of Eq. 7: w_i <= u_i * P * weight_cap (default 1e6), >= 1 */
    int max_rounds;            /* weight-update rounds (default 8), >= 1; 1 = fixed weights u_i * P */
    int max_iterations;        /* per round: LM steps or nlopt evaluations (default 200), >= 1 */
    double length_scale;       /* L, > 0; 0 (default): the face size of the decode offset (see Units above) */
    double marker_tolerance;   /* met when |C| <= this * L (default 1.6e-4: 0.01 mm on a 63 mm face) */
    double relative_tolerance; /* distances: met when |C| <= max(marker_tolerance L, this * target) (1e-4) */
    double feature_tolerance;  /* Keep / Regions residual norm tolerance, x L (default 1.6e-10) of the rounds;
                                * the report calls a penalised one met within marker_tolerance L, as a marker
                                * constraint (not in HARD mode, nor with params.tolerance) */
    double requested_share;    /* marker constraints: also met only within this share of the change they ask
                                * for (|C| at the GP mean), floored at 1e-3 x the tolerance (default 0.01; 0:
                                * the absolute tolerance alone); not applied when params.tolerance is given */
    int exact_fixing;          /* 1 (default): fix Keep / Regions features exactly when no active marker
                                  constraint depends on them, penalise them otherwise; 2 ("priority"): always
                                  fix them, marker constraints then act through the remaining features;
                                  0: penalise them like every other constraint (plain Eq. 6) */
    int closed_form_linear;    /* LM / SLSQP: solve frames with only linear constraints in closed form (1) */
    int precondition;          /* SLSQP: work in variables scaled by the Cholesky factor of the Hessian's
                                  positive semi-definite part, refreshed after SLSQP's first steps; cuts
                                  SLSQP's evaluations about 4x (default 1). 0: plain SLSQP on y */
    const cgp_allocator *allocator; /* NULL = malloc/free (in cgp_editor_opts.solver: NULL = the editor's);
                                     * serves the solver, its scratch and workspaces; nlopt allocates on its own */
    cgp_parallel_for parallel_for; /* executor of cgp_solver_solve_sequence (zero: libcgp's) */
} cgp_solver_opts;

/* Per-constraint parameters of the cgp_constraints_add_* calls; NULL means the defaults. */
typedef struct cgp_constraint_params {
    uint32_t guard;
    double weight;       /* user weight u_i >= 0 (default 1); 0 disables the constraint */
    int64_t frame_begin; /* first frame the constraint applies to (default 0), >= 0 */
    int64_t frame_end;   /* one past the last (default CGP_FRAME_END: every frame), > frame_begin */
    double tolerance;    /* met when |C| <= tolerance (data units); 0 = the solver's default for the kind */
    double scale;        /* Eq. 7 normalisation scale s_i; 0 = 2 * tolerance */
} cgp_constraint_params;

/* Per-frame report. Arrays are indexed like the constraint list (entries >= n_constraints are zero). */
typedef struct cgp_solve_report {
    cgp_solver_method method; /* what actually ran (CLOSED_FORM / NONE when no iterative solve was needed) */
    int iterations;           /* LM steps or nlopt evaluations, summed over rounds */
    int rounds;               /* Eq. 7 rounds run (0 when nothing was optimised) */
    int n_constraints;        /* constraints in the list */
    int n_fixed;              /* features fixed exactly to x */
    int all_met;              /* 1 when every active constraint is met */
    double blend;             /* Timeline blend in [0, 1] applied to the edit (1 without timelines) */
    double objective;         /* Eq. 6 at the unblended solution y*, with the final weights */
    double weight[CGP_SOLVER_MAX_CONSTRAINTS];   /* final Eq. 7 weight w_i (0 when inactive or fixed exactly) */
    double residual[CGP_SOLVER_MAX_CONSTRAINTS]; /* |C_i(y*)| (norm over the constraint's components) */
    double tolerance[CGP_SOLVER_MAX_CONSTRAINTS];/* the tolerance each residual was checked against */
    int active[CGP_SOLVER_MAX_CONSTRAINTS];      /* 1 when the constraint applied at this frame */
    int exact[CGP_SOLVER_MAX_CONSTRAINTS];       /* 1 when it was met by fixing features exactly */
    int met[CGP_SOLVER_MAX_CONSTRAINTS];         /* 1 when active and |C_i| <= tolerance (timelines: 1) */
    double requested[CGP_SOLVER_MAX_CONSTRAINTS];/* |C_i| at the GP mean y = U: the change it asked for */
} cgp_solve_report;

typedef struct cgp_solver cgp_solver;
typedef struct cgp_constraints cgp_constraints;

/* The defaults above, with the guard set. Never fails. */
CGP_API cgp_solver_opts cgp_solver_opts_default(void);
/* The defaults above (weight 1, every frame, kind-default tolerance and scale), with the guard set. */
CGP_API cgp_constraint_params cgp_constraint_params_default(void);

/* Creates a solver for a face with d features and n_markers markers.
 * decode_offset: 3*n_markers values; decode_jacobian: (3*n_markers) x d row-major, so that
 * markers.reshape(-1) = offset + J y. The solver exploits J's sparsity: each marker uses only its non-zero
 * columns (for a region model, the features of its own region).
 * feature_label: d values, CGP_LABEL_SPEECH or CGP_LABEL_EXPRESSION. feature_region: d values in
 * [0, n_regions); marker_region: n_markers values in [0, n_regions). Arrays are copied. opts may be NULL.
 * Thread-safety: the returned solver is immutable; solve calls on it may run from many threads at once. */
CGP_API cgp_status cgp_solver_create(size_t d, size_t n_markers, const double *decode_offset,
                                     const double *decode_jacobian, const int *feature_label,
                                     const int *feature_region, const int *marker_region, size_t n_regions,
                                     const cgp_solver_opts *opts, cgp_solver **out, cgp_error *err);
/* Frees a solver (NULL is fine). */
CGP_API void cgp_solver_destroy(cgp_solver *solver);

/* Creates an empty constraint list. allocator may be NULL (malloc/free). Not thread-safe to modify; a list
 * that is no longer modified may be read by many solve calls at once. */
CGP_API cgp_status cgp_constraints_create(const cgp_allocator *allocator, cgp_constraints **out,
                                          cgp_error *err);
CGP_API void cgp_constraints_destroy(cgp_constraints *constraints);
/* The number of constraints in the list (0 for NULL). */
CGP_API size_t cgp_constraints_count(const cgp_constraints *constraints);

/* Each add call validates its arguments (weight >= 0 and finite, 0 <= frame_begin < frame_end, finite
 * targets, ...) and appends one constraint, or returns an error and leaves the list unchanged. Marker and
 * region indices are checked against the solver at solve time. At most CGP_SOLVER_MAX_CONSTRAINTS. */
CGP_API cgp_status cgp_constraints_add_keep_speech(cgp_constraints *c, const cgp_constraint_params *params,
                                                   cgp_error *err);
CGP_API cgp_status cgp_constraints_add_keep_expression(cgp_constraints *c,
                                                       const cgp_constraint_params *params, cgp_error *err);
/* KeepSpeech or KeepExpression (kind) holding its features at x + offset instead of x: C = y_s - (x_s + o_s).
 * The input's motion on those features is kept exactly and shifted by a constant, e.g. the style's mean edit
 * on them (cgp_gp_mean_edit of the style's GP), so a change of mood moves the lips' rest pose without touching the lip-sync.
 * offset: n_features values, one per feature (only the held ones are read); n_features must equal the
 * solver's d (checked at solve time). When several active constraints hold a feature that is fixed exactly,
 * the last in the list sets its value. */
CGP_API cgp_status cgp_constraints_add_keep_offset(cgp_constraints *c, cgp_constraint_kind kind,
                                                  const double *offset, size_t n_features,
                                                  const cgp_constraint_params *params, cgp_error *err);
/* allowed: n_regions flags; the features of regions with allowed[r] == 0 keep their input values. */
CGP_API cgp_status cgp_constraints_add_regions(cgp_constraints *c, const int *allowed, size_t n_regions,
                                               const cgp_constraint_params *params, cgp_error *err);
/* The edit acts on frames [start, end) only, blended in over the first `ease` frames and out over the
 * last `ease` (smoothstep of min(1, (f - start + 1) / (ease + 1), (end - f) / (ease + 1))). Several
 * timelines: the blend is their maximum (union of the ranges). 0 <= start < end, ease >= 0. */
CGP_API cgp_status cgp_constraints_add_timeline(cgp_constraints *c, int64_t start, int64_t end, int64_t ease,
                                                cgp_error *err);
/* Distance between markers a != b: target = value (ABSOLUTE, value >= 0) or value * the input frame's
 * distance (RELATIVE, value >= 0). */
CGP_API cgp_status cgp_constraints_add_marker_distance(cgp_constraints *c, size_t a, size_t b, double value,
                                                       cgp_distance_mode mode,
                                                       const cgp_constraint_params *params, cgp_error *err);
/* Position of a marker: target holds 3 values (x, y, z). */
CGP_API cgp_status cgp_constraints_add_marker_position(cgp_constraints *c, size_t marker,
                                                       const double *target,
                                                       const cgp_constraint_params *params, cgp_error *err);
/* Trajectory of a marker over frames [start, start + count): targets is count x 3 row-major. The frame
 * range of params must be left at its default (the trajectory sets its own). */
CGP_API cgp_status cgp_constraints_add_marker_trajectory(cgp_constraints *c, size_t marker, int64_t start,
                                                         size_t count, const double *targets,
                                                         const cgp_constraint_params *params,
                                                         cgp_error *err);

/* Solves Eq. 6 for one frame. U: d (GP mean), V > 0 (GP variance), x: d (input features), y_out: d.
 * frame < 0: no frame index (see above). report_out may be NULL. With no active constraint y_out = U
 * exactly. Errors: bad input (CGP_ERR_INVALID_ARG / CGP_ERR_NONFINITE), contradictory hard constraints
 * (CGP_ERR_INVALID_ARG), an nlopt failure (CGP_ERR_NO_CONVERGENCE). Thread-safe on a const solver and list.
 * Allocates its workspace per call (see cgp_solver_solve_with to avoid that). */
CGP_API cgp_status cgp_solver_solve(const cgp_solver *solver, const cgp_constraints *constraints, int64_t frame,
                                    const double *U, double V, const double *x, double *y_out,
                                    cgp_solve_report *report_out, cgp_error *err);
/* Per-thread scratch for cgp_solver_solve_with: sized for CGP_SOLVER_MAX_CONSTRAINTS, so that solving a frame
 * allocates nothing in libcgp (nlopt still allocates its own work arrays inside SLSQP). One thread at a time. */
typedef struct cgp_solver_scratch cgp_solver_scratch;
CGP_API cgp_status cgp_solver_scratch_create(const cgp_solver *solver, cgp_solver_scratch **out, cgp_error *err);
CGP_API void cgp_solver_scratch_destroy(cgp_solver_scratch *scratch);
/* cgp_solver_solve using `scratch` (created for this solver) instead of allocating a workspace per call; the
 * results are bit-identical to cgp_solver_solve. */
CGP_API cgp_status cgp_solver_solve_with(const cgp_solver *solver, cgp_solver_scratch *scratch,
                                         const cgp_constraints *constraints, int64_t frame, const double *U,
                                         double V, const double *x, double *y_out, cgp_solve_report *report_out,
                                         cgp_error *err);
/* Solves frames 0..frames-1 independently: U, X, Y_out are frames x d, V has frames values, reports_or_NULL
 * has frames entries. Every constraint's frame range must lie inside [0, frames). Uses up to `threads`
 * OpenMP threads (0 = all cores); each thread owns its scratch and nlopt objects, and the results are
 * bit-identical for any thread count. On a per-frame failure the lowest failing frame's error is returned. */
CGP_API cgp_status cgp_solver_solve_sequence(const cgp_solver *solver, const cgp_constraints *constraints,
                                             size_t frames, const double *U, const double *V, const double *X,
                                             double *Y_out, cgp_solve_report *reports_or_NULL, int threads,
                                             cgp_error *err);
/* Progress and cancellation of cgp_solver_solve_sequence (the contract of cgp_progress_fn): with a callback the
 * frames run in blocks of 256 and progress(user, frames done / frames) is called between blocks on the calling
 * thread; a non-zero return stops the call with CGP_ERR_CANCELLED, Y_out untouched (it is written only when
 * every frame succeeded) and reports_or_NULL filled for the finished blocks only. NULL: none (default). Set it
 * before the sequence calls, not while one runs; concurrent sequence calls on one solver share the callback,
 * which must then be thread-safe. */
CGP_API cgp_status cgp_solver_set_progress(cgp_solver *solver, cgp_progress_fn progress, void *user, cgp_error *err);
/* Evaluates Eq. 6 (every active constraint as a penalty, no exact fixing, timelines ignored) at y:
 * value_out = |y-U|^2/(2V) + (d/2) log V + sum_i w_i / (V g_i^2) |C_i(y)|^2 and grad_out (d, may be NULL)
 * its gradient, g_i^2 as above (the squared gradient of C_i at y = U). weights: the Eq. 7 weights w_i, one
 * per constraint of the list (NULL = u_i * P). For tests and external optimisers. */
CGP_API cgp_status cgp_solver_objective(const cgp_solver *solver, const cgp_constraints *constraints,
                                        int64_t frame, const double *U, double V, const double *x,
                                        const double *weights, const double *y, double *value_out,
                                        double *grad_out, cgp_error *err);
/* Eq. 7 with the clamp described above: *w_out = P / (1 - min(q, 1 - 1/cap)) with q = |C~|^2 =
 * normalized_residual_sq >= 0 (Inf allowed: capped), P > 0, cap >= 1. So 0 -> P, -> 1 and beyond -> P*cap. */
CGP_API cgp_status cgp_solver_eq7_weight(double P, double normalized_residual_sq, double cap, double *w_out,
                                         cgp_error *err);
/* @@section solver: end */

/* ================================================================================================ */
/* Linear thin-shell deformer (deformer.c)                                                          */
/* ================================================================================================ */

/* @@section deformer: begin */
/*
 * Linear thin-shell deformation (Botsch & Sorkine's linear variational deformation, as used by Bickel et
 * al. 2008 and by the paper for single-frame editing): the displacements d (n x 3) of a triangle mesh minimise
 *     E(d) = k_s * d^T (-L) d + k_b * d^T L M^-1 L d          (per coordinate)
 * with d fixed at the handle vertices; L is the cotangent Laplacian (rows sum to zero, negative semi-definite),
 * M the lumped mass matrix divided by its mean vertex area (so that the energy, and the deformation, are the
 * same whatever the mesh's length unit: with a bare M, bending would weigh 1/unit^2 against stretching). Boundaries take natural boundary conditions. With A = k_s(-L) + k_b L M^-1 L the
 * free displacements solve A_ff d_f = -A_fc d_c; A_ff is factorised once by CHOLMOD in cgp_deformer_create.
 * Because d is linear in the handle offsets d_c, basis mode precomputes W (n x h) with d = W d_c, so a frame is
 * one n x h times h x 3 product. Output vertices are rest + d; handle vertices are written exactly as given.
 *
 * A deformer is used by one thread at a time (it owns its CHOLMOD workspaces). CHOLMOD's allocations use
 * SuiteSparse's process-global malloc hooks; the opts allocator serves everything else.
 */
typedef struct cgp_deformer cgp_deformer;

typedef enum cgp_deformer_mass {
    CGP_DEFORMER_MASS_BARYCENTRIC = 0, /* one third of each incident triangle's area (default) */
    CGP_DEFORMER_MASS_VORONOI = 1      /* mixed Voronoi areas (Meyer et al. 2003; obtuse triangles split 1/2, 1/4) */
} cgp_deformer_mass;

typedef enum cgp_deformer_mode {
    CGP_DEFORMER_MODE_AUTO = 0,  /* BASIS when n*h*sizeof(element) <= 256 MiB, else SOLVE */
    CGP_DEFORMER_MODE_SOLVE = 1, /* one CHOLMOD solve (3 right-hand sides) per frame */
    CGP_DEFORMER_MODE_BASIS = 2  /* precomputed n x h basis W; a frame is one small product */
} cgp_deformer_mode;

typedef enum cgp_deformer_precision {
    CGP_DEFORMER_FLOAT32 = 0, /* basis stored and multiplied in float32 (default; ~1e-6 relative error) */
    CGP_DEFORMER_FLOAT64 = 1,
    /* basis stored in IEEE half (half float32's memory per frame), multiplied in float32: each vertex offset
     * differs from float32's by at most 2^-11 sum_j |W_ij| |d_j| + h 2^-25 max_j |d_j| (d: handle offsets),
     * i.e. ~5e-4 of the offset; a basis entry beyond 65504 is refused at create */
    CGP_DEFORMER_FLOAT16 = 2
} cgp_deformer_precision;

/* The factorisation of A_ff. libcgp always uses CHOLMOD's simplicial LDL^T (its Cholesky module, LGPL-2.1+):
 * CHOLMOD's supernodal LL^T is its Supernodal module, which is GPL-2+, and libcgp uses no GPL-only code
 * (THIRD-PARTY.md; a test fails if libcgp references, or makes CHOLMOD run, any of it). SUPERNODAL is still
 * accepted, so code written for earlier versions builds and runs unchanged, and gives the same results (the
 * basis agrees with the supernodal one to ~1e-11 relative); cgp_deformer_info.supernodal says what ran
 * (always 0). It is not an error because the choice only ever changed the set-up time, never the result.
 * Cost against the supernodal factor it replaced (bench/compare_factor.py, both builds alternating in one run,
 * 2 busy shared cores, 90 handles; bench/results/licence-factor-2core.txt): basis-mode set-up 1.7-2.0x
 * slower on the 9.4k-vertex ICT face (0.22 s -> 0.38-0.43 s: factorisation 1.7-2.7x, basis solve 1.3-1.9x)
 * and on the 9.8k sample face, 3-5x at 40k vertices (1.0-1.4 s -> 3.4-4.5 s); basis-mode frames unchanged
 * (the same W); solve-mode set-up and frames unchanged up to 20k free vertices (simplicial already), at
 * 40k the factorisation 3x slower and frames the same (0.95-1.02x). */
typedef enum cgp_deformer_factor {
    CGP_DEFORMER_FACTOR_AUTO = 0,       /* simplicial LDL^T (the only factorisation) */
    CGP_DEFORMER_FACTOR_SIMPLICIAL = 1, /* simplicial LDL^T */
    CGP_DEFORMER_FACTOR_SUPERNODAL = 2  /* accepted; runs simplicial LDL^T (see above) */
} cgp_deformer_factor;

typedef struct cgp_deformer_opts {
    uint32_t guard;              /* set by cgp_deformer_opts_default */
    double stretch;              /* k_s >= 0 (default 1) */
    double bend;                 /* k_b >= 0 (default 1); k_s + k_b > 0 */
    int mass;                    /* cgp_deformer_mass */
    int mode;                    /* cgp_deformer_mode */
    int precision;               /* cgp_deformer_precision (basis mode) */
    int factor;                  /* cgp_deformer_factor */
    /* Degenerate triangles: a triangle is degenerate when its area <= 1e-14 * (longest edge)^2 (cotangents
     * would overflow). With degenerate_area_tol < 0 (default -1) a degenerate triangle is an error naming it;
     * with degenerate_area_tol >= 0 every triangle of area <= max(tol, that bound) is dropped and counted
     * (cgp_deformer_dropped_faces). */
    double degenerate_area_tol;
    int threads;                 /* threads for deform / deform_batch and for the basis solve in create
                                  * (0 = all cores); workspaces are made for this many, and threads - 1
                                  * helper threads that sleep between calls */
    const cgp_allocator *allocator; /* NULL = malloc/free */
    cgp_parallel_for parallel_for; /* executor of deform_batch and of the basis solve (zero: libcgp's own) */
} cgp_deformer_opts;

/* Set-up timings of cgp_deformer_create, in seconds, and memory held by the deformer, in bytes. */
typedef struct cgp_deformer_info {
    double laplacian_seconds;    /* validation, L, M and A = k_s(-L) + k_b L M^-1 L */
    double factor_seconds;       /* CHOLMOD analyse + factorise */
    double basis_seconds;        /* the h-RHS solve for W (0 in solve mode) */
    size_t factor_nnz;           /* entries of the Cholesky factor */
    size_t factor_bytes;         /* approximate bytes of the factor held (0 in basis mode: freed) */
    size_t basis_bytes;          /* bytes of W (0 in solve mode) */
    size_t total_bytes;          /* approximate bytes held in all (factor, basis, workspaces, copies) */
    int supernodal;              /* 1 when the factor is supernodal: always 0 (see cgp_deformer_factor) */
} cgp_deformer_info;

/* The defaults listed above, with the guard set. Never fails. */
CGP_API cgp_deformer_opts cgp_deformer_opts_default(void);

/* Builds L, M and A, validates the mesh and factorises A_ff once (and, in basis mode, computes W).
 *   V: n_vertices x 3 rest positions (finite); F: n_faces x 3 vertex indices in [0, n_vertices), no repeated
 *   index within a face; handles: n_handles distinct indices, 1 <= n_handles < n_vertices.
 * Rejected with CGP_ERR_INVALID_ARG and a message naming the culprit: bad counts or indices, repeated
 * handles, degenerate triangles (see opts), non-manifold edges (shared by more than two faces), a connected
 * component (or a vertex in no face) without any handle; NaN/Inf positions give CGP_ERR_NONFINITE.
 * CGP_ERR_NOT_POSDEF if CHOLMOD still finds A_ff not positive definite (badly shaped meshes). The ordering is
 * the better of AMD and METIS in solve mode, AMD in basis mode, where the factor is freed once W is computed.
 * Basis mode solves for W's h columns on up to opts.threads threads (W is bit-identical for any count).
 * opts may be NULL (defaults). On success *out owns everything; free it with cgp_deformer_destroy.
 * Thread-safety: creating deformers from several threads at once is safe (no global state is touched). */
#ifndef CGP_RUNTIME_API /* authoring library only (not in libcgp_runtime) */
CGP_API cgp_status cgp_deformer_create(size_t n_vertices, const double *V, size_t n_faces, const int64_t *F,
                                       size_t n_handles, const int64_t *handles, const cgp_deformer_opts *opts,
                                       cgp_deformer **out, cgp_error *err);
#endif


/* Frees a deformer; NULL is accepted. */
CGP_API void cgp_deformer_destroy(cgp_deformer *d);

/* One frame: handle_positions (n_handles x 3, in the order of `handles`, finite) -> vertices_out
 * (n_vertices x 3). Allocates nothing; in basis mode the calling thread works through the row blocks and the
 * deformer's opts.threads - 1 helper threads take only blocks nobody has started, so a helper the OS has not
 * scheduled never delays the frame (serially for small meshes; never on opts.parallel_for). Whether a frame
 * wakes the helpers at all follows the recent frame times of both ways (beside busy cores one thread is
 * faster), with every 16th frame trying the other way; the bits are the same either way. One thread in
 * solve mode. Basis mode: every output element is one fixed FMA sequence over the handles
 * (AVX2, AVX-512 and the portable path agree bit for bit), so results never depend on threads or batching.
 * Solve mode: cholmod_solve2 on preallocated X/Y/E workspaces. No alignment is required of any buffer. */
CGP_API cgp_status cgp_deformer_deform(cgp_deformer *d, const double *handle_positions, double *vertices_out,
                                       cgp_error *err);
/* The same with float32 inputs and outputs (for game engines); arithmetic as in cgp_deformer_deform. */
CGP_API cgp_status cgp_deformer_deform_f32(cgp_deformer *d, const float *handle_positions, float *vertices_out,
                                           cgp_error *err);

/* `frames` frames at once: H (frames x n_handles x 3) -> out (frames x n_vertices x 3). Threaded with up to
 * `threads` threads (0 = opts.threads, capped at opts.threads' workspaces); results are bit-identical to
 * cgp_deformer_deform frame by frame and for any thread count. Allocates nothing. Basis mode: blocks of 256
 * rows of W stay in cache while all frames pass over them (the whole sequence is one blocked GEMM); solve
 * mode: frames are spread over threads. */
CGP_API cgp_status cgp_deformer_deform_batch(cgp_deformer *d, size_t frames, const double *H, double *out,
                                             int threads, cgp_error *err);
/* float32 in and out; results equal cgp_deformer_deform_f32 frame by frame. */
CGP_API cgp_status cgp_deformer_deform_batch_f32(cgp_deformer *d, size_t frames, const float *H, float *out,
                                                 int threads, cgp_error *err);
/* Progress and cancellation of the batch calls (the contract of cgp_progress_fn): frames run in blocks of 256 and,
 * between blocks, progress(user, frames done / frames) is called on the calling thread; a non-zero return stops
 * the call with CGP_ERR_CANCELLED, the frames of the finished blocks written and every later output frame
 * untouched. The blocks change no result (bit-identical with or without a callback). NULL: none (default).
 * Single-frame calls never call it. The setting stays for later calls until changed. */
CGP_API cgp_status cgp_deformer_set_progress(cgp_deformer *d, cgp_progress_fn progress, void *user, cgp_error *err);

/* Accessors (d must not be NULL). */
CGP_API size_t cgp_deformer_n_vertices(const cgp_deformer *d);
CGP_API size_t cgp_deformer_n_handles(const cgp_deformer *d);
/* The mode in use: CGP_DEFORMER_MODE_SOLVE or CGP_DEFORMER_MODE_BASIS (never AUTO). */
CGP_API int cgp_deformer_mode_in_use(const cgp_deformer *d);
CGP_API int cgp_deformer_precision_in_use(const cgp_deformer *d);
/* Number of triangles dropped as degenerate (see cgp_deformer_opts.degenerate_area_tol). */
CGP_API size_t cgp_deformer_dropped_faces(const cgp_deformer *d);
/* Copies the handle indices (n_handles) into out. */
CGP_API cgp_status cgp_deformer_handles(const cgp_deformer *d, int64_t *out, cgp_error *err);
CGP_API cgp_status cgp_deformer_info_get(const cgp_deformer *d, cgp_deformer_info *info, cgp_error *err);
/* Copies W (n_vertices x n_handles, row-major, float64) into out; CGP_ERR_BAD_STATE in solve mode. */
CGP_API cgp_status cgp_deformer_basis(const cgp_deformer *d, double *out, cgp_error *err);
/* The same as float32 (rounded when the basis is float64). */
CGP_API cgp_status cgp_deformer_basis_f32(const cgp_deformer *d, float *out, cgp_error *err);
/* @@section deformer: end */

/* ================================================================================================ */
/* Style models (style_file.c): paper section 4.2, Fig. 6                                           */
/* ================================================================================================ */

/* @@section style: begin */
/* A learnt editing style, self-contained for an engine: the (augmented) region model, the GP from before to
 * after features (sections 3.4, 3.5.1), the marker count M, the source face's neutral markers (M x 3, what
 * retargeting compares another face with), the marker layout as an opaque JSON string (names, regions,
 * roles; engines may ignore it), the sequence's fps and the options that affect applying it (guard on/off).
 *
 * File: one libcgp container of kind 'STYL' (magic, container version, sections, CRC-32, atomic write; see
 * serial.h) with the sections 'RMOD' (the region model), 'GPRC' (the GP), 'META' (version 1: M, fps,
 * guard flag, source neutral, layout JSON) and, optional, 'NOVL' (version 1: the novelty guard's source
 * frames, scales, radius and fallback; files without it load with no novelty guard). A file of a newer version is refused with
 * CGP_ERR_UNSUPPORTED_VERSION, a damaged or truncated one with CGP_ERR_BAD_FORMAT.
 * A style is immutable after create/load: every accessor and cgp_editor_create may use it from many threads
 * at once. */
typedef struct cgp_style cgp_style;

/* The most source frames a style keeps for its novelty guard (evenly subsampled beyond). */
#define CGP_STYLE_MAX_SOURCE 512

typedef struct cgp_style_opts {
    uint32_t guard;          /* CGP_OPTS_GUARD, set by cgp_style_opts_default() */
    int guard_enabled;       /* non-zero (default 1): editors made from this style shrink the predicted edit as
                              * the GP variance rises (see cgp_editor_opts) */
    const cgp_allocator *allocator; /* NULL = malloc/free; serves the style and the models it holds */
    /* The source performance, for the novelty guard (NULL, the default: none): n_source_frames x d features
     * of the sequence the style was learnt on, encoded with `model`, in frame order at the style's fps. The
     * style keeps at most CGP_STYLE_MAX_SOURCE of them (every k-th), per-feature scales
     * s_j = max(std_j, 0.01 RMS_j std_j), the radius R = the largest distance from a kept frame to its
     * nearest kept frame at least one second away (distances: sqrt(mean_j ((a_j - b_j) / s_j)^2)), and the
     * fallback b = the mean training edit when the edits are nearly constant (|mean|^2 >= 0.9 mean |e_i|^2),
     * else 0. See step 4 of the editor. */
    const double *source_features;
    size_t n_source_frames;
    /* The key frames the style was learnt from (NULL, the default: none): n_key_frames frame indices, strictly
     * increasing and >= 0, and their edited markers (n_key_frames x M x 3, on the source face), copied and
     * saved in the file ('KEYS' section). An editor keeps them exactly when told to (cgp_editor_set_key_frames
     * with cgp_style_key_frames / cgp_style_key_markers), as EditSession.apply does on its own sequence. */
    const int64_t *key_frames;
    const double *key_markers;
    size_t n_key_frames;
    /* The weight-space model of a style learnt on a rig sequence (issue 15; NULL, the default: none): a fitted
     * GP from a frame's input rig weights (K) to its edited weights (K) or their relative edit (the per-shape
     * models), or from a few of its weights to the latent curves of a LOWRANK model (below), copied and saved
     * in the file ('WSPC' section); weight_space, the space an editor's weights path edits in by default
     * (CGP_WEIGHT_SPACE_*; WEIGHTS and BOTH need weight_gp); weight_prior, BOTH's pull toward the GP's
     * prediction (mu > 0, finite; unit-free as cgp_rig_solve_opts.smooth); weight_model, what the GP predicts
     * (CGP_WEIGHT_MODEL_*), with weight_gain_floor (> 0, finite: a weight, e.g. 0.05 of a [0, 1] range) for
     * GAIN. See cgp_editor_set_weight_space. */
    const cgp_gp *weight_gp;
    int weight_space;        /* default CGP_WEIGHT_SPACE_MARKERS */
    double weight_prior;     /* default CGP_WEIGHT_PRIOR_DEFAULT */
    int weight_model;        /* default CGP_WEIGHT_MODEL_ADDITIVE */
    double weight_gain_floor; /* default CGP_WEIGHT_GAIN_FLOOR_DEFAULT */
    /* The LOWRANK models only (NULL / 0 otherwise, the default): the GP reads weight_n_inputs of the K =
     * weight_n_shapes input weights (weight_inputs: strictly increasing indices < K, at most
     * CGP_WEIGHT_MAX_INPUTS) and predicts r = its d_out latent values (at most CGP_WEIGHT_MAX_RANK);
     * weight_loadings (K x r, finite) turns them into the edit of every shape. See CGP_WEIGHT_MODEL_LOWRANK_*
     * and cgp_weight_factor. */
    const uint32_t *weight_inputs;
    size_t weight_n_inputs;
    const double *weight_loadings;
    size_t weight_n_shapes;
} cgp_style_opts;

/* The spaces of the editor's weights path (cgp_editor_set_weight_space; cgp.weight_space in Python):
 * MARKERS: the edited markers solved back to weights by the inverse rig (cold start per frame);
 * WEIGHTS: the style's weight-space GP at the input weights (Eq. 3's mean; CGP_WEIGHT_MODEL_*), clipped to the
 * rig's bounds;
 * BOTH: the edited markers solved toward that prediction (cgp_rig_solve_frame with target = warm = the
 * prediction, smooth = the style's weight_prior). STYLE (-1): the style's own choice. */
#define CGP_WEIGHT_SPACE_STYLE (-1)
#define CGP_WEIGHT_SPACE_MARKERS 0
#define CGP_WEIGHT_SPACE_WEIGHTS 1
#define CGP_WEIGHT_SPACE_BOTH 2
#define CGP_WEIGHT_PRIOR_DEFAULT 1.0
/* What the weight-space GP predicts at input weights w (K), into the edited weights w' (then clipped):
 * ADDITIVE: w' = U(w), the GP's mean with the identity mean function (the edited weights themselves);
 * GAIN: w'_k = w_k + max(|w_k|, f) U_k(w), U the GP's mean of the relative edit (w'_k - w_k) / max(|w_k|, f)
 * (zero mean function: no edit away from the key frames), f = weight_gain_floor: a multiplicative edit where
 * the weight is well away from 0, an additive one of scale f near it (where the ratio is undefined). */
#define CGP_WEIGHT_MODEL_ADDITIVE 0
#define CGP_WEIGHT_MODEL_GAIN 1
#define CGP_WEIGHT_GAIN_FLOOR_DEFAULT 0.05
/* The low-rank models: an animator's edit of K shapes is usually a few shared curves (a constant offset of a
 * group of shapes; the mouth scaled by how far the jaw is open), which 20 key frames can pin down where one GP
 * per shape cannot. The GP (zero mean) maps the weights w[i_1..i_d] of a few input shapes (cgp_style_opts.
 * weight_inputs) to r latent values u, and with the loadings A (K x r):
 * LOWRANK_ADDITIVE: w'_k = w_k + sum_j A_kj u_j(w);
 * LOWRANK_GAIN:     w'_k = w_k + w_k sum_j A_kj u_j(w) (a weight at 0 stays there).
 * The factorisation of the key frames' edits into u and A is cgp_weight_factor's; which inputs, which rank and
 * which kernel are chosen by leave-one-out in Python (cgp.weight_space). */
#define CGP_WEIGHT_MODEL_LOWRANK_ADDITIVE 2
#define CGP_WEIGHT_MODEL_LOWRANK_GAIN 3
#define CGP_WEIGHT_MAX_RANK 4
#define CGP_WEIGHT_MAX_INPUTS 16

/* Defaults as documented on each field. Never fails. */
CGP_API cgp_style_opts cgp_style_opts_default(void);

/* Makes a style from a region model and a fitted GP, copying both (and every other input).
 * Preconditions: model and gp not NULL; gp fitted with d_in == d_out == the model's feature count d;
 * n_markers == the model's marker count M; source_neutral M x 3 finite values; layout_json NULL (stored as
 * "") or a NUL-terminated string (< 64 MiB); fps > 0 and finite. opts NULL = defaults.
 * *out receives the new style (NULL on failure). Errors: INVALID_ARG, NONFINITE, BAD_STATE (unfitted GP),
 * UNINITIALIZED_OPTS, OUT_OF_MEMORY. Reentrant. */
CGP_API cgp_status cgp_style_create(const cgp_region_model *model, const cgp_gp *gp, size_t n_markers,
                                    const double *source_neutral, const char *layout_json, double fps,
                                    const cgp_style_opts *opts, cgp_style **out, cgp_error *err);
/* Frees a style; NULL is fine. */
CGP_API void cgp_style_destroy(cgp_style *style);

/* Writes the style to `path` atomically (temp file + rename: a failed save never damages an existing file).
 * Errors: INVALID_ARG, IO, OUT_OF_MEMORY. Const, thread-safe. */
CGP_API cgp_status cgp_style_save(const cgp_style *style, const char *path, cgp_error *err);
/* Serialises the style to memory: *data (allocated with the style's allocator; free it with
 * cgp_style_free_buffer) and *size hold exactly what cgp_style_save writes. */
CGP_API cgp_status cgp_style_save_memory(const cgp_style *style, unsigned char **data, size_t *size,
                                         cgp_error *err);
/* Frees a buffer from cgp_style_save_memory (NULL is fine). */
CGP_API void cgp_style_free_buffer(const cgp_style *style, unsigned char *data);
/* Loads a style file; allocator NULL = malloc/free. Everything is validated before use (counts against the
 * bytes present, finiteness, shapes agreeing across sections). *out is NULL on failure.
 * Errors: INVALID_ARG (NULL), IO, BAD_FORMAT, UNSUPPORTED_VERSION, OUT_OF_MEMORY. */
CGP_API cgp_status cgp_style_load(const char *path, const cgp_allocator *allocator, cgp_style **out,
                                  cgp_error *err);
/* The same from `size` bytes in memory (e.g. an engine's asset system). */
CGP_API cgp_status cgp_style_load_memory(const void *data, size_t size, const cgp_allocator *allocator,
                                         cgp_style **out, cgp_error *err);

/* Accessors of a style (NULL style: NULL / 0 / NaN). The pointers are valid until cgp_style_destroy; the
 * models are the style's own (do not destroy or modify them).
 * cgp_style_region_model / cgp_style_gp: borrowed views, not copies (cgp_region_model_copy / cgp_gp_copy make
 * one). Lifetime: valid while the style lives; a style is never modified after create/load, so they never
 * change. Threads: only the const functions of their sections may be called on them (encode, decode,
 * predict, ...), from any number of threads at once and concurrently with editors made from the style; the
 * mutators (cgp_region_model_augment, *_set_labels, *_set_metadata, cgp_gp_fit) must not be (the pointers
 * are const: a cast away of const is undefined behaviour). Python: cgp.StyleModel.region_model / .gp. */
CGP_API const cgp_region_model *cgp_style_region_model(const cgp_style *style);
CGP_API const cgp_gp *cgp_style_gp(const cgp_style *style);
CGP_API size_t cgp_style_n_markers(const cgp_style *style);
/* M x 3 row-major. */
CGP_API const double *cgp_style_source_neutral(const cgp_style *style);
/* NUL-terminated; "" when none was given. */
CGP_API const char *cgp_style_layout_json(const cgp_style *style);
CGP_API double cgp_style_fps(const cgp_style *style);
/* 1 when editors made from the style default to the guard (cgp_style_opts.guard_enabled), else 0. */
CGP_API int cgp_style_guard_enabled(const cgp_style *style);
/* Source frames kept for the novelty guard (0: none, e.g. a file written before it; the guard is then the GP
 * variance's alone). */
CGP_API size_t cgp_style_n_source_frames(const cgp_style *style);
/* The style's key frames (cgp_style_opts.key_frames; 0 / NULL when none, e.g. a file written before them):
 * their count, their frame indices (strictly increasing) and their edited markers (count x M x 3, source face).
 * The pointers are valid until cgp_style_destroy. */
CGP_API size_t cgp_style_n_key_frames(const cgp_style *style);
CGP_API const int64_t *cgp_style_key_frames(const cgp_style *style);
CGP_API const double *cgp_style_key_markers(const cgp_style *style);
/* The style's weight-space model (cgp_style_opts.weight_gp; NULL when none, e.g. a file written before it or a
 * style learnt on markers alone), its space (CGP_WEIGHT_SPACE_MARKERS when none), BOTH's prior weight, the
 * parametrisation (CGP_WEIGHT_MODEL_*) and GAIN's floor f. Authoring library only: an engine's editor uses
 * them as saved (cgp_editor_set_weight_space chooses the space), the runtime carries no accessor for them. */
#ifndef CGP_RUNTIME_API
CGP_API const cgp_gp *cgp_style_weight_gp(const cgp_style *style);
CGP_API int cgp_style_weight_space(const cgp_style *style);
CGP_API double cgp_style_weight_prior(const cgp_style *style);
CGP_API int cgp_style_weight_model(const cgp_style *style);
CGP_API double cgp_style_weight_gain_floor(const cgp_style *style);
/* The LOWRANK models' input shapes (*n_out of them; NULL and 0 for the other models) and loadings (*K_out x
 * *rank_out, row-major; NULL for the other models). Valid until cgp_style_destroy. */
CGP_API const uint32_t *cgp_style_weight_inputs(const cgp_style *style, size_t *n_out);
CGP_API const double *cgp_style_weight_loadings(const cgp_style *style, size_t *K_out, size_t *rank_out);
#endif
/* @@section style: end */

/* ================================================================================================ */
/* The engine-facing editor (editor.c): the whole per-frame pipeline of Fig. 1                      */
/* ================================================================================================ */

/* @@section editor: begin */
/* Applies a style to a stream of frames, as cgp.StyleModel.apply does in Python, allocating nothing per
 * frame. Per frame f with input markers m (M x 3):
 *   1. retarget to the style's source face (section 4.2; cgp.retarget documents it): with the target neutral
 *      n_t aligned to the source neutral n_s by a similarity (R, s, t; Umeyama's fit, 3x3 SVD by one-sided Jacobi in portable C) and
 *      per-region scales k_r (RMS radius on the source neutral over that on the aligned target neutral),
 *      source = n_s + k_r s R (m - n_t). Identity when the target neutral is NULL or equal to n_s.
 *   2. x = encode(source) (region PCA+ICA features, section 3.2);
 *   3. U, V = the GP's mean and latent variance at x (Eq. 3); confidence c = clip(1 - V / theta2, 0, 1);
 *   4. guard (when enabled): U = x + b + g(c~) (U - x - b) with the smoothstep g(c) = c^2 (3 - 2c), where
 *      c~ = min(c, c_n) and, for a style with a source performance (cgp_style_opts.source_features), the
 *      novelty confidence c_n = exp(-max(0, dist - R)^2 / (2 R^2)), dist the distance from x to the nearest
 *      source frame, and b its fallback: a frame unlike anything the style was learnt on keeps only the
 *      style's constant part (b), not a GP extrapolation; without a source performance c_n = 1, b = 0;
 *   5. with constraints: y = argmin of Eq. 6 (cgp_solver_solve_with; Eq. 7 weights), else y = U;
 *   6. delta = J (y - x) (the decode Jacobian: decode(y) - decode(x), so detail outside the basis is kept);
 *   7. back to the target face: delta_t = R^T delta / (s k_r); markers_out = m + delta_t;
 *      7b. on a key frame (cgp_editor_set_key_frames): markers_out = that key's markers, exactly;
 *   8. with a rest mesh: vertices_out = the linear thin-shell deformation of the rest mesh with its handle
 *      vertices (one per marker) at markers_out (cgp_deformer basis mode).
 * An editor is used by one thread at a time; cgp_editor_edit_sequence threads internally. Results of
 * edit_sequence equal edit_frame frame by frame, bit for bit, for any thread count. */
typedef struct cgp_editor cgp_editor;

typedef enum cgp_vertex_type {
    CGP_VERTEX_F64 = 0, /* vertices_out is double* (default) */
    CGP_VERTEX_F32 = 1  /* vertices_out is float* (game engines) */
} cgp_vertex_type;

typedef struct cgp_editor_opts {
    uint32_t guard;               /* CGP_OPTS_GUARD, set by cgp_editor_opts_default() */
    int use_guard;                /* -1 (default): the style's guard_enabled; 0: off; 1: on */
    cgp_solver_opts solver;       /* options of the constraint solver (cgp_solver_opts_default()) */
    double stretch;               /* deformer k_s >= 0 (default 1) */
    double bend;                  /* deformer k_b >= 0 (default 1) */
    int deformer_mode;            /* cgp_deformer_mode (default CGP_DEFORMER_MODE_BASIS) */
    int deformer_precision;       /* cgp_deformer_precision (default CGP_DEFORMER_FLOAT32, as cgp.ThinShellDeformer) */
    int vertex_type;              /* cgp_vertex_type of vertices_out (default CGP_VERTEX_F64) */
    int threads;                  /* threads of cgp_editor_edit_sequence (0 = all cores); per-thread scratch is
                                   * made for this many at create */
    const cgp_allocator *allocator; /* NULL = malloc/free; serves the editor, its deformer and (unless
                                     * solver.allocator is set) its solver */
    cgp_parallel_for parallel_for; /* executor of the sequence calls, also given to the deformer (zero: libcgp's) */
} cgp_editor_opts;

/* Per-frame facts (optional output). */
typedef struct cgp_editor_report {
    double confidence;        /* c above */
    double guard_factor;      /* g(c~) applied (1 when the guard is off) */
    double variance;          /* V(x) */
    cgp_solve_report solve;   /* the solver's report (method NONE and zeros without constraints) */
    double novelty;           /* c_n of step 4 (1 without a source performance or with the guard off) */
} cgp_editor_report;

/* Defaults as documented on each field. Never fails. */
CGP_API cgp_editor_opts cgp_editor_opts_default(void);

/* Makes an editor for `style` (which must outlive the editor).
 *   rest mesh (optional): n_vertices x 3 rest positions V, n_faces x 3 faces F, and marker_vertices (M
 *   entries, distinct, in [0, n_vertices)): the handle vertex of each marker. All NULL / 0 for markers only.
 *   target_neutral: M x 3 neutral markers of the face being edited; NULL = the style's own face (identity).
 * Precomputes everything a frame needs (solver, per-thread solver scratch, retarget, deformer basis), so
 * that frames allocate nothing. Errors: INVALID_ARG, NONFINITE, UNINITIALIZED_OPTS, OUT_OF_MEMORY, and the
 * deformer's (bad mesh). */
CGP_API cgp_status cgp_editor_create(const cgp_style *style, size_t n_vertices, const double *V, size_t n_faces,
                                     const int64_t *F, const int64_t *marker_vertices,
                                     const double *target_neutral, const cgp_editor_opts *opts,
                                     cgp_editor **out, cgp_error *err);
/* Frees an editor; NULL is fine. */
CGP_API void cgp_editor_destroy(cgp_editor *editor);

/* Sets the constraints applied to every later frame (NULL or an empty list: none), built with the
 * cgp_constraints_* calls. The list is validated against the style (marker and region indices, by one solve
 * at the mean face) and BORROWED, not copied: it must stay alive and unmodified until the editor is
 * destroyed or another list is set. On failure the previous constraints stay. Frame ranges refer to the
 * frame indices passed to edit_frame / edit_sequence. Allocates nothing (the solver scratch made at create
 * is sized for CGP_SOLVER_MAX_CONSTRAINTS). */
CGP_API cgp_status cgp_editor_set_constraints(cgp_editor *editor, const cgp_constraints *constraints,
                                              cgp_error *err);

/* Progress and cancellation of the sequence calls (cgp_editor_edit_sequence and the weights path): frames run
 * in blocks of 256 and, between blocks, progress(user, frames done / frames) is called on the calling thread;
 * a non-zero return stops the call with CGP_ERR_CANCELLED (its outputs are then unspecified); the weights path
 * with the rig's smooth > 0 also asks between the blocks of its two rig passes, each pass a third of the
 * fraction (work done / total, every frame counted once per pass), and with vertices_out the mesh step (step 8)
 * is one more such pass, asked between its blocks too. NULL: none
 * (default). The callback never runs concurrently with itself and costs nothing per frame. The setting stays
 * for later calls until changed. From inside the callback the editor's non-const calls (the setters, the frame
 * and sequence calls) return CGP_ERR_BAD_STATE and change nothing; cgp_editor_destroy must not be called. */
CGP_API cgp_status cgp_editor_set_progress(cgp_editor *editor, cgp_progress_fn progress, void *user,
                                           cgp_error *err);

/* Key frames kept exactly (step 7b, after step 7): on a frame whose index is one of frames[0..n), markers_out is
 * key_markers of that key (M x 3, the target face's coordinates) bit for bit, and the mesh (step 8) follows it;
 * confidence and report stay those of steps 1-7. frames strictly increasing and >= 0; key_markers n x M x 3
 * finite. Both arrays are BORROWED (they must outlive the editor or the next call), so an engine passes the
 * style's own (cgp_style_n_key_frames, cgp_style_key_frames, cgp_style_key_markers) when the editor runs on
 * the style's own face and sequence. n = 0 (arrays may be NULL): none (the default). Allocates nothing; on
 * failure the previous key frames stay. Errors: INVALID_ARG (also a key marker farther than 100 face sizes
 * from the face: cgp_check_edits), NONFINITE. */
CGP_API cgp_status cgp_editor_set_key_frames(cgp_editor *editor, size_t n, const int64_t *frames,
                                             const double *key_markers, cgp_error *err);

/* The check every edit passes (key frames here, a style's key frames in cgp_style_create and its file, and
 * an authoring tool's edits through this function before it records them): an edited marker may lie at most
 * 100 times the face's size (the diagonal of the bounding box of the face's markers) from that box, so a drag
 * of 3e9 (a typo, a unit mistaken twice) is refused rather than learnt. The face is the editor's target
 * neutral (the style's source neutral for an identity editor) for cgp_editor_set_key_frames and the style's
 * neutral for its keys. A face of size 0 (all markers at one point) refuses nothing. */
#ifndef CGP_RUNTIME_API /* authoring library only (not in libcgp_runtime) */
/* face: n_markers x 3 (e.g. the edited frame's own markers); edited: n_edits x n_markers x 3; frames: the
 * n_edits frame numbers named by the message (NULL: 0, 1, ...). Errors: INVALID_ARG "frame F, marker i is D
 * from the face, more than 100 times its size (S, ...)", NONFINITE. Reentrant; allocates nothing. */
CGP_API cgp_status cgp_check_edits(size_t n_markers, const double *face, size_t n_edits, const int64_t *frames,
                                   const double *edited, cgp_error *err);
#endif

/* One frame, steps 1-8 above. frame: the frame index (for constraints with a frame range and timelines;
 * < 0: none). markers_in, markers_out: M x 3 (may be the same buffer); vertices_out: n_vertices x 3 of
 * opts.vertex_type, or NULL to skip the mesh (must be NULL without a rest mesh); confidence_out and
 * report_out may be NULL. Allocates nothing in libcgp as long as the style's GP has N + d <= 1024 (training
 * frames + features; above that cgp_gp_predict allocates its scratch per call), and nlopt allocates inside
 * SLSQP when that solver method runs (the default LM does not).
 * On error the outputs are unspecified and the editor is unchanged. */
CGP_API cgp_status cgp_editor_edit_frame(cgp_editor *editor, int64_t frame, const double *markers_in,
                                         double *markers_out, void *vertices_out, double *confidence_out,
                                         cgp_editor_report *report_out, cgp_error *err);

/* `frames` frames at once: markers_in / markers_out frames x M x 3, vertices_out NULL or frames x n_vertices x
 * 3, confidence_out NULL or `frames` values, reports_out NULL or `frames` entries; frame i has index
 * first_frame + i (first_frame >= 0). Threaded over frames with up to `threads` threads (0 = opts.threads,
 * capped at it); bit-identical to edit_frame frame by frame. On a per-frame failure the lowest failing
 * frame's error is returned (its message starts with "frame N:"). Allocates nothing in libcgp (nlopt still
 * allocates inside SLSQP when opts.solver.method is SLSQP or HARD; the default LM does not use nlopt). */
CGP_API cgp_status cgp_editor_edit_sequence(cgp_editor *editor, int64_t first_frame, size_t frames,
                                            const double *markers_in, double *markers_out, void *vertices_out,
                                            double *confidence_out, cgp_editor_report *reports_out, int threads,
                                            cgp_error *err);

/* Accessors (NULL editor: 0). */
CGP_API size_t cgp_editor_n_markers(const cgp_editor *editor);
CGP_API size_t cgp_editor_n_vertices(const cgp_editor *editor);
CGP_API int cgp_editor_guard_in_use(const cgp_editor *editor);
/* The retarget in use: rotation (3x3 row-major, target -> source), scale s and per-marker k (M). Any output
 * may be NULL. */
CGP_API cgp_status cgp_editor_retarget(const cgp_editor *editor, double *rotation, double *scale,
                                       double *marker_scale, cgp_error *err);

/* Umeyama's similarity fit (the retarget's step 1): R (3x3 row-major), s, t minimising
 * sum_i |s R src_i + t - dst_i|^2 over n >= 3 points (n x 3 each). Errors: INVALID_ARG (n < 3, coincident
 * source points), NONFINITE. Reentrant; allocates nothing. */
CGP_API cgp_status cgp_similarity_fit(size_t n, const double *src, const double *dst, double *rotation,
                                      double *scale, double *translation, cgp_error *err);
/* The rigid fit (Kabsch; head stabilisation): R (3x3 row-major, a proper rotation), t minimising
 * sum_i |R src_i + t - dst_i|^2 over n >= 3 points (n x 3 each); the similarity fit with s = 1 (the same
 * rotation). Coincident source points give a valid rotation and t = mean(dst) - R mean(src). Errors:
 * INVALID_ARG (n < 3, NULL), NONFINITE. Reentrant; allocates nothing. */
CGP_API cgp_status cgp_rigid_fit(size_t n, const double *src, const double *dst, double *rotation,
                                 double *translation, cgp_error *err);
/* @@section editor: end */

/* ================================================================================================ */
/* The inverse rig (rig.c): blendshape weights from markers                                         */
/* ================================================================================================ */

/* @@section rig: begin */
/* A linear blendshape rig seen at its markers: markers(w) = n + sum_k w_k D_k, with K shapes, M markers,
 * the neutral markers n (M x 3) and the marker-space deltas D_k (M x 3 each), per-shape bounds
 * lower_k <= w_k <= upper_k (default [0, 1]). Per frame with markers m, cgp_rig_solve_frame returns
 *     w* = argmin_{lower <= w <= upper}  1/2 |D w - (m - n)|^2 + 1/2 mu s |w - t|^2 + lambda s sum_k w_k
 *                                        + 1/2 rho s sum_{k dependent} w_k^2
 * with s = trace(D^T D) / K (the rig's own scale, length^2: every weight of the objective is unit-free),
 * mu = opts.smooth and t a target (the previous frame's weights for temporal smoothness), lambda =
 * opts.sparsity (the L1 norm, linear because the weights are bounded below by >= 0; sparsity > 0 on a rig
 * with a negative lower bound is refused), and rho = the rig's regularisation: 0 unless shapes are linearly
 * dependent at the markers, then CGP_RIG_RIDGE, on the dependent shapes only (cgp_rig_dependent: each lies in
 * the span of the shapes before it). The answer is then the unique minimiser of the regularised problem: a
 * dependent shape takes only the weight the earlier shapes cannot (a copy of an earlier shape gets ~0), and
 * the weights of a rig without dependent shapes are the exact bounded least-squares solution.
 * Method: active sets on the K x K normal equations, the free weights solved by an updated Cholesky factor
 * of their block, within a bounded number of rounds. On a rig well-conditioned at the markers, a solve first
 * runs a primal-dual active-set phase (at most 6 rounds: every free shape whose block minimiser leaves its
 * bounds is fixed, every bound shape with a wrong-signed multiplier freed, at once) unless it starts cold
 * from every shape free (no warm weights, smooth 0, no shape with equal bounds: each frame on its own, as the
 * editor's markers path). If the phase does not converge, or does not run, an exact primal active-set method
 * solves from the frame's start (a step blocked by a bound fixes that shape; the shapes violating KKT are
 * released together, falling back to the most violating one when one of them cannot move inward). Both
 * end at the KKT point: free weights at the minimiser of their block, the gradient g = H w - c >= 0 at lower
 * bounds and <= 0 at upper bounds (to a tolerance relative to the problem's own scale).
 * A rig is immutable after create: every call on a const cgp_rig* may run from many threads at once, each
 * with its own cgp_rig_scratch for the per-frame solve. */
typedef struct cgp_rig cgp_rig;
typedef struct cgp_rig_scratch cgp_rig_scratch;

/* The relative Tikhonov weight rho used when shapes are linearly dependent at the markers. */
#define CGP_RIG_RIDGE 1e-9
/* A shape is dependent when its squared distance from the span of the shapes before it is below this
 * fraction of its own squared norm (a relative, unit-free threshold). */
#define CGP_RIG_DEPENDENT_TOL 1e-10
/* Frames per chunk of cgp_rig_solve_sequence: each chunk is solved in order (warm starts from the frame
 * before), chunks in parallel; the chunking does not depend on the thread count. */
#define CGP_RIG_CHUNK 64

typedef struct cgp_rig_opts {
    uint32_t guard;                 /* CGP_OPTS_GUARD, set by cgp_rig_opts_default() */
    int threads;                    /* default threads of cgp_rig_solve_sequence (0 = all cores) */
    const cgp_allocator *allocator; /* NULL = malloc/free */
    cgp_parallel_for parallel_for;  /* executor of cgp_rig_solve_sequence (zero: threads started per call) */
} cgp_rig_opts;

typedef struct cgp_rig_solve_opts {
    uint32_t guard;     /* CGP_OPTS_GUARD, set by cgp_rig_solve_opts_default() */
    double smooth;      /* mu >= 0 (default 0): pull toward the target weights */
    double sparsity;    /* lambda >= 0 (default 0): L1 on the weights */
    int max_iterations; /* active-set rounds per frame (0 = default 20 K + 100) */
} cgp_rig_solve_opts;

/* Per-frame facts (optional output). */
typedef struct cgp_rig_report {
    double residual;  /* RMS marker residual sqrt(|D w - (m - n)|^2 / M), in the markers' units */
    int iterations;   /* active-set rounds */
    int n_free;       /* weights strictly inside their bounds */
    int n_lower;      /* weights at their lower bound */
    int n_upper;      /* weights at their upper bound */
} cgp_rig_report;

/* Defaults as documented on each field. Never fail. */
CGP_API cgp_rig_opts cgp_rig_opts_default(void);
CGP_API cgp_rig_solve_opts cgp_rig_solve_opts_default(void);

/* Makes a rig from K >= 1 shapes at M >= 1 markers: deltas K x M x 3 (shape k's marker offsets from the
 * neutral, contiguous per shape), neutral M x 3, lower / upper K bounds each (NULL: 0 / 1; lower_k <=
 * upper_k, finite). Copies everything; finds the dependent shapes (cgp_rig_dependent). Errors: INVALID_ARG
 * (sizes, NULLs, bounds, no shape moving any marker), NONFINITE, UNINITIALIZED_OPTS, OUT_OF_MEMORY. */
CGP_API cgp_status cgp_rig_create(size_t n_shapes, size_t n_markers, const double *deltas, const double *neutral,
                                  const double *lower, const double *upper, const cgp_rig_opts *opts,
                                  cgp_rig **out, cgp_error *err);
CGP_API void cgp_rig_destroy(cgp_rig *rig);

/* Accessors (NULL rig: 0). */
CGP_API size_t cgp_rig_n_shapes(const cgp_rig *rig);
CGP_API size_t cgp_rig_n_markers(const cgp_rig *rig);
/* The Tikhonov weight in use (rho above: 0 or CGP_RIG_RIDGE) and the scale s. */
CGP_API double cgp_rig_regularisation(const cgp_rig *rig);
CGP_API double cgp_rig_scale(const cgp_rig *rig);
/* The dependent shapes (each lies in the span of the shapes before it at the markers, or moves no marker):
 * writes up to `capacity` indices (ascending) into `indices` (may be NULL with capacity 0) and returns how
 * many there are. */
CGP_API size_t cgp_rig_dependent(const cgp_rig *rig, size_t *indices, size_t capacity);

/* Per-thread workspace of cgp_rig_solve_frame (O(K^2 + M) doubles, from the rig's allocator). */
CGP_API cgp_status cgp_rig_scratch_create(const cgp_rig *rig, cgp_rig_scratch **out, cgp_error *err);
CGP_API void cgp_rig_scratch_destroy(cgp_rig_scratch *scratch);

/* The forward rig at the markers: markers_out (frames x M x 3) = n + sum_k w_k D_k for weights
 * (frames x K). Reentrant; allocates nothing. Errors: INVALID_ARG, NONFINITE. */
CGP_API cgp_status cgp_rig_markers(const cgp_rig *rig, size_t frames, const double *weights, double *markers_out,
                                   cgp_error *err);

/* One frame: markers M x 3 -> weights_out K. warm: K weights to start from (clipped into the bounds), e.g.
 * the previous frame's; the scratch then also reuses that frame's factorisation, so the last bits of the
 * answer may depend on what the scratch solved before. NULL: a cold start (every shape free at its bound
 * nearest 0, stepping toward the unconstrained minimiser; history-independent). target: K weights of the
 * smoothness term (NULL: no smoothness term); opts NULL = defaults; report may be NULL. `scratch` must come
 * from this rig. Allocates nothing.
 * Errors: INVALID_ARG, NONFINITE, UNINITIALIZED_OPTS, NO_CONVERGENCE (the round limit; not expected). */
CGP_API cgp_status cgp_rig_solve_frame(const cgp_rig *rig, cgp_rig_scratch *scratch, const double *markers,
                                       const double *warm, const double *target, const cgp_rig_solve_opts *opts,
                                       double *weights_out, cgp_rig_report *report, cgp_error *err);

/* `frames` frames: markers frames x M x 3 -> weights_out frames x K (reports NULL or `frames` entries).
 * Frames are solved in chunks of CGP_RIG_CHUNK in order, each frame warm-started from the one before in its
 * chunk, chunks threaded with up to `threads` threads (0 = opts.threads of create): the result is
 * bit-identical for any thread count. With smooth > 0 a second pass solves every frame again with the
 * target t_f = the mean of its neighbours' first-pass weights (one neighbour at the ends), so the
 * smoothing is symmetric in time and still thread-independent. Allocates per call (one scratch per thread,
 * and frames x K with smooth > 0), never per frame. On a failure the lowest failing frame's error is
 * returned ("frame N: ..."). */
CGP_API cgp_status cgp_rig_solve_sequence(const cgp_rig *rig, size_t frames, const double *markers,
                                          const cgp_rig_solve_opts *opts, double *weights_out,
                                          cgp_rig_report *reports, int threads, cgp_error *err);
/* Progress and cancellation of cgp_rig_solve_sequence and cgp_rig_solve_sequence_toward (the contract of cgp_progress_fn): frames run
 * in blocks of 256 (4 chunks) and progress(user, frames done / frames) is called between blocks on the calling
 * thread; with smooth > 0 both passes count (done / 2 frames). A non-zero return stops the call with
 * CGP_ERR_CANCELLED: weights_out and reports hold the frames of the final pass's finished blocks, every later
 * frame untouched (with smooth > 0, a cancel during the first pass leaves them all untouched). The blocks change
 * no result (chunks are independent). NULL: none (default). Not used by the editor's weights path (which has
 * cgp_editor_set_progress). Set it before the sequence calls, not while one runs. */
CGP_API cgp_status cgp_rig_set_progress(cgp_rig *rig, cgp_progress_fn progress, void *user, cgp_error *err);

/* The weights-space edit's solve (issue 15): frame f's weights from markers f pulled toward prior_f (frames x
 * K, e.g. a weight-space GP's prediction): the objective above with target t = prior_f and mu = opts.smooth
 * (opts.smooth = 0: the plain bounded least squares), each frame warm-started from its prior. The markers fix
 * the directions the rig's shapes resolve at the markers and the prior the rest (shapes the markers barely
 * tell apart). Chunked and threaded as cgp_rig_solve_sequence, bit-identical for any thread count; frames do
 * not depend on each other. Allocates per call (one scratch per thread), never per frame. */
#ifndef CGP_RUNTIME_API /* authoring library only (the leave-one-out choice of the space; an engine's editor
                        * solves BOTH per frame) */
CGP_API cgp_status cgp_rig_solve_sequence_toward(const cgp_rig *rig, size_t frames, const double *markers,
                                                 const double *prior, const cgp_rig_solve_opts *opts,
                                                 double *weights_out, cgp_rig_report *reports, int threads,
                                                 cgp_error *err);

/* The low-rank models' factorisation (CGP_WEIGHT_MODEL_LOWRANK_*; weight_model.c): the n key frames' edits
 * D = weights_edited - weights_in (n x K each) as D ~ P o (U A^T), P = 1 (LOWRANK_ADDITIVE) or weights_in
 * (LOWRANK_GAIN), U (n x rank: the latent values a GP then learns from the input weights) and A (K x rank, each
 * column scaled so that its largest |entry| is 1 and positive), by alternating least squares (at most 200
 * rounds, from the leading singular vectors of D). An edited weight at its bound (lower / upper: K values
 * each, or NULL for [0, 1]) after a change is censored, not observed: the edit wanted at least that much (a
 * clipped key frame would otherwise bend the learnt curve). determined_out (n, may be NULL): 1 where a key
 * frame's latent values are pinned by observed entries, 0 where nothing observed depends on them (e.g. every
 * loaded shape censored or, for LOWRANK_GAIN, at 0); such rows of U are 0 and should not train the GP.
 * 1 <= rank <= CGP_WEIGHT_MAX_RANK, rank <= min(n, K); all inputs finite. Allocates per call. */
CGP_API cgp_status cgp_weight_factor(size_t n, size_t K, const double *weights_in, const double *weights_edited,
                                     const double *lower, const double *upper, int model, size_t rank,
                                     double *latent_out, double *loadings_out, unsigned char *determined_out,
                                     cgp_error *err);
#endif

/* The editor's weights path: for an engine whose face is driven by morph-target weights. With a rig set, a
 * frame's weights (K) go through the rig to markers (cgp_rig_markers), through the editor's steps 1-8, and
 * the edited markers are solved back to weights (cgp_rig_solve_frame with opts' sparsity and smooth).
 * edit_sequence_weights solves the edited markers of the whole sequence as cgp_rig_solve_sequence does, and
 * equals it bit for bit for any thread count: chunks of CGP_RIG_CHUNK frames, each frame warm-started from
 * the one before it in its chunk (a warm start is 3-4x cheaper than a cold one on a real take), and with
 * opts.smooth > 0 a second pass pulling each frame toward its neighbours' weights. edit_frame_weights starts
 * cold, so a frame's answer never depends on the frames edited before it; with opts.smooth = 0 it reaches the
 * same KKT point as the sequence (the first frame of each chunk bit for bit, the others within the solver's
 * KKT tolerance: ~1e-15 on a well-conditioned rig, up to ~1e-9 where a bound is nearly degenerate).
 * edit_frame_weights_from warm-starts from the previous weights the engine passes and, with opts.smooth > 0,
 * pulls the frame toward them.
 * The rig is BORROWED (it must outlive the editor or the next set_rig) and must have the style's M markers
 * in the layout's order; the editor's target_neutral should be the rig's neutral markers. NULL removes it.
 * set_rig allocates the per-thread rig scratch; the frame calls allocate nothing. */
CGP_API cgp_status cgp_editor_set_rig(cgp_editor *editor, const cgp_rig *rig, const cgp_rig_solve_opts *opts,
                                      cgp_error *err);

/* One frame: weights_in (K, any values: not clipped) -> weights_out (K, within the rig's bounds).
 * markers_out (M x 3, the edited markers), vertices_out (as cgp_editor_edit_frame), confidence_out,
 * report_out and rig_report_out (the solve's residual etc.) may each be NULL. BAD_STATE without a rig. */
CGP_API cgp_status cgp_editor_edit_frame_weights(cgp_editor *editor, int64_t frame, const double *weights_in,
                                                 double *weights_out, double *markers_out, void *vertices_out,
                                                 double *confidence_out, cgp_editor_report *report_out,
                                                 cgp_rig_report *rig_report_out, cgp_error *err);

/* The same with the engine's previous output weights_prev (K, finite; NULL = cgp_editor_edit_frame_weights):
 * the solve is warm-started from them (fewer active-set rounds on a smooth take; the scratch keeps its
 * factorisation, so the last bits may depend on the frames solved before) and, with the rig's opts.smooth
 * > 0, pulled toward them (mu s |w - weights_prev|^2 / 2: causal temporal smoothness). Allocates nothing. */
CGP_API cgp_status cgp_editor_edit_frame_weights_from(cgp_editor *editor, int64_t frame, const double *weights_in,
                                                      const double *weights_prev, double *weights_out,
                                                      double *markers_out, void *vertices_out,
                                                      double *confidence_out, cgp_editor_report *report_out,
                                                      cgp_rig_report *rig_report_out, cgp_error *err);

/* `frames` frames: weights_in / weights_out frames x K, markers_out NULL or frames x M x 3, vertices_out NULL
 * or frames x n_vertices x 3 (needs markers_out), confidence_out / reports_out / rig_reports_out NULL or
 * `frames` entries. Threaded as cgp_editor_edit_sequence, by chunks of CGP_RIG_CHUNK frames (each chunk in
 * order on one thread); allocates nothing per frame (with opts.smooth > 0, per call: frames x K first-pass
 * weights, and frames x M x 3 edited markers when markers_out is NULL). */
CGP_API cgp_status cgp_editor_edit_sequence_weights(cgp_editor *editor, int64_t first_frame, size_t frames,
                                                    const double *weights_in, double *weights_out,
                                                    double *markers_out, void *vertices_out, double *confidence_out,
                                                    cgp_editor_report *reports_out, cgp_rig_report *rig_reports_out,
                                                    int threads, cgp_error *err);
/* The space the weights path edits in (CGP_WEIGHT_SPACE_*; STYLE, the default, is the style's own,
 * cgp_style_weight_space). WEIGHTS and BOTH need the style's weight-space GP (else BAD_STATE) with the rig's
 * K shapes (checked here and by set_rig: INVALID_ARG). In those spaces markers_out is still the marker-space
 * edit; weights_prev is only the warm start of MARKERS, and opts.smooth couples frames in MARKERS only (BOTH
 * already pulls each frame toward its own prediction). A frame call is history-independent in every space;
 * a sequence in BOTH equals cgp_rig_solve_sequence_toward of its edited markers and priors (each chunk keeps
 * its factor from frame to frame) bit for bit for any thread count, and its frames reach the frame calls'
 * KKT points. WEIGHTS: frames and sequences agree bit for bit. Allocates nothing. */
CGP_API cgp_status cgp_editor_set_weight_space(cgp_editor *editor, int space, cgp_error *err);
/* The space in use (resolved: never STYLE); -1 for a NULL editor. Authoring library only (an engine has set
 * it, or it is cgp_style_weight_space). */
#ifndef CGP_RUNTIME_API
CGP_API int cgp_editor_weight_space(const cgp_editor *editor);
#endif
/* @@section rig: end */

/* ================================================================================================ */
/* Face files: a rest mesh's precomputed deformer basis, for the engine runtime (face.c)            */
/* ================================================================================================ */

/* @@section face: begin */
/* A face is a rest mesh with one handle vertex per marker and the thin-shell deformer's precomputed basis W
 * (n_vertices x n_markers; cgp_deformer, basis mode): everything an editor needs to produce the mesh of a
 * frame. The authoring library makes one (cgp_face_create factorises the mesh, like cgp_deformer_create)
 * and saves it; the engine runtime (libcgp_runtime), which has no sparse factorisation, loads it from a
 * file or from memory and gives it to cgp_editor_create_face. The file is a versioned container with a
 * CRC-32 (like style files), written atomically after the bytes were loaded back and checked; it records
 * the style layout's JSON and a fingerprint of the mesh (rest positions, handles, a CRC of the triangles)
 * so that a face made for another layout or mesh is refused (cgp_face_check_style, cgp_face_check_mesh).
 * Loading refuses damaged files (CGP_ERR_BAD_FORMAT) and newer ones (CGP_ERR_UNSUPPORTED_VERSION).
 * A face is read-only once made: many editors (on any threads) may share it; cgp_face_deformer's
 * deformer is used by one thread at a time. */
typedef struct cgp_face cgp_face;

#ifndef CGP_RUNTIME_API
/* Authoring library only. The face of a rest mesh (n_vertices x 3 V, n_faces x 3 F, marker_vertices: the
 * n_markers handle vertices, in marker order), for a style whose layout JSON is layout_json (NULL or "":
 * not recorded, not checked). opts: the deformer's (NULL = defaults; mode must be BASIS or AUTO, basis is
 * used; precision float32 or float64). Errors: those of cgp_deformer_create. */
CGP_API cgp_status cgp_face_create(size_t n_vertices, const double *V, size_t n_faces, const int64_t *F,
                                   size_t n_markers, const int64_t *marker_vertices, const char *layout_json,
                                   const cgp_deformer_opts *opts, cgp_face **out, cgp_error *err);
/* Authoring library only: writes the face file (atomically, verified before the rename). */
CGP_API cgp_status cgp_face_save(const cgp_face *face, const char *path, cgp_error *err);
/* Authoring library only: the file's bytes in a buffer freed with cgp_face_free_buffer. */
CGP_API cgp_status cgp_face_save_memory(const cgp_face *face, unsigned char **data, size_t *size, cgp_error *err);
CGP_API void cgp_face_free_buffer(const cgp_face *face, unsigned char *data);
#endif

/* Loads a face file (path) or its bytes (data, size: an engine's own asset package). allocator: NULL =
 * malloc/free. Errors: IO, BAD_FORMAT, UNSUPPORTED_VERSION, OUT_OF_MEMORY, INVALID_ARG. */
CGP_API cgp_status cgp_face_load(const char *path, const cgp_allocator *allocator, cgp_face **out, cgp_error *err);
CGP_API cgp_status cgp_face_load_memory(const void *data, size_t size, const cgp_allocator *allocator,
                                        cgp_face **out, cgp_error *err);
/* Frees a face; NULL is fine. Editors made from it must be destroyed first. */
CGP_API void cgp_face_destroy(cgp_face *face);
/* Accessors (NULL face: 0 / NULL). */
CGP_API size_t cgp_face_n_vertices(const cgp_face *face);
CGP_API size_t cgp_face_n_markers(const cgp_face *face);
CGP_API size_t cgp_face_n_faces(const cgp_face *face);
CGP_API int cgp_face_precision(const cgp_face *face); /* cgp_deformer_precision of W */
CGP_API const char *cgp_face_layout_json(const cgp_face *face);
/* The face's own basis-mode deformer (cgp_deformer_deform* on it: one thread at a time; editors made from
 * the face have their own workspaces and do not use it). */
CGP_API cgp_deformer *cgp_face_deformer(cgp_face *face);
/* CGP_ERR_INVALID_ARG unless the face was made for this style's marker layout: the same marker count and, when
 * both record a layout JSON, the same bytes of its top-level "layout" member (a style's JSON also holds its
 * edited frames and region names, so one face serves every style of the layout); texts without that member,
 * or that are not one well-formed object, are compared whole. Bounded, allocation-free. */
CGP_API cgp_status cgp_face_check_style(const cgp_face *face, const cgp_style *style, cgp_error *err);
/* CGP_ERR_INVALID_ARG unless the face was made from exactly this mesh: rest positions (bit for bit),
 * marker vertices and triangles (by CRC). */
CGP_API cgp_status cgp_face_check_mesh(const cgp_face *face, size_t n_vertices, const double *V, size_t n_faces,
                                       const int64_t *F, const int64_t *marker_vertices, cgp_error *err);

/* An editor whose mesh comes from a face (cgp_editor_create with that rest mesh gives the same results bit
 * for bit when the face was made with the same stretch, bend and precision): checks the face against the
 * style (cgp_face_check_style), then shares its basis (the face must outlive the editor; nothing is
 * factorised). opts.stretch, bend, deformer_mode and deformer_precision are the face's and are ignored.
 * This is how the engine runtime makes an editor with a mesh. */
CGP_API cgp_status cgp_editor_create_face(const cgp_style *style, const cgp_face *face, const double *target_neutral,
                                          const cgp_editor_opts *opts, cgp_editor **out, cgp_error *err);
/* @@section face: end */

#ifdef __cplusplus
}
#endif

#endif /* CGP_H */
