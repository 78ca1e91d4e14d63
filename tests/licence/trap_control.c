/* Control for the run-time trap (check_symbols.py --emit-trap): factorises the 5-point Laplacian of a 30 x 30
 * grid plus the identity (SPD) with CHOLMOD, "supernodal" or "simplicial" as argv[1]. Under the trap the
 * supernodal run must be caught (so the trap sees CHOLMOD's internal calls) and the simplicial one not (so
 * libcgp's setting keeps CHOLMOD out of its Supernodal module). Prints the solve's residual when it gets there. */
#include <cholmod.h>
#include <math.h>
#include <stdio.h>
#include <string.h>

int main(int argc, char **argv) {
    if (argc != 2 || (strcmp(argv[1], "supernodal") && strcmp(argv[1], "simplicial"))) {
        fprintf(stderr, "usage: trap_control supernodal|simplicial\n");
        return 2;
    }
    const SuiteSparse_long g = 30, n = g * g;
    cholmod_common cm;
    cholmod_l_start(&cm);
    cm.print = 0;
    cm.supernodal = strcmp(argv[1], "supernodal") ? CHOLMOD_SIMPLICIAL : CHOLMOD_SUPERNODAL;
    cholmod_triplet *T = cholmod_l_allocate_triplet(n, n, 3 * n, 1, CHOLMOD_REAL, &cm); /* upper part */
    SuiteSparse_long *Ti = T->i, *Tj = T->j, t = 0;
    double *Tx = T->x;
    for (SuiteSparse_long y = 0; y < g; ++y)
        for (SuiteSparse_long x = 0; x < g; ++x) {
            SuiteSparse_long v = y * g + x;
            Ti[t] = v; Tj[t] = v; Tx[t++] = 5.0;
            if (x + 1 < g) { Ti[t] = v; Tj[t] = v + 1; Tx[t++] = -1.0; }
            if (y + 1 < g) { Ti[t] = v; Tj[t] = v + g; Tx[t++] = -1.0; }
        }
    T->nnz = (size_t)t;
    cholmod_sparse *A = cholmod_l_triplet_to_sparse(T, (size_t)t, &cm);
    cholmod_factor *L = cholmod_l_analyze(A, &cm);
    cholmod_l_factorize(A, L, &cm);
    cholmod_dense *b = cholmod_l_ones(n, 1, CHOLMOD_REAL, &cm);
    cholmod_dense *x = cholmod_l_solve(CHOLMOD_A, L, b, &cm);
    /* residual of the interior-free row 0: 5 x0 - x1 - x30 = 1 */
    const double *xv = x->x;
    double r = fabs(5 * xv[0] - xv[1] - xv[g] - 1.0);
    printf("%s factor (is_super %d), residual of row 0 %.3g\n", argv[1], L->is_super, r);
    int ok = cm.status == CHOLMOD_OK && r < 1e-12 && (L->is_super != 0) == (cm.supernodal == CHOLMOD_SUPERNODAL);
    cholmod_l_free_dense(&x, &cm);
    cholmod_l_free_dense(&b, &cm);
    cholmod_l_free_factor(&L, &cm);
    cholmod_l_free_sparse(&A, &cm);
    cholmod_l_free_triplet(&T, &cm);
    cholmod_l_finish(&cm);
    return ok ? 0 : 1;
}
