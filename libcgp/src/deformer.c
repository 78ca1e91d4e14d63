/* Linear thin-shell deformer on CHOLMOD: cotangent Laplacian, lumped mass, the free-vertex system factorised
 * once, per-frame solves (solve mode) or a precomputed linear basis (basis mode). See cgp.h, section deformer.
 *
 * Model (Botsch & Sorkine's linear variational deformation, the linear thin shell of Bickel et al. 2008 that
 * the paper uses for single-frame editing): displacements d minimise
 *     E(d) = k_s d^T (-L) d + k_b d^T L M^-1 L d,     d fixed at the handles,
 * so with A = k_s(-L) + k_b L M^-1 L the free part solves A_ff d_f = -A_fc d_c (natural boundary conditions
 * follow from minimising E over all free vertices, boundary ones included). */
#include "face.h"
#include "internal.h"

#if !CGP_RUNTIME /* the engine runtime has no CHOLMOD: it loads W from a face file (face.c) */
#include <cholmod.h>
#endif
#include <stdatomic.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

/* CGP_DEFORMER_NO_SIMD: build only the portable kernels (they give the same results, with fmaf/fma). */
#if (defined(__x86_64__) || defined(__i386__)) && (defined(__GNUC__) || defined(__clang__)) && \
    !defined(CGP_DEFORMER_NO_SIMD)
#  define CGP_DEF_X86 1
#  include <immintrin.h>
#else
#  define CGP_DEF_X86 0
#endif

#define BLOCK_ROWS 256          /* rows per work item: 92 KB of float32 W at h = 90 (in L2) */
#define AUTO_BASIS_BYTES (256u * 1024u * 1024u)
#define DEFORM_BIG 1e20 /* handle offsets and rest positions beyond this make deform_any check its output
                        * (with weights <= 1e6 and h < 1e12 handles, float32 sums stay below 3.4e38) */
#define BASIS_METIS_MIN_FREE 20000 /* free vertices above which basis mode also tries METIS (see create) */

/* One basis frame runs on the calling thread alone or with the team, whichever has been faster lately
 * (cgp_frame_policy, threads.c: the rule and why). */

typedef struct slot {
#if !CGP_RUNTIME
    cholmod_common cm;          /* per-thread CHOLMOD state (solve mode) */
    cholmod_dense *B, *X, *Y, *E;
#endif
    double *D;                  /* h x 3 handle offsets (solve mode) */
    void *Dc;                   /* FRAME_CHUNK x h x 3 offsets in the basis precision (basis mode) */
    int started;
} slot;

struct cgp_deformer {
    cgp_allocator alloc;
    size_t n, h, nf, R, npanels;
    int mode, precision, nslots, avx2, avx512, f16c;
    int threads;
    double *V;                  /* n x 3 rest positions */
    int64_t *handles;           /* h */
    double *rest_h;             /* h x 3 rest positions of the handles */
    int64_t *free_vert;         /* nf: the free vertices, ascending */
    int64_t *free_of;           /* n: index among the free vertices, or -1 for a handle */
    int64_t *hs_vert, *hs_k;    /* handles sorted by vertex, and their index k */
    size_t *block_h;            /* nblocks + 1: first entry of hs_* in each block */
    size_t nblocks;
    size_t dropped;
#if !CGP_RUNTIME
    /* CHOLMOD */
    cholmod_common cm;
    int cm_started;
    cholmod_factor *L;
    cholmod_sparse *Afc;        /* nf x h, columns in handle order */
#endif
    int shared;                 /* 1: V, handles, tables and W belong to another deformer (cgp_deformer_share) */
    int huge;                   /* 1: a rest position beyond DEFORM_BIG or a basis weight beyond 1e6 (a unit
                                 * mistaken, a damaged face): every call checks its output (deform_any) */
    slot *slots;
    cgp_team *team;             /* nslots - 1 helper threads (NULL: serial), asleep between calls */
    cgp_parallel_for pf;        /* the caller's parallel-for of the batch calls (run NULL: the team) */
    cgp_progress_fn progress;   /* of the batch calls, between blocks (NULL: none; cgp_deformer_set_progress) */
    void *progress_user;
#if !CGP_RUNTIME
    cgp_frame_policy policy;    /* one frame alone or with the team: whichever has been faster lately */
#endif
    /* basis: panels of R rows, npanels * h * R elements (see the kernels) */
    void *W;
    cgp_deformer_info info;
};

/* ------------------------------------------------------------------------------------------------ */
/* options                                                                                          */
/* ------------------------------------------------------------------------------------------------ */

cgp_deformer_opts cgp_deformer_opts_default(void) {
    cgp_deformer_opts o;
    memset(&o, 0, sizeof o);
    o.guard = CGP_OPTS_GUARD;
    o.stretch = 1.0;
    o.bend = 1.0;
    o.mass = CGP_DEFORMER_MASS_BARYCENTRIC;
    o.mode = CGP_DEFORMER_MODE_AUTO;
    o.precision = CGP_DEFORMER_FLOAT32;
    o.factor = CGP_DEFORMER_FACTOR_AUTO;
    o.degenerate_area_tol = -1.0;
    o.threads = 0;
    o.allocator = NULL;
    return o;
}

#if !CGP_RUNTIME
static cgp_status check_opts(const cgp_deformer_opts *o, cgp_error *err) {
    CGP_TRY(cgp_check_guard(o->guard, "opts", err));
    if (!isfinite(o->stretch) || o->stretch < 0)
        return cgp_fail(err, CGP_ERR_INVALID_ARG, "opts.stretch must be finite and >= 0 (got %g)", o->stretch);
    if (!isfinite(o->bend) || o->bend < 0)
        return cgp_fail(err, CGP_ERR_INVALID_ARG, "opts.bend must be finite and >= 0 (got %g)", o->bend);
    if (o->stretch + o->bend <= 0)
        return cgp_fail(err, CGP_ERR_INVALID_ARG, "opts.stretch + opts.bend must be > 0");
    if (o->mass != CGP_DEFORMER_MASS_BARYCENTRIC && o->mass != CGP_DEFORMER_MASS_VORONOI)
        return cgp_fail(err, CGP_ERR_INVALID_ARG, "opts.mass = %d is not a cgp_deformer_mass", o->mass);
    if (o->mode < CGP_DEFORMER_MODE_AUTO || o->mode > CGP_DEFORMER_MODE_BASIS)
        return cgp_fail(err, CGP_ERR_INVALID_ARG, "opts.mode = %d is not a cgp_deformer_mode", o->mode);
    if (o->precision != CGP_DEFORMER_FLOAT32 && o->precision != CGP_DEFORMER_FLOAT64 &&
        o->precision != CGP_DEFORMER_FLOAT16)
        return cgp_fail(err, CGP_ERR_INVALID_ARG, "opts.precision = %d is not a cgp_deformer_precision",
                        o->precision);
    if (o->factor < CGP_DEFORMER_FACTOR_AUTO || o->factor > CGP_DEFORMER_FACTOR_SUPERNODAL)
        return cgp_fail(err, CGP_ERR_INVALID_ARG, "opts.factor = %d is not a cgp_deformer_factor", o->factor);
    if (isnan(o->degenerate_area_tol))
        return cgp_fail(err, CGP_ERR_INVALID_ARG, "opts.degenerate_area_tol must not be NaN");
    if (o->threads < 0)
        return cgp_fail(err, CGP_ERR_INVALID_ARG, "opts.threads must be >= 0 (got %d)", o->threads);
    return CGP_OK;
}

/* ------------------------------------------------------------------------------------------------ */
/* geometry helpers                                                                                 */
/* ------------------------------------------------------------------------------------------------ */

static void sub3(const double *a, const double *b, double *o) {
    o[0] = a[0] - b[0];
    o[1] = a[1] - b[1];
    o[2] = a[2] - b[2];
}
static double dot3(const double *a, const double *b) { return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]; }
static double cross_norm(const double *a, const double *b) {
    double x = a[1] * b[2] - a[2] * b[1], y = a[2] * b[0] - a[0] * b[2], z = a[0] * b[1] - a[1] * b[0];
    return sqrt(x * x + y * y + z * z);
}

/* Twice the area and the squared longest edge of face f. */
static void face_measure(const double *V, const int64_t *f, double *twice_area, double *max_e2) {
    double e0[3], e1[3], e2[3];
    sub3(V + 3 * f[1], V + 3 * f[0], e0);
    sub3(V + 3 * f[2], V + 3 * f[0], e1);
    sub3(V + 3 * f[2], V + 3 * f[1], e2);
    *twice_area = cross_norm(e0, e1);
    double a = dot3(e0, e0), b = dot3(e1, e1), c = dot3(e2, e2);
    *max_e2 = fmax(a, fmax(b, c));
}

typedef struct edge_rec {
    int64_t a, b, face;
} edge_rec;

static int cmp_edge(const void *x, const void *y) {
    const edge_rec *p = x, *q = y;
    if (p->a != q->a) return p->a < q->a ? -1 : 1;
    if (p->b != q->b) return p->b < q->b ? -1 : 1;
    return (p->face > q->face) - (p->face < q->face);
}

static int cmp_i64(const void *x, const void *y) {
    int64_t p = *(const int64_t *)x, q = *(const int64_t *)y;
    return (p > q) - (p < q);
}

static int64_t uf_find(int64_t *parent, int64_t v) {
    while (parent[v] != v) {
        parent[v] = parent[parent[v]];
        v = parent[v];
    }
    return v;
}

#endif /* !CGP_RUNTIME: options check and geometry helpers of the set-up */

/* ------------------------------------------------------------------------------------------------ */
/* basis kernels. W is stored in panels of R rows (R = 32 for float32, 16 for float64): panel t holds     */
/* W[t*R + r, j] at [(t*h + j)*R + r], so a panel is one contiguous h x R block. Each output element is  */
/* acc = 0; for j = 0..h-1: acc = fma(W[i,j], D[j,c], acc) -- one fixed sequence per element whatever   */
/* the kernel, blocking, frame grouping or thread count, so all of them give bit-identical results.    */
/* ------------------------------------------------------------------------------------------------ */

#define R32 32
#define R64 16

/* The portable kernels' multiply-add. wasm32 has no fused multiply-add instruction, so fmaf/fma there are
 * software routines (~10 ns each: the 9.8k-vertex mesh took 32 ms a frame). The WebAssembly build multiplies
 * and adds separately instead (-ffp-contract=off keeps them apart; -msimd128 vectorises the loop): within one
 * float32 rounding per term of the fused result, so its meshes match native to 1e-6 (tests/python/test_wasm.py),
 * not bit for bit. Every native build keeps the fused, bit-identical sequence. */
#if defined(__wasm__)
#define CGP_MADDF(a, b, c) ((a) * (b) + (c))
#define CGP_MADD(a, b, c) ((a) * (b) + (c))
#else
#define CGP_MADDF(a, b, c) fmaf(a, b, c)
#define CGP_MADD(a, b, c) fma(a, b, c)
#endif
#define SERIAL_WORK 400000     /* basis products below this many multiply-adds per coordinate run serially */
#define FRAME_CHUNK 32          /* frames whose offsets are converted at once in a batch */
#define HALF_MAX 65504.0        /* the largest finite IEEE half */

/* float32 arithmetic (offsets, accumulators) for the float32 and float16 bases; float64 for float64 */
static int f32_math(int precision) { return precision != CGP_DEFORMER_FLOAT64; }
static size_t basis_elem_size(int precision) {
    return precision == CGP_DEFORMER_FLOAT64 ? sizeof(double) : precision == CGP_DEFORMER_FLOAT16 ? 2 : sizeof(float);
}

/* IEEE half <-> float, exactly as F16C's vcvtph2ps / vcvtps2ph (round to nearest even), so the portable and the
 * F16C kernels read the same basis values. |x| must be <= HALF_MAX (checked when the basis is made). */
static float half_to_float(uint16_t hv) {
    uint32_t sign = (uint32_t)(hv & 0x8000u) << 16, e = (hv >> 10) & 0x1fu, m = hv & 0x3ffu, u;
    if (e == 0) {
        float f = (float)m * 0x1p-24f; /* zero or subnormal: exact */
        return sign ? -f : f;
    }
    u = e == 31 ? sign | 0x7f800000u | (m << 13) : sign | ((e + 112u) << 23) | (m << 13);
    float f;
    memcpy(&f, &u, sizeof f);
    return f;
}

#if !CGP_RUNTIME /* the runtime reads half bases, it never makes one */
static uint16_t half_from_float(float f) {
    uint32_t u;
    memcpy(&u, &f, sizeof u);
    const uint16_t sign = (uint16_t)((u >> 16) & 0x8000u);
    const float a = fabsf(f);
    if (!(a < 65520.0f)) return sign | 0x7c00u;                       /* beyond the half range: inf */
    if (a < 0x1p-14f) return sign | (uint16_t)nearbyintf(a * 0x1p24f); /* subnormal (or the smallest normal) */
    uint32_t ua = u & 0x7fffffffu;
    ua += 0xfffu + ((ua >> 13) & 1u); /* round the 13 dropped bits to nearest even */
    return sign | (uint16_t)((ua >> 13) - (112u << 10));
}
#endif

static void panel_f32_generic(const float *Wt, size_t h, const float *D, float acc[3][R32]) {
    memset(acc, 0, 3 * R32 * sizeof(float));
    for (size_t j = 0; j < h; ++j)
        for (int c = 0; c < 3; ++c)
            for (int r = 0; r < R32; ++r) acc[c][r] = CGP_MADDF(Wt[j * R32 + r], D[3 * j + c], acc[c][r]);
}

static void panel_f16_generic(const uint16_t *Wt, size_t h, const float *D, float acc[3][R32]) {
    memset(acc, 0, 3 * R32 * sizeof(float));
    for (size_t j = 0; j < h; ++j)
        for (int c = 0; c < 3; ++c)
            for (int r = 0; r < R32; ++r) acc[c][r] = CGP_MADDF(half_to_float(Wt[j * R32 + r]), D[3 * j + c], acc[c][r]);
}

static void panel_f64_generic(const double *Wt, size_t h, const double *D, double acc[3][R64]) {
    memset(acc, 0, 3 * R64 * sizeof(double));
    for (size_t j = 0; j < h; ++j)
        for (int c = 0; c < 3; ++c)
            for (int r = 0; r < R64; ++r) acc[c][r] = CGP_MADD(Wt[j * R64 + r], D[3 * j + c], acc[c][r]);
}

#if CGP_DEF_X86
/* The float32 panel accumulators of the AVX2 kernels: 3 coordinates x 4 vectors of 8 rows (R32 = 32). */
typedef struct panel32_avx2 { __m256 v[3][4]; } panel32_avx2;

/* One basis row j of a panel, widened to float32 in w: the FMA sequence the float32 and half kernels share,
 * so both give the generic kernel's results bit for bit. Inlined and unrolled: the 12 accumulators stay in
 * registers. */
__attribute__((target("avx2,fma"), always_inline)) static inline void panel32_avx2_row(panel32_avx2 *a,
                                                                                       const __m256 w[4],
                                                                                       const float *d) {
#pragma GCC unroll 3
    for (int c = 0; c < 3; ++c) {
        __m256 b = _mm256_broadcast_ss(d + c);
#pragma GCC unroll 4
        for (int r = 0; r < 4; ++r) a->v[c][r] = _mm256_fmadd_ps(w[r], b, a->v[c][r]);
    }
}

__attribute__((target("avx2,fma"), always_inline)) static inline void panel32_avx2_zero(panel32_avx2 *a) {
#pragma GCC unroll 12
    for (int k = 0; k < 12; ++k) a->v[k / 4][k % 4] = _mm256_setzero_ps();
}

__attribute__((target("avx2,fma"), always_inline)) static inline void panel32_avx2_store(const panel32_avx2 *a,
                                                                                         float acc[3][R32]) {
#pragma GCC unroll 12
    for (int k = 0; k < 12; ++k) _mm256_storeu_ps(acc[k / 4] + 8 * (k % 4), a->v[k / 4][k % 4]);
}

__attribute__((target("avx2,fma"))) static void panel_f32_avx2(const float *Wt, size_t h, const float *D,
                                                                float acc[3][R32]) {
    panel32_avx2 a;
    panel32_avx2_zero(&a);
    for (size_t j = 0; j < h; ++j) {
        const float *row = Wt + j * R32;
        const __m256 w[4] = {_mm256_loadu_ps(row), _mm256_loadu_ps(row + 8), _mm256_loadu_ps(row + 16),
                             _mm256_loadu_ps(row + 24)};
        panel32_avx2_row(&a, w, D + 3 * j);
    }
    panel32_avx2_store(&a, acc);
}

/* The float32 kernel on a half basis: 8 halves widened per load (F16C), then the same row step. */
__attribute__((target("avx2,fma,f16c"))) static void panel_f16_avx2(const uint16_t *Wt, size_t h, const float *D,
                                                                     float acc[3][R32]) {
    panel32_avx2 a;
    panel32_avx2_zero(&a);
    for (size_t j = 0; j < h; ++j) {
        const __m128i *row = (const __m128i *)(Wt + j * R32);
        const __m256 w[4] = {_mm256_cvtph_ps(_mm_loadu_si128(row)), _mm256_cvtph_ps(_mm_loadu_si128(row + 1)),
                             _mm256_cvtph_ps(_mm_loadu_si128(row + 2)), _mm256_cvtph_ps(_mm_loadu_si128(row + 3))};
        panel32_avx2_row(&a, w, D + 3 * j);
    }
    panel32_avx2_store(&a, acc);
}

__attribute__((target("avx2,fma"))) static void panel_f64_avx2(const double *Wt, size_t h, const double *D,
                                                                double acc[3][R64]) {
    __m256d x0 = _mm256_setzero_pd(), x1 = x0, x2 = x0, x3 = x0, y0 = x0, y1 = x0, y2 = x0, y3 = x0;
    __m256d z0 = x0, z1 = x0, z2 = x0, z3 = x0;
    for (size_t j = 0; j < h; ++j) {
        const double *w = Wt + j * R64;
        __m256d w0 = _mm256_loadu_pd(w), w1 = _mm256_loadu_pd(w + 4), w2 = _mm256_loadu_pd(w + 8),
                w3 = _mm256_loadu_pd(w + 12);
        __m256d b = _mm256_broadcast_sd(D + 3 * j);
        x0 = _mm256_fmadd_pd(w0, b, x0); x1 = _mm256_fmadd_pd(w1, b, x1);
        x2 = _mm256_fmadd_pd(w2, b, x2); x3 = _mm256_fmadd_pd(w3, b, x3);
        b = _mm256_broadcast_sd(D + 3 * j + 1);
        y0 = _mm256_fmadd_pd(w0, b, y0); y1 = _mm256_fmadd_pd(w1, b, y1);
        y2 = _mm256_fmadd_pd(w2, b, y2); y3 = _mm256_fmadd_pd(w3, b, y3);
        b = _mm256_broadcast_sd(D + 3 * j + 2);
        z0 = _mm256_fmadd_pd(w0, b, z0); z1 = _mm256_fmadd_pd(w1, b, z1);
        z2 = _mm256_fmadd_pd(w2, b, z2); z3 = _mm256_fmadd_pd(w3, b, z3);
    }
    _mm256_storeu_pd(acc[0], x0); _mm256_storeu_pd(acc[0] + 4, x1);
    _mm256_storeu_pd(acc[0] + 8, x2); _mm256_storeu_pd(acc[0] + 12, x3);
    _mm256_storeu_pd(acc[1], y0); _mm256_storeu_pd(acc[1] + 4, y1);
    _mm256_storeu_pd(acc[1] + 8, y2); _mm256_storeu_pd(acc[1] + 12, y3);
    _mm256_storeu_pd(acc[2], z0); _mm256_storeu_pd(acc[2] + 4, z1);
    _mm256_storeu_pd(acc[2] + 8, z2); _mm256_storeu_pd(acc[2] + 12, z3);
}

/* AVX-512: two frames per pass over a panel (12 accumulators), the same per-element FMA sequence as above,
 * so results equal the AVX2 and generic kernels bit for bit. */
__attribute__((target("avx512f"))) static void panel2_f32_avx512(const float *Wt, size_t h, const float *D0,
                                                                  const float *D1, float a0[3][R32],
                                                                  float a1[3][R32]) {
    __m512 x0 = _mm512_setzero_ps(), x1 = x0, y0 = x0, y1 = x0, z0 = x0, z1 = x0;
    __m512 u0 = x0, u1 = x0, v0 = x0, v1 = x0, t0 = x0, t1 = x0;
    for (size_t j = 0; j < h; ++j) {
        const float *w = Wt + j * R32;
        __m512 w0 = _mm512_loadu_ps(w), w1 = _mm512_loadu_ps(w + 16);
        __m512 b = _mm512_set1_ps(D0[3 * j]);
        x0 = _mm512_fmadd_ps(w0, b, x0); x1 = _mm512_fmadd_ps(w1, b, x1);
        b = _mm512_set1_ps(D0[3 * j + 1]);
        y0 = _mm512_fmadd_ps(w0, b, y0); y1 = _mm512_fmadd_ps(w1, b, y1);
        b = _mm512_set1_ps(D0[3 * j + 2]);
        z0 = _mm512_fmadd_ps(w0, b, z0); z1 = _mm512_fmadd_ps(w1, b, z1);
        b = _mm512_set1_ps(D1[3 * j]);
        u0 = _mm512_fmadd_ps(w0, b, u0); u1 = _mm512_fmadd_ps(w1, b, u1);
        b = _mm512_set1_ps(D1[3 * j + 1]);
        v0 = _mm512_fmadd_ps(w0, b, v0); v1 = _mm512_fmadd_ps(w1, b, v1);
        b = _mm512_set1_ps(D1[3 * j + 2]);
        t0 = _mm512_fmadd_ps(w0, b, t0); t1 = _mm512_fmadd_ps(w1, b, t1);
    }
    _mm512_storeu_ps(a0[0], x0); _mm512_storeu_ps(a0[0] + 16, x1);
    _mm512_storeu_ps(a0[1], y0); _mm512_storeu_ps(a0[1] + 16, y1);
    _mm512_storeu_ps(a0[2], z0); _mm512_storeu_ps(a0[2] + 16, z1);
    _mm512_storeu_ps(a1[0], u0); _mm512_storeu_ps(a1[0] + 16, u1);
    _mm512_storeu_ps(a1[1], v0); _mm512_storeu_ps(a1[1] + 16, v1);
    _mm512_storeu_ps(a1[2], t0); _mm512_storeu_ps(a1[2] + 16, t1);
}

__attribute__((target("avx512f"))) static void panel2_f64_avx512(const double *Wt, size_t h, const double *D0,
                                                                  const double *D1, double a0[3][R64],
                                                                  double a1[3][R64]) {
    __m512d x0 = _mm512_setzero_pd(), x1 = x0, y0 = x0, y1 = x0, z0 = x0, z1 = x0;
    __m512d u0 = x0, u1 = x0, v0 = x0, v1 = x0, t0 = x0, t1 = x0;
    for (size_t j = 0; j < h; ++j) {
        const double *w = Wt + j * R64;
        __m512d w0 = _mm512_loadu_pd(w), w1 = _mm512_loadu_pd(w + 8);
        __m512d b = _mm512_set1_pd(D0[3 * j]);
        x0 = _mm512_fmadd_pd(w0, b, x0); x1 = _mm512_fmadd_pd(w1, b, x1);
        b = _mm512_set1_pd(D0[3 * j + 1]);
        y0 = _mm512_fmadd_pd(w0, b, y0); y1 = _mm512_fmadd_pd(w1, b, y1);
        b = _mm512_set1_pd(D0[3 * j + 2]);
        z0 = _mm512_fmadd_pd(w0, b, z0); z1 = _mm512_fmadd_pd(w1, b, z1);
        b = _mm512_set1_pd(D1[3 * j]);
        u0 = _mm512_fmadd_pd(w0, b, u0); u1 = _mm512_fmadd_pd(w1, b, u1);
        b = _mm512_set1_pd(D1[3 * j + 1]);
        v0 = _mm512_fmadd_pd(w0, b, v0); v1 = _mm512_fmadd_pd(w1, b, v1);
        b = _mm512_set1_pd(D1[3 * j + 2]);
        t0 = _mm512_fmadd_pd(w0, b, t0); t1 = _mm512_fmadd_pd(w1, b, t1);
    }
    _mm512_storeu_pd(a0[0], x0); _mm512_storeu_pd(a0[0] + 8, x1);
    _mm512_storeu_pd(a0[1], y0); _mm512_storeu_pd(a0[1] + 8, y1);
    _mm512_storeu_pd(a0[2], z0); _mm512_storeu_pd(a0[2] + 8, z1);
    _mm512_storeu_pd(a1[0], u0); _mm512_storeu_pd(a1[0] + 8, u1);
    _mm512_storeu_pd(a1[1], v0); _mm512_storeu_pd(a1[1] + 8, v1);
    _mm512_storeu_pd(a1[2], t0); _mm512_storeu_pd(a1[2] + 8, t1);
}
#endif


/* ------------------------------------------------------------------------------------------------ */
/* set-up                                                                                           */
/* ------------------------------------------------------------------------------------------------ */

#if !CGP_RUNTIME
static cgp_status cholmod_status(cholmod_common *cm, cgp_error *err, const char *what) {
    if (cm->status == CHOLMOD_OUT_OF_MEMORY)
        return cgp_fail(err, CGP_ERR_OUT_OF_MEMORY, "%s: CHOLMOD ran out of memory", what);
    if (cm->status == CHOLMOD_NOT_POSDEF)
        return cgp_fail(err, CGP_ERR_NOT_POSDEF, "%s: the free-vertex system is not positive definite", what);
    return cgp_fail(err, CGP_ERR_INTERNAL, "%s: CHOLMOD failed (status %d)", what, cm->status);
}

static void setup_common(cholmod_common *cm) {
    cholmod_l_start(cm);
    cm->print = 0;
    cm->error_handler = NULL;
}
#endif /* !CGP_RUNTIME */

void cgp_deformer_destroy(cgp_deformer *d) {
    if (!d) return;
    cgp_allocator a = d->alloc;
    cgp_team_free(d->team);
    if (d->slots) {
        for (int s = 0; s < d->nslots; ++s) {
            slot *sl = &d->slots[s];
#if !CGP_RUNTIME
            if (sl->started) {
                cholmod_l_free_dense(&sl->B, &sl->cm);
                cholmod_l_free_dense(&sl->X, &sl->cm);
                cholmod_l_free_dense(&sl->Y, &sl->cm);
                cholmod_l_free_dense(&sl->E, &sl->cm);
                cholmod_l_finish(&sl->cm);
            }
#endif
            cgp_free(&a, sl->D);
            cgp_free(&a, sl->Dc);
        }
        cgp_free(&a, d->slots);
    }
#if !CGP_RUNTIME
    if (d->cm_started) {
        cholmod_l_free_factor(&d->L, &d->cm);
        cholmod_l_free_sparse(&d->Afc, &d->cm);
        cholmod_l_finish(&d->cm);
    }
#endif
    if (d->shared) { /* the arrays belong to the deformer this one shares */
        cgp_free(&a, d);
        return;
    }
    cgp_free(&a, d->W);
    cgp_free(&a, d->V);
    cgp_free(&a, d->handles);
    cgp_free(&a, d->rest_h);
    cgp_free(&a, d->free_vert);
    cgp_free(&a, d->free_of);
    cgp_free(&a, d->hs_vert);
    cgp_free(&a, d->hs_k);
    cgp_free(&a, d->block_h);
    cgp_free(&a, d);
}

#if !CGP_RUNTIME /* mesh validation, L, M, A and its factorisation: authoring library only */
/* Validates the mesh and marks the faces to keep (keep[f] = 1). Topology checks are done on kept faces. */
static cgp_status validate_mesh(size_t n, const double *V, size_t m, const int64_t *F, size_t h,
                                const int64_t *handles, const cgp_deformer_opts *o, const cgp_allocator *al,
                                unsigned char *keep, size_t *dropped, cgp_error *err) {
    CGP_TRY(cgp_check_finite(V, 3 * n, "V", err));
    for (size_t f = 0; f < m; ++f) {
        for (int c = 0; c < 3; ++c)
            if (F[3 * f + c] < 0 || F[3 * f + c] >= (int64_t)n)
                return cgp_fail(err, CGP_ERR_INVALID_ARG, "F[%zu] = (%lld, %lld, %lld): index %lld is outside [0, %zu)",
                                f, (long long)F[3 * f], (long long)F[3 * f + 1], (long long)F[3 * f + 2],
                                (long long)F[3 * f + c], n);
        if (F[3 * f] == F[3 * f + 1] || F[3 * f] == F[3 * f + 2] || F[3 * f + 1] == F[3 * f + 2])
            return cgp_fail(err, CGP_ERR_INVALID_ARG, "F[%zu] = (%lld, %lld, %lld) repeats a vertex", f,
                            (long long)F[3 * f], (long long)F[3 * f + 1], (long long)F[3 * f + 2]);
    }
    CGP_TRY(cgp_check_indices(handles, h, (int64_t)n, "handles", err));
    {
        int64_t *hs = cgp_alloc_array(al, h, sizeof *hs);
        if (!hs) return cgp_fail(err, CGP_ERR_OUT_OF_MEMORY, "deformer: out of memory");
        memcpy(hs, handles, h * sizeof *hs);
        qsort(hs, h, sizeof *hs, cmp_i64);
        for (size_t k = 1; k < h; ++k)
            if (hs[k] == hs[k - 1]) {
                int64_t v = hs[k];
                size_t first = 0, second = 0;
                int seen = 0;
                for (size_t q = 0; q < h; ++q)
                    if (handles[q] == v) {
                        if (!seen) first = q, seen = 1;
                        else { second = q; break; }
                    }
                cgp_free(al, hs);
                return cgp_fail(err, CGP_ERR_INVALID_ARG, "handles[%zu] and handles[%zu] are both vertex %lld",
                                first, second, (long long)v);
            }
        cgp_free(al, hs);
    }
    /* degenerate triangles */
    size_t nd = 0;
    for (size_t f = 0; f < m; ++f) {
        double a2, e2;
        face_measure(V, F + 3 * f, &a2, &e2);
        double area = 0.5 * a2;
        int degenerate = !(a2 > 1e-14 * e2) || !(area > 0);
        keep[f] = 1;
        if (o->degenerate_area_tol < 0) {
            if (degenerate)
                return cgp_fail(err, CGP_ERR_INVALID_ARG,
                                "F[%zu] = (%lld, %lld, %lld) is a degenerate triangle (area %g); set "
                                "opts.degenerate_area_tol >= 0 to drop such triangles",
                                f, (long long)F[3 * f], (long long)F[3 * f + 1], (long long)F[3 * f + 2], area);
        } else if (degenerate || area <= o->degenerate_area_tol) {
            keep[f] = 0;
            ++nd;
        }
    }
    *dropped = nd;
    /* non-manifold edges */
    size_t ne = 0;
    edge_rec *E = cgp_alloc_array(al, 3 * (m - nd) + 1, sizeof *E);
    if (!E) return cgp_fail(err, CGP_ERR_OUT_OF_MEMORY, "deformer: out of memory");
    for (size_t f = 0; f < m; ++f) {
        if (!keep[f]) continue;
        for (int c = 0; c < 3; ++c) {
            int64_t a = F[3 * f + c], b = F[3 * f + (c + 1) % 3];
            E[ne].a = a < b ? a : b;
            E[ne].b = a < b ? b : a;
            E[ne].face = (int64_t)f;
            ++ne;
        }
    }
    qsort(E, ne, sizeof *E, cmp_edge);
    for (size_t q = 0; q + 2 < ne; ++q)
        if (E[q].a == E[q + 2].a && E[q].b == E[q + 2].b) {
            cgp_status s = cgp_fail(err, CGP_ERR_INVALID_ARG,
                                    "non-manifold edge (%lld, %lld): shared by faces %lld, %lld and %lld (at least)",
                                    (long long)E[q].a, (long long)E[q].b, (long long)E[q].face,
                                    (long long)E[q + 1].face, (long long)E[q + 2].face);
            cgp_free(al, E);
            return s;
        }
    cgp_free(al, E);
    /* connected components, each needs a handle */
    int64_t *parent = cgp_alloc_array(al, n, sizeof *parent);
    unsigned char *has = cgp_calloc_array(al, n, 1), *used = cgp_calloc_array(al, n, 1);
    if (!parent || !has || !used) {
        cgp_free(al, parent); cgp_free(al, has); cgp_free(al, used);
        return cgp_fail(err, CGP_ERR_OUT_OF_MEMORY, "deformer: out of memory");
    }
    for (size_t v = 0; v < n; ++v) parent[v] = (int64_t)v;
    for (size_t f = 0; f < m; ++f) {
        if (!keep[f]) continue;
        for (int c = 0; c < 3; ++c) used[F[3 * f + c]] = 1;
        for (int c = 1; c < 3; ++c) {
            int64_t ra = uf_find(parent, F[3 * f]), rb = uf_find(parent, F[3 * f + c]);
            if (ra != rb) parent[ra < rb ? rb : ra] = ra < rb ? ra : rb;
        }
    }
    for (size_t k = 0; k < h; ++k) has[uf_find(parent, handles[k])] = 1;
    cgp_status s = CGP_OK;
    size_t comp = 0;
    for (size_t v = 0; v < n && s == CGP_OK; ++v) {
        int64_t r = uf_find(parent, (int64_t)v);
        if (r != (int64_t)v) continue; /* roots are the smallest vertex of their component */
        if (!has[r]) {
            if (!used[v]) {
                s = cgp_fail(err, CGP_ERR_INVALID_ARG,
                             "vertex %zu is in no triangle%s and is not a handle: its position is undetermined",
                             v, nd ? " (after dropping degenerate triangles)" : "");
            } else {
                size_t cnt = 0;
                for (size_t u = v; u < n; ++u) cnt += uf_find(parent, (int64_t)u) == r;
                s = cgp_fail(err, CGP_ERR_INVALID_ARG,
                             "connected component %zu (%zu vertices, lowest vertex %zu) has no handle: the "
                             "system is singular there",
                             comp, cnt, v);
            }
        }
        ++comp;
    }
    cgp_free(al, parent);
    cgp_free(al, has);
    cgp_free(al, used);
    return s;
}

/* Cotangent Laplacian L (n x n, symmetric, rows summing to zero) and lumped mass diagonal. */
static cgp_status build_laplacian(size_t n, const double *V, size_t m, const int64_t *F,
                                  const unsigned char *keep, int mass_kind, double *mass, cholmod_sparse **Lout,
                                  cholmod_common *cm, cgp_error *err) {
    size_t kept = 0;
    for (size_t f = 0; f < m; ++f) kept += keep[f];
    cholmod_triplet *T = cholmod_l_allocate_triplet(n, n, 12 * kept, 0, CHOLMOD_REAL, cm);
    if (!T) return cholmod_status(cm, err, "Laplacian");
    SuiteSparse_long *Ti = T->i, *Tj = T->j;
    double *Tx = T->x;
    size_t t = 0;
    memset(mass, 0, n * sizeof *mass);
    for (size_t f = 0; f < m; ++f) {
        if (!keep[f]) continue;
        const int64_t *v = F + 3 * f;
        double cot[3], a2 = 0, l2[3];
        for (int c = 0; c < 3; ++c) { /* angle at corner c, opposite edge (c+1, c+2) */
            int64_t p = v[c], q = v[(c + 1) % 3], r = v[(c + 2) % 3];
            double u[3], w[3], e[3];
            sub3(V + 3 * q, V + 3 * p, u);
            sub3(V + 3 * r, V + 3 * p, w);
            sub3(V + 3 * r, V + 3 * q, e);
            double cr = cross_norm(u, w);
            cot[c] = dot3(u, w) / cr;
            l2[c] = dot3(e, e); /* squared length of the edge opposite corner c */
            a2 = cr;
        }
        for (int c = 0; c < 3; ++c) {
            SuiteSparse_long q = v[(c + 1) % 3], r = v[(c + 2) % 3];
            double w = 0.5 * cot[c];
            Ti[t] = q; Tj[t] = r; Tx[t++] = w;
            Ti[t] = r; Tj[t] = q; Tx[t++] = w;
            Ti[t] = q; Tj[t] = q; Tx[t++] = -w;
            Ti[t] = r; Tj[t] = r; Tx[t++] = -w;
        }
        double area = 0.5 * a2;
        if (mass_kind == CGP_DEFORMER_MASS_BARYCENTRIC) {
            for (int c = 0; c < 3; ++c) mass[v[c]] += area / 3.0;
        } else { /* mixed Voronoi (Meyer et al. 2003) */
            int obtuse = -1;
            for (int c = 0; c < 3; ++c)
                if (cot[c] < 0) obtuse = c;
            for (int c = 0; c < 3; ++c) {
                if (obtuse < 0) {
                    /* corner c touches the edges opposite c+1 and c+2 */
                    mass[v[c]] += (l2[(c + 1) % 3] * cot[(c + 1) % 3] + l2[(c + 2) % 3] * cot[(c + 2) % 3]) / 8.0;
                } else {
                    mass[v[c]] += c == obtuse ? area / 2.0 : area / 4.0;
                }
            }
        }
    }
    T->nnz = t;
    cholmod_sparse *L = cholmod_l_triplet_to_sparse(T, t, cm);
    cholmod_l_free_triplet(&T, cm);
    if (!L) return cholmod_status(cm, err, "Laplacian");
    *Lout = L;
    return CGP_OK;
}

/* The system of the free vertices, assembled here rather than with CHOLMOD's MatrixOps (cholmod_ssmult,
 * _scale and _submatrix are GPL-2+; see THIRD-PARTY.md): A = k_s (-L) + k_b L M^-1 L, column by column
 * (Gustavson's sparse product; L is symmetric, so column k of L is its row k), split into A_ff (upper
 * triangle, the factorised part) and A_fc (columns in handle order). Entry (i, j) of L M^-1 L is
 * sum_k L(i,k) minv(k) L(k,j). Each column's pattern is that of A; rows are sorted, as CHOLMOD prefers. */
typedef struct system_work {
    const cholmod_sparse *L;
    const double *minv;         /* n: 1 / mass (0 where the mass is 0) */
    double ks, kb;
    double *acc;                /* n, zero between columns */
    unsigned char *mark;        /* n, zero between columns */
    int64_t *rows;              /* n: the pattern of the current column */
} system_work;

/* Column j of A into w->acc at the rows w->rows[0..count); the caller clears them with clear_column. */
static size_t system_column(system_work *w, size_t j) {
    const SuiteSparse_long *Lp = w->L->p, *Li = w->L->i;
    const double *Lx = w->L->x;
    size_t count = 0;
    for (SuiteSparse_long p = Lp[j]; p < Lp[j + 1]; ++p) {
        int64_t i = Li[p];
        if (!w->mark[i]) w->mark[i] = 1, w->rows[count++] = i;
        w->acc[i] -= w->ks * Lx[p];
    }
    if (w->kb > 0)
        for (SuiteSparse_long p = Lp[j]; p < Lp[j + 1]; ++p) {
            int64_t k = Li[p];
            double lkj = w->kb * w->minv[k] * Lx[p];
            for (SuiteSparse_long q = Lp[k]; q < Lp[k + 1]; ++q) {
                int64_t i = Li[q];
                if (!w->mark[i]) w->mark[i] = 1, w->rows[count++] = i;
                w->acc[i] += Lx[q] * lkj;
            }
        }
    return count;
}

static void clear_column(system_work *w, size_t count) {
    for (size_t r = 0; r < count; ++r) w->acc[w->rows[r]] = 0, w->mark[w->rows[r]] = 0;
}

/* Copies the free rows of column j (free index <= row_max) into S's column c (pass 1), or counts them (pass 0). */
static size_t emit_column(system_work *w, size_t j, const int64_t *free_of, int64_t row_max, int fill,
                          cholmod_sparse *S, size_t c, size_t at) {
    size_t count = system_column(w, j);
    if (fill) qsort(w->rows, count, sizeof *w->rows, cmp_i64); /* free_of is increasing over free vertices */
    SuiteSparse_long *Si = fill ? S->i : NULL;
    double *Sx = fill ? S->x : NULL;
    for (size_t r = 0; r < count; ++r) {
        int64_t i = w->rows[r], q = free_of[i];
        if (q < 0 || q > row_max) continue;
        if (fill) Si[at] = (SuiteSparse_long)q, Sx[at] = w->acc[i];
        ++at;
    }
    if (fill) ((SuiteSparse_long *)S->p)[c + 1] = (SuiteSparse_long)at;
    clear_column(w, count);
    return at;
}

/* A_ff (nf x nf, upper triangle, stype 1) into *Affu and A_fc (nf x h) into *Afc. */
static cgp_status assemble_system(const cholmod_sparse *Lap, const double *mass, double ks, double kb,
                                  size_t nf, const int64_t *free_vert, const int64_t *free_of, size_t h,
                                  const int64_t *handles, const cgp_allocator *al, cholmod_sparse **Affu,
                                  cholmod_sparse **Afc, cholmod_common *cm, cgp_error *err) {
    const size_t n = Lap->nrow;
    system_work w = {Lap, NULL, ks, kb, NULL, NULL, NULL};
    double *minv = cgp_alloc_array(al, n, sizeof *minv);
    w.acc = cgp_calloc_array(al, n, sizeof *w.acc);
    w.mark = cgp_calloc_array(al, n, 1);
    w.rows = cgp_alloc_array(al, n, sizeof *w.rows);
    cgp_status s = CGP_OK;
    if (!minv || !w.acc || !w.mark || !w.rows) {
        s = cgp_fail(err, CGP_ERR_OUT_OF_MEMORY, "deformer: out of memory (system matrix)");
        goto out;
    }
    /* M normalised by its mean vertex area: L M^-1 L then has the units of L (none) whatever the mesh's length
     * unit, so k_s and k_b mix the same in mm and in m (a bare M^-1 scales bending by 1/unit^2) */
    double mbar = 0.0;
    size_t nm = 0;
    for (size_t v = 0; v < n; ++v)
        if (mass[v] > 0) {
            mbar += mass[v];
            ++nm;
        }
    mbar = nm ? mbar / (double)nm : 1.0;
    for (size_t v = 0; v < n; ++v) minv[v] = mass[v] > 0 ? mbar / mass[v] : 0.0;
    w.minv = minv;
    size_t nnz_ff = 0, nnz_fc = 0;
    for (int fill = 0; fill < 2; ++fill) {
        if (fill) {
            *Affu = cholmod_l_allocate_sparse(nf, nf, nnz_ff, 1, 1, 1, CHOLMOD_REAL, cm);
            *Afc = cholmod_l_allocate_sparse(nf, h, nnz_fc, 1, 1, 0, CHOLMOD_REAL, cm);
            if (!*Affu || !*Afc) {
                s = cholmod_status(cm, err, "system matrix");
                goto out;
            }
        }
        size_t at = 0;
        for (size_t q = 0; q < nf; ++q) at = emit_column(&w, (size_t)free_vert[q], free_of, (int64_t)q, fill, *Affu, q, at);
        nnz_ff = at;
        at = 0;
        for (size_t k = 0; k < h; ++k) at = emit_column(&w, (size_t)handles[k], free_of, INT64_MAX, fill, *Afc, k, at);
        nnz_fc = at;
    }
out:
    cgp_free(al, minv);
    cgp_free(al, w.acc);
    cgp_free(al, w.mark);
    cgp_free(al, w.rows);
    return s;
}

enum { BASIS_OK = 0, BASIS_NONFINITE = 1, BASIS_OOM = 2, BASIS_NOT_LDLT = 3 };

#define SOLVE_PANEL 16 /* right-hand sides per pass over the factor in the basis solve (a 128-byte row) */

/* Y <- (L D L^T)^-1 Y for CHOLMOD's simplicial LDL^T factor (unit L below the diagonal, D on it), Y being
 * n x SOLVE_PANEL row-major in the factor's (permuted) order. CHOLMOD's own solve takes 4 right-hand sides
 * per pass over the factor; a panel of 16 contiguous ones per row streams the factor 4x less often and
 * vectorises; the forward pass skips the rows still zero (the right-hand sides, -A_fc, are sparse).
 * The panels are fixed (columns 16t .. 16t+15) and threads take whole panels, so W is the same bit for bit
 * for any thread count. */
#if defined(__GNUC__) || defined(__clang__)
#  define CGP_DEF_INLINE static inline __attribute__((always_inline)) /* into the AVX2 clone below */
#else
#  define CGP_DEF_INLINE static inline
#endif
CGP_DEF_INLINE void ldlt_solve_panel(const cholmod_factor *L, double *Y) {
    const SuiteSparse_long *Lp = L->p, *Li = L->i, *Lnz = L->nz;
    const double *Lx = L->x;
    const size_t n = L->n;
    for (size_t j = 0; j < n; ++j) { /* L z = y, then z / D */
        double y[SOLVE_PANEL], *yj = Y + j * SOLVE_PANEL;
        memcpy(y, yj, sizeof y);
        int any = 0;
        for (int c = 0; c < SOLVE_PANEL; ++c) any |= y[c] != 0;
        if (!any) continue; /* -A_fc is sparse: most rows stay zero until the backward pass */
        for (SuiteSparse_long p = Lp[j] + 1; p < Lp[j] + Lnz[j]; ++p) {
            double l = Lx[p], *yi = Y + (size_t)Li[p] * SOLVE_PANEL;
            for (int c = 0; c < SOLVE_PANEL; ++c) yi[c] -= l * y[c];
        }
        double dj = Lx[Lp[j]];
        for (int c = 0; c < SOLVE_PANEL; ++c) yj[c] = y[c] / dj;
    }
    for (size_t j = n; j-- > 0;) { /* L^T x = z */
        double x[SOLVE_PANEL], *yj = Y + j * SOLVE_PANEL;
        memcpy(x, yj, sizeof x);
        for (SuiteSparse_long p = Lp[j] + 1; p < Lp[j] + Lnz[j]; ++p) {
            double l = Lx[p];
            const double *yi = Y + (size_t)Li[p] * SOLVE_PANEL;
            for (int c = 0; c < SOLVE_PANEL; ++c) x[c] -= l * yi[c];
        }
        memcpy(yj, x, sizeof x);
    }
}

static void ldlt_solve_panel_generic(const cholmod_factor *L, double *Y) { ldlt_solve_panel(L, Y); }
#if CGP_DEF_X86
/* The same code on 256-bit vectors; AVX2 without FMA, so the arithmetic (multiply, then subtract) and W are the
 * same as the generic path's. */
__attribute__((target("avx2"))) static void ldlt_solve_panel_avx2(const cholmod_factor *L, double *Y) {
    ldlt_solve_panel(L, Y);
}
#endif

/* W_f = A_ff^-1 (-A_fc) into the panels of d->W, SOLVE_PANEL columns at a time, the panels spread over up
 * to `threads` lanes (each with its own right-hand-side block; the factor is only read). */
typedef struct basis_solve_ctx {
    cgp_deformer *d;
    const size_t *iperm;
    double *Yall;
    atomic_int nonfinite;
} basis_solve_ctx;

static void basis_solve_panels(void *vctx, int lane, size_t t0, size_t t1) {
    basis_solve_ctx *cx = vctx;
    cgp_deformer *d = cx->d;
    const cholmod_factor *L = d->L;
    const size_t h = d->h, nf = d->nf, R = d->R;
    const SuiteSparse_long *perm = L->Perm, *Ap = d->Afc->p, *Ai = d->Afc->i;
    const double *Ax = d->Afc->x;
    double *Y = cx->Yall + (size_t)lane * nf * SOLVE_PANEL;
    for (size_t t = t0; t < t1; ++t) {
        const size_t c0 = t * SOLVE_PANEL, nc = h - c0 < SOLVE_PANEL ? h - c0 : SOLVE_PANEL;
        memset(Y, 0, nf * SOLVE_PANEL * sizeof *Y);
        for (size_t c = 0; c < nc; ++c) /* -A_fc, rows in the factor's order */
            for (SuiteSparse_long p = Ap[c0 + c]; p < Ap[c0 + c + 1]; ++p)
                Y[cx->iperm[Ai[p]] * SOLVE_PANEL + c] = -Ax[p];
#if CGP_DEF_X86
        if (d->avx2) ldlt_solve_panel_avx2(L, Y);
        else
#endif
            ldlt_solve_panel_generic(L, Y);
        int bad = 0;
        for (size_t k = 0; k < nf; ++k) {
            const double *y = Y + k * SOLVE_PANEL;
            size_t i = (size_t)d->free_vert[perm[k]], base = (i / R) * h * R + i % R + c0 * R;
            for (size_t c = 0; c < nc; ++c) {
                if (!isfinite(y[c])) bad = 1;
                if (d->precision == CGP_DEFORMER_FLOAT32) ((float *)d->W)[base + c * R] = (float)y[c];
                else if (d->precision == CGP_DEFORMER_FLOAT64) ((double *)d->W)[base + c * R] = y[c];
                else if (fabs(y[c]) > HALF_MAX) bad = 1;
                else ((uint16_t *)d->W)[base + c * R] = half_from_float((float)y[c]);
            }
        }
        if (bad) atomic_store(&cx->nonfinite, 1);
    }
}

static int basis_solve(cgp_deformer *d, int threads) {
    const cholmod_factor *L = d->L;
    if (L->is_super || L->is_ll || L->xtype != CHOLMOD_REAL) return BASIS_NOT_LDLT; /* not the factor asked for */
    const size_t h = d->h, nf = d->nf, npan = (h + SOLVE_PANEL - 1) / SOLVE_PANEL;
    const SuiteSparse_long *perm = L->Perm;
    int nt = cgp_thread_count(threads, npan);
    if (nt > cgp_team_size(d->team) && !d->pf.run) nt = cgp_team_size(d->team);
    size_t *iperm = cgp_alloc_array(&d->alloc, nf, sizeof *iperm);
    double *Yall = cgp_alloc_array(&d->alloc, (size_t)nt * nf, SOLVE_PANEL * sizeof(double));
    if (!iperm || !Yall) {
        cgp_free(&d->alloc, iperm);
        cgp_free(&d->alloc, Yall);
        return BASIS_OOM;
    }
    for (size_t k = 0; k < nf; ++k) iperm[perm[k]] = k;
    basis_solve_ctx cx = {.d = d, .iperm = iperm, .Yall = Yall};
    atomic_init(&cx.nonfinite, 0);
    cgp_parallel_chunks(&d->pf, d->team, nt, npan, 1, basis_solve_panels, &cx);
    cgp_free(&d->alloc, iperm);
    cgp_free(&d->alloc, Yall);
    return atomic_load(&cx.nonfinite) ? BASIS_NONFINITE : BASIS_OK;
}

#endif /* !CGP_RUNTIME */

/* Copies the rest positions and handles into d and builds the index tables every frame uses (free vertices,
 * handles by vertex, handles per row block). d->n, h, nf and nblocks are set; the handles are distinct and in
 * range. 0 when out of memory (d owns whatever was allocated). */
static int alloc_tables(cgp_deformer *d, const double *V, const int64_t *handles) {
    const cgp_allocator al = d->alloc;
    const size_t n = d->n, h = d->h;
    d->V = cgp_alloc_array(&al, 3 * n, sizeof(double));
    d->handles = cgp_alloc_array(&al, h, sizeof(int64_t));
    d->rest_h = cgp_alloc_array(&al, 3 * h, sizeof(double));
    d->free_vert = cgp_alloc_array(&al, d->nf, sizeof(int64_t));
    d->free_of = cgp_alloc_array(&al, n, sizeof(int64_t));
    d->hs_vert = cgp_alloc_array(&al, h, sizeof(int64_t));
    d->hs_k = cgp_alloc_array(&al, h, sizeof(int64_t));
    d->block_h = cgp_alloc_array(&al, d->nblocks + 1, sizeof(size_t));
    if (!d->V || !d->handles || !d->rest_h || !d->free_vert || !d->free_of || !d->hs_vert || !d->hs_k ||
        !d->block_h)
        return 0;
    memcpy(d->V, V, 3 * n * sizeof(double));
    for (size_t i = 0; i < 3 * n; ++i) d->huge |= !(fabs(V[i]) <= DEFORM_BIG);
    memcpy(d->handles, handles, h * sizeof(int64_t));
    for (size_t v = 0; v < n; ++v) d->free_of[v] = 0;
    for (size_t k = 0; k < h; ++k) {
        d->free_of[handles[k]] = -1;
        memcpy(d->rest_h + 3 * k, V + 3 * handles[k], 3 * sizeof(double));
    }
    {
        size_t q = 0, hk = 0;
        for (size_t v = 0; v < n; ++v) {
            if (d->free_of[v] < 0) {
                d->hs_vert[hk++] = (int64_t)v;
                continue;
            }
            d->free_of[v] = (int64_t)q;
            d->free_vert[q] = (int64_t)v;
            ++q;
        }
        for (size_t k = 0; k < h; ++k) d->free_of[handles[k]] = -1 - (int64_t)k; /* -1-k marks handle k */
        for (size_t j = 0; j < h; ++j) d->hs_k[j] = -1 - d->free_of[d->hs_vert[j]];
        size_t j = 0;
        for (size_t b = 0; b <= d->nblocks; ++b) {
            size_t r0 = b * BLOCK_ROWS;
            while (j < h && (size_t)d->hs_vert[j] < r0) ++j;
            d->block_h[b] = j;
        }
        d->block_h[d->nblocks] = h;
    }
    return 1;
}

/* The kernels this CPU runs (all give the same bits). */
static void detect_simd(cgp_deformer *d) {
#if CGP_DEF_X86
    const unsigned simd = cgp_cpu_simd();
    d->avx2 = (simd & CGP_CPU_AVX2) && (simd & CGP_CPU_FMA);
    d->avx512 = d->avx2 && (simd & CGP_CPU_AVX512F);
    d->f16c = (simd & CGP_CPU_F16C) != 0; /* the half basis's widening loads */
#else
    (void)d;
#endif
}

static cgp_status alloc_slots(cgp_deformer *d, cgp_error *err) {
    d->slots = cgp_calloc_array(&d->alloc, (size_t)d->nslots, sizeof *d->slots);
    if (!d->slots) return cgp_fail(err, CGP_ERR_OUT_OF_MEMORY, "deformer: out of memory (workspaces)");
    for (int s = 0; s < d->nslots; ++s) {
        slot *sl = &d->slots[s];
        sl->D = cgp_alloc_array(&d->alloc, 3 * d->h, sizeof(double));
        sl->Dc = d->mode == CGP_DEFORMER_MODE_BASIS ? cgp_calloc_array(&d->alloc, FRAME_CHUNK * 3 * d->h, sizeof(double))
                                                    : cgp_alloc(&d->alloc, 1);
        if (!sl->D || !sl->Dc) return cgp_fail(err, CGP_ERR_OUT_OF_MEMORY, "deformer: out of memory (workspaces)");
#if !CGP_RUNTIME
        if (d->mode == CGP_DEFORMER_MODE_SOLVE) {
            setup_common(&sl->cm);
            sl->started = 1;
            sl->B = cholmod_l_zeros(d->nf, 3, CHOLMOD_REAL, &sl->cm);
            if (!sl->B) return cholmod_status(&sl->cm, err, "workspaces");
            /* one solve sizes X, Y and E, so per-frame solves reuse them and allocate nothing */
            if (!cholmod_l_solve2(CHOLMOD_A, d->L, sl->B, NULL, &sl->X, NULL, &sl->Y, &sl->E, &sl->cm))
                return cholmod_status(&sl->cm, err, "workspaces");
        }
#endif
    }
    return CGP_OK;
}

#if !CGP_RUNTIME
cgp_status cgp_deformer_create(size_t n, const double *V, size_t m, const int64_t *F, size_t h,
                               const int64_t *handles, const cgp_deformer_opts *opts, cgp_deformer **out,
                               cgp_error *err) {
    CGP_CHECK_NOT_NULL(err, out, "out");
    *out = NULL;
    const cgp_deformer_opts defaults = cgp_deformer_opts_default();
    const cgp_deformer_opts *o = opts ? opts : &defaults;
    CGP_TRY(check_opts(o, err));
    CGP_CHECK_NOT_NULL(err, V, "V");
    CGP_CHECK_NOT_NULL(err, F, "F");
    CGP_CHECK_NOT_NULL(err, handles, "handles");
    if (n < 3) return cgp_fail(err, CGP_ERR_INVALID_ARG, "n_vertices must be >= 3 (got %zu)", n);
    if (m < 1) return cgp_fail(err, CGP_ERR_INVALID_ARG, "n_faces must be >= 1 (got 0)");
    if (h < 1) return cgp_fail(err, CGP_ERR_INVALID_ARG, "n_handles must be >= 1 (got 0)");
    if (h >= n)
        return cgp_fail(err, CGP_ERR_INVALID_ARG, "n_handles (%zu) must be < n_vertices (%zu): no free vertex", h, n);
    size_t tmp;
    CGP_TRY(cgp_check_mul(n, 3 * sizeof(double), &tmp, "V", err));
    CGP_TRY(cgp_check_mul(m, 12 * sizeof(double), &tmp, "F", err));
    CGP_TRY(cgp_check_mul(n, h * sizeof(double), &tmp, "basis", err));
    if (n > (size_t)INT32_MAX || h > (size_t)INT32_MAX)
        return cgp_fail(err, CGP_ERR_INVALID_ARG, "n_vertices and n_handles must be < 2^31");

    double t0 = cgp_seconds();
    cgp_allocator al = cgp_allocator_or_default(o->allocator);
    unsigned char *keep = cgp_alloc_array(&al, m, 1);
    if (!keep) return cgp_fail(err, CGP_ERR_OUT_OF_MEMORY, "deformer: out of memory");
    size_t dropped = 0;
    cgp_status s = validate_mesh(n, V, m, F, h, handles, o, &al, keep, &dropped, err);
    if (s != CGP_OK) {
        cgp_free(&al, keep);
        return s;
    }

    cgp_deformer *d = cgp_calloc_array(&al, 1, sizeof *d);
    if (!d) {
        cgp_free(&al, keep);
        return cgp_fail(err, CGP_ERR_OUT_OF_MEMORY, "deformer: out of memory");
    }
    d->alloc = al;
    d->n = n;
    d->h = h;
    d->nf = n - h;
    d->R = f32_math(o->precision) ? R32 : R64;
    d->npanels = (n + d->R - 1) / d->R;
    d->precision = o->precision;
    d->threads = o->threads;
    d->dropped = dropped;
    d->nblocks = (n + BLOCK_ROWS - 1) / BLOCK_ROWS;
    size_t esize = basis_elem_size(o->precision);
    if (o->mode == CGP_DEFORMER_MODE_AUTO)
        d->mode = (double)n * (double)h * (double)esize <= (double)AUTO_BASIS_BYTES ? CGP_DEFORMER_MODE_BASIS
                                                                                    : CGP_DEFORMER_MODE_SOLVE;
    else
        d->mode = o->mode;
    detect_simd(d);
    d->nslots = cgp_thread_count(o->threads, (size_t)-1);
    d->pf = o->parallel_for;
    /* helpers sleep between calls; a deformer made for one thread has none */
    d->team = d->nslots > 1 ? cgp_team_create(&d->alloc, d->nslots - 1) : NULL;

    double *mass = NULL;
    cholmod_sparse *Lap = NULL, *Affu = NULL;
#define FAIL(expr)                                                                                       \
    do {                                                                                                 \
        s = (expr);                                                                                      \
        goto done;                                                                                       \
    } while (0)
#define OOM() FAIL(cgp_fail(err, CGP_ERR_OUT_OF_MEMORY, "deformer: out of memory"))

    mass = cgp_alloc_array(&al, n, sizeof(double));
    if (!alloc_tables(d, V, handles) || !mass) OOM();

    setup_common(&d->cm);
    d->cm_started = 1;
    cholmod_common *cm = &d->cm;
    s = build_laplacian(n, V, m, F, keep, o->mass, mass, &Lap, cm, err);
    if (s != CGP_OK) goto done;

    /* A = k_s (-L) + k_b L M^-1 L, split into A_ff and A_fc */
    s = assemble_system(Lap, mass, o->stretch, o->bend, d->nf, d->free_vert, d->free_of, h, handles, &al, &Affu,
                        &d->Afc, cm, err);
    if (s != CGP_OK) goto done;
    double t1 = cgp_seconds();
    d->info.laplacian_seconds = t1 - t0;

    /* factorise once, simplicial LDL^T: CHOLMOD's Supernodal module is GPL-2+ (THIRD-PARTY.md) and with
     * Common->supernodal = CHOLMOD_SIMPLICIAL cholmod_l_analyze, _factorize and _solve never enter it (the
     * licence tests trap its entry points at run time). Its cost against supernodal LL^T
     * (bench/compare_factor.py): cgp.h, cgp_deformer_factor. The factor is allocated to its exact size
     * (grow0/grow2 leave room for CHOLMOD's Modify updates, which are GPL-2+ too and unused). */
    cm->supernodal = CHOLMOD_SIMPLICIAL;
    cm->grow0 = 1.0;
    cm->grow2 = 0;
    /* fill-reducing ordering. Solve mode: the better of AMD and METIS (METIS: 8% less fill on the ICT face,
     * 22% at 40k, so faster per-frame solves, for ~50-100 ms more analysis). Basis mode, where the factor is
     * used once: AMD alone up to BASIS_METIS_MIN_FREE free vertices, where METIS's analysis costs more than its
     * smaller factor saves (ICT face), the better of both above (simplicial factorisation at 40k vertices:
     * 2.6 s with it, 3.7 s with AMD alone; bench_deformer_factor). */
    cm->nmethods = d->mode == CGP_DEFORMER_MODE_SOLVE || d->nf > BASIS_METIS_MIN_FREE ? 2 : 1;
    cm->method[0].ordering = CHOLMOD_AMD;
    cm->method[1].ordering = CHOLMOD_METIS;
    cm->postorder = 1;
    d->L = cholmod_l_analyze(Affu, cm);
    if (!d->L) FAIL(cholmod_status(cm, err, "analyse"));
    cholmod_l_factorize(Affu, d->L, cm);
    if (cm->status != CHOLMOD_OK || d->L->minor < d->L->n) {
        if (cm->status == CHOLMOD_OK || cm->status == CHOLMOD_NOT_POSDEF)
            FAIL(cgp_fail(err, CGP_ERR_NOT_POSDEF,
                          "the free-vertex system is not positive definite (CHOLMOD stopped at column %zu of "
                          "%zu); is the mesh badly shaped?",
                          (size_t)d->L->minor, (size_t)d->L->n));
        FAIL(cholmod_status(cm, err, "factorise"));
    }
    double t2 = cgp_seconds();
    d->info.factor_seconds = t2 - t1;

    /* basis: W_f = A_ff^-1 (-A_fc), h right-hand sides; W rows of handles are unit rows */
    if (d->mode == CGP_DEFORMER_MODE_BASIS) {
        d->W = cgp_calloc_array(&al, d->npanels * h * d->R, esize);
        if (!d->W) OOM();
        int code = basis_solve(d, o->threads);
        if (code == BASIS_NONFINITE)
            FAIL(cgp_fail(err, CGP_ERR_NOT_POSDEF, d->precision == CGP_DEFORMER_FLOAT16
                                                       ? "basis: the solve gave values beyond the float16 range "
                                                         "(65504) or non-finite ones; use float32"
                                                       : "basis: the solve gave non-finite values"));
        if (code == BASIS_OOM) OOM();
        if (code == BASIS_NOT_LDLT) FAIL(cgp_fail(err, CGP_ERR_INTERNAL, "basis: the factor is not simplicial LDL^T"));
        const size_t R = d->R;
        for (size_t k = 0; k < h; ++k) {
            size_t i = (size_t)handles[k], at = (i / R) * h * R + k * R + i % R;
            if (d->precision == CGP_DEFORMER_FLOAT32) ((float *)d->W)[at] = 1.0f;
            else if (d->precision == CGP_DEFORMER_FLOAT64) ((double *)d->W)[at] = 1.0;
            else ((uint16_t *)d->W)[at] = 0x3c00u; /* 1.0 */
        }
        d->info.basis_seconds = cgp_seconds() - t2;
        d->info.basis_bytes = d->npanels * h * d->R * esize;
    }
    d->info.factor_nnz = (size_t)d->L->nzmax;
    d->info.supernodal = 0;
    if (d->mode == CGP_DEFORMER_MODE_BASIS)
        cholmod_l_free_factor(&d->L, cm); /* W replaces the factor */
    else
        d->info.factor_bytes = d->info.factor_nnz * (sizeof(double) + sizeof(SuiteSparse_long));
    s = alloc_slots(d, err);
    if (s != CGP_OK) goto done;
    d->info.total_bytes = d->info.factor_bytes + d->info.basis_bytes +
                          (d->Afc ? (size_t)d->Afc->nzmax * (sizeof(double) + sizeof(SuiteSparse_long)) : 0) +
                          n * (3 * sizeof(double) + sizeof(int64_t)) + h * 6 * sizeof(double) +
                          (size_t)d->nslots * (d->mode == CGP_DEFORMER_MODE_SOLVE ? 4 * 3 * d->nf * sizeof(double) : 0);
    s = CGP_OK;

done:
#undef FAIL
#undef OOM
    if (d->cm_started) {
        cholmod_l_free_sparse(&Lap, &d->cm);
        cholmod_l_free_sparse(&Affu, &d->cm);
    }
    cgp_free(&al, keep);
    cgp_free(&al, mass);
    if (s != CGP_OK) {
        cgp_deformer_destroy(d);
        return s;
    }
    *out = d;
    cgp_ok(err);
    return CGP_OK;
}
#endif /* !CGP_RUNTIME */

/* ------------------------------------------------------------------------------------------------ */
/* per-frame work                                                                                   */
/* ------------------------------------------------------------------------------------------------ */

#if !CGP_RUNTIME /* solve mode only */
/* Handle offsets of one frame, from double (P64) or float (P32) positions. */
static void frame_offsets(const cgp_deformer *d, const double *P64, const float *P32, double *D) {
    for (size_t q = 0; q < 3 * d->h; ++q) D[q] = (P64 ? P64[q] : (double)P32[q]) - d->rest_h[q];
}
#endif

/* Offsets of `count` frames (h x 3 each) in the basis precision into Dc: position - rest in double, rounded
 * once to the basis precision. The four input/output type pairs are separate loops so that each one
 * vectorises (a batch item converts FRAME_CHUNK frames; with the type tests inside the loop the scalar
 * conversion was ~10% of a 9.4k-vertex batch). */
static void frame_offsets_c(const cgp_deformer *d, const double *P64, const float *P32, size_t count, void *Dc) {
    const size_t m = 3 * d->h;
    const double *rest = d->rest_h;
    for (size_t f = 0; f < count; ++f) {
        const double *p64 = P64 ? P64 + f * m : NULL;
        const float *p32 = P32 ? P32 + f * m : NULL;
        if (f32_math(d->precision)) {
            float *o = (float *)Dc + f * m;
            if (p64)
#pragma omp simd
                for (size_t q = 0; q < m; ++q) o[q] = (float)(p64[q] - rest[q]);
            else
#pragma omp simd
                for (size_t q = 0; q < m; ++q) o[q] = (float)((double)p32[q] - rest[q]);
        } else {
            double *o = (double *)Dc + f * m;
            if (p64)
#pragma omp simd
                for (size_t q = 0; q < m; ++q) o[q] = p64[q] - rest[q];
            else
#pragma omp simd
                for (size_t q = 0; q < m; ++q) o[q] = (double)p32[q] - rest[q];
        }
    }
}

#if CGP_DEF_X86 && !CGP_RUNTIME /* full library only: the runtime stays within its 200 KB (it uses the 4-row path) */
/* float32 accumulators, 8 rows a step: x, y, z are interleaved as floats with in-lane shuffles (exact), each
 * lane of 4 rows giving (x0 y0 z0 x1) (y1 z1 x2 y2) (z2 x3 y3 z3); each group of 4 is then widened, added to V
 * in double and rounded as the scalar loop does. A third of the shuffles of the double-domain interleave
 * below, none crossing lanes: the write was ~15% of a float32 batch. Ordinary stores: streaming ones (an
 * aligned middle with _mm256_stream_ps) were measured 7-15% slower at every batch size from 2 to 2000 frames
 * (session 7, branch h16nt): the batch writes ~1 GB/s, so its write costs arithmetic in the core, not memory
 * traffic. Returns the rows done. */
__attribute__((target("avx2,fma"))) static size_t write_rows8_f32acc_avx2(const double *V, size_t cnt,
                                                                           const float *a32, size_t R, double *o64,
                                                                           float *o32) {
    size_t r = 0;
    for (; r + 8 <= cnt; r += 8) {
        const __m256 X = _mm256_loadu_ps(a32 + r), Y = _mm256_loadu_ps(a32 + R + r),
                     Z = _mm256_loadu_ps(a32 + 2 * R + r);
        const __m256 xy_lo = _mm256_unpacklo_ps(X, Y); /* x0 y0 x1 y1 per lane */
        const __m256 xy_hi = _mm256_unpackhi_ps(X, Y); /* x2 y2 x3 y3 */
        const __m256 g0 = _mm256_blend_ps(_mm256_permute_ps(xy_lo, _MM_SHUFFLE(2, 0, 1, 0)),
                                          _mm256_permute_ps(Z, _MM_SHUFFLE(0, 0, 0, 0)), 0x44);
        const __m256 g1 = _mm256_blend_ps(_mm256_shuffle_ps(xy_lo, xy_hi, _MM_SHUFFLE(1, 0, 3, 3)), Z, 0x22);
        const __m256 g2 = _mm256_blend_ps(_mm256_permute_ps(xy_hi, _MM_SHUFFLE(3, 3, 2, 3)),
                                          _mm256_permute_ps(Z, _MM_SHUFFLE(3, 0, 0, 2)), 0x99);
        const __m128 grp[6] = {_mm256_castps256_ps128(g0), _mm256_castps256_ps128(g1), _mm256_castps256_ps128(g2),
                               _mm256_extractf128_ps(g0, 1), _mm256_extractf128_ps(g1, 1),
                               _mm256_extractf128_ps(g2, 1)};
        const double *v = V + 3 * r;
        for (int k = 0; k < 6; ++k) {
            const __m256d q = _mm256_add_pd(_mm256_loadu_pd(v + 4 * k), _mm256_cvtps_pd(grp[k]));
            if (o64) _mm256_storeu_pd(o64 + 3 * r + 4 * k, q);
            else _mm_storeu_ps(o32 + 3 * r + 4 * k, _mm256_cvtpd_ps(q));
        }
    }
    return r;
}
#endif

#if CGP_DEF_X86
/* out rows r..r+3 = V + acc, interleaving x, y, z with permutes: the same double arithmetic as the scalar loop. */
__attribute__((target("avx2,fma"))) static size_t write_rows_avx2(const double *V, size_t cnt, const float *a32,
                                                                   const double *a64, size_t R, double *o64,
                                                                   float *o32) {
    size_t r = 0;
    for (; r + 4 <= cnt; r += 4) {
        __m256d X, Y, Z;
        if (a32) {
            X = _mm256_cvtps_pd(_mm_loadu_ps(a32 + r));
            Y = _mm256_cvtps_pd(_mm_loadu_ps(a32 + R + r));
            Z = _mm256_cvtps_pd(_mm_loadu_ps(a32 + 2 * R + r));
        } else {
            X = _mm256_loadu_pd(a64 + r);
            Y = _mm256_loadu_pd(a64 + R + r);
            Z = _mm256_loadu_pd(a64 + 2 * R + r);
        }
        /* (x0 y0 z0 x1) (y1 z1 x2 y2) (z2 x3 y3 z3) */
        __m256d q0 = _mm256_blend_pd(_mm256_blend_pd(_mm256_permute4x64_pd(X, 0x40), _mm256_permute4x64_pd(Y, 0x00), 0x2),
                                     _mm256_permute4x64_pd(Z, 0x00), 0x4);
        __m256d q1 = _mm256_blend_pd(_mm256_blend_pd(_mm256_permute4x64_pd(Y, 0x81), _mm256_permute4x64_pd(Z, 0x04), 0x2),
                                     _mm256_permute4x64_pd(X, 0x20), 0x4);
        __m256d q2 = _mm256_blend_pd(_mm256_blend_pd(_mm256_permute4x64_pd(Z, 0xC2), _mm256_permute4x64_pd(X, 0x0C), 0x2),
                                     _mm256_permute4x64_pd(Y, 0x30), 0x4);
        const double *v = V + 3 * r;
        q0 = _mm256_add_pd(_mm256_loadu_pd(v), q0);
        q1 = _mm256_add_pd(_mm256_loadu_pd(v + 4), q1);
        q2 = _mm256_add_pd(_mm256_loadu_pd(v + 8), q2);
        if (o64) {
            _mm256_storeu_pd(o64 + 3 * r, q0);
            _mm256_storeu_pd(o64 + 3 * r + 4, q1);
            _mm256_storeu_pd(o64 + 3 * r + 8, q2);
        } else {
            _mm_storeu_ps(o32 + 3 * r, _mm256_cvtpd_ps(q0));
            _mm_storeu_ps(o32 + 3 * r + 4, _mm256_cvtpd_ps(q1));
            _mm_storeu_ps(o32 + 3 * r + 8, _mm256_cvtpd_ps(q2));
        }
    }
    return r;
}
#endif

static void write_rows(const cgp_deformer *d, size_t i0, size_t cnt, const float *a32, const double *a64,
                       size_t R, double *o64, float *o32) {
    const double *V = d->V + 3 * i0;
    size_t r0 = 0;
#if CGP_DEF_X86
    if (d->avx2) {
        double *p64 = o64 ? o64 + 3 * i0 : NULL;
        float *p32 = o32 ? o32 + 3 * i0 : NULL;
#if !CGP_RUNTIME
        if (a32) r0 = write_rows8_f32acc_avx2(V, cnt, a32, R, p64, p32);
#endif
        r0 += write_rows_avx2(V + 3 * r0, cnt - r0, a32 ? a32 + r0 : NULL, a64, R, p64 ? p64 + 3 * r0 : NULL,
                              p32 ? p32 + 3 * r0 : NULL);
    }
#endif
    for (size_t r = r0; r < cnt; ++r)
        for (int c = 0; c < 3; ++c) {
            double v = V[3 * r + c] + (a32 ? (double)a32[(size_t)c * R + r] : a64[(size_t)c * R + r]);
            if (o64) o64[3 * (i0 + r) + c] = v;
            else o32[3 * (i0 + r) + c] = (float)v;
        }
}

static void write_handles(const cgp_deformer *d, size_t b, const double *P64, const float *P32, double *o64,
                          float *o32) {
    for (size_t j = d->block_h[b]; j < d->block_h[b + 1]; ++j) {
        size_t v = (size_t)d->hs_vert[j], k = (size_t)d->hs_k[j];
        for (int c = 0; c < 3; ++c) {
            if (o64) o64[3 * v + c] = P64 ? P64[3 * k + c] : (double)P32[3 * k + c];
            else o32[3 * v + c] = P32 ? P32[3 * k + c] : (float)P64[3 * k + c];
        }
    }
}

/* Rows of block b for nfr (1 or 2) frames: offsets D[f] in the basis precision, positions P64/P32[f], outputs
 * o64/o32[f]; then the exact handle rows. */
static void basis_block(const cgp_deformer *d, size_t b, int nfr, const void *const *D, const double *const *P64,
                        const float *const *P32, double *const *o64, float *const *o32) {
    const size_t R = d->R, h = d->h, n = d->n;
    size_t p0 = b * (BLOCK_ROWS / R), p1 = p0 + BLOCK_ROWS / R;
    if (p1 > d->npanels) p1 = d->npanels;
    for (size_t p = p0; p < p1; ++p) {
        size_t i0 = p * R, cnt = n - i0 < R ? n - i0 : R;
        if (d->precision == CGP_DEFORMER_FLOAT16) {
            float acc[2][3][R32];
            const uint16_t *Wt = (const uint16_t *)d->W + p * h * R;
            for (int f = 0; f < nfr; ++f) {
#if CGP_DEF_X86
                if (d->avx2 && d->f16c) panel_f16_avx2(Wt, h, D[f], acc[f]);
                else
#endif
                    panel_f16_generic(Wt, h, D[f], acc[f]);
            }
            for (int f = 0; f < nfr; ++f) write_rows(d, i0, cnt, &acc[f][0][0], NULL, R, o64[f], o32[f]);
        } else if (d->precision == CGP_DEFORMER_FLOAT32) {
            float acc[2][3][R32];
            const float *Wt = (const float *)d->W + p * h * R;
#if CGP_DEF_X86
            if (nfr == 2 && d->avx512) panel2_f32_avx512(Wt, h, D[0], D[1], acc[0], acc[1]);
            else
#endif
                for (int f = 0; f < nfr; ++f) {
#if CGP_DEF_X86
                    if (d->avx2) panel_f32_avx2(Wt, h, D[f], acc[f]);
                    else
#endif
                        panel_f32_generic(Wt, h, D[f], acc[f]);
                }
            for (int f = 0; f < nfr; ++f) write_rows(d, i0, cnt, &acc[f][0][0], NULL, R, o64[f], o32[f]);
        } else {
            double acc[2][3][R64];
            const double *Wt = (const double *)d->W + p * h * R;
#if CGP_DEF_X86
            if (nfr == 2 && d->avx512) panel2_f64_avx512(Wt, h, D[0], D[1], acc[0], acc[1]);
            else
#endif
                for (int f = 0; f < nfr; ++f) {
#if CGP_DEF_X86
                    if (d->avx2) panel_f64_avx2(Wt, h, D[f], acc[f]);
                    else
#endif
                        panel_f64_generic(Wt, h, D[f], acc[f]);
                }
            for (int f = 0; f < nfr; ++f) write_rows(d, i0, cnt, NULL, &acc[f][0][0], R, o64[f], o32[f]);
        }
    }
    for (int f = 0; f < nfr; ++f) write_handles(d, b, P64[f], P32[f], o64[f], o32[f]);
}

#if !CGP_RUNTIME
/* One frame in solve mode with the workspaces of slot sl. */
static int solve_frame(const cgp_deformer *d, slot *sl, const double *P64, const float *P32, double *o64,
                       float *o32) {
    const size_t nf = d->nf, h = d->h;
    double *D = sl->D;
    frame_offsets(d, P64, P32, D);
    double *B = sl->B->x;
    memset(B, 0, 3 * nf * sizeof *B);
    const SuiteSparse_long *Ap = d->Afc->p, *Ai = d->Afc->i;
    const double *Ax = d->Afc->x;
    for (size_t k = 0; k < h; ++k) { /* B = -A_fc d_c */
        double dx = D[3 * k], dy = D[3 * k + 1], dz = D[3 * k + 2];
        for (SuiteSparse_long p = Ap[k]; p < Ap[k + 1]; ++p) {
            size_t i = (size_t)Ai[p];
            B[i] -= Ax[p] * dx;
            B[i + nf] -= Ax[p] * dy;
            B[i + 2 * nf] -= Ax[p] * dz;
        }
    }
    if (!cholmod_l_solve2(CHOLMOD_A, d->L, sl->B, NULL, &sl->X, NULL, &sl->Y, &sl->E, &sl->cm)) return 0;
    const double *X = sl->X->x;
    const size_t ld = sl->X->d;
    for (size_t v = 0; v < d->n; ++v) {
        int64_t q = d->free_of[v];
        if (q >= 0) {
            for (int c = 0; c < 3; ++c) {
                double val = d->V[3 * v + c] + X[(size_t)q + (size_t)c * ld];
                if (o64) o64[3 * v + c] = val;
                else o32[3 * v + c] = (float)val;
            }
        } else {
            size_t k = (size_t)(-1 - q);
            for (int c = 0; c < 3; ++c) {
                if (o64) o64[3 * v + c] = P64 ? P64[3 * k + c] : (double)P32[3 * k + c];
                else o32[3 * v + c] = P32 ? P32[3 * k + c] : (float)P64[3 * k + c];
            }
        }
    }
    return 1;
}
#endif /* !CGP_RUNTIME */

/* The work items of deform_any: row blocks (basis mode) or frames (solve mode). */
typedef struct deform_ctx {
    cgp_deformer *d;
    size_t frames;
    const double *H64;
    const float *H32;
    double *o64;
    float *o32;
    atomic_int failed;
} deform_ctx;

/* Row blocks [b0, b1) of one frame, whose offsets are already in slot 0's Dc (read only here). */
static void deform_blocks_one(void *vctx, int lane, size_t b0, size_t b1) {
    deform_ctx *cx = vctx;
    const void *D[1] = {cx->d->slots[0].Dc};
    double *O64[1] = {cx->o64};
    float *O32[1] = {cx->o32};
    for (size_t b = b0; b < b1; ++b) basis_block(cx->d, b, 1, D, &cx->H64, &cx->H32, O64, O32);
}

/* Items [q0, q1) of a batch: item q is row block q / nfc over frame chunk q % nfc (nfc chunks of FRAME_CHUNK
 * frames), so a lane taking consecutive items keeps the block's W in cache, and an item is short (~50 us at
 * 9.4k vertices, 90 handles): a helper preempted inside one holds the caller up that little. */
static void deform_blocks_batch(void *vctx, int lane, size_t q0, size_t q1) {
    deform_ctx *cx = vctx;
    const cgp_deformer *d = cx->d;
    const size_t h = d->h, n = d->n, frames = cx->frames, nfc = (frames + FRAME_CHUNK - 1) / FRAME_CHUNK;
    const size_t esz = f32_math(d->precision) ? sizeof(float) : sizeof(double); /* offsets */
    const double *H64 = cx->H64;
    const float *H32 = cx->H32;
    char *Dc = d->slots[lane].Dc;
    for (size_t q = q0; q < q1; ++q) {
        const size_t b = q / nfc;
        {
            const size_t f0 = (q % nfc) * FRAME_CHUNK;
            size_t cnt = frames - f0 < FRAME_CHUNK ? frames - f0 : FRAME_CHUNK;
            frame_offsets_c(d, H64 ? H64 + f0 * 3 * h : NULL, H32 ? H32 + f0 * 3 * h : NULL, cnt, Dc);
            for (size_t f = f0; f < f0 + cnt; f += 2) {
                int nfr = f + 1 < f0 + cnt ? 2 : 1;
                const void *D[2];
                const double *P64[2];
                const float *P32[2];
                double *O64[2];
                float *O32[2];
                for (int k = 0; k < nfr; ++k) {
                    D[k] = Dc + (f + (size_t)k - f0) * 3 * h * esz;
                    P64[k] = H64 ? H64 + (f + (size_t)k) * 3 * h : NULL;
                    P32[k] = H32 ? H32 + (f + (size_t)k) * 3 * h : NULL;
                    O64[k] = cx->o64 ? cx->o64 + (f + (size_t)k) * 3 * n : NULL;
                    O32[k] = cx->o32 ? cx->o32 + (f + (size_t)k) * 3 * n : NULL;
                }
                basis_block(d, b, nfr, D, P64, P32, O64, O32);
            }
        }
    }
}

#if !CGP_RUNTIME
/* Frames [f0, f1) in solve mode on the lane's CHOLMOD workspaces. */
static void deform_frames_solve(void *vctx, int lane, size_t f0, size_t f1) {
    deform_ctx *cx = vctx;
    cgp_deformer *d = cx->d;
    const size_t h = d->h, n = d->n;
    for (size_t f = f0; f < f1; ++f)
        if (!solve_frame(d, &d->slots[lane], cx->H64 ? cx->H64 + f * 3 * h : NULL, cx->H32 ? cx->H32 + f * 3 * h : NULL,
                         cx->o64 ? cx->o64 + f * 3 * n : NULL, cx->o32 ? cx->o32 + f * 3 * n : NULL))
            atomic_store(&cx->failed, 1);
}
#endif

#define DEFORMER_PROGRESS_BLOCK 256 /* frames per progress block of the batch calls */

/* Frames [0, frames) of validated input, all at once (the whole call, or one progress block of a batch). */
static cgp_status deform_run(cgp_deformer *d, size_t frames, const double *H64, const float *H32, double *o64,
                             float *o32, int threads, int batch, cgp_error *err) {
    int req = threads > 0 && threads < d->nslots ? threads : d->nslots; /* (workspaces were made for nslots) */
    deform_ctx cx = {.d = d, .frames = frames, .H64 = H64, .H32 = H32, .o64 = o64, .o32 = o32};
    atomic_init(&cx.failed, 0);
    /* batch calls take the caller's parallel-for; a single frame never does (it must not wait for a worker) */
    const cgp_parallel_for *pf = batch ? &d->pf : NULL;
    if (d->mode == CGP_DEFORMER_MODE_BASIS) {
        int nt = cgp_thread_count(req, d->nblocks);
        if (nt > d->nslots) nt = d->nslots;
        if ((double)frames * (double)d->n * (double)d->h < SERIAL_WORK) nt = 1; /* waking a helper costs more than it saves */
        if (frames == 1) {
            frame_offsets_c(d, H64, H32, 1, d->slots[0].Dc);
#if !CGP_RUNTIME
            if (nt > 1 && d->team) {
                const int way = cgp_frame_policy_choose(&d->policy);
                const double t0 = cgp_seconds();
                cgp_parallel_chunks(NULL, way ? d->team : NULL, way ? nt : 1, d->nblocks, 1, deform_blocks_one, &cx);
                cgp_frame_policy_record(&d->policy, way, 1e6 * (cgp_seconds() - t0));
            } else
#endif
                cgp_parallel_chunks(NULL, NULL, 1, d->nblocks, 1, deform_blocks_one, &cx);
        } else {
            const size_t nfc = (frames + FRAME_CHUNK - 1) / FRAME_CHUNK;
            cgp_parallel_chunks(pf, d->team, nt, d->nblocks * nfc, 1, deform_blocks_batch, &cx);
        }
    } else {
#if CGP_RUNTIME
        atomic_store(&cx.failed, 1); /* unreachable: the runtime only makes basis-mode deformers (from face files) */
#else
        int nt = cgp_thread_count(req, frames);
        if (nt > d->nslots) nt = d->nslots;
        cgp_parallel_chunks(pf, d->team, nt, frames, 4, deform_frames_solve, &cx);
#endif
    }
    int failed = atomic_load(&cx.failed);
    if (d->mode != CGP_DEFORMER_MODE_BASIS) {
        if (failed) return cgp_fail(err, CGP_ERR_INTERNAL, "deform: CHOLMOD solve failed");
    }
    cgp_ok(err);
    return CGP_OK;
}

/* 1 when a frame's handle lies beyond DEFORM_BIG from its rest position: 3 h compares a frame. */
static int offsets_huge(const cgp_deformer *d, size_t frames, const double *H64, const float *H32) {
    const size_t m = 3 * d->h;
    for (size_t f = 0; f < frames; ++f)
        for (size_t q = 0; q < m; ++q)
            if (!(fabs((H64 ? H64[f * m + q] : (double)H32[f * m + q]) - d->rest_h[q]) <= DEFORM_BIG)) return 1;
    return 0;
}

static cgp_status deform_checked(cgp_deformer *d, size_t frames, const double *H64, const float *H32, double *o64,
                                 float *o32, int threads, int batch, cgp_error *err);

/* Offsets or rest positions beyond DEFORM_BIG (a unit mistaken; float32 ends at 3.4e38, and the basis's float32 and
 * float16 kernels accumulate in float32) can overflow: such a call checks its output and refuses a non-finite
 * vertex (CGP_ERR_NONFINITE) rather than return it as CGP_OK. Ordinary frames pay the 3 h compares only. */
static cgp_status deform_any(cgp_deformer *d, size_t frames, const double *H64, const float *H32, double *o64,
                             float *o32, int threads, int batch, cgp_error *err) {
    CGP_TRY(deform_checked(d, frames, H64, H32, o64, o32, threads, batch, err));
    if (d->huge || offsets_huge(d, frames, H64, H32))
        for (size_t i = 0; i < frames * 3 * d->n; ++i)
            if (!isfinite(o64 ? o64[i] : (double)o32[i]))
                return cgp_fail(err, CGP_ERR_NONFINITE, "deform: frame %zu, vertex %zu overflows: its handles or rest "
                                "positions are too far out for the deformer's %s arithmetic", i / (3 * d->n),
                                i % (3 * d->n) / 3, d->precision == CGP_DEFORMER_FLOAT64 ? "float64" : "float32");
    return CGP_OK;
}

static cgp_status deform_checked(cgp_deformer *d, size_t frames, const double *H64, const float *H32, double *o64,
                                 float *o32, int threads, int batch, cgp_error *err) {
    CGP_CHECK_NOT_NULL(err, d, "d");
    CGP_CHECK_NOT_NULL(err, (H64 ? (const void *)H64 : (const void *)H32), batch ? "H" : "handle_positions");
    CGP_CHECK_NOT_NULL(err, (o64 ? (void *)o64 : (void *)o32), batch ? "out" : "vertices_out");
    if (threads < 0) return cgp_fail(err, CGP_ERR_INVALID_ARG, "threads must be >= 0 (got %d)", threads);
    const size_t h = d->h, n = d->n;
    size_t total;
    CGP_TRY(cgp_check_mul(frames, 3 * h, &total, batch ? "H" : "handle_positions", err));
    size_t tmp;
    CGP_TRY(cgp_check_mul(frames, 3 * n, &tmp, batch ? "out" : "vertices_out", err));
    if (H64) CGP_TRY(cgp_check_finite_rows(H64, frames, h, 3, 0, batch ? "H" : "handle_positions", "handle", err));
    else CGP_TRY(cgp_check_finite_rows_f(H32, frames, h, 3, 0, batch ? "H" : "handle_positions", "handle", err));
    if (frames == 0) {
        cgp_ok(err);
        return CGP_OK;
    }
    if (!batch || !d->progress) return deform_run(d, frames, H64, H32, o64, o32, threads, batch, err);
    /* Blocks of DEFORMER_PROGRESS_BLOCK frames with the callback between them; frames are independent, so the
     * result is bit-identical to one run. */
    for (size_t b0 = 0; b0 < frames; b0 += DEFORMER_PROGRESS_BLOCK) {
        const size_t nb = frames - b0 < DEFORMER_PROGRESS_BLOCK ? frames - b0 : DEFORMER_PROGRESS_BLOCK;
        CGP_TRY(deform_run(d, nb, H64 ? H64 + b0 * 3 * h : NULL, H32 ? H32 + b0 * 3 * h : NULL,
                           o64 ? o64 + b0 * 3 * n : NULL, o32 ? o32 + b0 * 3 * n : NULL, threads, batch, err));
        if (d->progress(d->progress_user, (double)(b0 + nb) / (double)frames))
            return cgp_fail(err, CGP_ERR_CANCELLED, "deform_batch: cancelled by the progress callback after %zu of %zu frames",
                            b0 + nb, frames);
    }
    cgp_ok(err);
    return CGP_OK;
}

cgp_status cgp_deformer_set_progress(cgp_deformer *d, cgp_progress_fn progress, void *user, cgp_error *err) {
    CGP_CHECK_NOT_NULL(err, d, "d");
    d->progress = progress;
    d->progress_user = progress ? user : NULL;
    cgp_ok(err);
    return CGP_OK;
}

cgp_status cgp_deformer_deform(cgp_deformer *d, const double *handle_positions, double *vertices_out,
                               cgp_error *err) {
    CGP_CHECK_NOT_NULL(err, handle_positions, "handle_positions");
    CGP_CHECK_NOT_NULL(err, vertices_out, "vertices_out");
    return deform_any(d, 1, handle_positions, NULL, vertices_out, NULL, 0, 0, err);
}

cgp_status cgp_deformer_deform_f32(cgp_deformer *d, const float *handle_positions, float *vertices_out,
                                   cgp_error *err) {
    CGP_CHECK_NOT_NULL(err, handle_positions, "handle_positions");
    CGP_CHECK_NOT_NULL(err, vertices_out, "vertices_out");
    return deform_any(d, 1, NULL, handle_positions, NULL, vertices_out, 0, 0, err);
}

cgp_status cgp_deformer_deform_batch(cgp_deformer *d, size_t frames, const double *H, double *out, int threads,
                                     cgp_error *err) {
    CGP_CHECK_NOT_NULL(err, H, "H");
    CGP_CHECK_NOT_NULL(err, out, "out");
    return deform_any(d, frames, H, NULL, out, NULL, threads, 1, err);
}

cgp_status cgp_deformer_deform_batch_f32(cgp_deformer *d, size_t frames, const float *H, float *out, int threads,
                                         cgp_error *err) {
    CGP_CHECK_NOT_NULL(err, H, "H");
    CGP_CHECK_NOT_NULL(err, out, "out");
    return deform_any(d, frames, NULL, H, NULL, out, threads, 1, err);
}

/* ------------------------------------------------------------------------------------------------ */
/* accessors                                                                                        */
/* ------------------------------------------------------------------------------------------------ */

size_t cgp_deformer_n_vertices(const cgp_deformer *d) { return d ? d->n : 0; }
size_t cgp_deformer_n_handles(const cgp_deformer *d) { return d ? d->h : 0; }
int cgp_deformer_mode_in_use(const cgp_deformer *d) { return d ? d->mode : CGP_DEFORMER_MODE_AUTO; }
int cgp_deformer_precision_in_use(const cgp_deformer *d) { return d ? d->precision : CGP_DEFORMER_FLOAT32; }
size_t cgp_deformer_dropped_faces(const cgp_deformer *d) { return d ? d->dropped : 0; }

cgp_status cgp_deformer_handles(const cgp_deformer *d, int64_t *out, cgp_error *err) {
    CGP_CHECK_NOT_NULL(err, d, "d");
    CGP_CHECK_NOT_NULL(err, out, "out");
    memcpy(out, d->handles, d->h * sizeof *out);
    cgp_ok(err);
    return CGP_OK;
}

cgp_status cgp_deformer_info_get(const cgp_deformer *d, cgp_deformer_info *info, cgp_error *err) {
    CGP_CHECK_NOT_NULL(err, d, "d");
    CGP_CHECK_NOT_NULL(err, info, "info");
    *info = d->info;
    cgp_ok(err);
    return CGP_OK;
}

cgp_status cgp_deformer_basis(const cgp_deformer *d, double *out, cgp_error *err) {
    CGP_CHECK_NOT_NULL(err, d, "d");
    CGP_CHECK_NOT_NULL(err, out, "out");
    if (!d->W) return cgp_fail(err, CGP_ERR_BAD_STATE, "basis: this deformer is in solve mode (no basis)");
    const size_t R = d->R, h = d->h;
    for (size_t i = 0; i < d->n; ++i) {
        size_t base = (i / R) * h * R + i % R;
        for (size_t k = 0; k < h; ++k)
            out[i * h + k] = d->precision == CGP_DEFORMER_FLOAT32   ? (double)((const float *)d->W)[base + k * R]
                             : d->precision == CGP_DEFORMER_FLOAT64 ? ((const double *)d->W)[base + k * R]
                                                                    : (double)half_to_float(((const uint16_t *)d->W)[base + k * R]);
    }
    cgp_ok(err);
    return CGP_OK;
}

cgp_status cgp_deformer_basis_f32(const cgp_deformer *d, float *out, cgp_error *err) {
    CGP_CHECK_NOT_NULL(err, d, "d");
    CGP_CHECK_NOT_NULL(err, out, "out");
    if (!d->W) return cgp_fail(err, CGP_ERR_BAD_STATE, "basis: this deformer is in solve mode (no basis)");
    const size_t R = d->R, h = d->h;
    for (size_t i = 0; i < d->n; ++i) {
        size_t base = (i / R) * h * R + i % R;
        for (size_t k = 0; k < h; ++k)
            out[i * h + k] = d->precision == CGP_DEFORMER_FLOAT32   ? ((const float *)d->W)[base + k * R]
                             : d->precision == CGP_DEFORMER_FLOAT64 ? (float)((const double *)d->W)[base + k * R]
                                                                    : half_to_float(((const uint16_t *)d->W)[base + k * R]);
    }
    cgp_ok(err);
    return CGP_OK;
}

/* ------------------------------------------------------------------------------------------------ */
/* the basis in a face file (face.c), and deformers sharing one basis                               */
/* ------------------------------------------------------------------------------------------------ */

cgp_status cgp_deformer_write_basis(const cgp_deformer *d, cgp_writer *w, cgp_error *err) {
    CGP_CHECK_NOT_NULL(err, d, "deformer");
    if (d->mode != CGP_DEFORMER_MODE_BASIS || !d->W)
        return cgp_fail(err, CGP_ERR_BAD_STATE, "face: the deformer is in solve mode (a face carries a basis)");
    cgp_write_u64(w, (uint64_t)d->n);
    cgp_write_u64(w, (uint64_t)d->h);
    cgp_write_u32(w, (uint32_t)d->precision);
    cgp_write_u64(w, (uint64_t)d->dropped);
    cgp_write_f64s(w, d->V, 3 * d->n);
    cgp_write_i64s(w, d->handles, d->h);
    /* W row-major (n x h) in its precision, independent of the in-memory panel layout */
    const size_t R = d->R, h = d->h;
    for (size_t i = 0; i < d->n; ++i) {
        const size_t base = (i / R) * h * R + i % R;
        if (d->precision == CGP_DEFORMER_FLOAT32)
            for (size_t k = 0; k < h; ++k) {
                uint32_t bits;
                memcpy(&bits, (const float *)d->W + base + k * R, sizeof bits);
                cgp_write_u32(w, bits);
            }
        else if (d->precision == CGP_DEFORMER_FLOAT16)
            for (size_t k = 0; k < h; ++k) cgp_write_u16(w, ((const uint16_t *)d->W)[base + k * R]);
        else
            for (size_t k = 0; k < h; ++k) cgp_write_f64(w, ((const double *)d->W)[base + k * R]);
    }
    return cgp_writer_status(w, err);
}

static cgp_status basis_fail(cgp_reader *r, cgp_error *err, const char *what) {
    r->failed = 1;
    return cgp_fail(err, CGP_ERR_BAD_FORMAT, "%s: deformer basis %s", r->what ? r->what : "input", what);
}

static cgp_deformer *new_basis_deformer(const cgp_allocator *al, size_t n, size_t h, int precision, int threads) {
    cgp_deformer *d = cgp_calloc_array(al, 1, sizeof *d);
    if (!d) return NULL;
    d->alloc = *al;
    d->n = n;
    d->h = h;
    d->nf = n - h;
    d->precision = precision;
    d->R = f32_math(precision) ? R32 : R64;
    d->npanels = (n + d->R - 1) / d->R;
    d->nblocks = (n + BLOCK_ROWS - 1) / BLOCK_ROWS;
    d->mode = CGP_DEFORMER_MODE_BASIS;
    d->threads = threads;
    d->nslots = cgp_thread_count(threads, (size_t)-1);
    detect_simd(d);
    return d;
}

CGP_COLD
cgp_status cgp_deformer_read_basis(cgp_reader *r, const cgp_allocator *allocator, int threads, cgp_deformer **out,
                                   cgp_error *err) {
    CGP_CHECK_NOT_NULL(err, out, "out");
    *out = NULL;
    if (threads < 0) return cgp_fail(err, CGP_ERR_INVALID_ARG, "threads must be >= 0 (got %d)", threads);
    const uint64_t n64 = cgp_read_u64(r), h64 = cgp_read_u64(r);
    const uint32_t precision = cgp_read_u32(r);
    const uint64_t dropped = cgp_read_u64(r);
    CGP_TRY(cgp_reader_status(r, err));
    if (n64 < 3 || h64 < 1 || h64 >= n64 || n64 > INT32_MAX)
        return basis_fail(r, err, "sizes are inconsistent (need 1 <= handles < vertices < 2^31)");
    if (precision != CGP_DEFORMER_FLOAT32 && precision != CGP_DEFORMER_FLOAT64 && precision != CGP_DEFORMER_FLOAT16)
        return basis_fail(r, err, "precision is not float32, float64 or float16");
    const size_t n = (size_t)n64, h = (size_t)h64, esz = basis_elem_size((int)precision);
    /* everything that follows must fit in what is left, before anything is allocated */
    const size_t left = r->size - r->pos;
    if (n > left / 24 || h > left / 8 || 24 * n + 8 * h > left || (left - 24 * n - 8 * h) / esz / h < n)
        return basis_fail(r, err, "is truncated");
    cgp_allocator al = cgp_allocator_or_default(allocator);
    cgp_deformer *d = new_basis_deformer(&al, n, h, (int)precision, threads);
    if (!d) return cgp_fail(err, CGP_ERR_OUT_OF_MEMORY, "face: out of memory");
    d->dropped = (size_t)dropped;
    cgp_status st = CGP_OK;
    double *V = cgp_alloc_array(&al, 3 * n, sizeof(double));
    int64_t *handles = cgp_alloc_array(&al, h, sizeof(int64_t));
    unsigned char *seen = cgp_calloc_array(&al, n, 1);
    if (!V || !handles || !seen) {
        st = cgp_fail(err, CGP_ERR_OUT_OF_MEMORY, "face: out of memory");
        goto done;
    }
    cgp_read_f64s(r, V, 3 * n);
    cgp_read_i64s(r, handles, h);
    if ((st = cgp_reader_status(r, err)) != CGP_OK) goto done;
    for (size_t i = 0; i < 3 * n; ++i)
        if (!isfinite(V[i])) {
            st = basis_fail(r, err, "rest positions hold NaN or Inf");
            goto done;
        }
    for (size_t k = 0; k < h; ++k) {
        if (handles[k] < 0 || (uint64_t)handles[k] >= n64 || seen[handles[k]]) {
            st = basis_fail(r, err, "handles are out of range or repeated");
            goto done;
        }
        seen[handles[k]] = 1;
    }
    d->W = cgp_calloc_array(&al, d->npanels * h * d->R, esz);
    if (!d->W || !alloc_tables(d, V, handles)) {
        st = cgp_fail(err, CGP_ERR_OUT_OF_MEMORY, "face: out of memory (basis of %zu x %zu)", n, h);
        goto done;
    }
    {
        const size_t R = d->R;
        for (size_t i = 0; i < n && st == CGP_OK; ++i) {
            const size_t base = (i / R) * h * R + i % R;
            const int64_t q = d->free_of[i]; /* -1 - k at handle k: its row must be the unit row e_k */
            for (size_t k = 0; k < h; ++k) {
                double v;
                if (precision == CGP_DEFORMER_FLOAT32) {
                    uint32_t bits = cgp_read_u32(r);
                    float f;
                    memcpy(&f, &bits, sizeof f);
                    ((float *)d->W)[base + k * R] = f;
                    v = f;
                } else if (precision == CGP_DEFORMER_FLOAT16) {
                    uint16_t bits = cgp_read_u16(r);
                    ((uint16_t *)d->W)[base + k * R] = bits;
                    v = half_to_float(bits);
                } else {
                    v = cgp_read_f64(r);
                    ((double *)d->W)[base + k * R] = v;
                }
                if (!isfinite(v)) {
                    st = basis_fail(r, err, "holds NaN or Inf");
                    break;
                }
                d->huge |= !(fabs(v) <= 1e6);
                if (q < 0 && v != ((size_t)(-1 - q) == k ? 1.0 : 0.0)) {
                    st = basis_fail(r, err, "row of a handle is not its unit row");
                    break;
                }
            }
        }
        if (st == CGP_OK) st = cgp_reader_status(r, err);
    }
    if (st == CGP_OK) st = alloc_slots(d, err);
    if (st == CGP_OK) {
        d->info.basis_bytes = d->npanels * h * d->R * esz;
        d->info.total_bytes = d->info.basis_bytes + n * (3 * sizeof(double) + sizeof(int64_t)) + h * 6 * sizeof(double);
    }
done:
    cgp_free(&al, V);
    cgp_free(&al, handles);
    cgp_free(&al, seen);
    if (st != CGP_OK) {
        cgp_deformer_destroy(d);
        return st;
    }
    *out = d;
    return CGP_OK;
}

cgp_status cgp_deformer_rest(const cgp_deformer *d, double *out, cgp_error *err) {
    CGP_CHECK_NOT_NULL(err, d, "deformer");
    CGP_CHECK_NOT_NULL(err, out, "out");
    memcpy(out, d->V, 3 * d->n * sizeof *out);
    return CGP_OK;
}

cgp_status cgp_deformer_share(const cgp_deformer *src, int threads, const cgp_allocator *allocator,
                              const cgp_parallel_for *pf, cgp_deformer **out, cgp_error *err) {
    CGP_CHECK_NOT_NULL(err, out, "out");
    *out = NULL;
    CGP_CHECK_NOT_NULL(err, src, "deformer");
    if (src->mode != CGP_DEFORMER_MODE_BASIS)
        return cgp_fail(err, CGP_ERR_BAD_STATE, "deformer: only a basis-mode deformer can be shared");
    if (threads < 0) return cgp_fail(err, CGP_ERR_INVALID_ARG, "threads must be >= 0 (got %d)", threads);
    cgp_allocator al = cgp_allocator_or_default(allocator);
    cgp_deformer *d = cgp_calloc_array(&al, 1, sizeof *d);
    if (!d) return cgp_fail(err, CGP_ERR_OUT_OF_MEMORY, "deformer: out of memory");
    *d = *src; /* the read-only arrays, by pointer */
    d->alloc = al;
    d->shared = 1;
#if !CGP_RUNTIME
    d->cm_started = 0; /* the factor and A_fc stay with src */
    d->L = NULL;
    d->Afc = NULL;
#endif
    d->threads = threads;
    d->nslots = cgp_thread_count(threads, (size_t)-1);
    d->slots = NULL;
    /* the team and the frame policy are per handle (src's helpers serve src's calls only) */
    d->team = NULL;
#if !CGP_RUNTIME
    memset(&d->policy, 0, sizeof d->policy);
#endif
    d->pf = *pf;        /* so is the batch executor (this handle's caller's, not src's) */
    d->progress = NULL; /* and the progress callback (src's receiver is not this handle's) */
    d->progress_user = NULL;
    d->team = d->nslots > 1 ? cgp_team_create(&d->alloc, d->nslots - 1) : NULL; /* NULL: serial */
    cgp_status st = alloc_slots(d, err);
    if (st != CGP_OK) {
        cgp_deformer_destroy(d);
        return st;
    }
    *out = d;
    return CGP_OK;
}
