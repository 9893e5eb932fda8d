#!/usr/bin/env bash
# Setup and run the main job on its built-in default: installs missing packages, builds
# Release, generates a synthetic dataset, trains configs/quick.toml end to end (Eq. 1),
# then evaluates the best checkpoint on the held-out test subjects (online protocol).
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/deps.sh
cmake -S . -B build -DCMAKE_BUILD_TYPE=Release > /dev/null
cmake --build build -j2
config=${1:-configs/quick.toml}
build/divatrain train --config "$config" --out runs/main
best=runs/main/best.h5
[ -f "$best" ] || best=runs/main/last.h5
build/divaeval "$best" --json runs/main/eval.json --csv runs/main/eval.csv
