/* The float16 basis (issue 16, a lighter per-frame alternative): every vertex offset stays within the documented
 * bound of the float64 result, at every scale, the basis takes half the bytes of float32's, and batch = frame. */
#include "cgp/cgp.h"
#include "test_macros.h"

#include <stdint.h>
#include <stdlib.h>
#include <string.h>

static double lcg(unsigned long long *s) {
    *s = *s * 6364136223846793005ull + 1442695040888963407ull;
    return (double)(*s >> 11) / 9007199254740992.0;
}

static cgp_deformer *make(size_t n, const double *V, size_t m, const int64_t *F, size_t h, const int64_t *H,
                          int precision) {
    cgp_deformer_opts o = cgp_deformer_opts_default();
    o.mode = CGP_DEFORMER_MODE_BASIS;
    o.precision = precision;
    o.threads = 2;
    cgp_deformer *d = NULL;
    cgp_error e;
    CHECK_STATUS(cgp_deformer_create(n, V, m, F, h, H, &o, &d, &e), CGP_OK, e);
    return d;
}

static void at_scale(double scale) {
    enum { NX = 40, NY = 40, N = NX * NY, M = 2 * (NX - 1) * (NY - 1), H = 24, FR = 5 };
    double *V = malloc(3 * N * sizeof(double));
    int64_t *F = malloc(3 * M * sizeof(int64_t));
    unsigned long long st = 3;
    for (size_t j = 0; j < NY; ++j)
        for (size_t i = 0; i < NX; ++i) {
            double *v = V + 3 * (j * NX + i);
            v[0] = scale * ((double)i / (NX - 1) + 0.01 * (lcg(&st) - 0.5));
            v[1] = scale * ((double)j / (NY - 1) + 0.01 * (lcg(&st) - 0.5));
            v[2] = scale * 0.2 * sin(3.0 * i / (NX - 1)) * cos(2.0 * j / (NY - 1));
        }
    size_t f = 0;
    for (size_t j = 0; j + 1 < NY; ++j)
        for (size_t i = 0; i + 1 < NX; ++i) {
            int64_t a = (int64_t)(j * NX + i), b = a + 1, c = a + NX, dd = c + 1, *Fp = F + 3 * f;
            Fp[0] = a, Fp[1] = b, Fp[2] = dd, Fp[3] = a, Fp[4] = dd, Fp[5] = c;
            f += 2;
        }
    int64_t handles[H];
    for (size_t k = 0; k < H; ++k) handles[k] = (int64_t)((k * 67 + 5) % N);
    cgp_deformer *d64 = make(N, V, M, F, H, handles, CGP_DEFORMER_FLOAT64);
    cgp_deformer *d32 = make(N, V, M, F, H, handles, CGP_DEFORMER_FLOAT32);
    cgp_deformer *d16 = make(N, V, M, F, H, handles, CGP_DEFORMER_FLOAT16);
    if (!d64 || !d32 || !d16) return;
    cgp_deformer_info i32, i16;
    cgp_error e;
    CHECK_STATUS(cgp_deformer_info_get(d32, &i32, &e), CGP_OK, e);
    CHECK_STATUS(cgp_deformer_info_get(d16, &i16, &e), CGP_OK, e);
    CHECK(2 * i16.basis_bytes == i32.basis_bytes);
    CHECK(cgp_deformer_precision_in_use(d16) == CGP_DEFORMER_FLOAT16);
    double *W = malloc((size_t)N * H * sizeof(double)), *W16 = malloc((size_t)N * H * sizeof(double));
    CHECK_STATUS(cgp_deformer_basis(d64, W, &e), CGP_OK, e);
    CHECK_STATUS(cgp_deformer_basis(d16, W16, &e), CGP_OK, e);
    /* every stored entry is W rounded to half: relative error <= 2^-11 (+ float32's 2^-24), or the subnormal step */
    int basis_ok = 1;
    for (size_t q = 0; q < (size_t)N * H; ++q)
        if (!(fabs(W16[q] - W[q]) <= 0x1p-11 * (1 + 0x1p-12) * fabs(W[q]) + 0x1p-25)) basis_ok = 0;
    CHECK(basis_ok);
    double *P = malloc(FR * 3 * H * sizeof(double)), *x64 = malloc(3 * N * sizeof(double));
    double *x16 = malloc(3 * N * sizeof(double)), *b16 = malloc(FR * 3 * N * sizeof(double));
    double worst = 0, max_err = 0;
    int within = 1;
    for (size_t fr = 0; fr < FR; ++fr) {
        double *Pf = P + fr * 3 * H, dmax = 0;
        for (size_t k = 0; k < H; ++k)
            for (int c = 0; c < 3; ++c) {
                double dv = scale * 0.1 * (lcg(&st) - 0.5);
                Pf[3 * k + c] = V[3 * (size_t)handles[k] + c] + dv;
                dmax = fmax(dmax, fabs(dv));
            }
        CHECK_STATUS(cgp_deformer_deform(d64, Pf, x64, &e), CGP_OK, e);
        CHECK_STATUS(cgp_deformer_deform(d16, Pf, x16, &e), CGP_OK, e);
        for (size_t i = 0; i < N; ++i)
            for (int c = 0; c < 3; ++c) {
                double s = 0;
                for (size_t k = 0; k < H; ++k)
                    s += fabs(W[i * H + k]) * fabs(Pf[3 * k + c] - V[3 * (size_t)handles[k] + c]);
                /* the documented half bound, plus float32 arithmetic (offsets rounded, h fused adds) and the
                 * rest position's share of rounding the offsets */
                double bound = 0x1p-11 * s + H * 0x1p-25 * dmax + (H + 2) * 0x1p-24 * s * (1 + 0x1p-11) +
                               4 * 0x1p-53 * fabs(V[3 * i + c]);
                double err = fabs(x16[3 * i + c] - x64[3 * i + c]);
                if (!(err <= bound)) within = 0;
                if (bound > 0) worst = fmax(worst, err / bound);
                max_err = fmax(max_err, err);
            }
    }
    CHECK(within);
    CHECK(worst > 0.02);       /* the bound is not vacuous: errors come within 50x of it */
    CHECK(max_err > 0);        /* and the half basis really is a different basis */
    CHECK_STATUS(cgp_deformer_deform_batch(d16, FR, P, b16, 0, &e), CGP_OK, e);
    for (size_t fr = 0; fr < FR; ++fr) {
        CHECK_STATUS(cgp_deformer_deform(d16, P + fr * 3 * H, x16, &e), CGP_OK, e);
        CHECK(memcmp(x16, b16 + fr * 3 * N, 3 * N * sizeof(double)) == 0);
    }
    fprintf(stderr, "scale %g: worst error / bound %.3f, max error %.3g\n", scale, worst, max_err);
    cgp_deformer_destroy(d64), cgp_deformer_destroy(d32), cgp_deformer_destroy(d16);
    free(V), free(F), free(W), free(W16), free(P), free(x64), free(x16), free(b16);
}

TEST(half_basis_within_bound_at_every_scale) {
    at_scale(1e-3);
    at_scale(1.0);
    at_scale(1e3);
}

TEST(bad_precision_refused) {
    cgp_deformer_opts o = cgp_deformer_opts_default();
    o.precision = 3;
    double V[9] = {0, 0, 0, 1, 0, 0, 0, 1, 0};
    int64_t F[3] = {0, 1, 2}, H[1] = {0};
    cgp_deformer *d = NULL;
    cgp_error e;
    CHECK_STATUS(cgp_deformer_create(3, V, 1, F, 1, H, &o, &d, &e), CGP_ERR_INVALID_ARG, e);
}

int main(void) {
    RUN(half_basis_within_bound_at_every_scale);
    RUN(bad_precision_refused);
    return test_summary();
}
