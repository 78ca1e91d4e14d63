/* Region-based PCA + ICA face model (paper section 3.2): per-region mean, PCA basis and FastICA mixing,
 * physically scaled features, affine decode with a constant Jacobian, augmentation, labels, save/load. */
#include "region_model.h"
#include "ica.h"

#include <float.h>
#include <string.h>

#define CHUNK 128 /* frames per BLAS call in the fit */

typedef struct region {
    size_t m, n, k, k_fit;  /* markers, coordinates (3m), components, of which fitted */
    int64_t *idx;           /* m marker indices */
    double *mean;           /* n */
    double *P;              /* n x k row-major, orthonormal columns */
    double *B;              /* n x k row-major, decode matrix (unit-norm columns) */
    double *U;              /* k x n row-major, encode matrix (pinv of B) */
    double total_var, explained;
    int iters, converged;
} region;

struct cgp_region_model {
    cgp_allocator alloc;
    size_t M, R, d;
    int64_t *marker_regions; /* M */
    size_t *offset;          /* R + 1 feature offsets */
    region *reg;             /* R */
    int32_t *labels;         /* d */
    double *scores;          /* d */
    char *meta;
    size_t meta_size;
    cgp_parallel_for pf;     /* opts.parallel_for of the fit (zero when read from a file) */
};

/* ---------------------------------------------------------------------------------------------- */
/* allocation helpers                                                                             */
/* ---------------------------------------------------------------------------------------------- */

static void region_free(const cgp_allocator *a, region *g) {
    cgp_free(a, g->idx);
    cgp_free(a, g->mean);
    cgp_free(a, g->P);
    cgp_free(a, g->B);
    cgp_free(a, g->U);
    memset(g, 0, sizeof *g);
}

/* Allocates the arrays of a region with m markers and k components (idx and mean included). */
static int region_alloc(const cgp_allocator *a, region *g, size_t m, size_t k) {
    g->m = m;
    g->n = 3 * m;
    g->k = k;
    g->idx = cgp_alloc_array(a, m, sizeof(int64_t));
    g->mean = cgp_calloc_array(a, g->n, sizeof(double));
    g->P = cgp_calloc_array(a, g->n * k, sizeof(double));
    g->B = cgp_calloc_array(a, g->n * k, sizeof(double));
    g->U = cgp_calloc_array(a, g->n * k, sizeof(double));
    return g->idx && g->mean && g->P && g->B && g->U;
}

void cgp_region_model_destroy(cgp_region_model *model) {
    if (!model) return;
    cgp_allocator a = model->alloc;
    if (model->reg)
        for (size_t r = 0; r < model->R; ++r) region_free(&a, &model->reg[r]);
    cgp_free(&a, model->reg);
    cgp_free(&a, model->marker_regions);
    cgp_free(&a, model->offset);
    cgp_free(&a, model->labels);
    cgp_free(&a, model->scores);
    cgp_free(&a, model->meta);
    cgp_free(&a, model);
}

/* A model shell with M markers and R regions (regions zeroed, labels not yet allocated). */
static cgp_region_model *model_new(const cgp_allocator *alloc, size_t M, size_t R) {
    cgp_allocator a = cgp_allocator_or_default(alloc);
    cgp_region_model *m = cgp_alloc(&a, sizeof *m);
    if (!m) return NULL;
    memset(m, 0, sizeof *m);
    m->alloc = a;
    m->M = M;
    m->R = R;
    m->marker_regions = cgp_alloc_array(&a, M, sizeof(int64_t));
    m->offset = cgp_calloc_array(&a, R + 1, sizeof(size_t));
    m->reg = cgp_calloc_array(&a, R, sizeof(region));
    if (!m->marker_regions || !m->offset || !m->reg) {
        cgp_region_model_destroy(m);
        return NULL;
    }
    return m;
}

/* Recomputes offsets and d from the regions and allocates labels/scores (zeroed). */
static int model_finish_layout(cgp_region_model *m) {
    size_t off = 0;
    for (size_t r = 0; r < m->R; ++r) {
        m->offset[r] = off;
        off += m->reg[r].k;
    }
    m->offset[m->R] = off;
    m->d = off;
    cgp_free(&m->alloc, m->labels);
    cgp_free(&m->alloc, m->scores);
    m->labels = cgp_calloc_array(&m->alloc, off, sizeof(int32_t));
    m->scores = cgp_calloc_array(&m->alloc, off, sizeof(double));
    return m->labels && m->scores;
}

#if !CGP_RUNTIME /* fitting and augmenting (LAPACK): authoring library only */
/* Flips column j of the n x k matrices so the largest-magnitude entry of B's column is positive; the
 * matching row of U flips too. */
static void canonical_sign(double *B, double *U, double *P_or_null, size_t n, size_t k, size_t j) {
    size_t best = 0;
    for (size_t i = 1; i < n; ++i)
        if (fabs(B[i * k + j]) > fabs(B[best * k + j])) best = i;
    if (B[best * k + j] < 0) {
        for (size_t i = 0; i < n; ++i) {
            B[i * k + j] = -B[i * k + j];
            U[j * n + i] = -U[j * n + i];
            if (P_or_null) P_or_null[i * k + j] = -P_or_null[i * k + j];
        }
    }
}

#endif /* !CGP_RUNTIME */

/* ---------------------------------------------------------------------------------------------- */
/* opts, validation                                                                               */
/* ---------------------------------------------------------------------------------------------- */

cgp_region_model_opts cgp_region_model_opts_default(void) {
    cgp_region_model_opts o;
    memset(&o, 0, sizeof o);
    o.guard = CGP_OPTS_GUARD;
    o.variance = 0.95;
    o.components = NULL;
    o.seed = 0;
    o.ica_algorithm = CGP_ICA_SYMMETRIC_LOGCOSH;
    o.ica_max_iter = 200;
    o.ica_tol = 1e-4;
    o.static_tol = 1e-6;
    o.threads = 0;
    return o;
}

static cgp_status check_model(const cgp_region_model *m, cgp_error *err) {
    CGP_CHECK_NOT_NULL(err, m, "model");
    return CGP_OK;
}

#if !CGP_RUNTIME /* fitting and augmenting (LAPACK): authoring library only */
/* ---------------------------------------------------------------------------------------------- */
/* fit                                                                                            */
/* ---------------------------------------------------------------------------------------------- */

/* The fit in named steps (section 3.2): per region, PCA of the centred markers (pca_region), whitened PCA
 * coordinates Z (whiten_region), FastICA of Z over regions in parallel (ica_regions), then the physically
 * scaled decode / encode matrices B, U ordered by energy (assemble_region). Scratch comes from two blocks:
 * fit_scratch (sizes known from the layout) before the PCA, ica_scratch (sizes from the chosen k_r) after. */

typedef struct fit_scratch {
    double *X;          /* n_frames x nmax: one region's centred coordinates */
    double *C;          /* nmax x nmax: its covariance, then eigenvectors (LAPACK, column-major) */
    double *ev;         /* nmax eigenvalues, ascending */
    double *work;       /* dsyevd workspace */
    int *iwork;
    int lwork, liwork;
    double *lam;        /* region r's k_r PCA variances at lam + 3 * (markers before r) */
    double *Pfull;      /* region r's PCA basis, column-major n_r x k_r, at Pfull + sum of earlier n_q^2 */
    int64_t *idx;       /* nmax / 3: one region's marker indices, and */
    double *mean;       /* nmax: its mean, until the region's own arrays exist */
    size_t *count;      /* markers per region */
    size_t *lam_at, *P_at; /* offsets into lam and Pfull per region */
    void *block;
} fit_scratch;

typedef struct ica_scratch {
    double **Z, **Wm;   /* per region: whitened coordinates (F x k_r) and unmixing matrix (k_r x k_r) */
    double *scr_all;    /* FastICA scratch of every region, laid out up front (no allocation on workers) */
    size_t *scr_at;
    double *nrm;        /* assemble: the components' energies and order (max k_r each) */
    size_t *ord;
    void *block;
} ica_scratch;

/* Carves `count` items of `size` bytes (aligned for doubles) from *at; NULL-safe for the sizing pass. */
static void *carve(unsigned char *base, size_t *at, size_t count, size_t size) {
    size_t off = (*at + 15) & ~(size_t)15;
    *at = off + count * size;
    return base ? base + off : NULL;
}

static cgp_status check_fit_args(const double *markers, size_t n_frames, size_t n_markers,
                                 const int64_t *marker_regions, size_t n_regions, const cgp_region_model_opts *o,
                                 cgp_error *err) {
    CGP_CHECK_NOT_NULL(err, markers, "markers");
    CGP_CHECK_NOT_NULL(err, marker_regions, "marker_regions");
    CGP_TRY(cgp_check_guard(o->guard, "opts", err));
    if (n_frames < 2)
        return cgp_fail(err, CGP_ERR_INVALID_ARG, "markers: need at least 2 frames to fit, got %zu", n_frames);
    if (n_markers == 0) return cgp_fail(err, CGP_ERR_INVALID_ARG, "markers: need at least 1 marker");
    if (n_regions == 0) return cgp_fail(err, CGP_ERR_INVALID_ARG, "n_regions must be >= 1");
    if (n_regions > n_markers)
        return cgp_fail(err, CGP_ERR_INVALID_ARG, "n_regions = %zu exceeds the %zu markers", n_regions,
                        n_markers);
    if (!(o->variance > 0 && o->variance <= 1))
        return cgp_fail(err, CGP_ERR_INVALID_ARG, "opts.variance = %g must be in (0, 1]", o->variance);
    if (o->ica_algorithm != CGP_ICA_SYMMETRIC_LOGCOSH)
        return cgp_fail(err, CGP_ERR_INVALID_ARG, "opts.ica_algorithm = %d is unknown", o->ica_algorithm);
    if (o->ica_max_iter < 1)
        return cgp_fail(err, CGP_ERR_INVALID_ARG, "opts.ica_max_iter = %d must be >= 1", o->ica_max_iter);
    if (!(o->ica_tol > 0) || !isfinite(o->ica_tol))
        return cgp_fail(err, CGP_ERR_INVALID_ARG, "opts.ica_tol = %g must be positive and finite", o->ica_tol);
    if (!(o->static_tol >= 0) || !isfinite(o->static_tol))
        return cgp_fail(err, CGP_ERR_INVALID_ARG, "opts.static_tol = %g must be >= 0 and finite", o->static_tol);
    size_t total;
    CGP_TRY(cgp_check_mul(n_frames, n_markers, &total, "markers", err));
    CGP_TRY(cgp_check_mul(total, 3, &total, "markers", err));
    CGP_TRY(cgp_check_indices(marker_regions, n_markers, (int64_t)n_regions, "marker_regions", err));
    return cgp_check_finite_rows(markers, n_frames, n_markers, 3, 0, "markers", "marker", err);
}

/* Every region has markers, and opts.components (if given) asks for no more than a region can have. */
static cgp_status check_region_counts(const size_t *count, size_t n_frames, size_t n_regions,
                                      const int64_t *components, cgp_error *err) {
    for (size_t r = 0; r < n_regions; ++r)
        if (count[r] == 0)
            return cgp_fail(err, CGP_ERR_INVALID_ARG, "region %zu has no markers (marker_regions never names it)",
                            r);
    if (components)
        for (size_t r = 0; r < n_regions; ++r) {
            int64_t k = components[r];
            const char *why = NULL;
            size_t lim = 0;
            if (k < -1) why = "must be >= 0 or -1 (by variance)";
            else if (k > (int64_t)(3 * count[r])) why = "exceeds 3 x the region's markers", lim = 3 * count[r];
            else if (k > (int64_t)(n_frames - 1)) why = "exceeds the frames - 1", lim = n_frames - 1;
            if (why)
                return cgp_fail(err, CGP_ERR_INVALID_ARG, "opts.components[%zu] = %lld %s (%zu)", r, (long long)k,
                                why, lim);
        }
    return CGP_OK;
}

/* Face size for the static test: RMS distance of the first frame's markers from their centroid. */
static double first_frame_size(const double *markers, size_t n_markers) {
    double cen[3] = {0, 0, 0}, s = 0;
    for (size_t i = 0; i < n_markers; ++i)
        for (int c = 0; c < 3; ++c) cen[c] += markers[3 * i + c] / (double)n_markers;
    for (size_t i = 0; i < n_markers; ++i)
        for (int c = 0; c < 3; ++c) s += (markers[3 * i + c] - cen[c]) * (markers[3 * i + c] - cen[c]);
    return sqrt(s / (double)n_markers);
}

/* One block for the PCA stage: LAPACK's workspace query first, then everything carved from one allocation. */
static int fit_scratch_alloc(const cgp_allocator *A, const int64_t *marker_regions, size_t n_frames,
                             size_t n_markers, size_t n_regions, fit_scratch *ws) {
    memset(ws, 0, sizeof *ws);
    size_t *count = cgp_calloc_array(A, n_regions, sizeof(size_t)); /* sizes the block: its own allocation */
    if (!count) return 0;
    for (size_t i = 0; i < n_markers; ++i) count[marker_regions[i]]++;
    size_t nmax = 0, sum_n2 = 0;
    for (size_t r = 0; r < n_regions; ++r) {
        nmax = count[r] * 3 > nmax ? count[r] * 3 : nmax;
        sum_n2 += 9 * count[r] * count[r];
    }
    int nn = (int)nmax, lwork = -1, liwork = -1, info = 0, iw = 0;
    double wq = 0, dummy = 0;
    dsyevd_("V", "U", &nn, &dummy, &nn, &dummy, &wq, &lwork, &iw, &liwork, &info, 1, 1);
    ws->lwork = (int)wq + 1;
    ws->liwork = iw + 1;
    unsigned char *base = NULL;
    for (int pass = 0; pass < 2; ++pass) { /* sizing, then carving */
        size_t at = 0;
        ws->X = carve(base, &at, n_frames * nmax, sizeof(double));
        ws->C = carve(base, &at, nmax * nmax, sizeof(double));
        ws->ev = carve(base, &at, nmax, sizeof(double));
        ws->work = carve(base, &at, (size_t)ws->lwork, sizeof(double));
        ws->lam = carve(base, &at, 3 * n_markers, sizeof(double));
        ws->Pfull = carve(base, &at, sum_n2, sizeof(double));
        ws->idx = carve(base, &at, nmax / 3, sizeof(int64_t));
        ws->mean = carve(base, &at, nmax, sizeof(double));
        ws->lam_at = carve(base, &at, n_regions, sizeof(size_t));
        ws->P_at = carve(base, &at, n_regions, sizeof(size_t));
        ws->iwork = carve(base, &at, (size_t)ws->liwork, sizeof(int));
        if (pass == 0) {
            base = cgp_alloc(A, at);
            if (!base) {
                cgp_free(A, count);
                return 0;
            }
        }
    }
    ws->block = base;
    ws->count = count;
    for (size_t r = 0, l = 0, p = 0; r < n_regions; ++r) {
        ws->lam_at[r] = l;
        ws->P_at[r] = p;
        l += 3 * count[r];
        p += 9 * count[r] * count[r];
    }
    return 1;
}

static void fit_scratch_free(const cgp_allocator *A, fit_scratch *ws) {
    cgp_free(A, ws->block);
    cgp_free(A, ws->count);
    memset(ws, 0, sizeof *ws);
}

/* Region g's centred coordinates into X (n_frames x n), copying runs of consecutive markers (a layout's
 * regions usually are one or a few runs). mean: computed into it when compute_mean, else subtracted. */
static void gather_region(const double *markers, size_t n_frames, size_t n_markers, const int64_t *idx, size_t mr,
                          double *mean, int compute_mean, double *X) {
    size_t n = 3 * mr;
    if (compute_mean) memset(mean, 0, n * sizeof(double));
    for (size_t t = 0; t < n_frames; ++t) {
        const double *src = markers + t * n_markers * 3;
        double *dst = X + t * n;
        for (size_t i = 0; i < mr;) {
            size_t j = i + 1;
            while (j < mr && idx[j] == idx[j - 1] + 1) ++j;
            memcpy(dst + 3 * i, src + 3 * (size_t)idx[i], 3 * (j - i) * sizeof(double));
            i = j;
        }
        if (compute_mean)
            for (size_t i = 0; i < n; ++i) mean[i] += dst[i];
    }
    if (compute_mean)
        for (size_t i = 0; i < n; ++i) mean[i] /= (double)n_frames;
    for (size_t t = 0; t < n_frames; ++t)
        for (size_t i = 0; i < n; ++i) X[t * n + i] -= mean[i];
}

/* PCA of region r: its markers' covariance and eigen-decomposition, the component count k_r (opts.components,
 * else the share opts.variance of the variance; 0 for a static region), the region's arrays (model-owned) with
 * idx and mean, and its PCA variances and basis (deterministic signs) into the scratch. */
static cgp_status pca_region(cgp_region_model *m, size_t r, const double *markers, size_t n_frames,
                             const cgp_region_model_opts *o, double face_size, fit_scratch *ws, cgp_error *err) {
    const cgp_allocator *A = &m->alloc;
    region *g = &m->reg[r];
    size_t mr = ws->count[r], n = 3 * mr;
    /* the region's arrays need k, known only after the eigen-decomposition: idx and mean wait in the scratch */
    int64_t *idx = ws->idx;
    double *mean = ws->mean;
    for (size_t i = 0, j = 0; i < m->M; ++i)
        if ((size_t)m->marker_regions[i] == r) idx[j++] = (int64_t)i;
    double *X = ws->X, *C = ws->C, *ev = ws->ev;
    gather_region(markers, n_frames, m->M, idx, mr, mean, 1, X);
    /* covariance (column-major n x n, upper): C = X^T X / F with X viewed as n x F column-major, in chunks of
     * CHUNK frames: small calls keep OpenBLAS single-threaded (its threads fight the ICA threads and cost more
     * than they save at these sizes); the chunking is fixed, so results do not depend on any thread count. */
    int ni = (int)n, info = 0;
    double alpha = 1.0 / (double)n_frames;
    for (size_t t0 = 0; t0 < n_frames; t0 += CHUNK) {
        int kc = (int)(n_frames - t0 < CHUNK ? n_frames - t0 : CHUNK);
        double beta = t0 == 0 ? 0.0 : 1.0;
        dsyrk_("U", "N", &ni, &kc, &alpha, X + t0 * n, &ni, &beta, C, &ni, 1, 1);
    }
    double tv = 0;
    for (size_t i = 0; i < n; ++i) tv += C[i * n + i];
    dsyevd_("V", "U", &ni, C, &ni, ev, ws->work, &ws->lwork, ws->iwork, &ws->liwork, &info, 1, 1);
    if (info != 0)
        return cgp_fail(err, CGP_ERR_NO_CONVERGENCE, "PCA of region %zu: dsyevd failed (info %d)", r, info);
    /* eigenvalues descending: index i <-> ev[n-1-i] */
    double lmax = fmax(ev[n - 1], 0.0);
    size_t rank = 0;
    for (size_t i = 0; i < n; ++i)
        if (ev[n - 1 - i] > 1e-12 * lmax && ev[n - 1 - i] > 0) rank++;
    int is_static = sqrt(fmax(tv, 0.0) / (double)mr) <= o->static_tol * face_size || rank == 0;
    size_t k = 0;
    int64_t fixed = o->components ? o->components[r] : -1;
    if (is_static) {
        k = 0;
    } else if (fixed >= 0) {
        k = (size_t)fixed;
        if (k > rank)
            return cgp_fail(err, CGP_ERR_INVALID_ARG,
                            "opts.components[%zu] = %zu, but region %zu moves in only %zu independent directions "
                            "in the training frames",
                            r, k, r, rank);
    } else {
        double tot = 0, cum = 0;
        for (size_t i = 0; i < rank; ++i) tot += ev[n - 1 - i];
        while (k < rank) {
            cum += ev[n - 1 - k];
            ++k;
            if (cum >= o->variance * tot * (1 - 1e-12)) break;
        }
    }
    if (!region_alloc(A, g, mr, k)) return cgp_fail(err, CGP_ERR_OUT_OF_MEMORY, "region model fit: out of memory");
    memcpy(g->idx, idx, mr * sizeof(int64_t));
    memcpy(g->mean, mean, n * sizeof(double));
    g->k_fit = k;
    g->total_var = fmax(tv, 0.0);
    double kept = 0;
    for (size_t i = 0; i < k; ++i) kept += fmax(ev[n - 1 - i], 0.0);
    g->explained = tv > 0 && !is_static ? fmin(1.0, kept / tv) : 1.0;
    g->converged = 1;
    double *lam = ws->lam + ws->lam_at[r], *Pfull = ws->Pfull + ws->P_at[r]; /* column-major n x k */
    for (size_t j = 0; j < k; ++j) {
        lam[j] = ev[n - 1 - j];
        const double *v = C + (n - 1 - j) * n;
        /* deterministic eigenvector sign: largest-magnitude entry positive */
        size_t best = 0;
        for (size_t i = 1; i < n; ++i)
            if (fabs(v[i]) > fabs(v[best])) best = i;
        double sg = v[best] < 0 ? -1.0 : 1.0;
        for (size_t i = 0; i < n; ++i) Pfull[j * n + i] = sg * v[i];
    }
    return CGP_OK;
}

/* One block for the ICA and assembly stages, sized by the k_r the PCA chose. */
static int ica_scratch_alloc(const cgp_region_model *m, size_t n_frames, ica_scratch *is) {
    memset(is, 0, sizeof *is);
    size_t R = m->R, kmax = 0;
    unsigned char *base = NULL;
    for (int pass = 0; pass < 2; ++pass) {
        size_t at = 0, scr = 0;
        is->Z = carve(base, &at, R, sizeof(double *));
        is->Wm = carve(base, &at, R, sizeof(double *));
        is->scr_at = carve(base, &at, R, sizeof(size_t));
        for (size_t r = 0; r < R; ++r) {
            size_t k = m->reg[r].k;
            kmax = k > kmax ? k : kmax;
            double *Z = carve(base, &at, n_frames * k, sizeof(double));
            double *W = carve(base, &at, k * k, sizeof(double));
            if (base) {
                is->Z[r] = k ? Z : NULL;
                is->Wm[r] = k ? W : NULL;
                is->scr_at[r] = scr;
            }
            scr += CGP_FASTICA_SCRATCH(k) + 8;
        }
        is->scr_all = carve(base, &at, scr, sizeof(double));
        is->nrm = carve(base, &at, kmax, sizeof(double));
        is->ord = carve(base, &at, kmax, sizeof(size_t));
        if (pass == 0 && !(base = cgp_alloc(&m->alloc, at))) return 0;
    }
    is->block = base;
    return 1;
}

/* Z_r (k x F column-major) = P^T X of region r's centred coordinates (gathered again: same bits as the PCA's),
 * rows whitened by 1 / sqrt(lambda). */
static void whiten_region(const cgp_region_model *m, size_t r, const double *markers, size_t n_frames,
                          fit_scratch *ws, ica_scratch *is) {
    const region *g = &m->reg[r];
    size_t k = g->k, n = g->n;
    if (k == 0) return;
    double *X = ws->X, *Z = is->Z[r];
    const double *lam = ws->lam + ws->lam_at[r], *Pfull = ws->Pfull + ws->P_at[r];
    gather_region(markers, n_frames, m->M, g->idx, g->m, g->mean, 0, X);
    int ki = (int)k, ni = (int)n;
    double one = 1.0, zero = 0.0;
    for (size_t t0 = 0; t0 < n_frames; t0 += CHUNK) {
        int fc = (int)(n_frames - t0 < CHUNK ? n_frames - t0 : CHUNK);
        dgemm_("T", "N", &ki, &fc, &ni, &one, Pfull, &ni, X + t0 * n, &ni, &zero, Z + t0 * k, &ki, 1, 1);
    }
    for (size_t j = 0; j < k; ++j) {
        double isl = 1.0 / sqrt(lam[j]);
        for (size_t t = 0; t < n_frames; ++t) Z[t * k + j] *= isl;
    }
}

/* FastICA of regions [r0, r1) (section 3.2): regions are independent, scratch laid out per region up front. */
typedef struct ica_ctx {
    cgp_region_model *m;
    const ica_scratch *is;
    size_t n_frames;
    uint64_t seed;
    int max_iter;
    double tol;
} ica_ctx;

static void ica_regions(void *vctx, int lane, size_t r0, size_t r1) {
    const ica_ctx *cx = vctx;
    for (size_t r = r0; r < r1; ++r) {
        region *g = &cx->m->reg[r];
        size_t k = g->k;
        if (k == 0) continue;
        uint64_t seed = cx->seed ^ (0xD1B54A32D192ED03ull * (uint64_t)(r + 1));
        cgp_fastica(cx->is->Z[r], cx->n_frames, k, seed, cx->max_iter, cx->tol, cx->is->Wm[r],
                    cx->is->scr_all + cx->is->scr_at[r], &g->iters, &g->converged);
    }
}

static void ica_all_regions(cgp_region_model *m, size_t n_frames, const cgp_region_model_opts *o,
                            const ica_scratch *is) {
    /* Threads only pay off for big problems: waking a second thread on a loaded machine costs milliseconds,
     * more than the whole ICA of a 5000-frame, 90-marker face (about 1e6 work units). */
    double ica_work = 0;
    for (size_t r = 0; r < m->R; ++r) ica_work += (double)n_frames * (double)(m->reg[r].k * m->reg[r].k);
    int nth = ica_work < 4e6 ? 1 : cgp_thread_count(o->threads, m->R);
    ica_ctx cx = {.m = m, .is = is, .n_frames = n_frames, .seed = o->seed, .max_iter = o->ica_max_iter,
                  .tol = o->ica_tol};
    cgp_parallel_chunks(&m->pf, NULL, nth, m->R, 1, ica_regions, &cx);
}

/* B, U, P of region r (section 3.2): physical scale, components ordered by energy, canonical sign. */
static void assemble_region(cgp_region_model *m, size_t r, const fit_scratch *ws, const ica_scratch *is) {
    region *g = &m->reg[r];
    size_t k = g->k, n = g->n;
    if (k == 0) return;
    const double *W = is->Wm[r], *l = ws->lam + ws->lam_at[r], *Pc = ws->Pfull + ws->P_at[r];
    double *nrm = is->nrm;
    size_t *ord = is->ord;
    for (size_t j = 0; j < k; ++j) {
        double s = 0;
        for (size_t i = 0; i < k; ++i) s += l[i] * W[j * k + i] * W[j * k + i];
        nrm[j] = sqrt(s);
        ord[j] = j;
    }
    for (size_t a = 1; a < k; ++a) { /* insertion sort by decreasing energy (stable) */
        size_t v = ord[a], b = a;
        while (b > 0 && nrm[ord[b - 1]] < nrm[v]) {
            ord[b] = ord[b - 1];
            --b;
        }
        ord[b] = v;
    }
    for (size_t jj = 0; jj < k; ++jj) {
        size_t j = ord[jj];
        for (size_t i = 0; i < n; ++i) {
            double b = 0, u = 0;
            for (size_t q = 0; q < k; ++q) {
                double p = Pc[q * n + i];
                b += p * sqrt(l[q]) * W[j * k + q];
                u += W[j * k + q] / sqrt(l[q]) * p;
            }
            g->B[i * k + jj] = b / nrm[j];
            g->U[jj * n + i] = u * nrm[j];
        }
        canonical_sign(g->B, g->U, NULL, n, k, jj);
    }
    for (size_t i = 0; i < n; ++i)
        for (size_t q = 0; q < k; ++q) g->P[i * k + q] = Pc[q * n + i];
}

/* The fit's progress callback (opts.progress) after a stage; CGP_ERR_CANCELLED when it asks to stop. */
static cgp_status fit_progress(const cgp_region_model_opts *o, double fraction, const char *stage,
                               size_t region_index, cgp_error *err) {
    if (!o->progress || !o->progress(o->progress_user, fraction)) return CGP_OK;
    if (region_index != SIZE_MAX)
        return cgp_fail(err, CGP_ERR_CANCELLED, "region model fit: cancelled by the progress callback after %s %zu",
                        stage, region_index);
    return cgp_fail(err, CGP_ERR_CANCELLED, "region model fit: cancelled by the progress callback after %s", stage);
}

cgp_status cgp_region_model_fit(const double *markers, size_t n_frames, size_t n_markers,
                                const int64_t *marker_regions, size_t n_regions,
                                const cgp_region_model_opts *opts, cgp_region_model **out, cgp_error *err) {
    CGP_CHECK_NOT_NULL(err, out, "out");
    *out = NULL;
    cgp_region_model_opts o = opts ? *opts : cgp_region_model_opts_default();
    CGP_TRY(check_fit_args(markers, n_frames, n_markers, marker_regions, n_regions, &o, err));
    cgp_region_model *m = model_new(o.allocator, n_markers, n_regions);
    if (!m) return cgp_fail(err, CGP_ERR_OUT_OF_MEMORY, "region model: out of memory");
    m->pf = o.parallel_for;
    const cgp_allocator *A = &m->alloc;
    memcpy(m->marker_regions, marker_regions, n_markers * sizeof(int64_t));
    fit_scratch ws;
    ica_scratch is;
    memset(&is, 0, sizeof is);
    cgp_status st = CGP_OK;
    if (!fit_scratch_alloc(A, marker_regions, n_frames, n_markers, n_regions, &ws)) {
        cgp_region_model_destroy(m);
        return cgp_fail(err, CGP_ERR_OUT_OF_MEMORY, "region model fit: out of memory");
    }
    st = check_region_counts(ws.count, n_frames, n_regions, o.components, err);
    double face_size = first_frame_size(markers, n_markers);
    /* progress by stages: the PCA of each region, the ICA of all regions, the assembly (n_regions + 2) */
    const double stages = (double)n_regions + 2.0;
    for (size_t r = 0; st == CGP_OK && r < n_regions; ++r) {
        st = pca_region(m, r, markers, n_frames, &o, face_size, &ws, err);
        if (st == CGP_OK) st = fit_progress(&o, (double)(r + 1) / stages, "the PCA of region", r, err);
    }
    if (st == CGP_OK && !ica_scratch_alloc(m, n_frames, &is))
        st = cgp_fail(err, CGP_ERR_OUT_OF_MEMORY, "region model fit: out of memory");
    if (st == CGP_OK) {
        for (size_t r = 0; r < n_regions; ++r) whiten_region(m, r, markers, n_frames, &ws, &is);
        ica_all_regions(m, n_frames, &o, &is);
        st = fit_progress(&o, (stages - 1.0) / stages, "the ICA of all regions", SIZE_MAX, err);
    }
    if (st == CGP_OK) {
        for (size_t r = 0; r < n_regions; ++r) assemble_region(m, r, &ws, &is);
        if (!model_finish_layout(m)) st = cgp_fail(err, CGP_ERR_OUT_OF_MEMORY, "region model fit: out of memory");
        else st = fit_progress(&o, 1.0, "the assembly", SIZE_MAX, err);
    }
    cgp_free(A, is.block);
    fit_scratch_free(A, &ws);
    if (st != CGP_OK) {
        cgp_region_model_destroy(m);
        return st;
    }
    *out = m;
    cgp_ok(err);
    return CGP_OK;
}

#endif /* !CGP_RUNTIME */

/* ---------------------------------------------------------------------------------------------- */
/* queries                                                                                        */
/* ---------------------------------------------------------------------------------------------- */

cgp_status cgp_region_model_shape(const cgp_region_model *model, size_t *n_markers, size_t *n_regions,
                                  size_t *n_features, cgp_error *err) {
    CGP_TRY(check_model(model, err));
    if (n_markers) *n_markers = model->M;
    if (n_regions) *n_regions = model->R;
    if (n_features) *n_features = model->d;
    cgp_ok(err);
    return CGP_OK;
}

/* The face size of the mean face: RMS distance of the region means' markers from their centroid (two passes,
 * on coordinates divided by the largest, so that no square overflows). */
cgp_status cgp_region_model_length_scale(const cgp_region_model *model, double *length_scale, cgp_error *err) {
    CGP_TRY(check_model(model, err));
    CGP_CHECK_NOT_NULL(err, length_scale, "length_scale");
    double cen[3] = {0, 0, 0}, mx = 0.0, acc = 0.0, var = 0.0;
    for (size_t r = 0; r < model->R; ++r)
        for (size_t i = 0; i < model->reg[r].n; ++i) mx = fmax(mx, fabs(model->reg[r].mean[i]));
    for (size_t r = 0; r < model->R; ++r) {
        const region *g = &model->reg[r];
        for (size_t i = 0; i < g->m; ++i)
            for (int c = 0; c < 3; ++c) cen[c] += mx > 0 ? g->mean[3 * i + (size_t)c] / mx : 0.0;
        var += g->total_var;
    }
    for (int c = 0; c < 3; ++c) cen[c] /= (double)model->M;
    for (size_t r = 0; r < model->R && mx > 0; ++r) {
        const region *g = &model->reg[r];
        for (size_t i = 0; i < g->m; ++i)
            for (int c = 0; c < 3; ++c) {
                double t = g->mean[3 * i + (size_t)c] / mx - cen[c];
                acc += t * t;
            }
    }
    double L = mx * sqrt(acc / (double)model->M);
    /* a face of one marker (or coincident ones) has no size: fall back on the RMS motion, then on 1 */
    if (!(L > 0) || !isfinite(L)) L = sqrt(var / (double)model->M);
    *length_scale = L > 0 && isfinite(L) ? L : 1.0;
    cgp_ok(err);
    return CGP_OK;
}

cgp_status cgp_region_model_region(const cgp_region_model *model, size_t r, cgp_region_info *info,
                                   cgp_error *err) {
    CGP_TRY(check_model(model, err));
    CGP_CHECK_NOT_NULL(err, info, "info");
    if (r >= model->R)
        return cgp_fail(err, CGP_ERR_INVALID_ARG, "region %zu is outside [0, %zu)", r, model->R);
    const region *g = &model->reg[r];
    info->n_markers = g->m;
    info->n_components = g->k;
    info->n_fitted = g->k_fit;
    info->feature_offset = model->offset[r];
    info->total_variance = g->total_var;
    info->explained_variance = g->explained;
    info->ica_iterations = g->iters;
    info->ica_converged = g->converged;
    cgp_ok(err);
    return CGP_OK;
}

cgp_status cgp_region_model_regions(const cgp_region_model *model, int64_t *marker_regions, size_t n_markers,
                                    int64_t *feature_regions, size_t n_features, cgp_error *err) {
    CGP_TRY(check_model(model, err));
    if (marker_regions) {
        if (n_markers != model->M)
            return cgp_fail(err, CGP_ERR_INVALID_ARG, "marker_regions: the model has %zu markers, got room for %zu",
                            model->M, n_markers);
        memcpy(marker_regions, model->marker_regions, model->M * sizeof(int64_t));
    }
    if (feature_regions) {
        if (n_features != model->d)
            return cgp_fail(err, CGP_ERR_INVALID_ARG,
                            "feature_regions: the model has %zu features, got room for %zu", model->d, n_features);
        for (size_t r = 0; r < model->R; ++r)
            for (size_t j = model->offset[r]; j < model->offset[r + 1]; ++j) feature_regions[j] = (int64_t)r;
    }
    cgp_ok(err);
    return CGP_OK;
}

/* ---------------------------------------------------------------------------------------------- */
/* encode / decode                                                                                */
/* ---------------------------------------------------------------------------------------------- */

static void encode_frame(const cgp_region_model *m, const double *x, double *y) {
    for (size_t r = 0; r < m->R; ++r) {
        const region *g = &m->reg[r];
        double *yr = y + m->offset[r];
        size_t k = g->k, n = g->n;
        for (size_t j = 0; j < k; ++j) yr[j] = 0;
        for (size_t i = 0; i < g->m; ++i) {
            const double *xi = x + 3 * (size_t)g->idx[i];
            double d0 = xi[0] - g->mean[3 * i], d1 = xi[1] - g->mean[3 * i + 1], d2 = xi[2] - g->mean[3 * i + 2];
            for (size_t j = 0; j < k; ++j) {
                const double *u = g->U + j * n + 3 * i;
                yr[j] += u[0] * d0 + u[1] * d1 + u[2] * d2;
            }
        }
    }
}

static void decode_frame(const cgp_region_model *m, const double *y, double *x) {
    for (size_t r = 0; r < m->R; ++r) {
        const region *g = &m->reg[r];
        const double *yr = y + m->offset[r];
        size_t k = g->k;
        for (size_t i = 0; i < g->n; ++i) {
            double s = g->mean[i];
            const double *b = g->B + i * k;
            for (size_t j = 0; j < k; ++j) s += b[j] * yr[j];
            x[3 * (size_t)g->idx[i / 3] + i % 3] = s;
        }
    }
}

/* Frames [t0, t1) of encode / decode (each frame independent). */
typedef struct code_ctx {
    const cgp_region_model *model;
    const double *in;
    double *out;
    size_t in_stride, out_stride;
} code_ctx;

static void encode_frames(void *vctx, int lane, size_t t0, size_t t1) {
    const code_ctx *cx = vctx;
    for (size_t t = t0; t < t1; ++t) encode_frame(cx->model, cx->in + t * cx->in_stride, cx->out + t * cx->out_stride);
}

static void decode_frames(void *vctx, int lane, size_t t0, size_t t1) {
    const code_ctx *cx = vctx;
    for (size_t t = t0; t < t1; ++t) decode_frame(cx->model, cx->in + t * cx->in_stride, cx->out + t * cx->out_stride);
}

/* Finite inputs near the double range (1e308) can overflow the projections: an output holding Inf or NaN is
 * refused (CGP_ERR_NONFINITE), never returned as CGP_OK. */
static cgp_status check_coded(const double *out, size_t n_frames, size_t per, const char *call, const char *what,
                              cgp_error *err) {
    for (size_t i = 0; i < n_frames * per; ++i)
        if (!isfinite(out[i]))
            return cgp_fail(err, CGP_ERR_NONFINITE, "%s: frame %zu overflows double precision (%s %zu is %s)", call,
                            i / per, what, i % per, isnan(out[i]) ? "NaN" : "Inf");
    return CGP_OK;
}

cgp_status cgp_region_model_encode(const cgp_region_model *model, const double *markers, size_t n_frames,
                                   size_t n_markers, double *features, int threads, cgp_error *err) {
    CGP_TRY(check_model(model, err));
    if (n_frames == 0) {
        cgp_ok(err);
        return CGP_OK;
    }
    CGP_CHECK_NOT_NULL(err, markers, "markers");
    CGP_CHECK_NOT_NULL(err, features, "features");
    if (n_markers != model->M)
        return cgp_fail(err, CGP_ERR_INVALID_ARG, "markers: the model has %zu markers, got %zu", model->M,
                        n_markers);
    size_t total;
    CGP_TRY(cgp_check_mul(n_frames, 3 * n_markers, &total, "markers", err));
    CGP_TRY(cgp_check_finite_rows(markers, n_frames, n_markers, 3, 0, "markers", "marker", err));
    size_t M3 = 3 * model->M, d = model->d;
    if (n_frames == 1) {
        encode_frame(model, markers, features);
    } else {
        int nth = cgp_thread_count(threads, n_frames / 64 + 1);
        code_ctx cx = {.model = model, .in = markers, .out = features, .in_stride = M3, .out_stride = d};
        cgp_parallel_chunks(&model->pf, NULL, nth, n_frames, 64, encode_frames, &cx);
    }
    CGP_TRY(check_coded(features, n_frames, d, "encode", "feature", err));
    cgp_ok(err);
    return CGP_OK;
}

cgp_status cgp_region_model_decode(const cgp_region_model *model, const double *features, size_t n_frames,
                                   size_t n_features, double *markers, int threads, cgp_error *err) {
    CGP_TRY(check_model(model, err));
    if (n_frames == 0) {
        cgp_ok(err);
        return CGP_OK;
    }
    CGP_CHECK_NOT_NULL(err, features, "features");
    CGP_CHECK_NOT_NULL(err, markers, "markers");
    if (n_features != model->d)
        return cgp_fail(err, CGP_ERR_INVALID_ARG, "features: the model has %zu features, got %zu", model->d,
                        n_features);
    size_t total;
    CGP_TRY(cgp_check_mul(n_frames, n_features, &total, "features", err));
    CGP_TRY(cgp_check_finite_rows(features, n_frames, n_features, 1, 0, "features", "feature", err));
    size_t M3 = 3 * model->M, d = model->d;
    if (n_frames == 1) {
        decode_frame(model, features, markers);
    } else {
        int nth = cgp_thread_count(threads, n_frames / 64 + 1);
        code_ctx cx = {.model = model, .in = features, .out = markers, .in_stride = d, .out_stride = M3};
        cgp_parallel_chunks(&model->pf, NULL, nth, n_frames, 64, decode_frames, &cx);
    }
    CGP_TRY(check_coded(markers, n_frames, M3, "decode", "coordinate", err));
    cgp_ok(err);
    return CGP_OK;
}

cgp_status cgp_region_model_decode_jacobian(const cgp_region_model *model, double *jacobian, double *offset,
                                            cgp_error *err) {
    CGP_TRY(check_model(model, err));
    size_t d = model->d;
    if (jacobian) memset(jacobian, 0, 3 * model->M * d * sizeof(double));
    for (size_t r = 0; r < model->R; ++r) {
        const region *g = &model->reg[r];
        for (size_t i = 0; i < g->n; ++i) {
            size_t row = 3 * (size_t)g->idx[i / 3] + i % 3;
            if (offset) offset[row] = g->mean[i];
            if (jacobian)
                for (size_t j = 0; j < g->k; ++j) jacobian[row * d + model->offset[r] + j] = g->B[i * g->k + j];
        }
    }
    cgp_ok(err);
    return CGP_OK;
}

#if !CGP_RUNTIME /* fitting and augmenting (LAPACK): authoring library only */
/* ---------------------------------------------------------------------------------------------- */
/* augment                                                                                        */
/* ---------------------------------------------------------------------------------------------- */

cgp_status cgp_region_model_augment(cgp_region_model *model, const double *frames, size_t n_frames,
                                    size_t n_markers, double threshold, int64_t *added_per_region,
                                    cgp_error *err) {
    CGP_TRY(check_model(model, err));
    CGP_CHECK_NOT_NULL(err, frames, "frames");
    if (n_frames == 0) return cgp_fail(err, CGP_ERR_INVALID_ARG, "frames: need at least 1 frame");
    if (n_markers != model->M)
        return cgp_fail(err, CGP_ERR_INVALID_ARG, "frames: the model has %zu markers, got %zu", model->M,
                        n_markers);
    if (!(threshold >= 0) || !isfinite(threshold))
        return cgp_fail(err, CGP_ERR_INVALID_ARG, "threshold = %g must be >= 0 and finite", threshold);
    size_t total;
    CGP_TRY(cgp_check_mul(n_frames, 3 * n_markers, &total, "frames", err));
    CGP_TRY(cgp_check_finite_rows(frames, n_frames, n_markers, 3, 0, "frames", "marker", err));
    cgp_allocator *A = &model->alloc;
    size_t R = model->R;
    region *nr = cgp_calloc_array(A, R, sizeof(region));
    size_t nmax = 0;
    for (size_t r = 0; r < R; ++r) nmax = model->reg[r].n > nmax ? model->reg[r].n : nmax;
    double *Res = cgp_alloc_array(A, n_frames * nmax, sizeof(double));
    double *C = cgp_alloc_array(A, nmax * nmax, sizeof(double));
    double *w = cgp_alloc_array(A, nmax, sizeof(double));
    double *newdir = cgp_alloc_array(A, nmax * nmax, sizeof(double));
    double *work = NULL;
    int *iwork = NULL;
    int lwork = -1, liwork = -1;
    cgp_status st = CGP_ERR_OUT_OF_MEMORY;
    {
        int nn = (int)nmax, info = 0, iw = 0;
        double wq = 0;
        dsyevd_("V", "U", &nn, C ? C : &wq, &nn, w ? w : &wq, &wq, &lwork, &iw, &liwork, &info, 1, 1);
        lwork = (int)wq + 1;
        liwork = iw + 1;
        work = cgp_alloc_array(A, (size_t)lwork, sizeof(double));
        iwork = cgp_alloc_array(A, (size_t)liwork, sizeof(int));
    }
    int32_t *lab = NULL;
    double *sco = NULL;
    size_t *noff = cgp_alloc_array(A, R + 1, sizeof(size_t));
    if (!nr || !Res || !C || !w || !newdir || !noff || !work || !iwork) goto oom;
    for (size_t r = 0; r < R; ++r) {
        const region *g = &model->reg[r];
        size_t n = g->n, k = g->k;
        /* residuals outside span(P) */
        for (size_t t = 0; t < n_frames; ++t) {
            double *res = Res + t * n;
            for (size_t i = 0; i < n; ++i)
                res[i] = frames[(t * model->M + (size_t)g->idx[i / 3]) * 3 + i % 3] - g->mean[i];
            for (int pass = 0; pass < 2; ++pass)
                for (size_t j = 0; j < k; ++j) {
                    double s = 0;
                    for (size_t i = 0; i < n; ++i) s += g->P[i * k + j] * res[i];
                    for (size_t i = 0; i < n; ++i) res[i] -= s * g->P[i * k + j];
                }
        }
        /* C = Res^T Res (n x n): its eigenvectors are the residual's principal directions */
        for (size_t a = 0; a < n; ++a)
            for (size_t b = a; b < n; ++b) {
                double s = 0;
                for (size_t t = 0; t < n_frames; ++t) s += Res[t * n + a] * Res[t * n + b];
                C[a * n + b] = C[b * n + a] = s;
            }
        int ni = (int)n, info = 0;
        dsyevd_("V", "U", &ni, C, &ni, w, work, &lwork, iwork, &liwork, &info, 1, 1);
        if (info != 0) {
            st = cgp_fail(err, CGP_ERR_NO_CONVERGENCE, "augment: eigen-decomposition of region %zu failed", r);
            goto fail;
        }
        size_t added = 0;
        double wmax = n ? fmax(w[n - 1], 0.0) : 0.0;
        /* eigenvectors in decreasing order; keep those along which some frame's residual exceeds threshold */
        for (size_t q = n; q-- > 0 && k + added < n;) {
            if (!(w[q] > 1e-24 * wmax) || w[q] <= 0) break;
            double *v = newdir + added * n;
            memcpy(v, C + q * n, n * sizeof(double));
            double amp = 0;
            for (size_t t = 0; t < n_frames; ++t) {
                double s = 0;
                for (size_t i = 0; i < n; ++i) s += Res[t * n + i] * v[i];
                amp = fmax(amp, fabs(s));
            }
            if (!(amp > threshold)) continue;
            for (int pass = 0; pass < 2; ++pass) {
                for (size_t j = 0; j < k; ++j) {
                    double s = 0;
                    for (size_t i = 0; i < n; ++i) s += g->P[i * k + j] * v[i];
                    for (size_t i = 0; i < n; ++i) v[i] -= s * g->P[i * k + j];
                }
                for (size_t j = 0; j < added; ++j) {
                    const double *u = newdir + j * n;
                    double s = 0;
                    for (size_t i = 0; i < n; ++i) s += u[i] * v[i];
                    for (size_t i = 0; i < n; ++i) v[i] -= s * u[i];
                }
            }
            double nv = 0;
            for (size_t i = 0; i < n; ++i) nv += v[i] * v[i];
            nv = sqrt(nv);
            if (nv < 0.5) continue; /* numerically inside the span already */
            for (size_t i = 0; i < n; ++i) v[i] /= nv;
            ++added;
        }
        region *h = &nr[r];
        if (!region_alloc(A, h, g->m, k + added)) goto oom;
        size_t k2 = k + added;
        memcpy(h->idx, g->idx, g->m * sizeof(int64_t));
        memcpy(h->mean, g->mean, n * sizeof(double));
        for (size_t i = 0; i < n; ++i) {
            for (size_t j = 0; j < k; ++j) {
                h->P[i * k2 + j] = g->P[i * k + j];
                h->B[i * k2 + j] = g->B[i * k + j];
            }
            for (size_t j = 0; j < added; ++j) h->P[i * k2 + k + j] = h->B[i * k2 + k + j] = newdir[j * n + i];
        }
        for (size_t j = 0; j < k; ++j) memcpy(h->U + j * n, g->U + j * n, n * sizeof(double));
        for (size_t j = 0; j < added; ++j) memcpy(h->U + (k + j) * n, newdir + j * n, n * sizeof(double));
        for (size_t j = k; j < k2; ++j) canonical_sign(h->B, h->U, h->P, n, k2, j);
        h->k_fit = g->k_fit;
        h->total_var = g->total_var;
        h->explained = g->explained;
        h->iters = g->iters;
        h->converged = g->converged;
    }
    /* new offsets, labels and scores (existing entries carried over) */
    {
        size_t off = 0;
        for (size_t r = 0; r < R; ++r) {
            noff[r] = off;
            off += nr[r].k;
        }
        noff[R] = off;
        lab = cgp_calloc_array(A, off, sizeof(int32_t));
        sco = cgp_calloc_array(A, off, sizeof(double));
        if (!lab || !sco) goto oom;
        for (size_t r = 0; r < R; ++r)
            for (size_t j = 0; j < model->reg[r].k; ++j) {
                lab[noff[r] + j] = model->labels[model->offset[r] + j];
                sco[noff[r] + j] = model->scores[model->offset[r] + j];
            }
        /* commit */
        for (size_t r = 0; r < R; ++r) {
            if (added_per_region) added_per_region[r] = (int64_t)(nr[r].k - model->reg[r].k);
            region_free(A, &model->reg[r]);
            model->reg[r] = nr[r];
        }
        memcpy(model->offset, noff, (R + 1) * sizeof(size_t));
        model->d = off;
        cgp_free(A, model->labels);
        cgp_free(A, model->scores);
        model->labels = lab;
        model->scores = sco;
    }
    cgp_free(A, nr);
    cgp_free(A, Res), cgp_free(A, C), cgp_free(A, w), cgp_free(A, newdir), cgp_free(A, noff);
    cgp_free(A, work), cgp_free(A, iwork);
    cgp_ok(err);
    return CGP_OK;
oom:
    st = cgp_fail(err, CGP_ERR_OUT_OF_MEMORY, "region model augment: out of memory");
fail:
    if (nr)
        for (size_t r = 0; r < R; ++r) region_free(A, &nr[r]);
    cgp_free(A, nr);
    cgp_free(A, Res), cgp_free(A, C), cgp_free(A, w), cgp_free(A, newdir), cgp_free(A, noff);
    cgp_free(A, work), cgp_free(A, iwork);
    cgp_free(A, lab), cgp_free(A, sco);
    return st;
}

#endif /* !CGP_RUNTIME */

/* ---------------------------------------------------------------------------------------------- */
/* labels, metadata                                                                               */
/* ---------------------------------------------------------------------------------------------- */

cgp_status cgp_region_model_labels(const cgp_region_model *model, int32_t *labels, double *scores,
                                   size_t n_features, cgp_error *err) {
    CGP_TRY(check_model(model, err));
    if ((labels || scores) && n_features != model->d)
        return cgp_fail(err, CGP_ERR_INVALID_ARG, "labels: the model has %zu features, got %zu", model->d,
                        n_features);
    if (labels) memcpy(labels, model->labels, model->d * sizeof(int32_t));
    if (scores) memcpy(scores, model->scores, model->d * sizeof(double));
    cgp_ok(err);
    return CGP_OK;
}

cgp_status cgp_region_model_set_labels(cgp_region_model *model, const int32_t *labels, const double *scores,
                                       size_t n_features, cgp_error *err) {
    CGP_TRY(check_model(model, err));
    if ((labels || scores) && n_features != model->d)
        return cgp_fail(err, CGP_ERR_INVALID_ARG, "labels: the model has %zu features, got %zu", model->d,
                        n_features);
    if (labels)
        for (size_t j = 0; j < model->d; ++j)
            if (labels[j] != CGP_LABEL_EXPRESSION && labels[j] != CGP_LABEL_SPEECH)
                return cgp_fail(err, CGP_ERR_INVALID_ARG, "labels[%zu] = %d is neither CGP_LABEL_EXPRESSION (0) "
                                "nor CGP_LABEL_SPEECH (1)", j, (int)labels[j]);
    if (scores) CGP_TRY(cgp_check_finite(scores, model->d, "scores", err));
    if (labels) memcpy(model->labels, labels, model->d * sizeof(int32_t));
    if (scores) memcpy(model->scores, scores, model->d * sizeof(double));
    cgp_ok(err);
    return CGP_OK;
}

cgp_status cgp_region_model_set_metadata(cgp_region_model *model, const char *data, size_t size,
                                         cgp_error *err) {
    CGP_TRY(check_model(model, err));
    if (size > 0) CGP_CHECK_NOT_NULL(err, data, "data");
    if (size > ((size_t)1 << 30)) return cgp_fail(err, CGP_ERR_INVALID_ARG, "metadata: %zu bytes is too big", size);
    char *copy = cgp_alloc(&model->alloc, size + 1);
    if (!copy) return cgp_fail(err, CGP_ERR_OUT_OF_MEMORY, "metadata: out of memory");
    if (size) memcpy(copy, data, size);
    copy[size] = '\0';
    cgp_free(&model->alloc, model->meta);
    model->meta = copy;
    model->meta_size = size;
    cgp_ok(err);
    return CGP_OK;
}

cgp_status cgp_region_model_metadata(const cgp_region_model *model, const char **data, size_t *size,
                                     cgp_error *err) {
    CGP_TRY(check_model(model, err));
    CGP_CHECK_NOT_NULL(err, data, "data");
    CGP_CHECK_NOT_NULL(err, size, "size");
    *data = model->meta ? model->meta : "";
    *size = model->meta_size;
    cgp_ok(err);
    return CGP_OK;
}

/* ---------------------------------------------------------------------------------------------- */
/* serialisation                                                                                  */
/* ---------------------------------------------------------------------------------------------- */

/* Section RMOD v1: u64 M, u64 R, i64 marker_regions[M]; per region: u64 k, u64 k_fit, f64 total_var,
 * f64 explained, i64 iters, i64 converged, f64 mean[n], P[n k], B[n k], U[k n]; u64 d, i32 labels[d],
 * f64 scores[d]; u64 meta_size, bytes. Region marker lists follow from marker_regions. */
void cgp_region_model_write(const cgp_region_model *m, cgp_writer *w) {
    cgp_write_u64(w, m->M);
    cgp_write_u64(w, m->R);
    cgp_write_i64s(w, m->marker_regions, m->M);
    for (size_t r = 0; r < m->R; ++r) {
        const region *g = &m->reg[r];
        cgp_write_u64(w, g->k);
        cgp_write_u64(w, g->k_fit);
        cgp_write_f64(w, g->total_var);
        cgp_write_f64(w, g->explained);
        cgp_write_i64(w, g->iters);
        cgp_write_i64(w, g->converged);
        cgp_write_f64s(w, g->mean, g->n);
        cgp_write_f64s(w, g->P, g->n * g->k);
        cgp_write_f64s(w, g->B, g->n * g->k);
        cgp_write_f64s(w, g->U, g->n * g->k);
    }
    cgp_write_u64(w, m->d);
    cgp_write_i32s(w, m->labels, m->d);
    cgp_write_f64s(w, m->scores, m->d);
    cgp_write_u64(w, m->meta_size);
    if (m->meta_size) cgp_write_bytes(w, m->meta, m->meta_size);
}

static int all_finite(const double *x, size_t n) {
    for (size_t i = 0; i < n; ++i)
        if (!isfinite(x[i])) return 0;
    return 1;
}

CGP_COLD
cgp_status cgp_region_model_read(cgp_reader *rd, uint32_t version, const cgp_allocator *allocator,
                                 cgp_region_model **out, cgp_error *err) {
    CGP_CHECK_NOT_NULL(err, out, "out");
    *out = NULL;
    if (version > CGP_REGION_MODEL_VERSION)
        return cgp_fail(err, CGP_ERR_UNSUPPORTED_VERSION,
                        "%s has version %u, newer than this libcgp reads (%u): upgrade libcgp", rd->what,
                        (unsigned)version, (unsigned)CGP_REGION_MODEL_VERSION);
    if (version == 0) return cgp_fail(err, CGP_ERR_BAD_FORMAT, "%s has version 0", rd->what);
    size_t M = cgp_read_count(rd, (uint64_t)1 << 32, sizeof(int64_t));
    size_t R = cgp_read_count(rd, M, 0);
    CGP_TRY(cgp_reader_status(rd, err));
    if (M == 0 || R == 0) return cgp_fail(err, CGP_ERR_BAD_FORMAT, "%s: no markers or no regions", rd->what);
    cgp_region_model *m = model_new(allocator, M, R);
    if (!m) return cgp_fail(err, CGP_ERR_OUT_OF_MEMORY, "region model load: out of memory");
    cgp_allocator *A = &m->alloc;
    const char *bad = NULL;
    cgp_read_i64s(rd, m->marker_regions, M);
    size_t *count = cgp_calloc_array(A, R, sizeof(size_t));
    if (!count) goto oom;
    if (!rd->failed)
        for (size_t i = 0; i < M && !bad; ++i) {
            if (m->marker_regions[i] < 0 || m->marker_regions[i] >= (int64_t)R) bad = "a marker region is out of range";
            else count[m->marker_regions[i]]++;
        }
    for (size_t r = 0; r < R && !bad && !rd->failed; ++r) {
        region *g = &m->reg[r];
        if (count[r] == 0) {
            bad = "a region has no markers";
            break;
        }
        size_t n = 3 * count[r];
        size_t k = cgp_read_count(rd, n, 0);
        size_t kf = cgp_read_count(rd, k, 0);
        if (rd->failed) break;
        if (k > 0 && n > (rd->size - rd->pos) / sizeof(double) / 3 / k) { /* P, B, U must fit in what is left */
            rd->failed = 1;
            break;
        }
        if (!region_alloc(A, g, count[r], k)) goto oom;
        g->k_fit = kf;
        for (size_t i = 0, j = 0; i < M; ++i)
            if ((size_t)m->marker_regions[i] == r) g->idx[j++] = (int64_t)i;
        g->total_var = cgp_read_f64(rd);
        g->explained = cgp_read_f64(rd);
        g->iters = (int)cgp_read_i64(rd);
        g->converged = (int)cgp_read_i64(rd);
        cgp_read_f64s(rd, g->mean, n);
        cgp_read_f64s(rd, g->P, n * k);
        cgp_read_f64s(rd, g->B, n * k);
        cgp_read_f64s(rd, g->U, n * k);
        if (!rd->failed && (!all_finite(g->mean, n) || !all_finite(g->P, n * k) || !all_finite(g->B, n * k) ||
                            !all_finite(g->U, n * k) || !isfinite(g->total_var) || !isfinite(g->explained)))
            bad = "non-finite model values";
    }
    if (!bad && !rd->failed) {
        if (!model_finish_layout(m)) goto oom;
        size_t d = cgp_read_count(rd, m->d, 0);
        if (!rd->failed && d != m->d) bad = "the feature count does not match the regions";
        cgp_read_i32s(rd, m->labels, m->d);
        cgp_read_f64s(rd, m->scores, m->d);
        for (size_t j = 0; j < m->d && !bad && !rd->failed; ++j)
            if ((m->labels[j] != 0 && m->labels[j] != 1) || !isfinite(m->scores[j])) bad = "a bad label or score";
        size_t ms = cgp_read_count(rd, (uint64_t)1 << 30, 1);
        if (!rd->failed && !bad) {
            m->meta = cgp_alloc(A, ms + 1);
            if (!m->meta) goto oom;
            cgp_read_bytes(rd, m->meta, ms);
            m->meta[ms] = '\0';
            m->meta_size = ms;
        }
    }
    cgp_free(A, count);
    count = NULL;
    if (bad) {
        cgp_region_model_destroy(m);
        return cgp_fail(err, CGP_ERR_BAD_FORMAT, "%s is damaged: %s", rd->what, bad);
    }
    cgp_status st = cgp_reader_status(rd, err);
    if (st != CGP_OK) {
        cgp_region_model_destroy(m);
        return st;
    }
    *out = m;
    return CGP_OK;
oom:
    cgp_free(A, count);
    cgp_region_model_destroy(m);
    return cgp_fail(err, CGP_ERR_OUT_OF_MEMORY, "region model load: out of memory");
}

/* A region model file's bytes into a new model: container, section RMOD, every check of the reader. */
static cgp_status load_model_bytes(const unsigned char *buf, size_t size, const char *what,
                                   const cgp_allocator *allocator, cgp_region_model **out, cgp_error *err) {
    cgp_section sec[CGP_MAX_SECTIONS];
    size_t ns = 0;
    CGP_TRY(cgp_container_parse(buf, size, CGP_REGION_MODEL_KIND, sec, CGP_MAX_SECTIONS, &ns, err));
    const cgp_section *s = cgp_find_section(sec, ns, CGP_REGION_MODEL_TAG);
    if (!s) return cgp_fail(err, CGP_ERR_BAD_FORMAT, "%s: no region model section 'RMOD'", what);
    cgp_reader r;
    cgp_reader_init(&r, s->data, s->size, "region model section RMOD");
    CGP_TRY(cgp_region_model_read(&r, s->version, allocator, out, err));
    cgp_status st = cgp_reader_finish(&r, err);
    if (st != CGP_OK) {
        cgp_region_model_destroy(*out);
        *out = NULL;
    }
    return st;
}

/* The bytes must load back (every check of the loader) before the file is published. */
static cgp_status verify_model(const void *obj, const unsigned char *data, size_t size, cgp_error *err) {
    const cgp_region_model *m = obj;
    cgp_region_model *back = NULL;
    cgp_error sub;
    if (load_model_bytes(data, size, "region model", &m->alloc, &back, &sub) != CGP_OK)
        return cgp_fail(err, CGP_ERR_INTERNAL, "region model: the written file does not load back (%s)", sub.msg);
    cgp_region_model_destroy(back);
    return CGP_OK;
}

cgp_status cgp_region_model_save(const cgp_region_model *model, const char *path, cgp_error *err) {
    CGP_TRY(check_model(model, err));
    CGP_CHECK_NOT_NULL(err, path, "path");
    cgp_writer w;
    cgp_writer_init(&w, &model->alloc);
    cgp_region_model_write(model, &w);
    cgp_status st = cgp_writer_status(&w, err);
    if (st == CGP_OK) {
        cgp_section s = {CGP_REGION_MODEL_TAG, CGP_REGION_MODEL_VERSION, w.data, w.size};
        st = cgp_container_save(&model->alloc, CGP_REGION_MODEL_KIND, &s, 1, verify_model, model, path, NULL, NULL,
                                err);
    }
    cgp_writer_free(&w);
    if (st == CGP_OK) cgp_ok(err);
    return st;
}

cgp_status cgp_region_model_load(const char *path, const cgp_allocator *allocator, cgp_region_model **out,
                                 cgp_error *err) {
    CGP_CHECK_NOT_NULL(err, out, "out");
    *out = NULL;
    CGP_CHECK_NOT_NULL(err, path, "path");
    unsigned char *buf = NULL;
    size_t size = 0;
    CGP_TRY(cgp_read_file(path, allocator, &buf, &size, err));
    cgp_status st = load_model_bytes(buf, size, path, allocator, out, err);
    cgp_free(allocator, buf);
    if (st == CGP_OK) cgp_ok(err);
    return st;
}

cgp_status cgp_region_model_copy(const cgp_region_model *model, cgp_region_model **out, cgp_error *err) {
    CGP_CHECK_NOT_NULL(err, out, "out");
    *out = NULL;
    CGP_TRY(check_model(model, err));
    cgp_writer w;
    cgp_writer_init(&w, &model->alloc);
    cgp_region_model_write(model, &w);
    cgp_status st = cgp_writer_status(&w, err);
    if (st == CGP_OK) {
        cgp_reader r;
        cgp_reader_init(&r, w.data, w.size, "region model copy");
        st = cgp_region_model_read(&r, CGP_REGION_MODEL_VERSION, &model->alloc, out, err);
    }
    cgp_writer_free(&w);
    if (st == CGP_OK) cgp_ok(err);
    return st;
}
