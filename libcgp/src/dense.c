/* Small dense linear algebra in portable C, shared by libcgp and the engine runtime (libcgp_runtime), so
 * that both give the same bits and the runtime needs no LAPACK. */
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
