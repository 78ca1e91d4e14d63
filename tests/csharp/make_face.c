/* Writes the face file of a rest mesh for a style (the authoring library's cgp_face_create + cgp_face_save),
 * for the C# and WebAssembly tests, whose runtime gets its mesh from a face file:
 *   make_face STYLE MESH.bin OUT.cgpf [float64]
 * MESH.bin is examples/embed's CGPR format; the face records the style's layout JSON. Default precision:
 * float32 (the editor's default, as cgp.ThinShellDeformer). */
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "cgp/cgp.h"

int main(int argc, char **argv)
{
    if (argc != 4 && argc != 5) {
        fprintf(stderr, "usage: make_face STYLE MESH.bin OUT.cgpf [float64]\n");
        return 2;
    }
    cgp_error err;
    cgp_style *style = NULL;
    if (cgp_style_load(argv[1], NULL, &style, &err) != CGP_OK) {
        fprintf(stderr, "make_face: %s\n", err.msg);
        return 1;
    }
    FILE *f = fopen(argv[2], "rb");
    if (!f) {
        fprintf(stderr, "make_face: cannot open %s\n", argv[2]);
        return 1;
    }
    char magic[4];
    uint32_t h[3];
    if (fread(magic, 1, 4, f) != 4 || memcmp(magic, "CGPR", 4) != 0 || fread(h, 4, 3, f) != 3) {
        fprintf(stderr, "make_face: %s is not a CGPR file\n", argv[2]);
        return 1;
    }
    size_t n = h[0], nf = h[1], nm = h[2];
    double *V = malloc(n * 3 * sizeof *V);
    int64_t *F = malloc(nf * 3 * sizeof *F), *mv = malloc(nm * sizeof *mv);
    if (!V || !F || !mv || fread(V, sizeof *V, n * 3, f) != n * 3 || fread(F, sizeof *F, nf * 3, f) != nf * 3 ||
        fread(mv, sizeof *mv, nm, f) != nm) {
        fprintf(stderr, "make_face: %s is truncated\n", argv[2]);
        return 1;
    }
    fclose(f);
    cgp_deformer_opts opts;
    cgp_deformer_opts_default(&opts);
    opts.mode = CGP_DEFORMER_MODE_BASIS;
    opts.precision = argc == 5 && strcmp(argv[4], "float64") == 0 ? CGP_DEFORMER_FLOAT64 : CGP_DEFORMER_FLOAT32;
    cgp_face *face = NULL;
    if (cgp_face_create(n, V, nf, F, nm, mv, cgp_style_layout_json(style), &opts, &face, &err) != CGP_OK ||
        cgp_face_save(face, argv[3], &err) != CGP_OK) {
        fprintf(stderr, "make_face: %s\n", err.msg);
        return 1;
    }
    cgp_face_destroy(face);
    cgp_style_destroy(style);
    free(V);
    free(F);
    free(mv);
    return 0;
}
