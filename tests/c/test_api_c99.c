/* The public header alone must compile as strict C99 and link (nothing from internal.h here). */
#include "cgp/cgp.h"

#include <stdio.h>
#include <string.h>

int main(void) {
    cgp_error err;
    memset(&err, 0, sizeof err);
    if (cgp_version() != (uint32_t)CGP_VERSION) return 1;
    if (strcmp(cgp_status_string(CGP_OK), "ok") != 0) return 1;
    printf("libcgp %s: C99 header test ok\n", cgp_version_string());
    return 0;
}
