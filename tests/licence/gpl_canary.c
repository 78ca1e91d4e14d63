/* Negative control for check_symbols.py: an object that calls a GPL-only CHOLMOD function (MatrixOps'
 * cholmod_l_ssmult, which deformer.c used before it assembled its matrices itself). Compiled, never linked. */
#include <cholmod.h>

cholmod_sparse *licence_canary(cholmod_sparse *A, cholmod_sparse *B, cholmod_common *cm);
cholmod_sparse *licence_canary(cholmod_sparse *A, cholmod_sparse *B, cholmod_common *cm) {
    return cholmod_l_ssmult(A, B, 0, 1, 1, cm);
}
