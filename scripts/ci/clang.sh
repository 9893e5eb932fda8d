#!/usr/bin/env bash
# CI: the tree built with clang 14 (Debian's clang-14, libomp-14-dev) in build-clang/,
# Release, warnings as errors, every target (libraries, apps, tests, benchmarks), then
# the nn tests on it (the kernel tables of this CPU against the scalar reference; the GCC
# build in build/ runs everything).
#
#   scripts/ci/clang.sh [BUILD_DIR]      (default: build-clang)
set -euo pipefail
cd "$(dirname "$0")/../.."
build="${1:-build-clang}"
scripts/deps.sh
CC=clang-14 CXX=clang++-14 cmake -S . -B "$build" -DCMAKE_BUILD_TYPE=Release -DDIVA_WERROR=ON \
  -DDIVA_BUILD_BENCH=ON > /dev/null
cmake --build "$build" -j2
(cd "$build" && ctest -j2 --output-on-failure --timeout 600 -L nn)
echo "scripts/ci/clang.sh: clang 14 build (warnings as errors) and its nn tests passed"
