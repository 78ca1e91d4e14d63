/* Writes a seed corpus for the fuzz targets: valid files made by the library's own writers. */
#define _POSIX_C_SOURCE 200809L
#include "cgp/cgp.h"
#include "../../libcgp/src/serial.h"

#include <stdio.h>
#include <stdlib.h>

static int write_seed(const char *dir, const char *name, unsigned char mode, const cgp_writer *w) {
    char path[1024];
    snprintf(path, sizeof path, "%s/%s", dir, name);
    FILE *f = fopen(path, "wb");
    if (!f) return 1;
    fputc(mode, f);
    fwrite(w->data, 1, w->size, f);
    return fclose(f) != 0;
}

int main(int argc, char **argv) {
    if (argc != 2) {
        fprintf(stderr, "usage: %s CORPUS_DIR\n", argv[0]);
        return 2;
    }
    cgp_writer body, file;
    cgp_writer_init(&body, NULL);
    cgp_write_u64(&body, 3);
    double v[3] = {1.0, 2.0, 3.0};
    cgp_write_f64s(&body, v, 3);
    cgp_write_string(&body, "mouth");
    cgp_section s[2] = {{CGP_FOURCC('D', 'A', 'T', 'A'), 1, body.data, body.size},
                        {CGP_FOURCC('M', 'E', 'T', 'A'), 1, body.data, body.size}};
    int bad = 0;
    const uint32_t kinds[3] = {CGP_FOURCC('T', 'E', 'S', 'T'), CGP_FOURCC('R', 'E', 'G', 'M'),
                               CGP_FOURCC('S', 'T', 'Y', 'L')};
    for (int k = 0; k < 3; ++k) {
        cgp_writer_init(&file, NULL);
        cgp_container_write(&file, kinds[k], s, 2);
        char name[32];
        snprintf(name, sizeof name, "container_%d", k);
        bad |= write_seed(argv[1], name, 1, &file);
        cgp_writer_free(&file);
    }
    cgp_writer_free(&body);
    return bad;
}
