#!/usr/bin/env bash
# What each headset perturbation of the tracker input costs (issue 13), with and without
# it in training: configs/augment_study.toml trained twice, as it is ("clean") and with
# every [augment] key at the magnitudes below ("augmented"); each model then evaluated by
# divaeval on the held-out test subjects, clean and under each perturbation alone and all
# together (one draw per clip, the same seed for both models). Prints the table of
# models/README.md ("Headset perturbations").
#
#   scripts/augment_study.sh                 # about 1 h on one core per model, then the evaluations
#   THREADS=1 scripts/augment_study.sh --variant clean &  THREADS=1 scripts/augment_study.sh --variant augmented
#   scripts/augment_study.sh --mini          # CI-sized smoke run: the numbers mean nothing
set -euo pipefail
cd "$(dirname "$0")/.."

out=runs/augment_study
threads=${THREADS:-2}
max_frames=1200
variants="clean augmented"
extra=()
while [ $# -gt 0 ]; do
  case "$1" in
    --out) out="$2"; shift 2 ;;
    --threads) threads="$2"; shift 2 ;;
    --variant) variants="$2"; shift 2 ;;
    --max-frames) max_frames="$2"; shift 2 ;;
    --mini) out=${out%/}-mini; max_frames=60
            extra+=(--set 'model.dim=16' --set 'model.heads=2' --set 'model.layers=1' --set 'model.ff=32'
                    --set 'model.latent=8' --set 'model.dec_hidden=8' --set 'model.dec_kernel=9'
                    --set 'train.steps=6' --set 'train.batch=16' --set 'train.val_every=6' --set 'train.log_every=3'
                    --set 'train.checkpoint_every=6' --set 'eval.val_clips=1' --set 'eval.val_max_frames=40'
                    --set "data.gen_dir=\"$out-mini/data\"" --set 'data.gen_subjects=4' --set 'data.gen_test_subjects=1'
                    --set 'data.gen_val_subjects=1' --set 'data.gen_hours=0.02' --set 'data.gen_clip_seconds=18'
                    --set 'data.stride=4' --set 'data.norm_windows=2000')
            shift ;;
    -h|--help) sed -n 2,12p "$0"; exit 0 ;;
    *) echo "augment_study.sh: unknown option '$1' (see --help)" >&2; exit 2 ;;
  esac
done

# The test-time perturbations, each alone, then all of them: what a headset adds (2 mm and
# 1 degree of tracking jitter, IMU noise 0.3 and bias 0.2 m/s^2, a 2 degree gravity tilt,
# +-2 frames (33 ms) of pose/IMU latency, controllers up to 8 cm from the wrist, the IMU
# frame 10 degrees off in heading). The augmented model trains with all of them.
perturbations="pos_noise=0.002 rot_noise_deg=1 imu_noise=0.3 imu_bias=0.2 gravity_tilt_deg=2 latency_frames=2 wrist_offset=0.08 imu_heading_deg=10"
all=$(echo "$perturbations" | tr ' ' ',')

if [ -z "${DIVA_BIN:-}" ]; then
  scripts/build.sh > /dev/null
  DIVA_BIN=build
fi
mkdir -p "$out"
flock "$out/.data.lock" "$DIVA_BIN/divatrain" data --config configs/augment_study.toml "${extra[@]}" > /dev/null

for v in $variants; do
  dir="$out/$v"
  mkdir -p "$dir"
  aug=()
  if [ "$v" = augmented ]; then
    for p in $perturbations; do aug+=(--set "augment.$p"); done
  fi
  if [ ! -f "$dir/trained" ]; then
    resume=()
    [ -f "$dir/last.h5" ] && resume=(--resume "$dir/last.h5")
    echo "== $v: training"
    "$DIVA_BIN/divatrain" train --config configs/augment_study.toml "${extra[@]}" "${aug[@]}" --out "$dir" \
      --threads "$threads" "${resume[@]}" >> "$dir/train.log"
    touch "$dir/trained"
  fi
  ckpt="$dir/best.h5"
  [ -f "$ckpt" ] || ckpt="$dir/last.h5"
  for cond in none $perturbations all; do
    name=${cond%%=*}
    [ -f "$dir/$name.json" ] && continue
    spec=$cond
    [ "$cond" = none ] && spec=""
    [ "$cond" = all ] && spec=$all
    echo "== $v: evaluating under ${spec:-no perturbation}"
    "$DIVA_BIN/divaeval" "$ckpt" --max-frames "$max_frames" --threads "$threads" --perturb "$spec" --seed 5 \
      --json "$dir/$name.tmp.json" > "$dir/$name.txt" 2> "$dir/$name.err"
    mv "$dir/$name.tmp.json" "$dir/$name.json"
  done
done

for v in clean augmented; do
  [ -f "$out/$v/all.json" ] || { echo "== $v is not evaluated yet; run again when it is for the table"; exit 0; }
done
# From a report: MJPE, the hands' mean position error, MLJPE (cm) and contact accuracy (%).
metrics() {
  awk '
    /"blend": / { for (i = 1; i <= NF; ++i) { if ($i ~ /"MJPE":/) mj = $(i + 1); if ($i ~ /"MLJPE":/) ml = $(i + 1);
                                                if ($i ~ /"ContAcc":/) ca = $(i + 1) } }
    /"LeftHand": |"RightHand": / { for (i = 1; i <= NF; ++i) if ($i ~ /"position_cm":/) { h += $(i + 1); ++nh } }
    END { gsub(/[,}]/, "", mj); gsub(/[,}]/, "", ml); gsub(/[,}]/, "", ca); printf "%s %.2f %s %s", mj, h / nh, ml, ca }
  ' "$1"
}
echo
echo "Headset perturbations at test time (cm, %; $max_frames frames of each test clip): trained clean | trained augmented"
printf "%-22s %8s %8s %8s %8s   %8s %8s %8s %8s\n" "perturbation" "MJPE" "hands" "MLJPE" "ContAcc" "MJPE" "hands" "MLJPE" "ContAcc"
for cond in none $perturbations all; do
  name=${cond%%=*}
  read -r a1 a2 a3 a4 <<< "$(metrics "$out/clean/$name.json")"
  read -r b1 b2 b3 b4 <<< "$(metrics "$out/augmented/$name.json")"
  printf "%-22s %8.2f %8.2f %8.2f %8.2f   %8.2f %8.2f %8.2f %8.2f\n" "$cond" "$a1" "$a2" "$a3" "$a4" "$b1" "$b2" "$b3" "$b4"
done
echo "augment_study: table printed"
