#!/usr/bin/env bash
# Trains the shipped model from its fixed seed and writes what models/ holds:
#   models/divatrack.h5       the F-Model (configs/shipped.toml), weights only, float32
#   models/calib.h5           the calibration MLP (§3.3) for DivaTrack* / Tracker::calibrate
#   models/divatrack_eval.*   its divaeval report on the held-out test subjects
# Takes about 1.5 to 2 hours on 2 cores. Resumes where it stopped when run again
# (runs/shipped/last.h5).
set -euo pipefail
cd "$(dirname "$0")/.."
threads=${THREADS:-2}
scripts/build.sh > /dev/null
resume=()
[ -f runs/shipped/last.h5 ] && resume=(--resume runs/shipped/last.h5)
build/divatrain train --config configs/shipped.toml --out runs/shipped --threads "$threads" "${resume[@]}"
build/divatrain calib --config configs/shipped.toml --out runs/shipped --threads "$threads"
mkdir -p models
build/diva_embedtool slim runs/shipped/best.h5 models/divatrack.h5
cp runs/shipped/calib.h5 models/calib.h5
build/divaeval models/divatrack.h5 --calib models/calib.h5 --split test --threads "$threads" \
  --json models/divatrack_eval.json --csv models/divatrack_eval.csv | tee models/divatrack_eval.txt
