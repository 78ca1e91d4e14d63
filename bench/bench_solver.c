#define _POSIX_C_SOURCE 200809L /* clock_gettime in bench_common.h under strict C11 */
/* Per-frame solve latency (median, p99) with 0, 1 and 3 constraints at d = 27 for each method, and a
 * 500-frame sequence on 2 threads. Peer in the same run: nlopt SLSQP without preconditioning (the paper's
 * plain setting); ratio = peer median / case median. scipy's SLSQP is the peer of bench_solver.py. */
#include "cgp/cgp.h"
#include "bench_common.h"

#include <math.h>
#include <stdio.h>
#include <string.h>

#define D 27
#define R 6
#define M 90
#define NIN 64

static const int region_sizes[R] = {5, 4, 4, 4, 6, 4};
static const int region_markers[R] = {14, 16, 14, 14, 20, 12};

static unsigned long long rng_state = 42; /* bench_common.h's PRNG */
static double urand(void) { return bench_uniform(&rng_state); }
static double nrand(void) { return bench_normal(&rng_state); }

static double offset[3 * M], J[3 * M * D];
static int label[D], fregion[D], mregion[M];
static double Uin[NIN][D], Xin[NIN][D], Vin[NIN];

static void make_face(void) {
    int j = 0, m = 0;
    for (int r = 0; r < R; ++r)
        for (int k = 0; k < region_sizes[r]; ++k, ++j) {
            fregion[j] = r;
            label[j] = j % 3 == 0 ? CGP_LABEL_SPEECH : CGP_LABEL_EXPRESSION;
        }
    for (int r = 0; r < R; ++r)
        for (int k = 0; k < region_markers[r]; ++k, ++m) mregion[m] = r;
    for (m = 0; m < M; ++m)
        for (int c = 0; c < 3; ++c) {
            offset[3 * m + c] = 30.0 * nrand();
            for (int q = 0; q < D; ++q) J[(3 * m + c) * D + q] = fregion[q] == mregion[m] ? 2.0 * nrand() : 0.0;
        }
    for (int f = 0; f < NIN; ++f) {
        for (int q = 0; q < D; ++q) {
            Xin[f][q] = nrand();
            Uin[f][q] = Xin[f][q] + 0.3 * nrand();
        }
        Vin[f] = 0.2 + 0.1 * urand();
    }
}

/* markers: mouth region starts at 14+16+14+14 = 58; nose at 78 */
static cgp_constraints *make_list(int n, int linear) {
    cgp_constraints *c = NULL;
    cgp_constraints_create(NULL, &c, NULL);
    double t[3] = {offset[3 * 80] + 1.0, offset[3 * 80 + 1] - 0.5, offset[3 * 80 + 2]};
    if (linear) {
        if (n >= 1) cgp_constraints_add_marker_position(c, 80, t, NULL, NULL);
        if (n >= 2) cgp_constraints_add_keep_speech(c, NULL, NULL);
        if (n >= 3) {
            int allowed[R] = {0, 1, 1, 1, 1, 1};
            cgp_constraints_add_regions(c, allowed, R, NULL, NULL);
        }
        return c;
    }
    if (n >= 1) cgp_constraints_add_marker_distance(c, 58, 59, 1.15, CGP_DISTANCE_RELATIVE, NULL, NULL);
    if (n >= 2) cgp_constraints_add_marker_distance(c, 2, 20, 1.2, CGP_DISTANCE_RELATIVE, NULL, NULL);
    if (n >= 3) cgp_constraints_add_marker_position(c, 80, t, NULL, NULL);
    return c;
}

typedef struct cfg {
    const char *name;
    cgp_solver_method method;
    int precondition;
} cfg;

static cgp_solver *make_solver(cgp_solver_method method, int precondition) {
    cgp_solver_opts o;
    o = cgp_solver_opts_default();
    o.method = method;
    o.precondition = precondition;
    cgp_solver *s = NULL;
    cgp_error e;
    if (cgp_solver_create(D, M, offset, J, label, fregion, mregion, R, &o, &s, &e) != CGP_OK) {
        fprintf(stderr, "create: %s\n", e.msg);
        exit(1);
    }
    return s;
}

static double times[4000];

static bench_stats time_frames(cgp_solver *s, cgp_constraints *c, int n, double *iters) {
    cgp_solver_scratch *sc = NULL;
    cgp_solver_scratch_create(s, &sc, NULL);
    double y[D];
    cgp_solve_report rep;
    cgp_error e;
    long it = 0;
    for (int f = 0; f < 20; ++f) cgp_solver_solve_with(s, sc, c, -1, Uin[f % NIN], Vin[f % NIN], Xin[f % NIN], y, &rep, &e);
    for (int f = 0; f < n; ++f) {
        double t0 = bench_now_us();
        cgp_status st = cgp_solver_solve_with(s, sc, c, -1, Uin[f % NIN], Vin[f % NIN], Xin[f % NIN], y, &rep, &e);
        times[f] = bench_now_us() - t0;
        if (st != CGP_OK) {
            fprintf(stderr, "solve: %s\n", e.msg);
            exit(1);
        }
        it += rep.iterations;
    }
    cgp_solver_scratch_destroy(sc);
    *iters = (double)it / n;
    return bench_summarise(times, (size_t)n);
}

int main(void) {
    make_face();
    const cfg cfgs[] = {{"lm", CGP_SOLVER_LM, 1}, {"slsqp", CGP_SOLVER_SLSQP, 1}, {"slsqp-plain", CGP_SOLVER_SLSQP, 0},
                        {"hard", CGP_SOLVER_HARD, 1}};
    const int ncfg = 4;
    printf("bench_solver: d=%d, %d markers, %d regions; per-frame cgp_solver_solve_with, frame-independent inputs\n",
           D, M, R);
    printf("%-34s %10s %10s %8s %14s %8s\n", "case", "median_us", "p99_us", "iters", "peer_median_us", "ratio");
    for (int linear = 0; linear <= 1; ++linear)
        for (int n = linear ? 3 : 0; n <= 3; n += (linear ? 1 : (n == 1 ? 2 : 1))) {
            cgp_constraints *c = make_list(n, linear);
            bench_stats st[4];
            double its[4];
            for (int k = 0; k < ncfg; ++k) {
                cgp_solver *s = make_solver(cfgs[k].method, cfgs[k].precondition);
                int reps = cfgs[k].method == CGP_SOLVER_LM ? 2000 : 500;
                st[k] = time_frames(s, c, reps, &its[k]);
                cgp_solver_destroy(s);
            }
            for (int k = 0; k < ncfg; ++k) {
                char name[64];
                snprintf(name, sizeof name, "%d %s constraint(s), %s", n, linear ? "linear" : "nonlinear", cfgs[k].name);
                printf("%-34s %10.2f %10.2f %8.1f %14.2f %8.2f\n", name, st[k].median, st[k].p99, its[k], st[2].median,
                       st[2].median / st[k].median);
            }
            cgp_constraints_destroy(c);
        }
    /* 500-frame sequence, 3 nonlinear constraints */
    enum { F = 500, REP = 15 };
    static double U[F * D], X[F * D], V[F], Y[F * D];
    for (int f = 0; f < F; ++f) {
        memcpy(U + f * D, Uin[f % NIN], sizeof(double) * D);
        memcpy(X + f * D, Xin[f % NIN], sizeof(double) * D);
        for (int q = 0; q < D; ++q) U[f * D + q] += 0.01 * nrand();
        V[f] = Vin[f % NIN];
    }
    cgp_constraints *c = make_list(3, 0);
    struct { const char *name; cgp_solver_method m; int pre; int threads; } seq[] = {
        {"lm, 2 threads", CGP_SOLVER_LM, 1, 2}, {"lm, 1 thread", CGP_SOLVER_LM, 1, 1},
        {"slsqp, 2 threads", CGP_SOLVER_SLSQP, 1, 2}, {"slsqp-plain, 2 threads", CGP_SOLVER_SLSQP, 0, 2}};
    /* the four configurations interleaved, so that they see the same machine load */
    static double seq_times[4][REP];
    cgp_solver *ss[4];
    for (int k = 0; k < 4; ++k) {
        ss[k] = make_solver(seq[k].m, seq[k].pre);
        cgp_solver_solve_sequence(ss[k], c, F, U, V, X, Y, NULL, seq[k].threads, NULL); /* warm-up */
    }
    for (int r = 0; r < REP; ++r)
        for (int k = 0; k < 4; ++k) {
            cgp_error e;
            double t0 = bench_now_us();
            cgp_status stt = cgp_solver_solve_sequence(ss[k], c, F, U, V, X, Y, NULL, seq[k].threads, &e);
            seq_times[k][r] = (bench_now_us() - t0) * 1e-3;
            if (stt != CGP_OK) {
                fprintf(stderr, "sequence: %s\n", e.msg);
                return 1;
            }
        }
    bench_stats sst[4];
    for (int k = 0; k < 4; ++k) {
        sst[k] = bench_summarise(seq_times[k], REP);
        cgp_solver_destroy(ss[k]);
    }
    printf("%-34s %10s %10s %8s %14s %8s\n", "sequence (500 frames, 3 constraints)", "median_ms", "p99_ms", "", "peer_median_ms",
           "ratio");
    for (int k = 0; k < 4; ++k)
        printf("%-34s %10.2f %10.2f %8s %14.2f %8.2f\n", seq[k].name, sst[k].median, sst[k].p99, "", sst[3].median,
               sst[3].median / sst[k].median);
    cgp_constraints_destroy(c);
    return 0;
}
