/* Multi-level constraint lists (paper section 3.3): built by C calls, validated at add time. */
#include "solver_internal.h"

#include <string.h>

cgp_constraint_params cgp_constraint_params_default(void) {
    cgp_constraint_params params;
    memset(&params, 0, sizeof params);
    params.guard = CGP_OPTS_GUARD;
    params.weight = 1.0;
    params.frame_begin = 0;
    params.frame_end = CGP_FRAME_END;
    params.tolerance = 0.0;
    params.scale = 0.0;
    return params;
}

cgp_status cgp_constraints_create(const cgp_allocator *allocator, cgp_constraints **out, cgp_error *err) {
    CGP_CHECK_NOT_NULL(err, out, "out");
    *out = NULL;
    cgp_allocator a = cgp_allocator_or_default(allocator);
    cgp_constraints *c = cgp_calloc_array(&a, 1, sizeof *c);
    if (c == NULL) return cgp_fail(err, CGP_ERR_OUT_OF_MEMORY, "cgp_constraints_create: out of memory");
    c->alloc = a;
    *out = c;
    cgp_ok(err);
    return CGP_OK;
}

void cgp_constraints_destroy(cgp_constraints *c) {
    if (c == NULL) return;
    for (size_t i = 0; i < c->n; ++i) {
        cgp_free(&c->alloc, c->items[i].targets);
        cgp_free(&c->alloc, c->items[i].mask);
        cgp_free(&c->alloc, c->items[i].offset);
    }
    cgp_allocator a = c->alloc;
    cgp_free(&a, c);
}

size_t cgp_constraints_count(const cgp_constraints *c) { return c ? c->n : 0; }

/* Validates the common parameters and the list's capacity, and starts a new item (not yet counted). */
static cgp_status begin_item(cgp_constraints *c, const cgp_constraint_params *params, const char *what,
                             cgp_constraint *item, cgp_error *err) {
    CGP_CHECK_NOT_NULL(err, c, "constraints");
    if (c->n >= CGP_SOLVER_MAX_CONSTRAINTS)
        return cgp_fail(err, CGP_ERR_INVALID_ARG, "%s: the list already holds the maximum of %d constraints",
                        what, CGP_SOLVER_MAX_CONSTRAINTS);
    cgp_constraint_params p;
    if (params == NULL) {
        p = cgp_constraint_params_default();
    } else {
        CGP_TRY(cgp_check_guard(params->guard, "params", err));
        p = *params;
    }
    if (!isfinite(p.weight))
        return cgp_fail(err, CGP_ERR_NONFINITE, "%s: params.weight is %s", what, isnan(p.weight) ? "NaN" : "Inf");
    if (p.weight < 0.0) return cgp_fail(err, CGP_ERR_INVALID_ARG, "%s: params.weight = %g is negative", what, p.weight);
    if (p.frame_begin < 0)
        return cgp_fail(err, CGP_ERR_INVALID_ARG, "%s: params.frame_begin = %lld is negative", what,
                        (long long)p.frame_begin);
    if (p.frame_end <= p.frame_begin)
        return cgp_fail(err, CGP_ERR_INVALID_ARG, "%s: params frame range [%lld, %lld) is empty", what,
                        (long long)p.frame_begin, (long long)p.frame_end);
    if (!isfinite(p.tolerance) || p.tolerance < 0.0)
        return cgp_fail(err, isfinite(p.tolerance) ? CGP_ERR_INVALID_ARG : CGP_ERR_NONFINITE,
                        "%s: params.tolerance = %g must be finite and >= 0", what, p.tolerance);
    if (!isfinite(p.scale) || p.scale < 0.0)
        return cgp_fail(err, isfinite(p.scale) ? CGP_ERR_INVALID_ARG : CGP_ERR_NONFINITE,
                        "%s: params.scale = %g must be finite and >= 0", what, p.scale);
    memset(item, 0, sizeof *item);
    item->weight = p.weight;
    item->frame_begin = p.frame_begin;
    item->frame_end = p.frame_end;
    item->tolerance = p.tolerance;
    item->scale = p.scale;
    return CGP_OK;
}

static cgp_status push(cgp_constraints *c, const cgp_constraint *item, cgp_error *err) {
    c->items[c->n++] = *item;
    cgp_ok(err);
    return CGP_OK;
}

cgp_status cgp_constraints_add_keep_speech(cgp_constraints *c, const cgp_constraint_params *params,
                                           cgp_error *err) {
    cgp_constraint it;
    CGP_TRY(begin_item(c, params, "keep_speech", &it, err));
    it.kind = CGP_CONSTRAINT_KEEP_SPEECH;
    return push(c, &it, err);
}

cgp_status cgp_constraints_add_keep_expression(cgp_constraints *c, const cgp_constraint_params *params,
                                               cgp_error *err) {
    cgp_constraint it;
    CGP_TRY(begin_item(c, params, "keep_expression", &it, err));
    it.kind = CGP_CONSTRAINT_KEEP_EXPRESSION;
    return push(c, &it, err);
}

cgp_status cgp_constraints_add_keep_offset(cgp_constraints *c, cgp_constraint_kind kind, const double *offset,
                                          size_t n_features, const cgp_constraint_params *params, cgp_error *err) {
    cgp_constraint it;
    CGP_TRY(begin_item(c, params, "keep_offset", &it, err));
    if (kind != CGP_CONSTRAINT_KEEP_SPEECH && kind != CGP_CONSTRAINT_KEEP_EXPRESSION)
        return cgp_fail(err, CGP_ERR_INVALID_ARG, "keep_offset: kind = %d is not CGP_CONSTRAINT_KEEP_SPEECH or "
                        "CGP_CONSTRAINT_KEEP_EXPRESSION", (int)kind);
    CGP_CHECK_NOT_NULL(err, offset, "offset");
    if (n_features == 0) return cgp_fail(err, CGP_ERR_INVALID_ARG, "keep_offset: n_features must be > 0");
    CGP_TRY(cgp_check_finite(offset, n_features, "offset", err));
    it.kind = kind;
    it.offset = cgp_alloc_array(&c->alloc, n_features, sizeof *it.offset);
    if (it.offset == NULL) return cgp_fail(err, CGP_ERR_OUT_OF_MEMORY, "keep_offset: out of memory");
    memcpy(it.offset, offset, n_features * sizeof *it.offset);
    it.n_offset = n_features;
    return push(c, &it, err);
}

cgp_status cgp_constraints_add_regions(cgp_constraints *c, const int *allowed, size_t n_regions,
                                       const cgp_constraint_params *params, cgp_error *err) {
    cgp_constraint it;
    CGP_TRY(begin_item(c, params, "regions", &it, err));
    CGP_CHECK_NOT_NULL(err, allowed, "allowed");
    if (n_regions == 0) return cgp_fail(err, CGP_ERR_INVALID_ARG, "regions: n_regions must be > 0");
    it.kind = CGP_CONSTRAINT_REGIONS;
    it.mask = cgp_alloc_array(&c->alloc, n_regions, sizeof *it.mask);
    if (it.mask == NULL) return cgp_fail(err, CGP_ERR_OUT_OF_MEMORY, "regions: out of memory");
    for (size_t r = 0; r < n_regions; ++r) it.mask[r] = allowed[r] != 0;
    it.n_mask = n_regions;
    return push(c, &it, err);
}

cgp_status cgp_constraints_add_timeline(cgp_constraints *c, int64_t start, int64_t end, int64_t ease,
                                        cgp_error *err) {
    cgp_constraint it;
    CGP_TRY(begin_item(c, NULL, "timeline", &it, err));
    if (start < 0) return cgp_fail(err, CGP_ERR_INVALID_ARG, "timeline: start = %lld is negative", (long long)start);
    if (end <= start)
        return cgp_fail(err, CGP_ERR_INVALID_ARG, "timeline: end = %lld must be > start = %lld", (long long)end,
                        (long long)start);
    if (ease < 0) return cgp_fail(err, CGP_ERR_INVALID_ARG, "timeline: ease = %lld is negative", (long long)ease);
    it.kind = CGP_CONSTRAINT_TIMELINE;
    it.frame_begin = start;
    it.frame_end = end;
    it.ease = ease;
    return push(c, &it, err);
}

cgp_status cgp_constraints_add_marker_distance(cgp_constraints *c, size_t a, size_t b, double value,
                                               cgp_distance_mode mode, const cgp_constraint_params *params,
                                               cgp_error *err) {
    cgp_constraint it;
    CGP_TRY(begin_item(c, params, "marker_distance", &it, err));
    if (a == b) return cgp_fail(err, CGP_ERR_INVALID_ARG, "marker_distance: markers a and b are both %zu", a);
    if (!isfinite(value)) return cgp_fail(err, CGP_ERR_NONFINITE, "marker_distance: value is %s", isnan(value) ? "NaN" : "Inf");
    if (value < 0.0) return cgp_fail(err, CGP_ERR_INVALID_ARG, "marker_distance: value = %g is negative", value);
    if (mode != CGP_DISTANCE_ABSOLUTE && mode != CGP_DISTANCE_RELATIVE)
        return cgp_fail(err, CGP_ERR_INVALID_ARG, "marker_distance: mode = %d is not a cgp_distance_mode", (int)mode);
    it.kind = CGP_CONSTRAINT_MARKER_DISTANCE;
    it.a = a;
    it.b = b;
    it.value = value;
    it.mode = mode;
    return push(c, &it, err);
}

cgp_status cgp_constraints_add_marker_position(cgp_constraints *c, size_t marker, const double *target,
                                               const cgp_constraint_params *params, cgp_error *err) {
    cgp_constraint it;
    CGP_TRY(begin_item(c, params, "marker_position", &it, err));
    CGP_CHECK_NOT_NULL(err, target, "target");
    CGP_TRY(cgp_check_finite(target, 3, "marker_position: target", err));
    it.kind = CGP_CONSTRAINT_MARKER_POSITION;
    it.a = marker;
    memcpy(it.target, target, sizeof it.target);
    return push(c, &it, err);
}

cgp_status cgp_constraints_add_marker_trajectory(cgp_constraints *c, size_t marker, int64_t start, size_t count,
                                                 const double *targets, const cgp_constraint_params *params,
                                                 cgp_error *err) {
    cgp_constraint it;
    CGP_TRY(begin_item(c, params, "marker_trajectory", &it, err));
    CGP_CHECK_NOT_NULL(err, targets, "targets");
    if (it.frame_begin != 0 || it.frame_end != CGP_FRAME_END)
        return cgp_fail(err, CGP_ERR_INVALID_ARG,
                        "marker_trajectory: leave the params frame range at its default (start and count set it)");
    if (start < 0) return cgp_fail(err, CGP_ERR_INVALID_ARG, "marker_trajectory: start = %lld is negative", (long long)start);
    if (count == 0) return cgp_fail(err, CGP_ERR_INVALID_ARG, "marker_trajectory: count must be > 0");
    if (count > (size_t)(INT64_MAX / 4) || (int64_t)count > INT64_MAX - start)
        return cgp_fail(err, CGP_ERR_INVALID_ARG, "marker_trajectory: count = %zu is too large", count);
    size_t n;
    CGP_TRY(cgp_check_mul(count, 3, &n, "marker_trajectory: targets", err));
    CGP_TRY(cgp_check_finite(targets, n, "marker_trajectory: targets", err));
    it.kind = CGP_CONSTRAINT_MARKER_TRAJECTORY;
    it.a = marker;
    it.frame_begin = start;
    it.frame_end = start + (int64_t)count;
    it.count = count;
    it.targets = cgp_alloc_array(&c->alloc, n, sizeof(double));
    if (it.targets == NULL) return cgp_fail(err, CGP_ERR_OUT_OF_MEMORY, "marker_trajectory: out of memory");
    memcpy(it.targets, targets, n * sizeof(double));
    return push(c, &it, err);
}
