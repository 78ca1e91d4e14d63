/* A wavy nx x ny grid mesh in [0,1]^2 (z = a bump, x and y jittered by 0.01), two triangles per cell with
 * alternating diagonals: the deformer's test mesh, written once for test_deformer.c and test_threads.c. Each
 * caller passes its own splitmix seed, so its data stay its own. Header-only, like fixtures.h. */
#ifndef CGP_TEST_GRID_MESH_H
#define CGP_TEST_GRID_MESH_H

#include "splitmix.h"

#include <math.h>
#include <stdint.h>
#include <stdlib.h>

typedef struct mesh {
    size_t n, m;
    double *V;
    int64_t *F;
} mesh;

static mesh make_grid(size_t nx, size_t ny, unsigned long long seed) {
    mesh g = {nx * ny, 2 * (nx - 1) * (ny - 1), NULL, NULL};
    g.V = malloc(3 * g.n * sizeof(double));
    g.F = malloc(3 * g.m * sizeof(int64_t));
    unsigned long long st = seed;
    for (size_t j = 0; j < ny; ++j)
        for (size_t i = 0; i < nx; ++i) {
            double x = (double)i / (double)(nx - 1), y = (double)j / (double)(ny - 1);
            double *v = g.V + 3 * (j * nx + i);
            v[0] = x + 0.02 * (splitmix_uniform(&st) - 0.5);
            v[1] = y + 0.02 * (splitmix_uniform(&st) - 0.5);
            v[2] = 0.2 * sin(3.0 * x) * cos(2.0 * y);
        }
    size_t f = 0;
    for (size_t j = 0; j + 1 < ny; ++j)
        for (size_t i = 0; i + 1 < nx; ++i) {
            int64_t a = (int64_t)(j * nx + i), b = a + 1, c = a + (int64_t)nx, d = c + 1;
            int64_t *F = g.F + 3 * f;
            if ((i + j) % 2) { F[0] = a; F[1] = b; F[2] = d; F[3] = a; F[4] = d; F[5] = c; }
            else { F[0] = a; F[1] = b; F[2] = c; F[3] = b; F[4] = d; F[5] = c; }
            f += 2;
        }
    return g;
}

static void free_mesh(mesh *g) {
    free(g->V);
    free(g->F);
}

#endif
