/* Force-included into every C file of the wasm32-wasi build (cmake/wasm32-wasi.cmake). WASI has no chmod and
 * no temporary files, so wasi-libc leaves mkstemp and fchmod undeclared; the runtime's atomic file writer
 * (serial.c, behind face and style saving) calls both. The module never writes files (its exports load from
 * memory and edit), so wasi_compat.c defines them to fail with ENOSYS: a save reached any other way returns
 * CGP_ERR_IO with that reason instead of misbehaving. */
#ifndef CGP_WASI_COMPAT_H
#define CGP_WASI_COMPAT_H
#include <sys/types.h>
int mkstemp(char *template_path);
int fchmod(int fd, mode_t mode);
#endif
