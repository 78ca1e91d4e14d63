/* Internal helpers shared by the libcgp sources: error reporting, allocation, validation, BLAS/LAPACK. */
#ifndef CGP_INTERNAL_H
#define CGP_INTERNAL_H

#include "cgp/cgp.h"

/* 1 when compiling the engine runtime (libcgp_runtime: C11 and libm only): the authoring code (fits,
 * factorisation, nlopt) is left out of the shared sources with #if !CGP_RUNTIME. */
#ifndef CGP_RUNTIME
#define CGP_RUNTIME 0
#endif

#include <math.h>
#include <stdarg.h>
#include <stdbool.h>
#include <stddef.h>

/* Once-per-asset code (creating and reading handles) in the per-frame sources: built for size (GCC and Clang
 * optimise a cold function for size), which keeps the engine runtime under its 200 KB. The same ISO C
 * arithmetic, so the same results. */
#if defined(__GNUC__)
#define CGP_COLD __attribute__((cold))
#else
#define CGP_COLD
#endif

/* ---- the CPU (threads.c) ---- */
/* The SIMD this CPU and its OS run, CGP_CPU_* bits, from CPUID and XGETBV (the OS saves the YMM / ZMM
 * registers): what libgcc's __builtin_cpu_supports tells, without its CPU-model tables, which cost the engine
 * runtime 4.5 KB. 0 off x86 (or with a compiler without <cpuid.h>). */
#define CGP_CPU_AVX2 1u
#define CGP_CPU_FMA 2u
#define CGP_CPU_AVX512F 4u
#define CGP_CPU_F16C 8u
unsigned cgp_cpu_simd(void);

/* ---- errors (status.c) ---- */

/* Fills err (if non-NULL) with status and a printf-style message; returns status so callers can
 * `return cgp_fail(err, CGP_ERR_INVALID_ARG, "x: expected %d columns", d);`. */
cgp_status cgp_fail(cgp_error *err, cgp_status status, const char *fmt, ...)
#if defined(__GNUC__)
    __attribute__((format(printf, 3, 4)))
#endif
    ;
/* Marks err as CGP_OK with an empty message. */
void cgp_ok(cgp_error *err);

#define CGP_TRY(expr)                                                                                    \
    do {                                                                                                 \
        cgp_status cgp_try_status_ = (expr);                                                             \
        if (cgp_try_status_ != CGP_OK) return cgp_try_status_;                                           \
    } while (0)

/* ---- memory (alloc.c) ---- */

/* Allocation through an optional per-object allocator (NULL or all-NULL fields: malloc/free).
 * cgp_alloc_array checks count*size for overflow. Both return NULL on failure. */
void *cgp_alloc(const cgp_allocator *a, size_t size);
void *cgp_alloc_array(const cgp_allocator *a, size_t count, size_t size);
void *cgp_calloc_array(const cgp_allocator *a, size_t count, size_t size);
void cgp_free(const cgp_allocator *a, void *ptr);
/* Copies an allocator struct, treating NULL as the default allocator. */
cgp_allocator cgp_allocator_or_default(const cgp_allocator *a);

/* ---- validation (validate.c) ---- */

#define CGP_CHECK_NOT_NULL(err, ptr, name)                                                               \
    do {                                                                                                 \
        if ((ptr) == NULL) return cgp_fail((err), CGP_ERR_INVALID_ARG, "%s must not be NULL", (name));   \
    } while (0)

/* CGP_ERR_NONFINITE naming the array and the first bad element when x[0..n) has a NaN or Inf. */
cgp_status cgp_check_finite(const double *x, size_t n, const char *name, cgp_error *err);
cgp_status cgp_check_finite_f(const float *x, size_t n, const char *name, cgp_error *err);
/* The same of rows x items x per values (a take's markers: items M, per 3; a weight track: items K, per 1),
 * a bad value also named by its frame (rows numbered from `first`; none for one row) and item:
 * "weights_in[352] is NaN (frame 6, shape 40)". rows * items * per must not overflow. */
cgp_status cgp_check_finite_rows(const double *x, size_t rows, size_t items, size_t per, int64_t first,
                                 const char *name, const char *item_what, cgp_error *err);
cgp_status cgp_check_finite_rows_f(const float *x, size_t rows, size_t items, size_t per, int64_t first,
                                   const char *name, const char *item_what, cgp_error *err);
/* CGP_ERR_UNINITIALIZED_OPTS unless guard == CGP_OPTS_GUARD. */
cgp_status cgp_check_guard(uint32_t guard, const char *name, cgp_error *err);
/* CGP_ERR_INVALID_ARG unless 0 <= idx[i] < bound for all i. */
cgp_status cgp_check_indices(const int64_t *idx, size_t n, int64_t bound, const char *name, cgp_error *err);
/* CGP_ERR_INVALID_ARG when count * size overflows size_t, or would as bytes of 8-byte values (above
 * SIZE_MAX / 8: no array of it fits an address space); stores the product otherwise. */
cgp_status cgp_check_mul(size_t count, size_t size, size_t *out, const char *what, cgp_error *err);

/* How far from the face an edited marker may lie, in units of the face's size (the diagonal of its markers'
 * bounding box): a drag of 3e9 (a typo, or metres taken for millimetres twice) is refused, any real edit of
 * a face is well inside. Unit-free: the scale is the face's own. */
#define CGP_EDIT_REACH 100.0
/* `bad` (INVALID_ARG for arguments, BAD_FORMAT for a file) as "<what>frame <F>, marker <i> is ..." with the
 * edit's frame frames[k] (k when frames is NULL), when a marker of edits[k] (n_edits x M x 3) lies farther than
 * CGP_EDIT_REACH face sizes from the bounding box of `face` (M x 3). A face of size 0 (one point) has no
 * scale to measure by: nothing is refused. Both arrays finite (checked before). */
cgp_status cgp_check_edit_reach(const double *face, size_t M, const double *edits, size_t n_edits,
                                const int64_t *frames, const char *what, cgp_status bad, cgp_error *err);

/* ---- threads (threads.c) ---- */

/* The number of threads (lanes, workspaces) to use for `tasks` independent tasks when the caller asked for
 * `requested` (0 = the cores this process may use). Always >= 1 and <= max(tasks, 1). */
int cgp_thread_count(int requested, size_t tasks);
/* Online processors (1..1024). */
int cgp_processor_count(void);
/* Monotonic wall-clock seconds (for the timings in info structs). */
double cgp_seconds(void);

/* Work on items [begin, end) as lane `lane` (0 <= lane < lanes): a lane owns its scratch, one call at a time. */
typedef void (*cgp_lane_fn)(void *ctx, int lane, size_t begin, size_t end);

/* A handle's persistent helper threads (lanes 1..helpers; the caller is lane 0), asleep between calls. NULL when
 * helpers < 1, in a build without threads, or when no thread could be started (callers then run serially). */
typedef struct cgp_team cgp_team;
cgp_team *cgp_team_create(const cgp_allocator *a, int helpers);
void cgp_team_free(cgp_team *t);
int cgp_team_size(const cgp_team *t); /* helpers + 1 */

/* THE parallel loop of libcgp: fn over items [0, n) in chunks of `chunk`, claimed dynamically by at most `lanes`
 * lanes. Executor: pf->run when given (lanes are its items, grain 1); else the team when given; else threads
 * started for this call and joined before it returns; in a build without threads, the calling thread. The
 * calling thread always works (lane 0) and helpers only take chunks nobody has started, so a helper the OS has
 * not scheduled never delays the call. Items must not depend on the lane that computes them: the result is then
 * bit-identical for any lanes and executor. */
#define CGP_MAX_LANES 256 /* the most lanes (workspaces) any call or handle makes, whatever threads asks */
void cgp_parallel_chunks(const cgp_parallel_for *pf, cgp_team *team, int lanes, size_t n, size_t chunk,
                         cgp_lane_fn fn, void *ctx);

/* One frame alone or with the handle's team, whichever has been faster lately (threads.c; the deformer's frame).
 * The caller asks cgp_frame_policy_choose which way to run (0: alone, 1: with the team), times the frame and
 * gives the wall time to cgp_frame_policy_record. No clock inside: the tests drive it with made-up timings. Both
 * ways give the same bits; only the time differs. A zeroed struct is the initial state. Full library only (the
 * engine runtime has no team). */
typedef struct cgp_frame_policy {
    double avg_us[2];     /* [0]: alone, [1]: with the team; 0 = not measured yet */
    double stall_rate[2]; /* share of recent frames of that way slower than CGP_FRAME_STALL x the typical alone frame */
    unsigned count;       /* frames chosen so far */
} cgp_frame_policy;
#define CGP_FRAME_PROBE 16              /* every 16th frame runs the other way (its average kept current) */
#define CGP_FRAME_PROBE_SLOW 64         /* while the team stalls: the team tried every 64th frame only */
#define CGP_FRAME_STALL 3.0             /* a frame slower than 3x the typical alone frame is a stall */
#define CGP_FRAME_STALL_MAX (1.0 / 128) /* the team's stall rate above which frames run alone */
#if !CGP_RUNTIME
int cgp_frame_policy_choose(cgp_frame_policy *fp);
void cgp_frame_policy_record(cgp_frame_policy *fp, int way, double us);
#endif

/* ---- small dense linear algebra in portable C (dense.c; both libraries, so results agree bit for bit) ---- */

/* SVD of a 3 x 3 matrix A (row-major): A = U diag(S) V^T, S descending and >= 0, U and V orthogonal
 * (row-major). Reentrant, allocation-free, a bounded number of Jacobi sweeps. */
void cgp_svd3(const double *A, double *U, double *S, double *V);
/* Eigen-decomposition of a symmetric n x n matrix A (row-major; destroyed) by cyclic Jacobi rotations:
 * eigenvalues (unsorted) in w, eigenvectors in the columns of V (row-major). Reentrant, allocation-free;
 * authoring library only (FastICA's symmetric decorrelation). */
void cgp_jacobi_eig(double *A, size_t n, double *w, double *V);

/* ---- BLAS / LAPACK prototypes (blas.h; also used by bench/) ---- */
#include "blas.h"

/* ---- style novelty (novelty.c: built by style_file.c, read by editor.c) ---- */

/* The source performance a style was learnt on, for the editor's novelty guard. */
typedef struct cgp_style_novelty {
    size_t n, d;             /* kept source frames (<= CGP_STYLE_MAX_SOURCE), features */
    const double *features;  /* n x d */
    const double *scale;     /* d: per-feature scales s_j */
    const double *inv_scale; /* d: 1 / s_j (what the distance multiplies by) */
    const double *fallback;  /* d: what the guard shrinks toward (the mean training edit, or zeros) */
    double radius;           /* R: the source's own largest nearest-neighbour distance (one second apart) */
    const double *blocks;    /* the features again, CGP_NOVELTY_LANES frames side by side: block b's feature j of
                                lane l at (b d + j) LANES + l, the last block padded with the last frame */
} cgp_style_novelty;
#define CGP_NOVELTY_LANES 4

/* NULL when the style has no source performance (made without one, or a file from before it). */
const cgp_style_novelty *cgp_style_novelty_of(const cgp_style *style);
/* The weight-space model of a style (cgp_style_opts.weight_*), for the editor's weights path. */
typedef struct cgp_style_weights {
    const cgp_gp *gp; /* NULL: none */
    int space, model;
    double prior, gain_floor;
    /* LOWRANK models (else NULL / 0): the GP's inputs (n_inputs indices into the n_shapes rig weights) and the
     * loadings (n_shapes x rank, rank = the GP's d_out) */
    const uint32_t *inputs;
    const double *loadings;
    size_t n_inputs, n_shapes;
} cgp_style_weights;
/* The rig shapes a style's weight-space model maps (0: none). */
size_t cgp_style_weights_shapes(const cgp_style_weights *ws);
const cgp_style_weights *cgp_style_weights_of(const cgp_style *style);
/* min over the source frames of the scaled RMS distance to x (d values). *hint: in, a source frame to try
 * first (any value; the nearest frame of the caller's previous frame makes the search several times faster
 * on a take); out, the nearest frame. The distance does not depend on *hint, bit for bit. */
double cgp_style_novelty_distance(const cgp_style_novelty *nv, const double *x, size_t *hint);
/* Builds *out (its arrays from a) from n_src x d source features at fps and the style's fitted GP (its mean
 * edit is the fallback). Errors: OUT_OF_MEMORY, the GP's. */
cgp_status cgp_novelty_build(const cgp_allocator *a, const double *src, size_t n_src, size_t d, double fps,
                             const cgp_gp *gp, cgp_style_novelty *out, cgp_error *err);
/* Fills nv->blocks (from a) from nv->features: the last step of a build and of a read. Errors: OUT_OF_MEMORY. */
cgp_status cgp_novelty_make_blocks(const cgp_allocator *a, cgp_style_novelty *nv, cgp_error *err);

#endif /* CGP_INTERNAL_H */
