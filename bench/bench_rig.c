/* Inverse-rig benchmark in C (no Python in the timed loop): per-frame cgp_rig_solve_frame for a problem
 * dumped by bench/bench_rig.py (argv[1]: K, M, F as int64, then deltas K x M x 3, neutral M x 3, markers
 * F x M x 3 as float64), or a synthetic 52 x 90 rig when run without arguments. Prints median and p99 of
 * the warm-started (previous frame) and cold solves; the scipy peer is measured by bench_rig.py. */
#define _POSIX_C_SOURCE 200809L
#include "cgp/cgp.h"
#include "bench_common.h"

#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>

static double *synthetic(int64_t *K, int64_t *M, int64_t *F, double **neutral, double **markers) {
    *K = 52, *M = 90, *F = 335;
    double *D = malloc(sizeof(double) * 52 * 90 * 3), *P = malloc(sizeof(double) * 90 * 3);
    *neutral = malloc(sizeof(double) * 90 * 3);
    *markers = malloc(sizeof(double) * 335 * 90 * 3);
    for (int i = 0; i < 90; ++i)
        for (int c = 0; c < 3; ++c) P[i * 3 + c] = (*neutral)[i * 3 + c] = 50.0 * sin(1.3 * i + 2.1 * c);
    for (int k = 0; k < 52; ++k) /* a localised field (radius ~20 on a 50-wide face) around marker (7k mod 90) */
        for (int i = 0; i < 90; ++i) {
            double d2 = 0;
            for (int c = 0; c < 3; ++c) d2 += pow(P[i * 3 + c] - P[(7 * k % 90) * 3 + c], 2);
            for (int c = 0; c < 3; ++c) D[(k * 90 + i) * 3 + c] = 5.0 * exp(-d2 / 400.0) * cos(k + 2.0 * c);
        }
    for (int f = 0; f < 335; ++f)
        for (int p = 0; p < 270; ++p) {
            double v = (*neutral)[p];
            for (int k = 0; k < 52; ++k) {
                double w = 0.8 * sin(f / 30.0 * (0.5 + 0.05 * k) + k) - 0.1;
                v += (w < 0 ? 0 : w) * D[k * 270 + p];
            }
            (*markers)[f * 270 + p] = v + 0.05 * sin(37.0 * f + 11.0 * p);
        }
    free(P);
    return D;
}

int main(int argc, char **argv) {
    int64_t K, M, F;
    double *D, *n, *mk;
    if (argc > 1) {
        FILE *fp = fopen(argv[1], "rb");
        if (!fp || fread(&K, 8, 1, fp) != 1 || fread(&M, 8, 1, fp) != 1 || fread(&F, 8, 1, fp) != 1) return 2;
        D = malloc(sizeof(double) * K * M * 3);
        n = malloc(sizeof(double) * M * 3);
        mk = malloc(sizeof(double) * F * M * 3);
        if (fread(D, 8, K * M * 3, fp) != (size_t)(K * M * 3) || fread(n, 8, M * 3, fp) != (size_t)(M * 3) ||
            fread(mk, 8, F * M * 3, fp) != (size_t)(F * M * 3))
            return 2;
        fclose(fp);
    } else {
        D = synthetic(&K, &M, &F, &n, &mk);
    }
    cgp_error e;
    cgp_rig *rig = NULL;
    cgp_rig_scratch *s = NULL;
    if (cgp_rig_create((size_t)K, (size_t)M, D, n, NULL, NULL, NULL, &rig, &e) != CGP_OK ||
        cgp_rig_scratch_create(rig, &s, &e) != CGP_OK) {
        fprintf(stderr, "%s\n", e.msg);
        return 1;
    }
    int reps = 5;
    double *tw = malloc(sizeof(double) * F * reps), *tc = malloc(sizeof(double) * F * reps);
    double *W = malloc(sizeof(double) * F * K);
    long rounds = 0;
    int max_rounds = 0, max_rounds_cold = 0;
    for (int r = 0; r < reps; ++r)
        for (int64_t f = 0; f < F; ++f) {
            cgp_rig_report rep;
            double t0 = bench_now_us();
            cgp_rig_solve_frame(rig, s, mk + f * M * 3, f ? W + (f - 1) * K : NULL, NULL, NULL, W + f * K, &rep, &e);
            tw[r * F + f] = bench_now_us() - t0;
            rounds += rep.iterations;
            if (rep.iterations > max_rounds) max_rounds = rep.iterations;
        }
    long rounds_cold = 0;
    int *cold_rounds = malloc(sizeof(int) * F), *cold_bound = malloc(sizeof(int) * F);
    for (int r = 0; r < reps; ++r)
        for (int64_t f = 0; f < F; ++f) {
            double w[4096];
            cgp_rig_report rep;
            double t0 = bench_now_us();
            cgp_rig_solve_frame(rig, s, mk + f * M * 3, NULL, NULL, NULL, w, &rep, &e);
            tc[r * F + f] = bench_now_us() - t0;
            rounds_cold += rep.iterations;
            cold_rounds[f] = rep.iterations;
            cold_bound[f] = (int)(rep.n_lower + rep.n_upper);
            if (rep.iterations > max_rounds_cold) max_rounds_cold = rep.iterations;
        }
    /* each frame's fastest of the repeats: the solve's own cost with the machine's preemptions (which dominate
     * the p99 of all samples on a loaded shared machine) filtered out */
    double *fw = malloc(sizeof(double) * F), *fc = malloc(sizeof(double) * F);
    for (int64_t f = 0; f < F; ++f) {
        fw[f] = tw[f], fc[f] = tc[f];
        for (int r = 1; r < reps; ++r) {
            if (tw[r * F + f] < fw[f]) fw[f] = tw[r * F + f];
            if (tc[r * F + f] < fc[f]) fc[f] = tc[r * F + f];
        }
    }
    double *fc_frame = malloc(sizeof(double) * F); /* fc in frame order (bench_summarise sorts) */
    for (int64_t f = 0; f < F; ++f) fc_frame[f] = fc[f];
    bench_stats mw = bench_summarise(fw, (size_t)F), mc = bench_summarise(fc, (size_t)F);
    bench_stats a = bench_summarise(tw, (size_t)(F * reps)), b = bench_summarise(tc, (size_t)(F * reps));
    printf("C rig_solve_frame K=%lld M=%lld warm  median %8.2f us  p99 %8.2f us  min %6.2f  (mean rounds %.2f, max %d)\n",
           (long long)K, (long long)M, a.median, a.p99, a.min, (double)rounds / (double)(F * reps), max_rounds);
    printf("C rig_solve_frame K=%lld M=%lld cold  median %8.2f us  p99 %8.2f us  min %6.2f  (mean rounds %.2f, max %d)\n",
           (long long)K, (long long)M, b.median, b.p99, b.min, (double)rounds_cold / (double)(F * reps),
           max_rounds_cold);
    printf("C rig_solve_frame per-frame fastest of %d: warm median %8.2f us  p99 %8.2f us; cold median %8.2f us  p99 %8.2f us\n",
           reps, mw.median, mw.p99, mc.median, mc.p99);
    /* where the cold tail comes from: each frame's fastest cold solve by its active-set rounds, and the frames
     * at or above the p99 */
    printf("cold per-frame fastest of %d by rounds:", reps);
    for (int n = 1; n <= max_rounds_cold; ++n) {
        int count = 0;
        double sum = 0;
        for (int64_t f = 0; f < F; ++f)
            if (cold_rounds[f] == n) ++count, sum += fc_frame[f];
        if (count) printf("  %d: %d frames, mean %.2f us", n, count, sum / count);
    }
    printf("\ncold tail (fastest of %d >= its p99):", reps);
    for (int64_t f = 0; f < F; ++f)
        if (fc_frame[f] >= mc.p99)
            printf("  frame %lld %.2f us, %d rounds, %d at a bound", (long long)f, fc_frame[f], cold_rounds[f],
                   cold_bound[f]);
    printf("\n");
    free(fw), free(fc), free(fc_frame), free(cold_rounds), free(cold_bound);
    cgp_rig_scratch_destroy(s);
    cgp_rig_destroy(rig);
    free(D), free(n), free(mk), free(tw), free(tc), free(W);
    return 0;
}
