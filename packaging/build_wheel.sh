#!/usr/bin/env bash
# The manylinux wheel of cgp (`make wheel`): dist/cgp-<version>-<python>-manylinux_*.whl.
#
#   packaging/build_wheel.sh [PYTHON]      (PYTHON: the interpreter to build for, default .venv/bin/python)
#
# 1. CHOLMOD without its GPL-2+ modules (packaging/build_cholmod.sh; cached outside the checkout).
# 2. pip wheel against that CHOLMOD, with scikit-build's build-dir outside the checkout, so it shares nothing
#    with the editable build in build-py/.
# 3. auditwheel repair: copies every library the extension needs that the manylinux policy does not promise
#    (CHOLMOD and its orderings, METIS, NLopt, OpenBLAS, libgfortran, libquadmath, libgomp) into cgp.libs/ and
#    points the extension's RPATH there; each stays a separate shared library.
# 4. The copyright and licence files of what was bundled go into cgp/licenses/ (the LGPL-2.1 and the GCC
#    Runtime Library Exception ask for their notices to travel with the binaries).
# The wheel's size and auditwheel's verdict are printed at the end.
set -euo pipefail
ROOT=$(cd "$(dirname "$0")/.." && pwd)
PY=${1:-$ROOT/.venv/bin/python}
CACHE=${CGP_WHEEL_CACHE:-${XDG_CACHE_HOME:-$HOME/.cache}/cgp-wheel}
DIST=${CGP_WHEEL_DIST:-$ROOT/dist}
PREFIX=$CACHE/cholmod-ngpl
export PATH="$(dirname "$PY"):$PATH"          # patchelf and auditwheel from the venv
export CGP_WHEEL_CACHE=$CACHE

[ -f "$ROOT/python/cgp/studio/static/app.js" ] || {
  echo "build_wheel: the studio page is not built (python/cgp/studio/static/app.js); run make setup" >&2; exit 1; }
"$ROOT/packaging/build_cholmod.sh" "$PREFIX"

RAW=$CACHE/raw-wheel
rm -rf "$RAW" && mkdir -p "$RAW" "$DIST"
echo "build_wheel: pip wheel (build-dir $CACHE/build)"
# FindCHOLMOD's cache variables point at the NGPL build; nothing of the system's libcholmod is used.
"$PY" -m pip wheel "$ROOT" --no-deps --no-build-isolation -q -w "$RAW" \
  -C build-dir="$CACHE/build/{wheel_tag}" \
  -C cmake.define.CHOLMOD_INCLUDE_DIR="$PREFIX/include" \
  -C cmake.define.CHOLMOD_LIBRARY="$PREFIX/lib/libcholmod.so" \
  -C cmake.define.SUITESPARSE_CONFIG_LIBRARY="$PREFIX/lib/libsuitesparseconfig.so"
raw_wheel=$(ls "$RAW"/cgp-*.whl)

echo "build_wheel: auditwheel repair"
REPAIRED=$CACHE/repaired
rm -rf "$REPAIRED" && mkdir -p "$REPAIRED"
LD_LIBRARY_PATH="$PREFIX/lib" "$PY" -m auditwheel repair -w "$REPAIRED" "$raw_wheel" >"$CACHE/repair.log" 2>&1 ||
  { cat "$CACHE/repair.log" >&2; exit 1; }
wheel=$(ls "$REPAIRED"/cgp-*.whl)

echo "build_wheel: licences of the bundled libraries"
"$PY" "$ROOT/packaging/wheel_licenses.py" "$wheel" --prefix "$PREFIX"

name=$(basename "$wheel")
rm -f "$DIST"/cgp-*.whl
cp "$wheel" "$DIST/$name.part" && mv "$DIST/$name.part" "$DIST/$name"
"$PY" -m auditwheel show "$DIST/$name" | sed 's/^/  /'
echo "build_wheel: $DIST/$name ($(du -k "$DIST/$name" | cut -f1) KiB)"
