/* Deformer benchmark: set-up (Laplacian, factorisation, basis), single-frame latency (median, p99) and a
 * 500-frame batch, for ~2.5k, 9.4k (the real ICT face when ../shared/data is present, else a grid) and 40k
 * vertices with 90 handles; memory. Peers measured in the same run: OpenBLAS sgemm/dgemm on the same basis
 * (what numpy's W @ D calls; one sgemm for a whole sequence); bench_deformer.py has scipy's splu as the
 * sparse peer of solve mode, bench/compare_factor.py the supernodal build before issue 17.
 * Usage: bench_deformer [path/to/neutral.obj]   (env CGP_BENCH_QUICK=1: fewer repetitions;
 * CGP_BENCH_ONLY=1|2|3: only the 2.5k, 9.4k or 40k case) */
#define _POSIX_C_SOURCE 200809L
#include "bench_common.h"
#include "bench_mesh.h"
#include "cgp/cgp.h"

#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

static double *make_frames(const mesh *g, const int64_t *h, size_t nh, size_t F) {
    double *H = malloc(F * 3 * nh * sizeof(double));
    for (size_t f = 0; f < F; ++f)
        for (size_t k = 0; k < nh; ++k)
            for (int c = 0; c < 3; ++c)
                H[(f * nh + k) * 3 + c] = g->V[3 * h[k] + c] + 0.3 * sin(0.05 * (double)f + (double)k + c);
    return H;
}

/* OpenBLAS worker threads spin for ~0.1 s after a BLAS call; let them sleep so
 * that 2-thread frames are not measured against spinning threads of the same process. */
static void settle(void) {
    struct timespec ts = {0, 300 * 1000 * 1000};
    nanosleep(&ts, NULL);
}

static int REPS = 400;
static double *times;

/* Median / p99 of REPS single frames (cycling through the frames of H), in microseconds. */
static bench_stats time_frames(cgp_deformer *d, const double *H, size_t nh, size_t F, double *out) {
    cgp_error e;
    for (int r = 0; r < 10; ++r) cgp_deformer_deform(d, H + (r % F) * 3 * nh, out, &e);
    for (int r = 0; r < REPS; ++r) {
        double t0 = bench_now_us();
        cgp_deformer_deform(d, H + (r % F) * 3 * nh, out, &e);
        times[r] = bench_now_us() - t0;
    }
    return bench_summarise(times, (size_t)REPS);
}

static bench_stats time_frames_f32(cgp_deformer *d, const float *H, size_t nh, size_t F, float *out) {
    cgp_error e;
    for (int r = 0; r < 10; ++r) cgp_deformer_deform_f32(d, H + (r % F) * 3 * nh, out, &e);
    for (int r = 0; r < REPS; ++r) {
        double t0 = bench_now_us();
        cgp_deformer_deform_f32(d, H + (r % F) * 3 * nh, out, &e);
        times[r] = bench_now_us() - t0;
    }
    return bench_summarise(times, (size_t)REPS);
}

static void run_case(const mesh *g, size_t nh, size_t F) {
    int64_t *h = farthest(g, nh);
    double *H = make_frames(g, h, nh, F);
    float *H32 = malloc(F * 3 * nh * sizeof(float));
    for (size_t q = 0; q < F * 3 * nh; ++q) H32[q] = (float)H[q];
    double *out = malloc(F * 3 * g->n * sizeof(double));
    float *out32 = malloc(F * 3 * g->n * sizeof(float));
    const size_t n = g->n;
    cgp_error e;
    printf("\n== %s: %zu vertices, %zu triangles, %zu handles\n", g->name, n, g->m, nh);

    /* set-up, basis mode float32 (the default) */
    double t0 = bench_now_us();
    cgp_deformer *db = make_deformer(g, h, nh, CGP_DEFORMER_MODE_BASIS, CGP_DEFORMER_FLOAT32, 0, 2);
    double setup_ms = (bench_now_us() - t0) * 1e-3;
    settle();
    cgp_deformer_info ib;
    cgp_deformer_info_get(db, &ib, &e);
    printf("setup basis f32      total %8.1f ms  (laplacian %.1f ms, factor %.1f ms, basis %.1f ms); "
           "W %.1f MB, held %.1f MB\n",
           setup_ms, ib.laplacian_seconds * 1e3, ib.factor_seconds * 1e3, ib.basis_seconds * 1e3,
           ib.basis_bytes / 1e6, ib.total_bytes / 1e6);

    /* solve mode (simplicial LDL^T, the only factorisation since issue 17: bench_deformer_factor and
     * compare_factor.py measure it against the supernodal one it replaced) */
    const char *fk_name[1] = {"auto"};
    double solve_med[1];
    for (int fk = 0; fk < 1; ++fk) {
        t0 = bench_now_us();
        cgp_deformer *ds = make_deformer(g, h, nh, CGP_DEFORMER_MODE_SOLVE, CGP_DEFORMER_FLOAT64, fk, 2);
        double st = (bench_now_us() - t0) * 1e-3;
        settle();
        cgp_deformer_info is;
        cgp_deformer_info_get(ds, &is, &e);
        bench_stats s = time_frames(ds, H, nh, F, out);
        solve_med[fk] = s.median;
        printf("solve %-20s setup %7.1f ms (factor %6.1f ms, nnz(L) %zu, %.1f MB)  frame median %8.1f us  p99 %8.1f us\n",
               fk_name[fk], st, is.factor_seconds * 1e3, is.factor_nnz, is.factor_bytes / 1e6, s.median, s.p99);
        if (fk == 0) {
            /* batch in solve mode */
            size_t Fs = F > 100 ? 100 : F;
            for (int th = 1; th <= 2; ++th) {
                double tb = bench_now_us();
                cgp_deformer_deform_batch(ds, Fs, H, out, th, &e);
                tb = bench_now_us() - tb;
                printf("solve batch %3zu frames, %d thread%s: %8.1f us/frame\n", Fs, th, th > 1 ? "s" : " ",
                       tb / (double)Fs);
            }
        }
        cgp_deformer_destroy(ds);
    }

    /* single frames, basis mode */
    cgp_deformer *db1 = make_deformer(g, h, nh, CGP_DEFORMER_MODE_BASIS, CGP_DEFORMER_FLOAT32, 0, 1);
    cgp_deformer *db64 = make_deformer(g, h, nh, CGP_DEFORMER_MODE_BASIS, CGP_DEFORMER_FLOAT64, 0, 2);
    settle();
    bench_stats b1 = time_frames(db1, H, nh, F, out);
    bench_stats b2 = time_frames(db, H, nh, F, out);
    bench_stats b2f = time_frames_f32(db, H32, nh, F, out32);
    bench_stats b64 = time_frames(db64, H, nh, F, out);

    /* peer: OpenBLAS sgemm/dgemm on the same W, what numpy's W @ D runs (without adding V). Row-major W (n x h)
     * is W^T (h x n) col-major and row-major D (h x 3) is D^T (3 x h) col-major, so the row-major n x 3
     * product is C (3 x n col-major) = D^T W^T. */
    float *W = malloc(n * nh * sizeof(float));
    double *W64 = malloc(n * nh * sizeof(double));
    cgp_deformer_basis_f32(db, W, &e);
    cgp_deformer_basis(db64, W64, &e);
    float *D32 = malloc(F * 3 * nh * sizeof(float));
    double *D64 = malloc(F * 3 * nh * sizeof(double));
    for (size_t f = 0; f < F; ++f)
        for (size_t k = 0; k < nh; ++k)
            for (int c = 0; c < 3; ++c) {
                D64[(f * nh + k) * 3 + c] = H[(f * nh + k) * 3 + c] - g->V[3 * h[k] + c];
                D32[(f * nh + k) * 3 + c] = (float)D64[(f * nh + k) * 3 + c];
            }
    int in = (int)n, ih = (int)nh, i3 = 3;
    float one = 1, zero = 0;
    double done = 1, dzero = 0;
    for (int r = 0; r < 10; ++r)
        sgemm_("N", "N", &i3, &in, &ih, &one, D32, &i3, W, &ih, &zero, out32, &i3, 1, 1);
    for (int r = 0; r < REPS; ++r) {
        double ts = bench_now_us();
        sgemm_("N", "N", &i3, &in, &ih, &one, D32 + (r % F) * 3 * nh, &i3, W, &ih, &zero, out32, &i3, 1, 1);
        times[r] = bench_now_us() - ts;
    }
    bench_stats ps = bench_summarise(times, (size_t)REPS);
    settle();
    for (int r = 0; r < REPS; ++r) {
        double ts = bench_now_us();
        dgemm_("N", "N", &i3, &in, &ih, &done, D64 + (r % F) * 3 * nh, &i3, W64, &ih, &dzero, out, &i3, 1, 1);
        times[r] = bench_now_us() - ts;
    }
    bench_stats pd = bench_summarise(times, (size_t)REPS);
    settle();
    printf("basis f32 frame, 1 thread        median %8.1f us  p99 %8.1f us | peer sgemm median %8.1f us  ratio %.2f\n",
           b1.median, b1.p99, ps.median, b1.median / ps.median);
    printf("basis f32 frame, 2 threads       median %8.1f us  p99 %8.1f us | peer sgemm median %8.1f us  ratio %.2f\n",
           b2.median, b2.p99, ps.median, b2.median / ps.median);
    printf("basis f32 frame, f32 in/out, 2t  median %8.1f us  p99 %8.1f us | peer sgemm median %8.1f us  ratio %.2f\n",
           b2f.median, b2f.p99, ps.median, b2f.median / ps.median);
    printf("basis f64 frame, 2 threads       median %8.1f us  p99 %8.1f us | peer dgemm median %8.1f us  ratio %.2f\n",
           b64.median, b64.p99, pd.median, b64.median / pd.median);
    printf("solve frame (auto) vs basis f32 2t: %.1f us vs %.1f us\n", solve_med[0], b2.median);

    /* batch of F frames; peer: one sgemm for the whole sequence, (3F x n col-major) = D_all^T (3F x h) * W^T,
     * with D_all^T laid out outside the timed region */
    int reps_b = REPS >= 400 ? 7 : 3;
    double tb[4][7];
    int iF = (int)(3 * F);
    float *DT = malloc(F * 3 * nh * sizeof(float)); /* DT[k * 3F + 3f + c] */
    for (size_t f = 0; f < F; ++f)
        for (size_t k = 0; k < nh; ++k)
            for (int c = 0; c < 3; ++c) DT[k * 3 * F + 3 * f + c] = D32[(f * nh + k) * 3 + c];
    for (int r = 0; r < reps_b; ++r) {
        double ta = bench_now_us();
        cgp_deformer_deform_batch(db, F, H, out, 2, &e);
        tb[0][r] = (bench_now_us() - ta) / (double)F;
        ta = bench_now_us();
        cgp_deformer_deform_batch_f32(db, F, H32, out32, 2, &e);
        tb[1][r] = (bench_now_us() - ta) / (double)F;
        ta = bench_now_us();
        cgp_deformer_deform_batch_f32(db, F, H32, out32, 1, &e);
        tb[2][r] = (bench_now_us() - ta) / (double)F;
    }
    settle();
    for (int r = 0; r < reps_b; ++r) {
        double ta = bench_now_us();
        sgemm_("N", "N", &iF, &in, &ih, &one, DT, &iF, W, &ih, &zero, out32, &iF, 1, 1);
        tb[3][r] = (bench_now_us() - ta) / (double)F;
    }
    bench_stats sb[4];
    for (int q = 0; q < 4; ++q) sb[q] = bench_summarise(tb[q], (size_t)reps_b);
    const char *lab[3] = {"f64 out, 2t", "f32 out, 2t", "f32 out, 1t"};
    for (int q = 0; q < 3; ++q)
        printf("batch %zu frames %s     median %8.1f us/frame  p99 %8.1f | peer sgemm (1 GEMM, f32) %8.1f us/frame  ratio %.2f\n",
               F, lab[q], sb[q].median, sb[q].p99, sb[3].median, sb[q].median / sb[3].median);
    free(DT); free(D32); free(D64); free(W); free(W64);
    cgp_deformer_destroy(db);
    cgp_deformer_destroy(db1);
    cgp_deformer_destroy(db64);
    free(h); free(H); free(H32); free(out); free(out32);
}

int main(int argc, char **argv) {
    const char *quick = getenv("CGP_BENCH_QUICK");
    if (quick && quick[0] == '1') REPS = 100;
    times = malloc((size_t)REPS * sizeof *times);
    const char *ict = argc > 1 ? argv[1] : NULL;
    const char *cands[] = {"../shared/data/ict/neutral.obj", "../../shared/data/ict/neutral.obj",
                           "/work/shared/data/ict/neutral.obj"};
    printf("bench_deformer: times in microseconds unless stated; OPENBLAS_NUM_THREADS=%s\n",
           getenv("OPENBLAS_NUM_THREADS") ? getenv("OPENBLAS_NUM_THREADS") : "(unset)");
    const char *only = getenv("CGP_BENCH_ONLY"); /* "1", "2" or "3": one case */
    int want = only ? atoi(only) : 0;
    mesh g1 = grid(50, 50);
    if (!want || want == 1) run_case(&g1, 90, 500);
    mesh g2;
    int have = 0;
    if (ict) have = read_obj(ict, &g2);
    for (size_t q = 0; q < 3 && !have; ++q) have = read_obj(cands[q], &g2);
    if (!have) g2 = grid(97, 97);
    if (!want || want == 2) run_case(&g2, 90, 500);
    mesh g3 = grid(200, 200);
    if (!want || want == 3) run_case(&g3, 90, 500);
    free(times);
    return 0;
}
