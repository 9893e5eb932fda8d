#!/usr/bin/env bash
# Installs the missing Debian packages and builds Release in build/ (the first step of the
# other scripts). DIVA_CMAKE_FLAGS adds configure options (.ci/run: -DDIVA_WERROR=ON).
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/deps.sh
cmake -S . -B build -DCMAKE_BUILD_TYPE=Release ${DIVA_CMAKE_FLAGS:-} > /dev/null
cmake --build build -j2
