#!/usr/bin/env bash
# ARM64: cross-compiles the tree with Debian's g++-aarch64-linux-gnu against the arm64
# multiarch libraries and runs tests under user-mode qemu (the NEON kernel table is the one
# chosen there). Installs what it needs.
#
#   scripts/arm64.sh            # the CI subset: every nn, model and runtime test but the
#                               # three slowest under emulation (named below)
#   scripts/arm64.sh --full     # every nn, model and runtime test (ctest labels; about 6
#                               # minutes of tests on 2 cores, after a 6-minute build)
#   scripts/arm64.sh --build-only
set -euo pipefail
cd "$(dirname "$0")/.."
mode=subset
case "${1:-}" in
  --full) mode=full ;;
  --build-only) mode=build ;;
  "") ;;
  *) echo "arm64.sh: unknown option '$1' (--full, --build-only)" >&2; exit 2 ;;
esac
SUDO=""
[ "$(id -u)" -ne 0 ] && SUDO="sudo"
need=()
# libstdc++6:arm64: the C++ runtime the tests load under qemu -L / (the toolchain's own copy
# in /usr/aarch64-linux-gnu is not on that path); a fresh machine has it only by chance.
for p in g++-aarch64-linux-gnu qemu-user libopenblas-openmp-dev:arm64 libexpat1-dev:arm64 libhdf5-103-1:arm64 \
         libstdc++6:arm64; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || need+=("$p")
done
if [ ${#need[@]} -gt 0 ]; then
  echo "installing: ${need[*]}"
  dpkg --print-foreign-architectures | grep -qx arm64 || $SUDO dpkg --add-architecture arm64
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq "${need[@]}"
fi
# libhdf5-dev is not co-installable for two architectures: its arm64 headers are unpacked
# into the build directory instead (they differ from the host's in H5pubconf.h).
out=build-arm64
hdf5=$out/hdf5-dev
if [ ! -f "$hdf5/usr/include/hdf5/serial/hdf5.h" ]; then
  mkdir -p "$out/debs"
  (cd "$out/debs" && apt-get download libhdf5-dev:arm64 > /dev/null 2>&1)
  dpkg-deb -x "$out"/debs/libhdf5-dev_*_arm64.deb "$hdf5"
fi
cmake -S . -B "$out" -DCMAKE_BUILD_TYPE=Release -DCMAKE_TOOLCHAIN_FILE=cmake/toolchain-aarch64.cmake \
  -DDIVA_HDF5_ROOT="$PWD/$hdf5" -DDIVA_BUILD_BENCH=ON > /dev/null
if [ "$mode" = build ]; then
  cmake --build "$out" -j2
  exit 0
fi
cmake --build "$out" -j2 --target test_nn test_model test_runtime c_api_test bench_gemm divatrack
cd "$out"
export OMP_NUM_THREADS=2
# The three slowest under qemu (about 180, 180 and 70 s of the ~700 s in all): the small
# product's thread split against the reference loop (the NEON table's products are compared
# with the scalar reference by test_kernels in the subset), the runtime against the offline
# protocol over a whole clip at 1 and 2 threads, and the runtime's resampling.
slow="^(gemm: the small-product kernel and the threaded split|runtime: push equals evaluate_online|runtime: other input rates are resampled)"
if [ "$mode" = full ]; then
  ctest -j2 --output-on-failure --timeout 3000 -L "nn|model|runtime"
else
  ctest -j2 --output-on-failure --timeout 3000 -L "nn|model|runtime" -E "$slow"
fi
