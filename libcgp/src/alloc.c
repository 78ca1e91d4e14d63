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

/* ---- the allocation limit (cgp_allocation_limit) ----
 * Each block is [header | user bytes]; the header keeps the requested size so that free can give the bytes
 * back to the budget. It is rounded up to max_align_t so the user pointer keeps the parent's alignment.
 * The counters are plain size_t in the public struct (C++ and C# include cgp.h), updated with the compiler's
 * atomic builtins so that workers of one object, or objects on several threads, may share a limit. */
#define LIMIT_HEADER \
    ((sizeof(size_t) + _Alignof(max_align_t) - 1) / _Alignof(max_align_t) * _Alignof(max_align_t))

#define LIMIT_MAX_NESTING 64

static size_t atomic_get(size_t *p) { return __atomic_load_n(p, __ATOMIC_SEQ_CST); }
static void atomic_sub(size_t *p, size_t v) { __atomic_fetch_sub(p, v, __ATOMIC_SEQ_CST); }

/* Adds v to *p unless that would exceed cap; returns whether it did. */
static int atomic_add_capped(size_t *p, size_t v, size_t cap) {
    size_t now = atomic_get(p);
    for (;;) {
        if (v > cap || now > cap - v) return 0;
        if (__atomic_compare_exchange_n(p, &now, now + v, 1, __ATOMIC_SEQ_CST, __ATOMIC_SEQ_CST)) return 1;
    }
}

static void atomic_raise_to(size_t *p, size_t v) {
    size_t now = atomic_get(p);
    while (now < v && !__atomic_compare_exchange_n(p, &now, v, 1, __ATOMIC_SEQ_CST, __ATOMIC_SEQ_CST)) {
    }
}

static void *limited_alloc(void *user, size_t size) {
    cgp_allocation_limit *lim = user;
    if (size > SIZE_MAX - LIMIT_HEADER) return NULL;
    if (!atomic_add_capped(&lim->allocations, 1, lim->max_allocations)) {
        __atomic_fetch_add(&lim->refused, 1, __ATOMIC_SEQ_CST);
        return NULL;
    }
    if (!atomic_add_capped(&lim->live_bytes, size, lim->max_bytes)) {
        atomic_sub(&lim->allocations, 1);
        __atomic_fetch_add(&lim->refused, 1, __ATOMIC_SEQ_CST);
        return NULL;
    }
    unsigned char *block = cgp_alloc(&lim->parent, LIMIT_HEADER + size);
    if (!block) { /* the parent's own failure: give the reservation back */
        atomic_sub(&lim->live_bytes, size);
        atomic_sub(&lim->allocations, 1);
        return NULL;
    }
    memcpy(block, &size, sizeof size);
    __atomic_fetch_add(&lim->live_allocations, 1, __ATOMIC_SEQ_CST);
    atomic_raise_to(&lim->peak_bytes, atomic_get(&lim->live_bytes));
    return block + LIMIT_HEADER;
}

static void limited_free(void *user, void *ptr) {
    cgp_allocation_limit *lim = user;
    if (!ptr) return;
    unsigned char *block = (unsigned char *)ptr - LIMIT_HEADER;
    size_t size;
    memcpy(&size, block, sizeof size);
    atomic_sub(&lim->live_bytes, size);
    atomic_sub(&lim->live_allocations, 1);
    cgp_free(&lim->parent, block);
}

cgp_status cgp_allocator_limit(cgp_allocation_limit *limit, const cgp_allocator *parent, size_t max_allocations,
                               size_t max_bytes, cgp_allocator *out, cgp_error *err) {
    CGP_CHECK_NOT_NULL(err, limit, "limit");
    CGP_CHECK_NOT_NULL(err, out, "out");
    if (parent && (parent->alloc == NULL) != (parent->free == NULL))
        return cgp_fail(err, CGP_ERR_INVALID_ARG, "parent: alloc and free must both be set or both be NULL");
    /* a parent drawing on this limit itself (directly or through limits over it) would recurse without end on
     * the first allocation: refused (the chain of limits is walked, at most LIMIT_MAX_NESTING deep) */
    const cgp_allocator *up = parent;
    for (int depth = 0; up && up->alloc == limited_alloc; ++depth) {
        const cgp_allocation_limit *of = up->user;
        if (of == limit || depth == LIMIT_MAX_NESTING)
            return cgp_fail(err, CGP_ERR_INVALID_ARG, "parent: draws on this limit itself, or on %d limits",
                            LIMIT_MAX_NESTING);
        up = &of->parent;
    }
    memset(limit, 0, sizeof *limit);
    limit->parent = cgp_allocator_or_default(parent);
    limit->max_allocations = max_allocations;
    limit->max_bytes = max_bytes;
    out->alloc = limited_alloc;
    out->free = limited_free;
    out->user = limit;
    cgp_ok(err);
    return CGP_OK;
}
