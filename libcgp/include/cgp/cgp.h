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
/*
 * Linear thin-shell deformation (Botsch & Sorkine's linear variational deformation, as used by Bickel et
 * al. 2008 and by the paper for single-frame editing): the displacements d (n x 3) of a triangle mesh minimise
 *     E(d) = k_s * d^T (-L) d + k_b * d^T L M^-1 L d          (per coordinate)
 * with d fixed at the handle vertices; L is the cotangent Laplacian (rows sum to zero, negative semi-definite),
 * M the lumped mass matrix. Boundaries take natural boundary conditions. With A = k_s(-L) + k_b L M^-1 L the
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
    CGP_DEFORMER_FLOAT64 = 1
} cgp_deformer_precision;

typedef enum cgp_deformer_factor {
    CGP_DEFORMER_FACTOR_AUTO = 0,       /* basis mode: supernodal; solve mode: simplicial up to 20000 free
                                         * vertices, supernodal above (chosen by measurement, bench_deformer) */
    CGP_DEFORMER_FACTOR_SIMPLICIAL = 1, /* simplicial LDL^T throughout */
    CGP_DEFORMER_FACTOR_SUPERNODAL = 2  /* supernodal LL^T throughout */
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
    int threads;                 /* threads for deform / deform_batch (0 = all cores); workspaces are made
                                  * for this many (CHOLMOD and OpenBLAS thread themselves in create) */
    const cgp_allocator *allocator; /* NULL = malloc/free */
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
    int supernodal;              /* 1 when the factor is supernodal */
} cgp_deformer_info;

/* Fills *opts with the defaults listed above. opts must not be NULL. */
CGP_API void cgp_deformer_opts_default(cgp_deformer_opts *opts);

/* Builds L, M and A, validates the mesh and factorises A_ff once (and, in basis mode, computes W).
 *   V: n_vertices x 3 rest positions (finite); F: n_faces x 3 vertex indices in [0, n_vertices), no repeated
 *   index within a face; handles: n_handles distinct indices, 1 <= n_handles < n_vertices.
 * Rejected with CGP_ERR_INVALID_ARG and a message naming the culprit: bad counts or indices, repeated
 * handles, degenerate triangles (see opts), non-manifold edges (shared by more than two faces), a connected
 * component (or a vertex in no face) without any handle; NaN/Inf positions give CGP_ERR_NONFINITE.
 * CGP_ERR_NOT_POSDEF if CHOLMOD still finds A_ff not positive definite (badly shaped meshes). The ordering is
 * the better of AMD and METIS in solve mode, AMD in basis mode, where the factor is freed once W is computed.
 * opts may be NULL (defaults). On success *out owns everything; free it with cgp_deformer_destroy.
 * Thread-safety: creating deformers from several threads at once is safe (no global state is touched). */
CGP_API cgp_status cgp_deformer_create(size_t n_vertices, const double *V, size_t n_faces, const int64_t *F,
                                       size_t n_handles, const int64_t *handles, const cgp_deformer_opts *opts,
                                       cgp_deformer **out, cgp_error *err);

/* Frees a deformer; NULL is accepted. */
CGP_API void cgp_deformer_destroy(cgp_deformer *d);

/* One frame: handle_positions (n_handles x 3, in the order of `handles`, finite) -> vertices_out
 * (n_vertices x 3). Allocates nothing; uses up to opts.threads threads in basis mode (serially for small
 * meshes), one in solve mode. Basis mode: every output element is one fixed FMA sequence over the handles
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
 * mode: frames are spread over threads (one thread when the factor is supernodal, whose solves call BLAS). */
CGP_API cgp_status cgp_deformer_deform_batch(cgp_deformer *d, size_t frames, const double *H, double *out,
                                             int threads, cgp_error *err);
/* float32 in and out; results equal cgp_deformer_deform_f32 frame by frame. */
CGP_API cgp_status cgp_deformer_deform_batch_f32(cgp_deformer *d, size_t frames, const float *H, float *out,
                                                 int threads, cgp_error *err);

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

#ifdef __cplusplus
}
#endif

#endif /* CGP_H */
