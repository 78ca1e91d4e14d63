/* Status codes, error messages and the library version. */
#include "internal.h"

#include <stdio.h>
#include <string.h>

const char *cgp_status_string(cgp_status status) {
    switch (status) {
    case CGP_OK: return "ok";
    case CGP_ERR_INVALID_ARG: return "invalid argument";
    case CGP_ERR_NONFINITE: return "non-finite value (NaN or Inf)";
    case CGP_ERR_OUT_OF_MEMORY: return "out of memory";
    case CGP_ERR_NOT_POSDEF: return "matrix not positive definite";
    case CGP_ERR_NO_CONVERGENCE: return "no convergence";
    case CGP_ERR_CANCELLED: return "cancelled";
    case CGP_ERR_UNINITIALIZED_OPTS: return "options not initialised by their *_opts_default()";
    case CGP_ERR_BAD_STATE: return "handle not in a state for this call";
    case CGP_ERR_IO: return "input/output error";
    case CGP_ERR_BAD_FORMAT: return "damaged or unrecognised file";
    case CGP_ERR_UNSUPPORTED_VERSION: return "file written by a newer libcgp";
    case CGP_ERR_INTERNAL: return "internal error";
    }
    return "unknown status";
}

uint32_t cgp_version(void) { return (uint32_t)CGP_VERSION; }

const char *cgp_version_string(void) { return CGP_VERSION_STRING; }

cgp_status cgp_fail(cgp_error *err, cgp_status status, const char *fmt, ...) {
    if (err) {
        err->status = status;
        va_list ap;
        va_start(ap, fmt);
        int n = vsnprintf(err->msg, sizeof err->msg, fmt, ap);
        va_end(ap);
        if (n < 0) snprintf(err->msg, sizeof err->msg, "%s", cgp_status_string(status));
    }
    return status;
}

void cgp_ok(cgp_error *err) {
    if (err) {
        err->status = CGP_OK;
        err->msg[0] = '\0';
    }
}
