/* Small dense linear algebra in portable C, shared by libcgp and the engine runtime (libcgp_runtime), so
 * that both give the same bits and the runtime needs no LAPACK: the 3 x 3 SVD, the similarity / rigid fit
 * (Umeyama) built on it, and (authoring library only) the cyclic Jacobi eigen-decomposition. */
#include "internal.h"

#include <string.h>

#define SVD3_MAX_SWEEPS 32

static double col_dot(const double *A, int p, int q) {
    return A[p] * A[q] + A[3 + p] * A[3 + q] + A[6 + p] * A[6 + q];
}

static void rotate_cols(double *A, int p, int q, double c, double s) {
    for (int r = 0; r < 3; ++r) {
        double ap = A[3 * r + p], aq = A[3 * r + q];
        A[3 * r + p] = c * ap - s * aq;
        A[3 * r + q] = s * ap + c * aq;
    }
}

static void swap_cols(double *A, int p, int q) {
    for (int r = 0; r < 3; ++r) {
        double t = A[3 * r + p];
        A[3 * r + p] = A[3 * r + q];
        A[3 * r + q] = t;
    }
}

/* One-sided Jacobi (Hestenes): rotate pairs of columns of W = A V until they are orthogonal; then
 * S_i = |W_i| and U_i = W_i / S_i. Columns of a rank-deficient A whose singular value is negligible are
 * completed to an orthonormal U (the similarity fit needs a rotation even for coplanar points). */
void cgp_svd3(const double *A, double *U, double *S, double *V) {
    double W[9];
    memcpy(W, A, sizeof W);
    for (int i = 0; i < 9; ++i) V[i] = (i % 4 == 0) ? 1.0 : 0.0;
    for (int sweep = 0; sweep < SVD3_MAX_SWEEPS; ++sweep) {
        int rotated = 0;
        for (int p = 0; p < 2; ++p)
            for (int q = p + 1; q < 3; ++q) {
                double alpha = col_dot(W, p, p), beta = col_dot(W, q, q), gamma = col_dot(W, p, q);
                if (!(fabs(gamma) > 1e-15 * sqrt(alpha * beta)) || gamma == 0.0) continue;
                double zeta = (beta - alpha) / (2.0 * gamma);
                double t = (zeta >= 0 ? 1.0 : -1.0) / (fabs(zeta) + sqrt(1.0 + zeta * zeta));
                double c = 1.0 / sqrt(1.0 + t * t), s = c * t;
                rotate_cols(W, p, q, c, s);
                rotate_cols(V, p, q, c, s);
                rotated = 1;
            }
        if (!rotated) break;
    }
    for (int i = 0; i < 3; ++i) S[i] = sqrt(col_dot(W, i, i));
    /* descending singular values (the similarity fit flips the smallest) */
    for (int i = 0; i < 2; ++i)
        for (int j = 0; j < 2 - i; ++j)
            if (S[j] < S[j + 1]) {
                double t = S[j];
                S[j] = S[j + 1];
                S[j + 1] = t;
                swap_cols(W, j, j + 1);
                swap_cols(V, j, j + 1);
            }
    /* below this a singular value is rounding noise of a rank-deficient A: its U column is completed */
    const double tiny = S[0] > 0 ? 1e-14 * S[0] : 0.0;
    for (int i = 0; i < 3; ++i) {
        if (S[i] > tiny && S[i] > 0) {
            for (int r = 0; r < 3; ++r) U[3 * r + i] = W[3 * r + i] / S[i];
            continue;
        }
        if (i == 2) { /* u2 = u0 x u1 */
            U[2] = U[3] * U[7] - U[6] * U[4];
            U[5] = U[6] * U[1] - U[0] * U[7];
            U[8] = U[0] * U[4] - U[3] * U[1];
            S[2] = 0.0;
            continue;
        }
        /* i = 0 (A = 0) or 1: the coordinate axis least aligned with the columns so far, orthogonalised */
        int best = 0;
        double best_len = -1;
        for (int axis = 0; axis < 3; ++axis) {
            double e[3] = {0, 0, 0};
            e[axis] = 1.0;
            for (int k = 0; k < i; ++k) {
                double d = U[3 * axis + k];
                for (int r = 0; r < 3; ++r) e[r] -= d * U[3 * r + k];
            }
            double len = sqrt(e[0] * e[0] + e[1] * e[1] + e[2] * e[2]);
            if (len > best_len) best_len = len, best = axis;
        }
        double e[3] = {0, 0, 0};
        e[best] = 1.0;
        for (int k = 0; k < i; ++k) {
            double d = U[3 * best + k];
            for (int r = 0; r < 3; ++r) e[r] -= d * U[3 * r + k];
        }
        for (int r = 0; r < 3; ++r) U[3 * r + i] = e[r] / best_len;
        S[i] = 0.0;
    }
}

/* ---- the similarity and rigid fits (Umeyama 1991; editor.c's retargeting, cgp.h's public calls) ---- */

static double det3(const double *A) { /* row-major */
    return A[0] * (A[4] * A[8] - A[5] * A[7]) - A[1] * (A[3] * A[8] - A[5] * A[6]) +
           A[2] * (A[3] * A[7] - A[4] * A[6]);
}

/* Umeyama's fit of dst ~ s R src + t; with_scale 0 fixes s = 1 (the rigid fit, Kabsch's: the rotation is the
 * same, only s and t differ). `who` names the caller in messages. */
static cgp_status procrustes_fit(size_t n, const double *src, const double *dst, int with_scale, double *rotation,
                                 double *scale, double *translation, const char *who, cgp_error *err) {
    CGP_CHECK_NOT_NULL(err, src, "src");
    CGP_CHECK_NOT_NULL(err, dst, "dst");
    CGP_CHECK_NOT_NULL(err, rotation, "rotation");
    CGP_CHECK_NOT_NULL(err, translation, "translation");
    if (n < 3) return cgp_fail(err, CGP_ERR_INVALID_ARG, "%s needs n >= 3 points, got %zu", who, n);
    if (n > SIZE_MAX / 3) return cgp_fail(err, CGP_ERR_INVALID_ARG, "n = %zu is too large", n);
    CGP_TRY(cgp_check_finite(src, 3 * n, "src", err));
    CGP_TRY(cgp_check_finite(dst, 3 * n, "dst", err));
    /* Pass 0 on the points as given; pass 1 (only when pass 0's variance or covariance leaves 2^+-400 or
     * 2^+-200, where the SVD's squares overflow or underflow: coordinates beyond ~1e60 or spreads below ~1e-60,
     * e.g. a unit mistaken) on src x ps and dst x pt, powers of two scaling the largest coordinate to (1/2, 1]
     * (exact), s and t scaled back below. */
    double ps = 1.0, pt = 1.0, mu_s[3], mu_t[3], var_s, cov[9];
    for (int pass = 0; pass < 2; ++pass) {
        if (pass) {
            double ms = 0, mt = 0;
            for (size_t i = 0; i < 3 * n; ++i) {
                ms = fmax(ms, fabs(src[i]));
                mt = fmax(mt, fabs(dst[i]));
            }
            ps = ms > 0 ? exp2(-fmax(-1023.0, ceil(log2(ms)))) : 1.0;
            pt = mt > 0 ? exp2(-fmax(-1023.0, ceil(log2(mt)))) : 1.0;
        }
        var_s = 0;
        for (int c = 0; c < 9; ++c) cov[c] = 0;
        for (int c = 0; c < 3; ++c) mu_s[c] = mu_t[c] = 0;
        for (size_t i = 0; i < n; ++i)
            for (int c = 0; c < 3; ++c) {
                mu_s[c] += ps * src[3 * i + c];
                mu_t[c] += pt * dst[3 * i + c];
            }
        for (int c = 0; c < 3; ++c) {
            mu_s[c] /= (double)n;
            mu_t[c] /= (double)n;
        }
        double big = 0;
        for (size_t i = 0; i < n; ++i) {
            double a[3], b[3];
            for (int c = 0; c < 3; ++c) {
                a[c] = ps * src[3 * i + c] - mu_s[c];
                b[c] = pt * dst[3 * i + c] - mu_t[c];
                var_s += a[c] * a[c];
            }
            for (int r = 0; r < 3; ++r)
                for (int c = 0; c < 3; ++c) big = fmax(big, fabs(cov[3 * r + c] += b[r] * a[c]));
        }
        var_s /= (double)n;
        big /= (double)n; /* max |A| (below): cgp_svd3 squares its entries' products */
        if (big <= 0x1p200 && (big == 0 || big >= 0x1p-200) && var_s <= 0x1p400 && (var_s == 0 || var_s >= 0x1p-400))
            break;
    }
    if (with_scale && !(var_s > 0))
        return cgp_fail(err, CGP_ERR_INVALID_ARG, "%s: the source points all coincide", who);
    /* cov = b^T a / n = U S V^T (dense.c: portable, the same in the engine runtime) */
    double A[9], S[3], U[9], Vm[9], VT[9];
    for (int i = 0; i < 9; ++i) A[i] = cov[i] / (double)n;
    cgp_svd3(A, U, S, Vm);
    for (int r = 0; r < 3; ++r)
        for (int c = 0; c < 3; ++c) VT[3 * r + c] = Vm[3 * c + r];
    double D[3] = {1.0, 1.0, det3(U) * det3(VT) < 0 ? -1.0 : 1.0};
    for (int r = 0; r < 3; ++r)
        for (int c = 0; c < 3; ++c) {
            double v = 0;
            for (int k = 0; k < 3; ++k) v += U[3 * r + k] * D[k] * VT[3 * k + c];
            rotation[3 * r + c] = v;
        }
    const double tr = S[0] * D[0] + S[1] * D[1] + S[2] * D[2], s = with_scale ? tr / var_s * ps / pt : 1.0;
    for (int r = 0; r < 3; ++r) {
        double v = 0;
        for (int c = 0; c < 3; ++c) v += rotation[3 * r + c] * mu_s[c] / ps;
        translation[r] = mu_t[r] / pt - s * v;
        if (!isfinite(translation[r]) || !isfinite(s) || (tr > 0 && !(s > 0)))
            return cgp_fail(err, CGP_ERR_INVALID_ARG, "%s: the fit's scale or translation is beyond double range", who);
    }
    if (scale) *scale = s;
    cgp_ok(err);
    return CGP_OK;
}

cgp_status cgp_similarity_fit(size_t n, const double *src, const double *dst, double *rotation, double *scale,
                              double *translation, cgp_error *err) {
    CGP_CHECK_NOT_NULL(err, scale, "scale");
    return procrustes_fit(n, src, dst, 1, rotation, scale, translation, "cgp_similarity_fit", err);
}

cgp_status cgp_rigid_fit(size_t n, const double *src, const double *dst, double *rotation, double *translation,
                         cgp_error *err) {
    return procrustes_fit(n, src, dst, 0, rotation, NULL, translation, "cgp_rigid_fit", err);
}

#if !CGP_RUNTIME /* the fit's numerics (region_model.c's FastICA, ica.c): authoring library only */
/* Cyclic Jacobi, at most 100 sweeps, stopping when the off-diagonal mass is <= 1e-30 of the diagonal's. */
void cgp_jacobi_eig(double *A, size_t n, double *w, double *V) {
    for (size_t i = 0; i < n; ++i)
        for (size_t j = 0; j < n; ++j) V[i * n + j] = (i == j);
    for (int sweep = 0; sweep < 100; ++sweep) {
        double off = 0, diag = 0;
        for (size_t i = 0; i < n; ++i) {
            diag += A[i * n + i] * A[i * n + i];
            for (size_t j = i + 1; j < n; ++j) off += A[i * n + j] * A[i * n + j];
        }
        if (off <= 1e-30 * diag || off == 0) break;
        for (size_t p = 0; p < n; ++p)
            for (size_t q = p + 1; q < n; ++q) {
                double apq = A[p * n + q];
                if (apq == 0) continue;
                double theta = (A[q * n + q] - A[p * n + p]) / (2 * apq);
                double t = (theta >= 0 ? 1.0 : -1.0) / (fabs(theta) + sqrt(theta * theta + 1));
                double c = 1 / sqrt(t * t + 1), s = t * c;
                for (size_t k = 0; k < n; ++k) { /* columns p, q */
                    double akp = A[k * n + p], akq = A[k * n + q];
                    A[k * n + p] = c * akp - s * akq;
                    A[k * n + q] = s * akp + c * akq;
                }
                for (size_t k = 0; k < n; ++k) { /* rows p, q */
                    double apk = A[p * n + k], aqk = A[q * n + k];
                    A[p * n + k] = c * apk - s * aqk;
                    A[q * n + k] = s * apk + c * aqk;
                }
                for (size_t k = 0; k < n; ++k) {
                    double vkp = V[k * n + p], vkq = V[k * n + q];
                    V[k * n + p] = c * vkp - s * vkq;
                    V[k * n + q] = s * vkp + c * vkq;
                }
            }
    }
    for (size_t i = 0; i < n; ++i) w[i] = A[i * n + i];
}
#endif
