/* Tests of libcgp's parallel loop (threads.c) through the deformer: the result of every batch call is the
 * serial result bit for bit whichever executor runs it -- libcgp's own helpers, threads = 1, or a caller's
 * cgp_parallel_for that runs the ranges in reverse, on pthreads, or hands out uneven pieces (issue 16). */
#include "cgp/cgp.h"
#include "../../libcgp/src/internal.h" /* cgp_frame_policy: the deformer frame's team-or-alone rule */
#include "test_macros.h"
#include "grid_mesh.h"

#include <pthread.h>
#include <sys/wait.h>
#include <unistd.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

static double lcg(unsigned long long *s) {
    *s = *s * 6364136223846793005ull + 1442695040888963407ull;
    return (double)(*s >> 11) / 9007199254740992.0;
}

/* ---- executors ---- */
typedef struct exec_stats {
    int calls;
    size_t ranges;
} exec_stats;

/* One range per item, last first. */
static void run_reverse(void *user, size_t count, size_t grain, cgp_range_fn body, void *ctx) {
    (void)grain;
    exec_stats *s = user;
    ++s->calls;
    for (size_t i = count; i-- > 0;) {
        body(ctx, i, i + 1);
        ++s->ranges;
    }
}

/* Everything as one range [0, count) on the calling thread. */
static void run_whole(void *user, size_t count, size_t grain, cgp_range_fn body, void *ctx) {
    (void)grain;
    exec_stats *s = user;
    ++s->calls;
    ++s->ranges;
    body(ctx, 0, count);
}

typedef struct pt_arg {
    cgp_range_fn body;
    void *ctx;
    size_t b, e;
} pt_arg;

static void *pt_main(void *p) {
    pt_arg *a = p;
    a->body(a->ctx, a->b, a->e);
    return NULL;
}

/* One pthread per item (an engine's workers), joined before returning. */
static void run_pthreads(void *user, size_t count, size_t grain, cgp_range_fn body, void *ctx) {
    (void)grain;
    exec_stats *s = user;
    ++s->calls;
    pthread_t th[64];
    pt_arg args[64];
    size_t k = count < 64 ? count : 64;
    for (size_t i = 0; i < k; ++i) {
        args[i] = (pt_arg){body, ctx, i, i + 1 < k ? i + 1 : count};
        pthread_create(&th[i], NULL, pt_main, &args[i]);
        ++s->ranges;
    }
    for (size_t i = 0; i < k; ++i) pthread_join(th[i], NULL);
}

static cgp_deformer *make(const mesh *g, const int64_t *handles, size_t h, int mode, int precision, int threads,
                          cgp_parallel_for pf) {
    cgp_deformer_opts o = cgp_deformer_opts_default();
    o.mode = mode;
    o.precision = precision;
    o.threads = threads;
    o.parallel_for = pf;
    cgp_deformer *d = NULL;
    cgp_error e;
    CHECK_STATUS(cgp_deformer_create(g->n, g->V, g->m, g->F, h, handles, &o, &d, &e), CGP_OK, e);
    return d;
}

/* Batch deform (f64 and f32 outputs) by every executor equals frame-by-frame deform on a serial deformer. */
static void check_mode(int mode, int precision) {
    mesh g = make_grid(60, 60, 11); /* 3600 vertices: above the serial threshold in basis mode */
    enum { H = 40, FR = 37 };
    int64_t handles[H];
    for (size_t k = 0; k < H; ++k) handles[k] = (int64_t)((k * 977) % g.n);
    for (size_t a = 0; a < H; ++a) /* distinct */
        for (size_t b = 0; b < a; ++b)
            if (handles[a] == handles[b]) handles[a] = (handles[a] + 1) % (int64_t)g.n, b = (size_t)-1;
    double *Hp = malloc(FR * 3 * H * sizeof(double));
    float *Hf = malloc(FR * 3 * H * sizeof(float));
    unsigned long long st = 5;
    for (size_t f = 0; f < FR; ++f)
        for (size_t k = 0; k < H; ++k)
            for (int c = 0; c < 3; ++c) {
                double v = g.V[3 * (size_t)handles[k] + c] + 0.05 * (lcg(&st) - 0.5);
                Hp[(f * H + k) * 3 + c] = v;
                Hf[(f * H + k) * 3 + c] = (float)v;
            }
    const size_t N3 = 3 * g.n;
    double *ref = malloc(FR * N3 * sizeof(double)), *out = malloc(FR * N3 * sizeof(double));
    float *ref32 = malloc(FR * N3 * sizeof(float)), *out32 = malloc(FR * N3 * sizeof(float));
    cgp_parallel_for none = {NULL, NULL};
    cgp_error e;
    cgp_deformer *serial = make(&g, handles, H, mode, precision, 1, none);
    for (size_t f = 0; f < FR; ++f) {
        CHECK_STATUS(cgp_deformer_deform(serial, Hp + f * 3 * H, ref + f * N3, &e), CGP_OK, e);
        CHECK_STATUS(cgp_deformer_deform_f32(serial, Hf + f * 3 * H, ref32 + f * N3, &e), CGP_OK, e);
    }
    exec_stats sr = {0, 0}, sw = {0, 0}, sp = {0, 0};
    struct {
        int threads;
        cgp_parallel_for pf;
        exec_stats *stats;
    } cases[] = {{0, none, NULL},
                 {3, none, NULL},
                 {4, {run_reverse, &sr}, &sr},
                 {2, {run_whole, &sw}, &sw},
                 {4, {run_pthreads, &sp}, &sp}};
    for (size_t c = 0; c < sizeof cases / sizeof cases[0]; ++c) {
        cgp_deformer *d = make(&g, handles, H, mode, precision, cases[c].threads, cases[c].pf);
        if (!d) continue;
        int calls0 = cases[c].stats ? cases[c].stats->calls : 0;
        memset(out, 0, FR * N3 * sizeof(double));
        memset(out32, 0, FR * N3 * sizeof(float));
        CHECK_STATUS(cgp_deformer_deform_batch(d, FR, Hp, out, 0, &e), CGP_OK, e);
        CHECK(memcmp(out, ref, FR * N3 * sizeof(double)) == 0);
        CHECK_STATUS(cgp_deformer_deform_batch_f32(d, FR, Hf, out32, 0, &e), CGP_OK, e);
        CHECK(memcmp(out32, ref32, FR * N3 * sizeof(float)) == 0);
        /* the caller's executor really ran the batch calls (the test would pass vacuously otherwise) */
        if (cases[c].stats) CHECK(cases[c].stats->calls >= calls0 + 2);
        /* single frames (never on the caller's executor): same bits as the serial deformer, many times over */
        for (int rep = 0; rep < 50; ++rep) {
            size_t f = (size_t)rep % FR;
            CHECK_STATUS(cgp_deformer_deform(d, Hp + f * 3 * H, out, &e), CGP_OK, e);
            CHECK(memcmp(out, ref + f * N3, N3 * sizeof(double)) == 0);
        }
        cgp_deformer_destroy(d);
    }
    CHECK(sp.ranges > 1); /* the pthread executor did split the work */
    cgp_deformer_destroy(serial);
    free(Hp), free(Hf), free(ref), free(out), free(ref32), free(out32), free(g.V), free(g.F);
}

TEST(basis_f32_any_executor) { check_mode(CGP_DEFORMER_MODE_BASIS, CGP_DEFORMER_FLOAT32); }
TEST(basis_f64_any_executor) { check_mode(CGP_DEFORMER_MODE_BASIS, CGP_DEFORMER_FLOAT64); }
TEST(solve_any_executor) { check_mode(CGP_DEFORMER_MODE_SOLVE, CGP_DEFORMER_FLOAT64); }

/* Many deformers with helper threads made and destroyed, some never used: nothing hangs or leaks a thread. */
TEST(teams_come_and_go) {
    mesh g = make_grid(12, 12, 11);
    int64_t handles[4] = {0, 11, 132, 143};
    cgp_parallel_for none = {NULL, NULL};
    for (int i = 0; i < 40; ++i) {
        cgp_deformer *d = make(&g, handles, 4, CGP_DEFORMER_MODE_BASIS, CGP_DEFORMER_FLOAT32, 2 + i % 3, none);
        if (d && i % 2) {
            double P[12], out[3 * 144];
            for (int k = 0; k < 4; ++k)
                for (int c = 0; c < 3; ++c) P[3 * k + c] = g.V[3 * handles[k] + c] + 0.01 * c;
            cgp_error e;
            CHECK_STATUS(cgp_deformer_deform(d, P, out, &e), CGP_OK, e);
        }
        cgp_deformer_destroy(d);
    }
    free(g.V), free(g.F);
}

/* GP predict of a batch big enough to split (N = 150 training frames, 4000 queries): any executor, same bits. */
TEST(gp_predict_any_executor) {
    enum { N = 150, DI = 12, DO = 12, Q = 4000 };
    double *S = malloc(N * DI * sizeof(double)), *T = malloc(N * DO * sizeof(double));
    double *X = malloc(Q * DI * sizeof(double));
    unsigned long long st = 9;
    for (size_t i = 0; i < N * DI; ++i) S[i] = lcg(&st) - 0.5;
    for (size_t i = 0; i < N; ++i)
        for (size_t j = 0; j < DO; ++j) T[i * DO + j] = S[i * DI + j % DI] + 0.1 * sin(3.0 * S[i * DI + (j + 1) % DI]);
    for (size_t i = 0; i < Q * DI; ++i) X[i] = lcg(&st) - 0.5;
    exec_stats sr = {0, 0}, sp = {0, 0};
    cgp_parallel_for pfs[3] = {{NULL, NULL}, {run_reverse, &sr}, {run_pthreads, &sp}};
    double *U[3], *V[3];
    for (int c = 0; c < 3; ++c) {
        cgp_gp_opts o = cgp_gp_opts_default();
        o.parallel_for = pfs[c];
        cgp_gp *gp = NULL;
        cgp_error e;
        CHECK_STATUS(cgp_gp_create(&o, &gp, &e), CGP_OK, e);
        CHECK_STATUS(cgp_gp_fit(gp, N, DI, S, DO, T, NULL, 1, &e), CGP_OK, e); /* deterministic: the same fit 3x */
        U[c] = malloc(Q * DO * sizeof(double));
        V[c] = malloc(Q * sizeof(double));
        CHECK_STATUS(cgp_gp_predict(gp, Q, X, U[c], V[c], c == 0 ? 1 : 4, &e), CGP_OK, e);
        cgp_gp_destroy(gp);
    }
    fprintf(stderr, "gp executors: reverse %d calls %zu ranges, pthreads %d calls\n", sr.calls, sr.ranges, sp.calls);
    CHECK(sr.calls >= 1 && sr.ranges > 1 && sp.calls >= 1); /* the executors really ran the batch */
    for (int c = 1; c < 3; ++c) {
        CHECK(memcmp(U[c], U[0], Q * DO * sizeof(double)) == 0);
        CHECK(memcmp(V[c], V[0], Q * sizeof(double)) == 0);
    }
    for (int c = 0; c < 3; ++c) free(U[c]), free(V[c]);
    free(S), free(T), free(X);
}

/* The GP's own team (batches too small for threads started per call, session 8): one call at a time takes it,
 * a call finding it busy runs as if it had none, and the policy moves batches between alone and the team. Four
 * pthreads predicting on one handle at once, 60 calls each (both ways probed), every result the threads = 1
 * batch's bits. */
typedef struct gp_race {
    const cgp_gp *gp;
    const double *X, *U1, *V1;
    size_t m, d_out;
    int same, ok;
} gp_race;

static void *gp_racer(void *arg) {
    gp_race *r = arg;
    double *U = malloc(r->m * r->d_out * sizeof(double)), *V = malloc(r->m * sizeof(double));
    for (int k = 0; k < 60; ++k) {
        cgp_error e;
        r->ok &= cgp_gp_predict(r->gp, r->m, r->X, U, V, 0, &e) == CGP_OK;
        r->same &= memcmp(U, r->U1, r->m * r->d_out * sizeof(double)) == 0 && memcmp(V, r->V1, r->m * sizeof(double)) == 0;
    }
    free(U), free(V);
    return NULL;
}

/* A GP of the style model's shape (20 key frames, D = D' = 37) and Q = 300 frames to predict (300 x 20 x 84
 * multiply-adds: the GP's team, under the 1.2e7 that starts threads per call), with the threads = 1 batch in
 * U1, V1. NULL when the fit fails (checked). */
enum { TEAM_N = 20, TEAM_D = 37, TEAM_Q = 300 };
typedef struct team_gp {
    cgp_gp *gp;
    double S[TEAM_N * TEAM_D], T[TEAM_N * TEAM_D], X[TEAM_Q * TEAM_D], U1[TEAM_Q * TEAM_D], V1[TEAM_Q];
} team_gp;

static cgp_gp *team_gp_make(team_gp *g, unsigned long long seed) {
    const size_t nd = TEAM_N * TEAM_D;
    for (size_t i = 0; i < nd; ++i) g->S[i] = lcg(&seed) - 0.5;
    for (size_t i = 0; i < nd; ++i) g->T[i] = g->S[i] + 0.2 * sin(4.0 * g->S[(i + 1) % nd]);
    for (size_t i = 0; i < TEAM_Q * TEAM_D; ++i) g->X[i] = lcg(&seed) - 0.5;
    g->gp = NULL;
    cgp_error e;
    CHECK_STATUS(cgp_gp_create(NULL, &g->gp, &e), CGP_OK, e);
    CHECK_STATUS(cgp_gp_fit(g->gp, TEAM_N, TEAM_D, g->S, TEAM_D, g->T, NULL, 1, &e), CGP_OK, e);
    CHECK_STATUS(cgp_gp_predict(g->gp, TEAM_Q, g->X, g->U1, g->V1, 1, &e), CGP_OK, e);
    return g->gp;
}

TEST(gp_team_shared_by_concurrent_calls) {
    static team_gp g;
    cgp_gp *gp = team_gp_make(&g, 5);
    if (!gp) return;
    gp_race r[4];
    pthread_t th[4];
    for (int k = 0; k < 4; ++k) {
        r[k] = (gp_race){gp, g.X, g.U1, g.V1, TEAM_Q, TEAM_D, 1, 1};
        CHECK(pthread_create(&th[k], NULL, gp_racer, &r[k]) == 0);
    }
    for (int k = 0; k < 4; ++k) pthread_join(th[k], NULL);
    for (int k = 0; k < 4; ++k) CHECK(r[k].ok && r[k].same);
    cgp_gp_destroy(gp); /* with its team's helper joined */
}

/* A child of fork() inherits handles whose teams' threads stayed in the parent (Python's multiprocessing forks
 * by default on Linux): there a team call runs every chunk on the caller, with the same bits, and destroying the
 * handle frees it without joining threads that do not exist (that join waited forever). The child is killed
 * by alarm() after 20 s, so a hang fails the test instead of stopping it. */
TEST(teams_after_fork) {
    static team_gp g;
    cgp_gp *gp = team_gp_make(&g, 6);
    if (!gp) return;
    enum { Q = TEAM_Q, D = TEAM_D };
    static double U0[TEAM_Q * TEAM_D], V0[TEAM_Q];
    cgp_error e;
    for (int k = 0; k < 40; ++k) CHECK_STATUS(cgp_gp_predict(gp, Q, g.X, U0, V0, 0, &e), CGP_OK, e); /* team made */
    CHECK(memcmp(U0, g.U1, sizeof U0) == 0 && memcmp(V0, g.V1, sizeof V0) == 0);
    fflush(NULL);
    pid_t child = fork();
    if (child == 0) {
        alarm(20);
        double *U = malloc(Q * D * sizeof(double)), V[Q];
        int same = 1;
        for (int k = 0; k < 40; ++k) {
            cgp_error ce;
            same &= cgp_gp_predict(gp, Q, g.X, U, V, 0, &ce) == CGP_OK;
            same &= memcmp(U, g.U1, Q * D * sizeof(double)) == 0 && memcmp(V, g.V1, sizeof V) == 0;
        }
        cgp_gp_destroy(gp);
        _exit(same ? 0 : 1);
    }
    CHECK(child > 0);
    int status = -1;
    if (child > 0) waitpid(child, &status, 0);
    CHECK(WIFEXITED(status) && WEXITSTATUS(status) == 0);
    cgp_gp_destroy(gp); /* the parent's team: its helpers joined as usual */
}

/* The deformer frame's policy (cgp_frame_policy, threads.c) driven by made-up timings, no clock: the faster way
 * wins with a probe of the other every 16th frame; one team frame over 3x the typical alone frame (a stall) sends
 * frames alone with the team tried only every 64th; 44 stall-free team probes bring it back, 43 do not. */
static int run_policy(cgp_frame_policy *fp, int frames, double alone_us, double team_us, int *team_frames) {
    int last = -1;
    *team_frames = 0;
    for (int f = 0; f < frames; ++f) {
        last = cgp_frame_policy_choose(fp);
        *team_frames += last;
        cgp_frame_policy_record(fp, last, last ? team_us : alone_us);
    }
    return last;
}

TEST(frame_policy_stall_rule) {
    cgp_frame_policy fp;
    memset(&fp, 0, sizeof fp);
    int team;
    /* warm-up: the team is tried first (unmeasured), alone on the 16th frame; then the faster way, the team */
    run_policy(&fp, 64, 100.0, 60.0, &team);
    CHECK(fp.avg_us[0] == 100.0 && fp.avg_us[1] == 60.0);
    run_policy(&fp, 128, 100.0, 60.0, &team);
    CHECK(team == 128 - 128 / CGP_FRAME_PROBE); /* every 16th frame probes alone */
    /* the team slower on average: alone wins, the team probed every 16th frame */
    cgp_frame_policy slow = fp;
    run_policy(&slow, 256, 100.0, 200.0, &team); /* 200 < 3 x 100: slower, not a stall */
    CHECK(slow.stall_rate[1] == 0.0);
    run_policy(&slow, 128, 100.0, 200.0, &team);
    CHECK(team == 128 / CGP_FRAME_PROBE);
    /* one stall of the team (2 ms against a typical 0.1 ms alone) */
    CHECK(cgp_frame_policy_choose(&fp) == 1);
    cgp_frame_policy_record(&fp, 1, 2000.0);
    CHECK(fp.stall_rate[1] > CGP_FRAME_STALL_MAX);
    /* frames now run alone; the team only on every 64th frame */
    const unsigned c0 = fp.count;
    int probes = 0;
    for (int f = 0; f < 43 * CGP_FRAME_PROBE_SLOW; ++f) {
        int way = cgp_frame_policy_choose(&fp);
        CHECK(way == (fp.count % CGP_FRAME_PROBE_SLOW == 0));
        probes += way;
        cgp_frame_policy_record(&fp, way, way ? 60.0 : 100.0);
    }
    CHECK(probes == (int)((c0 + 43 * CGP_FRAME_PROBE_SLOW) / CGP_FRAME_PROBE_SLOW - c0 / CGP_FRAME_PROBE_SLOW));
    CHECK(probes == 43);
    CHECK(fp.stall_rate[1] > CGP_FRAME_STALL_MAX); /* 43 good probes: still above 1 in 128 */
    /* the 44th good probe takes the rate under 1 in 128: the team is back, probed alone every 16th frame */
    int way = -1;
    while (way != 1) {
        way = cgp_frame_policy_choose(&fp);
        cgp_frame_policy_record(&fp, way, way ? 60.0 : 100.0);
    }
    CHECK(fp.stall_rate[1] < CGP_FRAME_STALL_MAX);
    run_policy(&fp, 128, 100.0, 60.0, &team);
    CHECK(team == 128 - 128 / CGP_FRAME_PROBE);
    /* stalls of frames run alone never exclude the team; a stall needs > 3x: exactly 3x is not one */
    cgp_frame_policy q;
    memset(&q, 0, sizeof q);
    run_policy(&q, 64, 100.0, 60.0, &team);
    cgp_frame_policy_record(&q, 1, 300.0);
    CHECK(q.stall_rate[1] == 0.0);
    cgp_frame_policy_record(&q, 0, 5000.0);
    CHECK(q.stall_rate[1] == 0.0 && q.stall_rate[0] > 0);
    CHECK(q.avg_us[0] == 100.0 + 0.125 * (125.0 - 100.0)); /* a slow sample counts at most 1.25x the average */
    /* a clock that goes back, or NaN: a fast frame, never a stall or a NaN average */
    cgp_frame_policy_record(&q, 1, -5.0);
    cgp_frame_policy_record(&q, 1, NAN);
    CHECK(q.stall_rate[1] == 0.0 && isfinite(q.avg_us[1]));
}

int main(void) {
    RUN(gp_predict_any_executor);
    RUN(gp_team_shared_by_concurrent_calls);
    RUN(teams_after_fork);
    RUN(basis_f32_any_executor);
    RUN(basis_f64_any_executor);
    RUN(solve_any_executor);
    RUN(teams_come_and_go);
    RUN(frame_policy_stall_rule);
    return test_summary();
}
