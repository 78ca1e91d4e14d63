/* The deformer's frame and the GP predict of one frame under contention, in C (no Python call overhead, which
 * is most of a 2 us call's time and of its tail in bench_contention.py): float32 and float16 bases, default
 * threads (the caller and one sleeping helper that only takes row blocks nobody has started) against threads=1,
 * quiet, beside one busy process, one pinned to the last core, and two. The GP has the style model's shape
 * (N = 20 key frames, D = D' = 37, as bench_gp_predict); the two thread counts alternate call by call (env
 * CGP_BENCH_SEQ=1: the deformer's one after the other instead, the default's helper then kept warm by its own
 * calls: quiet 48.8 against 62.7 us alternating, threads=1 71.6 and 77.2, session 8). The busy processes are this program's
 * own children (fork, `for (;;)`), killed by pid after each condition. The ICT face when ../shared/data is
 * present (argv[1] overrides), else a 97 x 97 grid; 90 farthest-point handles. Env CGP_BENCH_QUICK=1: fewer
 * frames. Lines: median / p99 in microseconds, and busy / quiet-threads=1 ratios (issue 16: <= 1.5 and <= 3). */
#define _GNU_SOURCE
#include <sched.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <sys/wait.h>
#include <unistd.h>

#include "bench_common.h"
#include "bench_mesh.h"

static size_t CALLS = 4000;

static pid_t busy_child(int pin) {
    pid_t p = fork();
    if (p == 0) {
        if (pin >= 0) {
            cpu_set_t set;
            CPU_ZERO(&set);
            CPU_SET(pin, &set);
            sched_setaffinity(0, sizeof set, &set);
        }
        volatile unsigned long x = 0;
        for (;;) ++x;
    }
    return p;
}

/* The deformer's frame on d, CALLS calls one after the other, into t. */
static void frames_in_a_row(cgp_deformer *d, const float *H, size_t frames, size_t h, float *out, double *t) {
    cgp_error e;
    for (size_t r = 0; r < CALLS; ++r) {
        double t0 = bench_now_us();
        cgp_deformer_deform_f32(d, H + (r % frames) * 3 * h, out, &e);
        t[r] = bench_now_us() - t0;
    }
}

/* The deformer's frame on d[0] (default threads) and d[1] (threads=1) alternating call by call, so that both
 * see the same moments of this shared machine (timed one after the other, a condition's second half ran up to
 * 2x faster than its first: session 7; CGP_BENCH_SEQ=1 times them so anyway): stats of each in res[0], res[1]. */
static void frame_stats(cgp_deformer *const d[2], const float *H, size_t frames, size_t h, float *out, double *t,
                        double *t1, bench_stats res[2]) {
    cgp_error e;
    for (size_t r = 0; r < 100; ++r) cgp_deformer_deform_f32(d[r & 1], H + (r % frames) * 3 * h, out, &e);
    if (getenv("CGP_BENCH_SEQ")) {
        frames_in_a_row(d[0], H, frames, h, out, t);
        frames_in_a_row(d[1], H, frames, h, out, t1);
    } else {
        for (size_t r = 0; r < CALLS; ++r) {
            const float *hr = H + (r % frames) * 3 * h;
            double t0 = bench_now_us();
            cgp_deformer_deform_f32(d[0], hr, out, &e);
            double ta = bench_now_us();
            cgp_deformer_deform_f32(d[1], hr, out, &e);
            t1[r] = bench_now_us() - ta;
            t[r] = ta - t0;
        }
    }
    res[0] = bench_summarise(t, CALLS);
    res[1] = bench_summarise(t1, CALLS);
}

/* GP predict of one frame, default threads and threads=1 alternating call by call (both see the same
 * moments of the machine): stats of each in g[0], g[1]. */
static void gp_stats(const cgp_gp *gp, const double *X, size_t frames, size_t d, double *t, double *t1,
                     bench_stats g[2]) {
    double U[64], V;
    cgp_error e;
    for (size_t r = 0; r < 100; ++r) cgp_gp_predict(gp, 1, X + (r % frames) * d, U, &V, (int)(r & 1), &e);
    for (size_t r = 0; r < CALLS; ++r) {
        const double *x = X + (r % frames) * d;
        double t0 = bench_now_us();
        cgp_gp_predict(gp, 1, x, U, &V, 0, &e);
        double ta = bench_now_us();
        cgp_gp_predict(gp, 1, x, U, &V, 1, &e);
        t1[r] = bench_now_us() - ta;
        t[r] = ta - t0;
    }
    g[0] = bench_summarise(t, CALLS);
    g[1] = bench_summarise(t1, CALLS);
}

int main(int argc, char **argv) {
    const char *quick = getenv("CGP_BENCH_QUICK");
    if (quick && quick[0] == '1') CALLS = 800;
    mesh g;
    const int have = ict_or_grid(argc > 1 ? argv[1] : NULL, &g, 97, 97);
    const size_t nh = 90, frames = 500;
    int64_t *hs = farthest(&g, nh);
    float *H = malloc(frames * 3 * nh * sizeof(float)), *out = malloc(3 * g.n * sizeof(float));
    double *t = malloc(CALLS * sizeof(double));
    const double scale = mesh_scale(&g);
    unsigned long long st = 1;
    for (size_t f = 0; f < frames; ++f)
        for (size_t k = 0; k < nh; ++k)
            for (int c = 0; c < 3; ++c) {
                st = st * 6364136223846793005ull + 1442695040888963407ull;
                H[(f * nh + k) * 3 + c] = (float)(g.V[3 * (size_t)hs[k] + c] +
                                                   0.01 * scale * ((double)(st >> 11) / 9007199254740992.0 - 0.5));
            }
    const int precs[2] = {CGP_DEFORMER_FLOAT32, CGP_DEFORMER_FLOAT16};
    const char *pname[2] = {"float32", "float16"};
    cgp_deformer *d[2][2];
    for (int p = 0; p < 2; ++p)
        for (int th = 0; th < 2; ++th)
            d[p][th] = make_deformer(&g, hs, nh, CGP_DEFORMER_MODE_BASIS, precs[p], CGP_DEFORMER_FACTOR_AUTO,
                                     th == 0 ? 0 : 1);
    /* the GP: 20 "before" frames of unit normals, "after" a smooth edit of them (bench_gp_predict's data) */
    const size_t gn = 20, gd = 37;
    unsigned long long gs = 11;
    double *S = malloc(gn * gd * sizeof(double)), *T = malloc(gn * gd * sizeof(double));
    double *GX = malloc(frames * gd * sizeof(double)), *t1 = malloc(CALLS * sizeof(double));
    for (size_t i = 0; i < gn * gd; ++i) S[i] = bench_normal(&gs);
    for (size_t i = 0; i < gn * gd; ++i) T[i] = S[i] + 0.3 * tanh(S[i] + 0.5 * S[(i + 1) % (gn * gd)]);
    for (size_t i = 0; i < frames * gd; ++i) GX[i] = bench_normal(&gs);
    cgp_gp *gp = NULL;
    cgp_error ge;
    if (cgp_gp_create(NULL, &gp, &ge) != CGP_OK || cgp_gp_fit(gp, gn, gd, S, gd, T, NULL, 1, &ge) != CGP_OK) {
        fprintf(stderr, "GP fit failed: %s\n", ge.msg);
        return 1;
    }
    bench_stats gres[4][2];
    const long ncpu = sysconf(_SC_NPROCESSORS_ONLN);
    struct {
        const char *name;
        int busy, pin;
    } cond[4] = {{"quiet", 0, -1}, {"one busy process", 1, -1}, {"one busy process, pinned to the last core", 1, 1},
                 {"two busy processes", 2, -1}};
    double loadavg[3] = {0, 0, 0};
    getloadavg(loadavg, 3);
    printf("bench_contention (C): %s, %zu vertices, %zu handles, %zu calls per line, %ld cores, load %.2f %.2f %.2f\n",
           have ? "ICT face" : "grid 97x97 (ICT absent)", g.n, nh, CALLS, ncpu, loadavg[0], loadavg[1], loadavg[2]);
    bench_stats res[4][2][2], bat[4][2];
    float *seq = malloc(frames * 3 * g.n * sizeof(float));
    double tb[15];
    for (int c = 0; c < 4; ++c) {
        pid_t kids[2];
        for (int k = 0; k < cond[c].busy; ++k) kids[k] = busy_child(cond[c].pin > 0 ? (int)ncpu - 1 : -1);
        if (cond[c].busy) usleep(300000);
        for (int p = 0; p < 2; ++p) frame_stats(d[p], H, frames, nh, out, t, t1, res[c][p]);
        for (int th = 0; th < 2; ++th) { /* the 500-frame batch, float32 basis */
            cgp_error e;
            const int reps = CALLS < 1000 ? 5 : 15;
            for (int r = 0; r < reps; ++r) {
                double t0 = bench_now_us();
                cgp_deformer_deform_batch_f32(d[0][th], frames, H, seq, 0, &e);
                tb[r] = bench_now_us() - t0;
            }
            bat[c][th] = bench_summarise(tb, (size_t)reps);
        }
        gp_stats(gp, GX, frames, gd, t, t1, gres[c]);
        for (int k = 0; k < cond[c].busy; ++k) {
            kill(kids[k], SIGKILL);
            waitpid(kids[k], NULL, 0);
        }
        getloadavg(loadavg, 3);
        printf("  [%s done, load %.2f]\n", cond[c].name, loadavg[0]);
    }
    for (int p = 0; p < 2; ++p) {
        double q1 = res[0][p][1].median;
        for (int c = 0; c < 4; ++c)
            printf("deform frame %s  %-42s default %7.1f / %8.1f us   threads=1 %7.1f / %8.1f us   "
                   "default/quiet-1: median %.2fx p99 %.2fx\n",
                   pname[p], cond[c].name, res[c][p][0].median, res[c][p][0].p99, res[c][p][1].median,
                   res[c][p][1].p99, res[c][p][0].median / q1, res[c][p][0].p99 / q1);
    }
    /* spaced like an engine's frames (one call every 16 ms, the process asleep between): the cost an engine sees
     * when its own work runs between the calls. On this VM the basis no longer sits in the caches then. */
    {
        enum { SPACED = 150 };
        double ts[4][SPACED];
        cgp_error e;
        for (size_t r = 0; r < SPACED; ++r)
            for (int k = 0; k < 4; ++k) {
                usleep(16000);
                double t0 = bench_now_us();
                cgp_deformer_deform_f32(d[k / 2][k % 2], H + (r % frames) * 3 * nh, out, &e);
                ts[k][r] = bench_now_us() - t0;
            }
        for (int p = 0; p < 2; ++p) {
            bench_stats a = bench_summarise(ts[2 * p], SPACED), b = bench_summarise(ts[2 * p + 1], SPACED);
            printf("deform frame %s  one call every 16 ms (asleep between)    default %7.1f / %8.1f us   threads=1 "
                   "%7.1f / %8.1f us   (back to back, quiet: threads=1 %.1f us)\n",
                   pname[p], a.median, a.p99, b.median, b.p99, res[0][p][1].median);
        }
    }
    for (int c = 0; c < 4; ++c)
        printf("GP predict of one frame (N %zu, D %zu)  %-38s default %7.2f / %8.2f us   threads=1 %7.2f / %8.2f us   "
               "default/quiet-1: median %.2fx p99 %.2fx\n",
               gn, gd, cond[c].name, gres[c][0].median, gres[c][0].p99, gres[c][1].median, gres[c][1].p99,
               gres[c][0].median / gres[0][1].median, gres[c][0].p99 / gres[0][1].median);
    for (int c = 0; c < 4; ++c)
        printf("batch of %zu frames float32  %-42s default %8.2f ms   threads=1 %8.2f ms   default/threads=1 %.2fx\n",
               frames, cond[c].name, 1e-3 * bat[c][0].median, 1e-3 * bat[c][1].median,
               bat[c][0].median / bat[c][1].median);
    free(seq);
    for (int p = 0; p < 2; ++p)
        for (int th = 0; th < 2; ++th) cgp_deformer_destroy(d[p][th]);
    cgp_gp_destroy(gp);
    free(S), free(T), free(GX), free(t1);
    free(hs), free(H), free(out), free(t), free(g.V), free(g.F);
    return 0;
}
