/* Deformer set-up cost by factorisation: what cgp_deformer_create spends assembling A, factorising A_ff and
 * (basis mode) solving for the basis W, and the per-frame cost of solve mode, on real meshes with 90
 * farthest-point handles. libcgp factorises with CHOLMOD's simplicial LDL^T (its supernodal module is
 * GPL-2+, THIRD-PARTY.md); bench/compare_factor.py runs this program built from libcgp before that change
 * (supernodal LL^T and CHOLMOD MatrixOps) as the peer, alternating runs, and prints the ratios.
 * Usage: bench_deformer_factor [mesh.obj ...]   (default: the ICT face of ../shared/data, else a 97x97 grid)
 * Env: CGP_BENCH_REPS (set-ups per case, default 9); CGP_BENCH_THREADS (opts.threads, default 0 = all cores;
 * pair it with OPENBLAS_NUM_THREADS for the peer, whose supernodal set-up threads through OpenBLAS); CGP_BENCH_BASIS_OUT=prefix writes each mesh's basis W
 * (float64, n x h, row-major) to prefix<k>.bin, for comparing builds. */
#define _POSIX_C_SOURCE 200809L
#include "bench_common.h"
#include "bench_mesh.h"
#include "cgp/cgp.h"

#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#define NH 90
#define FRAMES 300

static int THREADS = 0; /* opts.threads for the set-up (CGP_BENCH_THREADS; 0 = all cores, the default) */

static void run(const mesh *g, int reps, const char *basis_out) {
    int64_t *h = farthest(g, NH);
    double *t[8];
    for (int q = 0; q < 8; ++q) t[q] = malloc((size_t)reps * sizeof(double));
    size_t nnz_solve = 0;
    cgp_error e;
    for (int r = 0; r < reps; ++r) {
        cgp_deformer_info i;
        double t0 = bench_now_us();
        cgp_deformer *d = make_deformer(g, h, NH, CGP_DEFORMER_MODE_BASIS, CGP_DEFORMER_FLOAT32, CGP_DEFORMER_FACTOR_AUTO, THREADS);
        t[0][r] = (bench_now_us() - t0) * 1e-3;
        cgp_deformer_info_get(d, &i, &e);
        t[1][r] = i.laplacian_seconds * 1e3;
        t[2][r] = i.factor_seconds * 1e3;
        t[3][r] = i.basis_seconds * 1e3;
        cgp_deformer_destroy(d);
        t0 = bench_now_us();
        d = make_deformer(g, h, NH, CGP_DEFORMER_MODE_SOLVE, CGP_DEFORMER_FLOAT64, CGP_DEFORMER_FACTOR_AUTO, THREADS);
        t[4][r] = (bench_now_us() - t0) * 1e-3;
        cgp_deformer_info_get(d, &i, &e);
        t[5][r] = i.factor_seconds * 1e3;
        nnz_solve = i.factor_nnz;
        cgp_deformer_destroy(d);
    }
    bench_stats s[6];
    for (int q = 0; q < 6; ++q) s[q] = bench_summarise(t[q], (size_t)reps);

    /* per frame in solve mode, one thread */
    cgp_deformer *d = make_deformer(g, h, NH, CGP_DEFORMER_MODE_SOLVE, CGP_DEFORMER_FLOAT64, CGP_DEFORMER_FACTOR_AUTO, THREADS);
    double *H = malloc(3 * NH * sizeof(double)), *out = malloc(3 * g->n * sizeof(double));
    double *ft = malloc(FRAMES * sizeof(double));
    for (int f = 0; f < FRAMES + 10; ++f) {
        for (size_t k = 0; k < NH; ++k)
            for (int c = 0; c < 3; ++c) H[3 * k + c] = g->V[3 * h[k] + c] + 0.3 * sin(0.05 * f + (double)k + c);
        double t0 = bench_now_us();
        cgp_deformer_deform(d, H, out, &e);
        if (f >= 10) ft[f - 10] = bench_now_us() - t0;
    }
    bench_stats sf = bench_summarise(ft, FRAMES);
    cgp_deformer_destroy(d);

    printf("\n== %s: %zu vertices, %zu triangles, %d handles, %d set-ups each\n", g->name, g->n, g->m, NH, reps);
    printf("basis f32 set-up  median %8.1f ms  p99 %8.1f ms  (assembly %.1f, factor %.1f, basis solve %.1f ms)\n",
           s[0].median, s[0].p99, s[1].median, s[2].median, s[3].median);
    printf("solve set-up      median %8.1f ms  p99 %8.1f ms  (factor %.1f ms, nnz(L) %zu)\n", s[4].median, s[4].p99,
           s[5].median, nnz_solve);
    printf("solve frame, 1t   median %8.1f us  p99 %8.1f us\n", sf.median, sf.p99);
    char key[64]; /* the name as one word for the RESULT line */
    snprintf(key, sizeof key, "%s", g->name);
    for (char *c = key; *c; ++c)
        if (*c == ' ') *c = '_';
    printf("RESULT mesh=%s basis_setup_ms=%.3f assembly_ms=%.3f factor_ms=%.3f basis_ms=%.3f solve_setup_ms=%.3f "
           "solve_factor_ms=%.3f nnz_solve=%zu solve_frame_us=%.3f solve_frame_p99_us=%.3f\n",
           key, s[0].median, s[1].median, s[2].median, s[3].median, s[4].median, s[5].median, nnz_solve,
           sf.median, sf.p99);
    if (basis_out) {
        cgp_deformer *b = make_deformer(g, h, NH, CGP_DEFORMER_MODE_BASIS, CGP_DEFORMER_FLOAT64, CGP_DEFORMER_FACTOR_AUTO, THREADS);
        double *W = malloc(g->n * NH * sizeof(double));
        cgp_deformer_basis(b, W, &e);
        FILE *fp = fopen(basis_out, "wb");
        if (fp) {
            fwrite(W, sizeof(double), g->n * NH, fp);
            fclose(fp);
        }
        free(W);
        cgp_deformer_destroy(b);
    }
    for (int q = 0; q < 8; ++q) free(t[q]);
    free(h); free(H); free(out); free(ft);
}

int main(int argc, char **argv) {
    const char *r = getenv("CGP_BENCH_REPS");
    int reps = r ? atoi(r) : 9;
    if (reps < 1) reps = 1;
    const char *basis = getenv("CGP_BENCH_BASIS_OUT");
    const char *th = getenv("CGP_BENCH_THREADS");
    THREADS = th ? atoi(th) : 0;
    if (THREADS < 0) THREADS = 0;
    printf("bench_deformer_factor (%s): times of cgp_deformer_create and solve-mode frames; opts.threads %d, "
           "OPENBLAS_NUM_THREADS=%s\n",
           cgp_version_string(), THREADS, getenv("OPENBLAS_NUM_THREADS") ? getenv("OPENBLAS_NUM_THREADS") : "(unset)");
    const char *def[] = {"../shared/data/ict/neutral.obj", "../../shared/data/ict/neutral.obj",
                         "/work/shared/data/ict/neutral.obj"};
    int nfiles = argc - 1;
    if (nfiles == 0) {
        mesh g;
        int have = 0;
        for (size_t q = 0; q < 3 && !have; ++q) have = read_obj(def[q], &g);
        if (!have) g = grid(97, 97);
        run(&g, reps, basis ? basis : NULL);
        return 0;
    }
    for (int k = 0; k < nfiles; ++k) {
        mesh g;
        if (strncmp(argv[k + 1], "grid:", 5) == 0) {
            size_t nx = (size_t)atoi(argv[k + 1] + 5);
            g = grid(nx, nx);
        } else if (!read_obj(argv[k + 1], &g)) {
            fprintf(stderr, "cannot read %s\n", argv[k + 1]);
            return 1;
        }
        char path[512];
        if (basis) snprintf(path, sizeof path, "%s%d.bin", basis, k);
        run(&g, reps, basis ? path : NULL);
    }
    return 0;
}
