/* libcgp's own L-BFGS (lbfgs.c), the GP fit's optimizer: minima of known functions (a convex quadratic, the
 * Rosenbrock valley, a box-constrained quadratic whose minimum lies on the bounds), scale invariance of the
 * stopping rules, and robustness: NaN / Inf regions, NaN gradients, a stop request, the evaluation budget,
 * bad arguments. Every run must stay within max_evals. */
#include "cgp/cgp.h"
#include "../../libcgp/src/lbfgs.h"
#include "test_macros.h"

#include <math.h>

typedef struct problem {
    int evals, stop_after; /* stop_after > 0: set *stop on that evaluation */
    double nan_beyond;     /* > 0: f = NaN where |x_0| > nan_beyond */
    int nan_gradient;      /* gradient entry 1 is NaN */
    double scale;          /* f multiplied by it */
} problem;

/* sum_i (i + 1) (x_i - c_i)^2, c_i = i - 1 */
static double quadratic(const double *x, double *g, void *u, int *stop) {
    problem *p = u;
    ++p->evals;
    if (p->stop_after > 0 && p->evals >= p->stop_after) *stop = 1;
    double f = 0;
    for (int i = 0; i < 6; ++i) {
        double r = x[i] - (i - 1.0);
        f += (i + 1.0) * r * r;
        g[i] = 2.0 * (i + 1.0) * r * p->scale;
    }
    if (p->nan_gradient) g[1] = NAN;
    if (p->nan_beyond > 0 && fabs(x[0]) > p->nan_beyond) return NAN;
    return f * p->scale;
}

static double rosenbrock(const double *x, double *g, void *u, int *stop) {
    problem *p = u;
    ++p->evals;
    (void)stop;
    double a = 1 - x[0], b = x[1] - x[0] * x[0];
    g[0] = -2 * a - 400 * x[0] * b;
    g[1] = 200 * b;
    return a * a + 100 * b * b;
}

static cgp_lbfgs_opts opts(int max_evals) {
    cgp_lbfgs_opts o = {NULL, NULL, max_evals, 1e-14, 1e-12, 0};
    return o;
}

TEST(quadratic_minimum) {
    for (int k = 0; k < 3; ++k) { /* the stopping rules are relative: f scaled 1e-6, 1, 1e6 */
        problem p = {0, 0, 0, 0, k == 0 ? 1e-6 : (k == 1 ? 1.0 : 1e6)};
        double x[6] = {5, -3, 2, 8, -1, 0.5};
        cgp_lbfgs_opts o = opts(200);
        cgp_lbfgs_result r;
        cgp_error e;
        CHECK_STATUS(cgp_lbfgs_minimize(6, x, quadratic, &p, &o, NULL, &r, &e), CGP_OK, e);
        for (int i = 0; i < 6; ++i) CHECK_NEAR(x[i], i - 1.0, 1e-6);
        CHECK(r.evals == p.evals && r.evals <= 200 && r.evals < 60);
        CHECK(r.reason == CGP_LBFGS_FTOL || r.reason == CGP_LBFGS_XTOL || r.reason == CGP_LBFGS_GRADIENT);
        CHECK(r.f <= 1e-10 * p.scale);
    }
}

TEST(rosenbrock_valley) {
    problem p = {0};
    double x[2] = {-1.2, 1.0};
    cgp_lbfgs_opts o = opts(500);
    cgp_lbfgs_result r;
    cgp_error e;
    CHECK_STATUS(cgp_lbfgs_minimize(2, x, rosenbrock, &p, &o, NULL, &r, &e), CGP_OK, e);
    CHECK_NEAR(x[0], 1.0, 1e-5);
    CHECK_NEAR(x[1], 1.0, 1e-5);
    CHECK(r.evals <= 500 && r.f < 1e-10);
}

TEST(bounds_hold_and_minimum_on_them) {
    /* the unconstrained minimum c = (-1, 0, 1, 2, 3, 4) lies outside [0, 2.5]^6 for i = 0, 4, 5 */
    double lo[6], hi[6];
    for (int i = 0; i < 6; ++i) lo[i] = 0.0, hi[i] = 2.5;
    problem p = {0, 0, 0, 0, 1.0};
    double x[6] = {10, -10, 1, 1, 1, 1}; /* outside: projected first */
    cgp_lbfgs_opts o = opts(300);
    o.lower = lo;
    o.upper = hi;
    cgp_lbfgs_result r;
    cgp_error e;
    CHECK_STATUS(cgp_lbfgs_minimize(6, x, quadratic, &p, &o, NULL, &r, &e), CGP_OK, e);
    const double want[6] = {0, 0, 1, 2, 2.5, 2.5};
    for (int i = 0; i < 6; ++i) {
        CHECK_NEAR(x[i], want[i], 1e-6);
        CHECK(x[i] >= lo[i] && x[i] <= hi[i]);
    }
    double lo_bad[6] = {0, 0, 3, 0, 0, 0}; /* lower > upper */
    o.lower = lo_bad;
    CHECK_STATUS(cgp_lbfgs_minimize(6, x, quadratic, &p, &o, NULL, &r, &e), CGP_ERR_INVALID_ARG, e);
}

TEST(nonfinite_regions_stop_and_budget) {
    cgp_error e;
    cgp_lbfgs_result r;
    /* NaN beyond |x0| > 6: the first step overshoots into it from x0 = 5.9 and must back off */
    problem p = {0, 0, 6.0, 0, 1.0};
    double x[6] = {5.9, 0, 1, 2, 3, 4};
    cgp_lbfgs_opts o = opts(200);
    CHECK_STATUS(cgp_lbfgs_minimize(6, x, quadratic, &p, &o, NULL, &r, &e), CGP_OK, e);
    CHECK_NEAR(x[0], -1.0, 1e-6);
    /* a NaN gradient entry reads as 0: variable 1 stays, the others converge; f stays finite */
    problem q = {0, 0, 0, 1, 1.0};
    double y[6] = {3, 7, 3, 3, 3, 3};
    CHECK_STATUS(cgp_lbfgs_minimize(6, y, quadratic, &q, &o, NULL, &r, &e), CGP_OK, e);
    CHECK(isfinite(r.f) && y[1] == 7.0);
    CHECK_NEAR(y[5], 4.0, 1e-6);
    /* NaN at the start: nothing to do, x unchanged */
    problem s = {0, 0, 1.0, 0, 1.0};
    double z[6] = {3, 0, 0, 0, 0, 0};
    CHECK_STATUS(cgp_lbfgs_minimize(6, z, quadratic, &s, &o, NULL, &r, &e), CGP_OK, e);
    CHECK(r.reason == CGP_LBFGS_NONFINITE && r.evals == 1 && z[0] == 3.0 && r.f == HUGE_VAL);
    /* a stop request on the 4th evaluation: exactly 4 evaluations, the best point so far kept */
    problem t = {0, 4, 0, 0, 1.0};
    double w[6] = {5, -3, 2, 8, -1, 0.5};
    CHECK_STATUS(cgp_lbfgs_minimize(6, w, quadratic, &t, &o, NULL, &r, &e), CGP_OK, e);
    CHECK(r.reason == CGP_LBFGS_STOPPED && t.evals == 4 && isfinite(r.f));
    /* the budget is a hard bound, for every budget */
    for (int budget = 1; budget <= 12; ++budget) {
        problem b = {0};
        double v[2] = {-1.2, 1.0};
        cgp_lbfgs_opts ob = opts(budget);
        CHECK_STATUS(cgp_lbfgs_minimize(2, v, rosenbrock, &b, &ob, NULL, &r, &e), CGP_OK, e);
        CHECK(b.evals <= budget && r.evals == b.evals);
        CHECK(r.f <= 24.2 + 1e-12); /* never worse than the start, f(-1.2, 1) = 24.2 */
    }
    /* bad arguments */
    double v[2] = {0, 0};
    cgp_lbfgs_opts ob = opts(0);
    CHECK_STATUS(cgp_lbfgs_minimize(2, v, rosenbrock, &p, &ob, NULL, &r, &e), CGP_ERR_INVALID_ARG, e);
    ob = opts(10);
    CHECK_STATUS(cgp_lbfgs_minimize(0, v, rosenbrock, &p, &ob, NULL, &r, &e), CGP_ERR_INVALID_ARG, e);
    CHECK_STATUS(cgp_lbfgs_minimize(2, NULL, rosenbrock, &p, &ob, NULL, &r, &e), CGP_ERR_INVALID_ARG, e);
    ob.ftol_rel = NAN;
    CHECK_STATUS(cgp_lbfgs_minimize(2, v, rosenbrock, &p, &ob, NULL, &r, &e), CGP_ERR_INVALID_ARG, e);
}

int main(void) {
    RUN(quadratic_minimum);
    RUN(rosenbrock_valley);
    RUN(bounds_hold_and_minimum_on_them);
    RUN(nonfinite_regions_stop_and_budget);
    return test_summary();
}
