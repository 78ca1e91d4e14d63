/* Issue 16's third way for the deformer's frame to move less memory, measured and not adopted yet: a
 * sparsified basis, against the library's dense float32 and float16 bases (threads=1, so kernels are compared,
 * not threading). The thin-shell basis W (n x h) is a partition of unity whose entries fall off with the
 * distance from a handle; for each block of 8 consecutive vertices, the handles whose weight at one of them
 * is above tau times that vertex's largest are kept (the union, so the block stays a dense 8 x c product),
 * stored as float16 values and 8-bit handle indices. Error bound per vertex: the dropped weights' sum times
 * the largest handle offset (plus float16's rounding), printed beside the error measured against the dense
 * float32 frame. Timed two ways, the kernels alternating call by call: back to back (the basis in the caches)
 * and one call every 16 ms with the process asleep between (an engine's cadence: on this VM the basis is
 * then read from memory). The prototype kernel lives here only (AVX2 + F16C + FMA); the library has none.
 * Usage: bench_sparse_basis [path/to/neutral.obj]   (the ICT face from ../shared when present, else a grid) */
#define _DEFAULT_SOURCE
#include <immintrin.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "bench_common.h"
#include "bench_mesh.h"

enum { BLOCK = 8 };

typedef struct sparse_basis {
    size_t n, h, nblocks;
    uint32_t *start; /* block b's handles at idx[start[b] .. start[b + 1]), its values at val[BLOCK * start[b]] */
    uint8_t *idx;
    uint16_t *val;   /* float16, for each kept handle the block's 8 rows side by side */
    double bound;    /* max over vertices of the dropped weights' |sum| bound: sum of |W_vm| dropped */
    double density;  /* kept entries / (n h) */
} sparse_basis;

__attribute__((target("f16c"))) static uint16_t to_half(float x) {
    return (uint16_t)_mm_extract_epi16(_mm_cvtps_ph(_mm_set_ss(x), _MM_FROUND_TO_NEAREST_INT), 0);
}

static sparse_basis sparsify(const float *W, size_t n, size_t h, double tau) {
    sparse_basis s = {n, h, (n + BLOCK - 1) / BLOCK, NULL, NULL, NULL, 0, 0};
    s.start = calloc(s.nblocks + 1, sizeof *s.start);
    s.idx = malloc(s.nblocks * h);
    s.val = malloc(s.nblocks * h * BLOCK * sizeof *s.val);
    unsigned char *keep = malloc(h);
    size_t kept = 0;
    for (size_t b = 0; b < s.nblocks; ++b) {
        memset(keep, 0, h);
        for (size_t v = b * BLOCK; v < (b + 1) * BLOCK && v < n; ++v) {
            float mx = 0;
            for (size_t m = 0; m < h; ++m) mx = fmaxf(mx, fabsf(W[v * h + m]));
            for (size_t m = 0; m < h; ++m) keep[m] |= fabsf(W[v * h + m]) > tau * mx;
        }
        uint32_t c = s.start[b];
        for (size_t m = 0; m < h; ++m) {
            if (!keep[m]) continue;
            s.idx[c] = (uint8_t)m;
            for (int r = 0; r < BLOCK; ++r) {
                size_t v = b * BLOCK + (size_t)r;
                s.val[(size_t)c * BLOCK + (size_t)r] = to_half(v < n ? W[v * h + m] : 0.0f);
            }
            ++c;
        }
        s.start[b + 1] = c;
        for (size_t v = b * BLOCK; v < (b + 1) * BLOCK && v < n; ++v) {
            double dropped = 0;
            for (size_t m = 0; m < h; ++m) dropped += keep[m] ? 0.0 : fabs(W[v * h + m]);
            s.bound = fmax(s.bound, dropped);
        }
        kept += (size_t)(c - s.start[b]) * BLOCK;
    }
    s.density = (double)kept / ((double)s.nblocks * BLOCK * (double)h);
    free(keep);
    return s;
}

/* out = rest + W (H - rest_h), one frame: per block, acc (8 rows x, y, z) += W[rows, m] * offset_m. */
__attribute__((target("avx2,f16c,fma"))) static void sparse_frame(const sparse_basis *s, const float *rest,
                                                                  const float *rest_h, const float *H,
                                                                  float *off, float *out) {
    for (size_t m = 0; m < 3 * s->h; ++m) off[m] = H[m] - rest_h[m];
    for (size_t b = 0; b < s->nblocks; ++b) {
        __m256 ax = _mm256_setzero_ps(), ay = ax, az = ax;
        for (uint32_t c = s->start[b]; c < s->start[b + 1]; ++c) {
            __m256 w = _mm256_cvtph_ps(_mm_loadu_si128((const __m128i *)(s->val + (size_t)c * BLOCK)));
            const float *o = off + 3 * (size_t)s->idx[c];
            ax = _mm256_fmadd_ps(w, _mm256_broadcast_ss(o), ax);
            ay = _mm256_fmadd_ps(w, _mm256_broadcast_ss(o + 1), ay);
            az = _mm256_fmadd_ps(w, _mm256_broadcast_ss(o + 2), az);
        }
        float x[BLOCK], y[BLOCK], z[BLOCK];
        _mm256_storeu_ps(x, ax), _mm256_storeu_ps(y, ay), _mm256_storeu_ps(z, az);
        for (size_t r = 0, v = b * BLOCK; r < BLOCK && v < s->n; ++r, ++v) {
            out[3 * v] = rest[3 * v] + x[r];
            out[3 * v + 1] = rest[3 * v + 1] + y[r];
            out[3 * v + 2] = rest[3 * v + 2] + z[r];
        }
    }
}

#define CALLS 3000
#define SPACED 150

int main(int argc, char **argv) {
    if (!__builtin_cpu_supports("avx2") || !__builtin_cpu_supports("fma") || !__builtin_cpu_supports("f16c")) {
        printf("bench_sparse_basis: skipped (the prototype kernel needs AVX2, FMA and F16C)\n");
        return 0;
    }
    mesh g;
    const int have = ict_or_grid(argc > 1 ? argv[1] : NULL, &g, 97, 97);
    const size_t nh = 90, frames = 500, n = g.n;
    int64_t *hs = farthest(&g, nh);
    const double scale = mesh_scale(&g);
    float *H = malloc(frames * 3 * nh * sizeof(float)), *rest = malloc(3 * n * sizeof(float));
    float *rest_h = malloc(3 * nh * sizeof(float)), *off = malloc(3 * nh * sizeof(float));
    float *ref = malloc(3 * n * sizeof(float)), *out = malloc(3 * n * sizeof(float));
    for (size_t i = 0; i < 3 * n; ++i) rest[i] = (float)g.V[i];
    for (size_t k = 0; k < nh; ++k)
        for (int c = 0; c < 3; ++c) rest_h[3 * k + c] = (float)g.V[3 * (size_t)hs[k] + c];
    unsigned long long st = 1; /* offsets of 1% of the face, as bench_contention's frames */
    for (size_t i = 0; i < frames * 3 * nh; ++i) H[i] = rest_h[i % (3 * nh)] + (float)(0.01 * scale * (bench_uniform(&st) - 0.5));
    cgp_deformer *d32 = make_deformer(&g, hs, nh, CGP_DEFORMER_MODE_BASIS, CGP_DEFORMER_FLOAT32, CGP_DEFORMER_FACTOR_AUTO, 1);
    cgp_deformer *d16 = make_deformer(&g, hs, nh, CGP_DEFORMER_MODE_BASIS, CGP_DEFORMER_FLOAT16, CGP_DEFORMER_FACTOR_AUTO, 1);
    float *W = malloc(n * nh * sizeof(float));
    cgp_error e;
    if (cgp_deformer_basis_f32(d32, W, &e) != CGP_OK) {
        fprintf(stderr, "%s\n", e.msg);
        return 1;
    }
    printf("bench_sparse_basis: %s, %zu vertices, %zu handles, one thread; dense float32 basis %.2f MB, float16 %.2f MB\n",
           have ? "ICT face" : "97 x 97 grid", n, nh, 4e-6 * (double)(n * nh), 2e-6 * (double)(n * nh));
    const double taus[] = {1e-2, 1e-3, 1e-4};
    double *tA = malloc(CALLS * sizeof(double)), *tB = malloc(CALLS * sizeof(double)), *tC = malloc(CALLS * sizeof(double));
    for (size_t q = 0; q < sizeof taus / sizeof *taus; ++q) {
        sparse_basis s = sparsify(W, n, nh, taus[q]);
        const size_t bytes = s.start[s.nblocks] * (BLOCK * sizeof(uint16_t) + 1) + (s.nblocks + 1) * sizeof(uint32_t);
        /* the error against the dense float32 frame, over all frames, relative to the largest handle offset */
        double err = 0, err16 = 0, omax = 0;
        for (size_t f = 0; f < frames; ++f) {
            const float *hf = H + f * 3 * nh;
            cgp_deformer_deform_f32(d32, hf, ref, &e);
            sparse_frame(&s, rest, rest_h, hf, off, out);
            for (size_t i = 0; i < 3 * n; ++i) err = fmax(err, fabs((double)out[i] - ref[i]));
            cgp_deformer_deform_f32(d16, hf, out, &e);
            for (size_t i = 0; i < 3 * n; ++i) err16 = fmax(err16, fabs((double)out[i] - ref[i]));
            for (size_t m = 0; m < 3 * nh; ++m) omax = fmax(omax, fabs((double)hf[m] - rest_h[m]));
        }
        /* back to back, the three alternating call by call */
        for (size_t r = 0; r < CALLS; ++r) {
            const float *hf = H + (r % frames) * 3 * nh;
            double t0 = bench_now_us();
            cgp_deformer_deform_f32(d32, hf, out, &e);
            double t1 = bench_now_us();
            cgp_deformer_deform_f32(d16, hf, out, &e);
            double t2 = bench_now_us();
            sparse_frame(&s, rest, rest_h, hf, off, out);
            tC[r] = bench_now_us() - t2, tB[r] = t2 - t1, tA[r] = t1 - t0;
        }
        bench_stats a = bench_summarise(tA, CALLS), b = bench_summarise(tB, CALLS), c = bench_summarise(tC, CALLS);
        /* an engine's cadence: asleep 16 ms before each call */
        double sa[SPACED], sb[SPACED], sc[SPACED];
        for (size_t r = 0; r < SPACED; ++r) {
            const float *hf = H + (r % frames) * 3 * nh;
            usleep(16000);
            double t0 = bench_now_us();
            cgp_deformer_deform_f32(d32, hf, out, &e);
            sa[r] = bench_now_us() - t0;
            usleep(16000);
            t0 = bench_now_us();
            cgp_deformer_deform_f32(d16, hf, out, &e);
            sb[r] = bench_now_us() - t0;
            usleep(16000);
            t0 = bench_now_us();
            sparse_frame(&s, rest, rest_h, hf, off, out);
            sc[r] = bench_now_us() - t0;
        }
        bench_stats A = bench_summarise(sa, SPACED), B = bench_summarise(sb, SPACED), C = bench_summarise(sc, SPACED);
        printf("tau %-6g kept %.1f%% of W (%.1f handles a block of %d), %.2f MB; max error / max offset: sparse %.2e "
               "(bound %.2e + float16 rounding), float16 %.2e\n",
               taus[q], 100 * s.density, (double)s.start[s.nblocks] / (double)s.nblocks, BLOCK, 1e-6 * (double)bytes,
               err / omax, s.bound, err16 / omax);
        printf("  back to back  median / p99 us: float32 %6.1f / %6.1f  float16 %6.1f / %6.1f  sparse %6.1f / %6.1f"
               "  | sparse / float32 %.2fx, / float16 %.2fx\n",
               a.median, a.p99, b.median, b.p99, c.median, c.p99, c.median / a.median, c.median / b.median);
        printf("  every 16 ms   median / p99 us: float32 %6.1f / %6.1f  float16 %6.1f / %6.1f  sparse %6.1f / %6.1f"
               "  | sparse / float32 %.2fx, / float16 %.2fx\n",
               A.median, A.p99, B.median, B.p99, C.median, C.p99, C.median / A.median, C.median / B.median);
        free(s.start), free(s.idx), free(s.val);
    }
    cgp_deformer_destroy(d32), cgp_deformer_destroy(d16);
    free(W), free(H), free(rest), free(rest_h), free(off), free(ref), free(out), free(tA), free(tB), free(tC), free(hs);
    free(g.V), free(g.F);
    return 0;
}
