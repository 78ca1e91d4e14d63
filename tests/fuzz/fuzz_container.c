/* libFuzzer target: the file container parser and every section reader it leads to must never crash, leak
 * or read out of bounds, whatever the bytes. The first input byte chooses whether the trailing CRC is patched
 * to match (so the fuzzer gets past the checksum into the section parsers) or left as given. */
#include "cgp/cgp.h"
#include "../../libcgp/src/region_model.h"
#include "../../libcgp/src/serial.h"
#include "fuzz_input.h"

#include <stdint.h>
#include <stdlib.h>
#include <string.h>

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size) {
    unsigned char *buf = fuzz_file_bytes(data, size, &size);
    if (!buf) return 0;
    cgp_section sections[CGP_MAX_SECTIONS];
    size_t n = 0;
    cgp_error err;
    static const uint32_t kinds[] = {CGP_FOURCC('T', 'E', 'S', 'T'), CGP_FOURCC('R', 'E', 'G', 'M'),
                                     CGP_FOURCC('S', 'T', 'Y', 'L')};
    for (size_t k = 0; k < sizeof kinds / sizeof kinds[0]; ++k) {
        if (cgp_container_parse(buf, size, kinds[k], sections, CGP_MAX_SECTIONS, &n, &err) != CGP_OK) continue;
        for (size_t i = 0; i < n; ++i) {
            if (sections[i].tag == CGP_REGION_MODEL_TAG) { /* the real region-model section reader */
                cgp_reader rr;
                cgp_reader_init(&rr, sections[i].data, sections[i].size, "fuzzed region model");
                cgp_region_model *model = NULL;
                if (cgp_region_model_read(&rr, sections[i].version, NULL, &model, &err) == CGP_OK) {
                    size_t m = 0, r = 0, d = 0;
                    if (cgp_region_model_shape(model, &m, &r, &d, &err) == CGP_OK && m > 0 && m < 4096 && d < 4096) {
                        double *x = calloc(3 * m + d + 1, sizeof *x);
                        if (x) {
                            (void)cgp_region_model_encode(model, x, 1, m, x + 3 * m, 1, &err);
                            (void)cgp_region_model_decode(model, x + 3 * m, 1, d, x, 1, &err);
                            free(x);
                        }
                    }
                    cgp_region_model_destroy(model);
                }
            }
            /* Walk every section with the generic reader the model loaders use. */
            cgp_reader r;
            cgp_reader_init(&r, sections[i].data, sections[i].size, "fuzzed section");
            size_t count = cgp_read_count(&r, 1u << 20, sizeof(double));
            double *v = malloc((count ? count : 1) * sizeof *v);
            if (v) {
                cgp_read_f64s(&r, v, count);
                free(v);
            }
            char name[64];
            cgp_read_string(&r, name, sizeof name);
            (void)cgp_reader_finish(&r, &err);
        }
    }
    free(buf);
    return 0;
}
