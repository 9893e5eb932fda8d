#!/usr/bin/env bash
# ctest libdivatrack_installed_example: `cmake --install` of the build into a scratch
# prefix, the installed tree checked (the header, which includes only C headers, the
# library with its SONAME link, the CMake package, the pkg-config file, and nothing of the
# build's static libraries), then
# examples/c_tracker built against that prefix alone, once through find_package(DivaTrack)
# and once from a pkg-config compile line, and both programs run.
#
#   install_test.sh CMAKE BUILD_DIR OUT_DIR EXAMPLE_DIR
set -euo pipefail
cmake="$1" build="$2" out="$3" example="$4"
prefix="$out/prefix"
rm -rf "$out"
mkdir -p "$out"
"$cmake" --install "$build" --prefix "$prefix" > "$out/install.log"
echo "install_test: installed tree:"
(cd "$prefix" && find . -mindepth 1 \( -type f -o -type l \) | sort | sed 's|^\./|  |')

fail() { echo "install_test: $*" >&2; exit 1; }
[ "$(cd "$prefix/include" && find . -type f)" = "./divatrack/diva_c.h" ] || fail "include/ holds more than divatrack/diva_c.h"
others=$(sed -nE 's/^#include[[:space:]]*(.*)/\1/p' "$prefix/include/divatrack/diva_c.h" | grep -vE '^<(stddef|stdint)\.h>$' || true)
[ -z "$others" ] || fail "the installed header includes $others"
libdir=$(dirname "$(find "$prefix" -name 'libdivatrack.so' | head -n 1)")
[ -n "$libdir" ] && [ -L "$libdir/libdivatrack.so" ] || fail "no libdivatrack.so link under $prefix"
soname=$(find "$libdir" -maxdepth 1 -name 'libdivatrack.so.[0-9]*' -type l)
[ -n "$soname" ] || fail "no SONAME link libdivatrack.so.N in $libdir"
real=$(find "$libdir" -maxdepth 1 -name 'libdivatrack.so.*.*.*' -type f)
[ -n "$real" ] || fail "no versioned libdivatrack.so.X.Y.Z in $libdir"
for f in "$libdir/cmake/DivaTrack/DivaTrackConfig.cmake" "$libdir/cmake/DivaTrack/DivaTrackConfigVersion.cmake" \
         "$libdir/cmake/DivaTrack/DivaTrackTargets.cmake" "$libdir/pkgconfig/divatrack.pc"; do
  [ -f "$f" ] || fail "missing $f"
done
# The package is libdivatrack alone: no static library of the build (diva_train, ...) is
# installed or named by the CMake package or the pkg-config file (issue 17).
static=$(find "$prefix" -name 'libdiva_*' | head -n 1)
[ -z "$static" ] || fail "the installed tree holds $static"
named=$(grep -rlE 'diva_(nn|model|data|train|runtime)' "$libdir/cmake/DivaTrack" "$libdir/pkgconfig" || true)
[ -z "$named" ] || fail "the installed package names a static library of the build: $named"

# find_package(DivaTrack) with the prefix as the only place to look.
"$cmake" -S "$example" -B "$out/example" -DCMAKE_BUILD_TYPE=Release -DCMAKE_PREFIX_PATH="$prefix" \
  -DCMAKE_FIND_USE_PACKAGE_REGISTRY=OFF > "$out/example-configure.log"
found=$(sed -nE 's/^DivaTrack_DIR:PATH=(.*)/\1/p' "$out/example/CMakeCache.txt")
[ "$found" = "$libdir/cmake/DivaTrack" ] || fail "find_package(DivaTrack) found '$found', not the installed $libdir/cmake/DivaTrack"
"$cmake" --build "$out/example" > "$out/example-build.log"
resolved=$(env -u LD_LIBRARY_PATH ldd "$out/example/divatrack_example" | sed -nE 's/.*libdivatrack\.so[^ ]* => ([^ ]*).*/\1/p')
case "$resolved" in
  "$libdir"/*) ;;
  *) fail "divatrack_example loads libdivatrack from '$resolved', not from $libdir" ;;
esac
echo "install_test: find_package(DivaTrack) build, libdivatrack from $resolved:"
env -u LD_LIBRARY_PATH "$out/example/divatrack_example" | tee "$out/example.out"
grep -q "^divatrack_example: done" "$out/example.out" || fail "divatrack_example did not finish"

# The pkg-config compile line.
export PKG_CONFIG_PATH="$libdir/pkgconfig"
flags=$(pkg-config --cflags --libs divatrack)
echo "install_test: pkg-config --cflags --libs divatrack: $flags (version $(pkg-config --modversion divatrack))"
# shellcheck disable=SC2086
${CC:-cc} -O2 -Wall -Wextra -Werror -o "$out/divatrack_example_pc" "$example/main.c" $flags -lm
LD_LIBRARY_PATH="$libdir" "$out/divatrack_example_pc" > "$out/example_pc.out"
cmp -s "$out/example.out" "$out/example_pc.out" || fail "the pkg-config build printed something else than the CMake build"
echo "install_test: passed"
