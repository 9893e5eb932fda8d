#!/usr/bin/env bash
# Setup and test: installs missing packages, builds Release in build/, runs every test.
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/build.sh
cd build && ctest -j2 --output-on-failure --timeout 600
