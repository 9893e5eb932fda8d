#!/usr/bin/env bash
# Setup and run the main job on its built-in default: installs missing packages, builds
# Release, then runs the pipeline that exists so far (see README).
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/deps.sh
cmake -S . -B build -DCMAKE_BUILD_TYPE=Release > /dev/null
cmake --build build -j2
build/divatrain demo --steps 400
