/* Meshes for the deformer benchmarks: a wavy grid, a minimal OBJ reader (v and triangular f lines, e.g. the
 * ICT face) and farthest-point handles. */
#ifndef CGP_BENCH_MESH_H
#define CGP_BENCH_MESH_H

#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "cgp/cgp.h"

typedef struct mesh {
    size_t n, m;
    double *V;
    int64_t *F;
    char name[64];
} mesh;

static inline mesh grid(size_t nx, size_t ny) {
    mesh g;
    g.n = nx * ny;
    g.m = 2 * (nx - 1) * (ny - 1);
    g.V = malloc(3 * g.n * sizeof(double));
    g.F = malloc(3 * g.m * sizeof(int64_t));
    for (size_t j = 0; j < ny; ++j)
        for (size_t i = 0; i < nx; ++i) {
            double x = (double)i / (double)(nx - 1), y = (double)j / (double)(ny - 1), *v = g.V + 3 * (j * nx + i);
            v[0] = 15 * x;
            v[1] = 15 * y;
            v[2] = 2.0 * sin(3 * x) * cos(2 * y);
        }
    size_t f = 0;
    for (size_t j = 0; j + 1 < ny; ++j)
        for (size_t i = 0; i + 1 < nx; ++i) {
            int64_t a = (int64_t)(j * nx + i), b = a + 1, c = a + (int64_t)nx, d = c + 1, *F = g.F + 3 * f;
            if ((i + j) % 2) { F[0] = a; F[1] = b; F[2] = d; F[3] = a; F[4] = d; F[5] = c; }
            else { F[0] = a; F[1] = b; F[2] = c; F[3] = b; F[4] = d; F[5] = c; }
            f += 2;
        }
    snprintf(g.name, sizeof g.name, "grid %zux%zu", nx, ny);
    return g;
}

/* Minimal OBJ reader (v and triangular f lines) for the ICT face. */
static inline int read_obj(const char *path, mesh *g) {
    FILE *fp = fopen(path, "r");
    if (!fp) return 0;
    size_t cv = 1024, cf = 1024;
    g->n = g->m = 0;
    g->V = malloc(3 * cv * sizeof(double));
    g->F = malloc(3 * cf * sizeof(int64_t));
    char line[512];
    while (fgets(line, sizeof line, fp)) {
        if (line[0] == 'v' && line[1] == ' ') {
            if (g->n == cv) g->V = realloc(g->V, 3 * (cv *= 2) * sizeof(double));
            double *v = g->V + 3 * g->n++;
            if (sscanf(line + 2, "%lf %lf %lf", v, v + 1, v + 2) != 3) { fclose(fp); return 0; }
        } else if (line[0] == 'f' && line[1] == ' ') {
            long long a[3];
            char *p = line + 2;
            for (int c = 0; c < 3; ++c) {
                a[c] = strtoll(p, &p, 10);
                while (*p && *p != ' ' && *p != '\t') ++p;
            }
            if (g->m == cf) g->F = realloc(g->F, 3 * (cf *= 2) * sizeof(int64_t));
            for (int c = 0; c < 3; ++c) g->F[3 * g->m + c] = a[c] - 1;
            g->m++;
        }
    }
    fclose(fp);
    { /* the file name without folders */
        const char *b = path;
        for (const char *c = path; *c; ++c) if (*c == '/') b = c + 1;
        snprintf(g->name, sizeof g->name, "%s", strstr(path, "ict/") ? "ICT face" : b);
    }
    return g->n > 0 && g->m > 0;
}

/* The ICT face: `path` when given (non-empty), else ../shared's from the usual working directories; else the
 * nx x ny grid. Returns 1 when a face file was read. */
static inline int ict_or_grid(const char *path, mesh *g, size_t nx, size_t ny) {
    const char *cands[] = {path ? path : "", "../shared/data/ict/neutral.obj", "../../shared/data/ict/neutral.obj",
                           "/work/shared/data/ict/neutral.obj"};
    for (size_t q = 0; q < sizeof cands / sizeof *cands; ++q)
        if (cands[q][0] && read_obj(cands[q], g)) return 1;
    *g = grid(nx, ny);
    return 0;
}

/* The largest side of g's bounding box: the scale the benchmarks' offsets are relative to. */
static inline double mesh_scale(const mesh *g) {
    double lo[3] = {1e300, 1e300, 1e300}, hi[3] = {-1e300, -1e300, -1e300};
    for (size_t i = 0; i < g->n; ++i)
        for (int c = 0; c < 3; ++c) lo[c] = fmin(lo[c], g->V[3 * i + c]), hi[c] = fmax(hi[c], g->V[3 * i + c]);
    return fmax(hi[0] - lo[0], fmax(hi[1] - lo[1], hi[2] - lo[2]));
}

static inline int64_t *farthest(const mesh *g, size_t k) {
    int64_t *h = malloc(k * sizeof *h);
    double *dist = malloc(g->n * sizeof *dist);
    h[0] = 0;
    for (size_t v = 0; v < g->n; ++v) dist[v] = INFINITY;
    for (size_t q = 0; q < k; ++q) {
        if (q > 0) {
            size_t best = 0;
            for (size_t v = 1; v < g->n; ++v)
                if (dist[v] > dist[best]) best = v;
            h[q] = (int64_t)best;
        }
        const double *p = g->V + 3 * h[q];
        for (size_t v = 0; v < g->n; ++v) {
            const double *x = g->V + 3 * v;
            double d = sqrt((x[0] - p[0]) * (x[0] - p[0]) + (x[1] - p[1]) * (x[1] - p[1]) + (x[2] - p[2]) * (x[2] - p[2]));
            if (d < dist[v]) dist[v] = d;
        }
    }
    free(dist);
    return h;
}

/* A deformer of g with handles h (nh), exiting with the library's message if it cannot be made. */
static inline cgp_deformer *make_deformer(const mesh *g, const int64_t *h, size_t nh, int mode, int prec, int factor,
                                          int threads) {
    cgp_deformer_opts o = cgp_deformer_opts_default();
    o.mode = mode;
    o.precision = prec;
    o.factor = factor;
    o.threads = threads;
    cgp_deformer *d = NULL;
    cgp_error e;
    if (cgp_deformer_create(g->n, g->V, g->m, g->F, nh, h, &o, &d, &e) != CGP_OK) {
        fprintf(stderr, "create failed: %s\n", e.msg);
        exit(1);
    }
    return d;
}

#endif
