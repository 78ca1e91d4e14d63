/* Predict's kernels (Eq. 2-3), included by gp.c once per instruction set it builds them for: GP_K(name) names
 * this copy's functions, GP_WIDE picks the four-wide vector: 1 = one 32-byte vector (the copy gp.c compiles for
 * AVX2), 0 = two 16-byte vectors (x86-64's SSE2, NEON, wasm SIMD: what every such target has natively; a
 * 32-byte vector there is expanded element by element). Without GNU C vector extensions, a struct of four
 * doubles. All are plain IEEE operations lane by lane, so every copy gives the same bits; HSUM4 adds a
 * vector's lanes as (0 + 1) + (2 + 3) in each. Needs gp_tables,
 * gp_exp_core, round4, GP_BLOCK_FRAMES, GP_UNROLL, GP_INLINE, GP_MATERN_K, GP_SIMD_EXP and GP_VAR_FLOOR from gp.c. */

#if defined(__GNUC__) && GP_WIDE
typedef double GP_K(v4) __attribute__((vector_size(32)));
typedef double GP_K(v4u) __attribute__((vector_size(32), aligned(8), may_alias)); /* unaligned loads, stores */
#define gp_v4 GP_K(v4)
#define V4_LOAD(p) ((gp_v4) * (const GP_K(v4u) *)(const void *)(p))
#define V4_STORE(p, a) (*(GP_K(v4u) *)(void *)(p) = (a))
#define V4_SET1(s) ((gp_v4){(s), (s), (s), (s)})
#define V4_ADD(a, b) ((a) + (b))
#define V4_SUB(a, b) ((a) - (b))
#define V4_MUL(a, b) ((a) * (b))
#define HSUM4(a) (((a)[0] + (a)[1]) + ((a)[2] + (a)[3]))
/* min(0, max(a, -708)) lane by lane (vmaxpd(a, b) = a > b ? a : b, vminpd likewise), NaN to -708: the
 * expansion gives inf - inf only for a frame so far from every training input that k is 0 */
#define V4_CLAMP_EXPONENT(a) \
    __builtin_ia32_minpd256(V4_SET1(0.0), __builtin_ia32_maxpd256((a), V4_SET1(-708.0)))
#elif defined(__GNUC__)
typedef double GP_K(v2) __attribute__((vector_size(16)));
typedef double GP_K(v2u) __attribute__((vector_size(16), aligned(8), may_alias));
typedef struct GP_K(v4) {
    GP_K(v2) lo, hi;
} GP_K(v4);
#define gp_v4 GP_K(v4)
static GP_INLINE gp_v4 GP_K(v4_load)(const double *p) {
    gp_v4 r = {*(const GP_K(v2u) *)(const void *)p, *(const GP_K(v2u) *)(const void *)(p + 2)};
    return r;
}
static GP_INLINE void GP_K(v4_store)(double *p, gp_v4 a) {
    *(GP_K(v2u) *)(void *)p = a.lo;
    *(GP_K(v2u) *)(void *)(p + 2) = a.hi;
}
static GP_INLINE gp_v4 GP_K(v4_set1)(double s) {
    gp_v4 r = {{s, s}, {s, s}};
    return r;
}
static GP_INLINE gp_v4 GP_K(v4_add)(gp_v4 a, gp_v4 b) {
    gp_v4 r = {a.lo + b.lo, a.hi + b.hi};
    return r;
}
static GP_INLINE gp_v4 GP_K(v4_sub)(gp_v4 a, gp_v4 b) {
    gp_v4 r = {a.lo - b.lo, a.hi - b.hi};
    return r;
}
static GP_INLINE gp_v4 GP_K(v4_mul)(gp_v4 a, gp_v4 b) {
    gp_v4 r = {a.lo * b.lo, a.hi * b.hi};
    return r;
}
#define V4_LOAD(p) GP_K(v4_load)(p)
#define V4_STORE(p, a) GP_K(v4_store)((p), (a))
#define V4_SET1(s) GP_K(v4_set1)(s)
#define V4_ADD(a, b) GP_K(v4_add)((a), (b))
#define V4_SUB(a, b) GP_K(v4_sub)((a), (b))
#define V4_MUL(a, b) GP_K(v4_mul)((a), (b))
#define HSUM4(a) (((a).lo[0] + (a).lo[1]) + ((a).hi[0] + (a).hi[1]))
/* min(0, max(a, -708)) lane by lane, NaN to -708 (as the AVX2 copy): SSE2's maxpd / minpd (a > b ? a : b,
 * b < a ? b : a) on x86, else a compare and a bit select */
#if defined(__x86_64__) || (defined(__i386__) && defined(__SSE2__))
static GP_INLINE GP_K(v2) GP_K(clamp2)(GP_K(v2) a) {
    const GP_K(v2) lo = {-708.0, -708.0}, zero = {0.0, 0.0};
    return __builtin_ia32_minpd(zero, __builtin_ia32_maxpd(a, lo));
}
#else
typedef long long GP_K(v2i) __attribute__((vector_size(16)));
static GP_INLINE GP_K(v2) GP_K(clamp2)(GP_K(v2) a) {
    const GP_K(v2) lo = {-708.0, -708.0};
    const GP_K(v2i) pos = (GP_K(v2i))(a > 0.0), low = ~(GP_K(v2i))(a >= lo); /* NaN: low */
    GP_K(v2i) bits = (GP_K(v2i))a & ~pos;
    bits = (bits & ~low) | ((GP_K(v2i))lo & low);
    return (GP_K(v2))bits;
}
#endif
static GP_INLINE gp_v4 GP_K(v4_clamp_exponent)(gp_v4 a) {
    gp_v4 r = {GP_K(clamp2)(a.lo), GP_K(clamp2)(a.hi)};
    return r;
}
#define V4_CLAMP_EXPONENT(a) GP_K(v4_clamp_exponent)(a)
#else
typedef struct GP_K(v4) {
    double e[4];
} GP_K(v4);
#define gp_v4 GP_K(v4)
static gp_v4 GP_K(v4_load)(const double *p) {
    gp_v4 r;
    memcpy(r.e, p, sizeof r.e);
    return r;
}
static gp_v4 GP_K(v4_set1)(double s) {
    gp_v4 r = {{s, s, s, s}};
    return r;
}
static gp_v4 GP_K(v4_add)(gp_v4 a, gp_v4 b) {
    for (int l = 0; l < 4; ++l) a.e[l] += b.e[l];
    return a;
}
static gp_v4 GP_K(v4_sub)(gp_v4 a, gp_v4 b) {
    for (int l = 0; l < 4; ++l) a.e[l] -= b.e[l];
    return a;
}
static gp_v4 GP_K(v4_mul)(gp_v4 a, gp_v4 b) {
    for (int l = 0; l < 4; ++l) a.e[l] *= b.e[l];
    return a;
}
#define V4_LOAD(p) GP_K(v4_load)(p)
#define V4_STORE(p, a) memcpy((p), (a).e, sizeof(a).e)
#define V4_SET1(s) GP_K(v4_set1)(s)
#define V4_ADD(a, b) GP_K(v4_add)((a), (b))
#define V4_SUB(a, b) GP_K(v4_sub)((a), (b))
#define V4_MUL(a, b) GP_K(v4_mul)((a), (b))
#define HSUM4(a) (((a).e[0] + (a).e[1]) + ((a).e[2] + (a).e[3]))
static gp_v4 GP_K(v4_clamp_exponent)(gp_v4 a) { /* min(0, max(a, -708)) lane by lane, NaN to -708 */
    for (int l = 0; l < 4; ++l) {
        const double x = 0.0 < a.e[l] ? 0.0 : a.e[l];
        a.e[l] = x >= -708.0 ? x : -708.0;
    }
    return a;
}
#define V4_CLAMP_EXPONENT(a) GP_K(v4_clamp_exponent)(a)
#endif

/* Eq. 2's exponents of F frames against training frames i0 .. i0 + 4 NV (table columns): E(f, i) = sq_i + xh_f +
 * sum_j xc(f, j) cross(j, i), the sum over j in order, xc = X - c (from the scratch xc of predict_block, or for
 * one frame formed here: the same values), stored clamped to [-708, 0] for gp_exp_core (the expansion can round
 * a hair above 0 at a training input, where k must not exceed theta2). */
static GP_INLINE void GP_K(exponents_chunk)(const gp_tables *t, size_t d, const int F, const int NV, size_t i0,
                                      const double *X, const double *xc, const double *xh, double *E) {
    gp_v4 acc[GP_BLOCK_FRAMES][4];
GP_UNROLL
    for (int f = 0; f < F; ++f)
GP_UNROLL
        for (int v = 0; v < NV; ++v) acc[f][v] = V4_ADD(V4_LOAD(t->sq + i0 + 4 * v), V4_SET1(xh[f]));
    for (size_t j = 0; j < d; ++j) {
        const double *row = t->cross + j * t->n4 + i0;
        gp_v4 s[4];
GP_UNROLL
        for (int v = 0; v < NV; ++v) s[v] = V4_LOAD(row + 4 * v);
GP_UNROLL
        for (int f = 0; f < F; ++f) {
            const double xcj = F == 1 ? X[j] - t->centre[j] : xc[f * d + j];
            const gp_v4 b = V4_SET1(xcj);
GP_UNROLL
            for (int v = 0; v < NV; ++v) acc[f][v] = V4_ADD(acc[f][v], V4_MUL(b, s[v]));
        }
    }
GP_UNROLL
    for (int f = 0; f < F; ++f)
GP_UNROLL
        for (int v = 0; v < NV; ++v) V4_STORE(E + f * t->n4 + i0 + 4 * v, V4_CLAMP_EXPONENT(acc[f][v]));
}

/* Eq. 3's mean, outputs j0 .. j0 + 4 NV of F frames: U(f, j) = m(x_f)_j + sum_i alpha(i, j) k(f, i), the sum
 * over i in order. A chunk past d_out (only when d_out < 4) goes through a buffer, its extra outputs dropped. */
static GP_INLINE void GP_K(mean_chunk)(const cgp_gp *gp, const gp_tables *t, const int F, const int NV, size_t j0,
                                 const double *X, const double *k, double *const *u_rows) {
    const size_t n = gp->n, d = gp->d_in, dout = gp->d_out;
    const int ident = gp->opts.mean == CGP_GP_MEAN_IDENTITY, whole = j0 + 4 * (size_t)NV <= dout;
    gp_v4 acc[GP_BLOCK_FRAMES][4];
GP_UNROLL
    for (int f = 0; f < F; ++f) {
        const double *x = X + f * d + j0;
        if (whole) {
GP_UNROLL
            for (int v = 0; v < NV; ++v) acc[f][v] = ident ? V4_LOAD(x + 4 * v) : V4_SET1(0.0);
        } else { /* the last outputs: x's last values (identity mean), zeros past them */
            double part[16];
            for (size_t j = 0; j < 4 * (size_t)NV; ++j) part[j] = ident && j < dout - j0 ? x[j] : 0.0;
GP_UNROLL
            for (int v = 0; v < NV; ++v) acc[f][v] = V4_LOAD(part + 4 * v);
        }
    }
    for (size_t i = 0; i < n; ++i) {
        const double *row = t->alpha + i * t->o4 + j0;
        gp_v4 a[4];
GP_UNROLL
        for (int v = 0; v < NV; ++v) a[v] = V4_LOAD(row + 4 * v);
GP_UNROLL
        for (int f = 0; f < F; ++f) {
            const gp_v4 b = V4_SET1(k[f * t->n4 + i]);
GP_UNROLL
            for (int v = 0; v < NV; ++v) acc[f][v] = V4_ADD(acc[f][v], V4_MUL(a[v], b));
        }
    }
GP_UNROLL
    for (int f = 0; f < F; ++f) {
        if (whole) {
GP_UNROLL
            for (int v = 0; v < NV; ++v) V4_STORE(u_rows[f] + j0 + 4 * v, acc[f][v]);
        } else {
            double part[16];
GP_UNROLL
            for (int v = 0; v < NV; ++v) V4_STORE(part + 4 * v, acc[f][v]);
            memcpy(u_rows[f] + j0, part, (dout - j0) * sizeof *part);
        }
    }
}

/* Rows i0 .. i0 + 4 NV of w = L^-1 k* for F frames (columns j < min(n, i0 + 4 NV) in order; the zeros above the
 * diagonal add +0), and their squares into the frames' four-lane sums q. */
static GP_INLINE void GP_K(variance_chunk)(const gp_tables *t, size_t n, const int F, const int NV, size_t i0,
                                     const double *k, gp_v4 *q) {
    gp_v4 acc[GP_BLOCK_FRAMES][4];
GP_UNROLL
    for (int f = 0; f < F; ++f)
GP_UNROLL
        for (int v = 0; v < NV; ++v) acc[f][v] = V4_SET1(0.0);
    const size_t jend = i0 + 4 * (size_t)NV < n ? i0 + 4 * (size_t)NV : n;
    for (size_t j = 0; j < jend; ++j) {
        const double *col = t->linv + j * t->n4 + i0;
        gp_v4 l[4];
GP_UNROLL
        for (int v = 0; v < NV; ++v) l[v] = V4_LOAD(col + 4 * v);
GP_UNROLL
        for (int f = 0; f < F; ++f) {
            const gp_v4 b = V4_SET1(k[f * t->n4 + j]);
GP_UNROLL
            for (int v = 0; v < NV; ++v) acc[f][v] = V4_ADD(acc[f][v], V4_MUL(l[v], b));
        }
    }
GP_UNROLL
    for (int f = 0; f < F; ++f)
GP_UNROLL
        for (int v = 0; v < NV; ++v) q[f] = V4_ADD(q[f], V4_MUL(acc[f][v], acc[f][v]));
}


/* k[e] = theta2 exp(k[e]) for e < count (a multiple of 4), the exponents already in [-708, 0] (gp_exp_core). The
 * engine runtime takes them in pairs, its vectors' width: one vectorised body and no code for a scalar remainder,
 * which keeps the library within its size (the same operations, so the same bits). */
static GP_INLINE void GP_K(exp_row)(double *k, size_t count, double theta2) {
#if CGP_RUNTIME
    for (size_t e = 0; e < count; e += 2) {
        k[e] = theta2 * gp_exp_core(k[e]);
        k[e + 1] = theta2 * gp_exp_core(k[e + 1]);
    }
#else
GP_SIMD_EXP
    for (size_t e = 0; e < count; ++e) k[e] = theta2 * gp_exp_core(k[e]);
#endif
}

/* Eq. 2's exponents of F frames X (F x d_in) into k (F n4), NV vectors per register chunk; xc: scratch (F d_in;
 * none for one frame). */
static GP_INLINE void GP_K(se_exponents)(const cgp_gp *gp, const gp_tables *tp, const int F, const int NV,
                                        const double *X, double *xc, double *k) {
    const size_t d = gp->d_in, d4 = d & ~(size_t)3;
    const gp_tables t = *tp; /* a local copy, as predict_block's was: the same code */
    /* the frames centred, and |x - c|^2_h (Eq. 2's own term of the expansion) */
    double xh[GP_BLOCK_FRAMES];
GP_UNROLL
    for (int f = 0; f < F; ++f) {
        const double *x = X + f * d;
        double *xcf = F > 1 ? xc + f * d : NULL;
        gp_v4 acc = V4_SET1(0.0);
        for (size_t j = 0; j < d4; j += 4) {
            const gp_v4 e = V4_SUB(V4_LOAD(x + j), V4_LOAD(t.centre + j));
            if (F > 1) V4_STORE(xcf + j, e);
            acc = V4_ADD(acc, V4_MUL(V4_LOAD(t.h + j), V4_MUL(e, e)));
        }
        double s = HSUM4(acc);
        for (size_t j = d4; j < d; ++j) {
            const double e = x[j] - t.centre[j];
            if (F > 1) xcf[j] = e;
            s += t.h[j] * (e * e);
        }
        xh[f] = s;
    }
    size_t i0 = 0;
    for (; i0 + 4 * (size_t)NV <= t.n4; i0 += 4 * (size_t)NV) GP_K(exponents_chunk)(&t, d, F, NV, i0, X, xc, xh, k);
    for (; i0 < t.n4; i0 += 4) GP_K(exponents_chunk)(&t, d, F, 1, i0, X, xc, xh, k);
}

/* The Matern kernel's k* of F frames X (F x d_in) in k (frame f's at f n4), in two passes around predict_block's
 * exp loop, the SE's (so that the engine runtime holds one copy of gp_exp_core's code): before it, k = -a with
 * a = min(sqrt(5 r^2), 708) (the padding 0); after it, k = theta2 e^-a times 1 + a + a^2 / 3, a again from r^2:
 * gp_matern52's operations (gp.c), r^2 summed as the fit's ARD kernel does, in plain scalar loops. */
static GP_MATERN_K void GP_K(matern_pass)(const cgp_gp *gp, const int F, const double *X, double *k, int after) {
    const size_t n = gp->n, d = gp->d_in, n4 = round4(n);
    for (int f = 0; f < F; ++f) {
        double *kf = k + (size_t)f * n4;
        for (size_t i = 0; i < n; ++i) {
            const double *s = gp->S + i * d, *x = X + (size_t)f * d;
            double r2 = 0.0;
            for (size_t j = 0; j < d; ++j) {
                const double t = x[j] - s[j];
                r2 += t * t * gp->inv_l2[j];
            }
            double a = sqrt(5.0 * r2);
            a = a < 708.0 ? a : 708.0;
            kf[i] = after ? kf[i] * (1.0 + a + a * a / 3.0) : -a;
        }
        for (size_t i = n; i < n4 && !after; ++i) kf[i] = 0.0;
    }
}

/* U (u_rows[f], d_out each; u_rows NULL: not wanted) and V (v[f]; v NULL: not wanted) of F frames X (F x d_in)
 * by Eq. 2-3, NV vectors (4 NV training frames or outputs) per register chunk. Scratch: xc (F d_in; none for one
 * frame), k (F n4). */
static GP_INLINE void GP_K(predict_block)(const cgp_gp *gp, const int F, const int NV, const double *X,
                                    double *const *u_rows, double *v, double *xc, double *k) {
    const size_t n = gp->n;
    const gp_tables t = tables_of(gp);
    const double theta2 = gp->theta2;
    const int matern = gp->opts.kernel == CGP_GP_KERNEL_MATERN52;
    if (matern)
        GP_K(matern_pass)(gp, F, X, k, 0);
    else
        GP_K(se_exponents)(gp, &t, F, NV, X, xc, k);
    GP_K(exp_row)(k, (size_t)F * t.n4, theta2); /* Eq. 2 */
    if (matern) GP_K(matern_pass)(gp, F, X, k, 1); /* the mean and variance below are the SE's */
    if (u_rows) {
        /* whole chunks, then one more ending at d_out and overlapping the one before: its shared outputs are
         * computed twice by the same operations (the same bits), and no chunk reads X or writes U past d_out
         * (a partial chunk through a buffer cost 10% of a batch); only d_out < 4 takes GP_K(mean_chunk)'s buffer */
        const size_t dout = gp->d_out, w = 4 * (size_t)NV;
        size_t j0 = 0;
        if (dout >= w) {
            for (; j0 + w <= dout; j0 += w) GP_K(mean_chunk)(gp, &t, F, NV, j0, X, k, u_rows);
            if (j0 < dout) GP_K(mean_chunk)(gp, &t, F, NV, dout - w, X, k, u_rows);
        } else {
            for (; j0 + 4 <= dout; j0 += 4) GP_K(mean_chunk)(gp, &t, F, 1, j0, X, k, u_rows);
            if (j0 < dout) GP_K(mean_chunk)(gp, &t, F, 1, dout >= 4 ? dout - 4 : 0, X, k, u_rows);
        }
    }
    if (v) {
        gp_v4 q[GP_BLOCK_FRAMES];
GP_UNROLL
        for (int f = 0; f < F; ++f) q[f] = V4_SET1(0.0);
        size_t i0 = 0;
        for (; i0 + 4 * (size_t)NV <= t.n4; i0 += 4 * (size_t)NV) GP_K(variance_chunk)(&t, n, F, NV, i0, k, q);
        for (; i0 < t.n4; i0 += 4) GP_K(variance_chunk)(&t, n, F, 1, i0, k, q);
        const double fl = GP_VAR_FLOOR * theta2;
GP_UNROLL
        for (int f = 0; f < F; ++f) {
            const double var = theta2 - HSUM4(q[f]); /* Eq. 3, latent */
            v[f] = var > fl ? var : fl;
        }
    }
}

/* this copy's entry points: one frame (u, v may be NULL), and a block of GP_BLOCK_FRAMES (u_rows, v may be NULL) */
static void GP_K(predict_one)(const cgp_gp *gp, const double *x, double *u, double *v, double *k) {
    GP_K(predict_block)(gp, 1, 4, x, u ? &u : NULL, v, NULL, k);
}
#if !CGP_RUNTIME
static void GP_K(predict_four)(const cgp_gp *gp, const double *X, double *const *u_rows, double *v, double *xc,
                               double *k) {
    GP_K(predict_block)(gp, GP_BLOCK_FRAMES, 2, X, u_rows, v, xc, k);
}
#endif

#undef gp_v4
#undef V4_LOAD
#undef V4_STORE
#undef V4_SET1
#undef V4_ADD
#undef V4_SUB
#undef V4_MUL
#undef HSUM4
#undef V4_CLAMP_EXPONENT
