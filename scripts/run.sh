#!/usr/bin/env bash
# Setup and run the main job on its built-in default (about 10 minutes on a fresh 2-core
# machine, most of it the build):
#   1. installs missing packages and builds Release (divatrack embeds models/divatrack.h5);
#   2. generates a small held-out set: new synthetic subjects, never seen in training;
#   3. evaluates the shipped model on it with divaeval (the paper's metrics and tables);
#   4. runs divatrack on one held-out clip with the embedded model and writes a BVH file;
#   5. starts a short divatrain run of configs/quick.toml: progress bar, falling loss.
# (Steps 2-5 are the 1/4 .. 4/4 it prints.)
# Everything it writes goes to runs/main/.
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/build.sh
out=runs/main
mkdir -p "$out"

echo
echo "== 1/4 held-out data: 4 new subjects (divadata gen, seed 2026)"
build/divadata gen -o "$out/heldout" --seed 2026 --hours 0.08 --subjects 4 --test-subjects 3 --val-subjects 0 \
  --clip-seconds 40

model=models/divatrack.h5
calib=()
[ -f models/calib.h5 ] && calib=(--calib models/calib.h5)
if [ ! -f "$model" ]; then
  echo "models/divatrack.h5 is missing (train it with scripts/train_shipped.sh); using a quick training run instead"
  build/divatrain train --config configs/quick.toml --set train.steps=1000 --out "$out/fallback"
  model="$out/fallback/best.h5"
  [ -f "$model" ] || model="$out/fallback/last.h5"
fi
track=()
[ "$model" = models/divatrack.h5 ] || track=(--checkpoint "$model")  # the embedded model is models/divatrack.h5

echo
echo "== 2/4 divaeval: $model on the held-out subjects (online protocol)"
build/divaeval "$model" "${calib[@]}" --data "$out/heldout" --split test --max-frames 1800 --json "$out/eval.json" --csv "$out/eval.csv"

echo
clip=$(awk -F'\t' 'NR > 1 && $0 ~ /\ttest(\t|$)/ { print $1; exit }' "$out/heldout/manifest.tsv")
echo "== 3/4 divatrack: $clip with the embedded model -> $out/motion.bvh"
build/divatrack "$out/heldout/$clip" "${track[@]}" --bvh "$out/motion.bvh" --csv "$out/poses.csv"

echo
echo "== 4/4 divatrain: a short run of configs/quick.toml (300 steps)"
build/divatrain train --config configs/quick.toml --set train.steps=300 --set train.log_every=25 \
  --set train.val_every=300 --out "$out/train"
