#!/usr/bin/env bash
# The engine runtime's binary: (1) it references nothing beyond libc, libm and the compiler's own runtime
# (libgcc's CPU-feature probe for the SIMD kernels); (2) the shared library, stripped, is at most 200 KB
# on x86-64; (3) it defines every function cgp_runtime.h declares and exports nothing else.
# Usage: check_runtime_lib.sh libcgp_runtime.a libcgp_runtime.so include_dir build_include_dir
set -euo pipefail
static_lib=$1 shared_lib=$2 inc=$3 binc=$4
fail=0
# libc / libm functions a C11 library may use (anything else, e.g. dgemm_, cholmod_*, nlopt_*, GOMP_*,
# omp_*, pthread_*, is a dependency the runtime must not have)
allowed='^(malloc|calloc|realloc|free|memcpy|memmove|memset|memcmp|memchr|strlen|strcmp|strncmp|strchr|strerror|strtoul|strtod|snprintf|vsnprintf|fopen|fclose|fread|fwrite|fseek|ftell|fgets|fflush|ferror|rename|unlink|remove|stat|fstat|open|fdopen|fchmod|fsync|mkstemp|close|write|read|__errno_location|__stack_chk_fail|abort|qsort|sqrt|exp|exp2|log|log2|pow|fabs|fma|fmaf|fmax|fmin|floor|ceil|sin|cos|atan2|acos|hypot|round|lround|__cpu_indicator_init|__cpu_model|_GLOBAL_OFFSET_TABLE_|__gmon_start__|_ITM_deregisterTMCloneTable|_ITM_registerTMCloneTable|__cxa_finalize)$'
defined=$(nm --defined-only "$static_lib" 2>/dev/null | awk 'NF==3 {print $3}' | sort -u)
undefined=$(nm -u "$static_lib" 2>/dev/null | awk '$1 == "U" {print $2}' | sort -u | comm -23 - <(echo "$defined"))
bad=$(echo "$undefined" | sed 's/@.*//' | grep -Ev "$allowed" | grep -v '^$' || true)
echo "undefined symbols of $(basename "$static_lib"): $(echo "$undefined" | wc -w) ($(echo $undefined | tr '\n' ' '))"
if [ -n "$bad" ]; then echo "FAIL: references beyond libc/libm: $bad"; fail=1; fi
shared_bad=$(nm -D -u "$shared_lib" | awk '{print $NF}' | sed 's/@.*//' | grep -Ev "$allowed" || true)
if [ -n "$shared_bad" ]; then echo "FAIL: the shared library references: $shared_bad"; fail=1; fi
needed=$(readelf -d "$shared_lib" | awk '/NEEDED/ {print $NF}' | tr -d '[]' | tr '\n' ' ')
echo "NEEDED of $(basename "$shared_lib"): $needed"
for lib in $needed; do
  case "$lib" in libc.so.*|libm.so.*|ld-linux*) ;; *) echo "FAIL: links $lib"; fail=1;; esac
done
tmp=$(mktemp)
strip -o "$tmp" "$shared_lib"
size=$(stat -c %s "$tmp")
rm -f "$tmp"
echo "stripped size of $(basename "$shared_lib"): $size bytes ($((size / 1024)) KB; limit 200 KB)"
if [ "$size" -gt $((200 * 1024)) ]; then echo "FAIL: larger than 200 KB"; fail=1; fi
# the header's functions against the library's exports
declared=$(echo '#include "cgp/cgp_runtime.h"' | ${CC:-cc} -E -P -I "$inc" -I "$binc" -x c - |
           grep -oE '\bcgp_[a-z0-9_]+ *\(' | sed 's/ *($//' | sort -u)
exported=$(nm -D --defined-only "$shared_lib" | awk '$2 == "T" {print $3}' | sort -u)
missing=$(comm -23 <(echo "$declared") <(echo "$exported"))
extra=$(comm -13 <(echo "$declared") <(echo "$exported"))
echo "cgp_runtime.h declares $(echo "$declared" | wc -l) functions; the library exports $(echo "$exported" | wc -l)"
if [ -n "$missing" ]; then echo "FAIL: declared but not in the runtime: $missing"; fail=1; fi
if [ -n "$extra" ]; then echo "FAIL: exported but not declared by cgp_runtime.h: $extra"; fail=1; fi
[ $fail -eq 0 ] && echo OK
exit $fail
