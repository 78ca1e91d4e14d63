/* The soft-constrained per-frame solver (paper section 3.5): Eq. 6 minimised over the feature vector with
 * Eq. 7 weight rounds, by damped Newton / Levenberg-Marquardt (default), nlopt SLSQP, or nlopt SLSQP with
 * hard equality constraints. Works on plain arrays (decode offset and Jacobian), not on GP handles. */
#include "solver_internal.h"

#if CGP_RUNTIME
typedef void *nlopt_opt; /* the engine runtime has no nlopt: its SLSQP slots stay empty (LM only) */
#else
#include <nlopt.h>
#endif
#include <float.h>
#include <string.h>

struct cgp_solver {
    cgp_allocator alloc;
    cgp_solver_opts opts;
    cgp_progress_fn progress; /* of cgp_solver_solve_sequence, between blocks (NULL: none) */
    void *progress_user;
    size_t d, M, R;
    double L;           /* length scale: opts.length_scale or the decode offset's face size */
    double *offset;     /* 3M */
    int *label;         /* d */
    int *fregion;       /* d */
    int *mregion;       /* M */
    size_t *col_start;  /* M + 1: marker m uses columns cols[col_start[m] .. col_start[m + 1]) */
    int *cols;
    double *mJ;         /* for marker m: 3 rows x ncols at mJ + 3 * col_start[m], row-major */
};

/* ---------------------------------------------------------------------------------------------------- */
/* options                                                                                              */

cgp_solver_opts cgp_solver_opts_default(void) {
    cgp_solver_opts opts;
    memset(&opts, 0, sizeof opts);
    opts.guard = CGP_OPTS_GUARD;
    opts.method = CGP_SOLVER_LM;
    opts.penalty = 50.0; /* Eq. 7: P = 50 */
    opts.weight_cap = 1e6;
    opts.max_rounds = 8;
    opts.max_iterations = 200;
    opts.length_scale = 0.0;
    opts.marker_tolerance = 1.6e-4;  /* x L: 0.01 mm on a 63 mm face, as before in mm */
    opts.relative_tolerance = 1e-4;
    opts.feature_tolerance = 1.6e-10; /* x L */
    opts.requested_share = 0.01;
    opts.exact_fixing = 1;
    opts.closed_form_linear = 1;
    opts.precondition = 1;
    return opts;
}

static cgp_status check_opts(const cgp_solver_opts *o, cgp_error *err) {
    CGP_TRY(cgp_check_guard(o->guard, "opts", err));
    if (o->method != CGP_SOLVER_LM && o->method != CGP_SOLVER_SLSQP && o->method != CGP_SOLVER_HARD)
        return cgp_fail(err, CGP_ERR_INVALID_ARG, "opts.method = %d: use CGP_SOLVER_LM, _SLSQP or _HARD", (int)o->method);
#if CGP_RUNTIME
    if (o->method != CGP_SOLVER_LM)
        return cgp_fail(err, CGP_ERR_INVALID_ARG,
                        "opts.method = %d: the engine runtime (libcgp_runtime) solves by CGP_SOLVER_LM and the closed "
                        "form; SLSQP and HARD need the full library", (int)o->method);
#endif
    if (!(isfinite(o->penalty) && o->penalty > 0))
        return cgp_fail(err, CGP_ERR_INVALID_ARG, "opts.penalty = %g must be finite and > 0", o->penalty);
    if (!(isfinite(o->weight_cap) && o->weight_cap >= 1))
        return cgp_fail(err, CGP_ERR_INVALID_ARG, "opts.weight_cap = %g must be finite and >= 1", o->weight_cap);
    if (o->max_rounds < 1) return cgp_fail(err, CGP_ERR_INVALID_ARG, "opts.max_rounds = %d must be >= 1", o->max_rounds);
    if (o->max_iterations < 1)
        return cgp_fail(err, CGP_ERR_INVALID_ARG, "opts.max_iterations = %d must be >= 1", o->max_iterations);
    if (!(isfinite(o->length_scale) && o->length_scale >= 0))
        return cgp_fail(err, CGP_ERR_INVALID_ARG, "opts.length_scale = %g must be finite and >= 0 (0: from the decode offset)",
                        o->length_scale);
    if (!(isfinite(o->marker_tolerance) && o->marker_tolerance > 0))
        return cgp_fail(err, CGP_ERR_INVALID_ARG, "opts.marker_tolerance = %g must be finite and > 0", o->marker_tolerance);
    if (!(isfinite(o->relative_tolerance) && o->relative_tolerance >= 0))
        return cgp_fail(err, CGP_ERR_INVALID_ARG, "opts.relative_tolerance = %g must be finite and >= 0",
                        o->relative_tolerance);
    if (o->exact_fixing < 0 || o->exact_fixing > 2)
        return cgp_fail(err, CGP_ERR_INVALID_ARG, "opts.exact_fixing = %d must be 0, 1 or 2", o->exact_fixing);
    if (!(isfinite(o->requested_share) && o->requested_share >= 0 && o->requested_share < 1))
        return cgp_fail(err, CGP_ERR_INVALID_ARG, "opts.requested_share = %g must be in [0, 1)", o->requested_share);
    if (!(isfinite(o->feature_tolerance) && o->feature_tolerance > 0))
        return cgp_fail(err, CGP_ERR_INVALID_ARG, "opts.feature_tolerance = %g must be finite and > 0", o->feature_tolerance);
    return CGP_OK;
}

/* Eq. 7: w = P / (1 - |C~|^2), clamped so that w <= P * cap (finite and positive where the formula diverges
 * at |C~|^2 -> 1 or turns negative beyond). */
static double eq7_weight(double P, double q, double cap) {
    double qmax = 1.0 - 1.0 / cap;
    if (!(q < qmax)) q = qmax; /* also catches Inf */
    return P / (1.0 - q);
}

cgp_status cgp_solver_eq7_weight(double P, double normalized_residual_sq, double cap, double *w_out, cgp_error *err) {
    CGP_CHECK_NOT_NULL(err, w_out, "w_out");
    if (!(isfinite(P) && P > 0)) return cgp_fail(err, CGP_ERR_INVALID_ARG, "P = %g must be finite and > 0", P);
    if (!(isfinite(cap) && cap >= 1)) return cgp_fail(err, CGP_ERR_INVALID_ARG, "cap = %g must be finite and >= 1", cap);
    if (isnan(normalized_residual_sq)) return cgp_fail(err, CGP_ERR_NONFINITE, "normalized_residual_sq is NaN");
    if (normalized_residual_sq < 0)
        return cgp_fail(err, CGP_ERR_INVALID_ARG, "normalized_residual_sq = %g is negative", normalized_residual_sq);
    *w_out = eq7_weight(P, normalized_residual_sq, cap);
    cgp_ok(err);
    return CGP_OK;
}

/* ---------------------------------------------------------------------------------------------------- */
/* solver handle                                                                                        */

/* The face size of the decode offset (the model's mean face): RMS distance of its markers from their centroid,
 * on coordinates divided by the largest so that nothing overflows; 1 for a degenerate face. */
static double offset_length_scale(const double *offset, size_t M) {
    double mx = 0.0, cen[3] = {0, 0, 0}, acc = 0.0;
    for (size_t i = 0; i < 3 * M; ++i) mx = fmax(mx, fabs(offset[i]));
    if (!(mx > 0)) return 1.0;
    for (size_t m = 0; m < M; ++m)
        for (int c = 0; c < 3; ++c) cen[c] += offset[3 * m + (size_t)c] / mx / (double)M;
    for (size_t m = 0; m < M; ++m)
        for (int c = 0; c < 3; ++c) {
            double t = offset[3 * m + (size_t)c] / mx - cen[c];
            acc += t * t;
        }
    double L = mx * sqrt(acc / (double)M);
    return L > 0 && isfinite(L) ? L : 1.0;
}

void cgp_solver_destroy(cgp_solver *s) {
    if (s == NULL) return;
    cgp_allocator a = s->alloc;
    cgp_free(&a, s->offset);
    cgp_free(&a, s->label);
    cgp_free(&a, s->fregion);
    cgp_free(&a, s->mregion);
    cgp_free(&a, s->col_start);
    cgp_free(&a, s->cols);
    cgp_free(&a, s->mJ);
    cgp_free(&a, s);
}

CGP_COLD
cgp_status cgp_solver_create(size_t d, size_t n_markers, const double *decode_offset, const double *decode_jacobian,
                             const int *feature_label, const int *feature_region, const int *marker_region,
                             size_t n_regions, const cgp_solver_opts *opts, cgp_solver **out, cgp_error *err) {
    CGP_CHECK_NOT_NULL(err, out, "out");
    *out = NULL;
    CGP_CHECK_NOT_NULL(err, decode_offset, "decode_offset");
    CGP_CHECK_NOT_NULL(err, decode_jacobian, "decode_jacobian");
    CGP_CHECK_NOT_NULL(err, feature_label, "feature_label");
    CGP_CHECK_NOT_NULL(err, feature_region, "feature_region");
    CGP_CHECK_NOT_NULL(err, marker_region, "marker_region");
    if (d == 0 || d > 4096) return cgp_fail(err, CGP_ERR_INVALID_ARG, "d = %zu must be in [1, 4096]", d);
    if (n_markers == 0 || n_markers > ((size_t)1 << 24))
        return cgp_fail(err, CGP_ERR_INVALID_ARG, "n_markers = %zu must be in [1, 2^24]", n_markers);
    if (n_regions == 0 || n_regions > 4096)
        return cgp_fail(err, CGP_ERR_INVALID_ARG, "n_regions = %zu must be in [1, 4096]", n_regions);
    cgp_solver_opts o;
    o = opts ? *opts : cgp_solver_opts_default();
    CGP_TRY(check_opts(&o, err));
    size_t nJ;
    CGP_TRY(cgp_check_mul(3 * n_markers, d, &nJ, "decode_jacobian", err));
    CGP_TRY(cgp_check_finite(decode_offset, 3 * n_markers, "decode_offset", err));
    CGP_TRY(cgp_check_finite(decode_jacobian, nJ, "decode_jacobian", err));
    for (size_t j = 0; j < d; ++j) {
        if (feature_label[j] != CGP_LABEL_SPEECH && feature_label[j] != CGP_LABEL_EXPRESSION)
            return cgp_fail(err, CGP_ERR_INVALID_ARG,
                            "feature_label[%zu] = %d: use CGP_LABEL_SPEECH (%d) or CGP_LABEL_EXPRESSION (%d)", j,
                            feature_label[j], CGP_LABEL_SPEECH, CGP_LABEL_EXPRESSION);
        if (feature_region[j] < 0 || (size_t)feature_region[j] >= n_regions)
            return cgp_fail(err, CGP_ERR_INVALID_ARG, "feature_region[%zu] = %d is outside [0, %zu)", j,
                            feature_region[j], n_regions);
    }
    for (size_t m = 0; m < n_markers; ++m)
        if (marker_region[m] < 0 || (size_t)marker_region[m] >= n_regions)
            return cgp_fail(err, CGP_ERR_INVALID_ARG, "marker_region[%zu] = %d is outside [0, %zu)", m,
                            marker_region[m], n_regions);
    /* count the non-zero columns of each marker's three rows */
    size_t total = 0;
    for (size_t m = 0; m < n_markers; ++m)
        for (size_t j = 0; j < d; ++j) {
            const double *r = decode_jacobian + 3 * m * d + j;
            if (r[0] != 0.0 || r[d] != 0.0 || r[2 * d] != 0.0) ++total;
        }
    cgp_allocator a = cgp_allocator_or_default(o.allocator);
    cgp_solver *s = cgp_calloc_array(&a, 1, sizeof *s);
    if (s == NULL) return cgp_fail(err, CGP_ERR_OUT_OF_MEMORY, "cgp_solver_create: out of memory");
    s->alloc = a;
    s->opts = o;
    s->opts.allocator = &s->alloc; /* the caller's struct need not outlive the call */
    s->d = d;
    s->M = n_markers;
    s->R = n_regions;
    s->L = o.length_scale > 0 ? o.length_scale : offset_length_scale(decode_offset, n_markers);
    s->offset = cgp_alloc_array(&a, 3 * n_markers, sizeof(double));
    s->label = cgp_alloc_array(&a, d, sizeof(int));
    s->fregion = cgp_alloc_array(&a, d, sizeof(int));
    s->mregion = cgp_alloc_array(&a, n_markers, sizeof(int));
    s->col_start = cgp_alloc_array(&a, n_markers + 1, sizeof(size_t));
    s->cols = cgp_alloc_array(&a, total ? total : 1, sizeof(int));
    s->mJ = cgp_alloc_array(&a, 3 * (total ? total : 1), sizeof(double));
    if (!s->offset || !s->label || !s->fregion || !s->mregion || !s->col_start || !s->cols || !s->mJ) {
        cgp_solver_destroy(s);
        return cgp_fail(err, CGP_ERR_OUT_OF_MEMORY, "cgp_solver_create: out of memory");
    }
    memcpy(s->offset, decode_offset, 3 * n_markers * sizeof(double));
    memcpy(s->label, feature_label, d * sizeof(int));
    memcpy(s->fregion, feature_region, d * sizeof(int));
    memcpy(s->mregion, marker_region, n_markers * sizeof(int));
    size_t k = 0;
    for (size_t m = 0; m < n_markers; ++m) {
        s->col_start[m] = k;
        size_t k0 = k;
        for (size_t j = 0; j < d; ++j) {
            const double *r = decode_jacobian + 3 * m * d + j;
            if (r[0] != 0.0 || r[d] != 0.0 || r[2 * d] != 0.0) s->cols[k++] = (int)j;
        }
        size_t nc = k - k0;
        double *dst = s->mJ + 3 * k0;
        for (size_t row = 0; row < 3; ++row)
            for (size_t c = 0; c < nc; ++c) dst[row * nc + c] = decode_jacobian[(3 * m + row) * d + (size_t)s->cols[k0 + c]];
    }
    s->col_start[n_markers] = k;
    *out = s;
    cgp_ok(err);
    return CGP_OK;
}

/* p = offset_m + J_m y */
static void marker_position(const cgp_solver *s, size_t m, const double *y, double p[3]) {
    size_t c0 = s->col_start[m], nc = s->col_start[m + 1] - c0;
    const double *J = s->mJ + 3 * c0;
    const int *cols = s->cols + c0;
    for (int r = 0; r < 3; ++r) {
        double acc = s->offset[3 * m + (size_t)r];
        for (size_t c = 0; c < nc; ++c) acc += J[(size_t)r * nc + c] * y[cols[c]];
        p[r] = acc;
    }
}

/* ---------------------------------------------------------------------------------------------------- */
/* per-thread workspace                                                                                 */

enum { BLK_DIAG = 0, BLK_LINEAR = 1, BLK_DIST = 2 };

typedef struct block {
    int kind, ci;   /* ci: index of the constraint in the list */
    int nrows, ncols;
    int *cols;      /* free-variable indices */
    double *A;      /* nrows x ncols (LINEAR, DIST) */
    double *b;      /* nrows: residual (or difference vector) = A z + b; DIAG: z[cols] + b */
    double target;  /* DIST */
    double w;       /* the Eq. 7 weight (unitless) */
    double curv;    /* 1 / (V g^2): what turns w into the penalty's coefficient (see setup_frame) */
} block;

typedef struct workspace {
    char pad_head_[128]; /* workspaces of different threads sit side by side: no false sharing */
    const cgp_solver *s;
    size_t d, nc;
    /* per frame */
    int nf, nb;
    int nn;                 /* LM / closed form: the first nn free variables are coupled (order_coupled_first) */
    int *free_idx, *pos_of; /* d each */
    int *perm;              /* d: scratch of order_coupled_first */
    double *sep_num, *sep_den; /* d each: scratch of solve_separable */
    unsigned char *fixed, *touched, *mark;
    double *G; /* d: scratch of evaluate */
    double *Uf, V;
    block blocks[CGP_SOLVER_MAX_CONSTRAINTS];
    int *col_pool;
    double *A_pool, *b_pool;
    double *z, *zt, *g, *gt, *H, *Hc, *step, *tmp3; /* tmp3: 3 x d; gt: the LM trial's gradient */
    double *Lpre, *z0, *zz;                    /* SLSQP preconditioning */
    double *cres;                               /* residual per constraint */
    double *ybuf;                               /* d: the result before it is copied out */
    double *ref;                                /* d: the value a held feature is fixed to (x, or x + offset) */
    int n_evals;
    nlopt_opt *slsqp; /* by dimension, created on first use */
    char pad_tail_[128];
} workspace;

static void ws_free(const cgp_allocator *a, workspace *w) {
    if (w == NULL) return;
#if !CGP_RUNTIME
    if (w->slsqp)
        for (size_t n = 0; n <= w->d; ++n)
            if (w->slsqp[n]) nlopt_destroy(w->slsqp[n]);
#endif
    cgp_free(a, w->slsqp);
    cgp_free(a, w->free_idx);
    cgp_free(a, w->pos_of);
    cgp_free(a, w->perm);
    cgp_free(a, w->sep_num);
    cgp_free(a, w->sep_den);
    cgp_free(a, w->fixed);
    cgp_free(a, w->touched);
    cgp_free(a, w->mark);
    cgp_free(a, w->G);
    cgp_free(a, w->Uf);
    cgp_free(a, w->col_pool);
    cgp_free(a, w->A_pool);
    cgp_free(a, w->b_pool);
    cgp_free(a, w->z);
    cgp_free(a, w->zt);
    cgp_free(a, w->g);
    cgp_free(a, w->gt);
    cgp_free(a, w->H);
    cgp_free(a, w->Hc);
    cgp_free(a, w->step);
    cgp_free(a, w->tmp3);
    cgp_free(a, w->Lpre);
    cgp_free(a, w->z0);
    cgp_free(a, w->zz);
    cgp_free(a, w->cres);
    cgp_free(a, w->ybuf);
    cgp_free(a, w->ref);
    memset(w, 0, sizeof *w);
}

static cgp_status ws_init(const cgp_solver *s, size_t nc, workspace *w, cgp_error *err) {
    const cgp_allocator *a = &s->alloc;
    size_t d = s->d, n = nc ? nc : 1;
    memset(w, 0, sizeof *w);
    w->s = s;
    w->d = d;
    w->nc = nc;
    w->slsqp = cgp_calloc_array(a, d + 1, sizeof(nlopt_opt));
    w->free_idx = cgp_alloc_array(a, d, sizeof(int));
    w->pos_of = cgp_alloc_array(a, d, sizeof(int));
    w->perm = cgp_alloc_array(a, d, sizeof(int));
    w->sep_num = cgp_alloc_array(a, d, sizeof(double));
    w->sep_den = cgp_alloc_array(a, d, sizeof(double));
    w->fixed = cgp_alloc_array(a, d, 1);
    w->touched = cgp_alloc_array(a, d, 1);
    w->mark = cgp_alloc_array(a, d, 1);
    w->G = cgp_alloc_array(a, d, sizeof(double));
    w->Uf = cgp_alloc_array(a, d, sizeof(double));
    w->col_pool = cgp_alloc_array(a, n * d, sizeof(int));
    w->A_pool = cgp_alloc_array(a, n * 3 * d, sizeof(double));
    w->b_pool = cgp_alloc_array(a, n * (d > 3 ? d : 3), sizeof(double));
    w->z = cgp_alloc_array(a, d, sizeof(double));
    w->zt = cgp_alloc_array(a, d, sizeof(double));
    w->g = cgp_alloc_array(a, d, sizeof(double));
    w->gt = cgp_alloc_array(a, d, sizeof(double));
    w->H = cgp_alloc_array(a, d * d, sizeof(double));
    w->Hc = cgp_alloc_array(a, d * d, sizeof(double));
    w->step = cgp_alloc_array(a, d, sizeof(double));
    w->tmp3 = cgp_alloc_array(a, 3 * d, sizeof(double));
    w->Lpre = cgp_alloc_array(a, d * d, sizeof(double));
    w->z0 = cgp_alloc_array(a, d, sizeof(double));
    w->zz = cgp_alloc_array(a, d, sizeof(double));
    w->cres = cgp_alloc_array(a, n, sizeof(double));
    w->ybuf = cgp_alloc_array(a, d, sizeof(double));
    w->ref = cgp_alloc_array(a, d, sizeof(double));
    if (!w->gt || !w->perm || !w->sep_num || !w->sep_den || !w->ref || !w->slsqp || !w->free_idx || !w->pos_of || !w->fixed || !w->touched || !w->mark || !w->G || !w->Uf || !w->col_pool || !w->A_pool ||
        !w->b_pool || !w->z || !w->zt || !w->g || !w->H || !w->Hc || !w->step || !w->tmp3 || !w->Lpre || !w->z0 ||
        !w->zz || !w->cres || !w->ybuf) {
        ws_free(a, w);
        return cgp_fail(err, CGP_ERR_OUT_OF_MEMORY, "solver: out of memory for the workspace");
    }
    return CGP_OK;
}

/* ---------------------------------------------------------------------------------------------------- */
/* validation of a list against a solver                                                                */

static const char *kind_name(cgp_constraint_kind k) {
    switch (k) {
    case CGP_CONSTRAINT_KEEP_SPEECH: return "keep_speech";
    case CGP_CONSTRAINT_KEEP_EXPRESSION: return "keep_expression";
    case CGP_CONSTRAINT_REGIONS: return "regions";
    case CGP_CONSTRAINT_TIMELINE: return "timeline";
    case CGP_CONSTRAINT_MARKER_DISTANCE: return "marker_distance";
    case CGP_CONSTRAINT_MARKER_POSITION: return "marker_position";
    case CGP_CONSTRAINT_MARKER_TRAJECTORY: return "marker_trajectory";
    }
    return "?";
}

static cgp_status check_list(const cgp_solver *s, const cgp_constraints *c, cgp_error *err) {
    for (size_t i = 0; i < c->n; ++i) {
        const cgp_constraint *k = &c->items[i];
        const char *nm = kind_name(k->kind);
        switch (k->kind) {
        case CGP_CONSTRAINT_KEEP_SPEECH:
        case CGP_CONSTRAINT_KEEP_EXPRESSION:
            if (k->offset && k->n_offset != s->d)
                return cgp_fail(err, CGP_ERR_INVALID_ARG, "constraint %zu (%s): offset has %zu features, the solver %zu",
                                i, nm, k->n_offset, s->d);
            break;
        case CGP_CONSTRAINT_REGIONS:
            if (k->n_mask != s->R)
                return cgp_fail(err, CGP_ERR_INVALID_ARG, "constraint %zu (%s): mask has %zu regions, the solver %zu", i,
                                nm, k->n_mask, s->R);
            break;
        case CGP_CONSTRAINT_MARKER_DISTANCE:
            if (k->b >= s->M)
                return cgp_fail(err, CGP_ERR_INVALID_ARG, "constraint %zu (%s): marker b = %zu is outside [0, %zu)", i,
                                nm, k->b, s->M);
            /* fall through */
        case CGP_CONSTRAINT_MARKER_POSITION:
        case CGP_CONSTRAINT_MARKER_TRAJECTORY:
            if (k->a >= s->M)
                return cgp_fail(err, CGP_ERR_INVALID_ARG, "constraint %zu (%s): marker %zu is outside [0, %zu)", i, nm,
                                k->a, s->M);
            break;
        default: break;
        }
    }
    return CGP_OK;
}

static cgp_status check_frame_inputs(const cgp_solver *s, const double *U, double V, const double *x, cgp_error *err) {
    CGP_TRY(cgp_check_finite(U, s->d, "U", err));
    CGP_TRY(cgp_check_finite(x, s->d, "x", err));
    if (!isfinite(V)) return cgp_fail(err, CGP_ERR_NONFINITE, "V is %s", isnan(V) ? "NaN" : "Inf");
    if (!(V > 0)) return cgp_fail(err, CGP_ERR_INVALID_ARG, "V = %g must be > 0 (a GP variance)", V);
    return CGP_OK;
}

/* ---------------------------------------------------------------------------------------------------- */
/* frame setup                                                                                          */

static int is_feature_kind(cgp_constraint_kind k) {
    return k == CGP_CONSTRAINT_KEEP_SPEECH || k == CGP_CONSTRAINT_KEEP_EXPRESSION || k == CGP_CONSTRAINT_REGIONS;
}
static int is_marker_kind(cgp_constraint_kind k) {
    return k == CGP_CONSTRAINT_MARKER_DISTANCE || k == CGP_CONSTRAINT_MARKER_POSITION ||
           k == CGP_CONSTRAINT_MARKER_TRAJECTORY;
}

/* Whether constraint k holds feature j (feature kinds only). */
static int holds_feature(const cgp_solver *s, const cgp_constraint *k, size_t j) {
    switch (k->kind) {
    case CGP_CONSTRAINT_KEEP_SPEECH: return s->label[j] == CGP_LABEL_SPEECH;
    case CGP_CONSTRAINT_KEEP_EXPRESSION: return s->label[j] == CGP_LABEL_EXPRESSION;
    case CGP_CONSTRAINT_REGIONS: return k->mask[s->fregion[j]] == 0;
    default: return 0;
    }
}

/* The value a feature held by feature constraint k is kept at: the input x_j, plus the keep's offset if any. */
static double held_value(const cgp_constraint *k, const double *x, size_t j) {
    return x[j] + (k->offset ? k->offset[j] : 0.0);
}

static int is_active(const cgp_constraint *k, int64_t frame) {
    if (k->kind == CGP_CONSTRAINT_TIMELINE || !(k->weight > 0)) return 0;
    if (frame < 0) return k->kind != CGP_CONSTRAINT_MARKER_TRAJECTORY && k->frame_begin == 0 &&
                          k->frame_end == CGP_FRAME_END;
    return frame >= k->frame_begin && frame < k->frame_end;
}

/* Timeline blend at a frame: the maximum over the list's timelines (1 when there is none or frame < 0). */
static double timeline_blend(const cgp_constraints *c, int64_t frame) {
    int any = 0;
    double best = 0.0;
    for (size_t i = 0; i < c->n; ++i) {
        const cgp_constraint *k = &c->items[i];
        if (k->kind != CGP_CONSTRAINT_TIMELINE) continue;
        any = 1;
        if (frame < 0) return 1.0;
        if (frame < k->frame_begin || frame >= k->frame_end) continue;
        double e1 = (double)k->ease + 1.0;
        double t = fmin(1.0, fmin((double)(frame - k->frame_begin + 1) / e1, (double)(k->frame_end - frame) / e1));
        double sm = t >= 1.0 ? 1.0 : t * t * (3.0 - 2.0 * t);
        if (sm > best) best = sm;
    }
    return any ? best : 1.0;
}

/* Tolerances are relative to the solver's length scale L (opts), so "met" means the same in any unit. */
static double constraint_tolerance(const cgp_solver *s, const cgp_constraint *k, double target) {
    const cgp_solver_opts *o = &s->opts;
    if (k->tolerance > 0) return k->tolerance;
    if (is_feature_kind(k->kind)) return o->feature_tolerance * s->L;
    if (k->kind == CGP_CONSTRAINT_MARKER_DISTANCE)
        return fmax(o->marker_tolerance * s->L, o->relative_tolerance * target);
    return o->marker_tolerance * s->L;
}

/* Adds marker m's Jacobian (times sign) into the dense 3 x d buffer tmp3 and marks its columns. */
static void add_marker_rows(const cgp_solver *s, size_t m, double sign, double *tmp3, unsigned char *mark) {
    size_t c0 = s->col_start[m], nc = s->col_start[m + 1] - c0, d = s->d;
    const double *J = s->mJ + 3 * c0;
    const int *cols = s->cols + c0;
    for (size_t c = 0; c < nc; ++c) {
        size_t j = (size_t)cols[c];
        mark[j] = 1;
        for (int r = 0; r < 3; ++r) tmp3[(size_t)r * d + j] += sign * J[(size_t)r * nc + c];
    }
}

typedef struct frame_info {
    int active[CGP_SOLVER_MAX_CONSTRAINTS];
    int exact[CGP_SOLVER_MAX_CONSTRAINTS];
    int block_of[CGP_SOLVER_MAX_CONSTRAINTS]; /* -1: none */
    double tol[CGP_SOLVER_MAX_CONSTRAINTS];
    double scale[CGP_SOLVER_MAX_CONSTRAINTS];
    double target[CGP_SOLVER_MAX_CONSTRAINTS];
    double requested[CGP_SOLVER_MAX_CONSTRAINTS]; /* |C_i| at the GP mean: the change the constraint asks for */
    int n_active, n_fixed, all_linear;
} frame_info;

/* Residual vector of a LINEAR / DIST block at z (3 values). */
static void block_vector(const block *B, const double *z, double r[3]) {
    int nc = B->ncols;
    for (int row = 0; row < 3; ++row) {
        double acc = B->b[row];
        const double *Ar = B->A + (size_t)row * (size_t)nc;
        for (int q = 0; q < nc; ++q) acc += Ar[q] * z[B->cols[q]];
        r[row] = acc;
    }
}

/* Eq. 7 as read here: the paper's weight w_i = P / (1 - |C~_i|^2) is relative to the prior it competes with.
 * The penalty's coefficient is w_i / (V g_i^2), with 1 / V the curvature of L_S (Eq. 3) and g_i^2 the squared
 * gradient of C_i with respect to the free features at the GP mean (mean over a position's 3 rows), so that
 * one Eq. 7 weight means the same pull whatever the unit, the GP variance or the constraint's leverage: a lone
 * linear constraint keeps 1 / (1 + 2 w_i) of its requested change (P = 50: 1 %), and the Eq. 7 rounds raise
 * w_i until it is met. */
static double block_curvature(const block *B, const double *z, double V) {
    double g2 = 0.0;
    int nc = B->ncols;
    if (B->kind == BLK_DIAG) {
        g2 = 1.0;
    } else {
        for (int q = 0; q < 3 * nc; ++q) g2 += B->A[q] * B->A[q];
        g2 /= 3.0;
        if (B->kind == BLK_DIST) {
            double r[3];
            block_vector(B, z, r);
            double dist = sqrt(r[0] * r[0] + r[1] * r[1] + r[2] * r[2]);
            if (dist > 0) {
                double gd = 0.0;
                for (int q = 0; q < nc; ++q) {
                    double G = (r[0] * B->A[q] + r[1] * B->A[nc + q] + r[2] * B->A[2 * nc + q]) / dist;
                    gd += G * G;
                }
                if (gd > 0) g2 = gd;
            }
        }
    }
    return g2 > 0 ? 1.0 / (V * g2) : 1.0 / V; /* g = 0: no free feature moves C, the weight is moot */
}

/* Decides the active constraints, the exactly fixed features and the free variables, and builds one residual
 * block per active, not exactly met constraint. y_fixed (d) receives x on fixed features. allow_fixing = 0
 * keeps every feature free (for cgp_solver_objective). */
static void setup_frame(workspace *w, const cgp_constraints *c, int64_t frame, const double *U, double V,
                        const double *x, int allow_fixing, frame_info *fi) {
    const cgp_solver *s = w->s;
    const cgp_solver_opts *o = &s->opts;
    size_t d = s->d;
    int hard = o->method == CGP_SOLVER_HARD;
    memset(fi, 0, sizeof *fi);
    memset(w->touched, 0, d);
    memset(w->fixed, 0, d);
    fi->all_linear = 1;
    for (size_t i = 0; i < c->n; ++i) {
        const cgp_constraint *k = &c->items[i];
        fi->block_of[i] = -1;
        fi->active[i] = is_active(k, frame);
        if (!fi->active[i]) continue;
        ++fi->n_active;
        if (!is_marker_kind(k->kind)) continue;
        size_t ms[2] = {k->a, k->b};
        int nm = k->kind == CGP_CONSTRAINT_MARKER_DISTANCE ? 2 : 1;
        for (int q = 0; q < nm; ++q) {
            size_t m = ms[q];
            for (size_t cc = s->col_start[m]; cc < s->col_start[m + 1]; ++cc) w->touched[s->cols[cc]] = 1;
        }
    }
    /* what a held feature is fixed to: x, or x + offset for a keep with an offset (the last active feature
     * constraint holding it decides) */
    memcpy(w->ref, x, d * sizeof(double));
    for (size_t i = 0; i < c->n; ++i) {
        const cgp_constraint *k = &c->items[i];
        if (!fi->active[i] || !is_feature_kind(k->kind)) continue;
        for (size_t j = 0; j < d; ++j)
            if (holds_feature(s, k, j)) w->ref[j] = held_value(k, x, j);
    }
    if (allow_fixing && (hard || o->exact_fixing)) {
        for (size_t i = 0; i < c->n; ++i) {
            const cgp_constraint *k = &c->items[i];
            if (!fi->active[i] || !is_feature_kind(k->kind)) continue;
            for (size_t j = 0; j < d; ++j)
                if (holds_feature(s, k, j) && (hard || o->exact_fixing == 2 || !w->touched[j])) w->fixed[j] = 1;
        }
    }
    w->nf = 0;
    for (size_t j = 0; j < d; ++j) {
        if (w->fixed[j]) {
            w->pos_of[j] = -1;
            ++fi->n_fixed;
        } else {
            w->pos_of[j] = w->nf;
            w->free_idx[w->nf] = (int)j;
            w->Uf[w->nf] = U[j];
            ++w->nf;
        }
    }
    w->nn = w->nf;
    w->V = V;
    /* blocks */
    int nb = 0;
    size_t col_used = 0, A_used = 0, b_used = 0;
    for (size_t i = 0; i < c->n; ++i) {
        const cgp_constraint *k = &c->items[i];
        if (!fi->active[i]) continue;
        block *B = &w->blocks[nb];
        memset(B, 0, sizeof *B);
        B->ci = (int)i;
        B->cols = w->col_pool + col_used;
        B->b = w->b_pool + b_used;
        B->A = w->A_pool + A_used;
        double target = 0;
        if (is_feature_kind(k->kind)) {
            B->kind = BLK_DIAG;
            for (size_t j = 0; j < d; ++j)
                if (holds_feature(s, k, j) && !w->fixed[j]) {
                    B->cols[B->ncols] = w->pos_of[j];
                    B->b[B->ncols] = -held_value(k, x, j);
                    ++B->ncols;
                }
            B->nrows = B->ncols;
            if (B->ncols == 0) fi->exact[i] = 1;
        } else {
            /* marker kinds: build the dense 3 x d Jacobian of the difference vector, then compress */
            memset(w->tmp3, 0, 3 * d * sizeof(double));
            unsigned char *mark = w->mark;
            memset(mark, 0, d);
            double bb[3];
            if (k->kind == CGP_CONSTRAINT_MARKER_DISTANCE) {
                add_marker_rows(s, k->a, 1.0, w->tmp3, mark);
                add_marker_rows(s, k->b, -1.0, w->tmp3, mark);
                for (int r = 0; r < 3; ++r) bb[r] = s->offset[3 * k->a + (size_t)r] - s->offset[3 * k->b + (size_t)r];
                if (k->mode == CGP_DISTANCE_ABSOLUTE) {
                    target = k->value;
                } else {
                    double pa[3], pb[3];
                    marker_position(s, k->a, x, pa);
                    marker_position(s, k->b, x, pb);
                    target = k->value * sqrt((pa[0] - pb[0]) * (pa[0] - pb[0]) + (pa[1] - pb[1]) * (pa[1] - pb[1]) +
                                             (pa[2] - pb[2]) * (pa[2] - pb[2]));
                }
                B->kind = BLK_DIST;
                fi->all_linear = 0;
            } else {
                add_marker_rows(s, k->a, 1.0, w->tmp3, mark);
                const double *t = k->target;
                if (k->kind == CGP_CONSTRAINT_MARKER_TRAJECTORY) t = k->targets + 3 * (size_t)(frame - k->frame_begin);
                for (int r = 0; r < 3; ++r) bb[r] = s->offset[3 * k->a + (size_t)r] - t[r];
                B->kind = BLK_LINEAR;
            }
            int nc = 0;
            for (size_t j = 0; j < d; ++j) {
                if (!mark[j]) continue;
                if (w->fixed[j]) {
                    for (int r = 0; r < 3; ++r) bb[r] += w->tmp3[(size_t)r * d + j] * w->ref[j];
                } else {
                    B->cols[nc++] = w->pos_of[j];
                }
            }
            B->ncols = nc;
            B->nrows = 3;
            int q = 0;
            for (size_t j = 0; j < d; ++j) {
                if (!mark[j] || w->fixed[j]) continue;
                for (int r = 0; r < 3; ++r) B->A[(size_t)r * (size_t)nc + (size_t)q] = w->tmp3[(size_t)r * d + j];
                ++q;
            }
            for (int r = 0; r < 3; ++r) B->b[r] = bb[r];
            B->target = target;
            A_used += 3 * (size_t)nc;
        }
        col_used += (size_t)B->ncols;
        b_used += (size_t)(B->nrows > 3 ? B->nrows : 3);
        fi->target[i] = target;
        fi->tol[i] = constraint_tolerance(s, k, target);
        fi->scale[i] = k->scale > 0 ? k->scale : 2.0 * fi->tol[i];
        if (fi->exact[i]) continue;
        fi->block_of[i] = nb;
        ++nb;
    }
    w->nb = nb;
}

/* ---------------------------------------------------------------------------------------------------- */
/* objective, gradient, Hessian (Eq. 6 over the free variables; the Eq. 3 constant (d/2) log V left out)  */

/* Over the first n_eval free variables (nf: all of them; nn: the coupled ones, see order_coupled_first, whose
 * terms do not involve the others). hess: 0 none, 1 Gauss-Newton, 2 full (adds the distance curvature), 3 full
 * where positive semi-definite (curvature of distances with C >= 0 only). H is n_eval x n_eval, full storage, of
 * which only the lower triangle is filled (all that cholesky reads). */
static double evaluate(workspace *w, int n_eval, const double *z, double *g, double *H, int hess) {
    const int nf = n_eval;
    double iv = 1.0 / w->V, L = 0.0;
    if (g) memset(g, 0, (size_t)nf * sizeof(double));
    if (H) memset(H, 0, (size_t)nf * (size_t)nf * sizeof(double));
    for (int k = 0; k < nf; ++k) { /* Eq. 3 */
        double r = z[k] - w->Uf[k];
        L += 0.5 * r * r * iv;
        if (g) g[k] = r * iv;
        if (H) H[(size_t)k * (size_t)nf + (size_t)k] = iv;
    }
    for (int bi = 0; bi < w->nb; ++bi) { /* Eq. 6 penalties */
        const block *B = &w->blocks[bi];
        double wt = B->w * B->curv, tw = 2.0 * wt; /* Eq. 7 weight x prior curvature (block_curvature) */
        int nc = B->ncols;
        if (B->kind == BLK_DIAG) {
            for (int q = 0; q < nc; ++q) {
                int k = B->cols[q];
                if (k >= nf) continue; /* a separable variable (solve_separable) */
                double r = z[k] + B->b[q];
                L += wt * r * r;
                if (g) g[k] += tw * r;
                if (H) H[(size_t)k * (size_t)nf + (size_t)k] += tw;
            }
            continue;
        }
        double r[3];
        for (int row = 0; row < 3; ++row) {
            double acc = B->b[row];
            const double *Ar = B->A + (size_t)row * (size_t)nc;
            for (int q = 0; q < nc; ++q) acc += Ar[q] * z[B->cols[q]];
            r[row] = acc;
        }
        /* a marker block's columns increase (setup_frame, order_coupled_first), so p <= q is the lower triangle;
         * mostly they are a region's features in a row, and its Hessian rows are then contiguous */
        const int contiguous = nc > 0 && B->cols[nc - 1] - B->cols[0] == nc - 1;
        if (B->kind == BLK_LINEAR) { /* C = A z + b */
            L += wt * (r[0] * r[0] + r[1] * r[1] + r[2] * r[2]);
            if (g)
                for (int q = 0; q < nc; ++q)
                    g[B->cols[q]] += tw * (B->A[q] * r[0] + B->A[nc + q] * r[1] + B->A[2 * nc + q] * r[2]);
            if (H) {
                const double *A0 = B->A, *A1 = B->A + nc, *A2 = B->A + 2 * nc;
                for (int q = 0; q < nc; ++q) {
                    double *Hq = H + (size_t)B->cols[q] * (size_t)nf + (size_t)(contiguous ? B->cols[0] : 0); /* [p] or [cols[p]] */
                    const double a0 = A0[q], a1 = A1[q], a2 = A2[q];
                    if (contiguous) {
#pragma omp simd
                        for (int p = 0; p <= q; ++p) Hq[p] += tw * (a0 * A0[p] + a1 * A1[p] + a2 * A2[p]);
                    } else {
                        for (int p = 0; p <= q; ++p) Hq[B->cols[p]] += tw * (a0 * A0[p] + a1 * A1[p] + a2 * A2[p]);
                    }
                }
            }
        } else { /* C = |A z + b| - target */
            double dist = sqrt(r[0] * r[0] + r[1] * r[1] + r[2] * r[2]);
            double C = dist - B->target;
            L += wt * C * C;
            if (dist <= 0 || (!g && !H)) continue; /* gradient undefined at coincident markers: use 0 */
            double n[3] = {r[0] / dist, r[1] / dist, r[2] / dist};
            double *G = w->G;
            for (int q = 0; q < nc; ++q) G[q] = n[0] * B->A[q] + n[1] * B->A[nc + q] + n[2] * B->A[2 * nc + q];
            if (g)
                for (int q = 0; q < nc; ++q) g[B->cols[q]] += tw * C * G[q];
            if (H) {
                double curv = (hess == 2 || (hess == 3 && C > 0)) ? tw * C / dist : 0.0; /* 3: PSD part only */
                const double *A0 = B->A, *A1 = B->A + nc, *A2 = B->A + 2 * nc;
                for (int q = 0; q < nc; ++q) {
                    double *Hq = H + (size_t)B->cols[q] * (size_t)nf + (size_t)(contiguous ? B->cols[0] : 0); /* [p] or [cols[p]] */
                    const double a0 = A0[q], a1 = A1[q], a2 = A2[q], twg = tw * G[q], gq = G[q];
                    if (contiguous) {
#pragma omp simd
                        for (int p = 0; p <= q; ++p)
                            Hq[p] += twg * G[p] + curv * ((a0 * A0[p] + a1 * A1[p] + a2 * A2[p]) - gq * G[p]);
                    } else {
                        for (int p = 0; p <= q; ++p)
                            Hq[B->cols[p]] += twg * G[p] + curv * ((a0 * A0[p] + a1 * A1[p] + a2 * A2[p]) - gq * G[p]);
                    }
                }
            }
        }
    }
    ++w->n_evals;
    return L;
}

/* Residual norm of block bi at z (unweighted). */
static double block_residual(const workspace *w, const block *B, const double *z) {
    int nc = B->ncols;
    if (B->kind == BLK_DIAG) {
        double acc = 0;
        for (int q = 0; q < nc; ++q) {
            double r = z[B->cols[q]] + B->b[q];
            acc += r * r;
        }
        return sqrt(acc);
    }
    double r[3];
    for (int row = 0; row < 3; ++row) {
        double acc = B->b[row];
        for (int q = 0; q < nc; ++q) acc += B->A[(size_t)row * (size_t)nc + (size_t)q] * z[B->cols[q]];
        r[row] = acc;
    }
    double nrm = sqrt(r[0] * r[0] + r[1] * r[1] + r[2] * r[2]);
    return B->kind == BLK_LINEAR ? nrm : fabs(nrm - B->target);
}

/* Starting weights (u_i P, or the given Eq. 7 weights), the curvature normaliser of each block and the
 * change each constraint asks for, all at the GP mean (the solve's warm start). */
static void init_block_weights(workspace *w, const cgp_constraints *c, const double *weights, frame_info *fi) {
    const double P = w->s->opts.penalty;
    for (int bi = 0; bi < w->nb; ++bi) {
        block *B = &w->blocks[bi];
        B->w = weights ? weights[B->ci] : c->items[B->ci].weight * P;
        B->curv = block_curvature(B, w->Uf, w->V);
        fi->requested[B->ci] = block_residual(w, B, w->Uf);
        /* a marker constraint is met within opts.requested_share of the change it asks for, not only within the
         * absolute tolerance (which would leave a few % of a small request undone); floored at 1e-3 of the
         * tolerance so that a nearly met request does not drive its weight to the cap */
        const cgp_constraint *k = &c->items[B->ci];
        if (B->kind != BLK_DIAG && k->tolerance <= 0 && w->s->opts.requested_share > 0) {
            double t = fi->tol[B->ci];
            fi->tol[B->ci] = fmax(1e-3 * t, fmin(t, w->s->opts.requested_share * fi->requested[B->ci]));
            if (k->scale <= 0) fi->scale[B->ci] = 2.0 * fi->tol[B->ci];
        }
    }
}

/* Eq. 6 is separable in the free variables no marker constraint touches: each meets only the prior (Eq. 3) and
 * the diagonal keep penalties, so its minimum has a closed form (solve_separable) and the Newton / LM solve
 * needs only the coupled ones (a few regions' features: its Cholesky shrinks with the cube of their share).
 * Renumbers the free variables so that the coupled ones come first, each group in feature order, and sets nn
 * to their count. */
static void order_coupled_first(workspace *w) {
    const int nf = w->nf;
    unsigned char *coupled = w->mark; /* setup_frame's scratch, free again */
    memset(coupled, 0, (size_t)nf);
    for (int bi = 0; bi < w->nb; ++bi) {
        const block *B = &w->blocks[bi];
        if (B->kind != BLK_DIAG)
            for (int q = 0; q < B->ncols; ++q) coupled[B->cols[q]] = 1;
    }
    int nn = 0;
    for (int k = 0; k < nf; ++k)
        if (coupled[k]) w->perm[k] = nn++;
    w->nn = nn;
    if (nn == nf) return; /* all coupled: the numbering stays */
    for (int k = 0, next = nn; k < nf; ++k)
        if (!coupled[k]) w->perm[k] = next++;
    double *uf = w->sep_num;
    for (int k = 0; k < nf; ++k) {
        uf[w->perm[k]] = w->Uf[k];
        w->pos_of[w->free_idx[k]] = w->perm[k];
    }
    memcpy(w->Uf, uf, (size_t)nf * sizeof(double));
    for (size_t j = 0; j < w->d; ++j)
        if (w->pos_of[j] >= 0) w->free_idx[w->pos_of[j]] = (int)j;
    for (int bi = 0; bi < w->nb; ++bi) {
        block *B = &w->blocks[bi];
        for (int q = 0; q < B->ncols; ++q) B->cols[q] = w->perm[B->cols[q]];
    }
}

/* The minimum of Eq. 6 over each separable free variable (positions nn .. nf - 1, see order_coupled_first) at
 * the current weights: the prior (z - U)^2 / 2V and the keep penalties wt (z + b)^2 make a quadratic in z alone,
 * least at (U / V - sum 2 wt b) / (1 / V + sum 2 wt); U itself where no penalty holds it. */
static void solve_separable(workspace *w, double *z) {
    const int nn = w->nn, nf = w->nf;
    if (nn == nf) return;
    double *num = w->sep_num, *den = w->sep_den;
    for (int k = nn; k < nf; ++k) num[k] = den[k] = 0.0;
    for (int bi = 0; bi < w->nb; ++bi) {
        const block *B = &w->blocks[bi];
        if (B->kind != BLK_DIAG) continue;
        const double tw = 2.0 * B->w * B->curv;
        for (int q = 0; q < B->ncols; ++q) {
            const int k = B->cols[q];
            if (k < nn) continue;
            num[k] -= tw * B->b[q];
            den[k] += tw;
        }
    }
    const double iv = 1.0 / w->V;
    for (int k = nn; k < nf; ++k) z[k] = den[k] > 0 ? (w->Uf[k] * iv + num[k]) / (iv + den[k]) : w->Uf[k];
}

/* In-place Cholesky of the n x n matrix A (lower triangle used, full storage). 0 on success. Each entry is one
 * dot product summed in k order (ISO C: no reassociation), a chain of dependent subtractions; four rows go side
 * by side so that four chains overlap (the LM step's cost at d ~ 40: 3x fewer cycles), each in its own k order,
 * so the bits are those of the row-by-row loop. */
static int cholesky(double *A, int n) {
    for (int j = 0; j < n; ++j) {
        double *Aj = A + (size_t)j * (size_t)n;
        double s = Aj[j];
        for (int k = 0; k < j; ++k) s -= Aj[k] * Aj[k];
        if (!(s > 0) || !isfinite(s)) return -1;
        double l = sqrt(s);
        Aj[j] = l;
        int i = j + 1;
        for (; i + 4 <= n; i += 4) {
            double *A0 = A + (size_t)i * (size_t)n, *A1 = A0 + n, *A2 = A1 + n, *A3 = A2 + n;
            double t0 = A0[j], t1 = A1[j], t2 = A2[j], t3 = A3[j];
            for (int k = 0; k < j; ++k) {
                const double a = Aj[k];
                t0 -= A0[k] * a;
                t1 -= A1[k] * a;
                t2 -= A2[k] * a;
                t3 -= A3[k] * a;
            }
            A0[j] = t0 / l, A1[j] = t1 / l, A2[j] = t2 / l, A3[j] = t3 / l;
        }
        for (; i < n; ++i) {
            double *Ai = A + (size_t)i * (size_t)n;
            double t = Ai[j];
            for (int k = 0; k < j; ++k) t -= Ai[k] * Aj[k];
            Ai[j] = t / l;
        }
    }
    return 0;
}
/* Solves L y = b in place (L lower, from cholesky). */
static void forward_subst(const double *L, int n, double *b) {
    for (int i = 0; i < n; ++i) {
        const double *Li = L + (size_t)i * (size_t)n;
        double t = b[i];
        for (int k = 0; k < i; ++k) t -= Li[k] * b[k];
        b[i] = t / Li[i];
    }
}
/* Solves L^T x = b in place. */
static void back_subst(const double *L, int n, double *b) {
    for (int i = n - 1; i >= 0; --i) {
        double t = b[i];
        for (int k = i + 1; k < n; ++k) t -= L[(size_t)k * (size_t)n + (size_t)i] * b[k];
        b[i] = t / L[(size_t)i * (size_t)n + (size_t)i];
    }
}

static double inf_norm(const double *v, int n) {
    double m = 0;
    for (int i = 0; i < n; ++i) {
        const double a = fabs(v[i]);
        m = a > m ? a : m; /* not fmax: a libm call in this inner loop */
    }
    return m;
}

/* One exact Newton step from z (all blocks linear: the objective is quadratic, so this is the minimum). */
static int solve_closed_form(workspace *w, double *z) {
    int nf = w->nn;
    evaluate(w, nf, z, w->g, w->Hc, 1);
    if (cholesky(w->Hc, nf) != 0) return -1;
    for (int k = 0; k < nf; ++k) w->step[k] = -w->g[k];
    forward_subst(w->Hc, nf, w->step);
    back_subst(w->Hc, nf, w->step);
    for (int k = 0; k < nf; ++k) z[k] += w->step[k];
    return 1;
}

/* Damped Newton from z on the exact Hessian; where that is not positive definite, the Hessian with only the
 * positive semi-definite curvature (Gauss-Newton-like), then a Levenberg-Marquardt shift. A backtracking line
 * search guards large first steps; tiny Newton steps are taken without a decrease test (the objective's
 * rounding hides them). Converged when the Newton step is below 1e-9 of the length scale or when the decrease
 * it predicts, g^T H^-1 g / 2, is below the rounding of the objective itself (with the Eq. 7 weights near their
 * cap the gradient is a difference of large terms, and its rounding alone gives steps above the first test that
 * no line search can take). The full step, nearly always accepted, is evaluated with its gradient and Hessian
 * (into the buffers then swapped), so an accepted step costs one evaluation. Returns the number of Newton
 * steps. */
static int solve_lm(workspace *w, double *z, int max_it) {
    int nf = w->nn, it = 0;
    double lambda = 0.0;
    double *g = w->g, *H = w->H, *gt = w->gt, *Ht = w->Hc; /* Hc: the factor, free again once a step is solved */
    double L = evaluate(w, nf, z, g, H, 2);
    int mode = 2;
    while (it < max_it) {
        ++it;
        double diag_max = 0;
        for (int k = 0; k < nf; ++k) {
            const double hk = H[(size_t)k * (size_t)nf + (size_t)k];
            diag_max = hk > diag_max ? hk : diag_max;
        }
        double *Hc = Ht;
        memcpy(Hc, H, (size_t)nf * (size_t)nf * sizeof(double));
        for (int k = 0; k < nf; ++k) Hc[(size_t)k * (size_t)nf + (size_t)k] += lambda * diag_max;
        if (cholesky(Hc, nf) != 0) {
            if (mode == 2) { /* indefinite: drop the negative curvature */
                mode = 3;
                evaluate(w, nf, z, g, H, 3);
                --it;
                continue;
            }
            lambda = lambda == 0 ? 1e-8 : lambda * 10;
            if (lambda > 1e8) break;
            continue;
        }
        double gs = 0.0;
        for (int k = 0; k < nf; ++k) w->step[k] = -g[k];
        forward_subst(Hc, nf, w->step);
        for (int k = 0; k < nf; ++k) gs += w->step[k] * w->step[k]; /* |L^-1 g|^2 = g^T (Hc)^-1 g */
        back_subst(Hc, nf, w->step);
        double sn = inf_norm(w->step, nf), zn = inf_norm(z, nf);
        if (lambda == 0.0 && (sn <= 1e-9 * (w->s->L + zn) || 0.5 * gs <= 8.0 * DBL_EPSILON * fabs(L))) {
            for (int k = 0; k < nf; ++k) z[k] += w->step[k]; /* converged: take the last Newton step */
            break;
        }
        double alpha = 1.0, Lt = L;
        int accepted = -1;
        for (int ls = 0; ls < 12; ++ls, alpha *= 0.5) { /* backtracking on the Newton direction */
            for (int k = 0; k < nf; ++k) w->zt[k] = z[k] + alpha * w->step[k];
            Lt = ls == 0 ? evaluate(w, nf, w->zt, gt, Ht, 2) : evaluate(w, nf, w->zt, NULL, NULL, 0);
            if (Lt <= L) {
                accepted = ls;
                break;
            }
        }
        if (accepted >= 0) {
            memcpy(z, w->zt, (size_t)nf * sizeof(double));
            L = Lt;
            mode = 2;
            if (accepted == 0) { /* the full step's gradient and Hessian are at hand */
                double *t = g;
                g = gt, gt = t;
                t = H;
                H = Ht, Ht = t;
            } else {
                L = evaluate(w, nf, z, g, H, 2);
            }
            lambda = lambda > 1e-10 ? lambda * 0.1 : 0.0;
        } else {
            if (sn <= 1e-12 * (w->s->L + zn)) break; /* rounding-limited at the optimum */
            if (lambda == 0.0 && 0.5 * gs <= 64.0 * DBL_EPSILON * fabs(L)) {
                /* The undamped Newton step failed only because the decrease it predicts (0.5 g^T H^-1 g) is
                 * within the rounding of L itself: no line search can see it, and damping then spent up to
                 * ~30 more iterations in that noise (the 1% of frames that made one solve's p99 3.8x its
                 * median, bench_contention). Take the step and stop, as the converged test above does. */
                for (int k = 0; k < nf; ++k) z[k] += w->step[k];
                break;
            }
            lambda = lambda == 0 ? 1e-6 : lambda * 10;
            if (lambda > 1e8) break;
        }
    }
    return it;
}

#if !CGP_RUNTIME /* SLSQP and HARD run nlopt: authoring library only (check_opts refuses them in the runtime) */
/* ---- nlopt SLSQP (soft, Eq. 6) ---- */

static double slsqp_objective(unsigned n, const double *u, double *grad, void *data) {
    workspace *w = data;
    int nf = (int)n;
    const cgp_solver_opts *o = &w->s->opts;
    double *z = w->zz;
    if (o->precondition) { /* z = z0 + L^-T u */
        memcpy(z, u, n * sizeof(double));
        back_subst(w->Lpre, nf, z);
        for (int k = 0; k < nf; ++k) z[k] += w->z0[k];
    } else {
        memcpy(z, u, n * sizeof(double));
    }
    double L = evaluate(w, nf, z, grad ? w->g : NULL, NULL, 0);
    if (grad) {
        memcpy(grad, w->g, n * sizeof(double));
        if (o->precondition) forward_subst(w->Lpre, nf, grad); /* dL/du = L^-1 dL/dz */
    }
    return L;
}

static nlopt_opt get_slsqp(workspace *w, int nf) {
    if (w->slsqp[nf] == NULL) w->slsqp[nf] = nlopt_create(NLOPT_LD_SLSQP, (unsigned)nf);
    return w->slsqp[nf];
}

/* SLSQP warm-started at z. With opts.precondition, in variables u with z = z0 + L^-T u, L L^T the Hessian
 * (positive semi-definite curvature part) at z0, so that SLSQP's initial identity quasi-Newton matrix is a
 * good model; the scaling is refreshed once after SLSQP's first step (its first step from the GP mean is a
 * Gauss-Newton step, after which the local curvature of distance constraints differs). */
static cgp_status solve_slsqp(workspace *w, double *z, int max_it, int *iters, cgp_error *err) {
    int nf = w->nf;
    const cgp_solver_opts *o = &w->s->opts;
    nlopt_opt opt = get_slsqp(w, nf);
    if (opt == NULL) return cgp_fail(err, CGP_ERR_OUT_OF_MEMORY, "solver: nlopt_create failed");
    double *u = w->zt;
    nlopt_set_min_objective(opt, slsqp_objective, w);
    nlopt_set_ftol_rel(opt, 1e-13);
    nlopt_set_ftol_abs(opt, 0.0);
    if (o->precondition) {
        nlopt_set_xtol_abs1(opt, 1e-9);
        nlopt_set_xtol_rel(opt, 0.0);
    } else {
        nlopt_set_xtol_rel(opt, 1e-12);
    }
    int used = 0, stages = o->precondition ? 3 : 1;
    for (int stage = 0; stage < stages && used < max_it; ++stage) {
        if (o->precondition) {
            memcpy(w->z0, z, (size_t)nf * sizeof(double));
            evaluate(w, nf, z, NULL, w->Lpre, 3); /* positive definite: I/V + PSD terms */
            if (cholesky(w->Lpre, nf) != 0)
                return cgp_fail(err, CGP_ERR_NOT_POSDEF, "solver: singular Hessian for the SLSQP scaling");
            memset(u, 0, (size_t)nf * sizeof(double));
        } else {
            memcpy(u, z, (size_t)nf * sizeof(double));
        }
        int budget = max_it - used;
        if (stage < stages - 1 && budget > 2 + stage) budget = 2 + stage; /* a step or two, then rescale */
        nlopt_set_maxeval(opt, budget);
        double fmin = 0;
        int e0 = w->n_evals;
        nlopt_result res = nlopt_optimize(opt, u, &fmin);
        used += w->n_evals - e0;
        if (res < 0 && res != NLOPT_ROUNDOFF_LIMITED && res != NLOPT_FORCED_STOP)
            return cgp_fail(err, res == NLOPT_OUT_OF_MEMORY ? CGP_ERR_OUT_OF_MEMORY : CGP_ERR_NO_CONVERGENCE,
                            "solver: nlopt SLSQP failed (nlopt code %d)", (int)res);
        if (o->precondition) {
            memcpy(z, u, (size_t)nf * sizeof(double));
            back_subst(w->Lpre, nf, z);
            for (int k = 0; k < nf; ++k) z[k] += w->z0[k];
        } else {
            memcpy(z, u, (size_t)nf * sizeof(double));
        }
        if (res != NLOPT_MAXEVAL_REACHED) break; /* converged in the first stage */
    }
    *iters += used;
    return CGP_OK;
}

/* ---- nlopt SLSQP with equality constraints (hard mode) ---- */

/* Hard mode runs SLSQP on u = z / L (L the solver's length scale) with the constraints divided by L, so that
 * its merit function and internal tolerances, which mix the unitless objective with constraint values, see
 * the same numbers in any unit. */
static double hard_objective(unsigned n, const double *u, double *grad, void *data) {
    workspace *w = data;
    const double Ls = w->s->L;
    double iv = 1.0 / w->V, L = 0;
    for (unsigned k = 0; k < n; ++k) { /* Eq. 3 */
        double r = u[k] * Ls - w->Uf[k];
        L += 0.5 * r * r * iv;
        if (grad) grad[k] = r * iv * Ls;
    }
    ++w->n_evals;
    return L;
}

static void hard_constraints(unsigned m, double *result, unsigned n, const double *u, double *grad, void *data) {
    workspace *w = data;
    const double Ls = w->s->L;
    double *z = w->zz;
    for (unsigned k = 0; k < n; ++k) z[k] = u[k] * Ls;
    unsigned row = 0;
    if (grad) memset(grad, 0, (size_t)m * n * sizeof(double));
    for (int bi = 0; bi < w->nb; ++bi) {
        const block *B = &w->blocks[bi];
        int nc = B->ncols;
        if (B->kind == BLK_DIAG) {
            for (int q = 0; q < nc; ++q, ++row) {
                result[row] = z[B->cols[q]] + B->b[q];
                if (grad) grad[(size_t)row * n + (size_t)B->cols[q]] = 1.0;
            }
            continue;
        }
        double r[3];
        for (int rr = 0; rr < 3; ++rr) {
            double acc = B->b[rr];
            for (int q = 0; q < nc; ++q) acc += B->A[(size_t)rr * (size_t)nc + (size_t)q] * z[B->cols[q]];
            r[rr] = acc;
        }
        if (B->kind == BLK_LINEAR) {
            for (int rr = 0; rr < 3; ++rr, ++row) {
                result[row] = r[rr];
                if (grad)
                    for (int q = 0; q < nc; ++q) grad[(size_t)row * n + (size_t)B->cols[q]] = B->A[(size_t)rr * (size_t)nc + (size_t)q];
            }
        } else {
            double dist = sqrt(r[0] * r[0] + r[1] * r[1] + r[2] * r[2]);
            result[row] = dist - B->target;
            if (grad && dist > 0)
                for (int q = 0; q < nc; ++q)
                    grad[(size_t)row * n + (size_t)B->cols[q]] =
                        (r[0] * B->A[q] + r[1] * B->A[nc + q] + r[2] * B->A[2 * nc + q]) / dist;
            ++row;
        }
    }
    for (unsigned k = 0; k < m; ++k) result[k] /= Ls; /* dC/du = dC/dz: the gradients stay */
}

static cgp_status solve_hard(workspace *w, double *z, const frame_info *fi, int max_it, int *iters, cgp_error *err) {
    int nf = w->nf;
    unsigned m = 0;
    for (int bi = 0; bi < w->nb; ++bi) m += w->blocks[bi].kind == BLK_DIST ? 1u : (unsigned)w->blocks[bi].nrows;
    nlopt_opt opt = nlopt_create(NLOPT_LD_SLSQP, (unsigned)nf);
    if (opt == NULL) return cgp_fail(err, CGP_ERR_OUT_OF_MEMORY, "solver: nlopt_create failed");
    double tol[CGP_SOLVER_MAX_CONSTRAINTS * 3];
    double *tolp = NULL;
    double *tol_heap = NULL;
    if (m <= CGP_SOLVER_MAX_CONSTRAINTS * 3) {
        tolp = tol;
    } else {
        tol_heap = cgp_alloc_array(&w->s->alloc, m, sizeof(double));
        if (tol_heap == NULL) { nlopt_destroy(opt); return cgp_fail(err, CGP_ERR_OUT_OF_MEMORY, "solver: out of memory"); }
        tolp = tol_heap;
    }
    unsigned row = 0;
    for (int bi = 0; bi < w->nb; ++bi) {
        const block *B = &w->blocks[bi];
        unsigned nr = B->kind == BLK_DIST ? 1u : (unsigned)B->nrows;
        for (unsigned q = 0; q < nr; ++q) tolp[row++] = 1e-3 * fi->tol[B->ci] / w->s->L;
    }
    nlopt_set_min_objective(opt, hard_objective, w);
    nlopt_result res = m ? nlopt_add_equality_mconstraint(opt, m, hard_constraints, w, tolp) : NLOPT_SUCCESS;
    cgp_free(&w->s->alloc, tol_heap);
    if (res < 0) { nlopt_destroy(opt); return cgp_fail(err, CGP_ERR_OUT_OF_MEMORY, "solver: nlopt constraint setup failed"); }
    nlopt_set_maxeval(opt, max_it);
    nlopt_set_ftol_rel(opt, 1e-15);
    nlopt_set_xtol_rel(opt, 1e-12);
    double fmin = 0;
    int e0 = w->n_evals;
    for (int k = 0; k < nf; ++k) z[k] /= w->s->L;
    res = nlopt_optimize(opt, z, &fmin);
    for (int k = 0; k < nf; ++k) z[k] *= w->s->L;
    *iters += w->n_evals - e0;
    nlopt_destroy(opt);
    if (res == NLOPT_OUT_OF_MEMORY) return cgp_fail(err, CGP_ERR_OUT_OF_MEMORY, "solver: nlopt out of memory");
    return CGP_OK; /* feasibility is checked by the caller */
}
#endif /* !CGP_RUNTIME */

/* ---------------------------------------------------------------------------------------------------- */
/* one frame                                                                                            */

/* The report's "met" (the rounds above keep fi.tol): a penalised Keep / Regions constraint cannot reach its
 * 1.6e-10 L tolerance (it keeps ~1 / (1 + 2 w) of the change; beside a marker constraint that pulls on its
 * features it moves them a little even when it asked for no change), which reported 2e-8 mm residuals as
 * "not met on N of M frames". So the verdict holds its features to what a marker constraint is held to,
 * opts.marker_tolerance L (0.01 mm on a 63 mm face: relative to the data's scale). Not with a given
 * tolerance, nor for HARD (equalities). */
static double verdict_tolerance(const cgp_solver *s, const cgp_constraint *k, double tol) {
    const cgp_solver_opts *o = &s->opts;
    if (!is_feature_kind(k->kind) || k->tolerance > 0 || o->method == CGP_SOLVER_HARD) return tol;
    return fmax(tol, o->marker_tolerance * s->L);
}

static cgp_status solve_frame(workspace *w, const cgp_constraints *c, int64_t frame, const double *U, double V,
                              const double *x, double *y, cgp_solve_report *rep, cgp_error *err) {
    const cgp_solver *s = w->s;
    const cgp_solver_opts *o = &s->opts;
    size_t d = s->d;
    memset(rep, 0, sizeof *rep);
    rep->n_constraints = (int)c->n;
    rep->method = CGP_SOLVER_NONE;
    rep->all_met = 1;
    double blend = timeline_blend(c, frame);
    rep->blend = blend;
    for (size_t i = 0; i < c->n; ++i)
        if (c->items[i].kind == CGP_CONSTRAINT_TIMELINE) {
            rep->active[i] = frame < 0 || (frame >= c->items[i].frame_begin && frame < c->items[i].frame_end);
            rep->met[i] = 1;
        }
    if (blend == 0.0) { /* outside every timeline: no edit */
        memcpy(y, x, d * sizeof(double));
        double obj = 0;
        for (size_t j = 0; j < d; ++j) obj += 0.5 * (x[j] - U[j]) * (x[j] - U[j]) / V;
        rep->objective = obj + 0.5 * (double)d * log(V);
        return CGP_OK;
    }
    frame_info fi;
    setup_frame(w, c, frame, U, V, x, 1, &fi);
    int nf = w->nf;
    cgp_solver_method used = o->method;
    if (o->method != CGP_SOLVER_HARD && fi.all_linear && o->closed_form_linear) used = CGP_SOLVER_CLOSED_FORM;
    /* LM and the closed form solve the coupled variables; SLSQP and HARD keep every free variable in nlopt */
    if (used == CGP_SOLVER_LM || used == CGP_SOLVER_CLOSED_FORM) order_coupled_first(w);
    double *z = w->z;
    memcpy(z, w->Uf, (size_t)nf * sizeof(double)); /* warm start from the GP mean */
    init_block_weights(w, c, NULL, &fi);
    int rounds = 0, iters = 0;
    w->n_evals = 0;
    if (w->nb > 0 && nf > 0) {
        rep->method = used;
        for (;;) {
            ++rounds;
            if (used == CGP_SOLVER_CLOSED_FORM) {
                solve_separable(w, z);
                if (w->nn > 0 && solve_closed_form(w, z) < 0)
                    return cgp_fail(err, CGP_ERR_NOT_POSDEF, "solver: frame %lld: singular normal equations", (long long)frame);
                iters += 1;
            } else if (used == CGP_SOLVER_LM) {
                solve_separable(w, z);
                iters += w->nn > 0 ? solve_lm(w, z, o->max_iterations) : 1;
            } else {
#if CGP_RUNTIME
                return cgp_fail(err, CGP_ERR_INTERNAL, "solver: method %d is not in the engine runtime", (int)used);
#else
                if (used == CGP_SOLVER_SLSQP) {
                    CGP_TRY(solve_slsqp(w, z, o->max_iterations, &iters, err));
                } else {
                    CGP_TRY(solve_hard(w, z, &fi, o->max_iterations, &iters, err));
                    break;
                }
#endif
            }
            if (rounds >= o->max_rounds) break;
            /* Eq. 7 weight update for the unmet constraints */
            int changed = 0, all = 1;
            for (int bi = 0; bi < w->nb; ++bi) {
                block *B = &w->blocks[bi];
                double r = block_residual(w, B, z);
                if (r <= fi.tol[B->ci]) continue;
                all = 0;
                double q = (r / fi.scale[B->ci]) * (r / fi.scale[B->ci]);
                double u = c->items[B->ci].weight * o->penalty;
                /* Eq. 7's factor, but no more than the 2 r / tol that brings a residual falling as 1 / w to half
                 * its tolerance: jumping to the cap made the solve stiff (LM at its iteration limit on distances) */
                double g = fmin(eq7_weight(o->penalty, q, o->weight_cap) / o->penalty, 2.0 * r / fi.tol[B->ci]);
                /* rounded up to a power of two: the weights, and so the solution, do not follow the last digits of
                 * a residual (which differ between units by rounding) */
                g = exp2(ceil(log2(g)));
                double wn = fmin(B->w * g, u * o->weight_cap);
                if (wn > B->w) {
                    B->w = wn;
                    changed = 1;
                }
            }
            if (all || !changed) break;
        }
    } else if (w->nb > 0) {
        rep->method = CGP_SOLVER_NONE; /* every feature fixed: nothing left to optimise */
    }
    /* y*: the held features at their reference (x, or x + offset), the rest from the solve */
    for (size_t j = 0; j < d; ++j) y[j] = w->ref[j];
    for (int k = 0; k < nf; ++k) y[w->free_idx[k]] = z[k];
    for (size_t j = 0; j < d; ++j) /* an overflow inside the iterations must not pass as a result */
        if (!isfinite(y[j]))
            return cgp_fail(err, CGP_ERR_NO_CONVERGENCE, "solver: frame %lld: the solve left feature %zu non-finite "
                            "(inputs too large for the weights?)", (long long)frame, j);
    /* report */
    rep->iterations = iters;
    rep->rounds = rounds;
    rep->n_fixed = fi.n_fixed;
    double obj = w->nb > 0 || nf > 0 ? evaluate(w, nf, z, NULL, NULL, 0) : 0.0;
    for (size_t j = 0; j < d; ++j)
        if (w->fixed[j]) obj += 0.5 * (w->ref[j] - U[j]) * (w->ref[j] - U[j]) / V;
    rep->objective = obj + 0.5 * (double)d * log(V);
    for (size_t i = 0; i < c->n; ++i) {
        if (c->items[i].kind == CGP_CONSTRAINT_TIMELINE) continue;
        rep->active[i] = fi.active[i];
        if (!fi.active[i]) continue;
        rep->tolerance[i] = fi.tol[i];
        rep->requested[i] = fi.requested[i];
        if (fi.exact[i]) {
            double acc = 0.0; /* held exactly: what it asked for is the distance of U from the held values */
            for (size_t j = 0; j < d; ++j)
                if (holds_feature(s, &c->items[i], j)) acc += (U[j] - w->ref[j]) * (U[j] - w->ref[j]);
            rep->requested[i] = sqrt(acc);
            rep->exact[i] = 1;
            rep->met[i] = 1;
            continue;
        }
        const block *B = &w->blocks[fi.block_of[i]];
        rep->weight[i] = B->w;
        rep->residual[i] = block_residual(w, B, z);
        rep->tolerance[i] = verdict_tolerance(s, &c->items[i], fi.tol[i]);
        rep->met[i] = rep->residual[i] <= rep->tolerance[i];
        if (!rep->met[i]) rep->all_met = 0;
    }
    if (o->method == CGP_SOLVER_HARD && !rep->all_met) {
        for (size_t i = 0; i < c->n; ++i)
            if (rep->active[i] && !rep->met[i])
                return cgp_fail(err, CGP_ERR_INVALID_ARG,
                                "hard constraints are contradictory or infeasible at frame %lld: constraint %zu (%s) "
                                "keeps residual %g > tolerance %g after SLSQP with equality constraints",
                                (long long)frame, i, kind_name(c->items[i].kind), rep->residual[i], rep->tolerance[i]);
    }
    /* Timeline: blend the edit y* - x */
    if (blend < 1.0)
        for (size_t j = 0; j < d; ++j) y[j] = x[j] + blend * (y[j] - x[j]);
    return CGP_OK;
}

/* ---------------------------------------------------------------------------------------------------- */
/* public entry points                                                                                  */

struct cgp_solver_scratch {
    const cgp_solver *solver;
    workspace w;
};

cgp_status cgp_solver_scratch_create(const cgp_solver *s, cgp_solver_scratch **out, cgp_error *err) {
    CGP_CHECK_NOT_NULL(err, out, "out");
    *out = NULL;
    CGP_CHECK_NOT_NULL(err, s, "solver");
    cgp_solver_scratch *sc = cgp_calloc_array(&s->alloc, 1, sizeof *sc);
    if (sc == NULL) return cgp_fail(err, CGP_ERR_OUT_OF_MEMORY, "cgp_solver_scratch_create: out of memory");
    cgp_status st = ws_init(s, CGP_SOLVER_MAX_CONSTRAINTS, &sc->w, err);
    if (st != CGP_OK) {
        cgp_free(&s->alloc, sc);
        return st;
    }
    sc->solver = s;
    *out = sc;
    cgp_ok(err);
    return CGP_OK;
}

void cgp_solver_scratch_destroy(cgp_solver_scratch *sc) {
    if (sc == NULL) return;
    cgp_allocator a = sc->solver->alloc;
    ws_free(&a, &sc->w);
    cgp_free(&a, sc);
}

static cgp_status solve_checked(const cgp_solver *s, workspace *w, const cgp_constraints *c, int64_t frame,
                                const double *U, double V, const double *x, double *y_out,
                                cgp_solve_report *report_out, cgp_error *err) {
    CGP_CHECK_NOT_NULL(err, c, "constraints");
    CGP_CHECK_NOT_NULL(err, U, "U");
    CGP_CHECK_NOT_NULL(err, x, "x");
    CGP_CHECK_NOT_NULL(err, y_out, "y_out");
    CGP_TRY(check_frame_inputs(s, U, V, x, err));
    CGP_TRY(check_list(s, c, err));
    cgp_solve_report rep;
    /* solve into scratch so that a failure leaves y_out unchanged */
    cgp_status st = solve_frame(w, c, frame, U, V, x, w->ybuf, &rep, err);
    if (st == CGP_OK) {
        memcpy(y_out, w->ybuf, s->d * sizeof(double));
        if (report_out) *report_out = rep;
        cgp_ok(err);
    }
    return st;
}

cgp_status cgp_solver_solve_with(const cgp_solver *s, cgp_solver_scratch *scratch, const cgp_constraints *c,
                                 int64_t frame, const double *U, double V, const double *x, double *y_out,
                                 cgp_solve_report *report_out, cgp_error *err) {
    CGP_CHECK_NOT_NULL(err, s, "solver");
    CGP_CHECK_NOT_NULL(err, scratch, "scratch");
    if (scratch->solver != s)
        return cgp_fail(err, CGP_ERR_INVALID_ARG, "scratch was created for another solver");
    return solve_checked(s, &scratch->w, c, frame, U, V, x, y_out, report_out, err);
}

cgp_status cgp_solver_solve(const cgp_solver *s, const cgp_constraints *c, int64_t frame, const double *U, double V,
                            const double *x, double *y_out, cgp_solve_report *report_out, cgp_error *err) {
    CGP_CHECK_NOT_NULL(err, s, "solver");
    CGP_CHECK_NOT_NULL(err, c, "constraints");
    workspace w;
    CGP_TRY(ws_init(s, c->n, &w, err));
    cgp_status st = solve_checked(s, &w, c, frame, U, V, x, y_out, report_out, err);
    ws_free(&s->alloc, &w);
    return st;
}

/* Frames [f0, f1) of cgp_solver_solve_sequence on the lane's workspace; the lane's lowest failing frame kept. */
typedef struct seq_ctx {
    workspace *ws;
    const cgp_constraints *c;
    const double *U, *V, *X;
    double *Y;
    size_t d;
    cgp_status *fst;
    cgp_error *ferr;
    int64_t *ffirst;
    cgp_solve_report *reports;
    size_t b0; /* the block's first frame */
} seq_ctx;

/* Frames per progress block of cgp_solver_solve_sequence. */
#define SOLVER_PROGRESS_BLOCK 256

static void seq_frames(void *vctx, int t, size_t f0, size_t f1) {
    const seq_ctx *cx = vctx;
    const size_t d = cx->d;
    for (size_t f = cx->b0 + f0; f < cx->b0 + f1; ++f) {
        cgp_solve_report rep;
        cgp_error e;
        cgp_status fs = solve_frame(&cx->ws[t], cx->c, (int64_t)f, cx->U + f * d, cx->V[f], cx->X + f * d,
                                    cx->Y + f * d, &rep, &e);
        cx->fst[f] = fs;
        if (fs != CGP_OK && (cx->ffirst[t] < 0 || (int64_t)f < cx->ffirst[t])) {
            cx->ffirst[t] = (int64_t)f;
            cx->ferr[t] = e;
        }
        if (cx->reports && fs == CGP_OK) cx->reports[f] = rep;
    }
}

cgp_status cgp_solver_set_progress(cgp_solver *s, cgp_progress_fn progress, void *user, cgp_error *err) {
    CGP_CHECK_NOT_NULL(err, s, "solver");
    s->progress = progress;
    s->progress_user = progress ? user : NULL;
    cgp_ok(err);
    return CGP_OK;
}

cgp_status cgp_solver_solve_sequence(const cgp_solver *s, const cgp_constraints *c, size_t frames, const double *U,
                                     const double *V, const double *X, double *Y_out, cgp_solve_report *reports,
                                     int threads, cgp_error *err) {
    CGP_CHECK_NOT_NULL(err, s, "solver");
    CGP_CHECK_NOT_NULL(err, c, "constraints");
    CGP_CHECK_NOT_NULL(err, U, "U");
    CGP_CHECK_NOT_NULL(err, V, "V");
    CGP_CHECK_NOT_NULL(err, X, "X");
    CGP_CHECK_NOT_NULL(err, Y_out, "Y_out");
    if (frames == 0) return cgp_fail(err, CGP_ERR_INVALID_ARG, "frames must be > 0");
    if (threads < 0) return cgp_fail(err, CGP_ERR_INVALID_ARG, "threads = %d must be >= 0", threads);
    size_t d = s->d, n;
    CGP_TRY(cgp_check_mul(frames, d, &n, "U", err));
    if (frames > (size_t)INT64_MAX / 2) return cgp_fail(err, CGP_ERR_INVALID_ARG, "frames = %zu is too large", frames);
    CGP_TRY(cgp_check_finite_rows(U, frames, d, 1, 0, "U", "feature", err));
    CGP_TRY(cgp_check_finite_rows(X, frames, d, 1, 0, "X", "feature", err));
    CGP_TRY(cgp_check_finite(V, frames, "V", err));
    for (size_t f = 0; f < frames; ++f)
        if (!(V[f] > 0)) return cgp_fail(err, CGP_ERR_INVALID_ARG, "V[%zu] = %g must be > 0 (a GP variance)", f, V[f]);
    CGP_TRY(check_list(s, c, err));
    for (size_t i = 0; i < c->n; ++i) {
        const cgp_constraint *k = &c->items[i];
        if (k->frame_end == CGP_FRAME_END && k->frame_begin == 0) continue;
        int64_t end = k->frame_end == CGP_FRAME_END ? (int64_t)frames : k->frame_end;
        if (k->frame_begin >= (int64_t)frames || end > (int64_t)frames)
            return cgp_fail(err, CGP_ERR_INVALID_ARG,
                            "constraint %zu (%s): frames [%lld, %lld) reach outside the sequence [0, %zu)", i,
                            kind_name(k->kind), (long long)k->frame_begin,
                            k->frame_end == CGP_FRAME_END ? (long long)frames : (long long)k->frame_end, frames);
    }
    int nt = cgp_thread_count(threads, frames);
    workspace *ws = cgp_calloc_array(&s->alloc, (size_t)nt, sizeof *ws);
    double *Y = cgp_alloc_array(&s->alloc, n, sizeof(double));
    cgp_status *fst = cgp_calloc_array(&s->alloc, frames, sizeof *fst);
    cgp_error *ferr = cgp_calloc_array(&s->alloc, (size_t)nt, sizeof *ferr);
    int64_t *ffirst = cgp_alloc_array(&s->alloc, (size_t)nt, sizeof *ffirst);
    cgp_status st = CGP_OK;
    int ninit = 0;
    if (!ws || !Y || !fst || !ferr || !ffirst) {
        st = cgp_fail(err, CGP_ERR_OUT_OF_MEMORY, "solve_sequence: out of memory");
    } else {
        for (; ninit < nt; ++ninit) {
            st = ws_init(s, c->n, &ws[ninit], err);
            if (st != CGP_OK) break;
        }
    }
    if (st == CGP_OK) {
        for (int t = 0; t < nt; ++t) ffirst[t] = -1;
        /* blocks of SOLVER_PROGRESS_BLOCK frames with the callback between them (frames are independent: the
         * blocks change no result); the whole sequence at once without a callback */
        const size_t per_block = s->progress ? SOLVER_PROGRESS_BLOCK : frames;
        for (size_t b0 = 0; b0 < frames && st == CGP_OK; b0 += per_block) {
            const size_t nb = frames - b0 < per_block ? frames - b0 : per_block;
            seq_ctx cx = {.ws = ws, .c = c, .U = U, .V = V, .X = X, .Y = Y, .d = d, .fst = fst, .ferr = ferr,
                          .ffirst = ffirst, .reports = reports, .b0 = b0};
            cgp_parallel_chunks(&s->opts.parallel_for, NULL, nt, nb, 8, seq_frames, &cx);
            int64_t worst = -1;
            int wt = -1;
            for (int t = 0; t < nt; ++t)
                if (ffirst[t] >= 0 && (worst < 0 || ffirst[t] < worst)) { worst = ffirst[t]; wt = t; }
            if (wt >= 0) {
                st = ferr[wt].status;
                if (err) *err = ferr[wt];
            } else if (s->progress && s->progress(s->progress_user, (double)(b0 + nb) / (double)frames)) {
                st = cgp_fail(err, CGP_ERR_CANCELLED,
                              "solve_sequence: cancelled by the progress callback after %zu of %zu frames", b0 + nb,
                              frames);
            }
        }
        if (st == CGP_OK) {
            memcpy(Y_out, Y, n * sizeof(double));
            cgp_ok(err);
        }
    }
    if (ws)
        for (int t = 0; t < ninit; ++t) ws_free(&s->alloc, &ws[t]);
    cgp_free(&s->alloc, ws);
    cgp_free(&s->alloc, Y);
    cgp_free(&s->alloc, fst);
    cgp_free(&s->alloc, ferr);
    cgp_free(&s->alloc, ffirst);
    return st;
}

cgp_status cgp_solver_objective(const cgp_solver *s, const cgp_constraints *c, int64_t frame, const double *U, double V,
                                const double *x, const double *weights, const double *y, double *value_out,
                                double *grad_out, cgp_error *err) {
    CGP_CHECK_NOT_NULL(err, s, "solver");
    CGP_CHECK_NOT_NULL(err, c, "constraints");
    CGP_CHECK_NOT_NULL(err, U, "U");
    CGP_CHECK_NOT_NULL(err, x, "x");
    CGP_CHECK_NOT_NULL(err, y, "y");
    CGP_CHECK_NOT_NULL(err, value_out, "value_out");
    CGP_TRY(check_frame_inputs(s, U, V, x, err));
    CGP_TRY(cgp_check_finite(y, s->d, "y", err));
    CGP_TRY(check_list(s, c, err));
    if (weights) {
        CGP_TRY(cgp_check_finite(weights, c->n, "weights", err));
        for (size_t i = 0; i < c->n; ++i)
            if (weights[i] < 0) return cgp_fail(err, CGP_ERR_INVALID_ARG, "weights[%zu] = %g is negative", i, weights[i]);
    }
    workspace w;
    CGP_TRY(ws_init(s, c->n, &w, err));
    frame_info fi;
    setup_frame(&w, c, frame, U, V, x, 0, &fi);
    init_block_weights(&w, c, weights, &fi);
    double L = evaluate(&w, w.nf, y, grad_out ? w.g : NULL, NULL, 0); /* nothing fixed: z = y */
    *value_out = L + 0.5 * (double)s->d * log(V);
    if (grad_out) memcpy(grad_out, w.g, s->d * sizeof(double));
    ws_free(&s->alloc, &w);
    cgp_ok(err);
    return CGP_OK;
}
