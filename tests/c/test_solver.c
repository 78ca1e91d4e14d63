/* Tests of the constraint lists and the soft-constrained solver on a small random block-structured face. */
#include "cgp/cgp.h"
#include "test_macros.h"
#include "test_progress.h"

#include <stdlib.h>

#define D 27
#define R 6
#define MPR 4
#define M (R * MPR)

static const int region_sizes[R] = {5, 4, 5, 5, 4, 4};

typedef struct face {
    double offset[3 * M];
    double J[3 * M * D];
    int label[D], fregion[D], mregion[M];
    double U[D], x[D], V;
} face;

static void make_face(face *f, unsigned long long seed) {
    unsigned long long st = seed;
    int j = 0;
    for (int r = 0; r < R; ++r)
        for (int k = 0; k < region_sizes[r]; ++k, ++j) {
            f->fregion[j] = r;
            f->label[j] = (j % 3 == 0) ? CGP_LABEL_SPEECH : CGP_LABEL_EXPRESSION;
        }
    memset(f->J, 0, sizeof f->J);
    for (int m = 0; m < M; ++m) {
        f->mregion[m] = m / MPR;
        for (int c = 0; c < 3; ++c) {
            f->offset[3 * m + c] = 20.0 * test_normal(&st);
            for (int q = 0; q < D; ++q)
                if (f->fregion[q] == f->mregion[m]) f->J[(3 * m + c) * D + q] = 2.0 * test_normal(&st);
        }
    }
    for (int q = 0; q < D; ++q) {
        f->x[q] = test_normal(&st);
        f->U[q] = f->x[q] + 0.5 * test_normal(&st);
    }
    f->V = 0.3;
}

static cgp_solver *make_solver(const face *f, cgp_solver_method method, int rounds, int closed_form) {
    cgp_solver_opts o;
    o = cgp_solver_opts_default();
    o.method = method;
    if (rounds > 0) o.max_rounds = rounds;
    o.closed_form_linear = closed_form;
    cgp_solver *s = NULL;
    cgp_error e;
    if (cgp_solver_create(D, M, f->offset, f->J, f->label, f->fregion, f->mregion, R, &o, &s, &e) != CGP_OK) {
        fprintf(stderr, "solver_create: %s\n", e.msg);
        return NULL;
    }
    return s;
}

/* Plain full decode of marker m (all columns, as a reference). */
static void decode(const face *f, const double *y, int m, double p[3]) {
    for (int c = 0; c < 3; ++c) {
        double acc = f->offset[3 * m + c];
        for (int q = 0; q < D; ++q) acc += f->J[(3 * m + c) * D + q] * y[q];
        p[c] = acc;
    }
}
static double dist3(const double *a, const double *b) {
    return sqrt((a[0] - b[0]) * (a[0] - b[0]) + (a[1] - b[1]) * (a[1] - b[1]) + (a[2] - b[2]) * (a[2] - b[2]));
}

TEST(no_constraints_gives_gp_mean_exactly) {
    face f;
    make_face(&f, 1);
    for (int meth = 0; meth < 3; ++meth) {
        cgp_solver *s = make_solver(&f, (cgp_solver_method)meth, 0, 1);
        cgp_constraints *c = NULL;
        cgp_error e;
        CHECK_STATUS(cgp_constraints_create(NULL, &c, &e), CGP_OK, e);
        double y[D];
        cgp_solve_report rep;
        CHECK_STATUS(cgp_solver_solve(s, c, -1, f.U, f.V, f.x, y, &rep, &e), CGP_OK, e);
        CHECK(memcmp(y, f.U, sizeof y) == 0);
        CHECK(rep.method == CGP_SOLVER_NONE && rep.all_met == 1 && rep.blend == 1.0);
        cgp_constraints_destroy(c);
        cgp_solver_destroy(s);
    }
}

TEST(keep_speech_and_regions_fix_exactly) {
    face f;
    make_face(&f, 2);
    cgp_solver *s = make_solver(&f, CGP_SOLVER_LM, 0, 1);
    cgp_constraints *c = NULL;
    cgp_error e;
    cgp_constraints_create(NULL, &c, &e);
    CHECK_STATUS(cgp_constraints_add_keep_speech(c, NULL, &e), CGP_OK, e);
    double y[D];
    cgp_solve_report rep;
    CHECK_STATUS(cgp_solver_solve(s, c, -1, f.U, f.V, f.x, y, &rep, &e), CGP_OK, e);
    for (int q = 0; q < D; ++q) {
        if (f.label[q] == CGP_LABEL_SPEECH) CHECK(y[q] == f.x[q]);
        else CHECK(y[q] == f.U[q]);
    }
    CHECK(rep.exact[0] == 1 && rep.met[0] == 1 && rep.n_fixed == 9);
    cgp_constraints_destroy(c);

    /* Regions: only regions 1 and 4 may change, with a position constraint on a marker of region 4 */
    cgp_constraints_create(NULL, &c, &e);
    int allowed[R] = {0, 1, 0, 0, 1, 0};
    CHECK_STATUS(cgp_constraints_add_regions(c, allowed, R, NULL, &e), CGP_OK, e);
    double p0[3];
    decode(&f, f.U, 4 * MPR + 1, p0);
    double t[3] = {p0[0] + 1.0, p0[1] - 0.5, p0[2] + 0.25};
    CHECK_STATUS(cgp_constraints_add_marker_position(c, 4 * MPR + 1, t, NULL, &e), CGP_OK, e);
    CHECK_STATUS(cgp_solver_solve(s, c, -1, f.U, f.V, f.x, y, &rep, &e), CGP_OK, e);
    for (int m = 0; m < M; ++m) {
        double py[3], px[3];
        decode(&f, y, m, py);
        decode(&f, f.x, m, px);
        if (!allowed[f.mregion[m]]) CHECK(memcmp(py, px, sizeof py) == 0);
    }
    double py[3];
    decode(&f, y, 4 * MPR + 1, py);
    CHECK(dist3(py, t) <= 0.01);
    CHECK(rep.met[1] && rep.exact[0] && rep.all_met);
    cgp_constraints_destroy(c);
    cgp_solver_destroy(s);
}

/* Each marker constraint alone is met, by every method. */
TEST(keep_offset_holds_features_at_x_plus_offset) {
    face f;
    make_face(&f, 12);
    cgp_solver *s = make_solver(&f, CGP_SOLVER_LM, 0, 1);
    cgp_constraints *c = NULL;
    cgp_error e;
    cgp_constraints_create(NULL, &c, &e);
    double off[D];
    for (int q = 0; q < D; ++q) off[q] = 0.25 * (q + 1);
    CHECK_STATUS(cgp_constraints_add_keep_offset(c, CGP_CONSTRAINT_KEEP_EXPRESSION, off, D, NULL, &e), CGP_OK, e);
    double y[D];
    cgp_solve_report rep;
    CHECK_STATUS(cgp_solver_solve(s, c, -1, f.U, f.V, f.x, y, &rep, &e), CGP_OK, e);
    for (int q = 0; q < D; ++q) {
        if (f.label[q] == CGP_LABEL_EXPRESSION) CHECK(y[q] == f.x[q] + off[q]);
        else CHECK(y[q] == f.U[q]);
    }
    CHECK(rep.exact[0] == 1 && rep.met[0] == 1);
    cgp_constraints_destroy(c);
    /* bad input: kind, NULL, NaN, empty; a length other than the solver's d is refused at solve time */
    cgp_constraints_create(NULL, &c, &e);
    CHECK_STATUS(cgp_constraints_add_keep_offset(c, CGP_CONSTRAINT_REGIONS, off, D, NULL, &e), CGP_ERR_INVALID_ARG, e);
    CHECK_STATUS(cgp_constraints_add_keep_offset(c, CGP_CONSTRAINT_KEEP_SPEECH, NULL, D, NULL, &e),
                 CGP_ERR_INVALID_ARG, e);
    CHECK_STATUS(cgp_constraints_add_keep_offset(c, CGP_CONSTRAINT_KEEP_SPEECH, off, 0, NULL, &e),
                 CGP_ERR_INVALID_ARG, e);
    off[4] = NAN;
    CHECK_STATUS(cgp_constraints_add_keep_offset(c, CGP_CONSTRAINT_KEEP_SPEECH, off, D, NULL, &e),
                 CGP_ERR_NONFINITE, e);
    off[4] = 0;
    CHECK(cgp_constraints_count(c) == 0);
    CHECK_STATUS(cgp_constraints_add_keep_offset(c, CGP_CONSTRAINT_KEEP_SPEECH, off, D - 1, NULL, &e), CGP_OK, e);
    for (int q = 0; q < D; ++q) y[q] = -7.0;
    CHECK_STATUS(cgp_solver_solve(s, c, -1, f.U, f.V, f.x, y, NULL, &e), CGP_ERR_INVALID_ARG, e);
    CHECK(strstr(e.msg, "offset") != NULL && y[0] == -7.0);
    cgp_constraints_destroy(c);
    cgp_solver_destroy(s);
}

TEST(marker_constraints_met_by_each_method) {
    face f;
    make_face(&f, 3);
    for (int meth = 0; meth < 3; ++meth) {
        cgp_solver *s = make_solver(&f, (cgp_solver_method)meth, 0, 1);
        cgp_error e;
        double y[D];
        cgp_solve_report rep;
        /* distance, absolute */
        cgp_constraints *c = NULL;
        cgp_constraints_create(NULL, &c, &e);
        int a = 4 * MPR, b = 4 * MPR + 2;
        double pa[3], pb[3];
        decode(&f, f.U, a, pa);
        decode(&f, f.U, b, pb);
        double target = dist3(pa, pb) * 1.2 + 1.0;
        CHECK_STATUS(cgp_constraints_add_marker_distance(c, (size_t)a, (size_t)b, target, CGP_DISTANCE_ABSOLUTE, NULL, &e),
                     CGP_OK, e);
        CHECK_STATUS(cgp_solver_solve(s, c, -1, f.U, f.V, f.x, y, &rep, &e), CGP_OK, e);
        decode(&f, y, a, pa);
        decode(&f, y, b, pb);
        CHECK(fabs(dist3(pa, pb) - target) <= fmax(0.01, 1e-4 * target));
        CHECK(rep.all_met && rep.met[0]);
        CHECK_NEAR(rep.residual[0], fabs(dist3(pa, pb) - target), 1e-9);
        cgp_constraints_destroy(c);
        /* distance relative to the input frame, across two regions */
        cgp_constraints_create(NULL, &c, &e);
        a = 0;
        b = 2 * MPR + 3;
        double xa[3], xb[3];
        decode(&f, f.x, a, xa);
        decode(&f, f.x, b, xb);
        CHECK_STATUS(cgp_constraints_add_marker_distance(c, (size_t)a, (size_t)b, 0.9, CGP_DISTANCE_RELATIVE, NULL, &e),
                     CGP_OK, e);
        CHECK_STATUS(cgp_solver_solve(s, c, -1, f.U, f.V, f.x, y, &rep, &e), CGP_OK, e);
        decode(&f, y, a, pa);
        decode(&f, y, b, pb);
        double tr = 0.9 * dist3(xa, xb);
        CHECK(fabs(dist3(pa, pb) - tr) <= fmax(0.01, 1e-4 * tr));
        cgp_constraints_destroy(c);
        /* position */
        cgp_constraints_create(NULL, &c, &e);
        decode(&f, f.U, 5, pa);
        double t[3] = {pa[0] + 2, pa[1] - 1, pa[2] + 3};
        CHECK_STATUS(cgp_constraints_add_marker_position(c, 5, t, NULL, &e), CGP_OK, e);
        CHECK_STATUS(cgp_solver_solve(s, c, -1, f.U, f.V, f.x, y, &rep, &e), CGP_OK, e);
        decode(&f, y, 5, pa);
        CHECK(dist3(pa, t) <= 0.01);
        CHECK(rep.met[0]);
        if (meth != CGP_SOLVER_HARD) CHECK(rep.method == CGP_SOLVER_CLOSED_FORM);
        cgp_constraints_destroy(c);
        cgp_solver_destroy(s);
    }
}

/* The penalty normaliser of cgp.h, g^2 = |dC/dy|^2 at y = U: a distance's by central differences, a position's
 * as the mean squared row norm of its decode Jacobian. */
static double distance_grad_sq(const face *f, int a, int b) {
    double acc = 0, h = 1e-6;
    for (int q = 0; q < D; ++q) {
        double yp[D], ym[D], pa[3], pb[3];
        memcpy(yp, f->U, sizeof yp);
        memcpy(ym, f->U, sizeof ym);
        yp[q] += h;
        ym[q] -= h;
        decode(f, yp, a, pa);
        decode(f, yp, b, pb);
        double dp = dist3(pa, pb);
        decode(f, ym, a, pa);
        decode(f, ym, b, pb);
        double g = (dp - dist3(pa, pb)) / (2 * h);
        acc += g * g;
    }
    return acc;
}
static double position_grad_sq(const face *f, int m) {
    double acc = 0;
    for (int c = 0; c < 3; ++c)
        for (int q = 0; q < D; ++q) acc += f->J[(3 * m + c) * D + q] * f->J[(3 * m + c) * D + q];
    return acc / 3;
}

/* The objective's gradient against central finite differences. */
TEST(objective_gradient_matches_finite_differences) {
    face f;
    make_face(&f, 4);
    cgp_solver *s = make_solver(&f, CGP_SOLVER_LM, 0, 1);
    cgp_constraints *c = NULL;
    cgp_error e;
    cgp_constraints_create(NULL, &c, &e);
    double t[3] = {1, 2, 3};
    cgp_constraints_add_marker_distance(c, 1, 9, 7.0, CGP_DISTANCE_ABSOLUTE, NULL, &e);
    cgp_constraints_add_marker_position(c, 13, t, NULL, &e);
    cgp_constraints_add_keep_speech(c, NULL, &e);
    cgp_constraints_add_marker_distance(c, 17, 18, 1.1, CGP_DISTANCE_RELATIVE, NULL, &e);
    double wts[4] = {3.0, 0.7, 11.0, 2.0};
    double y[D], g[D], val;
    unsigned long long st = 99;
    for (int q = 0; q < D; ++q) y[q] = f.U[q] + 0.3 * test_normal(&st);
    CHECK_STATUS(cgp_solver_objective(s, c, -1, f.U, f.V, f.x, wts, y, &val, g, &e), CGP_OK, e);
    double maxrel = 0;
    for (int q = 0; q < D; ++q) {
        double yp[D], ym[D], vp, vm, h = 1e-6;
        memcpy(yp, y, sizeof y);
        memcpy(ym, y, sizeof y);
        yp[q] += h;
        ym[q] -= h;
        cgp_solver_objective(s, c, -1, f.U, f.V, f.x, wts, yp, &vp, NULL, &e);
        cgp_solver_objective(s, c, -1, f.U, f.V, f.x, wts, ym, &vm, NULL, &e);
        double fd = (vp - vm) / (2 * h);
        maxrel = fmax(maxrel, fabs(fd - g[q]) / fmax(1.0, fabs(g[q])));
    }
    CHECK(maxrel < 1e-6);
    /* the value against a direct formula */
    double ref = 0.5 * D * log(f.V);
    for (int q = 0; q < D; ++q) ref += (y[q] - f.U[q]) * (y[q] - f.U[q]) / (2 * f.V);
    double pa[3], pb[3];
    decode(&f, y, 1, pa);
    decode(&f, y, 9, pb);
    /* each Eq. 7 weight reads relative to the prior: coefficient w / (V g^2) */
    ref += wts[0] / (f.V * distance_grad_sq(&f, 1, 9)) * (dist3(pa, pb) - 7.0) * (dist3(pa, pb) - 7.0);
    decode(&f, y, 13, pa);
    ref += wts[1] / (f.V * position_grad_sq(&f, 13)) * (dist3(pa, t) * dist3(pa, t));
    for (int q = 0; q < D; ++q)
        if (f.label[q] == CGP_LABEL_SPEECH) ref += wts[2] / f.V * (y[q] - f.x[q]) * (y[q] - f.x[q]);
    double xa[3], xb[3];
    decode(&f, f.x, 17, xa);
    decode(&f, f.x, 18, xb);
    decode(&f, y, 17, pa);
    decode(&f, y, 18, pb);
    double tr = 1.1 * dist3(xa, xb);
    ref += wts[3] / (f.V * distance_grad_sq(&f, 17, 18)) * (dist3(pa, pb) - tr) * (dist3(pa, pb) - tr);
    CHECK(fabs(val - ref) <= 1e-7 * fabs(ref)); /* the normalisers' differences: ~1e-9 relative */
    cgp_constraints_destroy(c);
    cgp_solver_destroy(s);
}

/* LM and SLSQP reach the same optimum; at it the gradient (final weights) vanishes. */
TEST(lm_and_slsqp_agree) {
    face f;
    make_face(&f, 5);
    for (int rounds = 1; rounds <= 8; rounds += 7) {
        cgp_solver *lm = make_solver(&f, CGP_SOLVER_LM, rounds, 1);
        cgp_solver *sq = make_solver(&f, CGP_SOLVER_SLSQP, rounds, 1);
        cgp_constraints *c = NULL;
        cgp_error e;
        cgp_constraints_create(NULL, &c, &e);
        double pa[3];
        decode(&f, f.U, 13, pa);
        double t[3] = {pa[0] + 1, pa[1], pa[2] - 1};
        cgp_constraints_add_marker_distance(c, 1, 9, 9.0, CGP_DISTANCE_ABSOLUTE, NULL, &e);
        cgp_constraints_add_marker_position(c, 13, t, NULL, &e);
        cgp_constraints_add_marker_distance(c, 17, 18, 1.2, CGP_DISTANCE_RELATIVE, NULL, &e);
        double y1[D], y2[D];
        cgp_solve_report r1, r2;
        CHECK_STATUS(cgp_solver_solve(lm, c, -1, f.U, f.V, f.x, y1, &r1, &e), CGP_OK, e);
        CHECK_STATUS(cgp_solver_solve(sq, c, -1, f.U, f.V, f.x, y2, &r2, &e), CGP_OK, e);
        CHECK(r1.method == CGP_SOLVER_LM && r2.method == CGP_SOLVER_SLSQP);
        double md = 0;
        for (int q = 0; q < D; ++q) md = fmax(md, fabs(y1[q] - y2[q]));
        CHECK(md < 1e-6);
        if (!(md < 1e-6)) fprintf(stderr, "rounds %d: max |y_lm - y_slsqp| = %g\n", rounds, md);
        double val, g[D];
        cgp_solver_objective(lm, c, -1, f.U, f.V, f.x, r1.weight, y1, &val, g, &e);
        double gmax = 0, wmax = 0;
        for (int q = 0; q < D; ++q) gmax = fmax(gmax, fabs(g[q]));
        for (int i = 0; i < 3; ++i) wmax = fmax(wmax, r1.weight[i]);
        CHECK(gmax < 1e-8 * fmax(1.0, wmax));
        if (rounds > 1) CHECK(r1.all_met && r2.all_met);
        cgp_constraints_destroy(c);
        cgp_solver_destroy(lm);
        cgp_solver_destroy(sq);
    }
}

TEST(conflicting_soft_constraints_compromise_by_weight) {
    face f;
    make_face(&f, 6);
    cgp_solver *s = make_solver(&f, CGP_SOLVER_LM, 0, 1);
    cgp_constraints *c = NULL;
    cgp_error e;
    cgp_constraints_create(NULL, &c, &e);
    double p[3];
    decode(&f, f.U, 6, p);
    double A[3] = {p[0] + 5, p[1], p[2]}, B[3] = {p[0] - 5, p[1] + 2, p[2]};
    cgp_constraint_params pa, pb;
    pa = cgp_constraint_params_default();
    pb = cgp_constraint_params_default();
    pa.weight = 1.0;
    pb.weight = 3.0;
    CHECK_STATUS(cgp_constraints_add_marker_position(c, 6, A, &pa, &e), CGP_OK, e);
    CHECK_STATUS(cgp_constraints_add_marker_position(c, 6, B, &pb, &e), CGP_OK, e);
    double y[D];
    cgp_solve_report rep;
    CHECK_STATUS(cgp_solver_solve(s, c, -1, f.U, f.V, f.x, y, &rep, &e), CGP_OK, e);
    decode(&f, y, 6, p);
    /* weighted mean of the targets, (1 A + 3 B) / 4 */
    for (int k = 0; k < 3; ++k) CHECK(fabs(p[k] - (A[k] + 3 * B[k]) / 4) < 1e-3);
    CHECK_NEAR(dist3(p, A) / dist3(p, B), 3.0, 1e-3);
    CHECK(!rep.met[0] && !rep.met[1] && !rep.all_met);
    CHECK_NEAR(rep.weight[1] / rep.weight[0], 3.0, 1e-12);
    CHECK_NEAR(rep.residual[0], dist3(p, A), 1e-9);
    cgp_constraints_destroy(c);
    cgp_solver_destroy(s);
}

TEST(timeline_blends_the_edit) {
    face f;
    make_face(&f, 7);
    cgp_solver *s = make_solver(&f, CGP_SOLVER_LM, 0, 1);
    cgp_constraints *c = NULL;
    cgp_error e;
    cgp_constraints_create(NULL, &c, &e);
    CHECK_STATUS(cgp_constraints_add_timeline(c, 5, 15, 3, &e), CGP_OK, e);
    double yfull[D], y[D];
    cgp_solve_report rep;
    /* the unblended edit (no constraints besides the timeline: y* = U) */
    for (int64_t fr = 0; fr < 20; ++fr) {
        CHECK_STATUS(cgp_solver_solve(s, c, fr, f.U, f.V, f.x, y, &rep, &e), CGP_OK, e);
        double sref = 0;
        if (fr >= 5 && fr < 15) {
            double t = fmin(1.0, fmin((double)(fr - 5 + 1) / 4.0, (double)(15 - fr) / 4.0));
            sref = t * t * (3 - 2 * t);
        }
        CHECK_NEAR(rep.blend, sref, 1e-15);
        for (int q = 0; q < D; ++q) CHECK_NEAR(y[q], f.x[q] + sref * (f.U[q] - f.x[q]), 1e-14);
        if (fr < 5 || fr >= 15) CHECK(memcmp(y, f.x, sizeof y) == 0);
    }
    (void)yfull;
    cgp_constraints_destroy(c);
    cgp_solver_destroy(s);
}

TEST(sequence_is_thread_invariant_and_matches_single_frames) {
    face f;
    make_face(&f, 8);
    enum { F = 40 };
    double *U = malloc(sizeof(double) * F * D), *X = malloc(sizeof(double) * F * D), V[F];
    double *Y1 = malloc(sizeof(double) * F * D), *Y2 = malloc(sizeof(double) * F * D);
    unsigned long long st = 5;
    for (int fr = 0; fr < F; ++fr) {
        for (int q = 0; q < D; ++q) {
            X[fr * D + q] = f.x[q] + 0.1 * test_normal(&st);
            U[fr * D + q] = X[fr * D + q] + 0.3 * test_normal(&st);
        }
        V[fr] = 0.2 + 0.1 * test_uniform(&st);
    }
    for (int meth = 0; meth < 2; ++meth) {
        cgp_solver *s = make_solver(&f, (cgp_solver_method)meth, 0, 1);
        cgp_constraints *c = NULL;
        cgp_error e;
        cgp_constraints_create(NULL, &c, &e);
        cgp_constraint_params p;
        p = cgp_constraint_params_default();
        p.frame_begin = 10;
        p.frame_end = 30;
        cgp_constraints_add_marker_distance(c, 16, 18, 6.0, CGP_DISTANCE_ABSOLUTE, &p, &e);
        cgp_constraints_add_keep_speech(c, NULL, &e);
        double traj[5 * 3];
        for (int k = 0; k < 15; ++k) traj[k] = 10.0 * test_normal(&st);
        cgp_constraints_add_marker_trajectory(c, 2, 20, 5, traj, NULL, &e);
        cgp_constraints_add_timeline(c, 5, 35, 4, &e);
        cgp_solve_report *reps = malloc(sizeof(cgp_solve_report) * F);
        CHECK_STATUS(cgp_solver_solve_sequence(s, c, F, U, V, X, Y1, reps, 1, &e), CGP_OK, e);
        CHECK_STATUS(cgp_solver_solve_sequence(s, c, F, U, V, X, Y2, NULL, 2, &e), CGP_OK, e);
        CHECK(memcmp(Y1, Y2, sizeof(double) * F * D) == 0);
        /* a NaN in U or X named by frame and feature as well as flat index (attack pass 9) */
        const double u0 = U[7 * D + 3];
        U[7 * D + 3] = NAN;
        CHECK_STATUS(cgp_solver_solve_sequence(s, c, F, U, V, X, Y2, NULL, 1, &e), CGP_ERR_NONFINITE, e);
        CHECK(strstr(e.msg, "(frame 7, feature 3)") != NULL);
        U[7 * D + 3] = u0;
        const double x0 = X[(F - 1) * D + D - 1];
        X[(F - 1) * D + D - 1] = INFINITY;
        CHECK_STATUS(cgp_solver_solve_sequence(s, c, F, U, V, X, Y2, NULL, 1, &e), CGP_ERR_NONFINITE, e);
        CHECK(strstr(e.msg, "is Inf (frame") != NULL && strstr(e.msg, ", feature") != NULL);
        X[(F - 1) * D + D - 1] = x0;
        cgp_solver_scratch *sc = NULL;
        CHECK_STATUS(cgp_solver_scratch_create(s, &sc, &e), CGP_OK, e);
        for (int fr = 0; fr < F; fr += 7) {
            double y[D], y2[D];
            cgp_solve_report rep, rep2;
            cgp_solver_solve(s, c, fr, U + fr * D, V[fr], X + fr * D, y, &rep, &e);
            CHECK(memcmp(y, Y1 + fr * D, sizeof y) == 0);
            CHECK(rep.active[0] == reps[fr].active[0] && rep.iterations == reps[fr].iterations);
            CHECK_STATUS(cgp_solver_solve_with(s, sc, c, fr, U + fr * D, V[fr], X + fr * D, y2, &rep2, &e), CGP_OK, e);
            CHECK(memcmp(y, y2, sizeof y) == 0 && rep2.iterations == rep.iterations);
        }
        cgp_solver *other = make_solver(&f, CGP_SOLVER_LM, 0, 1);
        double yy[D];
        CHECK_STATUS(cgp_solver_solve_with(other, sc, c, 3, U, V[0], X, yy, NULL, &e), CGP_ERR_INVALID_ARG, e);
        cgp_solver_destroy(other);
        cgp_solver_scratch_destroy(sc);
        CHECK(reps[22].active[2] == 1 && reps[19].active[2] == 0 && reps[22].met[2] == 1);
        double p2[3];
        decode(&f, Y1 + 22 * D, 2, p2);
        CHECK(dist3(p2, traj + 6) <= 0.01);
        free(reps);
        cgp_constraints_destroy(c);
        cgp_solver_destroy(s);
    }
    free(U); free(X); free(Y1); free(Y2);
}

/* solve_sequence's progress: blocks of 256 frames, rising fractions ending at 1, the same bits with and without
 * a callback for any thread count, and a cancel at the first call leaves Y_out untouched. */
TEST(sequence_progress_and_cancel) {
    face f;
    make_face(&f, 8);
    enum { F = 600 };
    double *U = malloc(sizeof(double) * F * D), *X = malloc(sizeof(double) * F * D), *V = malloc(sizeof(double) * F);
    double *Y1 = malloc(sizeof(double) * F * D), *Y2 = malloc(sizeof(double) * F * D);
    unsigned long long st = 9;
    for (int fr = 0; fr < F; ++fr) {
        for (int q = 0; q < D; ++q) {
            X[fr * D + q] = f.x[q] + 0.1 * test_normal(&st);
            U[fr * D + q] = X[fr * D + q] + 0.3 * test_normal(&st);
        }
        V[fr] = 0.2 + 0.1 * test_uniform(&st);
    }
    cgp_solver *s = make_solver(&f, CGP_SOLVER_LM, 0, 1);
    cgp_constraints *c = NULL;
    cgp_error e;
    cgp_constraints_create(NULL, &c, &e);
    cgp_constraint_params p = cgp_constraint_params_default();
    p.frame_begin = 250; /* across the first block boundary */
    p.frame_end = 300;
    cgp_constraints_add_marker_distance(c, 16, 18, 6.0, CGP_DISTANCE_ABSOLUTE, &p, &e);
    cgp_constraints_add_keep_speech(c, NULL, &e);
    cgp_solve_report *r1 = malloc(sizeof *r1 * F), *r2 = malloc(sizeof *r2 * F);
    CHECK_STATUS(cgp_solver_solve_sequence(s, c, F, U, V, X, Y1, r1, 2, &e), CGP_OK, e);
    for (int threads = 1; threads <= 2; ++threads) {
        progress_log log = progress_log_make(-1);
        CHECK_STATUS(cgp_solver_set_progress(s, progress_log_call, &log, &e), CGP_OK, e);
        CHECK_STATUS(cgp_solver_solve_sequence(s, c, F, U, V, X, Y2, r2, threads, &e), CGP_OK, e);
        CHECK(memcmp(Y1, Y2, sizeof(double) * F * D) == 0);
        CHECK(log.calls == 3 && log.increasing && log.last == 1.0);
        int same = 1;
        for (int fr = 0; fr < F; ++fr) same &= r1[fr].iterations == r2[fr].iterations && r1[fr].objective == r2[fr].objective;
        CHECK(same);
    }
    progress_log stop = progress_log_make(1);
    CHECK_STATUS(cgp_solver_set_progress(s, progress_log_call, &stop, &e), CGP_OK, e);
    for (int q = 0; q < F * D; ++q) Y2[q] = -7.0;
    CHECK_STATUS(cgp_solver_solve_sequence(s, c, F, U, V, X, Y2, NULL, 2, &e), CGP_ERR_CANCELLED, e);
    CHECK(stop.calls == 1 && strstr(e.msg, "256 of 600") != NULL);
    int untouched = 1;
    for (int q = 0; q < F * D; ++q) untouched &= Y2[q] == -7.0;
    CHECK(untouched);
    CHECK_STATUS(cgp_solver_set_progress(s, NULL, NULL, &e), CGP_OK, e);
    CHECK_STATUS(cgp_solver_solve_sequence(s, c, F, U, V, X, Y2, NULL, 1, &e), CGP_OK, e);
    CHECK(memcmp(Y1, Y2, sizeof(double) * F * D) == 0);
    CHECK_STATUS(cgp_solver_set_progress(NULL, NULL, NULL, &e), CGP_ERR_INVALID_ARG, e);
    cgp_constraints_destroy(c);
    cgp_solver_destroy(s);
    free(U); free(X); free(V); free(Y1); free(Y2); free(r1); free(r2);
}

TEST(eq7_weight_edges) {
    cgp_error e;
    double w;
    CHECK_STATUS(cgp_solver_eq7_weight(50, 0.0, 1e6, &w, &e), CGP_OK, e);
    CHECK(w == 50.0);
    cgp_solver_eq7_weight(50, 0.5, 1e6, &w, &e);
    CHECK_NEAR(w, 100.0, 1e-12);
    cgp_solver_eq7_weight(50, 1.0 - 1e-12, 1e6, &w, &e); /* -> 1: capped, finite */
    CHECK_NEAR(w, 50.0 * 1e6, 1e-9);
    cgp_solver_eq7_weight(50, 1.0, 1e6, &w, &e);
    CHECK_NEAR(w, 50.0 * 1e6, 1e-9);
    cgp_solver_eq7_weight(50, 7.0, 1e6, &w, &e); /* beyond 1: the literal formula is negative */
    CHECK(w > 0);
    CHECK_NEAR(w, 50.0 * 1e6, 1e-9);
    cgp_solver_eq7_weight(50, INFINITY, 1e6, &w, &e);
    CHECK_NEAR(w, 50.0 * 1e6, 1e-9);
    CHECK_STATUS(cgp_solver_eq7_weight(50, NAN, 1e6, &w, &e), CGP_ERR_NONFINITE, e);
    CHECK_STATUS(cgp_solver_eq7_weight(50, -1, 1e6, &w, &e), CGP_ERR_INVALID_ARG, e);
    CHECK_STATUS(cgp_solver_eq7_weight(0, 0.1, 1e6, &w, &e), CGP_ERR_INVALID_ARG, e);
    CHECK_STATUS(cgp_solver_eq7_weight(50, 0.1, 0.5, &w, &e), CGP_ERR_INVALID_ARG, e);
}

TEST(bad_input) {
    face f;
    make_face(&f, 9);
    cgp_error e;
    cgp_solver *s = NULL;
    cgp_solver_opts o;
    memset(&o, 0, sizeof o);
    CHECK_STATUS(cgp_solver_create(D, M, f.offset, f.J, f.label, f.fregion, f.mregion, R, &o, &s, &e),
                 CGP_ERR_UNINITIALIZED_OPTS, e);
    int badlab[D];
    memcpy(badlab, f.label, sizeof badlab);
    badlab[3] = 7;
    CHECK_STATUS(cgp_solver_create(D, M, f.offset, f.J, badlab, f.fregion, f.mregion, R, NULL, &s, &e),
                 CGP_ERR_INVALID_ARG, e);
    double Jn[3 * M * D];
    memcpy(Jn, f.J, sizeof Jn);
    Jn[5] = NAN;
    CHECK_STATUS(cgp_solver_create(D, M, f.offset, Jn, f.label, f.fregion, f.mregion, R, NULL, &s, &e),
                 CGP_ERR_NONFINITE, e);
    CHECK_STATUS(cgp_solver_create(D, M, NULL, f.J, f.label, f.fregion, f.mregion, R, NULL, &s, &e),
                 CGP_ERR_INVALID_ARG, e);
    CHECK(s == NULL);
    s = make_solver(&f, CGP_SOLVER_LM, 0, 1);
    cgp_constraints *c = NULL;
    cgp_constraints_create(NULL, &c, &e);
    cgp_constraint_params p;
    p = cgp_constraint_params_default();
    p.weight = -1;
    CHECK_STATUS(cgp_constraints_add_keep_speech(c, &p, &e), CGP_ERR_INVALID_ARG, e);
    CHECK(strstr(e.msg, "weight") != NULL);
    p.weight = NAN;
    CHECK_STATUS(cgp_constraints_add_keep_speech(c, &p, &e), CGP_ERR_NONFINITE, e);
    p = cgp_constraint_params_default();
    p.frame_begin = 5;
    p.frame_end = 5;
    CHECK_STATUS(cgp_constraints_add_keep_speech(c, &p, &e), CGP_ERR_INVALID_ARG, e);
    p.guard = 0;
    CHECK_STATUS(cgp_constraints_add_keep_speech(c, &p, &e), CGP_ERR_UNINITIALIZED_OPTS, e);
    double tn[3] = {1, NAN, 2};
    CHECK_STATUS(cgp_constraints_add_marker_position(c, 0, tn, NULL, &e), CGP_ERR_NONFINITE, e);
    CHECK_STATUS(cgp_constraints_add_marker_distance(c, 3, 3, 1.0, CGP_DISTANCE_ABSOLUTE, NULL, &e), CGP_ERR_INVALID_ARG, e);
    CHECK_STATUS(cgp_constraints_add_marker_distance(c, 3, 4, -1.0, CGP_DISTANCE_ABSOLUTE, NULL, &e), CGP_ERR_INVALID_ARG, e);
    CHECK_STATUS(cgp_constraints_add_timeline(c, 10, 5, 0, &e), CGP_ERR_INVALID_ARG, e);
    CHECK_STATUS(cgp_constraints_add_timeline(c, 0, 5, -1, &e), CGP_ERR_INVALID_ARG, e);
    CHECK(cgp_constraints_count(c) == 0);
    /* unknown marker: checked against the solver */
    double t[3] = {0, 0, 0};
    CHECK_STATUS(cgp_constraints_add_marker_position(c, M + 3, t, NULL, &e), CGP_OK, e);
    double y[D], y0[D];
    for (int q = 0; q < D; ++q) y[q] = y0[q] = -7.0;
    CHECK_STATUS(cgp_solver_solve(s, c, -1, f.U, f.V, f.x, y, NULL, &e), CGP_ERR_INVALID_ARG, e);
    CHECK(strstr(e.msg, "marker") != NULL);
    CHECK(memcmp(y, y0, sizeof y) == 0);
    cgp_constraints_destroy(c);
    cgp_constraints_create(NULL, &c, &e);
    int mask[R - 1] = {1, 1, 1, 1, 1};
    cgp_constraints_add_regions(c, mask, R - 1, NULL, &e);
    CHECK_STATUS(cgp_solver_solve(s, c, -1, f.U, f.V, f.x, y, NULL, &e), CGP_ERR_INVALID_ARG, e);
    cgp_constraints_destroy(c);
    /* frame ranges outside the sequence; bad V; NaN U */
    cgp_constraints_create(NULL, &c, &e);
    p = cgp_constraint_params_default();
    p.frame_begin = 3;
    p.frame_end = 12;
    cgp_constraints_add_keep_speech(c, &p, &e);
    double U[10 * D], X[10 * D], V[10], Y[10 * D];
    for (int k = 0; k < 10 * D; ++k) U[k] = X[k] = 0.1 * (k % 7);
    for (int k = 0; k < 10; ++k) V[k] = 1.0;
    CHECK_STATUS(cgp_solver_solve_sequence(s, c, 10, U, V, X, Y, NULL, 1, &e), CGP_ERR_INVALID_ARG, e);
    CHECK(strstr(e.msg, "outside the sequence") != NULL);
    CHECK_STATUS(cgp_solver_solve_sequence(s, c, 12, U, V, X, NULL, NULL, 1, &e), CGP_ERR_INVALID_ARG, e);
    CHECK_STATUS(cgp_solver_solve(s, c, 4, f.U, 0.0, f.x, y, NULL, &e), CGP_ERR_INVALID_ARG, e);
    double Un[D];
    memcpy(Un, f.U, sizeof Un);
    Un[2] = INFINITY;
    CHECK_STATUS(cgp_solver_solve(s, c, 4, Un, 1.0, f.x, y, NULL, &e), CGP_ERR_NONFINITE, e);
    cgp_constraints_destroy(c);
    cgp_solver_destroy(s);
}

TEST(contradictory_hard_constraints_are_an_error) {
    face f;
    make_face(&f, 10);
    cgp_solver *s = make_solver(&f, CGP_SOLVER_HARD, 0, 1);
    cgp_constraints *c = NULL;
    cgp_error e;
    cgp_constraints_create(NULL, &c, &e);
    double p[3];
    decode(&f, f.U, 6, p);
    double A[3] = {p[0] + 5, p[1], p[2]}, B[3] = {p[0] - 5, p[1], p[2]};
    cgp_constraints_add_marker_position(c, 6, A, NULL, &e);
    double y[D];
    CHECK_STATUS(cgp_solver_solve(s, c, -1, f.U, f.V, f.x, y, NULL, &e), CGP_OK, e);
    cgp_constraints_add_marker_position(c, 6, B, NULL, &e);
    CHECK_STATUS(cgp_solver_solve(s, c, -1, f.U, f.V, f.x, y, NULL, &e), CGP_ERR_INVALID_ARG, e);
    CHECK(strstr(e.msg, "contradictory") != NULL);
    cgp_constraints_destroy(c);
    /* a marker constraint on a region that Regions freezes: infeasible when hard */
    cgp_constraints_create(NULL, &c, &e);
    int allowed[R] = {1, 0, 1, 1, 1, 1};
    cgp_constraints_add_regions(c, allowed, R, NULL, &e);
    cgp_constraints_add_marker_position(c, MPR + 1, A, NULL, &e);
    CHECK_STATUS(cgp_solver_solve(s, c, -1, f.U, f.V, f.x, y, NULL, &e), CGP_ERR_INVALID_ARG, e);
    cgp_constraints_destroy(c);
    cgp_solver_destroy(s);
}

TEST(allocation_failures_are_reported_and_leak_nothing) {
    face f;
    make_face(&f, 11);
    enum { F = 6 };
    double U[F * D], X[F * D], V[F], Y[F * D];
    for (int k = 0; k < F * D; ++k) { U[k] = f.U[k % D]; X[k] = f.x[k % D]; }
    for (int k = 0; k < F; ++k) V[k] = f.V;
    int succeeded = 0;
    for (int budget = 0; budget < 400 && !succeeded; ++budget) {
        cgp_allocation_limit lim;
        cgp_solver_opts o = cgp_solver_opts_default();
        cgp_error e;
        cgp_allocator limited;
        CHECK_STATUS(cgp_allocator_limit(&lim, NULL, (size_t)budget, CGP_NO_LIMIT, &limited, &e), CGP_OK, e);
        o.allocator = &limited;
        cgp_solver *s = NULL;
        cgp_constraints *c = NULL;
        cgp_status st = cgp_solver_create(D, M, f.offset, f.J, f.label, f.fregion, f.mregion, R, &o, &s, &e);
        if (st == CGP_OK) st = cgp_constraints_create(&limited, &c, &e);
        double t[3 * 2] = {1, 2, 3, 4, 5, 6};
        if (st == CGP_OK) st = cgp_constraints_add_marker_trajectory(c, 3, 1, 2, t, NULL, &e);
        if (st == CGP_OK) st = cgp_constraints_add_marker_distance(c, 0, 1, 1.1, CGP_DISTANCE_RELATIVE, NULL, &e);
        if (st == CGP_OK) st = cgp_solver_solve_sequence(s, c, F, U, V, X, Y, NULL, 2, &e);
        double y[D];
        if (st == CGP_OK) st = cgp_solver_solve(s, c, 2, U, V[0], X, y, NULL, &e);
        if (st == CGP_OK) succeeded = 1;
        else CHECK(st == CGP_ERR_OUT_OF_MEMORY && e.status == CGP_ERR_OUT_OF_MEMORY);
        cgp_constraints_destroy(c);
        cgp_solver_destroy(s);
        CHECK(lim.live_allocations == 0);
    }
    CHECK(succeeded);
}

/* Unit-free: U, x, the decode offset and every length target scaled by s (V by s^2) scale y and the residuals
 * by s; weights, iterations, rounds, methods and met flags are unchanged. Each method, each constraint kind. */
TEST(solve_is_scale_equivariant) {
    const double scales[] = {1e-3, 1e-2, 1.0 / 25.4, 1e3};
    const cgp_solver_method methods[] = {CGP_SOLVER_LM, CGP_SOLVER_SLSQP, CGP_SOLVER_HARD};
    for (int mi = 0; mi < 3; ++mi)
        for (int kind = 0; kind < 4; ++kind) {
            face f0;
            make_face(&f0, 11 + (unsigned long long)kind);
            double y0[D], t0[3] = {f0.offset[15] + 1.0, f0.offset[16] - 0.5, f0.offset[17] + 0.25};
            cgp_solve_report r0;
            memset(&r0, 0, sizeof r0);
            for (int k = -1; k < 4; ++k) {
                double sc = k < 0 ? 1.0 : scales[k];
                face f = f0;
                for (int i = 0; i < 3 * M; ++i) f.offset[i] *= sc;
                for (int q = 0; q < D; ++q) { f.U[q] *= sc; f.x[q] *= sc; }
                f.V *= sc * sc;
                cgp_solver *s = make_solver(&f, methods[mi], 0, 1);
                cgp_constraints *c = NULL;
                cgp_error e;
                cgp_constraints_create(NULL, &c, &e);
                double t[3] = {t0[0] * sc, t0[1] * sc, t0[2] * sc};
                int allowed[R] = {1, 1, 1, 0, 1, 1}; /* marker 5's region may move */
                if (kind == 0) cgp_constraints_add_marker_distance(c, 1, 3, 1.05, CGP_DISTANCE_RELATIVE, NULL, &e);
                if (kind == 1) cgp_constraints_add_marker_position(c, 5, t, NULL, &e);
                if (kind == 2) {
                    cgp_constraints_add_keep_speech(c, NULL, &e);
                    cgp_constraints_add_marker_distance(c, 0, 2, 0.95, CGP_DISTANCE_RELATIVE, NULL, &e);
                }
                if (kind == 3) {
                    cgp_constraints_add_regions(c, allowed, R, NULL, &e);
                    cgp_constraints_add_marker_position(c, 5, t, NULL, &e);
                }
                double y[D];
                cgp_solve_report rep;
                CHECK_STATUS(cgp_solver_solve(s, c, -1, f.U, f.V, f.x, y, &rep, &e), CGP_OK, e);
                if (k < 0) {
                    memcpy(y0, y, sizeof y);
                    r0 = rep;
                } else {
                    double worst = 0, ynorm = 0;
                    for (int q = 0; q < D; ++q) {
                        worst = fmax(worst, fabs(y[q] / sc - y0[q]));
                        ynorm = fmax(ynorm, fabs(y0[q]));
                    }
                    /* a constraint at its Eq. 7 cap conditions the penalised solve at ~1e8: ~1e-8 relative. nlopt's
                     * SLSQP with equalities (hard mode, for comparison only) follows a path that last-bit input
                     * differences change: it agrees to its feasibility tolerance, ~1e-6 relative */
                    CHECK(worst <= (methods[mi] == CGP_SOLVER_HARD ? 1e-5 : 1e-8) * (1 + ynorm));
                    CHECK(rep.method == r0.method && rep.rounds == r0.rounds && rep.all_met == r0.all_met);
                    if (methods[mi] == CGP_SOLVER_LM) CHECK(rep.iterations == r0.iterations);
                    for (int i = 0; i < rep.n_constraints; ++i) {
                        CHECK(rep.met[i] == r0.met[i] && rep.exact[i] == r0.exact[i]);
                        CHECK(fabs(rep.weight[i] - r0.weight[i]) <= 1e-9 * r0.weight[i]); /* powers of two of P */
                        CHECK(fabs(rep.requested[i] / sc - r0.requested[i]) <= 1e-9 * (1e-12 + r0.requested[i]));
                        CHECK(fabs(rep.tolerance[i] / sc - r0.tolerance[i]) <= 1e-12 * r0.tolerance[i]);
                    }
                }
                cgp_constraints_destroy(c);
                cgp_solver_destroy(s);
            }
        }
}

/* With the default weight, a lone soft constraint reaches its target within 2 % of the change it asks for,
 * whatever the GP variance (V from 1e-8 to 1e2 of the fixture's). */
TEST(soft_constraints_reach_their_targets_at_any_variance) {
    const double Vs[] = {1e-8, 1e-4, 1.0, 1e2};
    for (int k = 0; k < 4; ++k)
        for (int kind = 0; kind < 2; ++kind) {
            face f;
            make_face(&f, 21);
            f.V *= Vs[k];
            cgp_solver *s = make_solver(&f, CGP_SOLVER_LM, 0, 1);
            cgp_constraints *c = NULL;
            cgp_error e;
            cgp_constraints_create(NULL, &c, &e);
            double pu[3], t[3];
            decode(&f, f.U, 7, pu);
            for (int i = 0; i < 3; ++i) t[i] = pu[i] + 0.5 * (i + 1);
            if (kind == 0) cgp_constraints_add_marker_distance(c, 6, 7, 1.05, CGP_DISTANCE_RELATIVE, NULL, &e);
            else cgp_constraints_add_marker_position(c, 7, t, NULL, &e);
            double y[D];
            cgp_solve_report rep;
            CHECK_STATUS(cgp_solver_solve(s, c, -1, f.U, f.V, f.x, y, &rep, &e), CGP_OK, e);
            CHECK(rep.requested[0] > 0);
            CHECK(rep.residual[0] <= 0.02 * rep.requested[0]);
            CHECK(rep.all_met);
            cgp_constraints_destroy(c);
            cgp_solver_destroy(s);
        }
}


int main(void) {
    RUN(no_constraints_gives_gp_mean_exactly);
    RUN(keep_speech_and_regions_fix_exactly);
    RUN(keep_offset_holds_features_at_x_plus_offset);
    RUN(marker_constraints_met_by_each_method);
    RUN(objective_gradient_matches_finite_differences);
    RUN(solve_is_scale_equivariant);
    RUN(soft_constraints_reach_their_targets_at_any_variance);
    RUN(lm_and_slsqp_agree);
    RUN(conflicting_soft_constraints_compromise_by_weight);
    RUN(timeline_blends_the_edit);
    RUN(sequence_is_thread_invariant_and_matches_single_frames);
    RUN(eq7_weight_edges);
    RUN(bad_input);
    RUN(sequence_progress_and_cancel);
    RUN(contradictory_hard_constraints_are_an_error);
    RUN(allocation_failures_are_reported_and_leak_nothing);
    return test_summary();
}
