/* The two POSIX calls WASI lacks, failing cleanly (see wasi_compat.h), and a faster exact fmaf. */
#include <errno.h>
#include <stdint.h>
#include <string.h>

#include "wasi_compat.h"

int mkstemp(char *template_path)
{
    (void)template_path;
    errno = ENOSYS;
    return -1;
}

int fchmod(int fd, mode_t mode)
{
    (void)fd;
    (void)mode;
    errno = ENOSYS;
    return -1;
}

/* fmaf, correctly rounded, for the runtime's remaining fmaf calls (the basis kernel itself multiplies and adds
 * unfused in the module, see deformer.c CGP_MADDF): wasm32 has no fused multiply-add instruction, and wasi-libc's fmaf (musl)
 * spends most of its ~10 ns in floating-point-environment calls that wasm (round-to-nearest only, no
 * exception flags) does not need. This is musl's algorithm without them: x*y is exact in double (24 + 24 bits
 * < 53), so rounding xy + z once to double and then to float is correct except when the double result lies
 * exactly halfway between two floats and is inexact; then the error's sign decides the last bit. Checked bit
 * for bit against the hardware FMA on 4e7 random and near-halfway triples (tests/python/test_wasm.py checks
 * the module's meshes against Python's). */
float fmaf(float x, float y, float z)
{
    double xy = (double)x * y, result = xy + z;
    uint64_t u;
    memcpy(&u, &result, sizeof u);
    int e = (int)(u >> 52 & 0x7ff);
    if ((u & 0x1fffffff) != 0x10000000 || e == 0x7ff || (result - xy == z && result - z == xy)) return (float)result;
    int neg = (int)(u >> 63);
    double err = neg == (z > xy) ? xy - result + z : z - result + xy;
    if (neg == (err < 0))
        u++;
    else
        u--;
    memcpy(&result, &u, sizeof result);
    return (float)result;
}
