/* The GP hyper-parameter fit's optimizer: libcgp's own L-BFGS (libcgp/src/lbfgs.c, MIT) against nlopt's
 * NLOPT_LD_LBFGS (LGPL luksan code, what cgp_gp_fit used before), measured in the same run on the same fit:
 * cgp_gp_fit_with (gp.c's whole fit: starts, coarse runs, polishing, bounds) with either minimiser. Per case:
 * fit time median and p99 over the repeats (the two alternate, so machine noise hits both alike) and the
 * negative log-likelihood each reached (cgp_gp_nlml at the fitted theta; lower is better).
 * Data: D = D' = 27 features (a region model's size), T = S + 0.3 tanh(S W) + small noise, N = 10 .. 300
 * training frames, isotropic and ARD kernels, and the same at scale 1e-3 and 1e3 (the fit is unit-free).
 * Built from libcgp's sources (it calls gp.c's internal cgp_gp_fit_with); OpenBLAS single-threaded. */
#define _POSIX_C_SOURCE 200809L
#include "bench_common.h"
#include "gp.h"

#include <math.h>
#include <nlopt.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

enum { D = 27 };

static unsigned long long seed = 11; /* bench_common.h's PRNG */
static double uniform(void) { return bench_uniform(&seed); }
static double normal(void) { return bench_normal(&seed); }

static void make_data(size_t n, double scale, double *S, double *T, const double *W) {
    for (size_t i = 0; i < n * D; ++i) S[i] = normal();
    for (size_t i = 0; i < n; ++i)
        for (size_t j = 0; j < D; ++j) {
            double t = 0;
            for (size_t k = 0; k < D; ++k) t += S[i * D + k] * W[k * D + j];
            T[i * D + j] = S[i * D + j] + 0.3 * tanh(t) + 0.01 * normal();
        }
    for (size_t i = 0; i < n * D; ++i) S[i] *= scale, T[i] *= scale;
}

/* Evaluations of the last fit per minimiser (bench bookkeeping: the fit's cost is ~one factorisation each). */
static long evals_own, evals_nlopt;

static cgp_status own_lbfgs(size_t n, double *x, cgp_lbfgs_fn fn, void *user, const cgp_lbfgs_opts *o,
                            const cgp_allocator *alloc, cgp_lbfgs_result *r, cgp_error *err) {
    cgp_status st = cgp_lbfgs_minimize(n, x, fn, user, o, alloc, r, err);
    evals_own += r->evals;
    return st;
}

/* ---- the peer: nlopt's L-BFGS behind gp.c's minimiser contract ---- */

typedef struct nlopt_ctx {
    cgp_lbfgs_fn fn;
    void *user;
    nlopt_opt opt;
    int evals;
} nlopt_ctx;

static double nlopt_fn(unsigned n, const double *x, double *grad, void *data) {
    nlopt_ctx *c = data;
    int stop = 0;
    double g_local[64];
    double *g = grad ? grad : (n <= 64 ? g_local : NULL);
    ++c->evals;
    double f = c->fn(x, g, c->user, &stop);
    if (stop) nlopt_force_stop(c->opt);
    return f;
}

static cgp_status nlopt_lbfgs(size_t n, double *x, cgp_lbfgs_fn fn, void *user, const cgp_lbfgs_opts *o,
                              const cgp_allocator *alloc, cgp_lbfgs_result *r, cgp_error *err) {
    (void)alloc;
    nlopt_opt opt = nlopt_create(NLOPT_LD_LBFGS, (unsigned)n);
    if (!opt) return cgp_fail(err, CGP_ERR_OUT_OF_MEMORY, "nlopt_create failed");
    nlopt_ctx c = {fn, user, opt, 0};
    if (o->lower) nlopt_set_lower_bounds(opt, o->lower);
    if (o->upper) nlopt_set_upper_bounds(opt, o->upper);
    nlopt_set_min_objective(opt, nlopt_fn, &c);
    nlopt_set_maxeval(opt, o->max_evals);
    nlopt_set_ftol_rel(opt, o->ftol_rel);
    nlopt_set_xtol_rel(opt, o->xtol_rel);
    double f = HUGE_VAL;
    nlopt_optimize(opt, x, &f); /* gp.c keeps its own best point whatever the return code */
    nlopt_destroy(opt);
    evals_nlopt += c.evals;
    r->f = f;
    r->evals = c.evals;
    r->iterations = 0;
    r->reason = CGP_LBFGS_MAX_EVALS;
    cgp_ok(err);
    return CGP_OK;
}

/* ---- the cases ---- */

static void print_line(const char *name, bench_stats a, double nlml_a, long ea, bench_stats b, double nlml_b,
                       long eb) {
    printf("%-22s own: median %9.1f us p99 %9.1f us %3ld evals NLML %.10g | nlopt: median %9.1f us p99 %9.1f us "
           "%3ld evals NLML %.10g | time ratio %5.2f  NLML own - nlopt %+.3g\n",
           name, a.median, a.p99, ea, nlml_a, b.median, b.p99, eb, nlml_b, a.median / b.median, nlml_a - nlml_b);
}

static int run_case(int n, int ard, double scale, int reps, const double *W) {
    double *S = malloc(sizeof(double) * n * D), *T = malloc(sizeof(double) * n * D);
    double *ta = malloc(sizeof(double) * reps), *tb = malloc(sizeof(double) * reps);
    make_data((size_t)n, scale, S, T, W);
    cgp_gp_opts o = cgp_gp_opts_default();
    o.ard = ard;
    cgp_gp *ga = NULL, *gb = NULL;
    cgp_error e;
    double fa = NAN, fb = NAN;
    int ok = cgp_gp_create(&o, &ga, &e) == CGP_OK && cgp_gp_create(&o, &gb, &e) == CGP_OK;
    for (int r = 0; ok && r < reps; ++r) {
        evals_own = evals_nlopt = 0;
        double t0 = bench_now_us();
        ok &= cgp_gp_fit_with(ga, (size_t)n, D, S, D, T, NULL, 1, own_lbfgs, &e) == CGP_OK;
        double t1 = bench_now_us();
        ok &= cgp_gp_fit_with(gb, (size_t)n, D, S, D, T, NULL, 1, nlopt_lbfgs, &e) == CGP_OK;
        double t2 = bench_now_us();
        ta[r] = t1 - t0;
        tb[r] = t2 - t1;
    }
    ok = ok && cgp_gp_nlml(ga, NULL, &fa, NULL, &e) == CGP_OK && cgp_gp_nlml(gb, NULL, &fb, NULL, &e) == CGP_OK;
    if (!ok) fprintf(stderr, "N=%d ard=%d scale=%g: %s\n", n, ard, scale, e.msg);
    else {
        char name[64];
        snprintf(name, sizeof name, "fit N=%d %s x%g", n, ard ? "ARD" : "iso", scale);
        print_line(name, bench_summarise(ta, (size_t)reps), fa, evals_own, bench_summarise(tb, (size_t)reps), fb,
                   evals_nlopt);
    }
    cgp_gp_destroy(ga);
    cgp_gp_destroy(gb);
    free(S), free(T), free(ta), free(tb);
    return ok ? 0 : 1;
}

int main(int argc, char **argv) {
    if (!getenv("OPENBLAS_NUM_THREADS")) { /* the fit is sequential: OpenBLAS's pool only adds noise here */
        setenv("OPENBLAS_NUM_THREADS", "1", 1);
        execv("/proc/self/exe", argv);
    }
    (void)argc;
    double W[D * D];
    for (int i = 0; i < D * D; ++i) W[i] = normal() / sqrt((double)D);
    printf("bench_gp_optimizer: D = %d, OPENBLAS_NUM_THREADS=%s; NLML in the data's units (shifts by N D log s "
           "with the scale s)\n", D, getenv("OPENBLAS_NUM_THREADS"));
    int bad = 0;
    const int sizes[] = {10, 30, 100, 300}, reps[] = {41, 31, 15, 5};
    for (int k = 0; k < 4; ++k)
        for (int ard = 0; ard <= 1; ++ard) bad |= run_case(sizes[k], ard, 1.0, reps[k], W);
    for (int k = 0; k < 2; ++k) {
        bad |= run_case(30, k, 1e-3, 15, W);
        bad |= run_case(30, k, 1e3, 15, W);
    }
    return bad;
}
