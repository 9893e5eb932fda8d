#!/usr/bin/env bash
# The paper's ablations on generated data (Tables 2, 5, 6, 7), each variant trained with
# the same budget (configs/ablation.toml) and the same seeds, evaluated with divaeval on the
# held-out test subjects, and printed side by side as the mean (and sample std) over seeds.
#
#   scripts/ablations.sh                  # full run: seeds 1 2, 1200 steps each (about 1.5 h on one core)
#   scripts/ablations.sh --seeds "1 2 3"  # more seeds
#   scripts/ablations.sh --mini           # CI miniature: the ci-sized model, a few steps
#   THREADS=1 scripts/ablations.sh & THREADS=1 scripts/ablations.sh   # two instances share the runs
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
  scripts/build.sh > /dev/null
  DIVA_BIN=build
fi
variants="blend no_contacts accel_none accel_fd avatarposer"
mkdir -p "$out"
# The shared dataset first, once, even with several instances starting together.
flock "$out/.data.lock" "$DIVA_BIN/divatrain" data --config configs/ablation.toml "${extra[@]}" > /dev/null

# A run belongs to the instance that creates its lock (several may share the work, e.g.
# one per core); a lock whose process is gone is taken over.
take_lock() {
  local lock="$1"
  if mkdir "$lock" 2> /dev/null; then echo $$ > "$lock/pid"; return 0; fi
  local pid
  pid=$(cat "$lock/pid" 2> /dev/null || echo "")
  if [ -n "$pid" ] && kill -0 "$pid" 2> /dev/null; then return 1; fi
  echo "   (taking over the stale lock $lock of process ${pid:-?})"
  rm -rf "$lock"
  mkdir "$lock" 2> /dev/null || return 1
  echo $$ > "$lock/pid"
}

for seed in $seeds; do
  for v in $variants; do
    dir="$out/$v/seed$seed"
    if [ -f "$dir/eval.csv" ]; then echo "== $v seed $seed: done already ($dir/eval.csv)"; continue; fi
    mkdir -p "$(dirname "$dir")"
    if ! take_lock "$dir.lock"; then echo "== $v seed $seed: another instance has it"; continue; fi
    trap 'rm -rf "$dir.lock"' EXIT
    mkdir -p "$dir"
    if [ -f "$dir/trained" ]; then
      echo "== $v seed $seed: trained already, evaluating"
    else
      resume=()
      [ -f "$dir/last.h5" ] && resume=(--resume "$dir/last.h5") && echo "   (resuming $dir/last.h5)"
      echo "== $v seed $seed: training"
      "$DIVA_BIN/divatrain" train --config "configs/ablations/$v.toml" --set "train.seed=$seed" "${extra[@]}" \
        --out "$dir" --threads "$threads" "${resume[@]}" >> "$dir/train.log"
      touch "$dir/trained"
    fi
    grep -E "^val |MJPE:" "$dir/train.log" | tail -2 || true
    ckpt="$dir/best.h5"
    [ -f "$ckpt" ] || ckpt="$dir/last.h5"
    evaluate() {  # evaluate NAME [divaeval flags]
      local name="$1"; shift
      if ! "$DIVA_BIN/divaeval" "$ckpt" --max-frames "$max_frames" --threads "$threads" "$@" \
          --csv "$dir/$name.tmp.csv" > "$dir/$name.txt" 2> "$dir/$name.err"; then
        echo "ablations.sh: divaeval failed on $ckpt:" >&2
        cat "$dir/$name.err" >&2
        exit 1
      fi
      mv "$dir/$name.tmp.csv" "$dir/$name.csv"
    }
    [ "$v" = blend ] && evaluate eval_oracle --oracle-contacts
    evaluate eval
    rm -rf "$dir.lock"
    trap - EXIT
  done
done
if ls -d "$out"/*/*.lock > /dev/null 2>&1; then
  echo "== other instances are still running ($(ls -d "$out"/*/*.lock | tr '\n' ' ')); run again when they finish for the tables"
  exit 0
fi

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
    for seed in $seeds; do
      [ -f "$out/$v/seed$seed/$file.csv" ] && files+=("$out/$v/seed$seed/$file.csv")
    done
    [ ${#files[@]} -gt 0 ] || files=(/dev/null)
    awk -F, -v row="$row" -v cols="$COLS" -v label="$label" '
      BEGIN { n = split(cols, cs, " ") }
      FNR == 1 { for (i = 1; i <= NF; ++i) idx[$i] = i; next }
      $1 == "overall" && $2 == row {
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
          else printf " %7.2f ± %-5.2f", mean, sqrt(var)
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
echo
echo "ablations: all tables printed (runs in $out)"
