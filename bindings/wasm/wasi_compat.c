/* The two POSIX calls WASI lacks, failing cleanly (see wasi_compat.h). */
#include <errno.h>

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
