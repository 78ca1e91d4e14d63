/* Allocation through an optional per-object allocator (no process-global hooks). */
#include "internal.h"

#include <stdint.h>
#include <stdlib.h>
#include <string.h>

cgp_allocator cgp_allocator_or_default(const cgp_allocator *a) {
    cgp_allocator out = {NULL, NULL, NULL};
    if (a && a->alloc && a->free) out = *a;
    return out;
}

void *cgp_alloc(const cgp_allocator *a, size_t size) {
    if (size == 0) size = 1; /* a valid, freeable pointer even for empty arrays */
    if (a && a->alloc && a->free) return a->alloc(a->user, size);
    return malloc(size);
}

void *cgp_alloc_array(const cgp_allocator *a, size_t count, size_t size) {
    if (size != 0 && count > SIZE_MAX / size) return NULL;
    return cgp_alloc(a, count * size);
}

void *cgp_calloc_array(const cgp_allocator *a, size_t count, size_t size) {
    void *p = cgp_alloc_array(a, count, size);
    if (p) memset(p, 0, count * size);
    return p;
}

void cgp_free(const cgp_allocator *a, void *ptr) {
    if (!ptr) return;
    if (a && a->alloc && a->free) a->free(a->user, ptr);
    else free(ptr);
}
