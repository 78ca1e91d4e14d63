#!/usr/bin/env bash
# CHOLMOD for the wheel, without its GPL-2+ modules (THIRD-PARTY.md, "Wheel").
#
#   packaging/build_cholmod.sh PREFIX
#
# Debian's libcholmod.so.3 is built with every module, so the file holds the GPL-2+ Supernodal, MatrixOps and
# Modify code even though libcgp never calls it; a wheel that bundled it would ship GPL code. This builds the
# same SuiteSparse 5.12 (the source Debian serves, checked against the sha256 of Debian's .dsc) with
# CHOLMOD_CONFIG=-DNGPL: Core, Check, Cholesky and Partition (LGPL-2.1+), plus AMD, CAMD, COLAMD, CCOLAMD and
# SuiteSparse_config (BSD-3-Clause / permissive), each a shared library of its own so the LGPL part stays
# dynamically linked and replaceable. METIS (Partition's ordering) is Debian's libmetis5 (libmetis-dev).
# The tarball and the build are cached outside the checkout (CGP_WHEEL_CACHE, default ~/.cache/cgp-wheel);
# PREFIX/.stamp records the configuration so a second run with the same one does nothing.
set -euo pipefail

PREFIX=${1:?usage: build_cholmod.sh PREFIX}
CACHE=${CGP_WHEEL_CACHE:-${XDG_CACHE_HOME:-$HOME/.cache}/cgp-wheel}
JOBS=${JOBS:-2}
VERSION=5.12.0
TARBALL=suitesparse_${VERSION}+dfsg.orig.tar.xz
URL=http://deb.debian.org/debian/pool/main/s/suitesparse/$TARBALL
# From suitesparse_5.12.0+dfsg-2.dsc (Debian 12's source package, Checksums-Sha256).
SHA256=bb106c43049138c19675cd70322e72ff8e4fd8bdcab3a096307fd78488913faf
# Built in this order: each one links against those before it.
LIBS=(SuiteSparse_config AMD CAMD COLAMD CCOLAMD CHOLMOD)
CONFIG="v2 NGPL sha256=$SHA256 libs=${LIBS[*]} metis=debian"

if [ -f "$PREFIX/.stamp" ] && [ "$(cat "$PREFIX/.stamp")" = "$CONFIG" ]; then
  exit 0
fi

mkdir -p "$CACHE"
if ! echo "$SHA256  $CACHE/$TARBALL" | sha256sum -c --status 2>/dev/null; then
  echo "build_cholmod: downloading $URL"
  curl -fsSL --retry 3 -o "$CACHE/$TARBALL.part" "$URL"
  if ! echo "$SHA256  $CACHE/$TARBALL.part" | sha256sum -c --status; then
    echo "build_cholmod: $TARBALL does not have the sha256 of Debian's suitesparse_5.12.0+dfsg-2.dsc" >&2
    rm -f "$CACHE/$TARBALL.part"
    exit 1
  fi
  mv "$CACHE/$TARBALL.part" "$CACHE/$TARBALL"
fi
[ -f /usr/include/metis.h ] || { echo "build_cholmod: /usr/include/metis.h missing (apt-get install libmetis-dev)" >&2; exit 1; }

SRC=$CACHE/src-$VERSION
rm -rf "$SRC" && mkdir -p "$SRC"
tar xJf "$CACHE/$TARBALL" -C "$SRC" --strip-components=1 "${LIBS[@]/#/SuiteSparse-$VERSION/}" \
  "SuiteSparse-$VERSION/LICENSE.txt"

rm -rf "$PREFIX" && mkdir -p "$PREFIX/lib" "$PREFIX/include"
# SuiteSparse 5's own Makefiles (the build Debian uses), one library at a time; CUDA off; METIS from Debian.
# -DNGPL leaves MatrixOps, Modify, Supernodal and GPU out of libcholmod and out of cholmod.h.
MAKEARGS=(CUDA=no MY_METIS_LIB=-lmetis MY_METIS_INC=/usr/include CHOLMOD_CONFIG=-DNGPL
          INSTALL="$PREFIX" INSTALL_LIB="$PREFIX/lib" INSTALL_INCLUDE="$PREFIX/include"
          INSTALL_DOC="$PREFIX/doc" BLAS=-lopenblas LAPACK=-lopenblas)
for lib in "${LIBS[@]}"; do
  echo "build_cholmod: $lib"
  make -s -C "$SRC/$lib" -j "$JOBS" library "${MAKEARGS[@]}" >"$SRC/$lib.log" 2>&1 || { tail -30 "$SRC/$lib.log" >&2; exit 1; }
  make -s -C "$SRC/$lib" install "${MAKEARGS[@]}" >>"$SRC/$lib.log" 2>&1 || { tail -30 "$SRC/$lib.log" >&2; exit 1; }
done
# The licence texts go with the libraries, one per library file (packaging/wheel_licenses.py copies them into
# the wheel): PREFIX/licenses/<soname stem>.txt. SuiteSparse_config states its licence in its README.
mkdir -p "$PREFIX/licenses"
for lib in AMD CAMD COLAMD CCOLAMD CHOLMOD; do
  cp "$SRC/$lib/Doc/License.txt" "$PREFIX/licenses/lib$(echo $lib | tr A-Z a-z).txt"
done
cp "$SRC/SuiteSparse_config/README.txt" "$PREFIX/licenses/libsuitesparseconfig.txt"
cp "$SRC/LICENSE.txt" "$PREFIX/licenses/SuiteSparse-LICENSE.txt"
# cholmod.h without the GPL modules' declarations: a sanity check that NGPL took effect.
if nm -D --defined-only "$PREFIX/lib/libcholmod.so" | grep -qw cholmod_l_super_numeric; then
  echo "build_cholmod: libcholmod still defines cholmod_l_super_numeric: NGPL did not take effect" >&2
  exit 1
fi
echo "$CONFIG" >"$PREFIX/.stamp"
echo "build_cholmod: $PREFIX/lib: $(cd "$PREFIX/lib" && ls *.so.* | tr '\n' ' ')"
