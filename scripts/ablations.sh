#!/usr/bin/env bash
# The paper's ablations on generated data (Tables 2, 5, 6, 7), each variant trained with
# the same budget (configs/ablation.toml) and the same seeds, evaluated with divaeval on the
# held-out test subjects, and printed side by side as the mean (and sample std) over seeds.
#
#   scripts/ablations.sh                  # full run: seeds 1 2, 1200 steps each (~2 h on one core)
#   scripts/ablations.sh --seeds "1 2 3"  # more seeds
#   scripts/ablations.sh --mini           # CI miniature: the ci-sized model, a few steps
#
# Variants (configs/ablations/): blend (DivaTrack; its report also holds the R_proj and
# R_traj streams, and an --oracle-contacts evaluation gives Table 6's ground-truth row),
# no_contacts, accel_none, accel_fd, avatarposer. Reports go to OUT/<variant>/seed<S>/.
set -euo pipefail
cd "$(dirname "$0")/.."

seeds="1 2"
out=runs/ablations
mini=0
threads=${THREADS:-2}
max_frames=1200
extra=()
while [ $# -gt 0 ]; do
  case "$1" in
    --seeds) seeds="$2"; shift 2 ;;
    --out) out="$2"; shift 2 ;;
    --mini) mini=1; shift ;;
    --threads) threads="$2"; shift 2 ;;
    --max-frames) max_frames="$2"; shift 2 ;;
    --set) extra+=(--set "$2"); shift 2 ;;
    -h|--help) sed -n 2,13p "$0"; exit 0 ;;
    *) echo "ablations.sh: unknown option '$1' (see --help)" >&2; exit 2 ;;
  esac
done
if [ "$mini" = 1 ]; then
  # The ci.toml model and data at a few steps: checks that every variant trains, evaluates
  # and lands in the tables; the numbers mean nothing.
  out=${out%/}-mini
  rm -rf "$out"  # a miniature always runs from scratch
  max_frames=60
  extra+=(--set 'model.dim=16' --set 'model.heads=2' --set 'model.layers=1' --set 'model.ff=32'
          --set 'model.latent=8' --set 'model.dec_hidden=8' --set 'model.dec_kernel=9'
          --set 'train.steps=6' --set 'train.batch=16' --set 'train.val_every=6' --set 'train.log_every=3'
          --set 'train.checkpoint_every=6' --set 'eval.val_clips=1' --set 'eval.val_max_frames=40'
          --set "data.gen_dir=\"$out/data\"" --set 'data.gen_subjects=4' --set 'data.gen_test_subjects=1'
          --set 'data.gen_val_subjects=1' --set 'data.gen_hours=0.02' --set 'data.gen_clip_seconds=18'
          --set 'data.stride=4' --set 'data.norm_windows=2000')
fi

if [ -z "${DIVA_BIN:-}" ]; then
  scripts/deps.sh
  cmake -S . -B build -DCMAKE_BUILD_TYPE=Release > /dev/null
  cmake --build build -j2 > /dev/null
  DIVA_BIN=build
fi
variants="blend no_contacts accel_none accel_fd avatarposer"

for seed in $seeds; do
  for v in $variants; do
    dir="$out/$v/seed$seed"
    if [ -f "$dir/eval.csv" ]; then echo "== $v seed $seed: done already ($dir/eval.csv)"; continue; fi
    echo "== $v seed $seed: training"
    mkdir -p "$dir"
    "$DIVA_BIN/divatrain" train --config "configs/ablations/$v.toml" --set "train.seed=$seed" "${extra[@]}" \
      --out "$dir" --threads "$threads" > "$dir/train.log"
    grep -E "^val |MJPE:" "$dir/train.log" | tail -2
    ckpt="$dir/best.h5"
    [ -f "$ckpt" ] || ckpt="$dir/last.h5"
    "$DIVA_BIN/divaeval" "$ckpt" --max-frames "$max_frames" --threads "$threads" --csv "$dir/eval.tmp.csv" \
      > "$dir/eval.txt" 2> /dev/null
    if [ "$v" = blend ]; then
      "$DIVA_BIN/divaeval" "$ckpt" --max-frames "$max_frames" --threads "$threads" --oracle-contacts \
        --csv "$dir/eval_oracle.csv" > "$dir/eval_oracle.txt" 2> /dev/null
    fi
    mv "$dir/eval.tmp.csv" "$dir/eval.csv"
  done
done

# tables ROWS... : each row "Label=variant:csvname:row" (csvname eval or eval_oracle; row
# the CSV's overall name: blend, proj, traj, baseline_mean_pose); COLS set by the caller.
table() {
  local title="$1"; shift
  echo
  echo "$title (mean ± std over seeds: $seeds; cm, deg, %, cm/s, 10^2 m/s^3)"
  printf "%-30s" ""
  for c in $COLS; do printf " %15s" "$c"; done
  echo
  for spec in "$@"; do
    local label="${spec%%=*}" rest="${spec#*=}"
    local v="${rest%%:*}" rest2="${rest#*:}"
    local file="${rest2%%:*}" row="${rest2#*:}"
    local files=()
    for seed in $seeds; do files+=("$out/$v/seed$seed/$file.csv"); done
    awk -F, -v row="$row" -v cols="$COLS" -v label="$label" '
      FNR == 1 { for (i = 1; i <= NF; ++i) idx[$i] = i; next }
      $1 == "overall" && $2 == row {
        n = split(cols, cs, " ")
        for (k = 1; k <= n; ++k) {
          x = $(idx[cs[k]])
          if (x ~ /nan/) { bad[k] = 1; continue }  # not defined for this model (contacts)
          s[k] += x; q[k] += x * x
        }
        ++m
      }
      END {
        printf "%-30s", label
        for (k = 1; k <= n; ++k) {
          if (m == 0) { printf " %15s", "missing"; continue }
          mean = s[k] / m; var = m > 1 ? (q[k] - m * mean * mean) / (m - 1) : 0
          if (var < 0) var = 0
          if (bad[k]) printf " %15s", "-"
          else printf " %8.2f ± %-5.2f", mean, sqrt(var)
        }
        printf "\n"
      }' "${files[@]}"
  done
}

COLS="MPPE MPRE MJPE MJRE ContAcc MUJPE MUJRE MLJPE MLJRE"
table "Table 2: DivaTrack vs the AvatarPoser-style baseline" \
  "AvatarPoser-style=avatarposer:eval:blend" "DivaTrack=blend:eval:blend" "mean pose=blend:eval:baseline_mean_pose"
COLS="MPPE MJPE ContAcc MPJVE Jitter"
table "Table 5: reference frames" \
  "R_proj only=blend:eval:proj" "R_traj only=blend:eval:traj" "R_proj,traj blend=blend:eval:blend"
COLS="MPPE MJPE MLJPE MLJRE Jitter"
table "Table 6: contacts in the L-Model" \
  "without contacts=no_contacts:eval:blend" "predicted contacts=blend:eval:blend" \
  "ground-truth contacts=blend:eval_oracle:blend"
COLS="ContAcc MPPE MJPE MLJPE MLJRE"
table "Table 7: acceleration input" \
  "no acceleration=accel_none:eval:blend" "finite differences=accel_fd:eval:blend" "IMU=blend:eval:blend"
