/* Prints the sizes and field offsets of the cgp.h structs that bindings/csharp passes by value, one
 * "name value" per line, for CgpTest.exe's layout check (the C# mirrors must agree with this compiler). */
#include <stddef.h>
#include <stdio.h>

#include "cgp/cgp.h"

#define SIZE(T) printf("%s %zu\n", #T, sizeof(T))
#define OFF(T, f) printf("%s.%s %zu\n", #T, #f, offsetof(T, f))

int main(void)
{
    SIZE(cgp_error);
    OFF(cgp_error, msg);
    SIZE(cgp_solver_opts);
    OFF(cgp_solver_opts, penalty);
    OFF(cgp_solver_opts, max_rounds);
    OFF(cgp_solver_opts, length_scale);
    OFF(cgp_solver_opts, exact_fixing);
    OFF(cgp_solver_opts, precondition);
    OFF(cgp_solver_opts, allocator);
    OFF(cgp_solver_opts, parallel_for);
    SIZE(cgp_editor_opts);
    OFF(cgp_editor_opts, use_guard);
    OFF(cgp_editor_opts, solver);
    OFF(cgp_editor_opts, stretch);
    OFF(cgp_editor_opts, bend);
    OFF(cgp_editor_opts, deformer_mode);
    OFF(cgp_editor_opts, vertex_type);
    OFF(cgp_editor_opts, threads);
    OFF(cgp_editor_opts, allocator);
    OFF(cgp_editor_opts, parallel_for);
    SIZE(cgp_rig_solve_opts);
    OFF(cgp_rig_solve_opts, smooth);
    OFF(cgp_rig_solve_opts, sparsity);
    OFF(cgp_rig_solve_opts, max_iterations);
    SIZE(cgp_constraint_params);
    OFF(cgp_constraint_params, weight);
    OFF(cgp_constraint_params, frame_begin);
    OFF(cgp_constraint_params, frame_end);
    OFF(cgp_constraint_params, tolerance);
    OFF(cgp_constraint_params, scale);
    SIZE(cgp_solve_report);
    OFF(cgp_solve_report, all_met);
    OFF(cgp_solve_report, blend);
    OFF(cgp_solve_report, objective);
    OFF(cgp_solve_report, weight);
    OFF(cgp_solve_report, residual);
    OFF(cgp_solve_report, active);
    OFF(cgp_solve_report, met);
    OFF(cgp_solve_report, requested);
    SIZE(cgp_editor_report);
    OFF(cgp_editor_report, variance);
    OFF(cgp_editor_report, solve);
    OFF(cgp_editor_report, novelty);
    SIZE(cgp_rig_report);
    OFF(cgp_rig_report, iterations);
    OFF(cgp_rig_report, n_upper);
    return 0;
}
