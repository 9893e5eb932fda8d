#!/usr/bin/env bash
# Setup and test: installs missing packages, builds Release in build/, runs every test, then
# the tests of the layers above the kernels once more on each other kernel table this CPU
# runs (DIVA_KERNELS=...; tests/nn/test_kernels.cpp compares every table op by op in the
# first pass already): on an AVX-512 machine the AVX2 table through every test, and the
# scalar reference through the nn tests (it is slow: every product of it is a libm fmaf).
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/build.sh
cd build && ctest -j2 --output-on-failure --timeout 600
active=$(./divatrain kernels --names | head -n 1)
for k in $(./divatrain kernels --names); do
  [ "$k" = "$active" ] && continue
  labels="nn|model|data|train|runtime"
  [ "$k" = scalar ] && labels="nn"
  echo "== the $labels tests again on the $k kernels (DIVA_KERNELS=$k)"
  DIVA_KERNELS=$k ctest -j2 --output-on-failure --timeout 600 -L "$labels"
done
