/*
 * libcgp: style learning and transferring for facial animation editing.
 * Implements Ma, Le, Deng, "Style Learning and Transferring for Facial Animation Editing", SCA 2009.
 *
 * This is the whole public C ABI. Conventions, followed by every module below:
 *  - Every name is prefixed cgp_ (functions, types) or CGP_ (constants).
 *  - Objects are opaque handles made by cgp_<object>_create (or _fit / _load) and freed by
 *    cgp_<object>_destroy, which accepts NULL.
 *  - Options are structs filled by cgp_<object>_opts_default(); a struct that did not come from there is
 *    refused with CGP_ERR_UNINITIALIZED_OPTS (its guard field is checked). Passing NULL means "defaults".
 *  - Every fallible call returns a cgp_status (CGP_OK == 0, errors < 0) and takes an optional last argument
 *    cgp_error* err; when non-NULL it receives the status and a readable message.
 *  - Output buffers are owned by the caller; their required sizes follow from the documented shapes or a
 *    size query. Arrays are dense, row-major, float64 unless stated.
 *  - Input is always validated (NULLs, counts, shape agreement, NaN/Inf, index ranges, handle state) before
 *    any work is done; nothing aborts or exits, and a failed call leaves its handle as it was.
 *  - There is no global mutable state. A handle may be used by one thread at a time; functions documented as
 *    "const" on a fitted handle (predict, encode, decode, ...) may be called from many threads at once.
 *  - Threading: functions taking a thread count use at most that many threads (0 = the number of cores, as
 *    OpenMP reports it). Results never depend on the thread count.
 *  - Memory: an optional cgp_allocator in each opts struct serves that object's allocations. CHOLMOD's own
 *    allocations go through SuiteSparse's process-global hooks, which libcgp does not change.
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

/* The value of the guard field of every opts struct once filled by its *_opts_default(). */
#define CGP_OPTS_GUARD 0x43475031u /* "CGP1" */

/* Progress and cancellation for long calls: return non-zero to stop (the call returns CGP_ERR_CANCELLED). */
typedef int (*cgp_progress_fn)(void *user, double fraction_done);

/* ================================================================================================ */
/* Gaussian process (gp.c): paper sections 3.4 and 3.5.1                                            */
/* ================================================================================================ */

/* @@section gp: begin */
/* @@section gp: end */

/* ================================================================================================ */
/* Region-based PCA + ICA face model (region_model.c): paper section 3.2                            */
/* ================================================================================================ */

/* @@section region_model: begin */
/* @@section region_model: end */

/* ================================================================================================ */
/* Multi-level constraints and the soft-constrained solver (solver.c): paper sections 3.3 and 3.5   */
/* ================================================================================================ */

/* @@section solver: begin */
/* @@section solver: end */

/* ================================================================================================ */
/* Linear thin-shell deformer (deformer.c)                                                          */
/* ================================================================================================ */

/* @@section deformer: begin */
/* @@section deformer: end */

#ifdef __cplusplus
}
#endif

#endif /* CGP_H */
