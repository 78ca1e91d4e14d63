/* Embedding libcgp in an engine: only <cgp/cgp.h> and the installed library. */
#include <cgp/cgp.h>

#include <stdio.h>
#include <string.h>

int main(int argc, char **argv) {
    (void)argc;
    (void)argv;
    if (cgp_version() != (uint32_t)CGP_VERSION) {
        fprintf(stderr, "header %s does not match library %s\n", CGP_VERSION_STRING, cgp_version_string());
        return 1;
    }
    printf("libcgp %s linked through find_package(cgp)\n", cgp_version_string());
    return 0;
}
