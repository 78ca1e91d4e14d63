/*
 * libcgp_runtime: the engine runtime's API, the subset of cgp.h that libcgp_runtime implements.
 *
 * libcgp_runtime (CMake target cgp::runtime) is C11 and libm only: no BLAS, LAPACK, CHOLMOD, nlopt or
 * OpenMP, and no threads of its own: batch calls run on the calling thread, or on the caller's parallel-for
 * (cgp_parallel_for in the opts: an engine's job system), to which a thread count gives that many lanes
 * (workspaces; threads = 0 means 1, at most 256). It applies saved styles:
 * style files (cgp_style_load, cgp_style_load_memory), face files (cgp_face_load, cgp_face_load_memory),
 * the editor per frame and per sequence (cgp_editor_create for markers only, cgp_editor_create_face for the
 * mesh; retarget, region encode, GP mean and variance, guard, constrained solve by LM and the closed form,
 * delta decode, the mesh by the basis in float32/float64/float16 with the AVX2/AVX-512 kernels and the portable
 * ones), the weight path (cgp_rig_*, cgp_editor_*_weights), and the building blocks they use (GP predict,
 * region encode/decode, the solver, the deformer of a face). Results are bit-identical to the full library,
 * which compiles the same functions from the same sources.
 *
 * Left out (declared only by cgp.h; the full library, libcgp, has them): fitting (cgp_gp_fit, cgp_gp_nlml,
 * cgp_region_model_fit, cgp_region_model_augment), factorising a mesh (cgp_deformer_create, cgp_face_create,
 * and cgp_editor_create with a rest mesh, which fails with CGP_ERR_INVALID_ARG in the runtime), writing face
 * files (cgp_face_save*), and the solver methods CGP_SOLVER_SLSQP / CGP_SOLVER_HARD (nlopt; refused with
 * CGP_ERR_INVALID_ARG). Every check of the full library is kept, with the same statuses and messages.
 *
 * Thread rules are those of cgp.h: a handle is used by one thread at a time; loaded styles and faces are
 * read-only and may be shared by editors on many threads; engines parallelise over characters or frames
 * with their own job system.
 */
#ifndef CGP_RUNTIME_H
#define CGP_RUNTIME_H

#ifndef CGP_RUNTIME_API
#define CGP_RUNTIME_API 1
#endif
#include "cgp/cgp.h"

#endif /* CGP_RUNTIME_H */
