/* Private to solver.c and constraints.c: the constraint list's layout. */
#ifndef CGP_SOLVER_INTERNAL_H
#define CGP_SOLVER_INTERNAL_H

#include "internal.h"

typedef struct cgp_constraint {
    cgp_constraint_kind kind;
    double weight, tolerance, scale;
    int64_t frame_begin, frame_end; /* half-open; timelines and trajectories store their range here */
    int64_t ease;                   /* timeline */
    size_t a, b;                    /* markers (position / trajectory use a) */
    double value;                   /* distance */
    cgp_distance_mode mode;         /* distance */
    double target[3];               /* position */
    size_t count;                   /* trajectory */
    double *targets;                /* trajectory, count x 3 */
    int *mask;                      /* regions: allowed flags */
    size_t n_mask;
    double *offset;                 /* keep with an offset: the held features go to x + offset (NULL: x) */
    size_t n_offset;
} cgp_constraint;

struct cgp_constraints {
    cgp_allocator alloc;
    size_t n;
    cgp_constraint items[CGP_SOLVER_MAX_CONSTRAINTS];
};

#endif
