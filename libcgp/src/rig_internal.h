/* The inverse rig's internal entry points, shared by rig.c and the editor's weights path (editor.c). */
#ifndef CGP_RIG_INTERNAL_H
#define CGP_RIG_INTERNAL_H

#include "cgp/cgp.h"

/* markers m (3M) = n + D^T w, no validation. */
void cgp_rig_forward(const cgp_rig *rig, const double *w, double *m);
/* The solve opts validated against the rig (NULL = defaults) into *out. */
cgp_status cgp_rig_check_solve_opts(const cgp_rig *rig, const cgp_rig_solve_opts *in, cgp_rig_solve_opts *out,
                                    cgp_error *err);
/* cgp_rig_solve_frame without validation (opts already checked). */
cgp_status cgp_rig_solve_core(const cgp_rig *rig, cgp_rig_scratch *s, const double *markers, const double *warm,
                              const double *target, const cgp_rig_solve_opts *o, double *w_out,
                              cgp_rig_report *rep, cgp_error *err);
/* Clips w (K) into the rig's bounds; with rep, also the report of w at markers (3M): the RMS marker residual as
 * cgp_rig_report's and where w sits in the bounds (iterations 0), on the scratch's buffers (its factor kept);
 * markers NULL: w is the scratch's own (the solve that just ended, whose report this then is). */
void cgp_rig_clip_report(const cgp_rig *rig, cgp_rig_scratch *s, double *w, const double *markers,
                         cgp_rig_report *rep);
/* Drops the factorisation a scratch keeps between frames, so the next solve does not depend on earlier ones. */
void cgp_rig_scratch_forget(cgp_rig_scratch *s);
/* Where a caller's sequence solve runs: the executor and team of its parallel loops (as cgp_parallel_chunks takes
 * them: the editor's, not the rig's own), the number of its frame 0 in a failure's "frame N: ..." (the
 * caller's frame index), and its progress callback (NULL: none), asked between blocks of ~256 frames with
 * (units_before + frames solved) / (units_before + frames x passes + units_after): units_before is the caller's
 * work done before the solve (the editor's markers pass), units_after its work after it (the mesh step). */
typedef struct cgp_rig_exec {
    const cgp_parallel_for *pf;
    struct cgp_team *team;
    int64_t first_frame;
    cgp_progress_fn progress;
    void *progress_user;
    size_t units_before, units_after;
} cgp_rig_exec;
/* cgp_rig_solve_sequence's work on caller-made scratches (nt of them; pass1: frames x K when o->smooth > 0), run
 * as ex says. */
cgp_status cgp_rig_solve_frames(const cgp_rig *rig, cgp_rig_scratch **scratch, int nt, size_t frames,
                                const double *markers, const cgp_rig_solve_opts *o, double *pass1, double *W,
                                cgp_rig_report *reps, const cgp_rig_exec *ex, cgp_error *err);

#endif /* CGP_RIG_INTERNAL_H */
