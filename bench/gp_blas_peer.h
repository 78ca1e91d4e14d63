/* The BLAS peer of GP predict (Eq. 2-3) for bench_gp and bench_gp_predict: K^-1 Y and the factor rebuilt from the
 * training data, then dgemm for the exponents and the mean, dtrsm for the variance, on column-major views of the
 * row-major arrays. Identity mean: U = X + K*^T alpha, alpha = K^-1 (T - S). Include after bench_common.h. */
#ifndef CGP_BENCH_GP_BLAS_PEER_H
#define CGP_BENCH_GP_BLAS_PEER_H

#include <math.h>
#include <stdlib.h>
#include <string.h>

typedef struct gp_peer {
    int n, d;
    double ls, th2;
    const double *S;
    double *L, *alpha, *Ks, *Sq;
} gp_peer;

/* n training inputs S (n x d) with targets T (n x d), length-scale ls, signal th2, noise + jitter; up to mmax frames
 * a call */
static void gp_peer_init(gp_peer *p, int n, int d, const double *S, const double *T, double ls, double th2,
                         double noise, int mmax) {
    p->n = n, p->d = d, p->ls = ls, p->th2 = th2, p->S = S;
    p->L = malloc(sizeof(double) * n * n);
    p->alpha = malloc(sizeof(double) * n * d);
    p->Ks = malloc(sizeof(double) * n * mmax);
    p->Sq = malloc(sizeof(double) * n);
    for (int a = 0; a < n; ++a) {
        double s = 0;
        for (int j = 0; j < d; ++j) s += S[a * d + j] * S[a * d + j];
        p->Sq[a] = s;
        for (int b = 0; b < n; ++b) {
            double r = 0;
            for (int j = 0; j < d; ++j) r += (S[a * d + j] - S[b * d + j]) * (S[a * d + j] - S[b * d + j]);
            p->L[a * n + b] = th2 * exp(-0.5 * r / (ls * ls)) + (a == b ? noise : 0);
        }
    }
    int info;
    dpotrf_("L", &n, p->L, &n, &info, 1);
    for (int i = 0; i < n; ++i)
        for (int j = 0; j < d; ++j) p->alpha[j * n + i] = T[i * d + j] - S[i * d + j];
    dpotrs_("L", &n, &d, p->L, &n, p->alpha, &n, &info, 1);
}

/* Eq. 3 for m frames X (m x d, row-major): U (m x d), V (m) */
static void gp_peer_predict(gp_peer *p, int m, const double *X, double *U, double *V) {
    const int n = p->n, d = p->d;
    const double m2 = -2.0, zero = 0.0, one = 1.0, h = -0.5 / (p->ls * p->ls);
    /* Ks (n x m, col-major) = -2 S X^T, then the kernel */
    dgemm_("T", "N", &n, &m, &d, &m2, p->S, &d, X, &d, &zero, p->Ks, &n, 1, 1);
    for (int i = 0; i < m; ++i) {
        double xq = 0;
        for (int j = 0; j < d; ++j) xq += X[i * d + j] * X[i * d + j];
        double *k = p->Ks + (size_t)i * n;
        for (int a = 0; a < n; ++a) k[a] = p->th2 * exp(h * (k[a] + xq + p->Sq[a]));
    }
    /* U^T (d x m) = alpha^T Ks + X^T */
    memcpy(U, X, sizeof(double) * (size_t)m * d);
    dgemm_("T", "N", &d, &m, &n, &one, p->alpha, &n, p->Ks, &n, &one, U, &d, 1, 1);
    /* V = th2 - |L^-1 k|^2 */
    dtrsm_("L", "L", "N", "N", &n, &m, &one, p->L, &n, p->Ks, &n, 1, 1, 1, 1);
    for (int i = 0; i < m; ++i) {
        double q = 0;
        const double *k = p->Ks + (size_t)i * n;
        for (int a = 0; a < n; ++a) q += k[a] * k[a];
        V[i] = p->th2 - q;
    }
}

static void gp_peer_free(gp_peer *p) {
    free(p->L), free(p->alpha), free(p->Ks), free(p->Sq);
}

#endif
