/* Internal: the deformer's basis in a face file (deformer.c writes and reads it, face.c holds the container),
 * and deformers sharing one basis (each editor of a face gets its own workspaces over the face's W). */
#ifndef CGP_FACE_H
#define CGP_FACE_H

#include "serial.h"

/* Writes a basis-mode deformer: sizes, precision, rest positions, handles, W row-major (CGP_ERR_BAD_STATE in
 * solve mode). */
cgp_status cgp_deformer_write_basis(const cgp_deformer *d, cgp_writer *w, cgp_error *err);
/* Reads what cgp_deformer_write_basis wrote into a basis-mode deformer with workspaces for `threads`
 * threads; every size, index and value is checked (CGP_ERR_BAD_FORMAT naming r->what). */
cgp_status cgp_deformer_read_basis(cgp_reader *r, const cgp_allocator *allocator, int threads, cgp_deformer **out,
                                   cgp_error *err);
/* Copies the rest positions (n_vertices x 3). */
cgp_status cgp_deformer_rest(const cgp_deformer *d, double *out, cgp_error *err);
/* A deformer using src's basis and tables (read-only, by pointer: src must outlive it) with its own
 * workspaces for `threads` threads and its own batch executor *pf (run NULL: libcgp's). */
cgp_status cgp_deformer_share(const cgp_deformer *src, int threads, const cgp_allocator *allocator,
                              const cgp_parallel_for *pf, cgp_deformer **out, cgp_error *err);

/* The face's deformer, read-only (editors share its basis). */
const cgp_deformer *cgp_face_deformer_const(const cgp_face *face);

#endif
