/* Control for the run-time trap (check_symbols.py --emit-trap) on NLopt: minimises a 5-dimensional quadratic
 * with NLOPT_LD_LBFGS ("lbfgs": LGPL luksan code, which the trap must catch) or NLOPT_LD_SLSQP ("slsqp": BSD,
 * the solver's, which it must not). Prints the minimum found when it gets there. */
#include <math.h>
#include <nlopt.h>
#include <stdio.h>
#include <string.h>

static double quadratic(unsigned n, const double *x, double *grad, void *data) {
    (void)data;
    double f = 0;
    for (unsigned i = 0; i < n; ++i) {
        double r = x[i] - (double)i;
        f += (i + 1.0) * r * r;
        if (grad) grad[i] = 2.0 * (i + 1.0) * r;
    }
    return f;
}

int main(int argc, char **argv) {
    if (argc != 2 || (strcmp(argv[1], "lbfgs") && strcmp(argv[1], "slsqp"))) {
        fprintf(stderr, "usage: trap_control_nlopt lbfgs|slsqp\n");
        return 2;
    }
    nlopt_opt opt = nlopt_create(strcmp(argv[1], "lbfgs") ? NLOPT_LD_SLSQP : NLOPT_LD_LBFGS, 5);
    if (!opt) return 1;
    nlopt_set_min_objective(opt, quadratic, NULL);
    nlopt_set_maxeval(opt, 200);
    nlopt_set_ftol_rel(opt, 1e-12);
    double x[5] = {3, 3, 3, 3, 3}, f = HUGE_VAL;
    nlopt_result rc = nlopt_optimize(opt, x, &f);
    nlopt_destroy(opt);
    printf("%s: rc %d, minimum %.3g at x4 = %.6f\n", argv[1], (int)rc, f, x[4]);
    return rc > 0 && f < 1e-8 ? 0 : 1;
}
