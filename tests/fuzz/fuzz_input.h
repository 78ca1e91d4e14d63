/* Shared by the fuzz targets: the file bytes of one input. Its first byte chooses whether the trailing CRC-32
 * is patched to match the rest (so the fuzzer gets past the checksum into the section readers) or left as
 * given; the copy is the caller's to free. */
#ifndef CGP_FUZZ_INPUT_H
#define CGP_FUZZ_INPUT_H

#include "../../libcgp/src/serial.h"

#include <stdint.h>
#include <stdlib.h>
#include <string.h>

static unsigned char *fuzz_file_bytes(const uint8_t *data, size_t size, size_t *file_size) {
    if (size < 1) return NULL;
    int patch_crc = data[0] & 1;
    size -= 1;
    unsigned char *buf = malloc(size ? size : 1);
    if (!buf) return NULL;
    memcpy(buf, data + 1, size);
    if (patch_crc && size >= 8) {
        uint32_t crc = cgp_crc32(buf, size - 4);
        for (int i = 0; i < 4; ++i) buf[size - 4 + i] = (unsigned char)(crc >> (8 * i));
    }
    *file_size = size;
    return buf;
}

#endif
