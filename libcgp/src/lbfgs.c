/* A small bound-constrained L-BFGS (projected quasi-Newton): Nocedal's two-loop recursion (Nocedal & Wright,
 * Numerical Optimization, Alg. 7.4) restricted to the variables not held at a bound, a backtracking Armijo line
 * search along the projected path, and curvature-checked updates. Written for the GP hyper-parameter fit (a few
 * to a few dozen log-parameters in a box), where it replaces nlopt's LGPL luksan L-BFGS. Every loop is bounded
 * by opts.max_evals; NaN or Inf objective values are backed off from, non-finite gradient entries read as 0. */
#include "lbfgs.h"

#include <string.h>

#define LBFGS_ARMIJO 1e-4      /* sufficient decrease: f_new <= f + c1 g.(x_new - x) */
#define LBFGS_MAX_BACKTRACKS 40 /* step halvings per line search (2^-40 ~ 1e-12 of the first step) */
#define LBFGS_MAX_MEMORY 32

static double clampd(double v, const double *lo, const double *hi, size_t i) {
    if (lo && v < lo[i]) v = lo[i];
    if (hi && v > hi[i]) v = hi[i];
    return v;
}

static void sanitize_gradient(double *g, size_t n) {
    for (size_t i = 0; i < n; ++i)
        if (!isfinite(g[i])) g[i] = 0.0;
}

/* The next step's share of this one after a failed try: the minimiser of the quadratic through f (slope dec < 0
 * over the step) and f_t, kept in [0.1, 0.5] (halving when f_t is not finite). */
static double backtrack_factor(double f, double f_t, double dec) {
    if (!isfinite(f_t) || !(dec < 0)) return 0.5;
    double curv = f_t - f - dec; /* > 0: Armijo failed, so f_t > f + c1 dec > f + dec */
    double a = curv > 0 ? -dec / (2.0 * curv) : 0.5;
    return a < 0.1 ? 0.1 : (a > 0.5 ? 0.5 : a);
}

/* 1 when variable i is held at a bound by the gradient (moving against -g would leave the box). */
static int held(const cgp_lbfgs_opts *o, const double *x, const double *g, size_t i) {
    return (o->lower && x[i] <= o->lower[i] && g[i] > 0) || (o->upper && x[i] >= o->upper[i] && g[i] < 0);
}

/* The search direction d = -H g on the free variables (0 on held ones) from the k stored pairs, newest at
 * (head - 1) mod m. rho[j] = 1 / (y_j . s_j) > 0 by construction. alpha: m scratch values. */
static void two_loop(size_t n, const double *g, const cgp_lbfgs_opts *o, const double *x, const double *S,
                     const double *Y, const double *rho, double *alpha, int m, int k, int head, double *d) {
    for (size_t i = 0; i < n; ++i) d[i] = held(o, x, g, i) ? 0.0 : -g[i];
    for (int t = 0; t < k; ++t) {
        int j = (head - 1 - t + m) % m;
        const double *s = S + (size_t)j * n, *y = Y + (size_t)j * n;
        double a = 0;
        for (size_t i = 0; i < n; ++i) a += s[i] * d[i];
        a *= rho[j];
        alpha[j] = a;
        for (size_t i = 0; i < n; ++i) d[i] -= a * y[i];
    }
    if (k > 0) { /* H0 = (s.y / y.y) I of the newest pair */
        int j = (head - 1 + m) % m;
        const double *y = Y + (size_t)j * n;
        double yy = 0;
        for (size_t i = 0; i < n; ++i) yy += y[i] * y[i];
        double gamma = yy > 0 ? 1.0 / (rho[j] * yy) : 1.0;
        for (size_t i = 0; i < n; ++i) d[i] *= gamma;
    }
    for (int t = k - 1; t >= 0; --t) {
        int j = (head - 1 - t + m) % m;
        const double *s = S + (size_t)j * n, *y = Y + (size_t)j * n;
        double b = 0;
        for (size_t i = 0; i < n; ++i) b += y[i] * d[i];
        b *= rho[j];
        for (size_t i = 0; i < n; ++i) d[i] += (alpha[j] - b) * s[i];
    }
    for (size_t i = 0; i < n; ++i)
        if (held(o, x, g, i)) d[i] = 0.0;
}

static cgp_status check_opts(size_t n, const cgp_lbfgs_opts *o, cgp_error *err) {
    if (n == 0) return cgp_fail(err, CGP_ERR_INVALID_ARG, "lbfgs: n must be > 0");
    if (o->max_evals < 1) return cgp_fail(err, CGP_ERR_INVALID_ARG, "lbfgs: max_evals = %d must be >= 1", o->max_evals);
    if (!(o->ftol_rel >= 0) || !(o->xtol_rel >= 0))
        return cgp_fail(err, CGP_ERR_INVALID_ARG, "lbfgs: tolerances must be >= 0");
    if (o->lower && o->upper)
        for (size_t i = 0; i < n; ++i)
            if (!(o->lower[i] <= o->upper[i]))
                return cgp_fail(err, CGP_ERR_INVALID_ARG, "lbfgs: bound %zu: lower %g > upper %g", i, o->lower[i],
                                o->upper[i]);
    return CGP_OK;
}

cgp_status cgp_lbfgs_minimize(size_t n, double *x, cgp_lbfgs_fn fn, void *user, const cgp_lbfgs_opts *opts,
                              const cgp_allocator *alloc, cgp_lbfgs_result *result, cgp_error *err) {
    CGP_CHECK_NOT_NULL(err, x, "x");
    CGP_CHECK_NOT_NULL(err, fn, "fn");
    CGP_CHECK_NOT_NULL(err, opts, "opts");
    CGP_CHECK_NOT_NULL(err, result, "result");
    CGP_TRY(check_opts(n, opts, err));
    const cgp_lbfgs_opts *o = opts;
    const int m = o->memory <= 0 ? 10 : (o->memory > LBFGS_MAX_MEMORY ? LBFGS_MAX_MEMORY : o->memory);
    double *work = cgp_alloc_array(alloc, (size_t)(2 * m + 5) * n + 2 * (size_t)m, sizeof(double));
    if (!work) return cgp_fail(err, CGP_ERR_OUT_OF_MEMORY, "lbfgs: out of memory (n = %zu)", n);
    double *S = work, *Y = S + (size_t)m * n, *g = Y + (size_t)m * n, *d = g + n, *xn = d + n, *gn = xn + n;
    double *best = gn + n, *rho = best + n, *alpha = rho + m;
    int k = 0, head = 0, stop = 0;
    result->evals = 0;
    result->iterations = 0;
    result->f = HUGE_VAL;

    for (size_t i = 0; i < n; ++i) x[i] = clampd(x[i], o->lower, o->upper, i);
    double f = fn(x, g, user, &stop);
    result->evals = 1;
    if (!isfinite(f)) {
        result->reason = stop ? CGP_LBFGS_STOPPED : CGP_LBFGS_NONFINITE;
        goto done;
    }
    sanitize_gradient(g, n);
    result->f = f;
    memcpy(best, x, n * sizeof *x);
    result->reason = CGP_LBFGS_MAX_EVALS;
    while (!stop && result->evals < o->max_evals) {
        int any_free = 0;
        for (size_t i = 0; i < n; ++i) any_free |= !held(o, x, g, i) && g[i] != 0.0;
        if (!any_free) {
            result->reason = CGP_LBFGS_GRADIENT;
            break;
        }
        two_loop(n, g, o, x, S, Y, rho, alpha, m, k, head, d);
        double gd = 0, dmax = 0;
        for (size_t i = 0; i < n; ++i) gd += g[i] * d[i], dmax = fmax(dmax, fabs(d[i]));
        if (!(gd < 0)) { /* not a descent direction (a stale memory): restart from steepest descent */
            k = 0;
            two_loop(n, g, o, x, S, Y, rho, alpha, m, 0, head, d);
            gd = 0, dmax = 0;
            for (size_t i = 0; i < n; ++i) gd += g[i] * d[i], dmax = fmax(dmax, fabs(d[i]));
        }
        /* the first step (no curvature known yet) moves each variable by at most 1 (the log-parameters' unit) */
        double t = (k == 0 && dmax > 1.0) ? 1.0 / dmax : 1.0, fn_new = HUGE_VAL;
        int accepted = 0;
        for (int b = 0; b < LBFGS_MAX_BACKTRACKS && !stop && result->evals < o->max_evals; ++b) {
            double dec = 0;
            for (size_t i = 0; i < n; ++i) {
                xn[i] = clampd(x[i] + t * d[i], o->lower, o->upper, i);
                dec += g[i] * (xn[i] - x[i]);
            }
            fn_new = fn(xn, gn, user, &stop);
            ++result->evals;
            if (isfinite(fn_new) && fn_new <= f + LBFGS_ARMIJO * dec) {
                accepted = 1;
                break;
            }
            t *= backtrack_factor(f, fn_new, dec);
        }
        if (!accepted) {
            if (stop) break;
            if (result->evals >= o->max_evals) break;
            if (k > 0) { /* retry once from steepest descent before giving up */
                k = 0;
                continue;
            }
            result->reason = CGP_LBFGS_NO_DESCENT;
            break;
        }
        sanitize_gradient(gn, n);
        /* the correction pair, kept only with positive curvature (keeps H positive definite) */
        double *s = S + (size_t)head * n, *y = Y + (size_t)head * n, sy = 0, yy = 0;
        int small_x = 1;
        for (size_t i = 0; i < n; ++i) {
            s[i] = xn[i] - x[i];
            y[i] = gn[i] - g[i];
            sy += s[i] * y[i];
            yy += y[i] * y[i];
            if (fabs(s[i]) > o->xtol_rel * fabs(xn[i])) small_x = 0;
        }
        if (sy > 1e-12 * yy && sy > 0) {
            rho[head] = 1.0 / sy;
            head = (head + 1) % m;
            if (k < m) ++k;
        }
        const double f_old = f;
        f = fn_new;
        memcpy(x, xn, n * sizeof *x);
        memcpy(g, gn, n * sizeof *g);
        ++result->iterations;
        if (f < result->f) {
            result->f = f;
            memcpy(best, x, n * sizeof *x);
        }
        if (fabs(f_old - f) <= o->ftol_rel * fabs(f)) {
            result->reason = CGP_LBFGS_FTOL;
            break;
        }
        if (small_x) {
            result->reason = CGP_LBFGS_XTOL;
            break;
        }
    }
    if (stop) result->reason = CGP_LBFGS_STOPPED;
    if (isfinite(result->f)) memcpy(x, best, n * sizeof *x);
done:
    cgp_free(alloc, work);
    cgp_ok(err);
    return CGP_OK;
}
